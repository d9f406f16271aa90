//! REST errors: the error JSON names the code and the field; auth (401
//! with the scheme to use, 403 for the wrong token); an open server answers
//! only loopback `Host`s.

use crate::common::*;
use crate::{T, error_of};
use serde_json::{Value, json};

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
