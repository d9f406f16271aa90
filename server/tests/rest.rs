//! The REST API: the same data as gRPC, error JSON naming the field, auth,
//! strict bodies, task events as server-sent events, idempotent object
//! registration, and the OpenAPI document.

mod common;

use common::*;
use serde_json::{Value, json};
use switchpush_proto::v1 as pb;
use switchpush_proto::v1::object_service_client::ObjectServiceClient;
use switchpush_proto::v1::task_service_client::TaskServiceClient;
use switchpush_proto::v1::worker_service_client::WorkerServiceClient;

const T: Option<&str> = Some(CLIENT_TOKEN);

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

fn error_of(v: &Value) -> (&str, &str, &str) {
    (
        v["error"]["code"].as_str().unwrap_or(""),
        v["error"]["field"].as_str().unwrap_or(""),
        v["error"]["message"].as_str().unwrap_or(""),
    )
}

#[tokio::test]
async fn rest_errors_name_the_field() {
    let s = TestServer::start(true).await;
    let (status, e) = json(
        s.http,
        "POST",
        "/api/v1/tasks",
        T,
        Some(json!({"train": {"object": "hexagon"}})),
    )
    .await;
    assert_eq!(status, 400);
    assert_eq!(
        error_of(&e),
        (
            "INVALID_ARGUMENT",
            "train.object",
            "train.object: unknown object \"hexagon\""
        )
    );
    let (status, e) = json(s.http, "GET", "/api/v1/tasks/nope", T, None).await;
    assert_eq!(status, 404);
    assert_eq!(error_of(&e).0, "NOT_FOUND");
    assert_eq!(error_of(&e).1, "id");
    let (status, e) = json(s.http, "GET", "/api/v1/tasks?state=sleeping", T, None).await;
    assert_eq!(status, 400);
    assert_eq!(error_of(&e).1, "state");
    let (status, e) = json(s.http, "GET", "/api/v1/tasks?page_size=lots", T, None).await;
    assert_eq!(status, 400);
    assert_eq!(error_of(&e).1, "page_size");
    let (status, e) = json(
        s.http,
        "POST",
        "/api/v1/objects",
        T,
        Some(json!({"name": "bad name!", "polygon": [{"x": 0, "y": 0}, {"x": 0.1, "y": 0}, {"x": 0, "y": 0.1}]})),
    )
    .await;
    assert_eq!(status, 400);
    assert_eq!(error_of(&e).1, "name");
    let (status, e) = json(
        s.http,
        "POST",
        "/api/v1/plan",
        T,
        Some(json!({"object": "T", "goal": {"x": 0, "y": 0, "theta": 0}})),
    )
    .await;
    assert_eq!(status, 400);
    assert_eq!(error_of(&e), ("INVALID_ARGUMENT", "pose", "pose: required"));
    let (status, e) = json(s.http, "POST", "/api/v1/plan", T, Some(json!({"object": 5}))).await;
    assert_eq!(status, 400);
    assert_eq!(error_of(&e).1, "object");
    let (status, e) = json(s.http, "GET", "/api/v1/nothing-here", T, None).await;
    assert_eq!(status, 404);
    assert_eq!(error_of(&e).0, "NOT_FOUND");

    // Auth.
    let (status, e) = json(s.http, "GET", "/api/v1/objects", None, None).await;
    assert_eq!(status, 401);
    assert_eq!(error_of(&e).0, "UNAUTHENTICATED");
    let (status, _) = json(s.http, "GET", "/api/v1/objects", Some("guess"), None).await;
    assert_eq!(status, 401);
    // A 401 names the scheme to use (RFC 6750 §3).
    for token in [None, Some("guess")] {
        let (status, headers) = get_headers(s.http, "/api/v1/objects", token).await;
        assert_eq!(status, 401);
        assert_eq!(
            headers.get("www-authenticate").and_then(|v| v.to_str().ok()),
            Some("Bearer realm=\"switchpush\""),
            "{token:?}"
        );
    }
    let (status, e) = json(s.http, "GET", "/api/v1/objects", Some(WORKER_TOKEN), None).await;
    assert_eq!(status, 403);
    assert_eq!(error_of(&e).0, "PERMISSION_DENIED");
    let (status, _) = json(s.http, "GET", "/healthz", None, None).await;
    assert_eq!(status, 200);
    s.stop().await;
}

/// Issue 11: a REST submission's training configuration is checked whole
/// (the field named in the body), and no error echoes a huge value whole.
#[tokio::test]
async fn rest_refuses_bad_train_configs_and_caps_echoed_values() {
    let s = TestServer::start(true).await;
    let submit = |config: &str| json!({"train": {"object": "T", "epochs": 1, "config_json": config}});
    for (config, field) in [
        (
            r#"{"eval_episodes": 1000000000, "episodes_per_epoch": 1}"#,
            "train.config_json.eval_episodes",
        ),
        (r#"{"colour": "red"}"#, "train.config_json.colour"),
        (r#"{"goal": [0, 0.3, 0]}"#, "train.config_json.goal"),
        (r#"{"start_margin": 0.3}"#, "train.config_json.start_margin"),
        (
            r#"{"optimizer": {"kind": "adam", "lr": 0.1}}"#,
            "train.config_json.optimizer.lr",
        ),
    ] {
        let (status, e) = json(s.http, "POST", "/api/v1/tasks", T, Some(submit(config))).await;
        assert_eq!(status, 400, "{config}: {e}");
        let (code, f, message) = error_of(&e);
        assert_eq!((code, f), ("INVALID_ARGUMENT", field), "{config}: {e}");
        assert!(message.starts_with(&format!("{field}: ")), "{config}: {message}");
    }
    let (status, e) = json(
        s.http,
        "POST",
        "/api/v1/tasks",
        T,
        Some(json!({"evaluate": {"object": "T", "episodes": 1000000}})),
    )
    .await;
    assert_eq!(status, 400);
    assert_eq!(error_of(&e).1, "evaluate.episodes");
    let (_, list) = json(s.http, "GET", "/api/v1/tasks", T, None).await;
    assert_eq!(list["tasks"].as_array().map(Vec::len), Some(0), "{list}");

    // Oversized values come back cut, with their size.
    // (60 000: the http crate refuses URIs over 64 KiB.)
    let long = "a".repeat(60_000);
    let (status, e) = json(s.http, "GET", &format!("/api/v1/objects/{long}"), T, None).await;
    assert_eq!(status, 404, "{e}");
    let message = error_of(&e).2;
    assert!(message.len() <= 1024, "{} bytes", message.len());
    assert!(message.contains("(60000 bytes)"), "{message}");
    let big = "m".repeat(1 << 20);
    for body in [
        json!({"evaluate": {"object": "T", "model": big}}),
        json!({"train": {"object": big}}),
        json!({"train": {"object": "T", "method": big}}),
        json!({"name": big, "polygon": [{"x": 0, "y": 0}, {"x": 0.1, "y": 0}, {"x": 0, "y": 0.1}]}),
    ] {
        let path = if body.get("name").is_some() {
            "/api/v1/objects"
        } else {
            "/api/v1/tasks"
        };
        let (status, e) = json(s.http, "POST", path, T, Some(body)).await;
        assert_eq!(status / 100, 4, "{status}");
        let (code, field, message) = error_of(&e);
        assert_eq!(code, "INVALID_ARGUMENT", "{}", &message[..message.len().min(300)]);
        assert!(!field.is_empty());
        assert!(message.len() <= 1024, "{path}: {} bytes", message.len());
    }
    s.stop().await;
}

#[tokio::test]
async fn openapi_document_lists_the_paths() {
    let s = TestServer::start(true).await;
    let (status, doc) = json(s.http, "GET", "/api/v1/openapi.json", None, None).await;
    assert_eq!(status, 200);
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let paths = doc["paths"].as_object().unwrap();
    for p in [
        "/api/v1/objects",
        "/api/v1/objects/{name}",
        "/api/v1/tasks",
        "/api/v1/tasks/{id}",
        "/api/v1/tasks/{id}/cancel",
        "/api/v1/tasks/{id}/events",
        "/api/v1/tasks/{id}/episodes",
        "/api/v1/episodes/{id}",
        "/api/v1/workers",
        "/api/v1/models",
        "/api/v1/models/{id}",
        "/api/v1/models/{id}/weights",
        "/api/v1/models/{id}/alias",
        "/api/v1/plan",
        "/healthz",
    ] {
        assert!(paths.contains_key(p), "{p} missing");
    }
    assert!(paths["/api/v1/tasks"].get("post").is_some());
    assert!(paths["/api/v1/tasks"].get("get").is_some());
    let schemas = doc["components"]["schemas"].as_object().unwrap();
    assert!(schemas.contains_key("Task"));
    assert!(schemas.contains_key("ErrorBody"));
    for schema in ["Episode", "EpisodePage", "TrajectoryPoint", "WorkerList"] {
        assert!(schemas.contains_key(schema), "{schema} missing");
    }
    s.stop().await;
}

/// Issue 11, finding 7: a body must be a JSON object whose every field is
/// known; errors name the field by its path, and empty query parameters
/// are refused naming them.
#[tokio::test]
async fn rest_bodies_are_strict_and_errors_name_the_field() {
    let s = TestServer::start(true).await;
    let triangle = json!([{"x": 0, "y": 0}, {"x": 0.1, "y": 0}, {"x": 0, "y": 0.1}]);
    for (path, body, field) in [
        (
            "/api/v1/objects",
            json!({"name": "tri", "polygon": triangle, "pusher_raduis": 0.01}),
            "pusher_raduis",
        ),
        (
            "/api/v1/objects",
            json!({"name": "tri", "polygon": triangle, "colour": "red"}),
            "colour",
        ),
        (
            "/api/v1/objects",
            json!({"name": "tri", "polygon": [{"x": 0, "y": 0, "z": 1}]}),
            "polygon[0].z",
        ),
        (
            "/api/v1/tasks",
            json!({"train": {"object": "T", "colour": "red"}}),
            "train.colour",
        ),
        (
            "/api/v1/tasks",
            json!({"evaluate": {"object": "T", "episodes": -1}}),
            "evaluate.episodes",
        ),
        ("/api/v1/tasks", json!({"trian": {"object": "T"}}), "trian"),
        ("/api/v1/plan", json!({"object": 5}), "object"),
        (
            "/api/v1/plan",
            json!({"object": "T", "pose": {"x": 0, "y": 0, "theta": 0, "phi": 1}}),
            "pose.phi",
        ),
        (
            "/api/v1/models/m/alias",
            json!({"alias": "production", "force": true}),
            "force",
        ),
    ] {
        let (status, e) = json(s.http, "POST", path, T, Some(body.clone())).await;
        assert_eq!(status, 400, "{body}: {e}");
        let (code, f, message) = error_of(&e);
        assert_eq!((code, f), ("INVALID_ARGUMENT", field), "{body}: {e}");
        assert!(message.starts_with(&format!("{field}: ")), "{message}");
    }
    let (_, e) = json(
        s.http,
        "POST",
        "/api/v1/objects",
        T,
        Some(json!({"name": "tri", "polygon": triangle, "pusher_raduis": 0.01})),
    )
    .await;
    assert!(error_of(&e).2.contains("unknown field `pusher_raduis`"), "{e}");
    // Not an object: said so, not an error about some field.
    for (body, got) in [
        (&b"[]"[..], "an array"),
        (b"\"tri\"", "a string"),
        (b"7", "a number"),
        (b"null", "null"),
        (b"", "an empty body"),
    ] {
        let (status, _, e) = http_raw(
            s.http,
            "POST",
            "/api/v1/objects",
            T,
            &[("content-type", "application/json")],
            body,
        )
        .await;
        let e: Value = serde_json::from_slice(&e).unwrap();
        assert_eq!(status, 400, "{e}");
        let (_, field, message) = error_of(&e);
        assert_eq!(field, "body", "{e}");
        assert!(
            message.contains("expected a JSON object") && message.contains(got),
            "{message}"
        );
    }
    let (status, _, e) = http_raw(
        s.http,
        "POST",
        "/api/v1/plan",
        T,
        &[("content-type", "application/json")],
        br#"{"object": "T"} {"object": "L"}"#,
    )
    .await;
    let e: Value = serde_json::from_slice(&e).unwrap();
    assert_eq!((status, error_of(&e).1), (400, "body"), "{e}");
    let (status, _, e) = http_raw(
        s.http,
        "POST",
        "/api/v1/plan",
        T,
        &[("content-type", "text/plain")],
        b"{}",
    )
    .await;
    let e: Value = serde_json::from_slice(&e).unwrap();
    assert_eq!((status, error_of(&e).1), (400, "body"), "{e}");
    // Empty query parameters are refused, naming them.
    let (_, task) = json(
        s.http,
        "POST",
        "/api/v1/tasks",
        T,
        Some(json!({"evaluate": {"object": "T"}})),
    )
    .await;
    let id = task["id"].as_str().unwrap();
    for (path, field) in [
        ("/api/v1/tasks?page_size=".to_string(), "page_size"),
        ("/api/v1/objects/T?version=".to_string(), "version"),
        (format!("/api/v1/tasks/{id}/episodes?page_size="), "page_size"),
        (format!("/api/v1/tasks/{id}/events?since="), "since"),
        (format!("/api/v1/tasks/{id}/events?since=1&after_seq=1"), "since"),
    ] {
        let (status, e) = json(s.http, "GET", &path, T, None).await;
        assert_eq!((status, error_of(&e).1), (400, field), "{path}: {e}");
    }
    // A parameter the operation does not declare in the OpenAPI document,
    // or one given twice, is refused naming it (never silently ignored).
    for (method, path, field, says) in [
        (
            "GET",
            "/api/v1/tasks?pagesize=1".to_string(),
            "pagesize",
            "takes state, kind, page_size, page_token",
        ),
        (
            "GET",
            "/api/v1/objects?colour=red".to_string(),
            "colour",
            "takes no query parameters",
        ),
        (
            "GET",
            format!("/api/v1/tasks/{id}?verbose=1"),
            "verbose",
            "takes no query parameters",
        ),
        (
            "POST",
            format!("/api/v1/tasks/{id}/cancel?force=1"),
            "force",
            "takes no query parameters",
        ),
        (
            "GET",
            "/api/v1/tasks?page_size=1&page_size=2".to_string(),
            "page_size",
            "given twice",
        ),
    ] {
        let (status, e) = json(s.http, method, &path, T, None).await;
        assert_eq!((status, error_of(&e).1), (400, field), "{path}: {e}");
        assert!(e["error"]["message"].as_str().unwrap().contains(says), "{path}: {e}");
    }
    // Probes and the document itself take any query (cache busters).
    let (status, _) = json(s.http, "GET", "/healthz?t=1", None, None).await;
    assert_eq!(status, 200);
    // Every parameter the document declares is taken.
    let (status, _) = json(
        s.http,
        "GET",
        "/api/v1/tasks?state=queued&kind=evaluate&page_size=5",
        T,
        None,
    )
    .await;
    assert_eq!(status, 200);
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

/// The OpenAPI document says what the server enforces: unsigned formats,
/// bounds, lengths, patterns, required fields; public operations; the
/// weights as binary; a server; both forms of the events.
#[tokio::test]
async fn openapi_declares_formats_bounds_public_operations_and_binary_weights() {
    let s = TestServer::start(true).await;
    let (status, doc) = json(s.http, "GET", "/api/v1/openapi.json", None, None).await;
    assert_eq!(status, 200);
    let schema = |name: &str| doc["components"]["schemas"][name].clone();
    let prop = |name: &str, field: &str| schema(name)["properties"][field].clone();
    assert_eq!(prop("EvaluateSpec", "episodes")["format"], "uint32");
    assert_eq!(prop("EvaluateSpec", "episodes")["maximum"], 10000);
    assert_eq!(prop("EvaluateSpec", "episodes")["minimum"], 0);
    assert_eq!(prop("EvaluateSpec", "seed")["format"], "uint64");
    assert_eq!(prop("TrainSpec", "epochs")["maximum"], 10000);
    assert_eq!(prop("TrainSpec", "config_json")["maxLength"], 65536);
    assert_eq!(prop("ModelVersion", "size_bytes")["format"], "uint64");
    assert_eq!(prop("RegisterObject", "name")["maxLength"], 64);
    assert_eq!(prop("RegisterObject", "name")["pattern"], "^[A-Za-z0-9._-]{1,64}$");
    assert_eq!(prop("RegisterObject", "polygon")["minItems"], 3);
    assert_eq!(prop("RegisterObject", "push_points")["maxItems"], 64);
    assert_eq!(prop("SubmitTask", "idempotency_key")["maxLength"], 128);
    assert_eq!(prop("Episode", "attempt")["format"], "uint32");
    for (name, required) in [
        ("RegisterObject", &["name", "polygon"][..]),
        ("TrainSpec", &["object"]),
        ("EvaluateSpec", &["object"]),
        ("LiveEpisodeSpec", &["cell_id", "object", "goal"]),
        ("PlanRequest", &["object", "pose", "goal"]),
        ("SetAlias", &["alias"]),
        ("Vec2", &["x", "y"]),
    ] {
        let s = schema(name);
        let have: Vec<&str> = s["required"]
            .as_array()
            .map(|a| a.iter().filter_map(|v| v.as_str()).collect())
            .unwrap_or_default();
        for r in required {
            assert!(have.contains(r), "{name}.{r} not required: {have:?}");
        }
    }
    // Public operations override the global bearer security.
    assert_eq!(doc["security"], json!([{"bearer": []}]));
    assert_eq!(doc["paths"]["/healthz"]["get"]["security"], json!([]));
    assert_eq!(doc["paths"]["/api/v1/openapi.json"]["get"]["security"], json!([]));
    assert!(doc["paths"]["/api/v1/objects"]["get"].get("security").is_none());
    // The weights are binary.
    let weights = &doc["paths"]["/api/v1/models/{id}/weights"]["get"]["responses"]["200"]["content"];
    let binary = &weights["application/octet-stream"]["schema"];
    let binary = match binary.get("$ref").and_then(|r| r.as_str()) {
        Some(r) => schema(r.rsplit('/').next().unwrap()),
        None => binary.clone(),
    };
    assert_eq!(
        (binary["type"].as_str(), binary["format"].as_str()),
        (Some("string"), Some("binary"))
    );
    assert_eq!(doc["servers"][0]["url"], "/");
    let events = &doc["paths"]["/api/v1/tasks/{id}/events"]["get"]["responses"]["200"]["content"];
    assert!(
        events.get("text/event-stream").is_some() && events.get("application/json").is_some(),
        "{events}"
    );
    s.stop().await;
}

async fn next_event(rx: &mut tokio::sync::mpsc::Receiver<SseMessage>) -> Option<SseMessage> {
    step("next event", rx.recv()).await
}

/// The REST form of WatchTask: `GET /api/v1/tasks/{id}/events` as
/// server-sent events replays the stored events, streams live ones and
/// ends with the task; `Last-Event-ID` and `since` replay from later.
#[tokio::test]
async fn task_events_stream_as_server_sent_events_to_the_end() {
    let s = TestServer::start(true).await;
    let mut worker = WorkerServiceClient::with_interceptor(s.channel().await, bearer(WORKER_TOKEN));
    let (_, task) = json(
        s.http,
        "POST",
        "/api/v1/tasks",
        T,
        Some(json!({"train": {"object": "T", "epochs": 2}})),
    )
    .await;
    let id = task["id"].as_str().unwrap().to_string();
    let path = format!("/api/v1/tasks/{id}/events");
    let (status, content_type, mut rx) = sse(s.http, &path, T, &[]).await;
    assert_eq!(status, 200);
    assert!(content_type.starts_with("text/event-stream"), "{content_type}");
    // The stored one first.
    let queued = next_event(&mut rx).await.expect("the queued event");
    assert_eq!((queued.id.as_str(), queued.event.as_str()), ("1", "state"));
    let data: Value = serde_json::from_str(&queued.data).unwrap();
    assert_eq!(
        (data["seq"].as_u64(), data["state"].as_str()),
        (Some(1), Some("TASK_STATE_QUEUED"))
    );
    // Then live ones, as a worker makes them.
    let lease = lease_one(&mut worker, "w", pb::TaskKind::Train).await;
    let leased = next_event(&mut rx).await.expect("the leased event");
    assert_eq!((leased.id.as_str(), leased.event.as_str()), ("2", "state"));
    let metrics = |epoch| pb::EpochMetrics {
        epoch,
        success_rate: 0.5,
        ..Default::default()
    };
    for epoch in 1..=2 {
        step(
            "checkpoint",
            worker.upload_checkpoint(pb::UploadCheckpointRequest {
                lease_id: lease.lease_id.clone(),
                epoch,
                data: vec![epoch as u8],
                metrics: Some(metrics(epoch)),
            }),
        )
        .await
        .unwrap();
        let e = next_event(&mut rx).await.expect("an epoch event");
        assert_eq!(e.event, "epoch");
        let data: Value = serde_json::from_str(&e.data).unwrap();
        assert_eq!(
            (data["epoch"]["epoch"].as_u64(), data["attempt"].as_u64()),
            (Some(epoch as u64), Some(1))
        );
    }
    step(
        "complete",
        worker.complete_task(pb::CompleteTaskRequest {
            lease_id: lease.lease_id,
            success: true,
            result_json: "{}".into(),
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let done = next_event(&mut rx).await.expect("the final state");
    assert_eq!((done.id.as_str(), done.event.as_str()), ("5", "state"));
    assert!(done.data.contains("TASK_STATE_SUCCEEDED"), "{}", done.data);
    // The stream ends with the task.
    assert_eq!(next_event(&mut rx).await, None);
    // A reconnect replays after the last event it saw; since does the same.
    for headers in [&[("last-event-id", "3")][..], &[]] {
        let path = if headers.is_empty() {
            format!("{path}?since=3")
        } else {
            path.clone()
        };
        let (_, _, mut rx) = sse(s.http, &path, T, headers).await;
        let mut ids = Vec::new();
        while let Some(m) = next_event(&mut rx).await {
            ids.push(m.id);
        }
        assert_eq!(ids, ["4", "5"], "{path} {headers:?}");
    }
    // Without the event-stream Accept it is the JSON list, as before.
    let (_, list) = json(s.http, "GET", &format!("{path}?since=3"), T, None).await;
    assert_eq!(list["events"].as_array().map(Vec::len), Some(2), "{list}");
    // Unknown tasks and bad ids are errors before any stream.
    let (status, _, _) = sse(s.http, "/api/v1/tasks/nope/events", T, &[]).await;
    assert_eq!(status, 404);
    let (status, _, _) = sse(s.http, &path, T, &[("last-event-id", "x")]).await;
    assert_eq!(status, 400);
    s.stop().await;
}

/// An open server (no tokens, loopback only) answers only a loopback
/// `Host`: a page that a DNS rebinding points at 127.0.0.1 sends its own
/// name and is refused, naming the header.
#[tokio::test]
async fn an_open_server_answers_only_loopback_hosts() {
    let s = TestServer::start(false).await;
    let (status, _, body) = http_raw(
        s.http,
        "GET",
        "/api/v1/tasks",
        None,
        &[("host", "evil.example:80")],
        b"",
    )
    .await;
    assert_eq!(status, 403, "{}", String::from_utf8_lossy(&body));
    let e: Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(error_of(&e).1, "host");
    let port = s.http.port().to_string();
    for host in [format!("localhost:{port}"), format!("127.0.0.1:{port}")] {
        let (status, _, _) = http_raw(s.http, "GET", "/api/v1/tasks", None, &[("host", &host)], b"").await;
        assert_eq!(status, 200, "{host}");
    }
    s.stop().await;
}
