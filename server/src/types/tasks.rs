//! Task types (`tasks.proto`): kinds and states, the training, evaluation
//! and live-episode specs, a submission, the task itself and a page of
//! tasks. A training spec's typed configuration is in `train_config`.

use super::{Method, Pose, TrainConfig};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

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
