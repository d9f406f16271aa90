//! Shared helpers of the server tests: a server on ephemeral loopback ports
//! with a temporary database, clients, a step timeout and a model file.

#![allow(dead_code)]

use std::future::Future;
use std::net::SocketAddr;
use std::time::Duration;
use switchpush_core::Object;
use switchpush_core::executor::ExecConfig;
use switchpush_core::learn::{TrainConfig, Trainer};
use switchpush_server::{ServerConfig, serve};
use tokio::sync::oneshot;
use tonic::transport::Channel;

pub const CLIENT_TOKEN: &str = "client-secret";
pub const WORKER_TOKEN: &str = "worker-secret";

/// Runs `f` with a time limit, so a hang fails fast.
pub async fn step<T>(what: &str, f: impl Future<Output = T>) -> T {
    match tokio::time::timeout(Duration::from_secs(30), f).await {
        Ok(v) => v,
        Err(_) => panic!("{what}: timed out"),
    }
}

pub struct TestServer {
    pub grpc: SocketAddr,
    pub http: SocketAddr,
    pub dir: tempfile::TempDir,
    stop: Option<oneshot::Sender<()>>,
    handle: Option<tokio::task::JoinHandle<Result<(), switchpush_server::ServerError>>>,
}

impl TestServer {
    /// Starts a server; `tokens` false runs it open (loopback).
    pub async fn start(tokens: bool) -> TestServer {
        Self::start_with(tokens, |_| {}).await
    }

    pub async fn start_with(tokens: bool, tweak: impl FnOnce(&mut ServerConfig)) -> TestServer {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut config = ServerConfig::new(dir.path().join("test.db"));
        if tokens {
            config.client_tokens = vec![CLIENT_TOKEN.into()];
            config.worker_tokens = vec![WORKER_TOKEN.into()];
        }
        tweak(&mut config);
        let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("bind grpc");
        let http = tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("bind http");
        let (ga, ha) = (grpc.local_addr().unwrap(), http.local_addr().unwrap());
        let (tx, rx) = oneshot::channel::<()>();
        let handle = tokio::spawn(serve(config, grpc, http, async move {
            let _ = rx.await;
        }));
        let s = TestServer {
            grpc: ga,
            http: ha,
            dir,
            stop: Some(tx),
            handle: Some(handle),
        };
        // Wait until the REST side answers.
        step("server start", async {
            loop {
                if http_get(s.http, "/healthz", None)
                    .await
                    .map(|r| r.0 == 200)
                    .unwrap_or(false)
                {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
        .await;
        s
    }

    pub async fn channel(&self) -> Channel {
        step("connect", async {
            Channel::from_shared(format!("http://{}", self.grpc))
                .unwrap()
                .connect()
                .await
                .expect("connect")
        })
        .await
    }

    /// Stops the server and checks that it shut down cleanly.
    pub async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(h) = self.handle.take() {
            step("shutdown", h).await.expect("join").expect("serve");
        }
    }
}

/// An interceptor adding a bearer token.
#[derive(Clone)]
pub struct Bearer(pub Option<String>);

impl tonic::service::Interceptor for Bearer {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(t) = &self.0 {
            req.metadata_mut()
                .insert("authorization", format!("Bearer {t}").parse().unwrap());
        }
        Ok(req)
    }
}

pub fn bearer(t: &str) -> Bearer {
    Bearer(Some(t.to_string()))
}

/// A model file for `object` as `switchpush train` would write it (an
/// untrained network: enough for storage and planning).
pub fn model_file(object: &str, seed: u64) -> Vec<u8> {
    let object = Object::builtin(object).expect("builtin");
    let trainer = Trainer::new(object, ExecConfig::default(), TrainConfig::default(), seed).expect("trainer");
    let file = trainer.model_file(None).expect("model file");
    serde_json::to_vec_pretty(&file).expect("json")
}

/// A tiny HTTP/1 client: (status, body).
pub async fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<serde_json::Value>,
) -> Result<(u16, Vec<u8>), String> {
    use http_body_util::{BodyExt, Full};
    use hyper_util::client::legacy::Client;
    use hyper_util::rt::TokioExecutor;
    let client: Client<_, Full<bytes_alias::Bytes>> = Client::builder(TokioExecutor::new()).build_http();
    let mut b = axum::http::Request::builder()
        .method(method)
        .uri(format!("http://{addr}{path}"));
    if let Some(t) = token {
        b = b.header("authorization", format!("Bearer {t}"));
    }
    let data = match body {
        Some(v) => {
            b = b.header("content-type", "application/json");
            serde_json::to_vec(&v).unwrap()
        }
        None => Vec::new(),
    };
    let req = b
        .body(Full::new(bytes_alias::Bytes::from(data)))
        .map_err(|e| e.to_string())?;
    let resp = client.request(req).await.map_err(|e| e.to_string())?;
    let status = resp.status().as_u16();
    let bytes = resp.into_body().collect().await.map_err(|e| e.to_string())?.to_bytes();
    Ok((status, bytes.to_vec()))
}

/// A GET's status and response headers; panics on transport errors.
pub async fn get_headers(addr: SocketAddr, path: &str, token: Option<&str>) -> (u16, axum::http::HeaderMap) {
    use http_body_util::Full;
    use hyper_util::client::legacy::Client;
    use hyper_util::rt::TokioExecutor;
    let client: Client<_, Full<bytes_alias::Bytes>> = Client::builder(TokioExecutor::new()).build_http();
    let mut b = axum::http::Request::builder()
        .method("GET")
        .uri(format!("http://{addr}{path}"));
    if let Some(t) = token {
        b = b.header("authorization", format!("Bearer {t}"));
    }
    let req = b.body(Full::new(bytes_alias::Bytes::new())).expect("a request");
    let resp = step(path, async { client.request(req).await.map_err(|e| e.to_string()) })
        .await
        .expect("http");
    (resp.status().as_u16(), resp.headers().clone())
}

pub async fn http_get(addr: SocketAddr, path: &str, token: Option<&str>) -> Result<(u16, Vec<u8>), String> {
    http(addr, "GET", path, token, None).await
}

/// GET or POST returning JSON; panics on transport errors.
pub async fn json(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<serde_json::Value>,
) -> (u16, serde_json::Value) {
    let (s, b) = step(path, http(addr, method, path, token, body)).await.expect("http");
    let v =
        serde_json::from_slice(&b).unwrap_or_else(|_| serde_json::Value::String(String::from_utf8_lossy(&b).into()));
    (s, v)
}

pub mod bytes_alias {
    pub use axum::body::Bytes;
}
