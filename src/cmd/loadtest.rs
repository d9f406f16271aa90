//! `switchpush loadtest`: the service under load on loopback.
//!
//! Two phases: many concurrent SDK clients calling Plan for a fixed time
//! (calls per second and latency percentiles), then a burst of submitted
//! tasks, after which every task id must be listed exactly once.
//!
//! Plan is measured separately for each kind of call (`--plan`), because
//! their costs differ by an order of magnitude:
//! - `fixed`: the push point is given, so a call is one MPC solve (a user's
//!   own control loop, every step);
//! - `model`: a learned model chooses the point (one Q-network forward
//!   pass), then one MPC solve;
//! - `greedy`: the greedy selector simulates a round from every feasible
//!   point (in parallel) before the solve.
//!
//! Without `--server` it starts its own server on 127.0.0.1 ephemeral ports
//! with a temporary SQLite database (or on `--db`, which may be a
//! PostgreSQL database; `--servers N` starts N servers on it, and the
//! clients and submitters are spread over them in turn), and stops it at
//! the end; for the `model` kind
//! it first trains an SP-MPC model of T there with an in-process worker
//! (about a second), which it stops before the load begins, so the
//! submitted tasks stay queued. With `--server`, the `model` kind needs
//! `--model`. All traffic stays on loopback.

use anyhow::{Context, Result, bail};
use clap::Args;
use std::collections::HashMap;
use std::time::{Duration, Instant};
use switchpush_sdk::{Client, proto as pb};
use switchpush_server::store::{Backend, Database};

#[derive(Args)]
pub struct LoadtestArgs {
    /// A running server's gRPC URL; without it an in-process server is started.
    #[arg(long)]
    server: Option<String>,
    /// A client token (env SWITCHPUSH_TOKEN).
    #[arg(long, env = "SWITCHPUSH_TOKEN")]
    token: Option<String>,
    /// Concurrent Plan clients (each its own connection).
    #[arg(long, default_value_t = 32)]
    clients: usize,
    /// Length of the Plan phase (s).
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Tasks to submit in the second phase (0 skips it).
    #[arg(long, default_value_t = 10_000)]
    tasks: usize,
    /// Concurrent submitters in the second phase.
    #[arg(long = "submitters", default_value_t = 32)]
    submitters: usize,
    /// The kinds of Plan call to measure, each for --seconds, comma
    /// separated: fixed, model, greedy.
    #[arg(long, value_delimiter = ',', default_value = "fixed,model,greedy")]
    plan: Vec<PlanKind>,
    /// The model (version id or alias of T) for the `model` kind; without
    /// --server one is trained in-process when this is left out.
    #[arg(long)]
    model: Option<String>,
    /// The in-process servers' database (a file path, sqlite://… or
    /// postgres://…) [default: a temporary SQLite file].
    #[arg(long, value_name = "PATH_OR_URL", conflicts_with = "server", value_parser = Database::parse)]
    db: Option<Database>,
    /// In-process servers on --db, 1 to 8; more than one needs a PostgreSQL
    /// --db (an SQLite file has one server).
    #[arg(long, default_value_t = 1, conflicts_with = "server")]
    servers: usize,
}

/// A kind of Plan call.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PlanKind {
    /// A given push point: one MPC solve.
    Fixed,
    /// A learned model chooses the point.
    Model,
    /// The greedy selector chooses the point.
    Greedy,
}

impl PlanKind {
    fn name(self) -> &'static str {
        match self {
            PlanKind::Fixed => "fixed",
            PlanKind::Model => "model",
            PlanKind::Greedy => "greedy",
        }
    }
}

pub fn run(a: LoadtestArgs) -> Result<()> {
    if a.clients == 0 || a.clients > 4096 {
        bail!("--clients: must be 1 to 4096, got {}", a.clients);
    }
    if !(a.seconds.is_finite() && a.seconds > 0.0 && a.seconds <= 3600.0) {
        bail!("--seconds: must be in (0, 3600], got {}", a.seconds);
    }
    if a.submitters == 0 || a.submitters > 4096 {
        bail!("--submitters: must be 1 to 4096, got {}", a.submitters);
    }
    if a.servers == 0 || a.servers > 8 {
        bail!("--servers: must be 1 to 8, got {}", a.servers);
    }
    if a.servers > 1 && a.db.as_ref().map(Database::backend) != Some(Backend::Postgres) {
        bail!(
            "--servers: {} servers need a PostgreSQL --db (an SQLite file has one server)",
            a.servers
        );
    }
    if a.plan.is_empty() {
        bail!("--plan: name at least one of fixed, model, greedy");
    }
    if a.server.is_some() && a.plan.contains(&PlanKind::Model) && a.model.is_none() {
        bail!("--model: the `model` kind of --plan needs a model of T on --server (or leave `model` out of --plan)");
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(load(a))
}

async fn load(a: LoadtestArgs) -> Result<()> {
    let (urls, server) = match &a.server {
        Some(url) => (vec![url.clone()], None),
        None => {
            let dir = std::env::temp_dir().join(format!("switchpush-loadtest-{}", std::process::id()));
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            let db =
                a.db.clone()
                    .unwrap_or_else(|| Database::Sqlite(dir.join("loadtest.db")));
            let mut urls = Vec::new();
            let mut stops = Vec::new();
            for _ in 0..a.servers {
                let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
                let http = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
                urls.push(format!("http://{}", grpc.local_addr()?));
                let (tx, rx) = tokio::sync::oneshot::channel::<()>();
                let config = switchpush_server::ServerConfig::new(&db);
                let handle = tokio::spawn(switchpush_server::serve(config, grpc, http, async move {
                    let _ = rx.await;
                }));
                stops.push((tx, handle));
            }
            println!("loadtest: {} in-process server(s) on {db}", a.servers);
            (urls, Some((stops, dir)))
        }
    };
    let url = urls[0].clone();
    let first = connect(&url, &a.token).await?;

    // Phase 1: Plan, each kind for --seconds.
    let model = match (&a.model, a.plan.contains(&PlanKind::Model)) {
        (Some(m), _) => m.clone(),
        (None, true) => match &server {
            Some((_, dir)) => train_model(&url, &a.token, &first, dir).await?,
            None => String::new(),
        },
        (None, false) => String::new(),
    };
    for &kind in &a.plan {
        plan_phase(&a, &urls, &first, kind, &model).await?;
    }

    // Phase 2: submit tasks, then list them all back.
    if a.tasks > 0 {
        let before = all_task_ids(&first).await?;
        let start = Instant::now();
        let per = a.tasks.div_ceil(a.submitters);
        let mut subs = Vec::new();
        for s in 0..a.submitters {
            let client = connect(&urls[s % urls.len()], &a.token).await?;
            let n = per.min(a.tasks.saturating_sub(s * per));
            subs.push(tokio::spawn(async move {
                let mut ids = Vec::with_capacity(n);
                for i in 0..n {
                    let spec = pb::EvaluateSpec {
                        object: "T".into(),
                        selector: "random".into(),
                        episodes: 1,
                        seed: (s * per + i) as u64,
                        ..Default::default()
                    };
                    ids.push(client.submit_evaluate(spec).await.map(|t| t.id));
                }
                ids
            }));
        }
        let mut submitted = Vec::with_capacity(a.tasks);
        for s in subs {
            for id in s.await? {
                submitted.push(id.context("submitting a task")?);
            }
        }
        let secs = start.elapsed().as_secs_f64();
        let listed = all_task_ids(&first).await?;
        let mut counts: HashMap<&str, usize> = HashMap::new();
        for id in &listed {
            *counts.entry(id.as_str()).or_default() += 1;
        }
        let once = submitted
            .iter()
            .filter(|id| counts.get(id.as_str()) == Some(&1))
            .count();
        println!(
            "tasks: {} submitted in {:.1} s = {:.0} submissions/s; listed afterwards {} ({} before); {} of {} present exactly once",
            submitted.len(),
            secs,
            submitted.len() as f64 / secs,
            listed.len(),
            before.len(),
            once,
            submitted.len()
        );
        if once != submitted.len() || listed.len() != before.len() + submitted.len() {
            bail!(
                "tasks: {} of {} submitted tasks are not listed exactly once",
                submitted.len() - once,
                submitted.len()
            );
        }
    }
    if let Some((stops, dir)) = server {
        for (tx, handle) in stops {
            let _ = tx.send(());
            handle.await?.context("the in-process server")?;
        }
        std::fs::remove_dir_all(&dir).ok();
    }
    Ok(())
}

/// The Plan request of a kind: T at (0.03, −0.12, 0.2) to the origin.
fn plan_request(kind: PlanKind, model: &str) -> pb::PlanRequest {
    pb::PlanRequest {
        object: "T".into(),
        object_version: 1,
        pose: Some(pb::Pose {
            x: 0.03,
            y: -0.12,
            theta: 0.2,
        }),
        goal: Some(pb::Pose {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        }),
        model: if kind == PlanKind::Model {
            model.into()
        } else {
            String::new()
        },
        // Point 3 of T for the fixed kind; 0 = choose.
        push_point: if kind == PlanKind::Fixed { 3 } else { 0 },
    }
}

/// `--clients` clients calling Plan of one kind for `--seconds`; prints
/// calls/s and latency percentiles.
async fn plan_phase(a: &LoadtestArgs, urls: &[String], first: &Client, kind: PlanKind, model: &str) -> Result<()> {
    let request = plan_request(kind, model);
    first
        .plan(request.clone())
        .await
        .with_context(|| format!("a first Plan call ({})", kind.name()))?;
    let deadline = Instant::now() + Duration::from_secs_f64(a.seconds);
    let mut workers = Vec::new();
    for c in 0..a.clients {
        let client = connect(&urls[c % urls.len()], &a.token).await?;
        let req = request.clone();
        workers.push(tokio::spawn(async move {
            let mut lat = Vec::new();
            let mut errors = 0usize;
            while Instant::now() < deadline {
                let t = Instant::now();
                match client.plan(req.clone()).await {
                    Ok(_) => lat.push(t.elapsed()),
                    Err(_) => errors += 1,
                }
            }
            (lat, errors)
        }));
    }
    let start = Instant::now();
    let mut lat = Vec::new();
    let mut errors = 0;
    for w in workers {
        let (l, e) = w.await?;
        lat.extend(l);
        errors += e;
    }
    let elapsed = start.elapsed().as_secs_f64();
    lat.sort();
    let pct = |p: f64| {
        lat.get(((lat.len() as f64 * p) as usize).min(lat.len().saturating_sub(1)))
            .copied()
    };
    let ms = |d: Option<Duration>| d.map_or(f64::NAN, |d| d.as_secs_f64() * 1e3);
    println!(
        "plan[{}]: {} clients, {} calls in {:.1} s = {:.0} calls/s; latency p50 {:.2} ms, p90 {:.2} ms, p99 {:.2} ms, max {:.2} ms; {} errors",
        kind.name(),
        a.clients,
        lat.len(),
        elapsed,
        lat.len() as f64 / elapsed,
        ms(pct(0.5)),
        ms(pct(0.9)),
        ms(pct(0.99)),
        ms(lat.last().copied()),
        errors
    );
    Ok(())
}

/// Trains an SP-MPC model of T on the in-process server with an
/// in-process worker, which stops once the task has ended; returns the
/// model version.
async fn train_model(url: &str, token: &Option<String>, client: &Client, dir: &std::path::Path) -> Result<String> {
    let mut w = switchpush_worker::WorkerConfig::new(url);
    w.token = token.clone();
    w.worker_id = "loadtest-trainer".into();
    w.poll_interval = Duration::from_millis(100);
    w.work_dir = dir.join("worker");
    w.eval_episodes = 20;
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let worker = tokio::spawn(switchpush_worker::run(w, async move {
        let _ = rx.await;
    }));
    let task = client
        .submit_train(pb::TrainSpec {
            object: "T".into(),
            method: pb::Method::SpMpc as i32,
            seed: 1,
            ..Default::default()
        })
        .await
        .context("submitting the model's train task")?;
    let done = client
        .wait_for_task(&task.id, Duration::from_secs(600))
        .await
        .context("training the model for the `model` kind")?;
    let _ = stop.send(());
    worker
        .await
        .context("the in-process worker")?
        .context("the in-process worker")?;
    if done.model_version.is_empty() {
        bail!(
            "training the model for the `model` kind ended {:?} without a model: {}",
            done.state(),
            done.error
        );
    }
    Ok(done.model_version)
}

async fn connect(url: &str, token: &Option<String>) -> Result<Client> {
    Client::connect(url, token.clone())
        .await
        .with_context(|| format!("connecting to {url}"))
}

/// Every task id the server lists, page by page.
pub async fn all_task_ids(client: &Client) -> Result<Vec<String>> {
    let mut ids = Vec::new();
    let mut token = String::new();
    loop {
        let page = client
            .list_tasks(None, None, 1000, &token)
            .await
            .context("listing tasks")?;
        ids.extend(page.tasks.into_iter().map(|t| t.id));
        if page.next_page_token.is_empty() {
            return Ok(ids);
        }
        token = page.next_page_token;
    }
}
