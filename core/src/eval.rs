//! Evaluation over random starts (the paper's "Testing Details": 120 tests
//! per object, thresholds 0.015 m and 0.0436 rad, at most 70 decisions).
//!
//! Start poses are drawn uniformly (positions in the workspace shrunk by
//! [`EvalConfig::start_margin`], angles in (−π, π]) among the poses an
//! episode can start from: the whole footprint on the table and every push
//! point's approach inside the workspace ([`Executor::start_is_reachable`];
//! the paper does not say where its test starts lie). Each episode gets its
//! own simulator seed; everything follows from [`EvalConfig::seed`].

use crate::executor::{Episode, EpisodeEnd, ExecError, Executor, Selector};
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
    /// Start centres keep this far inside the workspace (m), on top of
    /// the reachability every start has.
    pub start_margin: f64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            episodes: 120,
            seed: 0,
            goal: Pose::default(),
            start_margin: 0.0,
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
    /// Episodes that used up the decisions (a stalled loop would end so).
    pub decision_limit: usize,
    /// Episodes the executor aborted (no feasible point), with their reasons
    /// in the episodes.
    pub aborted: usize,
}

/// One evaluated episode, without its trajectory.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalEpisode {
    pub start: [f64; 3],
    pub seed: u64,
    pub success: bool,
    pub end: EpisodeEnd,
    /// Why an aborted episode was aborted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub abort_reason: Option<String>,
    pub out_of_workspace: bool,
    pub decisions: usize,
    pub switches: usize,
    pub path_length: f64,
    pub angle_path: f64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
}

/// Attempts at drawing a start before [`draw_start`] gives up.
const START_ATTEMPTS: usize = 10_000;

/// A random start pose: the centre uniform in the workspace shrunk by
/// `margin`, θ uniform in (−π, π], drawn again until
/// [`Executor::start_is_reachable`] accepts it (the footprint on the table,
/// every push point's approach inside the workspace). Deterministic in the
/// state of `rng`.
pub fn draw_start(exec: &Executor, margin: f64, rng: &mut ChaCha8Rng) -> Result<Pose, ExecError> {
    let ws = exec.config().sim.workspace;
    let m = margin.max(0.0);
    let coord = |lo: f64, hi: f64, rng: &mut ChaCha8Rng| {
        let (a, b) = (lo + m, hi - m);
        if b > a { rng.random_range(a..b) } else { (lo + hi) / 2.0 }
    };
    for _ in 0..START_ATTEMPTS {
        let x = coord(ws.min[0], ws.max[0], rng);
        let y = coord(ws.min[1], ws.max[1], rng);
        let t = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let pose = Pose::new(x, y, t);
        if exec.start_is_reachable(pose) {
            return Ok(pose);
        }
    }
    Err(ExecError::BadConfig {
        field: "workspace",
        message: format!(
            "no start in {START_ATTEMPTS} random poses had {} on the table with every push point's approach \
             inside the workspace [{}, {}] x [{}, {}]; the table is too small for the object",
            exec.object().name(),
            ws.min[0],
            ws.max[0],
            ws.min[1],
            ws.max[1]
        ),
    })
}

/// The start poses and simulator seeds of an evaluation, deterministic in
/// `config.seed` (each start from [`draw_start`]).
pub fn starts(exec: &Executor, config: &EvalConfig) -> Result<Vec<(Pose, u64)>, ExecError> {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    rng.set_stream(11);
    (0..config.episodes)
        .map(|_| Ok((draw_start(exec, config.start_margin, &mut rng)?, rng.random::<u64>())))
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
    for (start, seed) in starts(exec, config)? {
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
            end: e.end,
            abort_reason: e.abort_reason.clone(),
            out_of_workspace: e.end == EpisodeEnd::OutOfWorkspace,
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
        decision_limit: eps.iter().filter(|e| e.end == EpisodeEnd::DecisionLimit).count(),
        aborted: eps.iter().filter(|e| e.end == EpisodeEnd::Aborted).count(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::executor::ExecConfig;
    use crate::object::Object;
    use crate::sim::Workspace;

    fn exec(object: &str, half: f64) -> Executor {
        let mut config = ExecConfig::default();
        config.sim.workspace = Workspace {
            min: [-half, -half],
            max: [half, half],
        };
        Executor::new(Object::builtin(object).unwrap(), config).unwrap()
    }

    #[test]
    fn starts_put_the_footprint_on_the_table_and_every_approach_in_reach() {
        for object in ["T", "L", "triangle", "trapezoid"] {
            let exec = exec(object, 0.25);
            let config = EvalConfig {
                episodes: 200,
                seed: 3,
                ..EvalConfig::default()
            };
            let starts = starts(&exec, &config).unwrap();
            assert_eq!(
                starts,
                super::starts(&exec, &config).unwrap(),
                "deterministic in the seed"
            );
            let ws = exec.config().sim.workspace;
            let r = exec.object().pusher_radius() + exec.config().approach_clearance;
            let mut near_edge = 0;
            for (pose, _) in &starts {
                for v in exec.object().polygon().vertices() {
                    let w = pose.to_world(*v);
                    assert!(
                        ws.contains(w.x, w.y),
                        "{object}: vertex {w:?} of a start {pose:?} is off the table"
                    );
                }
                for pp in exec.object().push_points() {
                    let a = pose.to_world(pp.position - pp.normal * r);
                    assert!(
                        ws.contains(a.x, a.y),
                        "{object}: approach {a:?} from {pose:?} out of reach"
                    );
                }
                near_edge += usize::from(pose.x.abs().max(pose.y.abs()) > 0.12);
            }
            // Not a shrunken box: starts still reach towards the edges.
            assert!(near_edge > 10, "{object}: only {near_edge} of 200 starts beyond 0.12 m");
        }
    }

    #[test]
    fn a_table_too_small_for_the_object_is_an_error_naming_the_workspace() {
        let exec = exec("T", 0.06);
        let e = starts(&exec, &EvalConfig::default()).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("workspace: no start in 10000 random poses had T on the table"),
            "{e}"
        );
    }
}
