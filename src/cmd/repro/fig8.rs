//! Fig. 8: training curves of SP-MPC, SP-PP and DDPG-HER.
//!
//! Every run trains for a fixed number of epochs (the paper's x axis,
//! "training steps", is epochs: Sec. 4.3 trains "for 1000 epochs"), and
//! after every epoch its greedy policy is evaluated on the same held-out
//! starts (`eval::starts` with the plan's curve seed) for every method and
//! seed: the curve's y. Training time excludes those evaluations (and
//! DDPG-HER's own per-epoch test is off), so the wall-time axis is the
//! time spent learning.

use super::{Method, Plan, read_json, write_json, write_text};
use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use switchpush_core::eval::{self, EvalConfig};
use switchpush_core::executor::{ExecConfig, Executor};
use switchpush_core::learn::ddpg::{self, DdpgConfig, DdpgTrainer, parallel_map};
use switchpush_core::learn::{TrainConfig, Trainer};
use switchpush_core::{Object, Pose};

/// One point of a run's curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub epoch: usize,
    /// Control steps (DQN: rounds) of training so far.
    pub env_steps: u64,
    /// Training wall time so far (s), evaluations excluded.
    pub train_wall_s: f64,
    /// The epoch's own success (with exploration).
    pub train_success: f64,
    /// Greedy success on the held-out starts.
    pub eval_success: f64,
}

/// One finished training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    pub object: String,
    pub method: Method,
    pub seed: u64,
    pub curve: Vec<CurvePoint>,
    /// The model of the epoch with the best held-out success (the later of
    /// equals), relative to the output directory.
    pub model: String,
    pub model_epoch: usize,
}

impl RunRecord {
    /// The first curve point at or over `level`.
    pub fn first_at(&self, level: f64) -> Option<&CurvePoint> {
        self.curve.iter().find(|p| p.eval_success >= level - 1e-12)
    }

    pub fn train_wall_s(&self) -> f64 {
        self.curve.last().map_or(0.0, |p| p.train_wall_s)
    }
}

pub fn key(object: &str, method: Method, seed: u64) -> String {
    format!("{object}-{}-s{seed}", method.key())
}

pub fn exec_for(method: Method) -> ExecConfig {
    ExecConfig {
        method: match method {
            Method::SpPp => switchpush_core::executor::Method::SpPp,
            _ => switchpush_core::executor::Method::SpMpc,
        },
        ..ExecConfig::default()
    }
}

/// The DDPG-HER settings repro trains with: the defaults, with the
/// per-epoch test off (the curve's evaluation replaces it).
pub fn ddpg_config(plan: &Plan) -> DdpgConfig {
    DdpgConfig {
        test_episodes: 0,
        rollout_threads: plan.threads,
        ..DdpgConfig::default()
    }
}

fn curve_starts(exec: &Executor, plan: &Plan) -> Result<Vec<(Pose, u64)>> {
    Ok(eval::starts(
        exec,
        &EvalConfig {
            episodes: plan.curve_episodes,
            seed: plan.curve_seed,
            goal: Pose::default(),
            ..EvalConfig::default()
        },
    )?)
}

/// Trains one run, or reads it back if `dir` holds it.
pub fn train_run(
    plan: &Plan,
    dir: &Path,
    object: &str,
    method: Method,
    seed: u64,
    pb: &ProgressBar,
) -> Result<RunRecord> {
    let k = key(object, method, seed);
    let path = dir.join("fig8").join("runs").join(format!("{k}.json"));
    if let Some(r) = read_json::<RunRecord>(&path)? {
        pb.inc(epochs_of(plan, method) as u64);
        return Ok(r);
    }
    let obj = Object::builtin(object)?;
    let model_rel = format!("models/{k}.json");
    let mut trainer: Box<dyn CurveTrainer> = match method {
        Method::DdpgHer => Box::new(DdpgTrainer::new(
            obj,
            exec_for(method),
            ddpg_config(plan),
            DdpgTrainer::default_targets(),
            seed,
        )?),
        Method::SpMpc | Method::SpPp => Box::new(Trainer::new(obj, exec_for(method), TrainConfig::default(), seed)?),
    };
    let starts = curve_starts(trainer.exec(), plan)?;
    let mut curve: Vec<CurvePoint> = Vec::new();
    let (mut best, mut best_epoch, mut wall) = (-1.0f64, 0usize, 0.0);
    for _ in 0..epochs_of(plan, method) {
        let (epoch, env_steps, train_s, train_success) = trainer.epoch()?;
        wall += train_s;
        let ok = trainer.held_out(&starts, plan.threads)?;
        let eval_success = ok.iter().filter(|&&b| b).count() as f64 / ok.len().max(1) as f64;
        if eval_success >= best {
            best = eval_success;
            best_epoch = epoch;
            trainer.save(&dir.join(&model_rel))?;
        }
        pb.set_message(format!("{k}: epoch {epoch} held-out {eval_success:.2}"));
        pb.inc(1);
        curve.push(CurvePoint {
            epoch,
            env_steps,
            train_wall_s: wall,
            train_success,
            eval_success,
        });
    }
    let r = RunRecord {
        object: object.to_string(),
        method,
        seed,
        curve,
        model: model_rel,
        model_epoch: best_epoch,
    };
    write_json(&path, &r)?;
    Ok(r)
}

/// What a curve needs of a trainer, DQN or DDPG-HER.
trait CurveTrainer {
    fn exec(&self) -> &Executor;
    /// One training epoch: its number, the control steps so far, its
    /// training time (s, evaluations excluded) and its own success.
    fn epoch(&mut self) -> Result<(usize, u64, f64, f64)>;
    /// Greedy success on each held-out start.
    fn held_out(&self, starts: &[(Pose, u64)], threads: usize) -> Result<Vec<bool>>;
    fn save(&self, path: &Path) -> Result<()>;
}

impl CurveTrainer for Trainer {
    fn exec(&self) -> &Executor {
        self.executor()
    }

    fn epoch(&mut self) -> Result<(usize, u64, f64, f64)> {
        let m = self.train_epoch(false)?;
        Ok((m.epoch, m.env_steps, m.wall_s - m.eval_s, m.train_success))
    }

    fn held_out(&self, starts: &[(Pose, u64)], threads: usize) -> Result<Vec<bool>> {
        let policy = self.policy()?;
        let exec = self.executor();
        Ok(parallel_map(starts, threads, |&(s, sim_seed)| {
            let mut p = policy.clone();
            exec.start(s, Pose::default(), sim_seed, false)
                .and_then(|run| exec.run_to_end(run, &mut p))
                .map(|e| e.success)
        })
        .into_iter()
        .collect::<Result<Vec<bool>, _>>()?)
    }

    fn save(&self, path: &Path) -> Result<()> {
        Ok(self.model_file(None)?.save(path)?)
    }
}

impl CurveTrainer for DdpgTrainer {
    fn exec(&self) -> &Executor {
        self.executor()
    }

    fn epoch(&mut self) -> Result<(usize, u64, f64, f64)> {
        let m = self.train_epoch(false)?;
        Ok((m.epoch, m.env_steps, m.wall_s - m.test_s - m.eval_s, m.train_success))
    }

    fn held_out(&self, starts: &[(Pose, u64)], threads: usize) -> Result<Vec<bool>> {
        let policy = self.policy();
        let exec = self.executor();
        Ok(parallel_map(starts, threads, |&(s, sim_seed)| {
            ddpg::simulate_episode(exec, &policy, s, Pose::default(), sim_seed, false).map(|e| e.success)
        })
        .into_iter()
        .collect::<Result<Vec<bool>, _>>()?)
    }

    fn save(&self, path: &Path) -> Result<()> {
        Ok(self.model_file(None).save(path)?)
    }
}

fn epochs_of(plan: &Plan, method: Method) -> usize {
    match method {
        Method::DdpgHer => plan.ddpg_epochs,
        _ => plan.dqn_epochs,
    }
}

pub fn bar(len: u64) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{bar:24} {pos}/{len} {msg} [{elapsed_precise}, ETA {eta}]")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    pb
}

/// Every run of the plan (training what is missing), then the CSV and the
/// plots. The runs train side by side, as many at a time as the plan has
/// threads, each on one thread (a run's updates keep one core busy, and
/// its results do not depend on its threads), DDPG-HER's long runs first.
pub fn run(plan: &Plan, dir: &Path) -> Result<Vec<RunRecord>> {
    let total: usize =
        plan.objects.len() * plan.seeds.len() * Method::ALL.iter().map(|&m| epochs_of(plan, m)).sum::<usize>();
    let pb = bar(total as u64);
    let mut jobs = Vec::new();
    for object in &plan.objects {
        for &method in &Method::ALL {
            for &seed in &plan.seeds {
                jobs.push((object.as_str(), method, seed));
            }
        }
    }
    let mut order: Vec<usize> = (0..jobs.len()).collect();
    order.sort_by_key(|&i| jobs[i].1 != Method::DdpgHer);
    let one = Plan {
        threads: 1,
        ..plan.clone()
    };
    let runs = side_by_side(&jobs, &order, plan.threads, |&(object, method, seed)| {
        train_run(&one, dir, object, method, seed, &pb)
            .with_context(|| format!("fig8 run {}", key(object, method, seed)))
    })
    .into_iter()
    .collect::<Result<Vec<_>>>()?;
    pb.finish_and_clear();
    write_figures(plan, dir, &runs)?;
    println!("fig8: {} runs; curves in {}", runs.len(), dir.join("fig8").display());
    Ok(runs)
}

/// Runs `f` on every job, `threads` at a time, taking them in `order`
/// (indices into `jobs`); the results in job order. After an error no
/// further job starts, and the error is among the results.
fn side_by_side<J: Sync, R: Send>(
    jobs: &[J],
    order: &[usize],
    threads: usize,
    f: impl Fn(&J) -> Result<R> + Sync,
) -> Vec<Result<R>> {
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let slots: Vec<Mutex<Option<Result<R>>>> = jobs.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..threads.clamp(1, jobs.len().max(1)) {
            s.spawn(|| {
                while !failed.load(Ordering::Relaxed) {
                    let Some(&i) = order.get(next.fetch_add(1, Ordering::Relaxed)) else {
                        break;
                    };
                    let r = f(&jobs[i]);
                    if r.is_err() {
                        failed.store(true, Ordering::Relaxed);
                    }
                    *slots[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
                }
            });
        }
    });
    slots
        .into_iter()
        .filter_map(|m| m.into_inner().unwrap_or_else(|p| p.into_inner()))
        .collect()
}

/// Mean, low and high over seeds of the curves' y at each epoch, with x
/// from `x` (the seeds' mean).
fn band(runs: &[&RunRecord], x: impl Fn(&CurvePoint) -> f64) -> Vec<(f64, f64, f64, f64)> {
    let n = runs.iter().map(|r| r.curve.len()).min().unwrap_or(0);
    (0..n)
        .map(|i| {
            let ys: Vec<f64> = runs.iter().map(|r| r.curve[i].eval_success).collect();
            let xs: f64 = runs.iter().map(|r| x(&r.curve[i])).sum::<f64>() / runs.len() as f64;
            let mean = ys.iter().sum::<f64>() / ys.len() as f64;
            let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (xs, mean, lo, hi)
        })
        .collect()
}

fn write_figures(plan: &Plan, dir: &Path, runs: &[RunRecord]) -> Result<()> {
    let mut csv = String::from("object,method,seed,epoch,env_steps,train_wall_s,train_success,eval_success\n");
    for r in runs {
        for p in &r.curve {
            csv.push_str(&format!(
                "{},{},{},{},{},{:.3},{:.4},{:.4}\n",
                r.object,
                r.method.key(),
                r.seed,
                p.epoch,
                p.env_steps,
                p.train_wall_s,
                p.train_success,
                p.eval_success
            ));
        }
    }
    write_text(&dir.join("fig8").join("curves.csv"), &csv)?;
    for object in &plan.objects {
        for (axis, label, file) in [
            (0, "training epoch (the paper's training step)", "epochs"),
            (1, "training wall time (s)", "time"),
        ] {
            let curves: Vec<switchpush_viz::Curve> = Method::ALL
                .iter()
                .filter_map(|&m| {
                    let rs: Vec<&RunRecord> = runs.iter().filter(|r| &r.object == object && r.method == m).collect();
                    (!rs.is_empty()).then(|| switchpush_viz::Curve {
                        name: m.label().to_string(),
                        points: if axis == 0 {
                            band(&rs, |p| p.epoch as f64)
                        } else {
                            band(&rs, |p| p.train_wall_s)
                        },
                    })
                })
                .collect();
            let svg = switchpush_viz::curves_svg(
                &format!(
                    "{object}: held-out success ({} seeds: mean, min, max)",
                    plan.seeds.len()
                ),
                label,
                "greedy success on held-out starts",
                &curves,
            )?;
            write_text(&dir.join("fig8").join(format!("{object}-{file}.svg")), &svg)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn side_by_side_keeps_job_order_and_starts_nothing_after_an_error() {
        let jobs: Vec<u64> = (0..7).collect();
        let order: Vec<usize> = (0..7).rev().collect();
        let out = side_by_side(&jobs, &order, 2, |&j| Ok(j * 10));
        let out = out.into_iter().collect::<Result<Vec<_>>>().unwrap();
        assert_eq!(out, vec![0, 10, 20, 30, 40, 50, 60]);
        // One at a time, in `order` (6, 5, 4, ...): job 4 fails, so 3 ran.
        let ran = AtomicUsize::new(0);
        let out = side_by_side(&jobs, &order, 1, |&j| {
            ran.fetch_add(1, Ordering::Relaxed);
            if j == 4 {
                anyhow::bail!("job 4 failed");
            }
            Ok(j)
        });
        assert_eq!((ran.load(Ordering::Relaxed), out.len()), (3, 3));
        let e = out.into_iter().collect::<Result<Vec<_>>>().unwrap_err();
        assert_eq!(e.to_string(), "job 4 failed");
    }
}
