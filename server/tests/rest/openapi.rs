//! The OpenAPI document: its paths and schemas, and that it declares what
//! the server enforces (formats, bounds, required fields, public
//! operations, binary weights, both forms of the events).

use crate::common::*;
use serde_json::json;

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
