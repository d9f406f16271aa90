//! The service's data types, shared by the store, the gRPC services and the
//! REST API.
//!
//! Each mirrors a message of `proto/switchpush/v1/` with the proto's field
//! names (snake_case), so the REST JSON of a value is the proto message as
//! JSON: enums by their proto value names (`"TASK_STATE_QUEUED"`), a oneof
//! as the one field that is set (`{"train": {...}}`), 64-bit integers as JSON
//! numbers. [`crate::convert`] maps them to and from the prost types.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// A point or vector in the plane.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct Vec2 {
    pub x: f64,
    pub y: f64,
}

/// A planar pose (x, y, theta) of {B} in {W}.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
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
}

impl Method {
    /// The store's name (`sp_mpc`, `sp_pp`); unspecified is SP-MPC.
    pub fn as_db(self) -> &'static str {
        match self {
            Method::SpPp => "sp_pp",
            _ => "sp_mpc",
        }
    }

    pub fn from_db(s: &str) -> Method {
        match s {
            "sp_pp" => Method::SpPp,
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

/// `RegisterObjectRequest`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default)]
pub struct RegisterObject {
    pub name: String,
    pub polygon: Vec<Vec2>,
    pub com: Option<Vec2>,
    pub h: Option<f64>,
    pub pusher_radius: Option<f64>,
    pub push_points: Vec<Vec2>,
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
#[serde(default)]
pub struct TrainSpec {
    pub object: String,
    pub object_version: u32,
    pub method: Method,
    pub seed: u64,
    /// 0: train until the targets are met (with a cap); at most 10000.
    pub epochs: u32,
    /// Training configuration overrides as a JSON object (empty: the
    /// defaults), at most 64 KiB: `TrainConfig`'s keys plus `eval_episodes`
    /// (0 to 10000) and `eval_seed`, checked whole at submit (unknown keys
    /// and out-of-range values are refused, naming
    /// `train.config_json.<key>`).
    pub config_json: String,
    pub parent_model: String,
}

/// `EvaluateSpec`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default)]
pub struct EvaluateSpec {
    pub object: String,
    pub object_version: u32,
    pub model: String,
    pub selector: String,
    pub method: Method,
    /// 0 (or absent) for 120, the paper's; at most 10000.
    pub episodes: u32,
    pub seed: u64,
    /// Position tolerance of the success test (m), 0.002 to 0.1; 0 (or
    /// absent) for the paper's 0.015. Stored as used.
    pub goal_position_tolerance: f64,
    /// Angle tolerance of the success test (rad), 0.0087266 (0.5°) to 0.5;
    /// 0 (or absent) for the paper's 0.0436. Stored as used.
    pub goal_angle_tolerance: f64,
}

/// `LiveEpisodeSpec`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default)]
pub struct LiveEpisodeSpec {
    pub cell_id: String,
    pub object: String,
    pub object_version: u32,
    pub goal: Option<Pose>,
    pub model: String,
    /// Position tolerance of the success test (m), as `EvaluateSpec`'s.
    pub goal_position_tolerance: f64,
    /// Angle tolerance of the success test (rad), as `EvaluateSpec`'s.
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
#[serde(default)]
pub struct SubmitTask {
    pub train: Option<TrainSpec>,
    pub evaluate: Option<EvaluateSpec>,
    pub live_episode: Option<LiveEpisodeSpec>,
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

/// `EpochMetrics`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default)]
pub struct EpochMetrics {
    pub epoch: u32,
    pub success_rate: f64,
    pub epsilon: f64,
    pub loss: f64,
    pub wall_time_s: f64,
}

/// `EpisodeResult`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default)]
pub struct EpisodeResult {
    pub episode_id: String,
    pub success: bool,
    pub decisions: u32,
    pub path_length: f64,
    pub angle_path: f64,
    pub sim_time_s: f64,
    pub live: bool,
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
#[serde(default)]
pub struct SetAlias {
    pub alias: String,
}

/// `PlanRequest`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(default)]
pub struct PlanRequest {
    pub object: String,
    pub object_version: u32,
    pub pose: Option<Pose>,
    pub goal: Option<Pose>,
    pub model: String,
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
}

/// `UploadEpisodeRequest` without its lease.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct UploadEpisode {
    pub episode_json: String,
    pub live: bool,
    pub cell_id: String,
    pub abort_reason: String,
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

/// An episode to store.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NewEpisode {
    pub task_id: String,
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
