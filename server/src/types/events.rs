//! Task event types (`TaskEvent` of `tasks.proto`): state changes, epoch
//! metrics, episode results and progress, and how their numbers read back
//! from the JSON the store keeps.

use super::TaskState;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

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
