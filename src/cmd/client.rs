//! The client commands, through the SDK against a running server:
//! `switchpush tasks ...`, `switchpush models ...` and
//! `switchpush objects register FILE`.

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use std::path::PathBuf;
use switchpush_sdk::Client;
use switchpush_sdk::proto::{self as pb, task_event::Event};
use tokio_stream::StreamExt;

/// Where the server is.
#[derive(Args, Clone)]
pub struct Conn {
    /// The server's gRPC URL.
    #[arg(long, global = true, default_value = "http://127.0.0.1:50051")]
    server: String,
    /// A client token (env SWITCHPUSH_TOKEN).
    #[arg(long, global = true, env = "SWITCHPUSH_TOKEN", hide_env_values = true)]
    token: Option<String>,
}

impl Conn {
    async fn client(&self) -> Result<Client> {
        Client::connect(&self.server, self.token.clone().filter(|t| !t.is_empty()))
            .await
            .with_context(|| format!("--server {}", self.server))
    }
}

fn block_on<F: std::future::Future<Output = Result<()>>>(f: F) -> Result<()> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?
        .block_on(f)
}

#[derive(Clone, Copy, ValueEnum)]
enum MethodArg {
    SpMpc,
    SpPp,
    /// The DDPG-HER baseline (its --config holds DdpgConfig's keys).
    DdpgHer,
}

impl MethodArg {
    fn proto(self) -> i32 {
        match self {
            MethodArg::SpMpc => pb::Method::SpMpc as i32,
            MethodArg::SpPp => pb::Method::SpPp as i32,
            MethodArg::DdpgHer => pb::Method::DdpgHer as i32,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum StateArg {
    Queued,
    Leased,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

#[derive(Clone, Copy, ValueEnum)]
enum KindArg {
    Train,
    Evaluate,
    LiveEpisode,
}

#[derive(Args)]
pub struct TasksArgs {
    #[command(flatten)]
    conn: Conn,
    #[command(subcommand)]
    action: TasksAction,
}

#[derive(Subcommand)]
enum TasksAction {
    /// Submit a task.
    Submit {
        #[command(subcommand)]
        spec: SubmitSpec,
    },
    /// List tasks, newest first.
    List {
        #[arg(long, value_enum)]
        state: Option<StateArg>,
        #[arg(long, value_enum)]
        kind: Option<KindArg>,
        /// Most tasks to list.
        #[arg(long, default_value_t = 50)]
        limit: u32,
    },
    /// Show one task.
    Show { id: String },
    /// Stream a task's events until it ends.
    Watch { id: String },
    /// Cancel a task.
    Cancel { id: String },
    /// List a task's stored episodes, oldest first.
    Episodes { id: String },
    /// Show one stored episode; with --json, with its rounds and trajectory.
    Episode {
        id: String,
        #[arg(long)]
        json: bool,
    },
    /// List the workers the server has seen.
    Workers,
}

#[derive(Subcommand)]
enum SubmitSpec {
    /// Train a push-point policy (or, with --method ddpg-her, the baseline).
    Train {
        /// Object name.
        #[arg(long)]
        object: String,
        /// Object version (0: the latest).
        #[arg(long = "object-version", default_value_t = 0)]
        object_version: u32,
        #[arg(long, value_enum, default_value = "sp-mpc")]
        method: MethodArg,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Epochs (0: until the targets are met).
        #[arg(long, default_value_t = 0)]
        epochs: u32,
        /// A TrainConfig JSON file (DdpgConfig's keys with --method
        /// ddpg-her), plus the worker's `eval_episodes`, `eval_seed`.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// The model version this one continues.
        #[arg(long = "parent-model")]
        parent_model: Option<String>,
        /// Wait and print the task's events until it ends.
        #[arg(long)]
        watch: bool,
    },
    /// Evaluate a model version or a baseline selector.
    Evaluate {
        #[arg(long)]
        object: String,
        #[arg(long = "object-version", default_value_t = 0)]
        object_version: u32,
        /// Model version id (or give --selector).
        #[arg(long)]
        model: Option<String>,
        /// Baseline selector: greedy or random.
        #[arg(long)]
        selector: Option<String>,
        #[arg(long, value_enum)]
        method: Option<MethodArg>,
        #[arg(long, default_value_t = 120)]
        episodes: u32,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Goal tolerances POS,ANGLE_DEG (m, degrees; e.g. 0.002,0.5)
        /// [default: the paper's 0.015,2.5].
        #[arg(long, value_name = "POS,ANGLE_DEG", value_parser = super::common::tolerance)]
        tolerance: Option<super::common::Tolerance>,
        /// Wait and print the task's events until it ends.
        #[arg(long)]
        watch: bool,
    },
    /// Run one live episode on a lab cell (from wherever the object is).
    LiveEpisode {
        /// The cell's id.
        #[arg(long)]
        cell: String,
        #[arg(long)]
        object: String,
        #[arg(long = "object-version", default_value_t = 0)]
        object_version: u32,
        /// Goal pose of {B} in {W}: X,Y,THETA (m, m, rad).
        #[arg(long, value_name = "X,Y,THETA", value_parser = crate::args::pose, allow_hyphen_values = true, default_value = "0,0,0")]
        to: switchpush_core::Pose,
        /// Model version id or alias (e.g. production); none: the greedy selector.
        #[arg(long)]
        model: Option<String>,
        /// Goal tolerances POS,ANGLE_DEG (m, degrees; e.g. 0.002,0.5)
        /// [default: the paper's 0.015,2.5].
        #[arg(long, value_name = "POS,ANGLE_DEG", value_parser = super::common::tolerance)]
        tolerance: Option<super::common::Tolerance>,
        /// Wait and print the task's events until it ends.
        #[arg(long)]
        watch: bool,
    },
}

/// A spec's (position m, angle rad) tolerance fields: 0, 0 (the server's
/// defaults) without `--tolerance`.
fn tolerance_fields(t: Option<super::common::Tolerance>) -> (f64, f64) {
    t.map_or((0.0, 0.0), |t| (t.position, t.angle))
}

fn state_name(s: i32) -> String {
    pb::TaskState::try_from(s)
        .map(|s| s.as_str_name().trim_start_matches("TASK_STATE_").to_lowercase())
        .unwrap_or_else(|_| s.to_string())
}

fn kind_name(k: i32) -> String {
    pb::TaskKind::try_from(k)
        .map(|k| k.as_str_name().trim_start_matches("TASK_KIND_").to_lowercase())
        .unwrap_or_else(|_| k.to_string())
}

fn print_task(t: &pb::Task) {
    let object = match &t.spec {
        Some(pb::task::Spec::Train(s)) => format!("{} v{}", s.object, s.object_version),
        Some(pb::task::Spec::Evaluate(s)) => format!("{} v{}", s.object, s.object_version),
        Some(pb::task::Spec::LiveEpisode(s)) => format!("{} v{} cell {}", s.object, s.object_version, s.cell_id),
        None => "-".into(),
    };
    print!(
        "{}  {:<12} {:<10} {object}  attempts {}",
        t.id,
        kind_name(t.kind),
        state_name(t.state),
        t.attempts
    );
    if !t.worker_id.is_empty() {
        print!("  worker {}", t.worker_id);
    }
    if !t.model_version.is_empty() {
        print!("  model {}", t.model_version);
    }
    if t.cancel_requested {
        print!("  cancel requested");
    }
    if !t.error.is_empty() {
        print!("  error: {}", t.error);
    }
    println!();
}

fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

fn print_episode(e: &pb::Episode) {
    print!(
        "{}  {} v{}  {}  success {}  {} points",
        e.id,
        e.object,
        e.object_version,
        if e.live { "live" } else { "sim" },
        e.success,
        e.trajectory_points
    );
    if !e.cell_id.is_empty() {
        print!("  cell {}", e.cell_id);
    }
    if !e.abort_reason.is_empty() {
        print!("  aborted: {}", e.abort_reason);
    }
    println!("  {}", e.metrics_json);
}

/// An episode as one JSON object: its metrics, rounds and trajectory (in
/// core's `[x, y, theta]` form).
fn episode_json(e: &pb::Episode) -> serde_json::Value {
    let parse = |s: &str| serde_json::from_str::<serde_json::Value>(s).unwrap_or(serde_json::Value::Null);
    let trajectory: Vec<serde_json::Value> = e
        .trajectory
        .iter()
        .map(|p| {
            let pose = p.pose.unwrap_or_default();
            let pusher = p.pusher.unwrap_or_default();
            serde_json::json!({
                "t": p.t,
                "pose": [pose.x, pose.y, pose.theta],
                "pusher": [pusher.x, pusher.y],
                "round": p.round,
            })
        })
        .collect();
    serde_json::json!({
        "id": e.id,
        "task_id": e.task_id,
        "object": e.object,
        "object_version": e.object_version,
        "live": e.live,
        "cell_id": e.cell_id,
        "success": e.success,
        "abort_reason": e.abort_reason,
        "metrics": parse(&e.metrics_json),
        "rounds": parse(&e.rounds_json),
        "trajectory": trajectory,
        "created_unix_ms": e.created_unix_ms,
        "attempt": e.attempt,
        "index": e.index,
    })
}

async fn watch(c: &Client, id: &str) -> Result<()> {
    let mut events = c.watch_task(id, 0);
    while let Some(e) = events.next().await {
        let e = e?;
        match e.event {
            Some(Event::State(s)) => println!("#{} state {}", e.seq, state_name(s)),
            Some(Event::Epoch(m)) => println!(
                "#{} epoch {}: success {:.2} ε {:.2} loss {:.4} ({:.1} s)",
                e.seq, m.epoch, m.success_rate, m.epsilon, m.loss, m.wall_time_s
            ),
            Some(Event::Episode(r)) => println!(
                "#{} episode {} (index {}, attempt {}): success {} decisions {} path {:.3} m",
                e.seq,
                r.episode_id,
                r.index.map_or("-".to_string(), |i| i.to_string()),
                e.attempt,
                r.success,
                r.decisions,
                r.path_length
            ),
            Some(Event::ProgressJson(j)) => println!("#{} {j}", e.seq),
            None => {}
        }
    }
    let t = c.get_task(id).await?;
    print_task(&t);
    if !t.result_json.is_empty() {
        println!("{}", t.result_json);
    }
    if t.state() != pb::TaskState::Succeeded {
        bail!("task {id} ended {}", state_name(t.state));
    }
    Ok(())
}

pub fn tasks(a: TasksArgs) -> Result<()> {
    block_on(async move {
        let c = a.conn.client().await?;
        match a.action {
            TasksAction::Submit { spec } => {
                let (task, w) = match spec {
                    SubmitSpec::Train {
                        object,
                        object_version,
                        method,
                        seed,
                        epochs,
                        config,
                        parent_model,
                        watch,
                    } => {
                        let config_json = match config {
                            Some(p) => {
                                std::fs::read_to_string(&p).with_context(|| format!("--config {}", p.display()))?
                            }
                            None => String::new(),
                        };
                        let spec = pb::TrainSpec {
                            object,
                            object_version,
                            method: method.proto(),
                            seed,
                            epochs,
                            config_json,
                            parent_model: parent_model.unwrap_or_default(),
                            config: None,
                        };
                        (c.submit_train(spec).await?, watch)
                    }
                    SubmitSpec::Evaluate {
                        object,
                        object_version,
                        model,
                        selector,
                        method,
                        episodes,
                        seed,
                        tolerance,
                        watch,
                    } => {
                        let (goal_position_tolerance, goal_angle_tolerance) = tolerance_fields(tolerance);
                        let spec = pb::EvaluateSpec {
                            object,
                            object_version,
                            model: model.unwrap_or_default(),
                            selector: selector.unwrap_or_default(),
                            method: method.map_or(0, MethodArg::proto),
                            episodes,
                            seed,
                            goal_position_tolerance,
                            goal_angle_tolerance,
                        };
                        (c.submit_evaluate(spec).await?, watch)
                    }
                    SubmitSpec::LiveEpisode {
                        cell,
                        object,
                        object_version,
                        to,
                        model,
                        tolerance,
                        watch,
                    } => {
                        let (goal_position_tolerance, goal_angle_tolerance) = tolerance_fields(tolerance);
                        let spec = pb::LiveEpisodeSpec {
                            cell_id: cell,
                            object,
                            object_version,
                            goal: Some(pb::Pose {
                                x: to.x,
                                y: to.y,
                                theta: to.theta,
                            }),
                            model: model.unwrap_or_default(),
                            goal_position_tolerance,
                            goal_angle_tolerance,
                        };
                        (c.submit_live_episode(spec).await?, watch)
                    }
                };
                print_task(&task);
                if w {
                    watch(&c, &task.id).await?;
                }
            }
            TasksAction::List { state, kind, limit } => {
                let state = state.map(|s| match s {
                    StateArg::Queued => pb::TaskState::Queued,
                    StateArg::Leased => pb::TaskState::Leased,
                    StateArg::Running => pb::TaskState::Running,
                    StateArg::Succeeded => pb::TaskState::Succeeded,
                    StateArg::Failed => pb::TaskState::Failed,
                    StateArg::Cancelled => pb::TaskState::Cancelled,
                });
                let kind = kind.map(|k| match k {
                    KindArg::Train => pb::TaskKind::Train,
                    KindArg::Evaluate => pb::TaskKind::Evaluate,
                    KindArg::LiveEpisode => pb::TaskKind::LiveEpisode,
                });
                let mut token = String::new();
                let mut left = limit;
                while left > 0 {
                    let page = c.list_tasks(state, kind, left.min(100), &token).await?;
                    for t in &page.tasks {
                        print_task(t);
                    }
                    left = left.saturating_sub(page.tasks.len() as u32);
                    if page.next_page_token.is_empty() || page.tasks.is_empty() {
                        break;
                    }
                    token = page.next_page_token;
                }
            }
            TasksAction::Show { id } => {
                let t = c.get_task(&id).await?;
                print_task(&t);
                if !t.result_json.is_empty() {
                    println!("{}", t.result_json);
                }
            }
            TasksAction::Watch { id } => watch(&c, &id).await?,
            TasksAction::Cancel { id } => print_task(&c.cancel_task(&id).await?),
            TasksAction::Episodes { id } => {
                for e in c.all_episodes(&id).await? {
                    print_episode(&e);
                }
            }
            TasksAction::Episode { id, json } => {
                let e = c.get_episode(&id).await?;
                if json {
                    println!("{}", episode_json(&e));
                } else {
                    print_episode(&e);
                }
            }
            TasksAction::Workers => {
                for w in c.list_workers().await? {
                    let ago = now_ms().saturating_sub(w.last_seen_unix_ms) as f64 / 1000.0;
                    print!("{}  last seen {ago:.0} s ago", w.id);
                    if !w.active_tasks.is_empty() {
                        print!("  running {}", w.active_tasks.join(", "));
                    }
                    println!();
                }
            }
        }
        Ok(())
    })
}

#[derive(Args)]
pub struct ModelsArgs {
    #[command(flatten)]
    conn: Conn,
    #[command(subcommand)]
    action: ModelsAction,
}

#[derive(Subcommand)]
enum ModelsAction {
    /// List model versions.
    List {
        #[arg(long)]
        object: Option<String>,
    },
    /// Show a model version (metrics, hyperparameters, lineage).
    Show { id: String },
    /// Download a model version's file (checked against its sha256).
    Download {
        id: String,
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Point an alias (e.g. production) of the model's object at it.
    Alias { id: String, name: String },
}

fn print_model(m: &pb::ModelVersion) {
    println!(
        "{}  {} v{}  seed {}  {} bytes  sha256 {}{}{}",
        m.id,
        m.object,
        m.object_version,
        m.seed,
        m.size_bytes,
        &m.sha256[..m.sha256.len().min(12)],
        if m.aliases.is_empty() {
            String::new()
        } else {
            format!("  aliases {}", m.aliases.join(","))
        },
        if m.parent_id.is_empty() {
            String::new()
        } else {
            format!("  parent {}", m.parent_id)
        }
    );
}

pub fn models(a: ModelsArgs) -> Result<()> {
    block_on(async move {
        let c = a.conn.client().await?;
        match a.action {
            ModelsAction::List { object } => {
                for m in c.list_models(object.as_deref()).await? {
                    print_model(&m);
                }
            }
            ModelsAction::Show { id } => {
                let m = c.get_model(&id).await?;
                print_model(&m);
                println!("task {}", m.task_id);
                println!("sha256 {}", m.sha256);
                println!("metrics {}", m.metrics_json);
                println!("hyperparameters {}", m.hyperparameters_json);
            }
            ModelsAction::Download { id, out } => {
                let data = c.download_model(&id).await?;
                std::fs::write(&out, &data).with_context(|| format!("--out {}", out.display()))?;
                println!("{}: {} bytes", out.display(), data.len());
            }
            ModelsAction::Alias { id, name } => print_model(&c.set_alias(&id, &name).await?),
        }
        Ok(())
    })
}

/// `switchpush objects register FILE`: a custom object file (the
/// `ObjectSpec` JSON `objects show FILE` reads) registered on the server.
pub fn register_object(file: &std::path::Path, conn: Conn) -> Result<()> {
    let text = std::fs::read_to_string(file).with_context(|| file.display().to_string())?;
    let spec: switchpush_core::ObjectSpec =
        serde_json::from_str(&text).with_context(|| format!("{}: not a valid object file", file.display()))?;
    let v2 = |p: [f64; 2]| pb::Vec2 { x: p[0], y: p[1] };
    let mut req = pb::RegisterObjectRequest {
        name: spec.name.clone(),
        polygon: spec.polygon.iter().copied().map(v2).collect(),
        com: spec.com.map(v2),
        h: spec.h,
        pusher_radius: spec.pusher_radius,
        ..Default::default()
    };
    match &spec.push_points {
        Some(switchpush_core::object::PushPointsSpec::Given(p)) => {
            req.push_points = p.iter().copied().map(v2).collect()
        }
        Some(switchpush_core::object::PushPointsSpec::Generate { count }) => req.generate_push_points = *count as u32,
        None => {}
    }
    block_on(async move {
        let c = conn.client().await?;
        let o = c.register_object(req).await?;
        println!(
            "registered {} v{}: area {:.6} m², h {:.4} m, {} push points",
            o.name,
            o.version,
            o.area,
            o.h,
            o.push_points.len()
        );
        Ok(())
    })
}
