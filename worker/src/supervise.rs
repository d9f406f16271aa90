//! Running one job: the messages a job thread sends its supervisor, and
//! the supervisor, which relays them to the server (checkpoints, epochs,
//! episodes), heartbeats the lease, and turns a cancel or a shutdown into
//! the job's cancel flag.

use crate::lease::lease_gone;
use crate::threads::{JobPriority, spawn_job};
use crate::{Ctx, stopped};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use switchpush_proto::v1 as pb;
use switchpush_sdk::SdkError;
use tokio::sync::{mpsc, watch};

/// A message from a task's blocking thread.
pub(crate) enum Msg {
    /// A progress note (`progress_json`).
    Progress(serde_json::Value),
    /// An epoch ended: its checkpoint and its metrics, uploaded together.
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
pub(crate) struct Finish {
    pub(crate) result_json: String,
    pub(crate) model: Option<Vec<u8>>,
}

pub(crate) enum Outcome {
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

pub(crate) struct Job {
    tx: mpsc::Sender<Msg>,
    pub(crate) cancel: Arc<AtomicBool>,
}

impl Job {
    pub(crate) fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::SeqCst)
    }

    /// A job whose messages go to `tx` and that is never cancelled.
    #[cfg(test)]
    pub(crate) fn for_test(tx: mpsc::Sender<Msg>) -> Job {
        Job {
            tx,
            cancel: Arc::new(AtomicBool::new(false)),
        }
    }

    /// Sends a message; `Err` when the supervisor is gone.
    pub(crate) fn send(&self, m: Msg) -> Result<(), String> {
        self.tx.blocking_send(m).map_err(|_| "the worker stopped".to_string())
    }
}

pub(crate) type JobFn = Box<dyn FnOnce(Job) -> Result<Finish, String> + Send>;

/// Runs a job on its own OS thread at `priority` ([`spawn_job`]),
/// relaying its messages, heartbeating, and handling cancellation and
/// shutdown.
pub(crate) async fn supervise(
    ctx: &Arc<Ctx>,
    lease_id: &str,
    mut stop: watch::Receiver<bool>,
    priority: JobPriority,
    job: JobFn,
) -> Outcome {
    let cancel = Arc::new(AtomicBool::new(false));
    let _guard = RaiseOnDrop(cancel.clone());
    let (tx, mut rx) = mpsc::channel::<Msg>(4);
    let name = match priority {
        JobPriority::Live => "live-episode",
        JobPriority::Background => "train-eval-job",
    };
    let handle = match spawn_job(name, priority, {
        let cancel = cancel.clone();
        move || job(Job { tx, cancel })
    }) {
        Ok(h) => h,
        Err(e) => return Outcome::Failed(format!("starting the job's thread: {e}")),
    };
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
                    // The checkpoint and its epoch's event in one call (one
                    // transaction): a worker dying between the two can
                    // neither lose the event nor have it repeated by the
                    // attempt that resumes from the checkpoint.
                    Msg::Epoch { checkpoint, metrics } => w
                        .upload_checkpoint(pb::UploadCheckpointRequest {
                            lease_id: lease(),
                            epoch: metrics.epoch,
                            data: checkpoint,
                            metrics: Some(metrics),
                        })
                        .await
                        .map(|_| ()),
                    Msg::Episode { mut upload, mut result } => {
                        upload.lease_id = lease();
                        result.live = upload.live;
                        result.index = upload.index;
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
        Ok(Ok(Ok(finish))) => Outcome::Done(finish),
        Ok(Ok(Err(e))) => Outcome::Failed(e),
        Ok(Err(panic)) => Outcome::Failed(format!("the task's thread panicked: {panic}")),
        Err(_) => Outcome::Failed("the task's thread ended without a result".into()),
    }
}
