//! The server killed with SIGKILL (kill -9) mid-work and restarted on the
//! same database: every task, model version, episode and object it had
//! stored is there exactly once, an in-flight task carries on, and nothing
//! is counted twice.
//!
//! `switchpush serve --no-worker` runs as a child process on ephemeral
//! loopback ports; a fake worker (the WorkerService API) does the tasks'
//! work so the test controls exactly what is stored before the kill.

mod common;

use common::{Serve, step};
use std::time::Duration;
use switchpush_core::Object;
use switchpush_core::executor::ExecConfig;
use switchpush_core::learn::{TrainConfig, Trainer};
use switchpush_sdk::AuthChannel;
use switchpush_sdk::proto::{self as pb, task_event::Event, worker_service_client::WorkerServiceClient};
use tokio_stream::StreamExt;

fn model_file(seed: u64) -> Vec<u8> {
    let object = Object::builtin("T").expect("builtin");
    let trainer = Trainer::new(object, ExecConfig::default(), TrainConfig::default(), seed).expect("trainer");
    serde_json::to_vec(&trainer.model_file(None).expect("model file")).expect("json")
}

fn episode(index: u32) -> pb::UploadEpisodeRequest {
    pb::UploadEpisodeRequest {
        episode_json: serde_json::json!({"success": index.is_multiple_of(2), "decisions": 3 + index, "trajectory": []})
            .to_string(),
        index: Some(index),
        ..Default::default()
    }
}

/// Leases a task of `kind` for `secs`.
async fn lease(w: &mut WorkerServiceClient<AuthChannel>, kind: pb::TaskKind, secs: u32) -> (pb::Task, String) {
    let r = step(
        "lease",
        10,
        w.lease_task(pb::LeaseTaskRequest {
            worker_id: "fake".into(),
            kinds: vec![kind as i32],
            lease_seconds: secs,
        }),
    )
    .await
    .expect("lease")
    .into_inner();
    (r.task.expect("a task to lease"), r.lease_id)
}

async fn upload(w: &mut WorkerServiceClient<AuthChannel>, lease_id: &str, index: u32) -> String {
    let mut req = episode(index);
    req.lease_id = lease_id.into();
    step("upload episode", 10, w.upload_episode(req))
        .await
        .expect("upload")
        .into_inner()
        .episode_id
}

async fn complete(w: &mut WorkerServiceClient<AuthChannel>, lease_id: &str, model: &str) -> pb::Task {
    step(
        "complete",
        10,
        w.complete_task(pb::CompleteTaskRequest {
            lease_id: lease_id.into(),
            success: true,
            result_json: "{}".into(),
            model_version: model.into(),
            ..Default::default()
        }),
    )
    .await
    .expect("complete")
    .into_inner()
}

fn evaluate(episodes: u32) -> pb::submit_task_request::Spec {
    pb::submit_task_request::Spec::Evaluate(pb::EvaluateSpec {
        object: "T".into(),
        episodes,
        ..Default::default()
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_server_restarts_with_everything_exactly_once() {
    let dir = std::env::temp_dir().join(format!("switchpush-server-kill-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let db = dir.join("kill.db");
    let mut first = Serve::start(&db).await;
    let c = first.client().await;
    let mut w = first.worker();

    // An object, a finished training task with its model, a finished
    // evaluation with its episodes, a queued task, and one in flight.
    let square = pb::RegisterObjectRequest {
        name: "square".into(),
        polygon: [(0.0, 0.0), (0.1, 0.0), (0.1, 0.1), (0.0, 0.1)]
            .map(|(x, y)| pb::Vec2 { x, y })
            .to_vec(),
        ..Default::default()
    };
    let object = step("register", 10, c.register_object(square.clone())).await.unwrap();
    let train = pb::submit_task_request::Spec::Train(pb::TrainSpec {
        object: "T".into(),
        epochs: 1,
        ..Default::default()
    });
    let trained = step("submit", 10, c.submit(train.clone(), Some("train-1")))
        .await
        .unwrap();
    let bytes = model_file(5);
    let (t, l) = lease(&mut w, pb::TaskKind::Train, 30).await;
    assert_eq!(t.id, trained.id);
    let model = step(
        "upload model",
        10,
        w.upload_model(pb::UploadModelRequest {
            lease_id: l.clone(),
            data: bytes.clone(),
            parent_id: String::new(),
        }),
    )
    .await
    .unwrap()
    .into_inner();
    complete(&mut w, &l, &model.id).await;
    let evaluated = step("submit", 10, c.submit(evaluate(3), None)).await.unwrap();
    let (_, l) = lease(&mut w, pb::TaskKind::Evaluate, 30).await;
    let mut episode_ids = Vec::new();
    for i in 0..3 {
        episode_ids.push(upload(&mut w, &l, i).await);
    }
    complete(&mut w, &l, "").await;
    let in_flight = step("submit", 10, c.submit(evaluate(4), None)).await.unwrap();
    // A short lease: it lapses soon after the kill.
    let (_, l) = lease(&mut w, pb::TaskKind::Evaluate, 2).await;
    for i in 0..2 {
        upload(&mut w, &l, i).await;
    }
    let queued = step("submit", 10, c.submit(evaluate(2), Some("queued-1")))
        .await
        .unwrap();
    let before = step("list", 10, c.list_tasks(None, None, 100, "")).await.unwrap().tasks;
    assert_eq!(before.len(), 4);

    // kill -9, then a new server on the same file.
    drop((c, w));
    first.kill();
    let mut second = Serve::start(&db).await;
    let c = second.client().await;
    let mut w = second.worker();

    // Every task once, as it was.
    let after = step("list", 10, c.list_tasks(None, None, 100, "")).await.unwrap().tasks;
    let ids = |ts: &[pb::Task]| {
        let mut v: Vec<String> = ts.iter().map(|t| t.id.clone()).collect();
        v.sort();
        v
    };
    assert_eq!(ids(&after), ids(&before));
    let get = |id: &str| {
        let c = &c;
        let id = id.to_string();
        async move { step("get", 10, c.get_task(&id)).await.unwrap() }
    };
    let t = get(&trained.id).await;
    assert_eq!(
        (t.state(), t.model_version.as_str()),
        (pb::TaskState::Succeeded, model.id.as_str())
    );
    assert_eq!(get(&evaluated.id).await.state(), pb::TaskState::Succeeded);
    assert_eq!(get(&queued.id).await.state(), pb::TaskState::Queued);
    // Idempotent submissions still find their task, and add none.
    let again = step("resubmit", 10, c.submit(train, Some("train-1"))).await.unwrap();
    assert_eq!(again.id, trained.id);
    let again = step("resubmit", 10, c.submit(evaluate(2), Some("queued-1")))
        .await
        .unwrap();
    assert_eq!(again.id, queued.id);
    assert_eq!(
        step("list", 10, c.list_tasks(None, None, 100, ""))
            .await
            .unwrap()
            .tasks
            .len(),
        4
    );
    // The model version once, with its weights intact.
    let models = step("models", 10, c.list_models(None)).await.unwrap();
    assert_eq!(
        models.iter().map(|m| m.id.as_str()).collect::<Vec<_>>(),
        [model.id.as_str()]
    );
    assert_eq!(step("download", 10, c.download_model(&model.id)).await.unwrap(), bytes);
    // The episodes once.
    let stored = step("episodes", 10, c.all_episodes(&evaluated.id)).await.unwrap();
    assert_eq!(stored.iter().map(|e| e.id.clone()).collect::<Vec<_>>(), episode_ids);
    // The object once, at version 1; registering it again changes nothing.
    let objects = step("objects", 10, c.list_objects()).await.unwrap();
    assert_eq!(objects.iter().filter(|o| o.name == "square").count(), 1);
    let again = step("register", 10, c.register_object(square)).await.unwrap();
    assert_eq!(
        (again.version, again.created_unix_ms),
        (object.version, object.created_unix_ms)
    );
    // Every task's events numbered 1, 2, ... with one final state.
    for task in &after {
        let events = step("events", 20, async {
            let mut out = Vec::new();
            let mut s = c.watch_task(&task.id, 0);
            // A queued or in-flight task's stream stays open: take what is
            // stored (listed by seq) and stop at the first gap in time.
            while let Ok(Some(e)) = tokio::time::timeout(Duration::from_millis(500), s.next()).await {
                out.push(e.expect("event"));
            }
            out
        })
        .await;
        let seqs: Vec<u64> = events.iter().map(|e| e.seq).collect();
        assert_eq!(seqs, (1..=events.len() as u64).collect::<Vec<_>>(), "{}", task.id);
        let finals = events
            .iter()
            .filter(|e| {
                matches!(e.event, Some(Event::State(s))
                    if [pb::TaskState::Succeeded as i32, pb::TaskState::Failed as i32].contains(&s))
            })
            .count();
        assert_eq!(
            finals,
            usize::from(switchpush_sdk::is_final(task.state())),
            "{}",
            task.id
        );
    }

    // The task in flight at the kill: its lease lapses, it is leased again
    // (attempt 2) and run whole; it ends with exactly its 4 episodes.
    step("requeued", 30, async {
        while get(&in_flight.id).await.state() != pb::TaskState::Queued {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await;
    // It is older than the other queued task, so it is leased first.
    let (t, l) = lease(&mut w, pb::TaskKind::Evaluate, 30).await;
    assert_eq!(t.id, in_flight.id);
    assert_eq!(t.attempts, 2);
    for i in 0..4 {
        upload(&mut w, &l, i).await;
    }
    assert_eq!(complete(&mut w, &l, "").await.state(), pb::TaskState::Succeeded);
    let stored = step("episodes", 10, c.all_episodes(&in_flight.id)).await.unwrap();
    let mut indices: Vec<u32> = stored.iter().map(|e| e.index.unwrap()).collect();
    indices.sort();
    assert_eq!(indices, [0, 1, 2, 3]);
    assert!(stored.iter().all(|e| e.attempt == 2));
    second.kill();
    let _ = std::fs::remove_dir_all(&dir);
}
