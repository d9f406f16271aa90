//! Which actor a DDPG-HER run keeps: the best on the stopping rule's
//! held-out evaluations, kept as it goes ([`FINALISTS`] of them); for a
//! run stopped at its cap, the best of those finalists on fresh starts;
//! and the greedy evaluations on held-out starts that judge them,
//! the final evaluation included.

use super::super::net::Mlp;
use super::super::{EvalRecord, LearnError, PolicyEval};
use super::ChosenActor;
use super::parallel_map;
use super::train::{DdpgTrainer, simulate};
use crate::eval::{self, EvalConfig};
use crate::executor::Episode;
use crate::geometry::Pose;

/// How many of the best-screened actors a run keeps as finalists.
pub const FINALISTS: usize = 5;

/// One of the actors a run stopped at its cap chooses among.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Finalist {
    pub(super) epoch: usize,
    /// Its held-out success (screen or full evaluation).
    pub(super) screen: f64,
    pub(super) actor: Mlp,
}

impl DdpgTrainer {
    /// Keeps the current actor as the best when a held-out evaluation beats
    /// the best so far (a full one ties a screen of the same rate: it saw
    /// more starts).
    pub(super) fn note_best(&mut self, e: &PolicyEval, full: bool) {
        let better = match self.progress.best_success {
            None => true,
            Some(b) => e.success_rate > b || (full && e.success_rate >= b),
        };
        if better {
            self.progress.best_success = Some(e.success_rate);
            self.progress.best_epoch = Some(self.epoch);
            self.best = Some(self.acting.clone());
        }
        // The finalists: an epoch whose full evaluation ran has its
        // screen's rate too, and keeps the better of the two once.
        if let Some(i) = self.finalists.iter().position(|f| f.epoch == self.epoch) {
            if self.finalists[i].screen > e.success_rate {
                return;
            }
            self.finalists.remove(i);
        }
        let at = self.finalists.partition_point(|f| f.screen > e.success_rate);
        if at < FINALISTS {
            self.finalists.insert(
                at,
                Finalist {
                    epoch: self.epoch,
                    screen: e.success_rate,
                    actor: self.acting.clone(),
                },
            );
            self.finalists.truncate(FINALISTS);
        }
    }

    /// For a run stopped at its cap: evaluates each finalist (the
    /// [`FINALISTS`] best held-out actors) on `episodes` fresh starts
    /// (seed `seed + 3 · eval_seed_offset`, which neither the screens, the
    /// full evaluations nor the final one use) and keeps the best (ties:
    /// the better-screened). Why: the screens reuse the same 30 starts,
    /// so over hundreds of them the best is largely luck on those starts
    /// (on T, 2 400 epochs, the best screen, 0.933, was an actor whose
    /// full evaluation had already failed 13 of its first 32 starts;
    /// BENCHMARKS.md, "DDPG-HER: the network's size"). Does nothing when
    /// the targets were met or there are no finalists.
    pub fn choose_among_finalists(&mut self, episodes: usize) -> Result<(), LearnError> {
        if self.targets_met() || self.finalists.is_empty() || episodes == 0 {
            return Ok(());
        }
        let seed = self.seed.wrapping_add(self.targets.eval_seed_offset.wrapping_mul(3));
        let starts = self.held_out_starts(episodes, seed)?;
        let mut chosen: Option<(usize, f64)> = None;
        for (i, f) in self.finalists.iter().enumerate() {
            self.check_cancel()?;
            let ok = self
                .greedy_episodes(&f.actor, &starts)?
                .iter()
                .filter(|e| e.success)
                .count();
            let rate = ok as f64 / episodes as f64;
            if chosen.is_none_or(|(_, best)| rate > best) {
                chosen = Some((i, rate));
            }
        }
        if let Some((i, rate)) = chosen {
            let f = &self.finalists[i];
            self.best = Some(f.actor.clone());
            self.progress.best_epoch = Some(f.epoch);
            self.progress.chosen = Some(ChosenActor {
                epoch: f.epoch,
                success: rate,
                screen: f.screen,
                finalists: self.finalists.len(),
                episodes,
                seed,
            });
        }
        Ok(())
    }

    /// The starts and simulator seeds of a held-out evaluation with `seed`
    /// (`eval::starts`, with this run's goal and start margin).
    fn held_out_starts(&self, episodes: usize, seed: u64) -> Result<Vec<(Pose, u64)>, LearnError> {
        let config = EvalConfig {
            episodes,
            seed,
            goal: self.goal(),
            start_margin: self.config.start_margin,
        };
        Ok(eval::starts(&self.exec, &config)?)
    }

    /// Greedy episodes of `actor` from `starts`, on the rollout threads, in
    /// the starts' order.
    fn greedy_episodes(&self, actor: &Mlp, starts: &[(Pose, u64)]) -> Result<Vec<Episode>, LearnError> {
        let goal = self.goal();
        parallel_map(starts, self.config.rollout_threads, |&(start, s)| {
            simulate(&self.exec, &self.config, actor, start, goal, s, false).map(|(e, _)| e)
        })
        .into_iter()
        .collect()
    }

    /// Greedy evaluation of the current actor on `eval::starts` with
    /// `seed` (the DQN's held-out starts for the same seed), stopping once
    /// failures exceed `max_failures`.
    pub fn evaluate_policy(
        &self,
        episodes: usize,
        seed: u64,
        max_failures: Option<usize>,
    ) -> Result<PolicyEval, LearnError> {
        let starts = self.held_out_starts(episodes, seed)?;
        let (mut run, mut ok, mut failures, mut steps, mut aborted) = (0, 0, 0, 0, false);
        // In chunks of the thread count, so an early stop wastes little.
        for chunk in starts.chunks(self.config.rollout_threads.max(1)) {
            self.check_cancel()?;
            for e in self.greedy_episodes(&self.acting, chunk)? {
                run += 1;
                steps += e.control_steps;
                if e.success {
                    ok += 1;
                } else {
                    failures += 1;
                }
            }
            if max_failures.is_some_and(|m| failures > m) {
                aborted = true;
                break;
            }
        }
        Ok(PolicyEval {
            seed,
            planned: episodes,
            episodes: run,
            successes: ok,
            success_rate: ok as f64 / episodes.max(1) as f64,
            aborted,
            mean_decisions: steps as f64 / run.max(1) as f64,
        })
    }

    /// The model a run ending now keeps: the current actor when the
    /// targets were met or no held-out evaluation ran, else the best one
    /// seen, and which epoch that was.
    pub(super) fn kept(&self) -> (Mlp, usize) {
        match (&self.best, self.progress.best_epoch) {
            (Some(b), Some(epoch)) if !self.targets_met() => (b.clone(), epoch),
            _ => (self.acting.clone(), self.epoch),
        }
    }

    /// The epoch whose actor [`model_file`](Self::model_file) writes.
    pub fn kept_epoch(&self) -> usize {
        self.kept().1
    }

    /// The full evaluation (120 episodes, `eval::evaluate`'s numbers) of the
    /// model this run keeps.
    pub fn final_evaluation(&self, episodes: usize, seed: u64) -> Result<EvalRecord, LearnError> {
        let (actor, _) = self.kept();
        let starts = self.held_out_starts(episodes, seed)?;
        self.check_cancel()?;
        let out: Vec<_> = self
            .greedy_episodes(&actor, &starts)?
            .iter()
            .zip(&starts)
            .map(|(e, &(start, s))| eval::EvalEpisode::of(start, s, e))
            .collect();
        Ok(EvalRecord::of(seed, &eval::summarise(&out)))
    }
}
