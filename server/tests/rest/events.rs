//! Task events over REST as server-sent events: stored ones replayed, live
//! ones streamed, the stream ending with the task, reconnects replaying
//! from later.

use crate::T;
use crate::common::*;
use serde_json::{Value, json};
use switchpush_proto::v1 as pb;
use switchpush_proto::v1::worker_service_client::WorkerServiceClient;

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
