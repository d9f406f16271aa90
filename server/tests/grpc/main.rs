//! The gRPC API through the generated tonic clients, one module per
//! service:
//!
//! - `objects`: ObjectService (register, get, list);
//! - `tasks`: TaskService (submit, get, list, cancel; training configs
//!   checked at submit);
//! - `workers`: WorkerService with a fake worker (lease, progress,
//!   checkpoints, models, episodes, completion) and WatchTask, the trained
//!   model through ModelService and Plan; cancel on heartbeat; the reaper;
//! - `plan`: PlanService with the greedy selector;
//! - `auth`: tokens and roles, and the open loopback server;
//! - `health`: health and reflection;
//! - `errors`: errors never echoing oversized values.
//!
//! This file holds what they share: the clients and the request builders.

#[path = "../common/mod.rs"]
mod common;

use common::*;
use switchpush_proto::v1 as pb;
use switchpush_proto::v1::model_service_client::ModelServiceClient;
use switchpush_proto::v1::object_service_client::ObjectServiceClient;
use switchpush_proto::v1::plan_service_client::PlanServiceClient;
use switchpush_proto::v1::task_service_client::TaskServiceClient;
use switchpush_proto::v1::worker_service_client::WorkerServiceClient;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

mod auth;
mod errors;
mod health;
mod objects;
mod plan;
mod tasks;
mod workers;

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
