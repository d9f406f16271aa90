//! Each resource's REST routes (objects, tasks, events, models and their
//! weights and aliases, plan, cancel) read and write the same data as
//! gRPC; re-registering an object returns its latest version, through
//! both.

use crate::T;
use crate::common::*;
use serde_json::json;
use switchpush_proto::v1 as pb;
use switchpush_proto::v1::object_service_client::ObjectServiceClient;
use switchpush_proto::v1::task_service_client::TaskServiceClient;
use switchpush_proto::v1::worker_service_client::WorkerServiceClient;

#[tokio::test]
async fn rest_reads_match_grpc() {
    let s = TestServer::start(true).await;
    let ch = s.channel().await;
    let mut objects = ObjectServiceClient::with_interceptor(ch.clone(), bearer(CLIENT_TOKEN));
    let mut tasks = TaskServiceClient::with_interceptor(ch.clone(), bearer(CLIENT_TOKEN));
    let mut worker = WorkerServiceClient::with_interceptor(ch, bearer(WORKER_TOKEN));

    // An object registered over REST reads the same over gRPC.
    let (status, reg) = json(
        s.http,
        "POST",
        "/api/v1/objects",
        T,
        Some(
            json!({"name": "plate", "polygon": [{"x": -0.05, "y": -0.04}, {"x": 0.05, "y": -0.04},
                                                 {"x": 0.05, "y": 0.04}, {"x": -0.05, "y": 0.04}],
                    "generate_push_points": 4}),
        ),
    )
    .await;
    assert_eq!(status, 200, "{reg}");
    assert_eq!(reg["version"], 1);
    let g = step(
        "get",
        objects.get_object(pb::GetObjectRequest {
            name: "plate".into(),
            version: 0,
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(reg["push_points"].as_array().unwrap().len(), g.push_points.len());
    assert_eq!(reg["area"].as_f64().unwrap(), g.area);
    assert_eq!(reg["h"].as_f64().unwrap(), g.h);
    assert_eq!(reg["created_unix_ms"].as_i64().unwrap(), g.created_unix_ms);
    for (r, p) in reg["push_points"].as_array().unwrap().iter().zip(&g.push_points) {
        assert_eq!(r["id"], p.id);
        assert_eq!(r["position"]["x"].as_f64().unwrap(), p.position.unwrap().x);
        assert_eq!(r["normal"]["y"].as_f64().unwrap(), p.normal.unwrap().y);
    }
    let (_, one) = json(s.http, "GET", "/api/v1/objects/T?version=1", T, None).await;
    assert_eq!(one["builtin"], true);
    assert_eq!(one["name"], "T");
    let (_, list) = json(s.http, "GET", "/api/v1/objects", T, None).await;
    assert_eq!(list["objects"].as_array().unwrap().len(), 5);

    // A task submitted over gRPC reads the same over REST.
    let task = step(
        "submit",
        tasks.submit_task(pb::SubmitTaskRequest {
            spec: Some(pb::submit_task_request::Spec::Train(pb::TrainSpec {
                object: "plate".into(),
                seed: 3,
                ..Default::default()
            })),
            idempotency_key: String::new(),
        }),
    )
    .await
    .unwrap()
    .into_inner();
    let (status, rt) = json(s.http, "GET", &format!("/api/v1/tasks/{}", task.id), T, None).await;
    assert_eq!(status, 200);
    assert_eq!(rt["id"], task.id.as_str());
    assert_eq!(rt["state"], "TASK_STATE_QUEUED");
    assert_eq!(rt["kind"], "TASK_KIND_TRAIN");
    assert_eq!(rt["train"]["object"], "plate");
    assert_eq!(rt["train"]["object_version"], 1);
    assert_eq!(rt["train"]["method"], "METHOD_SP_MPC");
    assert_eq!(rt["created_unix_ms"].as_i64().unwrap(), task.created_unix_ms);

    // One submitted over REST reads the same over gRPC.
    let (status, rt2) = json(
        s.http,
        "POST",
        "/api/v1/tasks",
        T,
        Some(json!({"evaluate": {"object": "T", "selector": "random", "episodes": 3}})),
    )
    .await;
    assert_eq!(status, 200, "{rt2}");
    let id2 = rt2["id"].as_str().unwrap().to_string();
    let g2 = step("get", tasks.get_task(pb::GetTaskRequest { id: id2.clone() }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(g2.kind, pb::TaskKind::Evaluate as i32);
    let Some(pb::task::Spec::Evaluate(spec)) = g2.spec else {
        panic!("evaluate spec")
    };
    assert_eq!((spec.selector.as_str(), spec.episodes), ("random", 3));

    let (_, page) = json(s.http, "GET", "/api/v1/tasks?kind=TASK_KIND_TRAIN", T, None).await;
    assert_eq!(page["tasks"].as_array().unwrap().len(), 1);
    let (_, page) = json(s.http, "GET", "/api/v1/tasks?state=queued&page_size=1", T, None).await;
    assert_eq!(page["tasks"].as_array().unwrap().len(), 1);
    assert_eq!(page["tasks"][0]["id"], id2.as_str());
    let token = page["next_page_token"].as_str().unwrap().to_string();
    assert!(!token.is_empty());
    let (_, page2) = json(
        s.http,
        "GET",
        &format!("/api/v1/tasks?state=queued&page_size=1&page_token={token}"),
        T,
        None,
    )
    .await;
    assert_eq!(page2["tasks"][0]["id"], task.id.as_str());

    // A worker trains it; REST shows the events, the model and its weights.
    let lease = step(
        "lease",
        worker.lease_task(pb::LeaseTaskRequest {
            worker_id: "w".into(),
            kinds: vec![pb::TaskKind::Train as i32],
            lease_seconds: 30,
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(lease.task.as_ref().unwrap().id, task.id);
    // The plate is not a builtin: make a model file for it.
    let bytes = {
        use switchpush_core::learn::{TrainConfig, Trainer};
        let (_, o) = json(s.http, "GET", "/api/v1/objects/plate", T, None).await;
        let spec = switchpush_core::ObjectSpec {
            name: "plate".into(),
            polygon: o["polygon"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| [p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap()])
                .collect(),
            com: Some([o["com"]["x"].as_f64().unwrap(), o["com"]["y"].as_f64().unwrap()]),
            h: None,
            pusher_radius: Some(o["pusher_radius"].as_f64().unwrap()),
            push_points: Some(switchpush_core::object::PushPointsSpec::Given(
                o["push_points"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|p| {
                        [
                            p["position"]["x"].as_f64().unwrap(),
                            p["position"]["y"].as_f64().unwrap(),
                        ]
                    })
                    .collect(),
            )),
        };
        let object = switchpush_core::Object::from_spec(&spec).unwrap();
        let trainer = Trainer::new(object, Default::default(), TrainConfig::default(), 3).unwrap();
        serde_json::to_vec(&trainer.model_file(None).unwrap()).unwrap()
    };
    let model = step(
        "upload",
        worker.upload_model(pb::UploadModelRequest {
            lease_id: lease.lease_id.clone(),
            data: bytes.clone(),
            parent_id: String::new(),
        }),
    )
    .await
    .unwrap()
    .into_inner();
    step(
        "complete",
        worker.complete_task(pb::CompleteTaskRequest {
            lease_id: lease.lease_id.clone(),
            success: true,
            model_version: model.id.clone(),
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let (_, events) = json(s.http, "GET", &format!("/api/v1/tasks/{}/events", task.id), T, None).await;
    let states: Vec<&str> = events["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|e| e["state"].as_str())
        .collect();
    assert_eq!(
        states,
        vec!["TASK_STATE_QUEUED", "TASK_STATE_LEASED", "TASK_STATE_SUCCEEDED"]
    );
    let (_, after) = json(
        s.http,
        "GET",
        &format!("/api/v1/tasks/{}/events?after_seq=2", task.id),
        T,
        None,
    )
    .await;
    assert_eq!(after["events"].as_array().unwrap().len(), 1);

    let (_, models) = json(s.http, "GET", "/api/v1/models?object=plate", T, None).await;
    assert_eq!(models["models"][0]["id"], model.id.as_str());
    assert_eq!(models["models"][0]["sha256"], model.sha256.as_str());
    let (status, m) = json(
        s.http,
        "POST",
        &format!("/api/v1/models/{}/alias", model.id),
        T,
        Some(json!({"alias": "production"})),
    )
    .await;
    assert_eq!(status, 200, "{m}");
    assert_eq!(m["aliases"], json!(["production"]));
    let (_, m) = json(s.http, "GET", &format!("/api/v1/models/{}", model.id), T, None).await;
    assert_eq!(m["task_id"], task.id.as_str());
    assert_eq!(m["size_bytes"].as_u64().unwrap(), bytes.len() as u64);
    let (status, w) = step(
        "weights",
        http_get(s.http, &format!("/api/v1/models/{}/weights", model.id), T),
    )
    .await
    .unwrap();
    assert_eq!(status, 200);
    assert_eq!(w, bytes);

    // Plan over REST, with the alias.
    let (status, plan) = json(
        s.http,
        "POST",
        "/api/v1/plan",
        T,
        Some(
            json!({"object": "plate", "pose": {"x": 0.1, "y": 0.05, "theta": 0.3}, "goal": {"x": 0, "y": 0, "theta": 0},
                    "model": "production"}),
        ),
    )
    .await;
    assert_eq!(status, 200, "{plan}");
    assert_eq!(plan["q_values"].as_array().unwrap().len(), 4);
    assert_eq!(plan["inputs"].as_array().unwrap().len(), 10);

    // Cancel over REST.
    let (status, c) = json(s.http, "POST", &format!("/api/v1/tasks/{id2}/cancel"), T, None).await;
    assert_eq!(status, 200);
    assert_eq!(c["state"], "TASK_STATE_CANCELLED");
    s.stop().await;
}

/// Re-registering an object's latest spec returns that version unchanged
/// (what objects.proto says); another spec is the next version.
#[tokio::test]
async fn re_registering_an_identical_object_returns_its_latest_version() {
    let s = TestServer::start(true).await;
    let square = |side: f64| {
        json!({"name": "square", "polygon": [{"x": 0, "y": 0}, {"x": side, "y": 0}, {"x": side, "y": side},
                                                  {"x": 0, "y": side}]})
    };
    let (_, v1) = json(s.http, "POST", "/api/v1/objects", T, Some(square(0.1))).await;
    let (_, again) = json(s.http, "POST", "/api/v1/objects", T, Some(square(0.1))).await;
    assert_eq!(v1["version"], 1, "{v1}");
    assert_eq!(again, v1, "the same version, unchanged");
    let (_, v2) = json(s.http, "POST", "/api/v1/objects", T, Some(square(0.12))).await;
    assert_eq!(v2["version"], 2, "{v2}");
    let (_, v2again) = json(s.http, "POST", "/api/v1/objects", T, Some(square(0.12))).await;
    assert_eq!(v2again["version"], 2);
    // Through gRPC too.
    let mut objects = ObjectServiceClient::with_interceptor(s.channel().await, bearer(CLIENT_TOKEN));
    let req = pb::RegisterObjectRequest {
        name: "square".into(),
        polygon: [(0.0, 0.0), (0.12, 0.0), (0.12, 0.12), (0.0, 0.12)]
            .map(|(x, y)| pb::Vec2 { x, y })
            .to_vec(),
        ..Default::default()
    };
    let got = step("register", objects.register_object(req))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        (got.version, got.created_unix_ms),
        (2, v2["created_unix_ms"].as_i64().unwrap())
    );
    s.stop().await;
}
