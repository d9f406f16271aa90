//! The worker's slots: which kinds of task each one leases
//! ([`slot_plan`]), the lease loop, and running a leased task to its
//! completion report.
//!
//! Training slots lease `TRAIN` and `EVALUATE`; live slots (with
//! `live_episodes`) lease only `LIVE_EPISODE`, so a live task never waits
//! behind training on the same worker.

use crate::jobs::prepare;
use crate::live_task::run_live_task;
use crate::supervise::{Outcome, supervise};
use crate::threads::JobPriority;
use crate::{Ctx, WorkerConfig, nap, stopped};
use std::sync::Arc;
use std::time::Duration;
use switchpush_proto::v1 as pb;
use switchpush_sdk::SdkError;
use tokio::sync::watch;

/// What a slot is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlotKind {
    /// Training and evaluation tasks.
    Training,
    /// Live-episode tasks only.
    Live,
}

/// One slot of a worker: its name on the server and the kinds it leases.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SlotPlan {
    pub kind: SlotKind,
    /// The `worker_id` it leases with.
    pub worker_id: String,
    /// `TaskKind` values it asks for.
    pub kinds: Vec<i32>,
}

/// The slots a worker runs: `slots` training slots, then (with
/// `live_episodes`) `live_slots` live slots.
pub fn slot_plan(config: &WorkerConfig) -> Vec<SlotPlan> {
    let base = &config.worker_id;
    let mut plan: Vec<SlotPlan> = (0..config.slots)
        .map(|i| SlotPlan {
            kind: SlotKind::Training,
            worker_id: if i == 0 { base.clone() } else { format!("{base}/{i}") },
            kinds: vec![pb::TaskKind::Train as i32, pb::TaskKind::Evaluate as i32],
        })
        .collect();
    if config.live_episodes {
        plan.extend((0..config.live_slots).map(|j| SlotPlan {
            kind: SlotKind::Live,
            worker_id: if j == 0 {
                format!("{base}/live")
            } else {
                format!("{base}/live{j}")
            },
            kinds: vec![pb::TaskKind::LiveEpisode as i32],
        }));
    }
    plan
}

pub(crate) fn lease_gone(e: &tonic::Status) -> bool {
    matches!(e.code(), tonic::Code::NotFound | tonic::Code::FailedPrecondition)
}

/// One slot: leases a task of its kinds, runs it, and again, until
/// stopped.
pub(crate) async fn slot_loop(ctx: Arc<Ctx>, slot: SlotPlan, mut stop: watch::Receiver<bool>) {
    let id = slot.worker_id;
    let kinds = slot.kinds;
    let mut failures = 0u32;
    loop {
        if *stop.borrow() {
            return;
        }
        let req = pb::LeaseTaskRequest {
            worker_id: id.clone(),
            kinds: kinds.clone(),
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
                    // A stop abandons the task wherever it is (fetching
                    // what it needs included): dropping the supervisor
                    // raises the job's cancel flag, and the lease lapses.
                    Some(task) => {
                        let mut on_stop = stop.clone();
                        tokio::select! {
                            _ = run_task(&ctx, &id, task, resp.lease_id, stop.clone()) => {}
                            _ = stopped(&mut on_stop) => return,
                        }
                    }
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

pub(crate) async fn run_task(
    ctx: &Arc<Ctx>,
    worker_id: &str,
    task: pb::Task,
    lease_id: String,
    stop: watch::Receiver<bool>,
) {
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
            Ok(job) => supervise(ctx, &lease_id, stop, JobPriority::Background, job).await,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn live_tasks_are_leased_only_on_live_slots_and_only_when_asked_for() {
        let live = pb::TaskKind::LiveEpisode as i32;
        let mut c = WorkerConfig::new("http://127.0.0.1:1");
        c.worker_id = "w".into();
        c.slots = 2;
        let plan = slot_plan(&c);
        assert_eq!(plan.len(), 2);
        assert!(
            plan.iter()
                .all(|s| s.kind == SlotKind::Training && !s.kinds.contains(&live))
        );
        assert_eq!(plan[1].worker_id, "w/1");
        c.live_episodes = true;
        c.live_slots = 2;
        let plan = slot_plan(&c);
        assert_eq!(plan.len(), 4);
        let ids: Vec<&str> = plan.iter().map(|s| s.worker_id.as_str()).collect();
        assert_eq!(ids, ["w", "w/1", "w/live", "w/live1"]);
        for s in &plan {
            match s.kind {
                SlotKind::Live => assert_eq!(s.kinds, vec![live]),
                SlotKind::Training => assert!(
                    !s.kinds.contains(&live)
                        && s.kinds.contains(&(pb::TaskKind::Train as i32))
                        && s.kinds.contains(&(pb::TaskKind::Evaluate as i32))
                ),
            }
        }
    }
}
