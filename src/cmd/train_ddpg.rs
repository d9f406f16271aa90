//! `switchpush train --method ddpg-her`: the paper's baseline, DDPG with
//! hindsight experience replay (`switchpush_core::learn::ddpg`).
//!
//! The flags are `train`'s: `--config FILE` is a JSON of `DdpgConfig`'s
//! keys, `--preset paper` the OpenAI baselines settings the paper used,
//! `--hidden` the actor's and critic's widths, `--lr` both learning
//! rates. Without `--epochs` a run trains to the targets (a greedy test
//! ≥ 0.75, then held-out evaluations ≥ 0.9) within `--max-epochs`, and keeps
//! the best actor when the cap stops it. A checkpoint goes to
//! `<--out>.ckpt` every `CHECKPOINT_EVERY` (25) epochs and when the run
//! ends; `--resume` continues from it (to a higher `--max-epochs` or
//! `--epochs` too) and ends where an uninterrupted run would.

use super::train::TrainArgs;
use crate::args;
use anyhow::{Context, Result, bail};
use serde_json::json;
use std::io::Write;
use switchpush_core::learn::LoopPlan;
use switchpush_core::learn::ddpg::{CHECKPOINT_EVERY, DdpgConfig, DdpgEpochMetrics, DdpgTrainer, train_ddpg};

/// The DDPG-HER configuration the flags describe.
pub fn ddpg_config(a: &TrainArgs) -> Result<DdpgConfig> {
    // The file's keys over the preset's (`"preset"` in the file wins over
    // --preset), checked by the parser a train task's JSON goes through.
    let mut c = match &a.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("--config {}", path.display()))?;
            let mut v: serde_json::Value =
                serde_json::from_str(&text).with_context(|| format!("--config {}: not valid JSON", path.display()))?;
            let Some(m) = v.as_object_mut() else {
                bail!("--config {}: must be a JSON object", path.display());
            };
            m.entry("preset").or_insert_with(|| a.preset.clone().into());
            DdpgConfig::from_json(&v.to_string(), &format!("--config {}", path.display()))
                .map_err(anyhow::Error::msg)?
        }
        None => DdpgConfig::preset(&a.preset).context("--preset: unknown preset")?,
    };
    if a.optimizer.is_some() {
        bail!("--optimizer: DDPG-HER always uses Adam (as baselines); leave the flag out");
    }
    if a.episodes_per_epoch.is_some() {
        bail!(
            "--episodes-per-epoch: DDPG-HER's epoch is cycles of rollouts; set cycles_per_epoch and rollouts_per_cycle with --config"
        );
    }
    if let Some(lr) = a.lr {
        c.actor_lr = lr;
        c.critic_lr = lr;
    }
    if let Some(h) = &a.hidden {
        c.hidden = h.clone();
    }
    c.validate()?;
    Ok(c)
}

fn message(m: &DdpgEpochMetrics) -> String {
    let test = m.test_success.map_or("-".to_string(), |s| format!("{s:.2}"));
    let mut s = format!(
        "train {:.2} test {test} Q {} steps {:.0}",
        m.train_success,
        m.mean_q.map_or("-".to_string(), |q| format!("{q:.1}")),
        m.mean_steps
    );
    if let Some(e) = m.eval.or(m.screen) {
        s.push_str(&format!(" eval {}/{}", e.successes, e.planned));
    }
    if let Some(e) = m.confirm {
        s.push_str(&format!(" confirm {}/{}", e.successes, e.planned));
    }
    s
}

pub fn run(a: &TrainArgs) -> Result<()> {
    if a.epochs == Some(0) {
        bail!("--epochs: must be at least 1");
    }
    let object = args::load_object(&a.object)?;
    let mut exec = a.exec.config()?;
    if a.randomize {
        exec.sim.randomization = switchpush_core::sim::Randomization::DOMAIN;
        exec.sim.noise = switchpush_core::sim::PoseNoise::MOCAP;
    }
    let config = ddpg_config(a)?;
    let mut targets = DdpgTrainer::default_targets();
    if let Some(m) = a.max_epochs {
        targets.max_epochs = m;
    }
    let ckpt = super::train::checkpoint_path(&a.out);
    let mut trainer = if a.resume {
        let t = DdpgTrainer::resume(&ckpt, object, Some(targets))
            .with_context(|| format!("--resume {}", ckpt.display()))?;
        if t.seed() != a.seed {
            bail!("--seed: the checkpoint's run has seed {}, not {}", t.seed(), a.seed);
        }
        if t.executor().config() != &exec {
            bail!("--cone/--planar/--mu-c/--pusher-speed/--randomize: differ from the checkpoint's run");
        }
        if t.config() != &config {
            bail!("--preset/--lr/--hidden/--config: differ from the checkpoint's run");
        }
        t
    } else {
        DdpgTrainer::new(object, exec, config, targets, a.seed)?
    };
    let plan = LoopPlan {
        epochs: a.epochs,
        max_epochs: Some(targets.max_epochs),
        eval_episodes: a.eval_episodes,
        eval_seed: a.eval_seed,
    };
    let cap = a.epochs.unwrap_or(targets.max_epochs);
    let mut log = super::train::open_log(a)?;
    let pb = super::train::bar(cap as u64);
    let out = train_ddpg(&mut trainer, &plan, &mut |t, m: &DdpgEpochMetrics| -> Result<()> {
        if let Some(f) = log.as_mut() {
            writeln!(f, "{}", serde_json::to_string(m)?).context("--log: writing")?;
        }
        if m.epoch.is_multiple_of(CHECKPOINT_EVERY) {
            t.save_checkpoint(&ckpt)
                .with_context(|| format!("writing the checkpoint {}", ckpt.display()))?;
        }
        pb.set_message(message(m));
        pb.set_position(m.epoch as u64);
        Ok(())
    })?;
    pb.finish_and_clear();
    let Some(out) = out else {
        bail!("training was cancelled");
    };
    out.model.save(&a.out)?;
    trainer
        .save_checkpoint(&ckpt)
        .with_context(|| format!("writing the checkpoint {}", ckpt.display()))?;
    let p = trainer.progress();
    if a.json {
        println!(
            "{}",
            serde_json::to_string(&json!({
                "object": trainer.executor().object().name(),
                "method": "ddpg-her",
                "seed": a.seed,
                "epochs": trainer.epoch(),
                "test_target_epoch": p.test_target_epoch,
                "targets_met_epoch": p.targets_met_epoch,
                "kept_epoch": trainer.kept_epoch(),
                "outcome": out.outcome,
                "wall_s": out.model.metrics.wall_s,
                "env_steps": out.model.metrics.env_steps,
                "updates": out.model.metrics.updates,
                "final_eval": out.final_eval,
                "model": a.out.display().to_string(),
            }))?
        );
    } else {
        let eval = out.final_eval.map_or(String::new(), |e| {
            format!(
                "; evaluation success {:.3} over {} (seed {}), steps {:.1}",
                e.success_rate, e.episodes, e.seed, e.decisions_mean
            )
        });
        println!(
            "{} (ddpg-her): {} epochs, {}{eval}; {:.1} s; model {}",
            trainer.executor().object().name(),
            trainer.epoch(),
            out.outcome,
            out.model.metrics.wall_s,
            a.out.display()
        );
    }
    Ok(())
}
