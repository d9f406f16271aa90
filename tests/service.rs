//! End to end: the server on ephemeral loopback ports with a temporary
//! database and a real in-process worker, driven through the SDK and REST.
//! Every test runs twice: on an SQLite file (`sqlite::…`) and on a fresh
//! PostgreSQL database (`postgres::…`).
//!
//! - `train_watch_download_evaluate_plan_and_rest_agree`: register a box,
//!   train it (2 epochs), watch the task to the end, fetch, download and
//!   evaluate the model version, plan with it, and read the task and the
//!   model version over REST.
//! - `killed_worker_loses_at_most_an_epoch`: a worker killed after its first
//!   checkpoint; a second worker resumes from it and the task succeeds once.
//! - `killed_worker_mid_evaluation_leaves_exactly_n_episodes`: a worker
//!   killed after a few episodes of an evaluation; a second worker runs it
//!   again and the task has exactly its N episodes, one per index.
//! - `cancel_reaches_a_running_worker`.
//! - `worker_token_alone_runs_custom_object_tasks_and_episodes_keep_trajectories`:
//!   a stand-alone worker holding only the worker token trains and evaluates
//!   a custom object; its episodes come back (SDK and REST) with their
//!   trajectories; the worker is listed; the worker token is refused by the
//!   client API.

use serde_json::{Value, json};
use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use switchpush_sdk::proto::{self as pb, task_event::Event};
use switchpush_sdk::{Client, SdkError};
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

/// Each test `async fn name(store: StoreKind)` runs as `sqlite::name` and
/// `postgres::name`.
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

on_both_stores!(
    train_watch_download_evaluate_plan_and_rest_agree,
    training_to_the_targets_stops_at_the_cap_saying_why,
    a_ddpg_her_model_trains_evaluates_and_refuses_to_plan,
    killed_worker_loses_at_most_an_epoch,
    killed_worker_mid_evaluation_leaves_exactly_n_episodes,
    cancel_reaches_a_running_worker,
    worker_token_alone_runs_custom_object_tasks_and_episodes_keep_trajectories,
);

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

async fn train_watch_download_evaluate_plan_and_rest_agree(store: StoreKind) {
    let svc = Service::start("main", store).await;
    let c = svc.client().await;
    let worker = spawn_worker(svc.worker("w-main", 10));

    // A custom object: a 10 cm × 6 cm box.
    let (hx, hy) = (0.05, 0.03);
    let boxed = step(
        "register",
        10,
        c.register_object(pb::RegisterObjectRequest {
            name: "box".into(),
            polygon: [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
                .iter()
                .map(|&(x, y)| pb::Vec2 { x, y })
                .collect(),
            generate_push_points: 4,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    assert_eq!((boxed.name.as_str(), boxed.version), ("box", 1));
    assert_eq!(boxed.push_points.len(), 4);
    let listed = step("list objects", 10, c.list_objects()).await.unwrap();
    assert!(listed.iter().any(|o| o.name == "box") && listed.iter().any(|o| o.name == "T"));

    // Train, watching from the start.
    let task = step("submit train", 10, c.submit_train(train_spec("box", 2, 1)))
        .await
        .unwrap();
    let events = collect(&c, &task.id, 40).await;
    let kinds: Vec<String> = events.iter().map(describe).collect();
    let seqs: Vec<u64> = events.iter().map(|e| e.seq).collect();
    assert_eq!(seqs, (1..=events.len() as u64).collect::<Vec<_>>());
    let epochs: Vec<&String> = kinds.iter().filter(|k| k.starts_with("epoch:")).collect();
    assert_eq!(epochs, ["epoch:1", "epoch:2"], "{kinds:?}");
    assert_eq!(kinds.last().unwrap(), "state:TASK_STATE_SUCCEEDED", "{kinds:?}");
    let done = step("get task", 10, c.get_task(&task.id)).await.unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    assert_eq!(done.worker_id, "w-main");
    let result: Value = serde_json::from_str(&done.result_json).unwrap();
    assert_eq!(result["epochs"], 2);
    assert_eq!(result["final_eval"]["episodes"], 2);
    assert_eq!(result["outcome"], "trained the 2 epochs asked for", "{result}");

    // The model version, its metrics, its bytes.
    let models = step("list models", 10, c.list_models(Some("box"))).await.unwrap();
    assert_eq!(models.len(), 1);
    let model = step("get model", 10, c.get_model(&done.model_version)).await.unwrap();
    assert_eq!(model, models[0]);
    assert_eq!((model.object.as_str(), model.object_version, model.seed), ("box", 1, 3));
    assert_eq!(model.task_id, task.id);
    let metrics: Value = serde_json::from_str(&model.metrics_json).unwrap();
    assert_eq!(metrics["epochs"], 2, "{metrics}");
    let bytes = step("download", 10, c.download_model(&model.id)).await.unwrap();
    assert_eq!(bytes.len() as u64, model.size_bytes);
    let file = switchpush_core::learn::ModelFile::parse(std::str::from_utf8(&bytes).unwrap(), "download").unwrap();
    assert_eq!(file.object.name, "box");
    assert_eq!(file.config.episodes_per_epoch, 1);
    let aliased = step("alias", 10, c.set_alias(&model.id, "production")).await.unwrap();
    assert_eq!(aliased.aliases, ["production"]);
    let e = step("unknown model", 10, c.download_model("nope")).await.unwrap_err();
    assert!(
        matches!(e, SdkError::NotFound { .. } | SdkError::InvalidArgument { .. }),
        "{e:?}"
    );

    // Evaluate it.
    let eval = step(
        "submit evaluate",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "box".into(),
            model: model.id.clone(),
            episodes: 2,
            seed: 5,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let done_eval = step("wait evaluate", 40, c.wait_for_task(&eval.id, Duration::from_secs(40)))
        .await
        .unwrap();
    assert_eq!(done_eval.state(), pb::TaskState::Succeeded, "{}", done_eval.error);
    let summary: Value = serde_json::from_str(&done_eval.result_json).unwrap();
    assert_eq!(summary["episodes"], 2, "{summary}");
    assert_eq!(summary["object"], "box");
    let rate = summary["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate));
    let eval_events = collect(&c, &eval.id, 10).await;
    let episodes: Vec<&pb::EpisodeResult> = eval_events
        .iter()
        .filter_map(|e| match &e.event {
            Some(Event::Episode(r)) => Some(r),
            _ => None,
        })
        .collect();
    assert_eq!(episodes.len(), 2);
    assert!(episodes.iter().all(|r| !r.episode_id.is_empty()));
    let successes = episodes.iter().filter(|r| r.success).count() as f64;
    assert!((successes / 2.0 - rate).abs() < 1e-9);

    // Plan with it, by alias.
    let plan = step(
        "plan",
        10,
        c.plan(pb::PlanRequest {
            object: "box".into(),
            pose: Some(pb::Pose {
                x: 0.1,
                y: -0.05,
                theta: 0.5,
            }),
            goal: Some(pb::Pose::default()),
            model: "production".into(),
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    assert!(boxed.push_points.iter().any(|p| p.id == plan.push_point), "{plan:?}");
    assert_eq!(plan.q_values.len(), 4);
    assert!(!plan.inputs.is_empty());

    // REST: the same task and model version.
    let (status, t) = rest_get(svc.http, &format!("/api/v1/tasks/{}", task.id)).await;
    assert_eq!(status, 200, "{t}");
    assert_eq!(t["id"], task.id.as_str());
    assert_eq!(t["state"], "TASK_STATE_SUCCEEDED");
    assert_eq!(t["model_version"], done.model_version.as_str());
    assert_eq!(t["result_json"], done.result_json.as_str());
    assert_eq!(t["attempts"], done.attempts);
    let (status, m) = rest_get(svc.http, &format!("/api/v1/models/{}", model.id)).await;
    assert_eq!(status, 200, "{m}");
    assert_eq!(m["sha256"], model.sha256.as_str());
    assert_eq!(m["metrics_json"], model.metrics_json.as_str());
    assert_eq!(m["size_bytes"], model.size_bytes);
    assert_eq!(m["aliases"], json!(["production"]));

    worker.stop().await;
    svc.stop().await;
}

/// Issue 13: trained to the targets (no epoch count), a task that does not
/// meet them within its cap ends there and says so.
async fn training_to_the_targets_stops_at_the_cap_saying_why(store: StoreKind) {
    let svc = Service::start("cap", store).await;
    let c = svc.client().await;
    let worker = spawn_worker(svc.worker("w-cap", 10));
    let mut spec = train_spec("T", 0, 1);
    spec.config = None;
    spec.config_json = serde_json::json!({
        "episodes_per_epoch": 1, "eval_episodes": 0,
        "targets": {"max_epochs": 2, "train_success": 1.0, "screen_episodes": 1, "eval_episodes": 1}
    })
    .to_string();
    let task = step("submit train", 10, c.submit_train(spec)).await.unwrap();
    let done = step("train", 120, c.wait_for_task(&task.id, Duration::from_secs(110)))
        .await
        .unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    let result: Value = serde_json::from_str(&done.result_json).unwrap();
    assert_eq!(
        (result["epochs"].as_u64(), result["targets_met"].as_bool()),
        (Some(2), Some(false)),
        "{result}"
    );
    let outcome = result["outcome"].as_str().unwrap();
    assert!(
        outcome.starts_with("stopped at the cap of 2 epochs without meeting the targets"),
        "{outcome}"
    );
    worker.stop().await;
    svc.stop().await;
}

/// Issue 13: the DDPG-HER baseline through the service: a train task
/// stores a model version of method `ddpg_her`; an evaluation runs it; it
/// cannot plan a push point; its configuration is checked at submit.
async fn a_ddpg_her_model_trains_evaluates_and_refuses_to_plan(store: StoreKind) {
    let svc = Service::start("ddpg", store).await;
    let c = svc.client().await;
    let worker = spawn_worker(svc.worker("w-ddpg", 10));
    let config = serde_json::json!({
        "hidden": [16, 16], "batch_size": 32, "episode_steps": 20, "cycles_per_epoch": 2,
        "updates_per_cycle": 3, "test_episodes": 1, "eval_episodes": 2
    });
    // Refused at submit, naming the field: a typed (DQN) config, a bad key.
    let mut bad = train_spec("T", 2, 1);
    bad.method = pb::Method::DdpgHer as i32;
    let e = step("typed config", 10, c.submit_train(bad.clone())).await.unwrap_err();
    assert!(
        matches!(&e, SdkError::InvalidArgument { field: Some(f), .. } if f == "train.config"),
        "{e:?}"
    );
    bad.config = None;
    bad.config_json = r#"{"tau": 2}"#.into();
    let e = step("bad key", 10, c.submit_train(bad.clone())).await.unwrap_err();
    assert!(
        matches!(&e, SdkError::InvalidArgument { field: Some(f), .. } if f == "train.config_json.tau"),
        "{e:?}"
    );
    bad.config_json = config.to_string();
    let task = step("submit train", 10, c.submit_train(bad)).await.unwrap();
    let done = step("train", 120, c.wait_for_task(&task.id, Duration::from_secs(110)))
        .await
        .unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    let result: Value = serde_json::from_str(&done.result_json).unwrap();
    assert_eq!(
        (
            result["method"].as_str(),
            result["epochs"].as_u64(),
            result["final_eval"]["episodes"].as_u64()
        ),
        (Some("ddpg-her"), Some(2), Some(2)),
        "{result}"
    );
    assert_eq!(result["outcome"], "trained the 2 epochs asked for");
    let model = step("get model", 10, c.get_model(&done.model_version)).await.unwrap();
    assert_eq!(model.method(), pb::Method::DdpgHer);
    let bytes = step("download", 10, c.download_model(&model.id)).await.unwrap();
    let file = switchpush_core::learn::ddpg::DdpgModelFile::parse(std::str::from_utf8(&bytes).unwrap(), "d").unwrap();
    assert_eq!((file.config.hidden.clone(), file.metrics.epochs), (vec![16, 16], 2));
    let (status, m) = rest_get(svc.http, &format!("/api/v1/models/{}", model.id)).await;
    assert_eq!((status, m["method"].as_str()), (200, Some("METHOD_DDPG_HER")), "{m}");

    // Evaluated by the worker as a DDPG-HER policy; without a model the
    // method is refused.
    let eval = step(
        "submit evaluate",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "T".into(),
            model: model.id.clone(),
            episodes: 2,
            seed: 5,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let done_eval = step("wait evaluate", 60, c.wait_for_task(&eval.id, Duration::from_secs(60)))
        .await
        .unwrap();
    assert_eq!(done_eval.state(), pb::TaskState::Succeeded, "{}", done_eval.error);
    let r: Value = serde_json::from_str(&done_eval.result_json).unwrap();
    assert_eq!(
        (r["method"].as_str(), r["episodes"].as_u64()),
        (Some("ddpg-her"), Some(2)),
        "{r}"
    );
    let e = step(
        "evaluate without a model",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "T".into(),
            method: pb::Method::DdpgHer as i32,
            ..Default::default()
        }),
    )
    .await
    .unwrap_err();
    assert!(
        matches!(&e, SdkError::InvalidArgument { field: Some(f), .. } if f == "evaluate.model"),
        "{e:?}"
    );
    // It chooses no push point, so it cannot plan one.
    let e = step(
        "plan",
        10,
        c.plan(pb::PlanRequest {
            object: "T".into(),
            pose: Some(pb::Pose {
                x: 0.1,
                y: 0.0,
                theta: 0.0,
            }),
            goal: Some(pb::Pose::default()),
            model: model.id.clone(),
            ..Default::default()
        }),
    )
    .await
    .unwrap_err();
    assert!(e.to_string().contains("DDPG-HER"), "{e}");
    worker.stop().await;
    svc.stop().await;
}

async fn killed_worker_loses_at_most_an_epoch(store: StoreKind) {
    let svc = Service::start("kill", store).await;
    let c = svc.client().await;
    let task = step("submit", 10, c.submit_train(train_spec("T", 3, 1))).await.unwrap();
    // Short leases, so the killed worker's lapses quickly.
    let first = spawn_worker(svc.worker("w-doomed", 2));
    until_events(
        &c,
        &task.id,
        40,
        "its first epoch",
        1,
        |e| matches!(e.event, Some(Event::Epoch(ref m)) if m.epoch == 1),
    )
    .await;
    // Kill it mid-training.
    first.kill().await;
    let second = spawn_worker(svc.worker("w-rescue", 10));
    let events = collect(&c, &task.id, 50).await;
    let kinds: Vec<String> = events.iter().map(describe).collect();
    let done = step("get", 10, c.get_task(&task.id)).await.unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{} {kinds:?}", done.error);
    assert_eq!(done.worker_id, "w-rescue");
    assert_eq!(done.attempts, 2);
    // The second attempt started from the checkpoint, past epoch 1.
    let starts: Vec<Value> = events
        .iter()
        .filter_map(|e| match &e.event {
            Some(Event::ProgressJson(j)) => Some(serde_json::from_str(j).unwrap()),
            _ => None,
        })
        .collect();
    assert_eq!(starts.len(), 2, "{starts:?}");
    assert_eq!(starts[0]["resumed"], false);
    assert_eq!(starts[1]["resumed"], true);
    assert!(starts[1]["start_epoch"].as_u64().unwrap() >= 1, "{starts:?}");
    let resumed_at = events
        .iter()
        .position(|e| matches!(&e.event, Some(Event::ProgressJson(j)) if j.contains("\"resumed\":true")))
        .unwrap();
    let after: Vec<u32> = events[resumed_at..]
        .iter()
        .filter_map(|e| match &e.event {
            Some(Event::Epoch(m)) => Some(m.epoch),
            _ => None,
        })
        .collect();
    assert!(!after.is_empty() && after[0] > 1, "{kinds:?}");
    assert_eq!(*after.last().unwrap(), 3);
    // One success event, one model version.
    assert_eq!(kinds.iter().filter(|k| *k == "state:TASK_STATE_SUCCEEDED").count(), 1);
    let models = step("models", 10, c.list_models(Some("T"))).await.unwrap();
    assert_eq!(models.len(), 1);
    let metrics: Value = serde_json::from_str(&models[0].metrics_json).unwrap();
    assert_eq!(metrics["epochs"], 3, "{metrics}");
    second.stop().await;
    svc.stop().await;
}

/// Issue 11, finding 2: a worker killed mid-evaluation after a few
/// episodes, a second worker running the task again: exactly N episodes,
/// one per index, all from the second attempt; the first attempt's events
/// stay in the log labelled attempt 1.
async fn killed_worker_mid_evaluation_leaves_exactly_n_episodes(store: StoreKind) {
    const N: u32 = 12;
    let svc = Service::start("kill-eval", store).await;
    let c = svc.client().await;
    let task = step(
        "submit",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "T".into(),
            selector: "greedy".into(),
            episodes: N,
            seed: 11,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let first = spawn_worker(svc.worker("w-doomed-eval", 2));
    until_events(&c, &task.id, 60, "its third episode", 3, |e| {
        matches!(e.event, Some(Event::Episode(_)))
    })
    .await;
    // Kill it mid-evaluation.
    first.kill().await;
    let second = spawn_worker(svc.worker("w-rescue-eval", 10));
    let events = collect(&c, &task.id, 120).await;
    let done = step("get", 10, c.get_task(&task.id)).await.unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    assert_eq!((done.attempts, done.worker_id.as_str()), (2, "w-rescue-eval"));
    let episodes = step("episodes", 10, c.all_episodes(&task.id)).await.unwrap();
    let mut indices: Vec<u32> = episodes.iter().map(|e| e.index.expect("an index")).collect();
    indices.sort();
    assert_eq!(indices, (0..N).collect::<Vec<_>>(), "one episode per index");
    assert!(
        episodes.iter().all(|e| e.attempt == 2),
        "every episode from the second attempt"
    );
    let result: Value = serde_json::from_str(&done.result_json).unwrap();
    assert_eq!(result["episodes"], N, "{result}");
    // The log keeps the first attempt's episode events, labelled; the
    // second attempt's are one per index, naming the stored episodes.
    let by_attempt = |attempt: u32| -> Vec<(u32, String)> {
        events
            .iter()
            .filter(|e| e.attempt == attempt)
            .filter_map(|e| match &e.event {
                Some(Event::Episode(r)) => Some((r.index.expect("an index"), r.episode_id.clone())),
                _ => None,
            })
            .collect()
    };
    let (early, late) = (by_attempt(1), by_attempt(2));
    assert!(early.len() >= 3, "{early:?}");
    let mut late_indices: Vec<u32> = late.iter().map(|(i, _)| *i).collect();
    late_indices.sort();
    assert_eq!(late_indices, (0..N).collect::<Vec<_>>());
    let stored: Vec<&str> = episodes.iter().map(|e| e.id.as_str()).collect();
    assert!(late.iter().all(|(_, id)| stored.contains(&id.as_str())));
    assert!(early.iter().all(|(_, id)| !stored.contains(&id.as_str())), "replaced");
    second.stop().await;
    svc.stop().await;
}

async fn cancel_reaches_a_running_worker(store: StoreKind) {
    let svc = Service::start("cancel", store).await;
    let c = svc.client().await;
    let worker = spawn_worker(svc.worker("w-cancel", 10));
    // Many epochs: it would run for minutes.
    let task = step("submit", 10, c.submit_train(train_spec("L", 500, 1)))
        .await
        .unwrap();
    until_events(&c, &task.id, 40, "its first epoch", 1, |e| {
        matches!(e.event, Some(Event::Epoch(_)))
    })
    .await;
    let t = step("cancel", 10, c.cancel_task(&task.id)).await.unwrap();
    assert!(t.cancel_requested || t.state() == pb::TaskState::Cancelled);
    let done = step("wait cancelled", 30, c.wait_for_task(&task.id, Duration::from_secs(30)))
        .await
        .unwrap();
    assert_eq!(done.state(), pb::TaskState::Cancelled, "{}", done.error);
    assert!(done.model_version.is_empty());
    // The worker is free again: a queued evaluation runs.
    let eval = step(
        "submit evaluate",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "L".into(),
            selector: "greedy".into(),
            episodes: 1,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let done = step("evaluate", 40, c.wait_for_task(&eval.id, Duration::from_secs(40)))
        .await
        .unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    worker.stop().await;
    svc.stop().await;
}

async fn worker_token_alone_runs_custom_object_tasks_and_episodes_keep_trajectories(store: StoreKind) {
    let svc = Service::start("worker-token", store).await;
    let c = svc.client().await;
    // A custom object the worker can only read through the worker API.
    let (hx, hy) = (0.04, 0.04);
    step(
        "register",
        10,
        c.register_object(pb::RegisterObjectRequest {
            name: "tile".into(),
            polygon: [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
                .iter()
                .map(|&(x, y)| pb::Vec2 { x, y })
                .collect(),
            generate_push_points: 4,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let config = svc.worker("w-alone", 10);
    assert_eq!(config.token.as_deref(), Some(WORKER));
    let worker = spawn_worker(config);

    // A model for it, trained by that worker (1 epoch, no final evaluation).
    // The legacy JSON form of the configuration.
    let mut spec = train_spec("tile", 1, 1);
    spec.config = None;
    spec.config_json = json!({
        "episodes_per_epoch": 1,
        "optimizer": {"kind": "adam", "learning_rate": 1e-3},
        "net": {"hidden": [16, 16]},
        "warmup": 8,
        "batch_size": 8,
        "updates_per_step": 1,
        "eval_episodes": 0,
    })
    .to_string();
    let train = step("submit train", 10, c.submit_train(spec)).await.unwrap();
    let trained = step("train", 60, c.wait_for_task(&train.id, Duration::from_secs(60)))
        .await
        .unwrap();
    assert_eq!(trained.state(), pb::TaskState::Succeeded, "{}", trained.error);
    assert_eq!(trained.worker_id, "w-alone");

    // Evaluate the model: the worker reads the object and downloads the model.
    let eval = step(
        "submit evaluate",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "tile".into(),
            model: trained.model_version.clone(),
            episodes: 3,
            seed: 2,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let done = step("evaluate", 60, c.wait_for_task(&eval.id, Duration::from_secs(60)))
        .await
        .unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    let summary: Value = serde_json::from_str(&done.result_json).unwrap();
    assert_eq!(summary["object"], "tile");
    assert_eq!(summary["episodes"], 3);

    // The episodes, by pages of two, match the task's episode events.
    let events = collect(&c, &eval.id, 10).await;
    let results: Vec<&pb::EpisodeResult> = events
        .iter()
        .filter_map(|e| match &e.event {
            Some(Event::Episode(r)) => Some(r),
            _ => None,
        })
        .collect();
    let p1 = step("episodes page 1", 10, c.list_episodes(&eval.id, 2, ""))
        .await
        .unwrap();
    assert_eq!(p1.episodes.len(), 2);
    let p2 = step("episodes page 2", 10, c.list_episodes(&eval.id, 2, &p1.next_page_token))
        .await
        .unwrap();
    assert!(p2.next_page_token.is_empty());
    let listed: Vec<pb::Episode> = p1.episodes.into_iter().chain(p2.episodes).collect();
    assert_eq!(
        listed,
        step("all episodes", 10, c.all_episodes(&eval.id)).await.unwrap()
    );
    assert_eq!(
        listed.iter().map(|e| e.id.as_str()).collect::<Vec<_>>(),
        results.iter().map(|r| r.episode_id.as_str()).collect::<Vec<_>>()
    );
    for (e, r) in listed.iter().zip(&results) {
        assert_eq!(e.success, r.success);
        assert!(!e.live && e.cell_id.is_empty() && e.abort_reason.is_empty());
        assert_eq!((e.object.as_str(), e.object_version), ("tile", 1));
        assert!(e.trajectory_points > 0, "{e:?}");
        assert!(e.trajectory.is_empty());
        let m: Value = serde_json::from_str(&e.metrics_json).unwrap();
        assert_eq!(m["decisions"].as_u64(), Some(u64::from(r.decisions)));
    }

    // One of them in full: a trajectory in time order, over its rounds,
    // ending where the episode's path ended.
    let full = step("get episode", 10, c.get_episode(&listed[0].id)).await.unwrap();
    assert_eq!(full.trajectory.len() as u32, full.trajectory_points);
    assert_eq!(full.trajectory.len() as u32, listed[0].trajectory_points);
    assert!(full.trajectory.windows(2).all(|w| w[0].t <= w[1].t));
    let rounds: Vec<Value> = serde_json::from_str(&full.rounds_json).unwrap();
    assert!(!rounds.is_empty());
    assert!(full.trajectory.iter().all(|p| (p.round as usize) < rounds.len()));
    let path: f64 = full
        .trajectory
        .windows(2)
        .map(|w| {
            let (a, b) = (w[0].pose.unwrap(), w[1].pose.unwrap());
            (b.x - a.x).hypot(b.y - a.y)
        })
        .sum();
    // (Each point is rounded to 1e-6.)
    let tol = 2e-6 * full.trajectory.len() as f64 + 1e-9;
    assert!(
        (path - results[0].path_length).abs() < tol,
        "{path} vs {}",
        results[0].path_length
    );
    let m: Value = serde_json::from_str(&full.metrics_json).unwrap();
    let start = full.trajectory[0].pose.unwrap();
    assert!((start.x - m["start"][0].as_f64().unwrap()).abs() < 1e-5, "{m}");

    // REST has the same.
    let (status, rest) = rest_get(svc.http, &format!("/api/v1/episodes/{}", full.id)).await;
    assert_eq!(status, 200, "{rest}");
    assert_eq!(rest["trajectory"].as_array().unwrap().len(), full.trajectory.len());
    assert_eq!(rest["rounds_json"], full.rounds_json.as_str());
    let (status, page) = rest_get(svc.http, &format!("/api/v1/tasks/{}/episodes", eval.id)).await;
    assert_eq!(status, 200, "{page}");
    assert_eq!(page["episodes"].as_array().unwrap().len(), 3);

    // The worker is listed.
    let workers = step("workers", 10, c.list_workers()).await.unwrap();
    assert!(workers.iter().any(|w| w.id == "w-alone"), "{workers:?}");
    let (status, rest) = rest_get(svc.http, "/api/v1/workers").await;
    assert_eq!(status, 200, "{rest}");
    assert!(rest["workers"].as_array().unwrap().iter().any(|w| w["id"] == "w-alone"));

    // The worker token is still refused by the client API.
    let as_worker = step(
        "connect as worker",
        10,
        Client::connect(&svc.url(), Some(WORKER.into())),
    )
    .await
    .unwrap();
    let mut raw = as_worker.tasks();
    let e = step(
        "worker submits",
        10,
        raw.submit_task(pb::SubmitTaskRequest {
            spec: Some(pb::submit_task_request::Spec::Evaluate(pb::EvaluateSpec {
                object: "tile".into(),
                ..Default::default()
            })),
            idempotency_key: String::new(),
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), switchpush_sdk::Code::PermissionDenied, "{e:?}");
    let e = step("worker lists episodes", 10, as_worker.list_episodes(&eval.id, 0, ""))
        .await
        .unwrap_err();
    assert!(matches!(e, SdkError::Unauthenticated { .. }), "{e:?}");

    worker.stop().await;
    svc.stop().await;
}
