//! `switchpush train`: train a push-point selection policy (DQN) in
//! simulation, or, with `--method ddpg-her`, the paper's baseline
//! (`train_ddpg`).
//!
//! A checkpoint is written after every epoch to `<--out>.ckpt` (for
//! `models/t.spm`: `models/t.spm.ckpt`); `--resume` continues from it and
//! ends where an uninterrupted run would. Without `--epochs` training stops
//! once the targets are met (training success ≥ 0.75 in an epoch, then a
//! greedy evaluation on held-out starts: a 30-episode screen ≥ 0.95, then
//! 120 episodes ≥ 0.975, a margin over the 0.95 target), or at the hard cap
//! (`--max-epochs`). The model is then
//! evaluated once more on 120 fresh starts (`--eval-seed`) and written to
//! `--out`.

use super::common::ExecArgs;
use crate::args;
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use std::io::Write;
use std::path::{Path, PathBuf};
use switchpush_core::learn::{
    EpochMetrics, LoopEnd, LoopHooks, LoopPlan, OptimizerKind, TrainConfig, Trainer, train_loop,
};

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum OptimizerArg {
    /// SGD with momentum 0.9, dampening 0 (the paper's).
    Sgd,
    Adam,
}

#[derive(Args)]
pub struct TrainArgs {
    /// Built-in object name or JSON object file.
    #[arg(long)]
    pub(crate) object: String,
    #[command(flatten)]
    pub(crate) exec: ExecArgs,
    /// Seed of the weights, the starts, exploration and replay.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// The model file to write (its checkpoint goes to FILE.ckpt).
    #[arg(long, value_name = "FILE")]
    pub(crate) out: PathBuf,
    /// Train until this many epochs in total (a resumed run's earlier
    /// epochs count); without it, until the targets are met.
    #[arg(long)]
    pub(crate) epochs: Option<usize>,
    /// Hard cap on epochs when training to the targets (default 200 for
    /// the DQN, 1200 for DDPG-HER: see `DdpgTrainer::default_targets`).
    #[arg(long = "max-epochs")]
    pub(crate) max_epochs: Option<usize>,
    /// Continue from the checkpoint next to --out.
    #[arg(long)]
    pub(crate) resume: bool,
    /// Append one JSON line of metrics per epoch to this file.
    #[arg(long, value_name = "FILE")]
    pub(crate) log: Option<PathBuf>,
    /// The settings every flag and key not given takes: `default` (Adam at
    /// 1e-3, a 64-64 network: meets the training targets) or `paper` (SGD at
    /// 1e-4, 10-10: Table 2, Sec. 4.3).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(switchpush_core::learn::PRESETS), default_value = "default")]
    pub(crate) preset: String,
    /// The optimizer [default: the preset's: adam, or sgd with the paper
    /// preset].
    #[arg(long, value_enum)]
    pub(crate) optimizer: Option<OptimizerArg>,
    /// Learning rate [default: the preset's: 1e-3, or 1e-4 with the paper
    /// preset].
    #[arg(long, value_parser = args::finite, allow_hyphen_values = true)]
    pub(crate) lr: Option<f64>,
    /// Hidden layer widths of the Q-network, e.g. 64,64 [default: the
    /// preset's: 64,64, or 10,10 (the paper's Table 2)].
    #[arg(long, value_name = "W1,W2,...", value_delimiter = ',')]
    pub(crate) hidden: Option<Vec<usize>>,
    /// Training episodes per epoch.
    #[arg(long = "episodes-per-epoch")]
    pub(crate) episodes_per_epoch: Option<usize>,
    /// A JSON file of training hyperparameters (TrainConfig's keys, as a
    /// train task's `config_json`; missing ones take the preset's). The
    /// flags above override it.
    #[arg(long, value_name = "FILE")]
    pub(crate) config: Option<PathBuf>,
    /// Episodes of the final evaluation (0: none).
    #[arg(long = "eval-episodes", default_value_t = 120)]
    pub(crate) eval_episodes: usize,
    /// Seed of the final evaluation's starts.
    #[arg(long = "eval-seed", default_value_t = 7)]
    pub(crate) eval_seed: u64,
    /// Domain randomisation: every training episode's simulator draws μ_c
    /// from 0.3–0.9 and h from 0.6–1.6× the object's, and measures with
    /// 0.5 mm / 2 mrad noise, so the policy's choices hold when the model
    /// is off (recorded in the model file; its evaluations run the same way).
    #[arg(long)]
    pub(crate) randomize: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub(crate) json: bool,
}

/// Mean time (µs) of one greedy decision (one forward pass) of the
/// trained policy.
fn decision_time_us(trainer: &Trainer) -> Result<f64> {
    let policy = trainer.policy()?;
    let goal = switchpush_core::Pose::default();
    let n = 20_000;
    let t = std::time::Instant::now();
    let mut acc = 0u64;
    for i in 0..n {
        let f = i as f64 / n as f64;
        let pose = switchpush_core::Pose::new(0.2 * f - 0.1, 0.1 - 0.2 * f, 6.0 * f - 3.0);
        acc += policy.choose(&pose, &goal) as u64;
    }
    std::hint::black_box(acc);
    Ok(t.elapsed().as_secs_f64() * 1e6 / n as f64)
}

/// The `--log` file, if asked for: appended to on `--resume`, else made
/// anew.
pub(crate) fn open_log(a: &TrainArgs) -> Result<Option<std::fs::File>> {
    a.log
        .as_ref()
        .map(|path| {
            std::fs::OpenOptions::new()
                .create(true)
                .append(a.resume)
                .write(true)
                .truncate(!a.resume)
                .open(path)
                .with_context(|| format!("--log {}", path.display()))
        })
        .transpose()
}

/// `<out>.ckpt`.
pub fn checkpoint_path(out: &Path) -> PathBuf {
    let mut p = out.as_os_str().to_owned();
    p.push(".ckpt");
    PathBuf::from(p)
}

fn train_config(a: &TrainArgs) -> Result<TrainConfig> {
    let mut config = match &a.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("--config {}", path.display()))?;
            let mut v: serde_json::Value =
                serde_json::from_str(&text).with_context(|| format!("--config {}: not valid JSON", path.display()))?;
            if let Some(m) = v.as_object_mut() {
                m.entry("preset").or_insert_with(|| a.preset.clone().into());
            }
            TrainConfig::from_task_json(&v.to_string(), &format!("--config {}", path.display()))
                .map_err(anyhow::Error::msg)?
                .0
        }
        None => TrainConfig::preset(&a.preset).context("--preset: unknown preset")?,
    };
    if let Some(o) = a.optimizer {
        config.optimizer.kind = match o {
            OptimizerArg::Sgd => OptimizerKind::Sgd,
            OptimizerArg::Adam => OptimizerKind::Adam,
        };
    }
    if let Some(lr) = a.lr {
        config.optimizer.learning_rate = lr;
    }
    if let Some(h) = &a.hidden {
        config.net.hidden = h.clone();
    }
    if let Some(n) = a.episodes_per_epoch {
        config.episodes_per_epoch = n;
    }
    config.targets.max_epochs = a
        .max_epochs
        .unwrap_or(switchpush_core::learn::Targets::default().max_epochs);
    config.validate()?;
    Ok(config)
}

pub(crate) fn bar(len: u64) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{bar:24} epoch {pos}/{len} {msg} [{elapsed_precise}, ETA {eta}]")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    pb
}

fn message(m: &EpochMetrics) -> String {
    let loss = m.mean_loss.map_or("-".to_string(), |l| format!("{l:.3}"));
    let mut s = format!(
        "success {:.2} ε {:.2} loss {loss} decisions {:.1}",
        m.train_success, m.epsilon, m.mean_decisions
    );
    if let Some(e) = m.eval.or(m.screen) {
        s.push_str(&format!(" eval {}/{}", e.successes, e.planned));
    }
    if let Some(e) = m.confirm {
        s.push_str(&format!(" confirm {}/{}", e.successes, e.planned));
    }
    s
}

/// The command line's side of the training loop: a checkpoint next to
/// `--out`, a `--log` line and the progress bar after every epoch.
struct Hooks<'a> {
    ckpt: &'a Path,
    log: Option<std::fs::File>,
    pb: ProgressBar,
}

impl LoopHooks for Hooks<'_> {
    type Error = anyhow::Error;

    fn epoch_done(&mut self, trainer: &Trainer, m: &EpochMetrics) -> Result<()> {
        trainer.save_checkpoint(self.ckpt)?;
        if let Some(f) = self.log.as_mut() {
            writeln!(f, "{}", serde_json::to_string(m)?).context("--log: writing")?;
        }
        self.pb.set_message(message(m));
        self.pb.set_position(m.epoch as u64);
        Ok(())
    }

    fn epochs_finished(&mut self, _: &Trainer) -> Result<()> {
        self.pb.finish_and_clear();
        Ok(())
    }
}

pub fn run(a: TrainArgs) -> Result<()> {
    if a.exec.ddpg_her() {
        return super::train_ddpg::run(&a);
    }
    let object = args::load_object(&a.object)?;
    let mut exec = a.exec.config()?;
    if a.randomize {
        exec.sim.randomization = switchpush_core::sim::Randomization::DOMAIN;
        exec.sim.noise = switchpush_core::sim::PoseNoise::MOCAP;
    }
    let config = train_config(&a)?;
    if a.epochs == Some(0) {
        bail!("--epochs: must be at least 1");
    }
    let ckpt = checkpoint_path(&a.out);
    let mut trainer = if a.resume {
        let t = Trainer::resume(&ckpt, object).with_context(|| "--resume")?;
        if t.seed() != a.seed {
            bail!("--seed: the checkpoint's run has seed {}, not {}", t.seed(), a.seed);
        }
        if t.executor().config() != &exec {
            bail!("--method/--cone/--planar/--mu-c/--pusher-speed: differ from the checkpoint's run");
        }
        // The hard cap may change on resume; nothing else may.
        let mut want = config.clone();
        want.targets.max_epochs = t.config().targets.max_epochs;
        if t.config() != &want {
            bail!("--optimizer/--lr/--hidden/--episodes-per-epoch/--config: differ from the checkpoint's run");
        }
        t
    } else {
        Trainer::new(object, exec, config.clone(), a.seed)?
    };
    let fixed = a.epochs;
    let plan = LoopPlan {
        epochs: fixed,
        max_epochs: Some(config.targets.max_epochs),
        eval_episodes: a.eval_episodes,
        eval_seed: a.eval_seed,
    };
    let cap = plan.cap(&trainer);
    let log = open_log(&a)?;
    let pb = bar(cap as u64);
    pb.set_position(trainer.epoch().min(cap) as u64);
    let mut hooks = Hooks { ckpt: &ckpt, log, pb };
    let out = match train_loop(&mut trainer, &plan, &mut hooks)? {
        LoopEnd::Finished(out) => out,
        LoopEnd::Cancelled => bail!("training was cancelled"),
    };
    let (final_eval, model, kept) = (out.final_eval, out.model, out.kept_epoch);
    model.save(&a.out)?;
    let decision_us = decision_time_us(&trainer)?;
    let p = trainer.progress();
    let met = out.targets_met;
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&json!({
                "object": trainer.executor().object().name(),
                "method": trainer.executor().config().method,
                "seed": a.seed,
                "optimizer": trainer.config().optimizer.kind,
                "learning_rate": trainer.config().optimizer.learning_rate,
                "epochs": trainer.epoch(),
                "train_target_epoch": p.train_target_epoch,
                "train_target_wall_s": p.train_target_wall_s,
                "targets_met_epoch": p.targets_met_epoch,
                "kept_epoch": kept.unwrap_or(trainer.epoch()),
                "wall_s": model.metrics.wall_s,
                "env_s": trainer.metrics().iter().map(|m| m.env_s).sum::<f64>(),
                "net_s": trainer.metrics().iter().map(|m| m.net_s).sum::<f64>(),
                "eval_s": trainer.metrics().iter().map(|m| m.eval_s).sum::<f64>(),
                "updates": trainer.updates(),
                "decision_us": decision_us,
                "final_eval": final_eval,
                "model": a.out.display().to_string(),
                "checkpoint": ckpt.display().to_string(),
            }))?
        );
    } else {
        let first = match (p.train_target_epoch, p.train_target_wall_s) {
            (Some(e), Some(w)) => format!("training success ≥ 0.75 first at epoch {e} ({w:.1} s)"),
            _ => "training success never reached 0.75".to_string(),
        };
        let targets = if fixed.is_some() {
            String::new()
        } else if met {
            format!("; targets met at epoch {}", p.targets_met_epoch.unwrap_or(0))
        } else {
            match kept {
                Some(e) => format!(
                    "; targets NOT met within {cap} epochs: the model is epoch {e}'s, the best on a held-out evaluation"
                ),
                None => format!("; targets NOT met within {cap} epochs"),
            }
        };
        let eval = final_eval.map_or(String::new(), |e| {
            format!(
                "; evaluation success {:.3} over {} (seed {}), decisions {:.1}",
                e.success_rate, e.episodes, e.seed, e.decisions_mean
            )
        });
        println!(
            "{}: {} epochs, {first}{targets}{eval}; {:.1} s; model {}",
            trainer.executor().object().name(),
            trainer.epoch(),
            model.metrics.wall_s,
            a.out.display()
        );
    }
    Ok(())
}
