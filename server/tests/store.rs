//! Unit tests of the store, each run on SQLite (`sqlite::…`) and on
//! PostgreSQL (`postgres::…`, a fresh database of the server that
//! `scripts/with-postgres` starts): object versioning, built-ins, leases and
//! the reaper, exactly-once completion, cancel, idempotent submit,
//! pagination, model versions and aliases, foreign keys; nothing a
//! re-leased task does counted twice (episodes one per index, events
//! labelled by attempt, epochs once, one model version per task, lapsed
//! leases refused); and two stores on one PostgreSQL database (two servers)
//! never leasing or reaping a task twice.

mod common;

use common::step;
use switchpush_core::Object;
use switchpush_server::store::{Backend, Database, Store, StoreError, StoreOptions, now_ms};
use switchpush_server::types::*;

/// A test's database: an SQLite file in a temporary folder, or a fresh
/// PostgreSQL database.
struct TestDb {
    dir: tempfile::TempDir,
    db: Database,
}

impl TestDb {
    fn sqlite() -> TestDb {
        let dir = tempfile::tempdir().unwrap();
        let db = Database::Sqlite(dir.path().join("s.db"));
        TestDb { dir, db }
    }

    async fn postgres(label: &str) -> TestDb {
        let url = step("create database", switchpush_testkit::postgres::fresh_database(label)).await;
        TestDb {
            dir: tempfile::tempdir().unwrap(),
            db: Database::Postgres(url),
        }
    }
}

async fn open(dir: &TestDb) -> Store {
    step("open", Store::open(&dir.db, StoreOptions::default()))
        .await
        .expect("open")
}

/// Each test `async fn name(db: TestDb)` runs as `sqlite::name` and
/// `postgres::name`.
macro_rules! on_both_stores {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test]
                async fn $name() {
                    super::$name(super::TestDb::sqlite()).await
                }
            )*
        }
        mod postgres {
            $(
                #[tokio::test]
                async fn $name() {
                    super::$name(super::TestDb::postgres(stringify!($name)).await).await
                }
            )*
        }
    };
}

on_both_stores!(
    builtins_present_once_after_reopen,
    object_versions_increase_and_identical_spec_is_not_a_new_version,
    lease_heartbeat_and_requeue_count_attempts,
    completion_is_recorded_exactly_once_and_stale_leases_are_rejected,
    cancel_queued_at_once_and_leased_through_heartbeat,
    submit_with_an_idempotency_key_is_idempotent,
    list_tasks_paginates_newest_first_with_filters,
    model_versions_have_checked_sha256_lineage_and_aliases,
    foreign_keys_are_enforced,
    checkpoints_replace_and_follow_the_task_across_leases,
    a_re_leased_evaluation_has_exactly_one_episode_per_index,
    an_evaluation_succeeds_only_with_every_episode_stored,
    a_lapsed_lease_is_refused_before_the_reaper_runs,
    a_re_leased_task_never_repeats_an_event,
    a_task_stores_at_most_one_model_version,
    an_epoch_without_a_loss_is_stored_and_read_back,
    large_artefacts_go_to_the_blob_directory_and_are_checked_when_read,
);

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

async fn builtins_present_once_after_reopen(dir: TestDb) {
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

async fn object_versions_increase_and_identical_spec_is_not_a_new_version(dir: TestDb) {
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

async fn model_versions_have_checked_sha256_lineage_and_aliases(dir: TestDb) {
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
        lease_id: None,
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

async fn foreign_keys_are_enforced(dir: TestDb) {
    let store = open(&dir).await;
    if store.backend() == Backend::Sqlite {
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
    }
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
        store.insert_episode(
            "no-such-lease",
            &NewEpisode {
                success: true,
                metrics_json: "{}".into(),
                trajectory_json: "{}".into(),
                ..Default::default()
            },
        ),
    )
    .await;
    assert!(
        matches!(e, Err(StoreError::NotFound { field: "lease_id", .. })),
        "{e:?}"
    );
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

/// The field of an `Invalid` error.
fn invalid_field<T>(r: &Result<T, StoreError>) -> Option<&'static str> {
    match r {
        Err(StoreError::Invalid { field, .. }) => Some(field),
        _ => None,
    }
}

fn eval_of(episodes: u32) -> TaskSpec {
    TaskSpec::Evaluate(EvaluateSpec {
        object: "T".into(),
        object_version: 1,
        selector: "greedy".into(),
        method: Method::SpMpc,
        episodes,
        seed: 5,
        ..Default::default()
    })
}

/// An episode at `index`, tagged with who stored it.
fn episode(index: u32, tag: &str) -> NewEpisode {
    NewEpisode {
        index,
        success: index.is_multiple_of(2),
        metrics_json: serde_json::json!({"tag": tag, "index": index}).to_string(),
        trajectory_json: r#"{"trajectory":[],"rounds":[]}"#.into(),
        ..Default::default()
    }
}

fn tag(e: &EpisodeRecord) -> String {
    let m: serde_json::Value = serde_json::from_str(&e.metrics_json).unwrap();
    m["tag"].as_str().unwrap().to_string()
}

/// Issue 11, finding 2: an evaluation of 16 whose first attempt stored 5
/// episodes and lapsed, then ran whole again, has exactly 16 episodes, the
/// replaced ones saying attempt 2; the lapsed lease stores nothing.
async fn a_re_leased_evaluation_has_exactly_one_episode_per_index(dir: TestDb) {
    let store = open(&dir).await;
    let (task, _) = step("submit", store.submit(&eval_of(16), None)).await.unwrap();
    let first = step("lease", store.lease("w-a", &[], 30)).await.unwrap().unwrap();
    let mut first_ids = Vec::new();
    for i in 0..5 {
        let e = step("upload", store.insert_episode(&first.lease_id, &episode(i, "a")))
            .await
            .unwrap();
        assert_eq!((e.attempt, e.index), (1, Some(i)));
        first_ids.push(e.id);
    }
    // Worker A dies: its lease lapses and the task goes back to the queue.
    step("reap", store.requeue_expired(now_ms() + 60_000)).await.unwrap();
    let stale = step("stale upload", store.insert_episode(&first.lease_id, &episode(5, "a"))).await;
    assert!(matches!(stale, Err(StoreError::StaleLease { .. })), "{stale:?}");
    let second = step("lease", store.lease("w-b", &[], 30)).await.unwrap().unwrap();
    assert_eq!((second.task.id.as_str(), second.task.attempts), (task.id.as_str(), 2));
    // A's lease stays refused while B holds the task.
    let stale = step("stale upload", store.insert_episode(&first.lease_id, &episode(6, "a"))).await;
    assert!(matches!(stale, Err(StoreError::StaleLease { .. })), "{stale:?}");
    for i in 0..16 {
        let e = step("upload", store.insert_episode(&second.lease_id, &episode(i, "b")))
            .await
            .unwrap();
        assert_eq!((e.attempt, e.index), (2, Some(i)));
    }
    let stored = step("episodes", store.episodes(&task.id)).await.unwrap();
    assert_eq!(stored.len(), 16);
    let mut indices: Vec<u32> = stored.iter().map(|e| e.index.unwrap()).collect();
    indices.sort();
    assert_eq!(indices, (0..16).collect::<Vec<_>>());
    assert!(stored.iter().all(|e| e.attempt == 2 && tag(e) == "b"));
    assert!(
        stored.iter().all(|e| !first_ids.contains(&e.id)),
        "replaced episodes get new ids"
    );
    let (page, next) = step("list", store.list_episodes(&task.id, 100, "")).await.unwrap();
    assert_eq!((page.len(), next.as_str()), (16, ""));
    // A retry of the same upload gets the stored episode back; other
    // content at a stored index of this attempt is a conflict; an index
    // past the task's episodes is refused.
    let again = step("retry", store.insert_episode(&second.lease_id, &episode(3, "b")))
        .await
        .unwrap();
    assert_eq!(Some(&again), stored.iter().find(|e| e.index == Some(3)));
    let other = step("other", store.insert_episode(&second.lease_id, &episode(3, "c"))).await;
    assert!(
        matches!(other, Err(StoreError::Conflict { field: "index", .. })),
        "{other:?}"
    );
    let past = step("past", store.insert_episode(&second.lease_id, &episode(16, "b"))).await;
    assert_eq!(invalid_field(&past), Some("index"), "{past:?}");
    assert_eq!(step("episodes", store.episodes(&task.id)).await.unwrap().len(), 16);
    let done = step(
        "complete",
        store.complete(
            &second.lease_id,
            &Outcome {
                success: true,
                result_json: "{}".into(),
                ..Default::default()
            },
        ),
    )
    .await
    .unwrap();
    assert_eq!(done.state, TaskState::Succeeded, "{}", done.error);
}

/// An evaluation reported as a success without all its episodes stored is
/// recorded as a failure that says which are missing.
async fn an_evaluation_succeeds_only_with_every_episode_stored(dir: TestDb) {
    let store = open(&dir).await;
    let (task, _) = step("submit", store.submit(&eval_of(4), None)).await.unwrap();
    let l = step("lease", store.lease("w", &[], 30)).await.unwrap().unwrap();
    for i in [0, 2] {
        step("upload", store.insert_episode(&l.lease_id, &episode(i, "x")))
            .await
            .unwrap();
    }
    let ok = Outcome {
        success: true,
        result_json: "{}".into(),
        ..Default::default()
    };
    let done = step("complete", store.complete(&l.lease_id, &ok)).await.unwrap();
    assert_eq!(done.state, TaskState::Failed);
    assert!(
        done.error.contains("only 2 of the task's 4 episodes") && done.error.contains("index 1, 3"),
        "{}",
        done.error
    );
    assert_eq!(
        step("get", store.task(&task.id)).await.unwrap().state,
        TaskState::Failed
    );
}

/// A lease past its expiry holds nothing even before the reaper re-queues
/// its task: uploads, heartbeats, checkpoints and completion are refused.
async fn a_lapsed_lease_is_refused_before_the_reaper_runs(dir: TestDb) {
    let store = open(&dir).await;
    step("submit", store.submit(&eval_of(2), None)).await.unwrap();
    let l = step("lease", store.lease("w", &[], 1)).await.unwrap().unwrap();
    step("upload", store.insert_episode(&l.lease_id, &episode(0, "x")))
        .await
        .unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(1_200)).await;
    fn lapsed<T>(r: &Result<T, StoreError>) -> bool {
        matches!(r, Err(StoreError::LapsedLease { .. }))
    }
    let r = step("upload", store.insert_episode(&l.lease_id, &episode(1, "x"))).await;
    assert!(lapsed(&r), "{r:?}");
    let r = step("heartbeat", store.heartbeat(&l.lease_id)).await;
    assert!(lapsed(&r), "{r:?}");
    let r = step("checkpoint", store.put_checkpoint(&l.lease_id, 1, b"x", None)).await;
    assert!(lapsed(&r), "{r:?}");
    let r = step("complete", store.complete(&l.lease_id, &Outcome::default())).await;
    assert!(lapsed(&r), "{r:?}");
    let e = r.unwrap_err().to_string();
    assert!(e.starts_with("lease_id: ") && e.contains("lapsed"), "{e}");
}

fn epoch_metrics(epoch: u32) -> EpochMetrics {
    EpochMetrics {
        epoch,
        success_rate: 0.5,
        ..Default::default()
    }
}

/// A checkpoint of `epoch` with its metrics.
async fn checkpoint(store: &Store, lease_id: &str, epoch: u32) -> Result<(), StoreError> {
    store
        .put_checkpoint(lease_id, epoch, b"checkpoint", Some(&epoch_metrics(epoch)))
        .await
}

/// Events say their attempt; a resumed task's repeated epoch is not
/// appended again (from a checkpoint upload or a progress report); an
/// episode event must name an episode of the reporting attempt, once.
async fn a_re_leased_task_never_repeats_an_event(dir: TestDb) {
    let store = open(&dir).await;
    let (task, _) = step("submit", store.submit(&eval_of(3), None)).await.unwrap();
    let epoch = epoch_metrics;
    let l1 = step("lease", store.lease("w-a", &[], 30)).await.unwrap().unwrap();
    step("checkpoint 1", checkpoint(&store, &l1.lease_id, 1)).await.unwrap();
    step("checkpoint 2", checkpoint(&store, &l1.lease_id, 2)).await.unwrap();
    let bad = step("mismatch", store.put_checkpoint(&l1.lease_id, 3, b"3", Some(&epoch(4)))).await;
    assert_eq!(invalid_field(&bad), Some("metrics.epoch"), "{bad:?}");
    let a0 = step("upload", store.insert_episode(&l1.lease_id, &episode(0, "a")))
        .await
        .unwrap();
    let result = |e: &EpisodeRecord| {
        EventBody::Episode(EpisodeResult {
            episode_id: e.id.clone(),
            success: !e.success,
            decisions: 4,
            ..Default::default()
        })
    };
    step("episode event", store.report_progress(&l1.lease_id, &[result(&a0)]))
        .await
        .unwrap();
    // The same episode again: not appended.
    let seqs = step("repeat", store.report_progress(&l1.lease_id, &[result(&a0)]))
        .await
        .unwrap();
    assert!(seqs.is_empty(), "{seqs:?}");
    step("reap", store.requeue_expired(now_ms() + 60_000)).await.unwrap();
    let l2 = step("lease", store.lease("w-b", &[], 30)).await.unwrap().unwrap();
    // Resumed from checkpoint 2: epoch 2 again is dropped, 3 is appended.
    step("checkpoint 2 again", checkpoint(&store, &l2.lease_id, 2))
        .await
        .unwrap();
    let seqs = step(
        "epoch 2 reported",
        store.report_progress(&l2.lease_id, &[EventBody::Epoch(epoch(2))]),
    )
    .await
    .unwrap();
    assert!(seqs.is_empty(), "{seqs:?}");
    step("checkpoint 3", checkpoint(&store, &l2.lease_id, 3)).await.unwrap();
    // An event of the first attempt's episode is refused; of none, too.
    let e = step("old episode", store.report_progress(&l2.lease_id, &[result(&a0)])).await;
    assert_eq!(invalid_field(&e), Some("events.episode"), "{e:?}");
    let none = EventBody::Episode(EpisodeResult::default());
    let e = step("no episode", store.report_progress(&l2.lease_id, &[none])).await;
    assert_eq!(invalid_field(&e), Some("events.episode"), "{e:?}");
    let b0 = step("upload", store.insert_episode(&l2.lease_id, &episode(0, "b")))
        .await
        .unwrap();
    step("episode event", store.report_progress(&l2.lease_id, &[result(&b0)]))
        .await
        .unwrap();
    let events = step("events", store.events_after(&task.id, 0, 100)).await.unwrap();
    let epochs: Vec<(u32, u32)> = events
        .iter()
        .filter_map(|e| match &e.event {
            EventBody::Epoch(m) => Some((e.attempt, m.epoch)),
            _ => None,
        })
        .collect();
    assert_eq!(epochs, [(1, 1), (1, 2), (2, 3)]);
    let episodes: Vec<(u32, Option<u32>, bool, String)> = events
        .iter()
        .filter_map(|e| match &e.event {
            EventBody::Episode(r) => Some((e.attempt, r.index, r.success, r.episode_id.clone())),
            _ => None,
        })
        .collect();
    // The success is the stored episode's, not the report's.
    assert_eq!(
        episodes,
        [
            (1, Some(0), a0.success, a0.id.clone()),
            (2, Some(0), b0.success, b0.id.clone())
        ]
    );
    let states: Vec<(u32, EventBody)> = events
        .iter()
        .filter(|e| matches!(e.event, EventBody::State(_)))
        .map(|e| (e.attempt, e.event.clone()))
        .collect();
    assert_eq!(
        states,
        [
            (0, EventBody::State(TaskState::Queued)),
            (1, EventBody::State(TaskState::Leased)),
            (1, EventBody::State(TaskState::Queued)),
            (2, EventBody::State(TaskState::Leased)),
        ]
    );
}

/// A training task stores one model version: its re-leased attempt's
/// upload (other weights) gets the first version back, and the database
/// refuses a second row for the task.
async fn a_task_stores_at_most_one_model_version(dir: TestDb) {
    let store = open(&dir).await;
    let (task, _) = step("submit", store.submit(&train_spec("T", 1, 9), None))
        .await
        .unwrap();
    let new = |weights: &[u8], lease_id: &str| NewModelVersion {
        object: "T".into(),
        object_version: 1,
        method: Method::SpMpc,
        seed: 9,
        hyperparameters_json: "{}".into(),
        metrics_json: "{}".into(),
        parent_id: None,
        weights: weights.to_vec(),
        expected_sha256: None,
        task_id: None,
        lease_id: Some(lease_id.to_string()),
    };
    let l1 = step("lease", store.lease("w-a", &[], 30)).await.unwrap().unwrap();
    let m1 = step("upload", store.insert_model_version(&new(b"first", &l1.lease_id)))
        .await
        .unwrap();
    assert_eq!(m1.task_id, task.id);
    step("reap", store.requeue_expired(now_ms() + 60_000)).await.unwrap();
    let stale = step("stale", store.insert_model_version(&new(b"late", &l1.lease_id))).await;
    assert!(matches!(stale, Err(StoreError::StaleLease { .. })), "{stale:?}");
    let l2 = step("lease", store.lease("w-b", &[], 30)).await.unwrap().unwrap();
    let m2 = step("upload", store.insert_model_version(&new(b"second", &l2.lease_id)))
        .await
        .unwrap();
    assert_eq!(m2.id, m1.id);
    assert_eq!(step("list", store.list_models(Some("T"))).await.unwrap().len(), 1);
    let raw = sqlx::query(
        "INSERT INTO model_versions (id, model_id, object, object_version, method, seed, hyperparameters_json, \
         metrics_json, weights, sha256, size_bytes, task_id, created_ms) SELECT 'dup', model_id, object, \
         object_version, method, seed, hyperparameters_json, metrics_json, weights, sha256, size_bytes, task_id, \
         created_ms FROM model_versions WHERE id = $1",
    )
    .bind(&m1.id)
    .execute(store.pool())
    .await;
    assert!(raw.is_err(), "a second model version of a task must be refused");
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

/// Issue 13: a database whose model tables still have the old method
/// CHECK (only sp_mpc and sp_pp) keeps every model version, alias and
/// lineage when the store widens it, and then takes ddpg_her models.
/// (SQLite only: PostgreSQL's schema has allowed ddpg_her from its first
/// version.)
#[tokio::test]
async fn an_older_database_keeps_its_models_when_ddpg_her_is_allowed() {
    use sqlx::{ConnectOptions, Connection, Executor};
    let dir = TestDb::sqlite();
    let new = |weights: &[u8], method: Method, parent: Option<String>| NewModelVersion {
        object: "T".into(),
        object_version: 1,
        method,
        seed: 7,
        hyperparameters_json: "{}".into(),
        metrics_json: "{}".into(),
        parent_id: parent,
        weights: weights.to_vec(),
        expected_sha256: None,
        task_id: None,
        lease_id: None,
    };
    let (a, b) = {
        let store = open(&dir).await;
        let a = step("insert", store.insert_model_version(&new(b"a", Method::SpMpc, None)))
            .await
            .unwrap();
        let b = step(
            "insert",
            store.insert_model_version(&new(b"b", Method::SpPp, Some(a.id.clone()))),
        )
        .await
        .unwrap();
        step("alias", store.set_alias(&b.id, "production")).await.unwrap();
        store.close().await;
        (a, b)
    };
    // Put the old CHECKs back, as a database from before this version has
    // them (the same rebuild, narrowed).
    {
        let mut conn = sqlx::sqlite::SqliteConnectOptions::new()
            .filename(dir.dir.path().join("s.db"))
            .foreign_keys(false)
            .connect()
            .await
            .unwrap();
        let schema: Vec<(String, String)> = sqlx::query_as(
            "SELECT name, sql FROM sqlite_master WHERE type = 'table' AND name IN ('models', 'model_versions')",
        )
        .fetch_all(&mut conn)
        .await
        .unwrap();
        assert_eq!(schema.len(), 2);
        let mut tx = conn.begin().await.unwrap();
        for table in ["models", "model_versions"] {
            let sql = &schema.iter().find(|(n, _)| n == table).unwrap().1;
            assert!(sql.contains("'ddpg_her'"), "{sql}");
            let old = sql
                .replacen(&format!("CREATE TABLE \"{table}\""), "CREATE TABLE old_t", 1)
                .replacen(&format!("CREATE TABLE {table}"), "CREATE TABLE old_t", 1)
                .replace(", 'ddpg_her'", "");
            tx.execute(old.as_str()).await.unwrap();
            tx.execute(format!("INSERT INTO old_t SELECT * FROM {table}").as_str())
                .await
                .unwrap();
            tx.execute(format!("DROP TABLE {table}").as_str()).await.unwrap();
            tx.execute(format!("ALTER TABLE old_t RENAME TO {table}").as_str())
                .await
                .unwrap();
        }
        tx.commit().await.unwrap();
        let e = conn
            .execute("UPDATE model_versions SET method = 'ddpg_her' WHERE id = 'none'; INSERT INTO models (id, object, method, created_ms) VALUES ('x', 'T', 'ddpg_her', 0)")
            .await;
        assert!(e.is_err(), "the old CHECK is back");
        conn.close().await.unwrap();
    }
    let store = open(&dir).await;
    assert_eq!(step("a", store.model_version(&a.id)).await.unwrap(), a);
    let b2 = step("b", store.model_version(&b.id)).await.unwrap();
    assert_eq!(
        (b2.parent_id.as_str(), b2.aliases.clone()),
        (a.id.as_str(), vec!["production".to_string()])
    );
    assert_eq!(step("weights", store.model_weights(&b.id)).await.unwrap(), b"b");
    let c = step("ddpg", store.insert_model_version(&new(b"c", Method::DdpgHer, None)))
        .await
        .unwrap();
    assert_eq!(c.method, Method::DdpgHer);
    assert_eq!(step("list", store.list_models(Some("T"))).await.unwrap().len(), 3);
    // Opening again changes nothing.
    store.close().await;
    let store = open(&dir).await;
    assert_eq!(
        step("c", store.model_version(&c.id)).await.unwrap().method,
        Method::DdpgHer
    );
}

/// Several servers share a database only on PostgreSQL (an SQLite file has
/// one server: its writes are serialised by the server's own lock).
#[tokio::test]
async fn postgres_two_stores_on_one_database_never_lease_a_task_twice_or_reap_it_twice() {
    two_stores_on_one_database_never_lease_a_task_twice_or_reap_it_twice(TestDb::postgres("two_stores").await).await
}

/// Two stores on one database, as two servers are: an event committed
/// through one is announced to the other's watchers; 120 tasks leased by 8
/// workers split between them are each leased once; their leases, lapsed,
/// are each ended by exactly one of four reapers running at once on both;
/// and a completion sent through both at once is recorded once.
async fn two_stores_on_one_database_never_lease_a_task_twice_or_reap_it_twice(dir: TestDb) {
    const TASKS: usize = 120;
    let a = open(&dir).await;
    let b = open(&dir).await;
    // An event committed through one store reaches the other's watchers
    // (LISTEN/NOTIFY), without waiting for their one-second poll.
    let mut heard = b.subscribe();
    let (first, _) = step("submit", a.submit(&eval_spec(u64::MAX), None)).await.unwrap();
    let t0 = std::time::Instant::now();
    step("notified through the other store", async {
        while heard.recv().await.unwrap() != first.id {}
    })
    .await;
    assert!(
        t0.elapsed() < std::time::Duration::from_millis(900),
        "{:?}",
        t0.elapsed()
    );
    drop(heard);
    a.cancel(&first.id).await.unwrap();

    // One idempotency key sent through both stores at once, ten times over:
    // one task each time, both answers naming it.
    for k in 0..10 {
        let key = format!("twice-{k}");
        let spec = eval_spec(1000 + k);
        let (ra, rb) = tokio::join!(a.submit(&spec, Some(&key)), b.submit(&spec, Some(&key)));
        let ((ta, newa), (tb, newb)) = (ra.unwrap(), rb.unwrap());
        assert_eq!(ta.id, tb.id, "{key}");
        assert!(newa ^ newb, "{key}: exactly one made it ({newa}, {newb})");
        a.cancel(&ta.id).await.unwrap();
    }
    let mut ids = std::collections::BTreeSet::new();
    for i in 0..TASKS {
        let store = if i % 2 == 0 { &a } else { &b };
        let (t, _) = step("submit", store.submit(&eval_spec(i as u64), None)).await.unwrap();
        ids.insert(t.id);
    }
    assert_eq!(ids.len(), TASKS);

    // Leasing: 4 workers on each store, until the queue is empty.
    let mut workers = tokio::task::JoinSet::new();
    for w in 0..8 {
        let store = if w % 2 == 0 { a.clone() } else { b.clone() };
        workers.spawn(async move {
            let mut got = Vec::new();
            while let Some(l) = step("lease", store.lease(&format!("w{w}"), &[], 1)).await.unwrap() {
                got.push(l.task.id);
            }
            got
        });
    }
    let mut leased: Vec<String> = Vec::new();
    while let Some(got) = workers.join_next().await {
        leased.extend(got.unwrap());
    }
    leased.sort();
    let unique: std::collections::BTreeSet<_> = leased.iter().cloned().collect();
    assert_eq!(unique.len(), leased.len(), "a task was leased twice");
    assert_eq!(unique, ids, "every task was leased");

    // Reaping: every lease lapsed (1 s leases, "now" 10 s on); four reapers
    // at once, two on each store.
    let later = now_ms() + 10_000;
    let mut reapers = tokio::task::JoinSet::new();
    for r in 0..4 {
        let store = if r % 2 == 0 { a.clone() } else { b.clone() };
        reapers.spawn(async move { step("reap", store.requeue_expired(later)).await.unwrap() });
    }
    let mut reaped: Vec<String> = Vec::new();
    while let Some(got) = reapers.join_next().await {
        reaped.extend(got.unwrap());
    }
    reaped.sort();
    let unique_reaped: std::collections::BTreeSet<_> = reaped.iter().cloned().collect();
    assert_eq!(unique_reaped.len(), reaped.len(), "a lapsed lease was reaped twice");
    assert_eq!(unique_reaped, ids, "every lapsed lease was reaped");
    for id in ids.iter().take(10) {
        let t = step("task", b.task(id)).await.unwrap();
        assert_eq!((t.state, t.attempts), (TaskState::Queued, 1), "{id}");
        let events = step("events", a.events_after(id, 0, 100)).await.unwrap();
        let states: Vec<_> = events
            .iter()
            .filter_map(|e| match &e.event {
                EventBody::State(s) => Some(*s),
                _ => None,
            })
            .collect();
        assert_eq!(
            states,
            [TaskState::Queued, TaskState::Leased, TaskState::Queued],
            "{id}"
        );
        let seqs: Vec<u64> = events.iter().map(|e| e.seq).collect();
        assert_eq!(
            seqs,
            (1..=events.len() as u64).collect::<Vec<_>>(),
            "{id}: events numbered once each"
        );
    }

    // Completion through both stores at once, with the same lease.
    let l = step("lease", a.lease("w-done", &[], 30)).await.unwrap().unwrap();
    let ok = Outcome {
        success: false,
        error: "stopped by the test".into(),
        ..Default::default()
    };
    let (ra, rb) = tokio::join!(a.complete(&l.lease_id, &ok), b.complete(&l.lease_id, &ok));
    let (ra, rb) = (ra.unwrap(), rb.unwrap());
    assert_eq!(ra, rb);
    assert_eq!(ra.state, TaskState::Failed);
    let finals = step("events", b.events_after(&l.task.id, 0, 100))
        .await
        .unwrap()
        .into_iter()
        .filter(|e| matches!(e.event, EventBody::State(TaskState::Failed)))
        .count();
    assert_eq!(finals, 1, "the completion was recorded once");
}

/// With an object-store directory, weights and checkpoints above the
/// inline limit are files named by their sha256 (their rows hold no
/// bytes), read back checked against the row; smaller ones stay in the
/// row; a replaced checkpoint's file goes; a changed file is corrupt; a
/// store without the directory says it needs one.
async fn large_artefacts_go_to_the_blob_directory_and_are_checked_when_read(dir: TestDb) {
    let blob_dir = dir.dir.path().join("blobs");
    let options = StoreOptions {
        blob_dir: Some(blob_dir.clone()),
        blob_inline_max: 16,
        ..StoreOptions::default()
    };
    let store = step("open", Store::open(&dir.db, options)).await.unwrap();
    let blobs = switchpush_server::store::BlobDir::open(&blob_dir).unwrap();
    let new = |weights: &[u8]| NewModelVersion {
        object: "T".into(),
        object_version: 1,
        method: Method::SpMpc,
        seed: 1,
        hyperparameters_json: "{}".into(),
        metrics_json: "{}".into(),
        parent_id: None,
        weights: weights.to_vec(),
        expected_sha256: None,
        task_id: None,
        lease_id: None,
    };
    let row_bytes = |id: String| {
        let pool = store.pool().clone();
        async move {
            let n: i64 = sqlx::query_scalar("SELECT length(weights) FROM model_versions WHERE id = $1")
                .bind(id)
                .fetch_one(&pool)
                .await
                .unwrap();
            n
        }
    };
    let big = vec![7u8; 100];
    let m = step("insert", store.insert_model_version(&new(&big))).await.unwrap();
    assert_eq!(m.size_bytes, 100);
    assert!(blobs.path_of(&m.sha256).is_file());
    assert_eq!(row_bytes(m.id.clone()).await, 0, "the row holds no bytes");
    assert_eq!(step("weights", store.model_weights(&m.id)).await.unwrap(), big);
    let small = step("insert", store.insert_model_version(&new(b"tiny"))).await.unwrap();
    assert_eq!(row_bytes(small.id.clone()).await, 4);
    assert!(!blobs.path_of(&small.sha256).exists());
    assert_eq!(step("weights", store.model_weights(&small.id)).await.unwrap(), b"tiny");

    // Checkpoints: a file each, the replaced one removed.
    step("submit", store.submit(&train_spec("T", 1, 9), None))
        .await
        .unwrap();
    let l = step("lease", store.lease("w", &[TaskKind::Train], 30))
        .await
        .unwrap()
        .unwrap();
    let (one, two) = (vec![1u8; 64], vec![2u8; 64]);
    step("put", store.put_checkpoint(&l.lease_id, 1, &one, None))
        .await
        .unwrap();
    let one_sha = hex_sha(&one);
    assert!(blobs.path_of(&one_sha).is_file());
    step("put", store.put_checkpoint(&l.lease_id, 2, &two, None))
        .await
        .unwrap();
    assert!(
        !blobs.path_of(&one_sha).exists(),
        "the replaced checkpoint's file is removed"
    );
    let c = step("get", store.checkpoint(&l.lease_id)).await.unwrap().unwrap();
    assert_eq!((c.epoch, c.data), (2, two.clone()));

    // A changed file is never served.
    std::fs::write(blobs.path_of(&m.sha256), vec![8u8; 100]).unwrap();
    let e = step("weights", store.model_weights(&m.id)).await.unwrap_err();
    assert!(matches!(e, StoreError::Corrupt { .. }), "{e}");
    store.close().await;

    // Without the directory, the store says what it needs.
    let bare = open(&dir).await;
    let e = step("weights", bare.model_weights(&m.id))
        .await
        .unwrap_err()
        .to_string();
    assert!(e.contains("--blob-dir"), "{e}");
    assert_eq!(step("weights", bare.model_weights(&small.id)).await.unwrap(), b"tiny");
}

fn hex_sha(bytes: &[u8]) -> String {
    use sha2::Digest;
    hex::encode(sha2::Sha256::digest(bytes))
}
