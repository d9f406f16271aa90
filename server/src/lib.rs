//! # switchpush-server
//!
//! The switchpush service: the `switchpush.v1` gRPC API (tonic) with
//! standard health and reflection services, a REST mirror of it as JSON
//! (axum, with an OpenAPI document), bearer-token authentication with client
//! and worker roles, and the store (sqlx; SQLite or PostgreSQL) behind the
//! task queue.
//!
//! - [`server`]: [`ServerConfig`] and [`serve`], the entry point.
//! - [`store`]: the store on SQLite or PostgreSQL, its leases and the reaper.
//! - [`api`]: the service layer both APIs call; [`episodes`]: uploaded and
//!   stored episodes.
//! - [`grpc`], [`rest`]: the two front ends.
//! - [`auth`]: tokens and roles.
//! - [`dashboard`]: the web pages at `/`; [`cells`]: the lab cells the
//!   workers report, for them.
//! - [`plan`]: the Plan call over `switchpush_core`.
//! - [`tolerance`]: the goal tolerances a task may ask for (shared with the CLI).
//! - [`train_config`]: a training task's typed configuration onto core's.
//! - [`types`], [`convert`]: the shared data types and their proto mapping.
//! - [`error`]: request errors (gRPC status / JSON) and start-up errors.
//!
//! ```no_run
//! # use switchpush_server::store::Database;
//! # async fn run() -> Result<(), switchpush_server::ServerError> {
//! let grpc = tokio::net::TcpListener::bind("127.0.0.1:50051").await?;
//! let http = tokio::net::TcpListener::bind("127.0.0.1:8080").await?;
//! // An SQLite file; or a PostgreSQL database other servers may share:
//! // ServerConfig::new("postgres://sp@127.0.0.1/switchpush".parse::<Database>()?)
//! let config = switchpush_server::ServerConfig::new(std::path::Path::new("switchpush.db"));
//! switchpush_server::serve(config, grpc, http, std::future::pending()).await
//! # }
//! ```

pub mod api;
pub mod auth;
pub mod cells;
pub mod convert;
pub mod dashboard;
pub mod episodes;
pub mod error;
pub mod grpc;
pub mod plan;
pub mod rest;
pub mod server;
pub mod store;
pub mod tolerance;
pub mod train_config;
pub mod types;

pub use error::{ApiError, ServerError};
pub use server::{ServerConfig, serve};
pub use store::{Store, StoreError, StoreOptions};
