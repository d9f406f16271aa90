//! End to end: the server on ephemeral loopback ports with a temporary
//! database and a real in-process worker, driven through the SDK and REST.
//! Every test runs twice: on an SQLite file (`MODULE::sqlite::…`) and on a
//! fresh PostgreSQL database (`MODULE::postgres::…`).
//!
//! - `training`: train, watch, download, evaluate and plan with a model
//!   version, REST agreeing; training to targets stopping at its cap; the
//!   DDPG-HER baseline.
//! - `interrupted`: a worker killed mid-training or mid-evaluation, a task
//!   cancelled on a running worker.
//! - `worker_token`: a stand-alone worker holding only the worker token;
//!   episodes keep their trajectories.

use serde_json::Value;
use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use switchpush_sdk::Client;
use switchpush_sdk::proto::{self as pb, task_event::Event};
use switchpush_server::store::Database;
use switchpush_server::{ServerConfig, serve};
use switchpush_worker::WorkerConfig;
use tokio::sync::oneshot;
use tokio_stream::StreamExt;

const CLIENT: &str = "e2e-client";
const WORKER: &str = "e2e-worker";

async fn step<T>(what: &str, secs: u64, f: impl Future<Output = T>) -> T {
    match tokio::time::timeout(Duration::from_secs(secs), f).await {
        Ok(v) => v,
        Err(_) => panic!("{what}: timed out after {secs} s"),
    }
}

struct Service {
    grpc: SocketAddr,
    http: SocketAddr,
    dir: PathBuf,
    stop: Option<oneshot::Sender<()>>,
    handle: tokio::task::JoinHandle<Result<(), switchpush_server::ServerError>>,
}

/// The store a test's server runs on.
#[derive(Debug, Clone, Copy)]
enum StoreKind {
    Sqlite,
    /// A fresh database of the server `scripts/with-postgres` starts.
    Postgres,
}

/// Each test `async fn name(store: StoreKind)` of the module invoking this
/// runs as `MODULE::sqlite::name` and `MODULE::postgres::name` (the module
/// has `StoreKind` in scope). Defined before the `mod` lines below, since
/// `macro_rules!` is textually scoped.
macro_rules! on_both_stores {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $name() {
                    super::$name(super::StoreKind::Sqlite).await
                }
            )*
        }
        mod postgres {
            $(
                #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
                async fn $name() {
                    super::$name(super::StoreKind::Postgres).await
                }
            )*
        }
    };
}

mod interrupted;
mod training;
mod worker_token;

impl Service {
    async fn start(name: &str, store: StoreKind) -> Service {
        let dir = std::env::temp_dir().join(format!("switchpush-e2e-{name}-{store:?}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let db: Database = match store {
            StoreKind::Sqlite => dir.join("service.db").into(),
            StoreKind::Postgres => Database::Postgres(
                step(
                    "create database",
                    30,
                    switchpush_testkit::postgres::fresh_database(name),
                )
                .await,
            ),
        };
        let mut config = ServerConfig::new(db);
        config.client_tokens = vec![CLIENT.into()];
        config.worker_tokens = vec![WORKER.into()];
        config.reaper_interval = Duration::from_millis(200);
        let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let http = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let (ga, ha) = (grpc.local_addr().unwrap(), http.local_addr().unwrap());
        let (tx, rx) = oneshot::channel::<()>();
        let handle = tokio::spawn(serve(config, grpc, http, async move {
            let _ = rx.await;
        }));
        Service {
            grpc: ga,
            http: ha,
            dir,
            stop: Some(tx),
            handle,
        }
    }

    fn url(&self) -> String {
        format!("http://{}", self.grpc)
    }

    async fn client(&self) -> Client {
        step("connect", 10, async {
            loop {
                match Client::connect(&self.url(), Some(CLIENT.into())).await {
                    Ok(c) => return c,
                    Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
                }
            }
        })
        .await
    }

    fn worker(&self, id: &str, lease_seconds: u32) -> WorkerConfig {
        let mut w = WorkerConfig::new(self.url());
        // The worker token alone: objects and models are read through the
        // worker API.
        w.token = Some(WORKER.into());
        w.worker_id = id.into();
        w.lease_seconds = lease_seconds;
        w.heartbeat = Duration::from_millis(300);
        w.poll_interval = Duration::from_millis(100);
        w.work_dir = self.dir.join(id);
        w.eval_episodes = 2;
        w
    }

    async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        step("server shutdown", 20, self.handle).await.unwrap().unwrap();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A worker running in the background; dropping the stop sender stops it.
struct RunningWorker {
    stop: oneshot::Sender<()>,
    handle: tokio::task::JoinHandle<Result<(), switchpush_worker::WorkerError>>,
}

fn spawn_worker(config: WorkerConfig) -> RunningWorker {
    let (stop, rx) = oneshot::channel::<()>();
    let handle = tokio::spawn(switchpush_worker::run(config, async move {
        let _ = rx.await;
    }));
    RunningWorker { stop, handle }
}

impl RunningWorker {
    async fn stop(self) {
        let _ = self.stop.send(());
        step("worker shutdown", 20, self.handle).await.unwrap().unwrap();
    }

    /// Kills it as kill -9 would: its future is dropped wherever it is,
    /// nothing is completed, its lease lapses.
    async fn kill(self) {
        self.handle.abort();
        let _ = self.handle.await;
    }
}

/// Watches a task from the start until `count` of its events satisfy
/// `pred` (`what` names them in the panic when it ends first).
async fn until_events(
    c: &Client,
    id: &str,
    secs: u64,
    what: &str,
    count: usize,
    pred: impl Fn(&pb::TaskEvent) -> bool,
) {
    step(what, secs, async {
        let mut s = c.watch_task(id, 0);
        let mut seen = 0;
        while let Some(e) = s.next().await {
            if pred(&e.unwrap()) {
                seen += 1;
                if seen == count {
                    return;
                }
            }
        }
        panic!("the task ended before {what}");
    })
    .await;
}

/// A small, quick training run: 1–2 episodes per epoch, a small network;
/// the configuration typed (TrainSpec.config), as a client would give it.
fn train_spec(object: &str, epochs: u32, episodes_per_epoch: u32) -> pb::TrainSpec {
    pb::TrainSpec {
        object: object.into(),
        method: pb::Method::SpMpc as i32,
        seed: 3,
        epochs,
        config: Some(pb::TrainConfig {
            episodes_per_epoch: Some(episodes_per_epoch),
            optimizer: Some(pb::OptimizerConfig {
                kind: pb::Optimizer::Adam as i32,
                learning_rate: Some(1e-3),
                ..Default::default()
            }),
            net: Some(pb::NetConfig { hidden: vec![16, 16] }),
            warmup: Some(8),
            batch_size: Some(8),
            updates_per_step: Some(1),
            eval_episodes: Some(2),
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// A plain HTTP/1.1 GET: (status, JSON body).
async fn rest_get(addr: SocketAddr, path: &str) -> (u16, Value) {
    let path = path.to_string();
    step(
        &format!("GET {path}"),
        10,
        tokio::task::spawn_blocking(move || {
            use std::io::{Read, Write};
            let mut s = std::net::TcpStream::connect(addr).unwrap();
            write!(
                s,
                "GET {path} HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {CLIENT}\r\nConnection: close\r\n\r\n"
            )
            .unwrap();
            let mut buf = Vec::new();
            s.read_to_end(&mut buf).unwrap();
            let text = String::from_utf8(buf).unwrap();
            let (head, body) = text.split_once("\r\n\r\n").unwrap();
            assert!(
                !head.to_ascii_lowercase().contains("transfer-encoding: chunked"),
                "{head}"
            );
            let status: u16 = head.split_whitespace().nth(1).unwrap().parse().unwrap();
            (status, serde_json::from_str(body).unwrap_or(Value::String(body.into())))
        }),
    )
    .await
    .unwrap()
}

fn describe(e: &pb::TaskEvent) -> String {
    match &e.event {
        Some(Event::State(s)) => format!("state:{}", pb::TaskState::try_from(*s).unwrap().as_str_name()),
        Some(Event::Epoch(m)) => format!("epoch:{}", m.epoch),
        Some(Event::Episode(_)) => "episode".into(),
        Some(Event::ProgressJson(_)) => "progress".into(),
        None => "none".into(),
    }
}

async fn collect(c: &Client, id: &str, secs: u64) -> Vec<pb::TaskEvent> {
    step("watch to the end", secs, async {
        let mut out = Vec::new();
        let mut s = c.watch_task(id, 0);
        while let Some(e) = s.next().await {
            out.push(e.expect("event"));
        }
        out
    })
    .await
}
