//! Tasks in the store: leases, heartbeats and the reaper counting attempts,
//! exactly-once completion and stale leases, cancel, idempotent submit,
//! pagination with filters, checkpoints following the task across leases,
//! and an epoch without a loss (NaN) stored and read back.

use crate::common::step;
use crate::{TestDb, eval_spec, open, train_spec};
use switchpush_server::store::{StoreError, now_ms};
use switchpush_server::types::*;

on_both_stores!(
    lease_heartbeat_and_requeue_count_attempts,
    completion_is_recorded_exactly_once_and_stale_leases_are_rejected,
    cancel_queued_at_once_and_leased_through_heartbeat,
    submit_with_an_idempotency_key_is_idempotent,
    list_tasks_paginates_newest_first_with_filters,
    checkpoints_replace_and_follow_the_task_across_leases,
    an_epoch_without_a_loss_is_stored_and_read_back,
);

async fn lease_heartbeat_and_requeue_count_attempts(dir: TestDb) {
    let store = open(&dir).await;
    let (task, _) = step("submit", store.submit(&train_spec("T", 1, 1), None))
        .await
        .unwrap();
    assert_eq!(task.state, TaskState::Queued);
    // A worker for other kinds gets nothing.
    assert!(
        step("lease", store.lease("w1", &[TaskKind::Evaluate], 30))
            .await
            .unwrap()
            .is_none()
    );
    let lease = step("lease", store.lease("w1", &[TaskKind::Train], 1))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(lease.task.id, task.id);
    assert_eq!(lease.task.state, TaskState::Leased);
    assert_eq!(lease.task.attempts, 1);
    assert_eq!(lease.task.worker_id, "w1");
    assert!(step("lease", store.lease("w2", &[], 30)).await.unwrap().is_none());
    let hb = step("hb", store.heartbeat(&lease.lease_id)).await.unwrap();
    assert!(!hb.cancel_requested);
    assert!(hb.expires_unix_ms >= lease.expires_unix_ms);
    // Not yet expired: nothing to requeue.
    assert!(
        step("reap", store.requeue_expired(now_ms() - 5_000))
            .await
            .unwrap()
            .is_empty()
    );
    // Lapsed.
    let ids = step("reap", store.requeue_expired(now_ms() + 10_000)).await.unwrap();
    assert_eq!(ids, vec![task.id.clone()]);
    let t = step("get", store.task(&task.id)).await.unwrap();
    assert_eq!(t.state, TaskState::Queued);
    assert_eq!(t.attempts, 1);
    // The old lease is stale now.
    assert!(matches!(
        step("hb", store.heartbeat(&lease.lease_id)).await,
        Err(StoreError::StaleLease { .. })
    ));
    // Second and third lapses: the task fails after max_attempts = 3.
    for attempt in 2..=3 {
        let l = step("lease", store.lease("w2", &[], 1)).await.unwrap().unwrap();
        assert_eq!(l.task.attempts, attempt);
        step("reap", store.requeue_expired(now_ms() + 10_000)).await.unwrap();
    }
    let t = step("get", store.task(&task.id)).await.unwrap();
    assert_eq!(t.state, TaskState::Failed);
    // Quarantined, saying why (issue 11): not a bare "lease expired".
    assert!(
        t.error
            .starts_with("quarantined after 3 attempts that ended without a result (max_attempts = 3)"),
        "{}",
        t.error
    );
    assert!(t.error.contains("worker \"w2\""), "{}", t.error);
    let states: Vec<EventBody> = step("events", store.events_after(&task.id, 0, 100))
        .await
        .unwrap()
        .into_iter()
        .map(|e| e.event)
        .collect();
    assert_eq!(states.first(), Some(&EventBody::State(TaskState::Queued)));
    assert_eq!(states.last(), Some(&EventBody::State(TaskState::Failed)));
    let workers = step("workers", store.workers()).await.unwrap();
    assert_eq!(workers.len(), 2);
}

async fn completion_is_recorded_exactly_once_and_stale_leases_are_rejected(dir: TestDb) {
    let store = open(&dir).await;
    // A training task: it needs no stored episodes to succeed.
    let (task, _) = step("submit", store.submit(&train_spec("T", 1, 1), None))
        .await
        .unwrap();
    let old = step("lease", store.lease("w1", &[], 1)).await.unwrap().unwrap();
    step("reap", store.requeue_expired(now_ms() + 10_000)).await.unwrap();
    let new = step("lease", store.lease("w2", &[], 30)).await.unwrap().unwrap();
    assert_eq!(new.task.id, task.id);
    // The first worker's late completion is rejected.
    let late = Outcome {
        success: true,
        result_json: r#"{"who":"w1"}"#.into(),
        ..Default::default()
    };
    assert!(matches!(
        step("complete", store.complete(&old.lease_id, &late)).await,
        Err(StoreError::StaleLease { .. })
    ));
    // Progress moves it to RUNNING.
    step(
        "progress",
        store.report_progress(&new.lease_id, &[EventBody::State(TaskState::Running)]),
    )
    .await
    .unwrap();
    assert_eq!(
        step("get", store.task(&task.id)).await.unwrap().state,
        TaskState::Running
    );
    let ok = Outcome {
        success: true,
        result_json: r#"{"who":"w2"}"#.into(),
        ..Default::default()
    };
    let done = step("complete", store.complete(&new.lease_id, &ok)).await.unwrap();
    assert_eq!(done.state, TaskState::Succeeded);
    // A retry (even with another outcome) returns the recorded one.
    let retry = Outcome {
        success: false,
        error: "boom".into(),
        ..Default::default()
    };
    let again = step("complete", store.complete(&new.lease_id, &retry)).await.unwrap();
    assert_eq!(again, done);
    assert_eq!(again.result_json, r#"{"who":"w2"}"#);
    let finals = step("events", store.events_after(&task.id, 0, 100))
        .await
        .unwrap()
        .into_iter()
        .filter(|e| e.event == EventBody::State(TaskState::Succeeded))
        .count();
    assert_eq!(finals, 1);
    // Unknown leases are not found.
    assert!(matches!(
        step("complete", store.complete("nope", &ok)).await,
        Err(StoreError::NotFound { field: "lease_id", .. })
    ));
}

async fn cancel_queued_at_once_and_leased_through_heartbeat(dir: TestDb) {
    let store = open(&dir).await;
    let (a, _) = step("submit", store.submit(&eval_spec(1), None)).await.unwrap();
    let c = step("cancel", store.cancel(&a.id)).await.unwrap();
    assert_eq!(c.state, TaskState::Cancelled);
    assert!(step("lease", store.lease("w", &[], 30)).await.unwrap().is_none());

    let (b, _) = step("submit", store.submit(&eval_spec(2), None)).await.unwrap();
    let l = step("lease", store.lease("w", &[], 30)).await.unwrap().unwrap();
    let c = step("cancel", store.cancel(&b.id)).await.unwrap();
    assert_eq!(c.state, TaskState::Leased);
    assert!(c.cancel_requested);
    assert!(step("hb", store.heartbeat(&l.lease_id)).await.unwrap().cancel_requested);
    let done = step(
        "complete",
        store.complete(
            &l.lease_id,
            &Outcome {
                cancelled: true,
                ..Default::default()
            },
        ),
    )
    .await
    .unwrap();
    assert_eq!(done.state, TaskState::Cancelled);
    // Cancelling a finished task changes nothing.
    assert_eq!(step("cancel", store.cancel(&b.id)).await.unwrap(), done);
    assert!(matches!(
        step("cancel", store.cancel("missing")).await,
        Err(StoreError::NotFound { field: "id", .. })
    ));
}

async fn submit_with_an_idempotency_key_is_idempotent(dir: TestDb) {
    let store = open(&dir).await;
    let (a, created) = step("submit", store.submit(&eval_spec(1), Some("k1"))).await.unwrap();
    assert!(created);
    let (b, created) = step("submit", store.submit(&eval_spec(1), Some("k1"))).await.unwrap();
    assert!(!created);
    assert_eq!(a, b);
    assert!(matches!(
        step("submit", store.submit(&eval_spec(2), Some("k1"))).await,
        Err(StoreError::Conflict {
            field: "idempotency_key",
            ..
        })
    ));
    let page = step(
        "list",
        store.list_tasks(TaskState::Unspecified, TaskKind::Unspecified, 0, ""),
    )
    .await
    .unwrap();
    assert_eq!(page.tasks.len(), 1);
}

async fn list_tasks_paginates_newest_first_with_filters(dir: TestDb) {
    let store = open(&dir).await;
    let mut ids = Vec::new();
    for i in 0..7 {
        let spec = if i % 2 == 0 {
            train_spec("L", 1, i)
        } else {
            eval_spec(i)
        };
        ids.push(step("submit", store.submit(&spec, None)).await.unwrap().0.id);
    }
    let mut seen = Vec::new();
    let mut token = String::new();
    loop {
        let page = step(
            "list",
            store.list_tasks(TaskState::Unspecified, TaskKind::Unspecified, 3, &token),
        )
        .await
        .unwrap();
        assert!(page.tasks.len() <= 3);
        seen.extend(page.tasks.iter().map(|t| t.id.clone()));
        if page.next_page_token.is_empty() {
            break;
        }
        token = page.next_page_token;
    }
    ids.reverse();
    assert_eq!(seen, ids);
    let trains = step("list", store.list_tasks(TaskState::Queued, TaskKind::Train, 100, ""))
        .await
        .unwrap();
    assert_eq!(trains.tasks.len(), 4);
    assert!(trains.tasks.iter().all(|t| t.kind == TaskKind::Train));
    assert!(matches!(
        step(
            "list",
            store.list_tasks(TaskState::Unspecified, TaskKind::Unspecified, 5000, "")
        )
        .await,
        Err(StoreError::Invalid { field: "page_size", .. })
    ));
    assert!(matches!(
        step(
            "list",
            store.list_tasks(TaskState::Unspecified, TaskKind::Unspecified, 5, "garbage")
        )
        .await,
        Err(StoreError::Invalid {
            field: "page_token",
            ..
        })
    ));
}

async fn checkpoints_replace_and_follow_the_task_across_leases(dir: TestDb) {
    let store = open(&dir).await;
    step("submit", store.submit(&train_spec("T", 1, 3), None))
        .await
        .unwrap();
    let l1 = step("lease", store.lease("w", &[], 1)).await.unwrap().unwrap();
    assert!(step("get", store.checkpoint(&l1.lease_id)).await.unwrap().is_none());
    step("put", store.put_checkpoint(&l1.lease_id, 1, b"one", None))
        .await
        .unwrap();
    step("put", store.put_checkpoint(&l1.lease_id, 2, b"two", None))
        .await
        .unwrap();
    step("reap", store.requeue_expired(now_ms() + 10_000)).await.unwrap();
    let l2 = step("lease", store.lease("w2", &[], 30)).await.unwrap().unwrap();
    let c = step("get", store.checkpoint(&l2.lease_id)).await.unwrap().unwrap();
    assert_eq!((c.epoch, c.data.as_slice()), (2, b"two".as_slice()));
}

/// An epoch without a gradient update has no loss (NaN): its event is
/// stored, read back with the NaN, and shown as `null` in JSON. (serde_json
/// writes NaN as null and used to refuse to read it back: the task's events,
/// its watch and its dashboard page all failed with DATA_LOSS.)
async fn an_epoch_without_a_loss_is_stored_and_read_back(dir: TestDb) {
    let store = open(&dir).await;
    let (task, _) = step("submit", store.submit(&train_spec("T", 1, 1), None))
        .await
        .unwrap();
    let lease = step("lease", store.lease("w1", &[], 30)).await.unwrap().unwrap();
    let epoch = EpochMetrics {
        epoch: 1,
        success_rate: 0.5,
        epsilon: 0.5,
        loss: f64::NAN,
        wall_time_s: 0.1,
    };
    step(
        "progress",
        store.report_progress(&lease.lease_id, &[EventBody::Epoch(epoch)]),
    )
    .await
    .unwrap();
    let events = step("events", store.events_after(&task.id, 0, 100)).await.unwrap();
    let read = events
        .iter()
        .find_map(|e| match &e.event {
            EventBody::Epoch(m) => Some(*m),
            _ => None,
        })
        .expect("the epoch event");
    assert!(read.loss.is_nan(), "{read:?}");
    assert_eq!((read.epoch, read.success_rate), (1, 0.5));
    let json = serde_json::to_value(read).unwrap();
    assert_eq!(json["loss"], serde_json::Value::Null);
    store.close().await;
}
