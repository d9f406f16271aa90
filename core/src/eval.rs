//! Evaluation over random starts (the paper's "Testing Details": 120 tests
//! per object, thresholds 0.015 m and 0.0436 rad, at most 70 decisions).
//!
//! Start poses are drawn uniformly: positions in the workspace shrunk by
//! [`EvalConfig::start_margin`] on every side (so the footprint starts on
//! the table; 0.05 m by default, the objects' half size), angles in
//! (−π, π]. Each episode gets its own simulator seed; everything follows from
//! [`EvalConfig::seed`].

use crate::executor::{Episode, ExecError, Executor, Selector};
use crate::geometry::Pose;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// The paper's three canonical cases (Sec. 4.4), each to (0, 0, 0):
/// position (0.1, 0.1, 0), angle (0, 0, −π/2) and combined
/// (−0.1, 0.1, −3π/4), as (name, start pose).
pub const CANONICAL_CASES: [(&str, [f64; 3]); 3] = [
    ("position", [0.1, 0.1, 0.0]),
    ("angle", [0.0, 0.0, -std::f64::consts::FRAC_PI_2]),
    ("combined", [-0.1, 0.1, -3.0 * std::f64::consts::FRAC_PI_4]),
];

/// What to evaluate over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalConfig {
    /// Number of test episodes ("each test is conducted 120 times").
    pub episodes: usize,
    pub seed: u64,
    /// The goal pose of every episode.
    pub goal: Pose,
    /// Starts keep this far inside the workspace (m).
    pub start_margin: f64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            episodes: 120,
            seed: 0,
            goal: Pose::default(),
            start_margin: 0.05,
        }
    }
}

/// Mean of a metric.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Mean {
    pub mean: f64,
}

/// Mean and 90th percentile (nearest rank) of a metric.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeanP90 {
    pub mean: f64,
    pub p90: f64,
}

/// The summary `switchpush eval --json` prints. Means are over all
/// episodes, failures included.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalSummary {
    pub episodes: usize,
    pub success_rate: f64,
    pub decisions: MeanP90,
    pub path_length: Mean,
    pub angle_path: Mean,
    pub switches: Mean,
    pub sim_time_s: Mean,
    pub wall_time_s: Mean,
    /// Episodes that ended with the object out of the workspace.
    pub out_of_workspace: usize,
}

/// One evaluated episode, without its trajectory.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalEpisode {
    pub start: [f64; 3],
    pub seed: u64,
    pub success: bool,
    pub out_of_workspace: bool,
    pub decisions: usize,
    pub switches: usize,
    pub path_length: f64,
    pub angle_path: f64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
}

/// The start poses and simulator seeds of an evaluation, deterministic in
/// `config.seed`.
pub fn starts(exec: &Executor, config: &EvalConfig) -> Vec<(Pose, u64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    rng.set_stream(11);
    let ws = exec.config().sim.workspace;
    let m = config.start_margin.max(0.0);
    let (lo_x, hi_x) = (ws.min[0] + m, (ws.max[0] - m).max(ws.min[0] + m));
    let (lo_y, hi_y) = (ws.min[1] + m, (ws.max[1] - m).max(ws.min[1] + m));
    (0..config.episodes)
        .map(|_| {
            let x = if hi_x > lo_x {
                rng.random_range(lo_x..hi_x)
            } else {
                lo_x
            };
            let y = if hi_y > lo_y {
                rng.random_range(lo_y..hi_y)
            } else {
                lo_y
            };
            let t = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            (Pose::new(x, y, t), rng.random::<u64>())
        })
        .collect()
}

/// Runs `config.episodes` episodes, each with a selector made for it by
/// `make_selector(episode_seed)`.
pub fn evaluate(
    exec: &Executor,
    config: &EvalConfig,
    make_selector: &mut dyn FnMut(u64) -> Box<dyn Selector>,
) -> Result<(EvalSummary, Vec<EvalEpisode>), ExecError> {
    let mut out = Vec::with_capacity(config.episodes);
    for (start, seed) in starts(exec, config) {
        let mut selector = make_selector(seed);
        let run = exec.start(start, config.goal, seed, false)?;
        let e = exec.run_to_end(run, selector.as_mut())?;
        out.push(EvalEpisode::of(start, seed, &e));
    }
    Ok((summarise(&out), out))
}

impl EvalEpisode {
    /// The evaluation record of an episode played from `start` with `seed`.
    pub fn of(start: Pose, seed: u64, e: &Episode) -> EvalEpisode {
        EvalEpisode {
            start: start.as_array(),
            seed,
            success: e.success,
            out_of_workspace: e.end == crate::executor::EpisodeEnd::OutOfWorkspace,
            decisions: e.decisions,
            switches: e.switches,
            path_length: e.path_length,
            angle_path: e.angle_path,
            sim_time_s: e.sim_time_s,
            wall_time_s: e.wall_time_s,
        }
    }
}

/// Summary statistics of evaluated episodes.
pub fn summarise(eps: &[EvalEpisode]) -> EvalSummary {
    let n = eps.len().max(1) as f64;
    let mean = |f: &dyn Fn(&EvalEpisode) -> f64| Mean {
        mean: eps.iter().map(f).sum::<f64>() / n,
    };
    let mut decisions: Vec<usize> = eps.iter().map(|e| e.decisions).collect();
    decisions.sort_unstable();
    let p90 = if decisions.is_empty() {
        0.0
    } else {
        let rank = ((0.9 * decisions.len() as f64).ceil() as usize).clamp(1, decisions.len());
        decisions[rank - 1] as f64
    };
    EvalSummary {
        episodes: eps.len(),
        success_rate: eps.iter().filter(|e| e.success).count() as f64 / n,
        decisions: MeanP90 {
            mean: decisions.iter().sum::<usize>() as f64 / n,
            p90,
        },
        path_length: mean(&|e| e.path_length),
        angle_path: mean(&|e| e.angle_path),
        switches: mean(&|e| e.switches as f64),
        sim_time_s: mean(&|e| e.sim_time_s),
        wall_time_s: mean(&|e| e.wall_time_s),
        out_of_workspace: eps.iter().filter(|e| e.out_of_workspace).count(),
    }
}
