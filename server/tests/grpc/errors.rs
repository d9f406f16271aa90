//! Errors quote at most a short prefix of a request value, so a huge one
//! cannot push the status over a client's header limit.

use crate::common::*;
use crate::{clients, evaluate, square};
use switchpush_proto::v1 as pb;
use tonic::Code;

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
