//! What a DQN run records: each epoch's metrics (the `--log` JSON lines),
//! where the run stands against its targets, and the training summary a
//! model file keeps.

use super::{EvalRecord, PolicyEval};
use serde::{Deserialize, Serialize};

/// One epoch's metrics (the `--log` JSON lines).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// 1-based.
    pub epoch: usize,
    pub epsilon: f64,
    pub episodes: usize,
    pub successes: usize,
    /// Successes over episodes (ε-greedy, as trained).
    pub train_success: f64,
    pub out_of_workspace: usize,
    pub mean_decisions: f64,
    /// Mean undiscounted return per episode.
    pub mean_return: f64,
    /// Mean Huber loss of the epoch's updates (`None` before the first).
    pub mean_loss: Option<f64>,
    /// Mean max_c Q(s, c) over the states the epoch visited.
    pub mean_max_q: f64,
    /// Cumulative counts.
    pub env_steps: u64,
    pub updates: u64,
    pub replay: usize,
    /// Screening / full evaluation run after this epoch, if any.
    pub screen: Option<PolicyEval>,
    pub eval: Option<PolicyEval>,
    /// The confirmation on other held-out starts after a full evaluation
    /// that passed ([`Targets::confirm_episodes`](crate::learn::Targets::confirm_episodes)), if run; absent from
    /// older records.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirm: Option<PolicyEval>,
    /// Wall time (s) of the epoch: all, in the executor (simulation and
    /// MPC), in the network (acting forward passes and updates), and in
    /// evaluations. Not part of the deterministic state.
    pub wall_s: f64,
    pub env_s: f64,
    pub net_s: f64,
    pub eval_s: f64,
    /// Wall time since the run began (resumes included).
    pub total_wall_s: f64,
}

/// Where a run stands against the targets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Progress {
    /// First epoch whose training success reached `targets.train_success`.
    pub train_target_epoch: Option<usize>,
    /// Wall time (s) at the end of that epoch.
    pub train_target_wall_s: Option<f64>,
    /// Epoch after which the held-out evaluation passed.
    pub targets_met_epoch: Option<usize>,
    pub last_screen: Option<PolicyEval>,
    pub last_eval: Option<PolicyEval>,
    /// The epoch whose network did best on a held-out evaluation (the full
    /// one counting over a screen of the same rate), and its success: the
    /// network a run stopped at its cap keeps
    /// ([`Trainer::keep_best`](super::Trainer::keep_best)).
    #[serde(default)]
    pub best_epoch: Option<usize>,
    #[serde(default)]
    pub best_success: Option<f64>,
}

/// What a model file records about training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingMetrics {
    pub epochs: usize,
    pub episodes: u64,
    pub env_steps: u64,
    pub updates: u64,
    pub progress: Progress,
    pub wall_s: f64,
    /// The final evaluation, when one was run.
    pub final_eval: Option<EvalRecord>,
    pub per_epoch: Vec<EpochMetrics>,
}
