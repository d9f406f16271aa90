//! Episode types: an upload, a listing request, the record the store
//! keeps, and the episode with its trajectory as the API returns it.

use super::{Pose, Vec2};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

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
