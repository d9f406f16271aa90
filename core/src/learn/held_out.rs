//! The stopping rule's held-out evaluations ([`crate::learn`], "Stopping
//! rule"): the record of a greedy evaluation on held-out starts, the
//! record of a full evaluation (the `eval` command's numbers), and the
//! screen-then-full check after an epoch that DQN and DDPG-HER share.

use super::{LearnError, Targets};
use crate::eval;
use serde::{Deserialize, Serialize};

/// A greedy evaluation of the current policy on held-out starts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolicyEval {
    /// `eval::starts` seed.
    pub seed: u64,
    /// Episodes planned and run (fewer when it stopped early).
    pub planned: usize,
    pub episodes: usize,
    pub successes: usize,
    /// Successes over the episodes planned.
    pub success_rate: f64,
    /// Stopped early: more failures than the target allows.
    pub aborted: bool,
    pub mean_decisions: f64,
}

/// The full evaluation summary (the `eval` command's numbers) of a policy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    pub seed: u64,
    pub episodes: usize,
    pub success_rate: f64,
    pub decisions_mean: f64,
    pub decisions_p90: f64,
    pub path_length_mean: f64,
    pub angle_path_mean: f64,
    pub switches_mean: f64,
    pub sim_time_s_mean: f64,
    pub out_of_workspace: usize,
}

impl EvalRecord {
    /// The record of an evaluation's summary.
    pub fn of(seed: u64, s: &eval::EvalSummary) -> EvalRecord {
        EvalRecord {
            seed,
            episodes: s.episodes,
            success_rate: s.success_rate,
            decisions_mean: s.decisions.mean,
            decisions_p90: s.decisions.p90,
            path_length_mean: s.path_length.mean,
            angle_path_mean: s.angle_path.mean,
            switches_mean: s.switches.mean,
            sim_time_s_mean: s.sim_time_s.mean,
            out_of_workspace: s.out_of_workspace,
        }
    }
}

/// The stopping rule's held-out evaluations after an epoch (module docs,
/// "Stopping rule"): the screen on `seed + eval_seed_offset` with at most
/// `⌊(1 − eval_success) · n⌋` failures, then, if it passed, the full
/// evaluation on `seed + 2 · eval_seed_offset`; `evaluate(episodes, seed,
/// max_failures)` runs one. Returns the screen, the full evaluation and
/// whether the full one met `stop_success`. DQN and DDPG-HER share it.
pub(crate) fn held_out_checks(
    t: &Targets,
    seed: u64,
    mut evaluate: impl FnMut(usize, u64, Option<usize>) -> Result<PolicyEval, LearnError>,
) -> Result<(Option<PolicyEval>, Option<PolicyEval>, bool), LearnError> {
    let allowed = |rate: f64, k: usize| ((1.0 - rate) * k as f64 + 1e-9).floor() as usize;
    let pass = |e: &PolicyEval, rate: f64| !e.aborted && e.success_rate >= rate;
    let screen = if t.screen_episodes > 0 {
        Some(evaluate(
            t.screen_episodes,
            seed.wrapping_add(t.eval_seed_offset),
            Some(allowed(t.eval_success, t.screen_episodes)),
        )?)
    } else {
        None
    };
    if screen.is_some_and(|s| !pass(&s, t.eval_success)) {
        return Ok((screen, None, false));
    }
    let full = evaluate(
        t.eval_episodes,
        seed.wrapping_add(t.eval_seed_offset.wrapping_mul(2)),
        Some(allowed(t.stop_success, t.eval_episodes)),
    )?;
    Ok((screen, Some(full), pass(&full, t.stop_success)))
}
