//! Auth: missing, wrong and role-mismatched tokens refused; a server
//! without tokens open on loopback and refused on other addresses.

use crate::common::*;
use switchpush_proto::v1 as pb;
use switchpush_proto::v1::object_service_client::ObjectServiceClient;
use switchpush_proto::v1::worker_service_client::WorkerServiceClient;
use tonic::Code;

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
