//! Worker types (`worker.proto`, `WorkerInfo` of `tasks.proto`): a task's
//! completion, a granted lease, a training checkpoint, and the workers
//! seen.

use super::Task;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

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
