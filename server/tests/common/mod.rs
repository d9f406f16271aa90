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

/// Leases a task of `kind` for `worker_id` (30 s) through the worker API.
pub async fn lease_one(
    worker: &mut switchpush_proto::v1::worker_service_client::WorkerServiceClient<
        tonic::service::interceptor::InterceptedService<Channel, Bearer>,
    >,
    worker_id: &str,
    kind: switchpush_proto::v1::TaskKind,
) -> switchpush_proto::v1::LeaseTaskResponse {
    step(
        "lease",
        worker.lease_task(switchpush_proto::v1::LeaseTaskRequest {
            worker_id: worker_id.into(),
            kinds: vec![kind as i32],
            lease_seconds: 30,
        }),
    )
    .await
    .expect("lease")
    .into_inner()
}

/// A model file for `object` as `switchpush train` would write it (an
/// untrained network: enough for storage and planning).
pub fn model_file(object: &str, seed: u64) -> Vec<u8> {
    let object = Object::builtin(object).expect("builtin");
    let trainer = Trainer::new(object, ExecConfig::default(), TrainConfig::default(), seed).expect("trainer");
    let file = trainer.model_file(None).expect("model file");
    serde_json::to_vec_pretty(&file).expect("json")
}

type Body = http_body_util::Full<bytes_alias::Bytes>;

/// An HTTP/1 client.
fn client() -> hyper_util::client::legacy::Client<hyper_util::client::legacy::connect::HttpConnector, Body> {
    hyper_util::client::legacy::Client::builder(hyper_util::rt::TokioExecutor::new()).build_http()
}

/// A request to the server at `addr` with a bearer token (if any), extra
/// headers and a body.
fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    headers: &[(&str, &str)],
    body: Vec<u8>,
) -> Result<axum::http::Request<Body>, String> {
    let mut b = axum::http::Request::builder()
        .method(method)
        .uri(format!("http://{addr}{path}"));
    if let Some(t) = token {
        b = b.header("authorization", format!("Bearer {t}"));
    }
    for (k, v) in headers {
        b = b.header(*k, *v);
    }
    b.body(Body::new(bytes_alias::Bytes::from(body)))
        .map_err(|e| e.to_string())
}

/// A tiny HTTP/1 client: (status, body).
pub async fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<serde_json::Value>,
) -> Result<(u16, Vec<u8>), String> {
    use http_body_util::BodyExt;
    let (headers, data): (&[(&str, &str)], _) = match body {
        Some(v) => (&[("content-type", "application/json")], serde_json::to_vec(&v).unwrap()),
        None => (&[], Vec::new()),
    };
    let req = request(addr, method, path, token, headers, data)?;
    let resp = client().request(req).await.map_err(|e| e.to_string())?;
    let status = resp.status().as_u16();
    let bytes = resp.into_body().collect().await.map_err(|e| e.to_string())?.to_bytes();
    Ok((status, bytes.to_vec()))
}

/// A request with a raw body and extra headers: (status, response
/// headers, body); panics on transport errors.
pub async fn http_raw(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
    headers: &[(&str, &str)],
    body: &[u8],
) -> (u16, axum::http::HeaderMap, Vec<u8>) {
    use http_body_util::BodyExt;
    let req = request(addr, method, path, token, headers, body.to_vec()).expect("a request");
    step(path, async {
        let resp = client().request(req).await.expect("http");
        let status = resp.status().as_u16();
        let headers = resp.headers().clone();
        let bytes = resp.into_body().collect().await.expect("body").to_bytes();
        (status, headers, bytes.to_vec())
    })
    .await
}

/// One server-sent event: its `id`, `event` and `data` lines.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SseMessage {
    pub id: String,
    pub event: String,
    pub data: String,
}

/// Opens a server-sent event stream with `GET path` (`Accept:
/// text/event-stream`, plus `headers`): its status and content type, and
/// the messages as they arrive (keep-alive comments skipped); the channel
/// closes when the stream ends.
pub async fn sse(
    addr: SocketAddr,
    path: &str,
    token: Option<&str>,
    headers: &[(&str, &str)],
) -> (u16, String, tokio::sync::mpsc::Receiver<SseMessage>) {
    use http_body_util::BodyExt;
    let mut all = vec![("accept", "text/event-stream")];
    all.extend_from_slice(headers);
    let req = request(addr, "GET", path, token, &all, Vec::new()).expect("a request");
    let resp = step(path, client().request(req)).await.expect("http");
    let status = resp.status().as_u16();
    let content_type = resp
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string();
    let (tx, rx) = tokio::sync::mpsc::channel(256);
    let mut body = resp.into_body();
    tokio::spawn(async move {
        let mut buf = String::new();
        while let Some(frame) = body.frame().await {
            let Ok(frame) = frame else { return };
            let Some(data) = frame.data_ref() else { continue };
            buf.push_str(&String::from_utf8_lossy(data));
            while let Some(end) = buf.find("\n\n") {
                let block: String = buf.drain(..end + 2).collect();
                let mut m = SseMessage::default();
                for line in block.lines() {
                    if let Some(v) = line.strip_prefix("id:") {
                        m.id = v.trim().to_string();
                    } else if let Some(v) = line.strip_prefix("event:") {
                        m.event = v.trim().to_string();
                    } else if let Some(v) = line.strip_prefix("data:") {
                        m.data.push_str(v.trim_start());
                    }
                }
                if m == SseMessage::default() {
                    continue;
                }
                if tx.send(m).await.is_err() {
                    return;
                }
            }
        }
    });
    (status, content_type, rx)
}

/// A GET's status and response headers; panics on transport errors.
pub async fn get_headers(addr: SocketAddr, path: &str, token: Option<&str>) -> (u16, axum::http::HeaderMap) {
    let req = request(addr, "GET", path, token, &[], Vec::new()).expect("a request");
    let resp = step(path, async { client().request(req).await.map_err(|e| e.to_string()) })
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
