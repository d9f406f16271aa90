//! The gRPC API through the generated tonic clients: objects, tasks, a fake
//! worker, WatchTask, models, Plan, auth, health and reflection.

mod common;

use common::*;
use switchpush_proto::v1 as pb;
use switchpush_proto::v1::model_service_client::ModelServiceClient;
use switchpush_proto::v1::object_service_client::ObjectServiceClient;
use switchpush_proto::v1::plan_service_client::PlanServiceClient;
use switchpush_proto::v1::task_service_client::TaskServiceClient;
use switchpush_proto::v1::worker_service_client::WorkerServiceClient;
use tonic::Code;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

type C = InterceptedService<Channel, Bearer>;

struct Clients {
    objects: ObjectServiceClient<C>,
    tasks: TaskServiceClient<C>,
    models: ModelServiceClient<C>,
    plan: PlanServiceClient<C>,
    worker: WorkerServiceClient<C>,
}

async fn clients(s: &TestServer) -> Clients {
    let ch = s.channel().await;
    let c = bearer(CLIENT_TOKEN);
    Clients {
        objects: ObjectServiceClient::with_interceptor(ch.clone(), c.clone()),
        tasks: TaskServiceClient::with_interceptor(ch.clone(), c.clone()),
        models: ModelServiceClient::with_interceptor(ch.clone(), c.clone()),
        plan: PlanServiceClient::with_interceptor(ch.clone(), c),
        worker: WorkerServiceClient::with_interceptor(ch, bearer(WORKER_TOKEN)).max_decoding_message_size(64 << 20),
    }
}

fn v(x: f64, y: f64) -> pb::Vec2 {
    pb::Vec2 { x, y }
}

fn square(name: &str, side: f64) -> pb::RegisterObjectRequest {
    let h = side / 2.0;
    pb::RegisterObjectRequest {
        name: name.into(),
        polygon: vec![v(-h, -h), v(h, -h), v(h, h), v(-h, h)],
        ..Default::default()
    }
}

fn train(object: &str) -> pb::SubmitTaskRequest {
    pb::SubmitTaskRequest {
        spec: Some(pb::submit_task_request::Spec::Train(pb::TrainSpec {
            object: object.into(),
            seed: 7,
            epochs: 2,
            ..Default::default()
        })),
        idempotency_key: String::new(),
    }
}

fn evaluate(object: &str) -> pb::SubmitTaskRequest {
    pb::SubmitTaskRequest {
        spec: Some(pb::submit_task_request::Spec::Evaluate(pb::EvaluateSpec {
            object: object.into(),
            episodes: 5,
            ..Default::default()
        })),
        idempotency_key: String::new(),
    }
}

#[tokio::test]
async fn objects_register_get_list() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let v1 = step("register", c.objects.register_object(square("box", 0.1)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((v1.name.as_str(), v1.version, v1.builtin), ("box", 1, false));
    assert_eq!(v1.push_points.len(), 6);
    assert!((v1.area - 0.01).abs() < 1e-12);
    assert!(v1.h_derived);
    let v2 = step("register", c.objects.register_object(square("box", 0.12)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(v2.version, 2);
    let got = step(
        "get",
        c.objects.get_object(pb::GetObjectRequest {
            name: "box".into(),
            version: 1,
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(got, v1);
    let list = step("list", c.objects.list_objects(pb::ListObjectsRequest {}))
        .await
        .unwrap()
        .into_inner();
    let names: Vec<(&str, u32)> = list.objects.iter().map(|o| (o.name.as_str(), o.version)).collect();
    assert_eq!(
        names,
        vec![("L", 1), ("T", 1), ("box", 2), ("trapezoid", 1), ("triangle", 1)]
    );
    let t = list.objects.iter().find(|o| o.name == "T").unwrap();
    assert!(t.builtin);
    assert_eq!(
        t.push_points.iter().map(|p| p.id).collect::<Vec<_>>(),
        vec![1, 2, 3, 4, 5, 6]
    );

    let mut bad = square("bowtie", 0.1);
    bad.polygon = vec![v(0.0, 0.0), v(0.1, 0.1), v(0.1, 0.0), v(0.0, 0.1)];
    let e = step("register", c.objects.register_object(bad)).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("polygon:"), "{}", e.message());
    let mut bad = square("box", 0.1);
    bad.pusher_radius = Some(-1.0);
    let e = step("register", c.objects.register_object(bad)).await.unwrap_err();
    assert!(e.message().starts_with("pusher_radius:"), "{}", e.message());
    let e = step("register", c.objects.register_object(square("T", 0.1)))
        .await
        .unwrap_err();
    assert!(e.message().starts_with("name:"), "{}", e.message());
    let e = step(
        "get",
        c.objects.get_object(pb::GetObjectRequest {
            name: "hexagon".into(),
            version: 0,
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert!(e.message().contains("hexagon"));
    s.stop().await;
}

#[tokio::test]
async fn tasks_submit_get_list_filter_cancel() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let a = step("submit", c.tasks.submit_task(train("T")))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(a.state, pb::TaskState::Queued as i32);
    assert_eq!(a.kind, pb::TaskKind::Train as i32);
    let Some(pb::task::Spec::Train(spec)) = &a.spec else {
        panic!("train spec expected")
    };
    assert_eq!(spec.object_version, 1, "the latest version is resolved at submission");
    assert_eq!(spec.method, pb::Method::SpMpc as i32);
    let b = step("submit", c.tasks.submit_task(evaluate("L")))
        .await
        .unwrap()
        .into_inner();
    let got = step("get", c.tasks.get_task(pb::GetTaskRequest { id: a.id.clone() }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(got, a);

    let e = step("submit", c.tasks.submit_task(train("hexagon"))).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(e.message(), "train.object: unknown object \"hexagon\"");
    let e = step(
        "submit",
        c.tasks.submit_task(pb::SubmitTaskRequest {
            spec: None,
            idempotency_key: String::new(),
        }),
    )
    .await
    .unwrap_err();
    assert!(e.message().starts_with("spec:"), "{}", e.message());
    let mut bad = evaluate("T");
    if let Some(pb::submit_task_request::Spec::Evaluate(s)) = &mut bad.spec {
        s.selector = "clairvoyant".into();
    }
    let e = step("submit", c.tasks.submit_task(bad)).await.unwrap_err();
    assert!(e.message().starts_with("evaluate.selector:"), "{}", e.message());

    let mut keyed = evaluate("T");
    keyed.idempotency_key = "abc".into();
    let k1 = step("submit", c.tasks.submit_task(keyed.clone()))
        .await
        .unwrap()
        .into_inner();
    let k2 = step("submit", c.tasks.submit_task(keyed)).await.unwrap().into_inner();
    assert_eq!(k1.id, k2.id);

    let all = step("list", c.tasks.list_tasks(pb::ListTasksRequest::default()))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        all.tasks.iter().map(|t| t.id.as_str()).collect::<Vec<_>>(),
        vec![&k1.id, &b.id, &a.id]
    );
    let trains = step(
        "list",
        c.tasks.list_tasks(pb::ListTasksRequest {
            kind: pb::TaskKind::Train as i32,
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(trains.tasks.len(), 1);
    let page = step(
        "list",
        c.tasks.list_tasks(pb::ListTasksRequest {
            page_size: 2,
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(page.tasks.len(), 2);
    let rest = step(
        "list",
        c.tasks.list_tasks(pb::ListTasksRequest {
            page_size: 2,
            page_token: page.next_page_token.clone(),
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(rest.tasks.len(), 1);
    assert!(rest.next_page_token.is_empty());

    let cancelled = step(
        "cancel",
        c.tasks.cancel_task(pb::CancelTaskRequest { id: b.id.clone() }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(cancelled.state, pb::TaskState::Cancelled as i32);
    let queued = step(
        "list",
        c.tasks.list_tasks(pb::ListTasksRequest {
            state: pb::TaskState::Queued as i32,
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(queued.tasks.len(), 2);
    let e = step(
        "cancel",
        c.tasks.cancel_task(pb::CancelTaskRequest { id: "nope".into() }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    s.stop().await;
}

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

#[tokio::test]
async fn plan_greedy_returns_a_push_point_and_inputs() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let req = pb::PlanRequest {
        object: "T".into(),
        pose: Some(pb::Pose {
            x: 0.1,
            y: 0.1,
            theta: 0.0,
        }),
        goal: Some(pb::Pose::default()),
        ..Default::default()
    };
    let p = step("plan", c.plan.plan(req.clone())).await.unwrap().into_inner();
    assert!((1..=6).contains(&p.push_point), "{}", p.push_point);
    assert!(p.q_values.is_empty());
    assert_eq!(p.inputs.len(), 10);
    assert_eq!(p.predicted.len(), 11);
    assert!(!p.at_goal);
    assert!(p.inputs.iter().all(|u| u.x.abs() <= 0.0101 && u.y.abs() <= 0.0101));
    assert!(p.inputs.iter().any(|u| u.x.hypot(u.y) > 1e-4), "the MPC should push");
    let start = p.pusher_start.unwrap();
    assert!(start.x.is_finite() && start.y.is_finite());
    // A fixed point.
    let mut fixed = req.clone();
    fixed.push_point = 3;
    assert_eq!(
        step("plan", c.plan.plan(fixed)).await.unwrap().into_inner().push_point,
        3
    );
    let mut bad = req.clone();
    bad.push_point = 9;
    let e = step("plan", c.plan.plan(bad)).await.unwrap_err();
    assert!(e.message().starts_with("push_point:"), "{}", e.message());
    let mut bad = req.clone();
    bad.pose = None;
    let e = step("plan", c.plan.plan(bad)).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(e.message(), "pose: required");
    let mut bad = req.clone();
    bad.object = "hexagon".into();
    assert_eq!(step("plan", c.plan.plan(bad)).await.unwrap_err().code(), Code::NotFound);
    let mut bad = req.clone();
    bad.model = "production".into();
    let e = step("plan", c.plan.plan(bad)).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert!(e.message().starts_with("model:"), "{}", e.message());
    // At the goal.
    let mut at = req;
    at.pose = Some(pb::Pose::default());
    assert!(step("plan", c.plan.plan(at)).await.unwrap().into_inner().at_goal);
    s.stop().await;
}

#[tokio::test]
async fn auth_rejects_missing_wrong_and_role_mismatched_tokens() {
    let s = TestServer::start(true).await;
    let ch = s.channel().await;
    let list = pb::ListObjectsRequest {};
    let mut none = ObjectServiceClient::with_interceptor(ch.clone(), Bearer(None));
    let e = step("none", none.list_objects(list)).await.unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    let mut wrong = ObjectServiceClient::with_interceptor(ch.clone(), bearer("guess"));
    assert_eq!(
        step("wrong", wrong.list_objects(list)).await.unwrap_err().code(),
        Code::Unauthenticated
    );
    let mut as_worker = ObjectServiceClient::with_interceptor(ch.clone(), bearer(WORKER_TOKEN));
    assert_eq!(
        step("worker on client", as_worker.list_objects(list))
            .await
            .unwrap_err()
            .code(),
        Code::PermissionDenied
    );
    let mut worker_as_client = WorkerServiceClient::with_interceptor(ch.clone(), bearer(CLIENT_TOKEN));
    let e = step(
        "client on worker",
        worker_as_client.lease_task(pb::LeaseTaskRequest {
            worker_id: "w".into(),
            ..Default::default()
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);
    let mut worker_none = WorkerServiceClient::with_interceptor(ch.clone(), Bearer(None));
    let e = step(
        "no token on worker",
        worker_none.heartbeat(pb::HeartbeatRequest::default()),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    let mut ok = ObjectServiceClient::with_interceptor(ch, bearer(CLIENT_TOKEN));
    assert!(step("ok", ok.list_objects(list)).await.is_ok());
    s.stop().await;
}

#[tokio::test]
async fn open_on_loopback_and_refuses_other_addresses_without_tokens() {
    let s = TestServer::start(false).await;
    let mut c = ObjectServiceClient::new(s.channel().await);
    assert!(step("open", c.list_objects(pb::ListObjectsRequest {})).await.is_ok());
    s.stop().await;
    let auth = switchpush_server::auth::Auth::new(vec![], vec![]).unwrap();
    let public: std::net::SocketAddr = "192.0.2.1:50051".parse().unwrap();
    let local: std::net::SocketAddr = "127.0.0.1:50051".parse().unwrap();
    assert!(auth.check_startup(&[local]).is_ok());
    match auth.check_startup(&[local, public]) {
        Err(switchpush_server::ServerError::TokensRequired { field, addr }) => {
            assert_eq!(field, "client_tokens");
            assert_eq!(addr, public);
        }
        other => panic!("expected TokensRequired, got {other:?}"),
    }
    let tokens = switchpush_server::auth::Auth::new(vec!["a".into()], vec!["b".into()]).unwrap();
    assert!(tokens.check_startup(&[public]).is_ok());
    assert!(switchpush_server::auth::Auth::new(vec!["same".into()], vec!["same".into()]).is_err());
}

#[tokio::test]
async fn health_is_serving_and_reflection_lists_the_services() {
    let s = TestServer::start(true).await;
    let ch = s.channel().await;
    let mut health = tonic_health::pb::health_client::HealthClient::new(ch.clone());
    for service in ["", "switchpush.v1.TaskService", "switchpush.v1.WorkerService"] {
        let r = step(
            "health",
            health.check(tonic_health::pb::HealthCheckRequest {
                service: service.into(),
            }),
        )
        .await
        .unwrap()
        .into_inner();
        assert_eq!(
            r.status,
            tonic_health::pb::health_check_response::ServingStatus::Serving as i32,
            "{service}"
        );
    }
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    let mut refl = ServerReflectionClient::new(ch);
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut stream = step("reflection", refl.server_reflection_info(tokio_stream::iter(vec![req])))
        .await
        .unwrap()
        .into_inner();
    let r = step("reflection reply", stream.message())
        .await
        .unwrap()
        .expect("a reply");
    let Some(MessageResponse::ListServicesResponse(list)) = r.message_response else {
        panic!("expected a service list")
    };
    let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    for want in [
        "switchpush.v1.ObjectService",
        "switchpush.v1.TaskService",
        "switchpush.v1.ModelService",
        "switchpush.v1.PlanService",
        "switchpush.v1.WorkerService",
        "grpc.reflection.v1.ServerReflection",
        "grpc.reflection.v1alpha.ServerReflection",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} missing from {names:?}");
    }

    // Issue 11: v1alpha too (grpcio-reflection and older tools speak only
    // it): the same services, and a service's file.
    {
        use tonic_reflection::pb::v1alpha::ServerReflectionRequest;
        use tonic_reflection::pb::v1alpha::server_reflection_client::ServerReflectionClient;
        use tonic_reflection::pb::v1alpha::server_reflection_request::MessageRequest;
        use tonic_reflection::pb::v1alpha::server_reflection_response::MessageResponse;
        let mut refl = ServerReflectionClient::new(s.channel().await);
        let reqs = vec![
            ServerReflectionRequest {
                host: String::new(),
                message_request: Some(MessageRequest::ListServices(String::new())),
            },
            ServerReflectionRequest {
                host: String::new(),
                message_request: Some(MessageRequest::FileContainingSymbol("switchpush.v1.TaskService".into())),
            },
        ];
        let mut stream = step(
            "v1alpha reflection",
            refl.server_reflection_info(tokio_stream::iter(reqs)),
        )
        .await
        .expect("v1alpha reflection is served")
        .into_inner();
        let r = step("v1alpha list", stream.message()).await.unwrap().expect("a reply");
        let Some(MessageResponse::ListServicesResponse(list)) = r.message_response else {
            panic!("expected a service list, got {:?}", r.message_response)
        };
        let alpha: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
        for want in &names {
            assert!(alpha.contains(want), "v1alpha: {want} missing from {alpha:?}");
        }
        let r = step("v1alpha file", stream.message()).await.unwrap().expect("a reply");
        let Some(MessageResponse::FileDescriptorResponse(files)) = r.message_response else {
            panic!("expected a file descriptor, got {:?}", r.message_response)
        };
        assert!(!files.file_descriptor_proto.is_empty());
    }
    s.stop().await;
}

/// Issue 11: a training configuration is checked whole at submit, by the
/// parser the worker runs: unknown keys, unbounded counts, a goal outside
/// the workspace and a margin that leaves no room are refused, naming the
/// key; nothing is queued.
#[tokio::test]
async fn train_configs_are_checked_whole_at_submit() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let with_config = |config: &str| {
        let mut r = train("T");
        if let Some(pb::submit_task_request::Spec::Train(t)) = &mut r.spec {
            t.config_json = config.into();
        }
        r
    };
    let cases = [
        (
            r#"{"eval_episodes": 1000000000, "episodes_per_epoch": 1}"#,
            "train.config_json.eval_episodes",
        ),
        (r#"{"pusher_raduis": 0.01}"#, "train.config_json.pusher_raduis"),
        (
            r#"{"targets": {"eval_episode": 5}}"#,
            "train.config_json.targets.eval_episode",
        ),
        (r#"{"goal": [1e308, 0, 0]}"#, "train.config_json.goal"),
        (r#"{"goal": [0.4, 0.0, 0.0]}"#, "train.config_json.goal"),
        (r#"{"start_margin": 1}"#, "train.config_json.start_margin"),
        (
            r#"{"episodes_per_epoch": 100000}"#,
            "train.config_json.episodes_per_epoch",
        ),
        (r#"{"replay_capacity": 10000000}"#, "train.config_json.replay_capacity"),
        (r#"{"batch_size": 65536}"#, "train.config_json.batch_size"),
        (r#"{"warmup": 1000000}"#, "train.config_json.warmup"),
        (r#"{"updates_per_step": 1000}"#, "train.config_json.updates_per_step"),
        (r#"{"target_update": 100000000}"#, "train.config_json.target_update"),
        (
            r#"{"epsilon_decay_epochs": 1000000000}"#,
            "train.config_json.epsilon_decay_epochs",
        ),
        (r#"{"net": {"hidden": [1024, 1024]}}"#, "train.config_json.net.hidden"),
        (
            r#"{"targets": {"eval_episodes": 1000000}}"#,
            "train.config_json.targets.eval_episodes",
        ),
        (
            r#"{"targets": {"screen_episodes": 1000000}}"#,
            "train.config_json.targets.screen_episodes",
        ),
        (
            r#"{"targets": {"max_epochs": 1000000}}"#,
            "train.config_json.targets.max_epochs",
        ),
        (r#"{"batch_size": "lots"}"#, "train.config_json.batch_size"),
        ("[]", "train.config_json"),
    ];
    for (config, field) in cases {
        let e = step("submit", c.tasks.submit_task(with_config(config)))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{config}: {}", e.message());
        assert!(
            e.message().starts_with(&format!("{field}: ")),
            "{config}: {}",
            e.message()
        );
    }
    let mut long = train("T");
    if let Some(pb::submit_task_request::Spec::Train(t)) = &mut long.spec {
        t.epochs = 10_001;
    }
    let e = step("submit", c.tasks.submit_task(long)).await.unwrap_err();
    assert!(e.message().starts_with("train.epochs: "), "{}", e.message());
    let mut many = evaluate("T");
    if let Some(pb::submit_task_request::Spec::Evaluate(t)) = &mut many.spec {
        t.episodes = 10_001;
    }
    let e = step("submit", c.tasks.submit_task(many)).await.unwrap_err();
    assert!(e.message().starts_with("evaluate.episodes: "), "{}", e.message());
    let none = step("list", c.tasks.list_tasks(pb::ListTasksRequest::default()))
        .await
        .unwrap()
        .into_inner();
    assert!(none.tasks.is_empty(), "{:?}", none.tasks);

    // The bounds themselves, and the worker's own keys, are accepted.
    let ok = r#"{"eval_episodes": 10000, "eval_seed": 3, "episodes_per_epoch": 1000,
        "net": {"hidden": [256, 256]}, "goal": [0.1, -0.1, 1.0], "start_margin": 0.05,
        "targets": {"max_epochs": 10000}}"#;
    let t = step("submit", c.tasks.submit_task(with_config(ok)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(t.state, pb::TaskState::Queued as i32);
    s.stop().await;
}

/// Issue 11, finding 6: a typed training configuration is accepted beside
/// the legacy JSON (one of them), checked by the same rules naming
/// `train.config.<field>`, and stored with the JSON that runs.
#[tokio::test]
async fn typed_train_configs_are_checked_and_stored_with_their_json() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let with = |config: pb::TrainConfig, json: &str| {
        let mut r = train("T");
        if let Some(pb::submit_task_request::Spec::Train(t)) = &mut r.spec {
            t.config = Some(config);
            t.config_json = json.into();
        }
        r
    };
    let typed = pb::TrainConfig {
        episodes_per_epoch: Some(3),
        net: Some(pb::NetConfig { hidden: vec![16, 16] }),
        optimizer: Some(pb::OptimizerConfig {
            kind: pb::Optimizer::Adam as i32,
            learning_rate: Some(1e-3),
            ..Default::default()
        }),
        goal: Some(pb::Pose {
            x: 0.05,
            y: 0.0,
            theta: 0.5,
        }),
        eval_episodes: Some(4),
        ..Default::default()
    };
    let task = step("submit", c.tasks.submit_task(with(typed.clone(), "")))
        .await
        .unwrap()
        .into_inner();
    let Some(pb::task::Spec::Train(spec)) = task.spec else {
        panic!("a train spec")
    };
    assert_eq!(spec.config.as_ref(), Some(&typed));
    let stored: serde_json::Value = serde_json::from_str(&spec.config_json).unwrap();
    assert_eq!(
        stored,
        serde_json::json!({"episodes_per_epoch": 3, "net": {"hidden": [16, 16]},
                           "optimizer": {"kind": "adam", "learning_rate": 1e-3},
                           "goal": [0.05, 0.0, 0.5], "eval_episodes": 4})
    );
    // What the worker parses is the configuration given.
    let (config, eval_episodes, _) = parse_as_the_worker_does(&spec.config_json);
    assert_eq!((config.episodes_per_epoch, eval_episodes), (3, Some(4)));
    assert_eq!(config.net.hidden, vec![16, 16]);
    let both = step("both", c.tasks.submit_task(with(typed, r#"{"warmup": 3}"#)))
        .await
        .unwrap_err();
    assert_eq!(both.code(), Code::InvalidArgument);
    assert!(both.message().starts_with("train.config: "), "{}", both.message());
    for (config, field) in [
        (
            pb::TrainConfig {
                batch_size: Some(65536),
                ..Default::default()
            },
            "train.config.batch_size",
        ),
        (
            pb::TrainConfig {
                gamma: Some(f64::NAN),
                ..Default::default()
            },
            "train.config.gamma",
        ),
        (
            pb::TrainConfig {
                optimizer: Some(pb::OptimizerConfig {
                    kind: 9,
                    ..Default::default()
                }),
                ..Default::default()
            },
            "train.config.optimizer.kind",
        ),
        (
            pb::TrainConfig {
                targets: Some(pb::TrainTargets {
                    eval_episodes: Some(1_000_000),
                    ..Default::default()
                }),
                ..Default::default()
            },
            "train.config.targets.eval_episodes",
        ),
    ] {
        let e = step("submit", c.tasks.submit_task(with(config, ""))).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{field}: {}", e.message());
        assert!(e.message().starts_with(&format!("{field}: ")), "{}", e.message());
    }
    s.stop().await;
}

/// The worker's parse of a stored `config_json` (core's parser).
fn parse_as_the_worker_does(text: &str) -> (switchpush_core::learn::TrainConfig, Option<usize>, Option<u64>) {
    switchpush_core::learn::TrainConfig::from_task_json(text, "train.config_json").expect("a valid config")
}

/// Issue 11: an error quotes at most a short prefix of a request value, so
/// a huge name or model id cannot push the status over a client's header
/// limit (a default Python client then saw RESOURCE_EXHAUSTED).
#[tokio::test]
async fn errors_do_not_echo_oversized_values() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let name = "a".repeat(100_000);
    let e = step(
        "get",
        c.objects.get_object(pb::GetObjectRequest {
            name: name.clone(),
            version: 0,
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{}", e.message());
    assert!(e.message().len() <= 1024, "{} bytes", e.message().len());
    assert!(e.message().starts_with("name: object \"aaaa"), "{}", e.message());
    assert!(e.message().contains("(100000 bytes)"), "{}", e.message());

    let mut reg = square(&name, 0.1);
    reg.name = "é".repeat(50_000);
    let e = step("register", c.objects.register_object(reg)).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{}", e.message());
    assert!(e.message().len() <= 1024, "{} bytes", e.message().len());

    let model = "m".repeat(3 << 20);
    let mut ev = evaluate("T");
    if let Some(pb::submit_task_request::Spec::Evaluate(t)) = &mut ev.spec {
        t.model = model;
    }
    let e = step("submit", c.tasks.submit_task(ev)).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{}", e.message());
    assert!(e.message().starts_with("evaluate.model: "), "{}", e.message());
    assert!(e.message().len() <= 1024, "{} bytes", e.message().len());

    let e = step(
        "get task",
        c.tasks.get_task(pb::GetTaskRequest {
            id: "t".repeat(1 << 20),
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{}", e.message());
    assert!(e.message().len() <= 1024, "{} bytes", e.message().len());
    s.stop().await;
}
