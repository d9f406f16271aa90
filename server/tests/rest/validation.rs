//! REST input checks: training configurations checked whole, echoed values
//! capped, bodies strict (a JSON object of known fields), and query
//! parameters empty, undeclared or repeated refused naming them.

use crate::common::*;
use crate::{T, error_of};
use serde_json::{Value, json};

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
