//! Health (serving) and reflection (v1 and v1alpha) listing the services.

use crate::common::*;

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
