//! Re-leased tasks in the store: nothing a re-leased task does is counted
//! twice (one episode per index, events labelled by attempt and never
//! repeated), a lapsed lease is refused before the reaper runs, and an
//! evaluation succeeds only with every episode stored.

use crate::common::step;
use crate::{TestDb, open};
use switchpush_server::store::{Store, StoreError, now_ms};
use switchpush_server::types::*;

on_both_stores!(
    a_re_leased_evaluation_has_exactly_one_episode_per_index,
    an_evaluation_succeeds_only_with_every_episode_stored,
    a_lapsed_lease_is_refused_before_the_reaper_runs,
    a_re_leased_task_never_repeats_an_event,
);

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
