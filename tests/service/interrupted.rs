//! Tasks whose worker goes away or is told to stop, each on both stores:
//!
//! - `killed_worker_loses_at_most_an_epoch`: a worker killed after its first
//!   checkpoint; a second worker resumes from it and the task succeeds once.
//! - `killed_worker_mid_evaluation_leaves_exactly_n_episodes`: a worker
//!   killed after a few episodes of an evaluation; a second worker runs it
//!   again and the task has exactly its N episodes, one per index.
//! - `cancel_reaches_a_running_worker`.

use crate::{Service, StoreKind, collect, describe, spawn_worker, step, train_spec, until_events};
use serde_json::Value;
use std::time::Duration;
use switchpush_sdk::proto::{self as pb, task_event::Event};

on_both_stores!(
    killed_worker_loses_at_most_an_epoch,
    killed_worker_mid_evaluation_leaves_exactly_n_episodes,
    cancel_reaches_a_running_worker,
);

async fn killed_worker_loses_at_most_an_epoch(store: StoreKind) {
    let svc = Service::start("kill", store).await;
    let c = svc.client().await;
    let task = step("submit", 10, c.submit_train(train_spec("T", 3, 1))).await.unwrap();
    // Short leases, so the killed worker's lapses quickly.
    let first = spawn_worker(svc.worker("w-doomed", 2));
    until_events(
        &c,
        &task.id,
        40,
        "its first epoch",
        1,
        |e| matches!(e.event, Some(Event::Epoch(ref m)) if m.epoch == 1),
    )
    .await;
    // Kill it mid-training.
    first.kill().await;
    let second = spawn_worker(svc.worker("w-rescue", 10));
    let events = collect(&c, &task.id, 50).await;
    let kinds: Vec<String> = events.iter().map(describe).collect();
    let done = step("get", 10, c.get_task(&task.id)).await.unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{} {kinds:?}", done.error);
    assert_eq!(done.worker_id, "w-rescue");
    assert_eq!(done.attempts, 2);
    // The second attempt started from the checkpoint, past epoch 1.
    let starts: Vec<Value> = events
        .iter()
        .filter_map(|e| match &e.event {
            Some(Event::ProgressJson(j)) => Some(serde_json::from_str(j).unwrap()),
            _ => None,
        })
        .collect();
    assert_eq!(starts.len(), 2, "{starts:?}");
    assert_eq!(starts[0]["resumed"], false);
    assert_eq!(starts[1]["resumed"], true);
    assert!(starts[1]["start_epoch"].as_u64().unwrap() >= 1, "{starts:?}");
    let resumed_at = events
        .iter()
        .position(|e| matches!(&e.event, Some(Event::ProgressJson(j)) if j.contains("\"resumed\":true")))
        .unwrap();
    let after: Vec<u32> = events[resumed_at..]
        .iter()
        .filter_map(|e| match &e.event {
            Some(Event::Epoch(m)) => Some(m.epoch),
            _ => None,
        })
        .collect();
    assert!(!after.is_empty() && after[0] > 1, "{kinds:?}");
    assert_eq!(*after.last().unwrap(), 3);
    // One success event, one model version.
    assert_eq!(kinds.iter().filter(|k| *k == "state:TASK_STATE_SUCCEEDED").count(), 1);
    let models = step("models", 10, c.list_models(Some("T"))).await.unwrap();
    assert_eq!(models.len(), 1);
    let metrics: Value = serde_json::from_str(&models[0].metrics_json).unwrap();
    assert_eq!(metrics["epochs"], 3, "{metrics}");
    second.stop().await;
    svc.stop().await;
}

/// Issue 11, finding 2: a worker killed mid-evaluation after a few
/// episodes, a second worker running the task again: exactly N episodes,
/// one per index, all from the second attempt; the first attempt's events
/// stay in the log labelled attempt 1.
async fn killed_worker_mid_evaluation_leaves_exactly_n_episodes(store: StoreKind) {
    const N: u32 = 12;
    let svc = Service::start("kill-eval", store).await;
    let c = svc.client().await;
    let task = step(
        "submit",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "T".into(),
            selector: "greedy".into(),
            episodes: N,
            seed: 11,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let first = spawn_worker(svc.worker("w-doomed-eval", 2));
    until_events(&c, &task.id, 60, "its third episode", 3, |e| {
        matches!(e.event, Some(Event::Episode(_)))
    })
    .await;
    // Kill it mid-evaluation.
    first.kill().await;
    let second = spawn_worker(svc.worker("w-rescue-eval", 10));
    let events = collect(&c, &task.id, 120).await;
    let done = step("get", 10, c.get_task(&task.id)).await.unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    assert_eq!((done.attempts, done.worker_id.as_str()), (2, "w-rescue-eval"));
    let episodes = step("episodes", 10, c.all_episodes(&task.id)).await.unwrap();
    let mut indices: Vec<u32> = episodes.iter().map(|e| e.index.expect("an index")).collect();
    indices.sort();
    assert_eq!(indices, (0..N).collect::<Vec<_>>(), "one episode per index");
    assert!(
        episodes.iter().all(|e| e.attempt == 2),
        "every episode from the second attempt"
    );
    let result: Value = serde_json::from_str(&done.result_json).unwrap();
    assert_eq!(result["episodes"], N, "{result}");
    // The log keeps the first attempt's episode events, labelled; the
    // second attempt's are one per index, naming the stored episodes.
    let by_attempt = |attempt: u32| -> Vec<(u32, String)> {
        events
            .iter()
            .filter(|e| e.attempt == attempt)
            .filter_map(|e| match &e.event {
                Some(Event::Episode(r)) => Some((r.index.expect("an index"), r.episode_id.clone())),
                _ => None,
            })
            .collect()
    };
    let (early, late) = (by_attempt(1), by_attempt(2));
    assert!(early.len() >= 3, "{early:?}");
    let mut late_indices: Vec<u32> = late.iter().map(|(i, _)| *i).collect();
    late_indices.sort();
    assert_eq!(late_indices, (0..N).collect::<Vec<_>>());
    let stored: Vec<&str> = episodes.iter().map(|e| e.id.as_str()).collect();
    assert!(late.iter().all(|(_, id)| stored.contains(&id.as_str())));
    assert!(early.iter().all(|(_, id)| !stored.contains(&id.as_str())), "replaced");
    second.stop().await;
    svc.stop().await;
}

async fn cancel_reaches_a_running_worker(store: StoreKind) {
    let svc = Service::start("cancel", store).await;
    let c = svc.client().await;
    let worker = spawn_worker(svc.worker("w-cancel", 10));
    // Many epochs: it would run for minutes.
    let task = step("submit", 10, c.submit_train(train_spec("L", 500, 1)))
        .await
        .unwrap();
    until_events(&c, &task.id, 40, "its first epoch", 1, |e| {
        matches!(e.event, Some(Event::Epoch(_)))
    })
    .await;
    let t = step("cancel", 10, c.cancel_task(&task.id)).await.unwrap();
    assert!(t.cancel_requested || t.state() == pb::TaskState::Cancelled);
    let done = step("wait cancelled", 30, c.wait_for_task(&task.id, Duration::from_secs(30)))
        .await
        .unwrap();
    assert_eq!(done.state(), pb::TaskState::Cancelled, "{}", done.error);
    assert!(done.model_version.is_empty());
    // The worker is free again: a queued evaluation runs.
    let eval = step(
        "submit evaluate",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "L".into(),
            selector: "greedy".into(),
            episodes: 1,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let done = step("evaluate", 40, c.wait_for_task(&eval.id, Duration::from_secs(40)))
        .await
        .unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    worker.stop().await;
    svc.stop().await;
}
