//! Learned push-point selection: the paper's Sec. 3.3 (eq. 7, 11, 12, 14)
//! and Sec. 4.3 ("Training details"), made exact.
//!
//! A Q-network ([`NetConfig`]: 3 → 64 → 64 → |C| by default, Table 2's
//! 3 → 10 → 10 → |C| in the `paper` preset; ReLU
//! on the hidden layers, a linear output) is trained off-policy in the
//! simulator with burn (the Flex CPU backend with autodiff) and used
//! greedily by [`QPolicy`], a [`Selector`](crate::executor::Selector).
//!
//! # The MDP
//!
//! - **Step**: one round of the [`Executor`](crate::executor::Executor)
//!   (relocate to the chosen point, push until the round ends).
//! - **State**: the pose error of {B} in the goal frame, `(Δx, Δy, Δθ)` with
//!   `Δθ` wrapped to (−π, π]; for the paper's goal `s_g = 0` it equals the
//!   paper's absolute state. **Normalisation**: the network sees
//!   `(Δx / sx, Δy / sy, Δθ / π)` where `sx`, `sy` are half the workspace's
//!   extents (0.25 m for the paper's 0.5 m × 0.5 m table), so every input is
//!   in about [−1, 1] ([`TrainConfig::state_scale`] overrides it; the scale is
//!   stored in the model file and applied by [`QPolicy`]).
//! - **Action**: an index into `object.push_points()` (ids in the model
//!   file).
//! - **Reward** ([`reward`]): eq. 11 + eq. 12 with α = 0.9, with DESIGN.md
//!   point 7's fixes: out of workspace (−100) is checked first, then the goal
//!   (+100, the executor's success test), then ±1 by whether the weighted
//!   error `e(s) = sqrt(Δx² + Δy² + (ℓ Δθ)²)` decreased (ℓ: the object's
//!   radius of gyration, [`Executor::length`](crate::executor::Executor::length)).
//!   The potential is `Φ(s) = −e(s) / N` with **N the episode's initial
//!   error** `e(s₀)` (floored at 1 mm), since the paper's `‖s_g‖` is zero for
//!   `s_g = 0`.
//! - **Terminal** transitions (goal, out of workspace) do not bootstrap; the
//!   70-decision limit is a truncation and does.
//!
//! # Training
//!
//! Double DQN: `y = R + γ Q_target(s′, argmax_c Q_online(s′, c))` — the
//! paper's eq. 7 with the inner argmax taken by the online network and the
//! value read from the target network `w⁻` of eq. 14 (this is what curbs
//! the max-operator's over-estimation; `double_q = false` gives the plain
//! `max_c Q_target(s′, c)`). Huber loss with δ = 1 (eq. 14), mean over the
//! batch; Adam at lr 1e-3 by default, or (the `paper` preset, Sec. 4.3)
//! SGD with momentum 0.9 (dampening 0, as PyTorch) at lr 1e-4; weight decay
//! 1e-5; uniform replay; a hard target
//! update every [`TrainConfig::target_update`] gradient steps.
//!
//! **Epoch**: [`TrainConfig::episodes_per_epoch`] (10) training episodes,
//! each from a fresh uniform random start (`eval::draw_start`: the footprint
//! on the table and every push point's approach inside the workspace, θ
//! uniform) to the goal, with
//! ε-greedy exploration at the epoch's ε, and
//! [`TrainConfig::updates_per_step`] gradient updates after every MDP step
//! once the replay buffer holds [`TrainConfig::warmup`] transitions. ε falls
//! linearly from 0.5 (epoch 1) to 0.1 (epoch `epsilon_decay_epochs` + 1)
//! and stays there. An epoch's *training success* is the fraction of its
//! episodes that succeeded (exploration included).
//!
//! **Stopping rule** (training without a fixed epoch count, [`Targets`]):
//! once an epoch's training success has reached 0.75, every later epoch
//! is followed by a greedy evaluation on held-out starts (`eval::starts`
//! with seed `seed + 1e6`: 30 episodes, stopping at the second failure);
//! if that passes, by 120 episodes (seed `seed + 2e6`, stopping at the 4th
//! failure). Training stops when the 120-episode evaluation reaches
//! `targets.stop_success` (0.975: a margin over the 0.95 target, because
//! stopping at the first evaluation that crosses a noisy threshold
//! over-estimates the policy), or at `targets.max_epochs`. With
//! `targets.confirm_episodes` (default 0; DDPG-HER's 120) a confirmation
//! on other held-out starts (seed `seed + 4e6`) must reach
//! `stop_success` too. The command line then reports one more evaluation
//! on 120 fresh starts.
//!
//! **Defaults and the paper's settings.** Measured on this project's
//! simulator (T, seed 1, 100 epochs), the paper's settings (Table 2's 10-10
//! network, SGD at 1e-4) learn far too slowly: greedy evaluation success
//! 0.07 (SGD 1e-4, 10-10) and 0.86 (Adam 1e-3, 10-10). Adam at 1e-3 with a
//! 64-64 network meets the targets in 12–27 epochs on all four objects and
//! three seeds; SGD at 1e-2 with 64-64 in 31 (T, seed 1). So the defaults
//! are Adam at 1e-3 and 64-64, and the paper's are the preset
//! [`TrainConfig::paper`] (`--preset paper`, `"preset": "paper"`), kept for
//! reproducing the paper's own setting; [`NetConfig::hidden`] and
//! [`OptimConfig`] refine either.
//!
//! [`train_loop`] runs the whole of it (the epoch loop with the stopping
//! rule, the final evaluation, the model file) for `switchpush train` and
//! the worker, with [`LoopHooks`] for per-epoch work and cancellation.
//!
//! [`ddpg`] is the paper's data-driven baseline (Sec. 4.2), DDPG with
//! hindsight experience replay acting on the pusher directly, on the same
//! simulator, starts and success test.
//!
//! Everything is deterministic for a seed; [`Trainer::save_checkpoint`] and
//! [`Trainer::resume`] continue a run bit for bit (weights, optimizer state,
//! replay buffer, RNG, counters, metrics).

mod checkpoint;
mod config;
pub mod ddpg;
mod held_out;
mod metrics;
mod model;
mod net;
mod replay;
pub mod reward;
mod train;
mod train_loop;

pub use checkpoint::{CHECKPOINT_FORMAT, CHECKPOINT_VERSION};
pub use config::{NetConfig, OptimConfig, OptimizerKind, PRESETS, Targets, TrainConfig};
pub use held_out::{EvalRecord, PolicyEval};
pub use metrics::{EpochMetrics, Progress, TrainingMetrics};
pub use model::{MODEL_FORMAT, MODEL_VERSION, ModelFile, NetworkMeta, ObjectMeta, PushPointMeta, QPolicy};
pub use net::Mlp;
pub use replay::{ReplayBuffer, Transition};
pub use train::{Trainer, q_targets};
pub use train_loop::{LoopEnd, LoopHooks, LoopOutcome, LoopPlan, train_loop};

use thiserror::Error;

/// Errors of training, model files and checkpoints.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum LearnError {
    /// [`Trainer::set_cancel`]'s flag was raised.
    #[error("cancelled")]
    Cancelled,
    #[error("{field}: {message}")]
    BadConfig { field: &'static str, message: String },
    #[error(transparent)]
    Exec(#[from] crate::executor::ExecError),
    #[error("{path}: {message}")]
    Io { path: String, message: String },
    #[error("{path}: not a valid {what}: {message}")]
    Format {
        path: String,
        what: &'static str,
        message: String,
    },
    #[error("{path}: {what} is corrupted: sha256 {actual} does not match the recorded {expected}")]
    Corrupt {
        path: String,
        what: &'static str,
        expected: String,
        actual: String,
    },
    #[error("{path}: {what} version {found} is not supported (this build reads versions 1 to {supported})")]
    Version {
        path: String,
        what: &'static str,
        found: u32,
        supported: u32,
    },
    #[error("{field}: trained for {expected}, not {found}")]
    Mismatch {
        field: &'static str,
        expected: String,
        found: String,
    },
    #[error("network: {0}")]
    Network(String),
}

fn bad(field: &'static str, message: impl Into<String>) -> LearnError {
    LearnError::BadConfig {
        field,
        message: message.into(),
    }
}

/// The network input for a measured pose and a goal: the goal-frame pose
/// error divided by `scale`.
pub fn state_features(pose: &crate::Pose, goal: &crate::Pose, scale: &[f64; 3]) -> [f32; 3] {
    let e = error_in_goal_frame(pose, goal);
    [
        (e[0] / scale[0]) as f32,
        (e[1] / scale[1]) as f32,
        (e[2] / scale[2]) as f32,
    ]
}

/// The pose error `(Δx, Δy, Δθ)` of `pose` in the frame of `goal` (Δθ
/// wrapped to (−π, π]).
pub fn error_in_goal_frame(pose: &crate::Pose, goal: &crate::Pose) -> [f64; 3] {
    let (dx, dy) = (pose.x - goal.x, pose.y - goal.y);
    let (s, c) = goal.theta.sin_cos();
    [
        c * dx + s * dy,
        -s * dx + c * dy,
        crate::wrap_angle(pose.theta - goal.theta),
    ]
}
