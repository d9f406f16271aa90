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

/// The held-out evaluations after one epoch ([`held_out_checks`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct HeldOutChecks {
    pub screen: Option<PolicyEval>,
    pub full: Option<PolicyEval>,
    pub confirm: Option<PolicyEval>,
    /// Whether the stopping rule's targets are now met.
    pub met: bool,
}

/// The stopping rule's held-out evaluations after an epoch (module docs,
/// "Stopping rule"): the screen on `seed + eval_seed_offset` with at most
/// `⌊(1 − eval_success) · n⌋` failures; then, if it passed, the full
/// evaluation on `seed + 2 · eval_seed_offset`; then, if that reached
/// `stop_success` and `confirm_episodes` > 0, the confirmation on
/// `seed + 4 · eval_seed_offset`, which must reach `stop_success` too.
/// `evaluate(episodes, seed, max_failures)` runs one. DQN and DDPG-HER
/// share it.
pub(crate) fn held_out_checks(
    t: &Targets,
    seed: u64,
    mut evaluate: impl FnMut(usize, u64, Option<usize>) -> Result<PolicyEval, LearnError>,
) -> Result<HeldOutChecks, LearnError> {
    let allowed = |rate: f64, k: usize| ((1.0 - rate) * k as f64 + 1e-9).floor() as usize;
    let pass = |e: &PolicyEval, rate: f64| !e.aborted && e.success_rate >= rate;
    let mut out = HeldOutChecks::default();
    if t.screen_episodes > 0 {
        let screen = evaluate(
            t.screen_episodes,
            seed.wrapping_add(t.eval_seed_offset),
            Some(allowed(t.eval_success, t.screen_episodes)),
        )?;
        out.screen = Some(screen);
        if !pass(&screen, t.eval_success) {
            return Ok(out);
        }
    }
    let full = evaluate(
        t.eval_episodes,
        seed.wrapping_add(t.eval_seed_offset.wrapping_mul(2)),
        Some(allowed(t.stop_success, t.eval_episodes)),
    )?;
    out.full = Some(full);
    out.met = pass(&full, t.stop_success);
    if out.met && t.confirm_episodes > 0 {
        let confirm = evaluate(
            t.confirm_episodes,
            seed.wrapping_add(t.eval_seed_offset.wrapping_mul(4)),
            Some(allowed(t.stop_success, t.confirm_episodes)),
        )?;
        out.confirm = Some(confirm);
        out.met = pass(&confirm, t.stop_success);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `held_out_checks` with evaluations that score `rates` in
    /// order (aborted when below the allowed failures), and returns what
    /// it asked for (episodes, seed, max failures) and what it returned.
    fn run(t: &Targets, rates: &[f64]) -> (Vec<(usize, u64, Option<usize>)>, HeldOutChecks) {
        let mut calls = Vec::new();
        let out = held_out_checks(t, 5, |n, seed, max| {
            let rate = rates[calls.len()];
            calls.push((n, seed, max));
            let ok = (rate * n as f64).round() as usize;
            Ok(PolicyEval {
                seed,
                planned: n,
                episodes: n,
                successes: ok,
                success_rate: rate,
                aborted: max.is_some_and(|m| n - ok > m),
                mean_decisions: 1.0,
            })
        })
        .unwrap();
        (calls, out)
    }

    #[test]
    fn the_confirmation_runs_on_other_starts_only_after_the_full_evaluation_passes() {
        let t = Targets {
            eval_success: 0.9,
            stop_success: 0.95,
            confirm_episodes: 120,
            ..Targets::default()
        };
        let off = t.eval_seed_offset;
        // Screen fails: nothing more.
        let (calls, out) = run(&t, &[0.8]);
        assert_eq!(calls, vec![(30, 5 + off, Some(3))]);
        assert!(out.full.is_none() && out.confirm.is_none() && !out.met);
        // Full evaluation at 0.925 < 0.95: no confirmation, not met.
        let (calls, out) = run(&t, &[0.9, 0.925]);
        assert_eq!(calls[1], (120, 5 + 2 * off, Some(6)));
        assert!(out.confirm.is_none() && !out.met);
        // Full passes, the confirmation on seed + 4·offset does not.
        let (calls, out) = run(&t, &[0.9, 0.95, 0.925]);
        assert_eq!(calls[2], (120, 5 + 4 * off, Some(6)));
        assert!(out.confirm.is_some_and(|c| c.aborted) && !out.met);
        // Both pass: met.
        let (calls, out) = run(&t, &[0.9, 0.95, 0.95]);
        assert_eq!(calls.len(), 3);
        assert!(out.met);
        // Without a confirmation (the DQN's default) the full one decides.
        let plain = Targets {
            confirm_episodes: 0,
            ..t
        };
        let (calls, out) = run(&plain, &[0.9, 0.95]);
        assert_eq!(calls.len(), 2);
        assert!(out.met && out.confirm.is_none());
    }
}
