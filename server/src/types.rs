//! The service's data types, shared by the store, the gRPC services and the
//! REST API.
//!
//! Each mirrors a message of `proto/switchpush/v1/` with the proto's field
//! names (snake_case), so the REST JSON of a value is the proto message as
//! JSON: enums by their proto value names (`"TASK_STATE_QUEUED"`), a oneof
//! as the one field that is set (`{"train": {...}}`), 64-bit integers as JSON
//! numbers. [`crate::convert`] maps them to and from the prost types.
//!
//! Request types deny unknown fields (`"pusher_raduis"` is an error naming
//! it, not ignored), and their OpenAPI schemas declare what the server
//! enforces: `required` fields, bounds (`minimum` / `maximum`), string
//! lengths and the name pattern ([`NAME_PATTERN`]).

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The names of objects, aliases and cells: 1 to 64 letters, digits, '-',
/// '_' or '.' ([`crate::store::valid_name`]).
pub const NAME_PATTERN: &str = "^[A-Za-z0-9._-]{1,64}$";

/// A point or vector in the plane.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Vec2 {
    pub x: f64,
    pub y: f64,
}

/// A planar pose (x, y, theta) of {B} in {W}.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// Which switching-pushing method runs the rounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
pub enum Method {
    #[default]
    #[serde(rename = "METHOD_UNSPECIFIED")]
    Unspecified,
    #[serde(rename = "METHOD_SP_MPC", alias = "sp_mpc", alias = "sp-mpc")]
    SpMpc,
    #[serde(rename = "METHOD_SP_PP", alias = "sp_pp", alias = "sp-pp")]
    SpPp,
    /// The data-driven baseline: DDPG with hindsight experience replay.
    #[serde(rename = "METHOD_DDPG_HER", alias = "ddpg_her", alias = "ddpg-her")]
    DdpgHer,
}

impl Method {
    /// The store's name (`sp_mpc`, `sp_pp`, `ddpg_her`); unspecified is
    /// SP-MPC.
    pub fn as_db(self) -> &'static str {
        match self {
            Method::SpPp => "sp_pp",
            Method::DdpgHer => "ddpg_her",
            _ => "sp_mpc",
        }
    }

    pub fn from_db(s: &str) -> Method {
        match s {
            "sp_pp" => Method::SpPp,
            "ddpg_her" => Method::DdpgHer,
            _ => Method::SpMpc,
        }
    }
}

/// Task kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
pub enum TaskKind {
    #[default]
    #[serde(rename = "TASK_KIND_UNSPECIFIED")]
    Unspecified,
    #[serde(rename = "TASK_KIND_TRAIN", alias = "train")]
    Train,
    #[serde(rename = "TASK_KIND_EVALUATE", alias = "evaluate")]
    Evaluate,
    #[serde(rename = "TASK_KIND_LIVE_EPISODE", alias = "live_episode")]
    LiveEpisode,
}

impl TaskKind {
    pub const ALL: [TaskKind; 3] = [TaskKind::Train, TaskKind::Evaluate, TaskKind::LiveEpisode];

    pub fn as_db(self) -> &'static str {
        match self {
            TaskKind::Unspecified => "unspecified",
            TaskKind::Train => "train",
            TaskKind::Evaluate => "evaluate",
            TaskKind::LiveEpisode => "live_episode",
        }
    }

    pub fn from_db(s: &str) -> TaskKind {
        match s {
            "train" => TaskKind::Train,
            "evaluate" => TaskKind::Evaluate,
            "live_episode" => TaskKind::LiveEpisode,
            _ => TaskKind::Unspecified,
        }
    }

    /// Parses a proto name (`TASK_KIND_TRAIN`) or a short one (`train`).
    pub fn parse(s: &str) -> Option<TaskKind> {
        let short = s.strip_prefix("TASK_KIND_").unwrap_or(s).to_ascii_lowercase();
        match short.as_str() {
            "train" => Some(TaskKind::Train),
            "evaluate" => Some(TaskKind::Evaluate),
            "live_episode" | "live-episode" => Some(TaskKind::LiveEpisode),
            "unspecified" | "" => Some(TaskKind::Unspecified),
            _ => None,
        }
    }
}

/// Task states: QUEUED -> LEASED -> RUNNING -> SUCCEEDED | FAILED | CANCELLED.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
pub enum TaskState {
    #[default]
    #[serde(rename = "TASK_STATE_UNSPECIFIED")]
    Unspecified,
    #[serde(rename = "TASK_STATE_QUEUED", alias = "queued")]
    Queued,
    #[serde(rename = "TASK_STATE_LEASED", alias = "leased")]
    Leased,
    #[serde(rename = "TASK_STATE_RUNNING", alias = "running")]
    Running,
    #[serde(rename = "TASK_STATE_SUCCEEDED", alias = "succeeded")]
    Succeeded,
    #[serde(rename = "TASK_STATE_FAILED", alias = "failed")]
    Failed,
    #[serde(rename = "TASK_STATE_CANCELLED", alias = "cancelled")]
    Cancelled,
}

impl TaskState {
    /// Every state but `Unspecified`, in lifecycle order.
    pub const ALL: [TaskState; 6] = [
        TaskState::Queued,
        TaskState::Leased,
        TaskState::Running,
        TaskState::Succeeded,
        TaskState::Failed,
        TaskState::Cancelled,
    ];

    pub fn as_db(self) -> &'static str {
        match self {
            TaskState::Unspecified => "unspecified",
            TaskState::Queued => "queued",
            TaskState::Leased => "leased",
            TaskState::Running => "running",
            TaskState::Succeeded => "succeeded",
            TaskState::Failed => "failed",
            TaskState::Cancelled => "cancelled",
        }
    }

    pub fn from_db(s: &str) -> TaskState {
        match s {
            "queued" => TaskState::Queued,
            "leased" => TaskState::Leased,
            "running" => TaskState::Running,
            "succeeded" => TaskState::Succeeded,
            "failed" => TaskState::Failed,
            "cancelled" => TaskState::Cancelled,
            _ => TaskState::Unspecified,
        }
    }

    /// Parses a proto name (`TASK_STATE_QUEUED`) or a short one (`queued`).
    pub fn parse(s: &str) -> Option<TaskState> {
        let short = s.strip_prefix("TASK_STATE_").unwrap_or(s).to_ascii_lowercase();
        match short.as_str() {
            "unspecified" | "" => Some(TaskState::Unspecified),
            other => match TaskState::from_db(other) {
                TaskState::Unspecified => None,
                s => Some(s),
            },
        }
    }

    /// Succeeded, failed or cancelled.
    pub fn is_final(self) -> bool {
        matches!(self, TaskState::Succeeded | TaskState::Failed | TaskState::Cancelled)
    }
}

/// `RegisterObjectRequest`. Registering a spec equal to the object's
/// latest version returns that version (no new one); anything else is the
/// next version.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct RegisterObject {
    /// 1 to 64 letters, digits, '-', '_' or '.'; not a built-in's name.
    #[schema(required = true, min_length = 1, max_length = 64, pattern = "^[A-Za-z0-9._-]{1,64}$")]
    pub name: String,
    /// Footprint vertices in {B} (m) in order, either orientation: a simple
    /// polygon of 3 to 1024 vertices.
    #[schema(required = true, min_items = 3, max_items = 1024)]
    pub polygon: Vec<Vec2>,
    /// Centre of mass in {B} (m), inside the footprint; the area centroid
    /// when absent.
    pub com: Option<Vec2>,
    /// Limit-surface h override (m), positive; derived from the footprint
    /// when absent.
    #[schema(exclusive_minimum = 0.0)]
    pub h: Option<f64>,
    /// Pusher radius (m), above 0 and at most 0.1; 0.012 when absent.
    #[schema(exclusive_minimum = 0.0, maximum = 0.1)]
    pub pusher_radius: Option<f64>,
    /// Push points on the boundary (m), at most 64, numbered 1, 2, ... in
    /// this order; when empty, `generate_push_points` are generated.
    #[schema(max_items = 64)]
    pub push_points: Vec<Vec2>,
    /// Push points to generate evenly along the contour, 0 to 64 (0: 6).
    #[schema(maximum = 64)]
    pub generate_push_points: u32,
}

/// `PushPoint`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PushPoint {
    pub id: u32,
    pub position: Vec2,
    pub normal: Vec2,
}

/// `ObjectVersion`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ObjectVersion {
    pub name: String,
    pub version: u32,
    pub polygon: Vec<Vec2>,
    pub com: Vec2,
    pub h: f64,
    pub h_derived: bool,
    pub pusher_radius: f64,
    pub push_points: Vec<PushPoint>,
    pub area: f64,
    pub builtin: bool,
    pub created_unix_ms: i64,
}

/// `ListObjectsResponse`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ObjectList {
    pub objects: Vec<ObjectVersion>,
}

/// `TrainSpec`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TrainSpec {
    /// A registered object's name.
    #[schema(required = true, min_length = 1, max_length = 64, pattern = "^[A-Za-z0-9._-]{1,64}$")]
    pub object: String,
    /// 0 (or absent) for the object's latest version.
    pub object_version: u32,
    pub method: Method,
    pub seed: u64,
    /// 0: train until the targets are met (with a cap); at most 10000.
    #[schema(maximum = 10000)]
    pub epochs: u32,
    /// Legacy: the training configuration as a JSON object (empty: the
    /// defaults), at most 64 KiB, with [`TrainConfig`]'s keys (optimizer
    /// `kind` `"sgd"` or `"adam"`, `goal` and `state_scale` as `[x, y,
    /// theta]`), checked whole at submit (unknown keys and out-of-range
    /// values are refused, naming `train.config_json.<key>`). Give `config`
    /// or this, not both. In a task, this is always the configuration that
    /// runs: the one submitted, or `config` written as JSON.
    #[schema(max_length = 65536)]
    pub config_json: String,
    /// A model version id or an alias of the object to continue from.
    pub parent_model: String,
    /// The training configuration, typed (absent: every default); checked
    /// by the same rules as `config_json`, errors naming
    /// `train.config.<field>`.
    pub config: Option<Box<TrainConfig>>,
}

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
}

/// `EvaluateSpec`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct EvaluateSpec {
    /// A registered object's name.
    #[schema(required = true, min_length = 1, max_length = 64, pattern = "^[A-Za-z0-9._-]{1,64}$")]
    pub object: String,
    /// 0 (or absent) for the object's latest version.
    pub object_version: u32,
    /// A model version id or an alias of the object; empty to evaluate a
    /// baseline selector instead.
    pub model: String,
    /// `greedy` or `random` (empty: greedy) when `model` is empty; empty
    /// with a model.
    #[schema(pattern = "^(greedy|random)?$")]
    pub selector: String,
    pub method: Method,
    /// 0 (or absent) for 120, the paper's; at most 10000.
    #[schema(maximum = 10000)]
    pub episodes: u32,
    pub seed: u64,
    /// Position tolerance of the success test (m), 0.002 to 0.1; 0 (or
    /// absent) for the paper's 0.015. Stored as used.
    #[schema(minimum = 0.0, maximum = 0.1)]
    pub goal_position_tolerance: f64,
    /// Angle tolerance of the success test (rad), 0.0087266 (0.5°) to 0.5;
    /// 0 (or absent) for the paper's 0.0436. Stored as used.
    #[schema(minimum = 0.0, maximum = 0.5)]
    pub goal_angle_tolerance: f64,
}

/// `LiveEpisodeSpec`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct LiveEpisodeSpec {
    /// The cell that runs the episode.
    #[schema(required = true, min_length = 1, max_length = 64, pattern = "^[A-Za-z0-9._-]{1,64}$")]
    pub cell_id: String,
    /// A registered object's name.
    #[schema(required = true, min_length = 1, max_length = 64, pattern = "^[A-Za-z0-9._-]{1,64}$")]
    pub object: String,
    /// 0 (or absent) for the object's latest version.
    pub object_version: u32,
    /// The goal pose of {B} in {W} (finite).
    #[schema(required = true)]
    pub goal: Option<Pose>,
    /// A model version id or an alias of the object; empty for the greedy
    /// selector.
    pub model: String,
    /// Position tolerance of the success test (m), as `EvaluateSpec`'s.
    #[schema(minimum = 0.0, maximum = 0.1)]
    pub goal_position_tolerance: f64,
    /// Angle tolerance of the success test (rad), as `EvaluateSpec`'s.
    #[schema(minimum = 0.0, maximum = 0.5)]
    pub goal_angle_tolerance: f64,
}

/// The `spec` oneof of a task: JSON `{"train": {...}}` etc.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TaskSpec {
    Train(TrainSpec),
    Evaluate(EvaluateSpec),
    LiveEpisode(LiveEpisodeSpec),
}

impl TaskSpec {
    pub fn kind(&self) -> TaskKind {
        match self {
            TaskSpec::Train(_) => TaskKind::Train,
            TaskSpec::Evaluate(_) => TaskKind::Evaluate,
            TaskSpec::LiveEpisode(_) => TaskKind::LiveEpisode,
        }
    }

    /// The object name and version.
    pub fn object(&self) -> (&str, u32) {
        match self {
            TaskSpec::Train(s) => (&s.object, s.object_version),
            TaskSpec::Evaluate(s) => (&s.object, s.object_version),
            TaskSpec::LiveEpisode(s) => (&s.object, s.object_version),
        }
    }
}

/// `SubmitTaskRequest`: exactly one of `train`, `evaluate`, `live_episode`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
#[schema(min_properties = 1)]
pub struct SubmitTask {
    pub train: Option<TrainSpec>,
    pub evaluate: Option<EvaluateSpec>,
    pub live_episode: Option<LiveEpisodeSpec>,
    /// Optional, at most 128 bytes: a second submission with the same key
    /// (and spec) returns the first task.
    #[schema(max_length = 128)]
    pub idempotency_key: String,
}

/// `Task`. Exactly one of `train`, `evaluate`, `live_episode` is set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Task {
    pub id: String,
    pub kind: TaskKind,
    pub state: TaskState,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train: Option<TrainSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub evaluate: Option<EvaluateSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub live_episode: Option<LiveEpisodeSpec>,
    pub attempts: u32,
    pub worker_id: String,
    pub error: String,
    pub cancel_requested: bool,
    pub model_version: String,
    pub result_json: String,
    pub created_unix_ms: i64,
    pub updated_unix_ms: i64,
    /// Why the task's most recent attempt that ended without a result
    /// ended (its lease lapsed, or its worker process died and why); empty
    /// while none has. Kept as history after a later attempt succeeds.
    #[serde(default)]
    pub last_failure: String,
}

impl Task {
    /// The spec oneof.
    pub fn spec(&self) -> Option<TaskSpec> {
        if let Some(s) = &self.train {
            Some(TaskSpec::Train(s.clone()))
        } else if let Some(s) = &self.evaluate {
            Some(TaskSpec::Evaluate(s.clone()))
        } else {
            self.live_episode.as_ref().map(|s| TaskSpec::LiveEpisode(s.clone()))
        }
    }

    pub(crate) fn set_spec(&mut self, spec: TaskSpec) {
        match spec {
            TaskSpec::Train(s) => self.train = Some(s),
            TaskSpec::Evaluate(s) => self.evaluate = Some(s),
            TaskSpec::LiveEpisode(s) => self.live_episode = Some(s),
        }
    }
}

/// `ListTasksRequest` (the REST query string).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default)]
pub struct ListTasks {
    pub state: TaskState,
    pub kind: TaskKind,
    pub page_size: u32,
    pub page_token: String,
}

/// `ListTasksResponse`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TaskPage {
    pub tasks: Vec<Task>,
    pub next_page_token: String,
}

/// A number as JSON stores it: a finite one as itself, anything else
/// (NaN: "no value", e.g. the loss of an epoch without a gradient update)
/// as `null`, which reads back as NaN. serde_json writes a non-finite
/// number as `null` and would refuse to read it back, so without this an
/// event holding one could never be read again (the task's events, its
/// watch and its page all failed on it).
pub mod maybe_number {
    use serde::{Deserialize, Deserializer};

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// `EpochMetrics`. In JSON a number without a value (NaN in the proto) is
/// `null`: `loss` of an epoch that made no gradient update.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default)]
pub struct EpochMetrics {
    pub epoch: u32,
    #[serde(deserialize_with = "maybe_number::deserialize")]
    #[schema(nullable)]
    pub success_rate: f64,
    #[serde(deserialize_with = "maybe_number::deserialize")]
    #[schema(nullable)]
    pub epsilon: f64,
    /// Mean training loss of the epoch's gradient updates; `null` (NaN)
    /// when it made none (the replay buffer still below `warmup`).
    #[serde(deserialize_with = "maybe_number::deserialize")]
    #[schema(nullable)]
    pub loss: f64,
    #[serde(deserialize_with = "maybe_number::deserialize")]
    #[schema(nullable)]
    pub wall_time_s: f64,
}

/// `EpisodeResult`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default)]
pub struct EpisodeResult {
    pub episode_id: String,
    pub success: bool,
    pub decisions: u32,
    #[serde(deserialize_with = "maybe_number::deserialize")]
    #[schema(nullable)]
    pub path_length: f64,
    #[serde(deserialize_with = "maybe_number::deserialize")]
    #[schema(nullable)]
    pub angle_path: f64,
    #[serde(deserialize_with = "maybe_number::deserialize")]
    #[schema(nullable)]
    pub sim_time_s: f64,
    pub live: bool,
    /// The episode's index within its task (set by the server from the
    /// stored episode).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index: Option<u32>,
}

/// The `event` oneof of a task event: JSON `{"state": "TASK_STATE_RUNNING"}`,
/// `{"epoch": {...}}`, `{"episode": {...}}` or `{"progress_json": "..."}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum EventBody {
    State(TaskState),
    Epoch(EpochMetrics),
    Episode(EpisodeResult),
    ProgressJson(String),
}

/// `TaskEvent`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TaskEvent {
    pub task_id: String,
    pub seq: u64,
    pub unix_ms: i64,
    /// The task's attempt when the event was appended (0 before its first
    /// lease).
    pub attempt: u32,
    #[serde(flatten)]
    pub event: EventBody,
}

/// A list of task events (REST `GET /api/v1/tasks/{id}/events`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TaskEventList {
    pub events: Vec<TaskEvent>,
}

/// `ModelVersion`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ModelVersion {
    pub id: String,
    pub object: String,
    pub object_version: u32,
    pub method: Method,
    pub seed: u64,
    pub hyperparameters_json: String,
    pub metrics_json: String,
    pub parent_id: String,
    pub sha256: String,
    pub size_bytes: u64,
    pub aliases: Vec<String>,
    pub task_id: String,
    pub created_unix_ms: i64,
}

/// `ListModelsResponse`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ModelList {
    pub models: Vec<ModelVersion>,
}

/// `SetAliasRequest` body (REST: the id is in the path).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SetAlias {
    /// 1 to 64 letters, digits, '-', '_' or '.', e.g. `production`.
    #[schema(required = true, min_length = 1, max_length = 64, pattern = "^[A-Za-z0-9._-]{1,64}$")]
    pub alias: String,
}

/// `PlanRequest`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct PlanRequest {
    /// A registered object's name.
    #[schema(required = true, min_length = 1, max_length = 64, pattern = "^[A-Za-z0-9._-]{1,64}$")]
    pub object: String,
    /// 0 (or absent) for the object's latest version.
    pub object_version: u32,
    /// The object's pose now.
    #[schema(required = true)]
    pub pose: Option<Pose>,
    /// The goal pose.
    #[schema(required = true)]
    pub goal: Option<Pose>,
    /// A model version id or alias choosing the push point; empty for the
    /// greedy selector.
    pub model: String,
    /// A push point id (1 to 64) to plan with; 0 to let the selector choose.
    #[schema(maximum = 64)]
    pub push_point: u32,
}

/// `PlanResponse`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct PlanResponse {
    pub push_point: u32,
    pub q_values: Vec<f64>,
    pub inputs: Vec<Vec2>,
    pub predicted: Vec<Pose>,
    pub at_goal: bool,
    pub solve_us: f64,
    pub pusher_start: Vec2,
}

/// What a worker reports when it completes a task (`CompleteTaskRequest`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Outcome {
    pub success: bool,
    pub error: String,
    pub result_json: String,
    pub model_version: String,
    pub cancelled: bool,
}

/// A granted lease (`LeaseTaskResponse` with a task).
#[derive(Debug, Clone, PartialEq)]
pub struct Lease {
    pub task: Task,
    pub lease_id: String,
    pub expires_unix_ms: i64,
}

/// A stored training checkpoint.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    pub epoch: u32,
    pub data: Vec<u8>,
}

/// A model version to store ([`crate::store::Store::insert_model_version`]).
#[derive(Debug, Clone, PartialEq)]
pub struct NewModelVersion {
    pub object: String,
    pub object_version: u32,
    pub method: Method,
    pub seed: u64,
    pub hyperparameters_json: String,
    pub metrics_json: String,
    pub parent_id: Option<String>,
    pub weights: Vec<u8>,
    /// When given, checked against the sha256 the store computes.
    pub expected_sha256: Option<String>,
    pub task_id: Option<String>,
    /// The lease of the training task that uploads it: checked in the
    /// transaction that stores the version (and `task_id` taken from it).
    pub lease_id: Option<String>,
}

/// `UploadEpisodeRequest` without its lease.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct UploadEpisode {
    pub episode_json: String,
    pub live: bool,
    pub cell_id: String,
    pub abort_reason: String,
    /// The episode's index within its task (absent: 0 for a live-episode
    /// task, else refused).
    pub index: Option<u32>,
}

/// `ListEpisodesRequest` (REST: the task id is in the path, the rest in
/// the query string).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default)]
pub struct ListEpisodes {
    pub task_id: String,
    pub page_size: u32,
    pub page_token: String,
}

/// An episode to store (for the task of the lease it is stored with).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NewEpisode {
    /// Its index within the task, 0-based.
    pub index: u32,
    pub live: bool,
    /// The cell of a live episode (empty for a simulated one).
    pub cell_id: String,
    pub success: bool,
    /// Why a live episode was aborted (empty when it was not).
    pub abort_reason: String,
    pub metrics_json: String,
    /// `{"trajectory": [...], "rounds": [...]}`.
    pub trajectory_json: String,
    /// Points in the trajectory.
    pub trajectory_points: u32,
}

/// A stored episode. `trajectory_json` is empty when it was listed (not
/// read on its own).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRecord {
    pub id: String,
    pub task_id: String,
    pub object: String,
    pub object_version: u32,
    pub live: bool,
    pub cell_id: String,
    pub success: bool,
    pub abort_reason: String,
    pub metrics_json: String,
    pub trajectory_json: String,
    pub trajectory_points: u32,
    pub created_unix_ms: i64,
    /// The task's attempt that stored it (0: stored before attempts were
    /// recorded).
    pub attempt: u32,
    /// Its index within the task (none: stored before indices were
    /// recorded).
    pub index: Option<u32>,
}

/// `TrajectoryPoint`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct TrajectoryPoint {
    /// Time since the episode's start (s).
    pub t: f64,
    /// The pose of {B} in {W}.
    pub pose: Pose,
    /// The pusher disk's centre in {W}.
    pub pusher: Vec2,
    /// The round (0-based).
    pub round: u32,
}

/// `Episode`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Episode {
    pub id: String,
    pub task_id: String,
    pub object: String,
    pub object_version: u32,
    pub live: bool,
    /// The cell that ran a live episode; empty for a simulated one.
    pub cell_id: String,
    pub success: bool,
    /// Why a live episode was aborted; empty when it was not.
    pub abort_reason: String,
    /// The outcome and metrics as a JSON object.
    pub metrics_json: String,
    /// The rounds as a JSON array (empty in a listing).
    pub rounds_json: String,
    pub trajectory_points: u32,
    /// The trajectory (empty in a listing).
    pub trajectory: Vec<TrajectoryPoint>,
    pub created_unix_ms: i64,
    /// The task's attempt (`Task.attempts` at the uploading lease) that
    /// produced the episode; 0 for one stored before attempts were recorded.
    pub attempt: u32,
    /// The episode's index within its task, 0-based; a task has at most one
    /// episode per index. Absent only for an episode stored before indices
    /// were recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index: Option<u32>,
}

/// `ListEpisodesResponse`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct EpisodePage {
    pub episodes: Vec<Episode>,
    pub next_page_token: String,
}

/// `WorkerInfo`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WorkerInfo {
    pub id: String,
    pub first_seen_unix_ms: i64,
    /// The last lease or heartbeat.
    pub last_seen_unix_ms: i64,
    /// Tasks it holds a lease on now (leased or running).
    pub active_tasks: Vec<String>,
}

/// `ListWorkersResponse`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WorkerList {
    pub workers: Vec<WorkerInfo>,
}
