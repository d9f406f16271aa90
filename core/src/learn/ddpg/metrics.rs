//! What a DDPG-HER run records: each epoch's metrics (the `--log` JSON
//! lines of `train --method ddpg-her`), where the run stands against its
//! targets and which actor it keeps, and the training summary a model
//! file keeps.

use super::super::{EvalRecord, PolicyEval};
use serde::{Deserialize, Serialize};

/// One epoch's metrics (the `--log` JSON lines of `train --method ddpg-her`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DdpgEpochMetrics {
    /// 1-based.
    pub epoch: usize,
    /// Exploratory training episodes and their successes.
    pub episodes: usize,
    pub successes: usize,
    pub train_success: f64,
    pub out_of_workspace: usize,
    pub mean_steps: f64,
    /// Greedy test episodes on fresh starts after the epoch, and their
    /// success rate (`None` with `test_episodes = 0`).
    pub test_episodes: usize,
    pub test_success: Option<f64>,
    /// Mean losses of the epoch's updates (`None` before the first).
    pub critic_loss: Option<f64>,
    pub actor_loss: Option<f64>,
    /// Mean Q(s, π(s)) over the epoch's minibatches.
    pub mean_q: Option<f64>,
    /// Cumulative counts.
    pub env_steps: u64,
    pub updates: u64,
    pub replay: usize,
    /// The stopping rule's held-out screen and full evaluation after this
    /// epoch, if run.
    pub screen: Option<PolicyEval>,
    pub eval: Option<PolicyEval>,
    /// The confirmation on other held-out starts after a full evaluation
    /// that passed ([`Targets::confirm_episodes`](crate::learn::Targets::confirm_episodes)), if run; absent from
    /// older records.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirm: Option<PolicyEval>,
    /// Wall time (s): the epoch, its rollouts, its updates, its test and
    /// held-out evaluations; and since the run began. Not part of the
    /// deterministic state.
    pub wall_s: f64,
    pub rollout_s: f64,
    pub update_s: f64,
    pub test_s: f64,
    pub eval_s: f64,
    pub total_wall_s: f64,
}

/// Where a run stands against the targets, and the best model so far.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct DdpgProgress {
    /// First epoch whose greedy test success reached `targets.train_success`.
    pub test_target_epoch: Option<usize>,
    pub targets_met_epoch: Option<usize>,
    pub last_screen: Option<PolicyEval>,
    pub last_eval: Option<PolicyEval>,
    /// The epoch whose actor did best on a held-out evaluation (the full
    /// one counting over the screen), and its success rate: the model a
    /// run stopped at its cap keeps.
    pub best_epoch: Option<usize>,
    pub best_success: Option<f64>,
    /// A run stopped at its cap: the finalist chosen on fresh starts
    /// ([`DdpgTrainer::choose_among_finalists`](super::DdpgTrainer::choose_among_finalists)),
    /// its epoch and its success there, and how many finalists were
    /// compared.
    #[serde(default)]
    pub chosen: Option<ChosenActor>,
}

/// The finalist a run stopped at its cap keeps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ChosenActor {
    pub epoch: usize,
    /// Its success on the fresh starts.
    pub success: f64,
    /// Its best held-out screen.
    pub screen: f64,
    pub finalists: usize,
    pub episodes: usize,
    pub seed: u64,
}

/// What a DDPG-HER model file records about training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DdpgMetrics {
    pub epochs: usize,
    pub episodes: u64,
    pub env_steps: u64,
    pub updates: u64,
    pub progress: DdpgProgress,
    pub wall_s: f64,
    pub final_eval: Option<EvalRecord>,
    pub per_epoch: Vec<DdpgEpochMetrics>,
}
