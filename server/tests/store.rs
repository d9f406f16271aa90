//! Unit tests of the SQLite store: object versioning, built-ins, leases and
//! the reaper, exactly-once completion, cancel, idempotent submit,
//! pagination, model versions and aliases, foreign keys.

mod common;

use common::step;
use switchpush_core::Object;
use switchpush_server::store::{Store, StoreError, StoreOptions, now_ms};
use switchpush_server::types::*;

async fn open(dir: &tempfile::TempDir) -> Store {
    step("open", Store::open(&dir.path().join("s.db"), StoreOptions::default()))
        .await
        .expect("open")
}

fn train_spec(object: &str, version: u32, seed: u64) -> TaskSpec {
    TaskSpec::Train(TrainSpec {
        object: object.into(),
        object_version: version,
        method: Method::SpMpc,
        seed,
        ..Default::default()
    })
}

fn eval_spec(seed: u64) -> TaskSpec {
    TaskSpec::Evaluate(EvaluateSpec {
        object: "T".into(),
        object_version: 1,
        selector: "greedy".into(),
        method: Method::SpMpc,
        episodes: 10,
        seed,
        ..Default::default()
    })
}

#[tokio::test]
async fn builtins_present_once_after_reopen() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(&dir).await;
    let names: Vec<String> = step("list", store.list_objects())
        .await
        .unwrap()
        .into_iter()
        .map(|o| o.name)
        .collect();
    assert_eq!(names, vec!["L", "T", "trapezoid", "triangle"]);
    store.close().await;
    let store = open(&dir).await;
    let objects = step("list", store.list_objects()).await.unwrap();
    assert_eq!(objects.len(), 4);
    for o in objects {
        assert!(o.builtin);
        assert_eq!(o.version, 1);
        let rebuilt = Object::from_spec(&o.spec).unwrap();
        assert_eq!(rebuilt.push_points().len(), 6);
    }
}

#[tokio::test]
async fn object_versions_increase_and_identical_spec_is_not_a_new_version() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(&dir).await;
    let square = |side: f64| switchpush_core::ObjectSpec {
        name: "square".into(),
        polygon: vec![[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]],
        com: None,
        h: None,
        pusher_radius: None,
        push_points: None,
    };
    let v1 = step("reg", store.register_object(&square(0.1))).await.unwrap();
    assert_eq!(v1.version, 1);
    let again = step("reg", store.register_object(&square(0.1))).await.unwrap();
    assert_eq!(again.version, 1);
    let v2 = step("reg", store.register_object(&square(0.12))).await.unwrap();
    assert_eq!(v2.version, 2);
    assert_eq!(step("get", store.object("square", 0)).await.unwrap().version, 2);
    assert_eq!(step("get", store.object("square", 1)).await.unwrap().spec, square(0.1));
    match step("get", store.object("square", 9)).await {
        Err(StoreError::NotFound { field: "version", .. }) => {}
        other => panic!("expected NotFound version, got {other:?}"),
    }
    match step("get", store.object("hexagon", 0)).await {
        Err(StoreError::NotFound { field: "name", .. }) => {}
        other => panic!("expected NotFound name, got {other:?}"),
    }
    let mut builtin = Object::builtin("T").unwrap().to_spec();
    builtin.pusher_radius = Some(0.01);
    assert!(matches!(
        step("reg", store.register_object(&builtin)).await,
        Err(StoreError::Invalid { field: "name", .. })
    ));
}

#[tokio::test]
async fn lease_heartbeat_and_requeue_count_attempts() {
    let dir = tempfile::tempdir().unwrap();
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

#[tokio::test]
async fn completion_is_recorded_exactly_once_and_stale_leases_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(&dir).await;
    let (task, _) = step("submit", store.submit(&eval_spec(1), None)).await.unwrap();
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

#[tokio::test]
async fn cancel_queued_at_once_and_leased_through_heartbeat() {
    let dir = tempfile::tempdir().unwrap();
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

#[tokio::test]
async fn submit_with_an_idempotency_key_is_idempotent() {
    let dir = tempfile::tempdir().unwrap();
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

#[tokio::test]
async fn list_tasks_paginates_newest_first_with_filters() {
    let dir = tempfile::tempdir().unwrap();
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

#[tokio::test]
async fn model_versions_have_checked_sha256_lineage_and_aliases() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(&dir).await;
    let new = |weights: &[u8], parent: Option<String>| NewModelVersion {
        object: "T".into(),
        object_version: 1,
        method: Method::SpMpc,
        seed: u64::MAX,
        hyperparameters_json: r#"{"lr":0.001}"#.into(),
        metrics_json: r#"{"success":0.9}"#.into(),
        parent_id: parent,
        weights: weights.to_vec(),
        expected_sha256: None,
        task_id: None,
    };
    let a = step("insert", store.insert_model_version(&new(b"weights-a", None)))
        .await
        .unwrap();
    use sha2::Digest;
    assert_eq!(a.sha256, hex::encode(sha2::Sha256::digest(b"weights-a")));
    assert_eq!(a.seed, u64::MAX);
    assert_eq!(a.size_bytes, 9);
    let b = step(
        "insert",
        store.insert_model_version(&new(b"weights-b", Some(a.id.clone()))),
    )
    .await
    .unwrap();
    assert_eq!(b.parent_id, a.id);
    let mut bad = new(b"x", None);
    bad.expected_sha256 = Some("00".repeat(32));
    assert!(matches!(
        step("insert", store.insert_model_version(&bad)).await,
        Err(StoreError::Invalid { field: "sha256", .. })
    ));
    assert!(matches!(
        step("insert", store.insert_model_version(&new(b"y", Some("nope".into())))).await,
        Err(StoreError::NotFound { field: "parent_id", .. })
    ));
    assert_eq!(step("weights", store.model_weights(&b.id)).await.unwrap(), b"weights-b");
    let listed: Vec<String> = step("list", store.list_models(Some("T")))
        .await
        .unwrap()
        .into_iter()
        .map(|m| m.id)
        .collect();
    assert_eq!(listed, vec![b.id.clone(), a.id.clone()]);
    assert!(step("list", store.list_models(Some("L"))).await.unwrap().is_empty());
    let with = step("alias", store.set_alias(&a.id, "production")).await.unwrap();
    assert_eq!(with.aliases, vec!["production"]);
    assert_eq!(
        step("by alias", store.model_by_alias("T", "production"))
            .await
            .unwrap()
            .id,
        a.id
    );
    step("alias", store.set_alias(&b.id, "production")).await.unwrap();
    assert_eq!(
        step("by alias", store.model_by_alias("T", "production"))
            .await
            .unwrap()
            .id,
        b.id
    );
    assert!(
        step("get", store.model_version(&a.id))
            .await
            .unwrap()
            .aliases
            .is_empty()
    );
    assert!(matches!(
        step("alias", store.set_alias(&a.id, "bad alias")).await,
        Err(StoreError::Invalid { field: "alias", .. })
    ));
}

#[tokio::test]
async fn foreign_keys_are_enforced() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(&dir).await;
    let fk: i64 = sqlx::query_scalar("PRAGMA foreign_keys")
        .fetch_one(store.pool())
        .await
        .unwrap();
    assert_eq!(fk, 1);
    let mode: String = sqlx::query_scalar("PRAGMA journal_mode")
        .fetch_one(store.pool())
        .await
        .unwrap();
    assert_eq!(mode.to_lowercase(), "wal");
    let r = sqlx::query(
        "INSERT INTO task_events (task_id, seq, unix_ms, payload_json) VALUES ('no-such-task', 1, 0, '{}')",
    )
    .execute(store.pool())
    .await;
    assert!(r.is_err(), "an event of a missing task must be refused");
    let r = sqlx::query(
        "INSERT INTO tasks (id, kind, state, spec_json, object, object_version, created_ms, updated_ms) \
         VALUES ('t', 'train', 'queued', '{}', 'hexagon', 1, 0, 0)",
    )
    .execute(store.pool())
    .await;
    assert!(r.is_err(), "a task of a missing object version must be refused");
    assert!(matches!(
        step("submit", store.submit(&train_spec("hexagon", 1, 0), None)).await,
        Err(StoreError::NotFound { field: "object", .. })
    ));
    let e = step(
        "episode",
        store.insert_episode(&NewEpisode {
            task_id: "missing".into(),
            success: true,
            metrics_json: "{}".into(),
            trajectory_json: "{}".into(),
            ..Default::default()
        }),
    )
    .await;
    assert!(matches!(e, Err(StoreError::NotFound { field: "task_id", .. })));
}

#[tokio::test]
async fn checkpoints_replace_and_follow_the_task_across_leases() {
    let dir = tempfile::tempdir().unwrap();
    let store = open(&dir).await;
    step("submit", store.submit(&train_spec("T", 1, 3), None))
        .await
        .unwrap();
    let l1 = step("lease", store.lease("w", &[], 1)).await.unwrap().unwrap();
    assert!(step("get", store.checkpoint(&l1.lease_id)).await.unwrap().is_none());
    step("put", store.put_checkpoint(&l1.lease_id, 1, b"one"))
        .await
        .unwrap();
    step("put", store.put_checkpoint(&l1.lease_id, 2, b"two"))
        .await
        .unwrap();
    step("reap", store.requeue_expired(now_ms() + 10_000)).await.unwrap();
    let l2 = step("lease", store.lease("w2", &[], 30)).await.unwrap().unwrap();
    let c = step("get", store.checkpoint(&l2.lease_id)).await.unwrap().unwrap();
    assert_eq!((c.epoch, c.data.as_slice()), (2, b"two".as_slice()));
}
