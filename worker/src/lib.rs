//! # switchpush-worker
//!
//! A worker of the switchpush service: concurrent **slots**, each a loop
//! leasing a task from the server's `WorkerService`, running it with
//! `switchpush_core` on a dedicated OS thread, and reporting back.
//!
//! ## Slots, threads and priorities
//!
//! - [`WorkerConfig::slots`] **training slots** lease `TRAIN` and
//!   `EVALUATE` tasks, never live ones.
//! - With [`WorkerConfig::live_episodes`], [`WorkerConfig::live_slots`]
//!   (default 1) more **live slots** lease only `LIVE_EPISODE` tasks. A
//!   live slot is never taken by training, so a worker that leases live
//!   episodes always has room for one however much training it runs.
//! - Every job runs on its own OS thread ([`threads`]), not on a tokio
//!   worker or blocking-pool thread: a live episode's control loop
//!   ([`live::run_live_episode`]) at the process's priority, training and
//!   evaluation at nice +10 (their whole computation stays on that
//!   thread: see [`threads`] on burn's backend). The async side (leases,
//!   heartbeats, uploads) stays on the tokio runtime, which a lowered job
//!   cannot starve.
//!
//! ## Tasks
//!
//! - **Train**: resumes from the task's server-side checkpoint when there is
//!   one (a re-leased task after a worker died), else starts afresh; after
//!   every epoch uploads a checkpoint with the epoch's metrics (one call:
//!   the server stores both in one transaction, so a resumed task never
//!   reports an epoch twice); at the end runs the final evaluation, uploads
//!   the model file and completes with its model version (the loop is
//!   `switchpush_core::learn::train_loop`, as `switchpush train`'s). A
//!   worker killed mid-training loses at most the epoch in progress; a
//!   task stores one model version, whichever attempt uploads it first.
//! - **Evaluate**: downloads the model (or uses a `greedy`/`random`
//!   baseline), runs the episodes with the task's goal tolerances, uploads
//!   each one with its index in the task, its trajectory (coordinates
//!   rounded to 1e-6), its `end` and `reason` ([`reasons`]) and reports an
//!   `EpisodeResult` event per episode, and completes with the `switchpush
//!   eval --json` summary (and the tolerances used) as `result_json`. A
//!   re-leased evaluation runs every episode again (they are deterministic
//!   given the seed): the server replaces the earlier attempt's episode at
//!   each index, so the task ends with exactly its N episodes.
//! - **Live episode**: one episode on a cell over zenoh
//!   ([`live`]), with the task's goal tolerances; the uploaded episode
//!   always carries its abort reason when it was aborted.
//!
//! Heartbeats run on a timer while a task runs; a heartbeat saying
//! `cancel_requested` stops the task at the next epoch/episode boundary and
//! completes it as cancelled. On shutdown a running task is abandoned: its
//! lease lapses and the server re-queues it.
//!
//! The worker token authenticates `WorkerService`, which also serves the
//! reads a task needs (objects, model versions and files): a worker needs
//! no client token.
//!
//! `config_json` of a train task (the server writes a typed
//! `TrainSpec.config` there as JSON too) is a `TrainConfig` (missing fields
//! take their defaults) plus two worker keys: `eval_episodes` (episodes of the
//! final evaluation, 0 to 10 000, default [`WorkerConfig::eval_episodes`])
//! and `eval_seed` (default 7, as `switchpush train`). It is parsed and
//! bounded by `TrainConfig::from_task_json`, which the server also runs at
//! submit: unknown keys and out-of-range values never reach a worker.

mod cells;
mod ddpg_jobs;
mod jobs;
mod lease;
pub mod live;
mod live_task;
pub mod reasons;
mod supervise;
pub mod threads;

pub use jobs::{object_from_proto, parse_train_config, trajectory_json};
pub use lease::{SlotKind, SlotPlan, slot_plan};

use std::future::Future;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use switchpush_proto::v1::worker_service_client::WorkerServiceClient;
use switchpush_sdk::{AuthChannel, Bearer, SdkError};
use tokio::sync::watch;
use tonic::service::interceptor::InterceptedService;

/// Most live slots a worker may have (each drives one cell at a time).
pub const MAX_LIVE_SLOTS: usize = 64;

/// The worker's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkerConfig {
    /// The server's gRPC URL, e.g. `http://127.0.0.1:50051`.
    pub server: String,
    /// A worker token (none: the server's worker role is open).
    pub token: Option<String>,
    /// This worker's name, recorded with the tasks it runs (training slot
    /// `i > 0` is `worker_id/i`, live slot `j` is `worker_id/live` for
    /// `j = 0`, else `worker_id/live{j}`).
    pub worker_id: String,
    /// Training slots: `TRAIN` and `EVALUATE` tasks run concurrently.
    pub slots: usize,
    /// Lease length asked for (1..=600 s; 0: the server's default).
    pub lease_seconds: u32,
    /// Heartbeat interval (well under the lease length).
    pub heartbeat: Duration,
    /// Scratch folder for checkpoints.
    pub work_dir: PathBuf,
    /// Pause between lease attempts when the queue is empty.
    pub poll_interval: Duration,
    /// Episodes of a training task's final evaluation unless its
    /// `config_json` says `eval_episodes`.
    pub eval_episodes: usize,
    /// Also lease live-episode tasks, on [`WorkerConfig::live_slots`] slots
    /// of their own.
    pub live_episodes: bool,
    /// Live slots (with `live_episodes`): each leases only `LIVE_EPISODE`
    /// tasks, so training never takes the room a live episode needs. 1 to
    /// [`MAX_LIVE_SLOTS`]; default 1.
    pub live_slots: usize,
    /// Where the lab cells are on zenoh (default: connect to
    /// tcp/127.0.0.1:7447, multicast scouting off).
    pub zenoh: switchpush_cell::ZenohOptions,
    /// The live executor's timeouts and safety settings.
    pub live: live::LiveConfig,
}

impl WorkerConfig {
    /// Defaults for a server URL: one training slot (and one live slot
    /// should `live_episodes` be set), 30 s leases, a heartbeat every
    /// 5 s, a scratch folder in the system temp folder, 120 final-evaluation
    /// episodes (as `switchpush train`).
    pub fn new(server: impl Into<String>) -> WorkerConfig {
        let worker_id = format!("worker-{}", std::process::id());
        WorkerConfig {
            server: server.into(),
            token: None,
            work_dir: std::env::temp_dir().join(format!("switchpush-{worker_id}")),
            worker_id,
            slots: 1,
            lease_seconds: 30,
            heartbeat: Duration::from_secs(5),
            poll_interval: Duration::from_millis(500),
            eval_episodes: 120,
            live_episodes: false,
            live_slots: 1,
            zenoh: switchpush_cell::ZenohOptions::controller(),
            live: live::LiveConfig::default(),
        }
    }
}

/// Why the worker could not run.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// A setting is wrong.
    #[error("{field}: {message}")]
    Config {
        /// The offending setting.
        field: &'static str,
        /// What is wrong with it.
        message: String,
    },
    /// Setting up the connection failed.
    #[error(transparent)]
    Sdk(#[from] SdkError),
    /// The scratch folder cannot be created.
    #[error("{path}: {message}")]
    Io {
        /// The path.
        path: String,
        /// The error.
        message: String,
    },
}

struct Ctx {
    config: WorkerConfig,
    worker: WorkerServiceClient<AuthChannel>,
}

fn config_error(field: &'static str, message: impl Into<String>) -> WorkerError {
    WorkerError::Config {
        field,
        message: message.into(),
    }
}

/// Checks the settings [`run`] needs.
pub fn validate(config: &WorkerConfig) -> Result<(), WorkerError> {
    if config.slots == 0 {
        return Err(config_error("slots", "must be at least 1"));
    }
    if config.live_episodes && config.live_slots == 0 {
        return Err(config_error(
            "live_slots",
            "must be at least 1 when live episodes are leased",
        ));
    }
    if config.live_slots > MAX_LIVE_SLOTS {
        return Err(config_error(
            "live_slots",
            format!("must be at most {MAX_LIVE_SLOTS}, got {}", config.live_slots),
        ));
    }
    if config.lease_seconds > 600 {
        return Err(config_error(
            "lease_seconds",
            format!("must be 0 to 600, got {}", config.lease_seconds),
        ));
    }
    let lease = Duration::from_secs(if config.lease_seconds == 0 {
        30
    } else {
        config.lease_seconds as u64
    });
    if config.heartbeat.is_zero() || config.heartbeat >= lease {
        return Err(config_error(
            "heartbeat",
            format!("must be positive and shorter than the lease ({lease:?})"),
        ));
    }
    if config.worker_id.is_empty() {
        return Err(config_error("worker_id", "must not be empty"));
    }
    Ok(())
}

/// Runs the worker until `shutdown` resolves (tasks then running are
/// abandoned to their leases).
pub async fn run(config: WorkerConfig, shutdown: impl Future<Output = ()>) -> Result<(), WorkerError> {
    validate(&config)?;
    std::fs::create_dir_all(&config.work_dir).map_err(|e| WorkerError::Io {
        path: config.work_dir.display().to_string(),
        message: e.to_string(),
    })?;
    let channel = switchpush_sdk::lazy_channel(&config.server)?;
    let worker = WorkerServiceClient::new(InterceptedService::new(channel, Bearer::new(config.token.as_deref())?))
        .max_encoding_message_size(switchpush_sdk::MAX_MESSAGE_BYTES)
        .max_decoding_message_size(switchpush_sdk::MAX_MESSAGE_BYTES);
    let ctx = Arc::new(Ctx { config, worker });
    let plan = slot_plan(&ctx.config);
    let live_slots = plan.iter().filter(|s| s.kind == SlotKind::Live).count();
    tracing::info!(
        worker = %ctx.config.worker_id,
        server = %ctx.config.server,
        slots = ctx.config.slots,
        live_slots,
        "worker started"
    );

    let (stop_tx, stop_rx) = watch::channel(false);
    let mut set = tokio::task::JoinSet::new();
    for slot in plan {
        set.spawn(lease::slot_loop(ctx.clone(), slot, stop_rx.clone()));
    }
    // A worker that drives cells tells the dashboard what they do.
    if ctx.config.live_episodes {
        set.spawn(cells::watch_cells(ctx.clone(), stop_rx.clone()));
    }
    tokio::select! {
        _ = shutdown => {}
        _ = async { while set.join_next().await.is_some() {} } => {}
    }
    let _ = stop_tx.send(true);
    while set.join_next().await.is_some() {}
    tracing::info!(worker = %ctx.config.worker_id, "worker stopped");
    Ok(())
}

/// Tells the server at `server` that the worker process `worker_id` has
/// died and why (`WorkerService.ReleaseWorker`), so the tasks it held end
/// their attempts now rather than when their leases lapse. For a worker's
/// supervisor (`switchpush serve` runs its embedded worker as a child
/// process); returns the tasks it held.
pub async fn release_worker(
    server: &str,
    token: Option<&str>,
    worker_id: &str,
    reason: &str,
) -> Result<Vec<String>, WorkerError> {
    let channel = switchpush_sdk::lazy_channel(server)?;
    let mut client = WorkerServiceClient::new(InterceptedService::new(channel, Bearer::new(token)?));
    let r = client
        .release_worker(switchpush_proto::v1::ReleaseWorkerRequest {
            worker_id: worker_id.to_string(),
            reason: reason.to_string(),
        })
        .await
        .map_err(SdkError::from)?;
    Ok(r.into_inner().task_ids)
}

async fn stopped(rx: &mut watch::Receiver<bool>) {
    while !*rx.borrow_and_update() {
        if rx.changed().await.is_err() {
            return;
        }
    }
}

/// Sleeps, or returns `true` early when stopped.
async fn nap(d: Duration, stop: &mut watch::Receiver<bool>) -> bool {
    tokio::select! {
        _ = tokio::time::sleep(d) => false,
        _ = stopped(stop) => true,
    }
}
