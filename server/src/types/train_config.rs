//! A training spec's typed configuration (`TrainConfig` of `tasks.proto`):
//! the Q-network, its optimizer and the training targets.
//! [`crate::train_config`] checks it and maps it onto core's.

use super::Pose;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// `TrainConfig`: the DQN push-point selector's training hyperparameters
/// (switchpush-core's `TrainConfig`). Every field is optional: an absent
/// one takes the default given (the paper's where it gives one). Units SI,
/// angles in radians. Every count is bounded; a value out of bounds is
/// refused naming `train.config.<field>`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// The Q-network (absent: the preset's; by default two hidden layers of
    /// 64, with the paper preset 10, 10 as Table 2).
    pub net: Option<NetConfig>,
    /// The online network's optimizer (absent: the preset's; by default
    /// Adam at 1e-3, with the paper preset SGD at 1e-4 as Sec. 4.3).
    pub optimizer: Option<OptimizerConfig>,
    /// Discount factor γ, in [0, 1]; default 0.9 (Table 3).
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub gamma: Option<f64>,
    /// Potential-shaping coefficient α of eq. 12, in [0, 1]; default 0.9.
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub alpha: Option<f64>,
    /// ε-greedy exploration starts at this, in [0, 1]; default 0.5.
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub epsilon_start: Option<f64>,
    /// ... and falls linearly to this, in [0, 1]; default 0.1 ...
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub epsilon_end: Option<f64>,
    /// ... over this many epochs, 0 to 10000; default 30 (0: at
    /// `epsilon_end` from the start).
    #[schema(maximum = 10000)]
    pub epsilon_decay_epochs: Option<u32>,
    /// Training episodes per epoch, 1 to 1000; default 10.
    #[schema(minimum = 1, maximum = 1000)]
    pub episodes_per_epoch: Option<u32>,
    /// Replay buffer capacity (transitions), 1 to 200000; default 20000.
    #[schema(minimum = 1, maximum = 200000)]
    pub replay_capacity: Option<u32>,
    /// Transitions per gradient update, 1 to 4096; default 32.
    #[schema(minimum = 1, maximum = 4096)]
    pub batch_size: Option<u32>,
    /// Transitions in the buffer before the first update, 0 to
    /// `replay_capacity`; default 64.
    #[schema(maximum = 200000)]
    pub warmup: Option<u32>,
    /// Gradient updates after each decision, 0 to 100; default 4.
    #[schema(maximum = 100)]
    pub updates_per_step: Option<u32>,
    /// Gradient updates between copies of the online net to the target,
    /// 1 to 1000000; default 100.
    #[schema(minimum = 1, maximum = 1000000)]
    pub target_update: Option<u32>,
    /// Double-DQN targets; default true.
    pub double_q: Option<bool>,
    /// Huber loss δ, positive; default 1 (eq. 14).
    #[schema(exclusive_minimum = 0.0)]
    pub huber_delta: Option<f64>,
    /// Every training episode's goal pose: finite, (x, y) (m) inside the
    /// 0.5 × 0.5 m workspace (|x|, |y| ≤ 0.25), θ (rad) in [−π, π];
    /// default the origin.
    pub goal: Option<Pose>,
    /// How far inside the workspace training starts keep (m), at least 0
    /// and less than 0.25; default 0.
    #[schema(minimum = 0.0, exclusive_maximum = 0.25)]
    pub start_margin: Option<f64>,
    /// The network's input scale for (Δx, Δy, Δθ) (m, m, rad), each finite
    /// and positive; absent: half the workspace's extents (0.25 m) and π.
    pub state_scale: Option<Pose>,
    /// When a task with `epochs` 0 stops training.
    pub targets: Option<TrainTargets>,
    /// Episodes of the task's final evaluation, 0 to 10000 (0: none);
    /// absent: the worker's default (120 for `switchpush serve`).
    #[schema(maximum = 10000)]
    pub eval_episodes: Option<u32>,
    /// Seed of the final evaluation's starts; default 7.
    pub eval_seed: Option<u64>,
    /// The values every absent field takes: `default` (or absent), the
    /// configuration that meets the training targets (Adam at 1e-3, 64-64);
    /// or `paper`, the paper's (SGD at 1e-4, 10-10: Table 2, Sec. 4.3). The
    /// fields given refine it.
    #[schema(pattern = "^(default|paper)$")]
    pub preset: Option<String>,
}

/// `NetConfig`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct NetConfig {
    /// Hidden layer widths, input to output: at most 8 layers, each 1 to
    /// 256 wide (empty: no hidden layer; the preset's when `net` is absent: [64, 64], or [10, 10] with the paper preset).
    #[schema(max_items = 8)]
    pub hidden: Vec<u32>,
}

/// `Optimizer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
pub enum Optimizer {
    /// The preset's: Adam by default, SGD with the paper preset.
    #[default]
    #[serde(rename = "OPTIMIZER_UNSPECIFIED")]
    Unspecified,
    /// SGD with momentum (the paper's).
    #[serde(rename = "OPTIMIZER_SGD", alias = "sgd")]
    Sgd,
    #[serde(rename = "OPTIMIZER_ADAM", alias = "adam")]
    Adam,
}

/// `OptimizerConfig`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct OptimizerConfig {
    pub kind: Optimizer,
    /// Learning rate, in (0, 10]; default the preset's: 1e-3 (the paper
    /// preset: 1e-4).
    #[schema(exclusive_minimum = 0.0, maximum = 10.0)]
    pub learning_rate: Option<f64>,
    /// SGD momentum, in [0, 1]; default 0.9.
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub momentum: Option<f64>,
    /// SGD dampening, in [0, 1]; default 0 (PyTorch's).
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub dampening: Option<f64>,
    /// L2 weight decay added to the gradient, at least 0; default 1e-5.
    #[schema(minimum = 0.0)]
    pub weight_decay: Option<f64>,
    /// Adam β1, in [0, 1); default 0.9.
    #[schema(minimum = 0.0, exclusive_maximum = 1.0)]
    pub adam_beta1: Option<f64>,
    /// Adam β2, in [0, 1); default 0.999.
    #[schema(minimum = 0.0, exclusive_maximum = 1.0)]
    pub adam_beta2: Option<f64>,
    /// Adam ε, positive; default 1e-8 (PyTorch's).
    #[schema(exclusive_minimum = 0.0)]
    pub adam_epsilon: Option<f64>,
}

/// `TrainTargets`: when training to the targets (`epochs` 0) stops.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TrainTargets {
    /// Training success per epoch to reach first, in [0, 1]; default 0.75.
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub train_success: Option<f64>,
    /// Greedy success of the screening evaluation, in [0, 1]; default 0.95.
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub eval_success: Option<f64>,
    /// Greedy success of the full evaluation, in [0, 1]; default 0.975.
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub stop_success: Option<f64>,
    /// Screening episodes, 0 to 10000; default 30.
    #[schema(maximum = 10000)]
    pub screen_episodes: Option<u32>,
    /// Full-evaluation episodes, 1 to 10000; default 120.
    #[schema(minimum = 1, maximum = 10000)]
    pub eval_episodes: Option<u32>,
    /// Hard cap on epochs, 1 to 10000; default 200.
    #[schema(minimum = 1, maximum = 10000)]
    pub max_epochs: Option<u32>,
    /// Offset of the held-out starts' seeds from the task's seed; default
    /// 1000000.
    pub eval_seed_offset: Option<u64>,
    /// Once the full evaluation has reached `stop_success`, a confirmation
    /// on this many other held-out starts must reach it too; 0 to 10000, 0
    /// for none; default 0.
    #[schema(maximum = 10000)]
    pub confirm_episodes: Option<u32>,
}
