//! WorkerService: a fake worker leasing and training a task while
//! WatchTask streams it to the end (then the model through ModelService and
//! Plan with it), a cancel reaching the worker on heartbeat, and a lapsed
//! lease re-queued by the reaper.

use crate::common::*;
use crate::{clients, evaluate, train};
use switchpush_proto::v1 as pb;
use tonic::Code;

fn epoch_event(epoch: u32) -> pb::TaskEvent {
    pb::TaskEvent {
        event: Some(pb::task_event::Event::Epoch(pb::EpochMetrics {
            epoch,
            success_rate: 0.1 * epoch as f64,
            epsilon: 0.5,
            loss: 1.0 / epoch as f64,
            wall_time_s: 0.5,
        })),
        ..Default::default()
    }
}

#[tokio::test]
async fn fake_worker_trains_and_watch_streams_to_the_end() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let task = step("submit", c.tasks.submit_task(train("T")))
        .await
        .unwrap()
        .into_inner();

    // Watch from the start, in the background.
    let mut watcher = c.tasks.clone();
    let id = task.id.clone();
    let watch = tokio::spawn(async move {
        let mut stream = watcher
            .watch_task(pb::WatchTaskRequest { id, after_seq: 0 })
            .await
            .expect("watch")
            .into_inner();
        let mut events = Vec::new();
        while let Some(e) = stream.message().await.expect("stream") {
            events.push(e);
        }
        events
    });

    let lease = step(
        "lease",
        c.worker.lease_task(pb::LeaseTaskRequest {
            worker_id: "fake-worker".into(),
            kinds: vec![pb::TaskKind::Train as i32],
            lease_seconds: 30,
        }),
    )
    .await
    .unwrap()
    .into_inner();
    let leased = lease.task.expect("a task");
    assert_eq!(leased.id, task.id);
    assert_eq!(leased.attempts, 1);
    let running = pb::TaskEvent {
        event: Some(pb::task_event::Event::State(pb::TaskState::Running as i32)),
        ..Default::default()
    };
    step(
        "progress",
        c.worker.report_progress(pb::ReportProgressRequest {
            lease_id: lease.lease_id.clone(),
            events: vec![running, epoch_event(1)],
        }),
    )
    .await
    .unwrap();
    step(
        "checkpoint",
        c.worker.upload_checkpoint(pb::UploadCheckpointRequest {
            lease_id: lease.lease_id.clone(),
            epoch: 1,
            data: vec![1, 2, 3],
            metrics: None,
        }),
    )
    .await
    .unwrap();
    let cp = step(
        "get checkpoint",
        c.worker.get_checkpoint(pb::GetCheckpointRequest {
            lease_id: lease.lease_id.clone(),
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert!(cp.found);
    assert_eq!(cp.data, vec![1, 2, 3]);
    step(
        "progress",
        c.worker.report_progress(pb::ReportProgressRequest {
            lease_id: lease.lease_id.clone(),
            events: vec![epoch_event(2)],
        }),
    )
    .await
    .unwrap();
    let hb = step(
        "heartbeat",
        c.worker.heartbeat(pb::HeartbeatRequest {
            lease_id: lease.lease_id.clone(),
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert!(!hb.cancel_requested);

    // A model file that is not one is refused, naming the field.
    let e = step(
        "bad model",
        c.worker.upload_model(pb::UploadModelRequest {
            lease_id: lease.lease_id.clone(),
            data: b"{\"format\": \"zip\"}".to_vec(),
            parent_id: String::new(),
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("data:"), "{}", e.message());
    // A model of another object is refused.
    let e = step(
        "wrong object",
        c.worker.upload_model(pb::UploadModelRequest {
            lease_id: lease.lease_id.clone(),
            data: model_file("L", 1),
            parent_id: String::new(),
        }),
    )
    .await
    .unwrap_err();
    assert!(e.message().starts_with("data.object"), "{}", e.message());

    let bytes = model_file("T", 7);
    let model = step(
        "upload model",
        c.worker.upload_model(pb::UploadModelRequest {
            lease_id: lease.lease_id.clone(),
            data: bytes.clone(),
            parent_id: String::new(),
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(model.object, "T");
    assert_eq!(model.seed, 7);
    assert_eq!(model.size_bytes, bytes.len() as u64);
    assert_eq!(model.task_id, task.id);
    let episode =
        serde_json::json!({"success": true, "decisions": 3, "path_length": 0.2, "rounds": [], "trajectory": []});
    let ep = step(
        "episode",
        c.worker.upload_episode(pb::UploadEpisodeRequest {
            lease_id: lease.lease_id.clone(),
            episode_json: episode.to_string(),
            index: Some(0),
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert!(!ep.episode_id.is_empty());

    let complete = pb::CompleteTaskRequest {
        lease_id: lease.lease_id.clone(),
        success: true,
        result_json: r#"{"epochs":2}"#.into(),
        model_version: model.id.clone(),
        ..Default::default()
    };
    let done = step("complete", c.worker.complete_task(complete.clone()))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(done.state, pb::TaskState::Succeeded as i32);
    assert_eq!(done.model_version, model.id);
    let again = step("complete retry", c.worker.complete_task(complete))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(again, done);

    let events = step("watch", watch).await.unwrap();
    let seqs: Vec<u64> = events.iter().map(|e| e.seq).collect();
    assert_eq!(seqs, (1..=events.len() as u64).collect::<Vec<_>>());
    use pb::task_event::Event;
    let kinds: Vec<String> = events
        .iter()
        .map(|e| match &e.event {
            Some(Event::State(s)) => format!("state:{s}"),
            Some(Event::Epoch(m)) => format!("epoch:{}", m.epoch),
            Some(Event::Episode(_)) => "episode".into(),
            Some(Event::ProgressJson(_)) => "progress".into(),
            None => "none".into(),
        })
        .collect();
    assert_eq!(
        kinds,
        vec!["state:1", "state:2", "state:3", "epoch:1", "epoch:2", "state:4"]
    );
    // Every event says its attempt: none before the lease, then the first.
    let attempts: Vec<u32> = events.iter().map(|e| e.attempt).collect();
    assert_eq!(attempts, vec![0, 1, 1, 1, 1, 1]);
    // After the end, replay from a seq.
    let mut stream = step(
        "watch again",
        c.tasks.watch_task(pb::WatchTaskRequest {
            id: task.id.clone(),
            after_seq: 4,
        }),
    )
    .await
    .unwrap()
    .into_inner();
    let mut tail = Vec::new();
    while let Some(e) = step("next", stream.message()).await.unwrap() {
        tail.push(e.seq);
    }
    assert_eq!(tail, vec![5, 6]);

    // The model: get, download, alias.
    let got = step(
        "get model",
        c.models.get_model(pb::GetModelRequest {
            id: model.id.clone(),
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(got, model);
    let metrics: serde_json::Value = serde_json::from_str(&got.metrics_json).unwrap();
    assert!(metrics.get("epochs").is_some());
    let hyper: serde_json::Value = serde_json::from_str(&got.hyperparameters_json).unwrap();
    assert!(hyper.get("config").is_some());
    let mut dl = step(
        "download",
        c.models.download_model(pb::GetModelRequest {
            id: model.id.clone(),
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    let mut downloaded = Vec::new();
    while let Some(chunk) = step("chunk", dl.message()).await.unwrap() {
        assert_eq!(chunk.offset, downloaded.len() as u64);
        assert_eq!(chunk.total_bytes, bytes.len() as u64);
        assert!(chunk.data.len() <= 64 * 1024);
        downloaded.extend(chunk.data);
    }
    assert_eq!(downloaded, bytes);
    let aliased = step(
        "alias",
        c.models.set_alias(pb::SetAliasRequest {
            id: model.id.clone(),
            alias: "production".into(),
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(aliased.aliases, vec!["production"]);
    let by_alias = step(
        "by alias",
        c.models.get_model(pb::GetModelRequest {
            id: String::new(),
            object: "T".into(),
            alias: "production".into(),
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(by_alias.id, model.id);
    let listed = step(
        "list models",
        c.models.list_models(pb::ListModelsRequest { object: "T".into() }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(listed.models.len(), 1);

    // Plan with the learned policy, by alias.
    let plan = step(
        "plan",
        c.plan.plan(pb::PlanRequest {
            object: "T".into(),
            pose: Some(pb::Pose {
                x: 0.1,
                y: 0.1,
                theta: 0.0,
            }),
            goal: Some(pb::Pose::default()),
            model: "production".into(),
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(plan.q_values.len(), 6);
    assert!((1..=6).contains(&plan.push_point));
    assert_eq!(plan.inputs.len(), 10);
    s.stop().await;
}

#[tokio::test]
async fn cancel_reaches_the_worker_on_heartbeat() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let task = step("submit", c.tasks.submit_task(evaluate("T")))
        .await
        .unwrap()
        .into_inner();
    let lease = step(
        "lease",
        c.worker.lease_task(pb::LeaseTaskRequest {
            worker_id: "w".into(),
            kinds: vec![],
            lease_seconds: 0,
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert!(lease.task.is_some());
    let t = step(
        "cancel",
        c.tasks.cancel_task(pb::CancelTaskRequest { id: task.id.clone() }),
    )
    .await
    .unwrap()
    .into_inner();
    assert!(t.cancel_requested);
    assert_eq!(t.state, pb::TaskState::Leased as i32);
    let hb = step(
        "heartbeat",
        c.worker.heartbeat(pb::HeartbeatRequest {
            lease_id: lease.lease_id.clone(),
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert!(hb.cancel_requested);
    let done = step(
        "complete",
        c.worker.complete_task(pb::CompleteTaskRequest {
            lease_id: lease.lease_id.clone(),
            cancelled: true,
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(done.state, pb::TaskState::Cancelled as i32);
    let e = step(
        "heartbeat after",
        c.worker.heartbeat(pb::HeartbeatRequest {
            lease_id: lease.lease_id,
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    let e = step(
        "unknown lease",
        c.worker.heartbeat(pb::HeartbeatRequest {
            lease_id: "nope".into(),
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert!(e.message().starts_with("lease_id:"));
    s.stop().await;
}

#[tokio::test]
async fn lapsed_lease_is_requeued_by_the_reaper() {
    let s = TestServer::start_with(true, |c| c.reaper_interval = std::time::Duration::from_millis(100)).await;
    let mut c = clients(&s).await;
    let task = step("submit", c.tasks.submit_task(evaluate("T")))
        .await
        .unwrap()
        .into_inner();
    let first = step(
        "lease",
        c.worker.lease_task(pb::LeaseTaskRequest {
            worker_id: "w1".into(),
            kinds: vec![],
            lease_seconds: 1,
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert!(first.task.is_some());
    let again = step("wait for requeue", async {
        loop {
            tokio::time::sleep(std::time::Duration::from_millis(200)).await;
            let t = c
                .tasks
                .get_task(pb::GetTaskRequest { id: task.id.clone() })
                .await
                .unwrap()
                .into_inner();
            if t.state == pb::TaskState::Queued as i32 {
                return t;
            }
        }
    })
    .await;
    assert_eq!(again.attempts, 1);
    let second = step(
        "lease",
        c.worker.lease_task(pb::LeaseTaskRequest {
            worker_id: "w2".into(),
            kinds: vec![],
            lease_seconds: 30,
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(second.task.unwrap().attempts, 2);
    let e = step(
        "stale complete",
        c.worker.complete_task(pb::CompleteTaskRequest {
            lease_id: first.lease_id,
            success: true,
            ..Default::default()
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition);
    assert!(e.message().starts_with("lease_id:"), "{}", e.message());
    s.stop().await;
}
