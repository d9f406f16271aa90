//! The entry point: [`ServerConfig`] and [`serve`], which runs the gRPC
//! server, the REST server and the lease reaper until `shutdown` resolves,
//! then stops all three gracefully. Listeners and the shutdown signal are
//! arguments, so tests bind `127.0.0.1:0` and stop the server cleanly.

use crate::api::Api;
use crate::auth::{Auth, Role, RoleGuard};
use crate::error::ServerError;
use crate::grpc::Grpc;
use crate::store::Database;
use crate::store::{Store, StoreOptions, now_ms};
use std::future::Future;
use std::path::PathBuf;
use std::time::Duration;
use switchpush_proto::v1::model_service_server::ModelServiceServer;
use switchpush_proto::v1::object_service_server::ObjectServiceServer;
use switchpush_proto::v1::plan_service_server::PlanServiceServer;
use switchpush_proto::v1::task_service_server::TaskServiceServer;
use switchpush_proto::v1::worker_service_server::WorkerServiceServer;
use tokio::net::TcpListener;
use tokio::sync::watch;

/// Largest gRPC message accepted (model files and checkpoints).
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

/// The server's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerConfig {
    /// The database: an SQLite file (created when missing) or a PostgreSQL
    /// database that other servers may share.
    pub db: Database,
    /// An object-store directory for model weights and checkpoints above
    /// 1 MiB (shared by every server on the database); `None`: all in the
    /// database.
    pub blob_dir: Option<PathBuf>,
    /// Bearer tokens of the public API (gRPC and REST).
    pub client_tokens: Vec<String>,
    /// Bearer tokens of `WorkerService`.
    pub worker_tokens: Vec<String>,
    /// Tokens an operator types to HALT a cell from the dashboard (none:
    /// any client may).
    pub operator_tokens: Vec<String>,
    /// Lease length when a worker asks for 0 seconds (1..=600).
    pub default_lease_seconds: u32,
    /// A task whose lease lapses this many times fails.
    pub max_attempts: u32,
    /// How often lapsed leases are returned to the queue.
    pub reaper_interval: Duration,
}

impl ServerConfig {
    /// Defaults for a database (a file path, or a [`Database`]): open on
    /// loopback, 30 s leases, 3 attempts, reaper every second.
    pub fn new(db: impl Into<Database>) -> ServerConfig {
        ServerConfig {
            db: db.into(),
            blob_dir: None,
            client_tokens: Vec::new(),
            worker_tokens: Vec::new(),
            operator_tokens: Vec::new(),
            default_lease_seconds: 30,
            max_attempts: 3,
            reaper_interval: Duration::from_secs(1),
        }
    }
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig::new(PathBuf::from("switchpush.db"))
    }
}

/// Runs the server on the given listeners until `shutdown` resolves.
pub async fn serve(
    config: ServerConfig,
    grpc: TcpListener,
    http: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServerError> {
    if !(1..=crate::api::MAX_LEASE_SECONDS).contains(&config.default_lease_seconds) {
        return Err(ServerError::Config {
            field: "default_lease_seconds",
            message: format!("must be 1 to 600, got {}", config.default_lease_seconds),
        });
    }
    if config.reaper_interval.is_zero() {
        return Err(ServerError::Config {
            field: "reaper_interval",
            message: "must be positive".into(),
        });
    }
    let auth = Auth::new(config.client_tokens.clone(), config.worker_tokens.clone())?
        .with_operators(config.operator_tokens.clone())?;
    let grpc_addr = grpc.local_addr()?;
    let http_addr = http.local_addr()?;
    auth.check_startup(&[grpc_addr, http_addr])?;

    let store = Store::open(
        &config.db,
        StoreOptions {
            max_attempts: config.max_attempts,
            blob_dir: config.blob_dir.clone(),
            ..StoreOptions::default()
        },
    )
    .await?;
    let api = Api::new(store.clone(), config.default_lease_seconds);

    let (stop_tx, stop_rx) = watch::channel(false);
    let stopped = |mut rx: watch::Receiver<bool>| async move { crate::api::stopped(&mut rx).await };
    tokio::spawn(async move {
        shutdown.await;
        let _ = stop_tx.send(true);
    });

    // The reaper.
    let reaper = {
        let store = store.clone();
        let mut rx = stop_rx.clone();
        let every = config.reaper_interval;
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(every);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tokio::select! {
                    _ = tick.tick() => {
                        match store.requeue_expired(now_ms()).await {
                            Ok(ids) if !ids.is_empty() => tracing::info!(tasks = ?ids, "lapsed leases returned"),
                            Ok(_) => {}
                            Err(e) => tracing::warn!(error = %e, "lease reaper"),
                        }
                    }
                    _ = crate::api::stopped(&mut rx) => break,
                }
            }
        })
    };

    // gRPC.
    let svc = Grpc {
        api: api.clone(),
        shutdown: stop_rx.clone(),
    };
    let client = RoleGuard {
        auth: auth.clone(),
        role: Role::Client,
    };
    let worker = RoleGuard {
        auth: auth.clone(),
        role: Role::Worker,
    };
    let (health, health_svc) = tonic_health::server::health_reporter();
    health.set_serving::<ObjectServiceServer<Grpc>>().await;
    health.set_serving::<TaskServiceServer<Grpc>>().await;
    health.set_serving::<ModelServiceServer<Grpc>>().await;
    health.set_serving::<PlanServiceServer<Grpc>>().await;
    health.set_serving::<WorkerServiceServer<Grpc>>().await;
    // Reflection in both protocol versions: grpc.reflection.v1 and the
    // v1alpha that grpcio-reflection (Python) and older tools still speak.
    // Each lists both reflection services.
    let reflection_builder = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(switchpush_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_reflection::pb::v1::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_reflection::pb::v1alpha::FILE_DESCRIPTOR_SET)
    };
    let reflection = reflection_builder()
        .build_v1()
        .map_err(|e| ServerError::Reflection(e.to_string()))?;
    let reflection_v1alpha = reflection_builder()
        .build_v1alpha()
        .map_err(|e| ServerError::Reflection(e.to_string()))?;
    let grpc_server = tonic::transport::Server::builder()
        .add_service(health_svc)
        .add_service(reflection)
        .add_service(reflection_v1alpha)
        .add_service(tonic::service::interceptor::InterceptedService::new(
            ObjectServiceServer::new(svc.clone()).max_decoding_message_size(MAX_MESSAGE_BYTES),
            client.clone(),
        ))
        .add_service(tonic::service::interceptor::InterceptedService::new(
            TaskServiceServer::new(svc.clone()),
            client.clone(),
        ))
        .add_service(tonic::service::interceptor::InterceptedService::new(
            ModelServiceServer::new(svc.clone()).max_encoding_message_size(MAX_MESSAGE_BYTES),
            client.clone(),
        ))
        .add_service(tonic::service::interceptor::InterceptedService::new(
            PlanServiceServer::new(svc.clone()),
            client,
        ))
        .add_service(tonic::service::interceptor::InterceptedService::new(
            WorkerServiceServer::new(svc)
                .max_decoding_message_size(MAX_MESSAGE_BYTES)
                .max_encoding_message_size(MAX_MESSAGE_BYTES),
            worker,
        ))
        // TCP_NODELAY: without it small responses wait for delayed ACKs
        // (about 40 ms per call under concurrent load).
        .serve_with_incoming_shutdown(
            tonic::transport::server::TcpIncoming::from(grpc).with_nodelay(Some(true)),
            stopped(stop_rx.clone()),
        );

    // REST and the dashboard.
    let dashboard = crate::dashboard::router(api.clone(), auth.clone(), stop_rx.clone());
    let router = crate::rest::router(api, auth, stop_rx.clone()).merge(dashboard);
    let http_server = axum::serve(http, router).with_graceful_shutdown(stopped(stop_rx.clone()));

    tracing::info!(grpc = %grpc_addr, http = %http_addr, db = %config.db, "switchpush server listening");
    let (g, h) = tokio::join!(grpc_server, async { http_server.await });
    let _ = reaper.await;
    store.close().await;
    tracing::info!("switchpush server stopped");
    g?;
    h?;
    Ok(())
}
