//! # switchpush-worker
//!
//! A worker of the switchpush service: `slots` concurrent loops, each
//! leasing a task (`TRAIN` or `EVALUATE`, and `LIVE_EPISODE` with
//! [`WorkerConfig::live_episodes`]) from the server's `WorkerService`,
//! running it with `switchpush_core` on a blocking thread, and reporting
//! back:
//!
//! - **Train**: resumes from the task's server-side checkpoint when there is
//!   one (a re-leased task after a worker died), else starts afresh; after
//!   every epoch uploads a checkpoint and then reports the epoch's metrics;
//!   at the end runs the final evaluation, uploads the model file and
//!   completes with its model version (the loop is
//!   `switchpush_core::learn::train_loop`, as `switchpush train`'s). A
//!   worker killed mid-training loses at most the epoch in progress.
//! - **Evaluate**: downloads the model (or uses a `greedy`/`random`
//!   baseline), runs the episodes, uploads each one with its trajectory
//!   (coordinates rounded to 1e-6) and reports an `EpisodeResult` event per
//!   episode, and completes with the `switchpush eval --json` summary as
//!   `result_json`.
//! - **Live episode**: [`run_live_task`], the live executor's entry point.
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
//! `config_json` of a train task is a `TrainConfig` (missing fields take
//! their defaults) plus two worker keys: `eval_episodes` (episodes of the
//! final evaluation, default [`WorkerConfig::eval_episodes`]) and
//! `eval_seed` (default 7, as `switchpush train`).

pub mod live;
use serde_json::json;
use std::future::Future;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use switchpush_core::Object;
use switchpush_core::eval::{self, EvalConfig, EvalEpisode};
use switchpush_core::executor::{ExecConfig, Executor, GreedySelector, Method, RandomSelector, Selector};
use switchpush_core::learn::{
    EpochMetrics, LearnError, LoopEnd, LoopHooks, LoopPlan, ModelFile, QPolicy, TrainConfig, Trainer, train_loop,
};
use switchpush_proto::v1 as pb;
use switchpush_proto::v1::worker_service_client::WorkerServiceClient;
use switchpush_sdk::{AuthChannel, Bearer, SdkError};
use tokio::sync::{mpsc, watch};
use tonic::service::interceptor::InterceptedService;

/// The worker's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkerConfig {
    /// The server's gRPC URL, e.g. `http://127.0.0.1:50051`.
    pub server: String,
    /// A worker token (none: the server's worker role is open).
    pub token: Option<String>,
    /// This worker's name, recorded with the tasks it runs (slot `i > 0` of
    /// a multi-slot worker is `worker_id/i`).
    pub worker_id: String,
    /// Tasks run concurrently.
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
    /// Also lease live-episode tasks (they run in [`run_live_task`]).
    pub live_episodes: bool,
    /// Where the lab cells are on zenoh (default: connect to
    /// tcp/127.0.0.1:7447, multicast scouting off).
    pub zenoh: switchpush_cell::ZenohOptions,
    /// The live executor's timeouts and safety settings.
    pub live: live::LiveConfig,
}

impl WorkerConfig {
    /// Defaults for a server URL: one slot, 30 s leases, a heartbeat every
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

/// Runs the worker until `shutdown` resolves (tasks then running are
/// abandoned to their leases).
pub async fn run(config: WorkerConfig, shutdown: impl Future<Output = ()>) -> Result<(), WorkerError> {
    if config.slots == 0 {
        return Err(WorkerError::Config {
            field: "slots",
            message: "must be at least 1".into(),
        });
    }
    if config.lease_seconds > 600 {
        return Err(WorkerError::Config {
            field: "lease_seconds",
            message: format!("must be 0 to 600, got {}", config.lease_seconds),
        });
    }
    let lease = Duration::from_secs(if config.lease_seconds == 0 {
        30
    } else {
        config.lease_seconds as u64
    });
    if config.heartbeat.is_zero() || config.heartbeat >= lease {
        return Err(WorkerError::Config {
            field: "heartbeat",
            message: format!("must be positive and shorter than the lease ({lease:?})"),
        });
    }
    if config.worker_id.is_empty() {
        return Err(WorkerError::Config {
            field: "worker_id",
            message: "must not be empty".into(),
        });
    }
    std::fs::create_dir_all(&config.work_dir).map_err(|e| WorkerError::Io {
        path: config.work_dir.display().to_string(),
        message: e.to_string(),
    })?;
    let channel = switchpush_sdk::lazy_channel(&config.server)?;
    let worker = WorkerServiceClient::new(InterceptedService::new(channel, Bearer::new(config.token.as_deref())?))
        .max_encoding_message_size(switchpush_sdk::MAX_MESSAGE_BYTES)
        .max_decoding_message_size(switchpush_sdk::MAX_MESSAGE_BYTES);
    let ctx = Arc::new(Ctx { config, worker });
    tracing::info!(worker = %ctx.config.worker_id, server = %ctx.config.server, slots = ctx.config.slots, "worker started");

    let (stop_tx, stop_rx) = watch::channel(false);
    let mut set = tokio::task::JoinSet::new();
    for slot in 0..ctx.config.slots {
        set.spawn(slot_loop(ctx.clone(), slot, stop_rx.clone()));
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

async fn slot_loop(ctx: Arc<Ctx>, slot: usize, mut stop: watch::Receiver<bool>) {
    let id = if slot == 0 {
        ctx.config.worker_id.clone()
    } else {
        format!("{}/{slot}", ctx.config.worker_id)
    };
    let mut failures = 0u32;
    loop {
        if *stop.borrow() {
            return;
        }
        let req = pb::LeaseTaskRequest {
            worker_id: id.clone(),
            kinds: leased_kinds(&ctx.config),
            lease_seconds: ctx.config.lease_seconds,
        };
        let mut worker = ctx.worker.clone();
        let lease = tokio::select! {
            r = worker.lease_task(req) => r,
            _ = stopped(&mut stop) => return,
        };
        match lease {
            Ok(resp) => {
                failures = 0;
                let resp = resp.into_inner();
                match resp.task {
                    Some(task) => run_task(&ctx, &id, task, resp.lease_id, stop.clone()).await,
                    None => {
                        if nap(ctx.config.poll_interval, &mut stop).await {
                            return;
                        }
                    }
                }
            }
            Err(status) => {
                failures += 1;
                if failures == 1 || failures.is_multiple_of(30) {
                    tracing::warn!(worker = %id, error = %SdkError::from(status), "lease failed; retrying");
                }
                let backoff = Duration::from_millis(200 * u64::from(failures.min(10)));
                if nap(backoff, &mut stop).await {
                    return;
                }
            }
        }
    }
}

/// The task kinds this worker leases.
fn leased_kinds(config: &WorkerConfig) -> Vec<i32> {
    let mut kinds = vec![pb::TaskKind::Train as i32, pb::TaskKind::Evaluate as i32];
    if config.live_episodes {
        kinds.push(pb::TaskKind::LiveEpisode as i32);
    }
    kinds
}

/// A message from a task's blocking thread.
enum Msg {
    /// A progress note (`progress_json`).
    Progress(serde_json::Value),
    /// An epoch ended: its checkpoint, then its metrics.
    Epoch {
        checkpoint: Vec<u8>,
        metrics: pb::EpochMetrics,
    },
    /// An episode ended: the upload (its `lease_id` is filled in by the
    /// supervisor; a live one sets `live`, `cell_id`, `abort_reason`), then
    /// the event (its `episode_id` filled in from the upload).
    Episode {
        upload: pb::UploadEpisodeRequest,
        result: pb::EpisodeResult,
    },
}

/// What a blocking job produced.
struct Finish {
    result_json: String,
    model: Option<Vec<u8>>,
}

enum Outcome {
    Done(Finish),
    Failed(String),
    Cancelled,
    /// The worker stopped or lost the lease: leave the task to its lease.
    Abandoned,
}

/// Sets a flag when dropped: the blocking thread stops when its supervisor
/// goes away (a killed worker).
struct RaiseOnDrop(Arc<AtomicBool>);

impl Drop for RaiseOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::SeqCst);
    }
}

fn lease_gone(e: &tonic::Status) -> bool {
    matches!(e.code(), tonic::Code::NotFound | tonic::Code::FailedPrecondition)
}

struct Job {
    tx: mpsc::Sender<Msg>,
    cancel: Arc<AtomicBool>,
}

impl Job {
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::SeqCst)
    }

    /// Sends a message; `Err` when the supervisor is gone.
    fn send(&self, m: Msg) -> Result<(), String> {
        self.tx.blocking_send(m).map_err(|_| "the worker stopped".to_string())
    }
}

async fn run_task(ctx: &Arc<Ctx>, worker_id: &str, task: pb::Task, lease_id: String, stop: watch::Receiver<bool>) {
    tracing::info!(worker = worker_id, task = %task.id, kind = ?task.kind(), attempt = task.attempts, "task leased");
    let mut w = ctx.worker.clone();
    let running = pb::TaskEvent {
        event: Some(pb::task_event::Event::State(pb::TaskState::Running as i32)),
        ..Default::default()
    };
    if let Err(e) = w
        .report_progress(pb::ReportProgressRequest {
            lease_id: lease_id.clone(),
            events: vec![running],
        })
        .await
    {
        tracing::warn!(task = %task.id, error = %e, "could not report RUNNING");
        if lease_gone(&e) {
            return;
        }
    }
    let outcome = match &task.spec {
        Some(pb::task::Spec::LiveEpisode(spec)) => run_live_task(ctx, &task, spec, &lease_id, stop).await,
        _ => match prepare(ctx, &task, &lease_id).await {
            Ok(job) => supervise(ctx, &lease_id, stop, job).await,
            Err(e) => Outcome::Failed(e),
        },
    };
    let mut req = pb::CompleteTaskRequest {
        lease_id: lease_id.clone(),
        ..Default::default()
    };
    match outcome {
        Outcome::Abandoned => {
            tracing::info!(task = %task.id, "task abandoned to its lease");
            return;
        }
        Outcome::Cancelled => req.cancelled = true,
        Outcome::Failed(e) => {
            tracing::warn!(task = %task.id, error = %e, "task failed");
            req.error = e;
        }
        Outcome::Done(finish) => {
            req.success = true;
            req.result_json = finish.result_json;
            if let Some(model) = finish.model {
                match w
                    .upload_model(pb::UploadModelRequest {
                        lease_id: lease_id.clone(),
                        data: model,
                        parent_id: String::new(),
                    })
                    .await
                {
                    Ok(m) => req.model_version = m.into_inner().id,
                    Err(e) if lease_gone(&e) => return,
                    Err(e) => {
                        req.success = false;
                        req.result_json.clear();
                        req.error = format!("uploading the model: {}", SdkError::from(e));
                    }
                }
            }
        }
    }
    // The server records a completion once, so retrying is safe.
    for attempt in 0..5u64 {
        match w.complete_task(req.clone()).await {
            Ok(t) => {
                let t = t.into_inner();
                tracing::info!(task = %t.id, state = ?t.state(), "task completed");
                return;
            }
            Err(e) if lease_gone(&e) || e.code() == tonic::Code::InvalidArgument => {
                tracing::warn!(task = %task.id, error = %e, "completion refused");
                return;
            }
            Err(e) => {
                tracing::warn!(task = %task.id, error = %e, "completion failed; retrying");
                tokio::time::sleep(Duration::from_millis(300 * (attempt + 1))).await;
            }
        }
    }
}

type JobFn = Box<dyn FnOnce(Job) -> Result<Finish, String> + Send>;

/// Fetches what a task needs (object, checkpoint, model) and returns the
/// blocking job that runs it.
async fn prepare(ctx: &Arc<Ctx>, task: &pb::Task, lease_id: &str) -> Result<JobFn, String> {
    match &task.spec {
        Some(pb::task::Spec::Train(spec)) => {
            let object = fetch_object(ctx, &spec.object, spec.object_version).await?;
            let cp = ctx
                .worker
                .clone()
                .get_checkpoint(pb::GetCheckpointRequest {
                    lease_id: lease_id.to_string(),
                })
                .await
                .map_err(|e| format!("fetching the checkpoint: {}", SdkError::from(e)))?
                .into_inner();
            let dir = ctx.config.work_dir.join(&task.id);
            std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            let spec = spec.clone();
            let checkpoint = cp.found.then_some(cp.data);
            let eval_default = ctx.config.eval_episodes;
            let attempt = task.attempts;
            Ok(Box::new(move |job| {
                let r = train_job(&job, object, &spec, checkpoint, &dir, eval_default, attempt);
                let _ = std::fs::remove_dir_all(&dir);
                r
            }))
        }
        Some(pb::task::Spec::Evaluate(spec)) => {
            let object = fetch_object(ctx, &spec.object, spec.object_version).await?;
            let model = if spec.model.is_empty() {
                None
            } else {
                let data = fetch_model(ctx, &spec.model)
                    .await
                    .map_err(|e| format!("evaluate.model: downloading {}: {e}", spec.model))?;
                Some(data)
            };
            let spec = spec.clone();
            Ok(Box::new(move |job| evaluate_job(&job, object, &spec, model)))
        }
        Some(pb::task::Spec::LiveEpisode(_)) => Err("live episodes run in run_live_task".into()),
        None => Err("the task has no spec".into()),
    }
}

/// The core object of a stored object version.
pub fn object_from_proto(o: &pb::ObjectVersion) -> Result<Object, String> {
    if o.builtin {
        return Object::builtin(&o.name).map_err(|e| e.to_string());
    }
    let spec = switchpush_core::ObjectSpec {
        name: o.name.clone(),
        polygon: o.polygon.iter().map(|p| [p.x, p.y]).collect(),
        com: o.com.as_ref().map(|c| [c.x, c.y]),
        h: (!o.h_derived).then_some(o.h),
        pusher_radius: Some(o.pusher_radius),
        push_points: Some(switchpush_core::object::PushPointsSpec::Given(
            o.push_points
                .iter()
                .map(|p| p.position.as_ref().map_or([0.0, 0.0], |v| [v.x, v.y]))
                .collect(),
        )),
    };
    Object::from_spec(&spec).map_err(|e| format!("object {} v{}: {e}", o.name, o.version))
}

/// An object version, read through `WorkerService` (with the worker
/// token).
async fn fetch_object(ctx: &Ctx, name: &str, version: u32) -> Result<Object, String> {
    let req = pb::GetObjectRequest {
        name: name.to_string(),
        version,
    };
    match ctx.worker.clone().get_object(req).await {
        Ok(o) => object_from_proto(&o.into_inner()),
        // A server without the call still has the built-in objects.
        Err(e) if e.code() == tonic::Code::Unimplemented => {
            Object::builtin(name).map_err(|_| format!("fetching object {name} v{version}: {}", SdkError::from(e)))
        }
        Err(e) => Err(format!("fetching object {name} v{version}: {}", SdkError::from(e))),
    }
}

/// A model file by version id, downloaded through `WorkerService` and
/// checked against the version's size and sha256.
async fn fetch_model(ctx: &Ctx, id: &str) -> Result<Vec<u8>, SdkError> {
    fetch_model_version(ctx, id, None).await
}

/// Downloads a model version by id or, failing that and given the object,
/// by the object's alias (e.g. `production`).
async fn fetch_model_version(ctx: &Ctx, id: &str, object: Option<&str>) -> Result<Vec<u8>, SdkError> {
    let mut w = ctx.worker.clone();
    let req = pb::GetModelRequest {
        id: id.to_string(),
        ..Default::default()
    };
    let version = match (w.get_model(req).await, object) {
        (Ok(v), _) => v.into_inner(),
        (Err(e), Some(object)) if e.code() == tonic::Code::NotFound || e.code() == tonic::Code::InvalidArgument => {
            let req = pb::GetModelRequest {
                object: object.to_string(),
                alias: id.to_string(),
                ..Default::default()
            };
            w.get_model(req).await?.into_inner()
        }
        (Err(e), _) => return Err(e.into()),
    };
    let req = pb::GetModelRequest {
        id: version.id.clone(),
        ..Default::default()
    };
    let mut stream = w.download_model(req).await?.into_inner();
    switchpush_sdk::collect_model(&version, &mut stream).await
}

/// A downloaded model file's executor settings and policy for `object`;
/// errors name `field`.
fn model_policy(data: &[u8], object: &Object, field: &str) -> Result<(ExecConfig, QPolicy), String> {
    let text = std::str::from_utf8(data).map_err(|_| format!("{field}: not UTF-8"))?;
    let file = ModelFile::parse(text, field).map_err(|e| e.to_string())?;
    let exec = file.exec;
    let policy = QPolicy::from_model(file, object).map_err(|e| format!("{field}: {e}"))?;
    Ok((exec, policy))
}

/// The progress event of an episode (its id is filled in from the upload).
fn episode_result(ep: &EvalEpisode, live: bool) -> pb::EpisodeResult {
    pb::EpisodeResult {
        episode_id: String::new(),
        success: ep.success,
        decisions: ep.decisions as u32,
        path_length: ep.path_length,
        angle_path: ep.angle_path,
        sim_time_s: ep.sim_time_s,
        live,
    }
}

// ----- live episodes -----

/// Runs a `LIVE_EPISODE` task (leased only with
/// [`WorkerConfig::live_episodes`]) on its cell over zenoh: fetches the
/// object and model, opens the cell ([`live::CellLink`]), runs one episode
/// from wherever the object is to the goal on a blocking thread under
/// [`supervise`] (heartbeats; a cancel from the API halts the pusher), and
/// uploads the episode with its trajectory, marked live with its cell and
/// any abort reason.
///
/// The task succeeds when the episode ran to an end (its `success` says
/// whether the object reached the goal); it fails when the episode was
/// aborted (stale mocap, a lost cell, a refused command), with the reason;
/// it is cancelled on a cancel.
async fn run_live_task(
    ctx: &Arc<Ctx>,
    task: &pb::Task,
    spec: &pb::LiveEpisodeSpec,
    lease_id: &str,
    stop: watch::Receiver<bool>,
) -> Outcome {
    match prepare_live(ctx, task, spec).await {
        Ok(job) => supervise(ctx, lease_id, stop, job).await,
        Err(e) => Outcome::Failed(e),
    }
}

async fn prepare_live(ctx: &Arc<Ctx>, task: &pb::Task, spec: &pb::LiveEpisodeSpec) -> Result<JobFn, String> {
    switchpush_cell::keys::validate_cell_id(&spec.cell_id).map_err(|e| format!("live_episode.{e}"))?;
    let Some(goal) = spec.goal.as_ref() else {
        return Err("live_episode.goal: is missing".into());
    };
    let goal = switchpush_core::Pose::new(goal.x, goal.y, goal.theta);
    let object = fetch_object(ctx, &spec.object, spec.object_version).await?;
    let (exec, policy) = if spec.model.is_empty() {
        (ExecConfig::default(), None)
    } else {
        let data = fetch_model_version(ctx, &spec.model, Some(&spec.object))
            .await
            .map_err(|e| format!("live_episode.model: downloading {}: {e}", spec.model))?;
        let (exec, policy) = model_policy(&data, &object, "live_episode.model")?;
        (exec, Some(policy))
    };
    let session = ctx
        .config
        .zenoh
        .open()
        .await
        .map_err(|e| format!("opening zenoh: {e}"))?;
    let live_config = ctx.config.live.clone();
    let cell_id = spec.cell_id.clone();
    let model = spec.model.clone();
    tracing::info!(task = %task.id, cell = %cell_id, "live episode");
    Ok(Box::new(move |job| {
        let mut link = live::CellLink::open(&session, &cell_id, live_config).map_err(|e| e.to_string())?;
        link.set_cancel_flag(job.cancel.clone());
        let mut selector: Box<dyn Selector> = match policy {
            Some(p) => Box::new(p),
            None => Box::new(GreedySelector),
        };
        let start = link.latest_pose();
        let r = live::run_live_episode(&mut link, &object, goal, selector.as_mut(), exec).map_err(|e| e.to_string())?;
        let e = &r.episode;
        let ep = EvalEpisode::of(start, 0, e);
        let mut v = serde_json::to_value(&ep).map_err(|e| e.to_string())?;
        v["end"] = json!(e.end);
        v["final_pose"] = json!(e.final_pose);
        v["goal"] = json!(e.goal);
        v["rounds"] = serde_json::to_value(&e.rounds).unwrap_or(json!([]));
        v["trajectory"] = trajectory_json(&e.trajectory);
        v["latency_us"] = json!(r.latency);
        job.send(Msg::Episode {
            upload: pb::UploadEpisodeRequest {
                episode_json: v.to_string(),
                live: true,
                cell_id: cell_id.clone(),
                abort_reason: e.abort_reason.clone().unwrap_or_default(),
                ..Default::default()
            },
            result: episode_result(&ep, true),
        })?;
        if let Some(reason) = &e.abort_reason {
            return Err(format!("the live episode was aborted: {reason}"));
        }
        let result = json!({
            "success": e.success,
            "end": e.end,
            "cell": cell_id,
            "model": model,
            "decisions": e.decisions,
            "path_length": e.path_length,
            "final_pose": e.final_pose,
            "wall_time_s": e.wall_time_s,
            "latency_us": r.latency,
        });
        Ok(Finish {
            result_json: result.to_string(),
            model: None,
        })
    }))
}

/// Runs a blocking job, relaying its messages, heartbeating, and handling
/// cancellation and shutdown.
async fn supervise(ctx: &Arc<Ctx>, lease_id: &str, mut stop: watch::Receiver<bool>, job: JobFn) -> Outcome {
    let cancel = Arc::new(AtomicBool::new(false));
    let _guard = RaiseOnDrop(cancel.clone());
    let (tx, mut rx) = mpsc::channel::<Msg>(4);
    let handle = tokio::task::spawn_blocking({
        let cancel = cancel.clone();
        move || job(Job { tx, cancel })
    });
    let mut w = ctx.worker.clone();
    let mut beat = tokio::time::interval(ctx.config.heartbeat);
    beat.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    beat.tick().await;
    let mut cancelled = false;
    let lease = || lease_id.to_string();
    loop {
        tokio::select! {
            msg = rx.recv() => {
                let Some(msg) = msg else { break };
                let r = match msg {
                    Msg::Progress(v) => w.report_progress(pb::ReportProgressRequest {
                        lease_id: lease(),
                        events: vec![pb::TaskEvent {
                            event: Some(pb::task_event::Event::ProgressJson(v.to_string())),
                            ..Default::default()
                        }],
                    }).await.map(|_| ()),
                    Msg::Epoch { checkpoint, metrics } => {
                        let epoch = metrics.epoch;
                        match w.upload_checkpoint(pb::UploadCheckpointRequest { lease_id: lease(), epoch, data: checkpoint }).await {
                            Ok(_) => w.report_progress(pb::ReportProgressRequest {
                                lease_id: lease(),
                                events: vec![pb::TaskEvent {
                                    event: Some(pb::task_event::Event::Epoch(metrics)),
                                    ..Default::default()
                                }],
                            }).await.map(|_| ()),
                            Err(e) => Err(e),
                        }
                    }
                    Msg::Episode { mut upload, mut result } => {
                        upload.lease_id = lease();
                        result.live = upload.live;
                        match w.upload_episode(upload).await {
                            Ok(r) => {
                                result.episode_id = r.into_inner().episode_id;
                                w.report_progress(pb::ReportProgressRequest {
                                    lease_id: lease(),
                                    events: vec![pb::TaskEvent {
                                        event: Some(pb::task_event::Event::Episode(result)),
                                        ..Default::default()
                                    }],
                                }).await.map(|_| ())
                            }
                            Err(e) => Err(e),
                        }
                    }
                };
                if let Err(e) = r {
                    cancel.store(true, Ordering::SeqCst);
                    if lease_gone(&e) {
                        return Outcome::Abandoned;
                    }
                    return Outcome::Failed(format!("reporting progress: {}", SdkError::from(e)));
                }
            }
            _ = beat.tick() => {
                match w.heartbeat(pb::HeartbeatRequest { lease_id: lease() }).await {
                    Ok(r) => {
                        if r.into_inner().cancel_requested && !cancelled {
                            tracing::info!(lease = lease_id, "cancel requested");
                            cancelled = true;
                            cancel.store(true, Ordering::SeqCst);
                        }
                    }
                    Err(e) if lease_gone(&e) => {
                        cancel.store(true, Ordering::SeqCst);
                        return Outcome::Abandoned;
                    }
                    Err(e) => tracing::warn!(lease = lease_id, error = %e, "heartbeat failed"),
                }
            }
            _ = stopped(&mut stop) => {
                cancel.store(true, Ordering::SeqCst);
                return Outcome::Abandoned;
            }
        }
    }
    let result = handle.await;
    if cancelled {
        return Outcome::Cancelled;
    }
    match result {
        Ok(Ok(finish)) => Outcome::Done(finish),
        Ok(Err(e)) => Outcome::Failed(e),
        Err(e) => Outcome::Failed(format!("the task's thread panicked: {e}")),
    }
}

fn core_method(m: i32) -> Option<Method> {
    match pb::Method::try_from(m).unwrap_or_default() {
        pb::Method::Unspecified => None,
        pb::Method::SpMpc => Some(Method::SpMpc),
        pb::Method::SpPp => Some(Method::SpPp),
    }
}

/// A train spec's `config_json`: the `TrainConfig` and the worker's
/// `eval_episodes` and `eval_seed`.
pub fn parse_train_config(text: &str) -> Result<(TrainConfig, Option<usize>, Option<u64>), String> {
    if text.trim().is_empty() {
        return Ok((TrainConfig::default(), None, None));
    }
    let mut v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| format!("train.config_json: not valid JSON: {e}"))?;
    let map = v
        .as_object_mut()
        .ok_or_else(|| "train.config_json: must be a JSON object".to_string())?;
    let take_u64 = |map: &mut serde_json::Map<String, serde_json::Value>, k: &str| -> Result<Option<u64>, String> {
        match map.remove(k) {
            None => Ok(None),
            Some(x) => x
                .as_u64()
                .map(Some)
                .ok_or_else(|| format!("train.config_json.{k}: must be a non-negative integer")),
        }
    };
    let episodes = take_u64(map, "eval_episodes")?.map(|n| n as usize);
    let seed = take_u64(map, "eval_seed")?;
    let config: TrainConfig =
        serde_json::from_value(v).map_err(|e| format!("train.config_json: not a valid TrainConfig: {e}"))?;
    config.validate().map_err(|e| format!("train.config_json.{e}"))?;
    Ok((config, episodes, seed))
}

fn train_job(
    job: &Job,
    object: Object,
    spec: &pb::TrainSpec,
    checkpoint: Option<Vec<u8>>,
    dir: &Path,
    eval_default: usize,
    attempt: u32,
) -> Result<Finish, String> {
    let (config, eval_episodes, eval_seed) = parse_train_config(&spec.config_json)?;
    let eval_episodes = eval_episodes.unwrap_or(eval_default);
    let eval_seed = eval_seed.unwrap_or(7);
    let ckpt = dir.join("train.ckpt");
    let resumed = checkpoint.is_some();
    let mut trainer = match checkpoint {
        Some(data) => {
            std::fs::write(&ckpt, data).map_err(|e| format!("{}: {e}", ckpt.display()))?;
            Trainer::resume(&ckpt, object).map_err(|e| format!("resuming from the checkpoint: {e}"))?
        }
        None => {
            let exec = ExecConfig {
                method: core_method(spec.method).unwrap_or_default(),
                ..ExecConfig::default()
            };
            Trainer::new(object, exec, config, spec.seed).map_err(|e| e.to_string())?
        }
    };
    job.send(Msg::Progress(json!({
        "attempt": attempt,
        "resumed": resumed,
        "start_epoch": trainer.epoch(),
    })))?;
    // As `switchpush train`: a fixed number of epochs, or to the targets
    // within the hard cap.
    let plan = LoopPlan {
        epochs: (spec.epochs > 0).then_some(spec.epochs as usize),
        max_epochs: None,
        eval_episodes,
        eval_seed,
    };
    let mut hooks = TrainHooks { job, ckpt: &ckpt };
    let out = match train_loop(&mut trainer, &plan, &mut hooks).map_err(|JobError(e)| e)? {
        LoopEnd::Finished(out) => out,
        LoopEnd::Cancelled => return Err("cancelled".into()),
    };
    let model = out.model;
    let bytes = serde_json::to_vec_pretty(&model).map_err(|e| e.to_string())?;
    let p = trainer.progress();
    let result = json!({
        "object": trainer.executor().object().name(),
        "method": trainer.executor().config().method,
        "seed": trainer.seed(),
        "epochs": trainer.epoch(),
        "resumed": resumed,
        "targets_met": out.targets_met,
        "train_target_epoch": p.train_target_epoch,
        "targets_met_epoch": p.targets_met_epoch,
        "updates": trainer.updates(),
        "wall_s": model.metrics.wall_s,
        "final_eval": out.final_eval,
    });
    Ok(Finish {
        result_json: result.to_string(),
        model: Some(bytes),
    })
}

/// A training job's error: a message.
struct JobError(String);

impl From<LearnError> for JobError {
    fn from(e: LearnError) -> JobError {
        JobError(e.to_string())
    }
}

/// The worker's side of the training loop: after every epoch a checkpoint
/// then the epoch's metrics go to the server; a cancel request stops it.
struct TrainHooks<'a> {
    job: &'a Job,
    ckpt: &'a Path,
}

impl LoopHooks for TrainHooks<'_> {
    type Error = JobError;

    fn epoch_done(&mut self, trainer: &Trainer, m: &EpochMetrics) -> Result<(), JobError> {
        trainer.save_checkpoint(self.ckpt)?;
        let data = std::fs::read(self.ckpt).map_err(|e| JobError(format!("{}: {e}", self.ckpt.display())))?;
        self.job
            .send(Msg::Epoch {
                checkpoint: data,
                metrics: pb::EpochMetrics {
                    epoch: m.epoch as u32,
                    success_rate: m.train_success,
                    epsilon: m.epsilon,
                    loss: m.mean_loss.unwrap_or(f64::NAN),
                    wall_time_s: m.wall_s,
                },
            })
            .map_err(JobError)
    }

    fn cancelled(&mut self) -> bool {
        self.job.cancelled()
    }
}

/// Rounds to 1e-6 (µm, µrad, µs): an uploaded trajectory's precision.
fn micro(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

/// An episode's trajectory as `episode_json`'s `trajectory`.
pub fn trajectory_json(points: &[switchpush_core::executor::TrajectoryPoint]) -> serde_json::Value {
    points
        .iter()
        .map(|p| {
            json!({
                "t": micro(p.t),
                "pose": [micro(p.pose[0]), micro(p.pose[1]), micro(p.pose[2])],
                "pusher": [micro(p.pusher[0]), micro(p.pusher[1])],
                "round": p.round,
            })
        })
        .collect()
}

fn evaluate_job(job: &Job, object: Object, spec: &pb::EvaluateSpec, model: Option<Vec<u8>>) -> Result<Finish, String> {
    let (exec_config, policy) = match model {
        Some(data) => {
            let (mut exec, policy) = model_policy(&data, &object, "evaluate.model")?;
            if let Some(m) = core_method(spec.method) {
                exec.method = m;
            }
            (exec, Some(policy))
        }
        None => (
            ExecConfig {
                method: core_method(spec.method).unwrap_or_default(),
                ..ExecConfig::default()
            },
            None,
        ),
    };
    let selector_name = if policy.is_some() {
        format!("model {}", spec.model)
    } else if spec.selector.is_empty() {
        "greedy".to_string()
    } else {
        spec.selector.clone()
    };
    let random = match selector_name.as_str() {
        "greedy" => false,
        "random" => true,
        _ if policy.is_some() => false,
        other => return Err(format!("evaluate.selector: unknown selector {other:?}")),
    };
    let exec = Executor::new(object, exec_config).map_err(|e| e.to_string())?;
    let config = EvalConfig {
        episodes: if spec.episodes == 0 {
            120
        } else {
            spec.episodes as usize
        },
        seed: spec.seed,
        ..EvalConfig::default()
    };
    // `eval::evaluate`, one episode at a time so each is reported.
    let mut episodes = Vec::with_capacity(config.episodes);
    for (start, seed) in eval::starts(&exec, &config) {
        if job.cancelled() {
            return Err("cancelled".into());
        }
        let mut selector: Box<dyn Selector> = match &policy {
            Some(p) => Box::new(p.clone()),
            None if random => Box::new(RandomSelector::new(seed)),
            None => Box::new(GreedySelector),
        };
        // Recorded, for the trajectory: recording changes nothing else.
        let run = exec.start(start, config.goal, seed, true).map_err(|e| e.to_string())?;
        let e = exec.run_to_end(run, selector.as_mut()).map_err(|e| e.to_string())?;
        let ep = EvalEpisode::of(start, seed, &e);
        let mut v = serde_json::to_value(&ep).map_err(|e| e.to_string())?;
        v["rounds"] = serde_json::to_value(&e.rounds).unwrap_or(json!([]));
        v["trajectory"] = trajectory_json(&e.trajectory);
        job.send(Msg::Episode {
            upload: pb::UploadEpisodeRequest {
                episode_json: v.to_string(),
                ..Default::default()
            },
            result: episode_result(&ep, false),
        })?;
        episodes.push(ep);
    }
    let summary = eval::summarise(&episodes);
    let mut v = json!(summary);
    v["object"] = json!(exec.object().name());
    v["selector"] = json!(selector_name);
    v["method"] = json!(exec.config().method);
    v["seed"] = json!(spec.seed);
    Ok(Finish {
        result_json: v.to_string(),
        model: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn train_config_json_takes_worker_keys_and_defaults() {
        let (c, n, s) = parse_train_config(r#"{"episodes_per_epoch": 3, "eval_episodes": 5}"#).unwrap();
        assert_eq!(c.episodes_per_epoch, 3);
        assert_eq!((n, s), (Some(5), None));
        assert_eq!(parse_train_config("").unwrap().0, TrainConfig::default());
        assert!(
            parse_train_config(r#"{"nope": 1}"#)
                .unwrap_err()
                .starts_with("train.config_json")
        );
        assert!(parse_train_config("[1]").is_err());
    }

    #[test]
    fn builtin_objects_round_trip_through_the_proto() {
        let o = pb::ObjectVersion {
            name: "T".into(),
            builtin: true,
            ..Default::default()
        };
        assert_eq!(object_from_proto(&o).unwrap().name(), "T");
    }

    #[test]
    fn live_episodes_are_leased_only_when_asked_for() {
        let mut c = WorkerConfig::new("http://127.0.0.1:1");
        let kinds = leased_kinds(&c);
        assert!(kinds.contains(&(pb::TaskKind::Train as i32)) && kinds.contains(&(pb::TaskKind::Evaluate as i32)));
        assert!(!kinds.contains(&(pb::TaskKind::LiveEpisode as i32)));
        c.live_episodes = true;
        assert!(leased_kinds(&c).contains(&(pb::TaskKind::LiveEpisode as i32)));
    }

    #[test]
    fn trajectories_upload_in_the_servers_format_rounded_to_micro_units() {
        let p = switchpush_core::executor::TrajectoryPoint {
            t: 0.123_456_789,
            pose: [0.1, -0.000_000_4, 1.234_567_89],
            pusher: [1.000_000_6, 2.0],
            round: 3,
        };
        let v = trajectory_json(&[p]);
        assert_eq!(
            v,
            json!([{"t": 0.123457, "pose": [0.1, -0.0, 1.234568], "pusher": [1.000001, 2.0], "round": 3}])
        );
    }

    /// A live task with a bad spec fails naming the field, before any
    /// network call (the server here does not exist).
    #[tokio::test]
    async fn a_bad_live_task_fails_naming_the_field() {
        let config = WorkerConfig::new("http://127.0.0.1:1");
        let channel = switchpush_sdk::lazy_channel(&config.server).unwrap();
        let worker = WorkerServiceClient::new(InterceptedService::new(channel, Bearer::new(None).unwrap()));
        let ctx = Arc::new(Ctx { config, worker });
        let goal = Some(pb::Pose {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        });
        for (spec, want) in [
            (
                pb::LiveEpisodeSpec {
                    cell_id: "cell-1".into(),
                    object: "T".into(),
                    ..Default::default()
                },
                "live_episode.goal: is missing",
            ),
            (
                pb::LiveEpisodeSpec {
                    cell_id: "a/b".into(),
                    object: "T".into(),
                    goal,
                    ..Default::default()
                },
                "live_episode.cell_id:",
            ),
        ] {
            let task = pb::Task {
                id: "t1".into(),
                spec: Some(pb::task::Spec::LiveEpisode(spec.clone())),
                ..Default::default()
            };
            let (_tx, rx) = watch::channel(false);
            let out = tokio::time::timeout(Duration::from_secs(10), run_live_task(&ctx, &task, &spec, "lease", rx))
                .await
                .expect("in time");
            match out {
                Outcome::Failed(e) => assert!(e.starts_with(want), "{e}"),
                _ => panic!("expected a failure"),
            }
        }
    }
}
