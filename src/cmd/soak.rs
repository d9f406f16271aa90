//! `switchpush soak`: the service under a mixed, hostile load for a bounded
//! time, then an audit (issue 11, "Fuzzing and soak").
//!
//! It starts `switchpush serve --no-worker` and `--workers` `switchpush
//! worker` processes (this binary, on loopback ephemeral ports, a fresh
//! database), then for `--seconds`, driven by a seeded generator: submits
//! small evaluations and trainings, cancels some, kills a worker with
//! SIGKILL every `--kill-every` seconds (and starts a new one), and keeps
//! `--plan-clients` Plan callers busy. Then it lets the queue drain and
//! audits every task it submitted:
//!
//! - **lost**: not returned by GetTask, or not listed exactly once;
//! - **duplicated**: an evaluation with more episodes than its count or an
//!   index stored twice, a training task with more than one model version;
//! - **stuck**: not final when the drain time is up;
//!
//! and reports the server's memory (resident set) after warm-up, at its
//! peak and at the end. It exits non-zero when anything is lost,
//! duplicated or stuck.

use super::loadtest::all_task_ids;
use anyhow::{Context, Result, bail};
use clap::Args;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use std::collections::{HashMap, HashSet};
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use switchpush_sdk::{Client, proto as pb};

#[derive(Args)]
pub struct SoakArgs {
    /// How long the load runs (s), 5 to 86400.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Worker processes (each one training slot).
    #[arg(long, default_value_t = 2)]
    workers: usize,
    /// Kill a random worker with SIGKILL this often (s); 0: never.
    #[arg(long = "kill-every", default_value_t = 10.0)]
    kill_every: f64,
    /// Concurrent Plan callers.
    #[arg(long = "plan-clients", default_value_t = 2)]
    plan_clients: usize,
    /// Most time to let the queue drain after the load (s).
    #[arg(long = "drain-seconds", default_value_t = 180.0)]
    drain_seconds: f64,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// A child process, killed on drop.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The resident set of a process (bytes), from /proc.
fn rss_bytes(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: u64 = line
        .trim_start_matches("VmRSS:")
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kib * 1024)
}

fn exe() -> PathBuf {
    std::env::current_exe().unwrap_or_else(|_| PathBuf::from("switchpush"))
}

/// `serve --no-worker` on ephemeral loopback ports; its gRPC URL.
fn start_server(db: &std::path::Path) -> Result<(Proc, String)> {
    let mut child = Command::new(exe())
        .arg("serve")
        .arg("--db")
        .arg(db)
        .args([
            "--grpc-addr",
            "127.0.0.1:0",
            "--http-addr",
            "127.0.0.1:0",
            "--no-worker",
        ])
        .args(["--lease-seconds", "5", "--max-attempts", "5"])
        .env("SWITCHPUSH_CONFIG", "")
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .context("starting switchpush serve")?;
    let stdout = child.stdout.take().context("serve's stdout")?;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut lines = BufReader::new(stdout).lines();
        let _ = tx.send(lines.next().and_then(Result::ok).unwrap_or_default());
        for _ in lines {}
    });
    let child = Proc(child);
    let first = rx
        .recv_timeout(Duration::from_secs(60))
        .context("serve did not say where it listens within 60 s")?;
    let addr = first
        .strip_prefix("switchpush serving gRPC on ")
        .and_then(|r| r.split(',').next())
        .with_context(|| format!("serve's first line: {first:?}"))?;
    Ok((child, format!("http://{addr}")))
}

fn start_worker(url: &str, id: &str, work_dir: &std::path::Path) -> Result<Proc> {
    let child = Command::new(exe())
        .args([
            "worker",
            "--server",
            url,
            "--id",
            id,
            "--lease-seconds",
            "5",
            "--heartbeat-seconds",
            "1",
        ])
        .arg("--work-dir")
        .arg(work_dir.join(id))
        .env("SWITCHPUSH_CONFIG", "")
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .with_context(|| format!("starting worker {id}"))?;
    Ok(Proc(child))
}

/// What was submitted and what is expected of it.
struct Submitted {
    id: String,
    kind: &'static str,
    /// An evaluation's episode count.
    episodes: u32,
    cancelled: bool,
}

pub fn run(a: SoakArgs) -> Result<()> {
    if !(a.seconds.is_finite() && (5.0..=86400.0).contains(&a.seconds)) {
        bail!("--seconds: must be 5 to 86400, got {}", a.seconds);
    }
    if !(1..=16).contains(&a.workers) {
        bail!("--workers: must be 1 to 16, got {}", a.workers);
    }
    if !(a.kill_every.is_finite() && (a.kill_every == 0.0 || a.kill_every >= 1.0)) {
        bail!("--kill-every: must be 0 (never) or at least 1 s, got {}", a.kill_every);
    }
    if a.plan_clients > 64 {
        bail!("--plan-clients: must be 0 to 64, got {}", a.plan_clients);
    }
    if !(a.drain_seconds.is_finite() && (1.0..=3600.0).contains(&a.drain_seconds)) {
        bail!("--drain-seconds: must be 1 to 3600, got {}", a.drain_seconds);
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(soak(a))
}

async fn soak(a: SoakArgs) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("switchpush-soak-{}-{}", std::process::id(), a.seed));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let (server, url) = start_server(&dir.join("soak.db"))?;
    let server_pid = server.0.id();
    let client = connect(&url).await?;
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let mut workers: Vec<Proc> = Vec::new();
    let mut started_workers = 0usize;
    for _ in 0..a.workers {
        started_workers += 1;
        workers.push(start_worker(&url, &format!("soak-{started_workers}"), &dir)?);
    }

    // Plan load, until the load phase ends.
    let load_end = Instant::now() + Duration::from_secs_f64(a.seconds);
    let mut planners = Vec::new();
    for _ in 0..a.plan_clients {
        let c = connect(&url).await?;
        planners.push(tokio::spawn(async move {
            let (mut ok, mut failed, mut lat) = (0usize, 0usize, Vec::new());
            while Instant::now() < load_end {
                let t = Instant::now();
                match c.plan(plan_request()).await {
                    Ok(_) => {
                        ok += 1;
                        lat.push(t.elapsed());
                    }
                    Err(_) => failed += 1,
                }
            }
            (ok, failed, lat)
        }));
    }

    let started = Instant::now();
    let mut submitted: Vec<Submitted> = Vec::new();
    let mut submit_errors = Vec::new();
    let mut kills = 0usize;
    let mut next_kill = started + Duration::from_secs_f64(if a.kill_every > 0.0 { a.kill_every } else { 1e9 });
    let (mut rss_warm, mut rss_peak) = (None::<u64>, 0u64);
    let mut next_sample = started;
    while Instant::now() < load_end {
        let now = Instant::now();
        if now >= next_sample {
            if let Some(r) = rss_bytes(server_pid) {
                rss_peak = rss_peak.max(r);
                if rss_warm.is_none() && now.duration_since(started) >= Duration::from_secs(5) {
                    rss_warm = Some(r);
                }
            }
            next_sample = now + Duration::from_secs(1);
        }
        if a.kill_every > 0.0 && now >= next_kill && !workers.is_empty() {
            let i = rng.random_range(0..workers.len());
            // SIGKILL: no shutdown, leases left to lapse.
            drop(workers.swap_remove(i));
            kills += 1;
            started_workers += 1;
            workers.push(start_worker(&url, &format!("soak-{started_workers}"), &dir)?);
            next_kill = now + Duration::from_secs_f64(a.kill_every);
        }
        match rng.random_range(0..10u32) {
            0..=5 => {
                let episodes = rng.random_range(1..=6u32);
                let spec = pb::EvaluateSpec {
                    object: ["T", "L", "triangle", "trapezoid"][rng.random_range(0..4)].into(),
                    selector: "greedy".into(),
                    episodes,
                    seed: rng.random_range(0..1_000_000u64),
                    ..Default::default()
                };
                match client.submit_evaluate(spec).await {
                    Ok(t) => submitted.push(Submitted {
                        id: t.id,
                        kind: "evaluate",
                        episodes,
                        cancelled: false,
                    }),
                    Err(e) => submit_errors.push(e.to_string()),
                }
            }
            6..=7 => {
                let spec = pb::TrainSpec {
                    object: "T".into(),
                    epochs: rng.random_range(1..=2u32),
                    seed: rng.random_range(0..1_000_000u64),
                    config_json: r#"{"episodes_per_epoch": 2, "eval_episodes": 2, "warmup": 8, "batch_size": 8}"#
                        .into(),
                    ..Default::default()
                };
                match client.submit_train(spec).await {
                    Ok(t) => submitted.push(Submitted {
                        id: t.id,
                        kind: "train",
                        episodes: 0,
                        cancelled: false,
                    }),
                    Err(e) => submit_errors.push(e.to_string()),
                }
            }
            _ => {
                if !submitted.is_empty() {
                    let i = rng.random_range(0..submitted.len());
                    if client.cancel_task(&submitted[i].id).await.is_ok() {
                        submitted[i].cancelled = true;
                    }
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(rng.random_range(100..400))).await;
    }
    let (mut plan_ok, mut plan_failed, mut plan_lat) = (0usize, 0usize, Vec::new());
    for p in planners {
        let (o, f, l) = p.await?;
        plan_ok += o;
        plan_failed += f;
        plan_lat.extend(l);
    }
    plan_lat.sort();

    // Drain: the workers finish what is queued; nothing new is killed.
    let drain_end = Instant::now() + Duration::from_secs_f64(a.drain_seconds);
    let mut pending: HashSet<String> = submitted.iter().map(|s| s.id.clone()).collect();
    while !pending.is_empty() && Instant::now() < drain_end {
        let mut done = Vec::new();
        for id in &pending {
            if let Ok(t) = client.get_task(id).await
                && final_state(t.state)
            {
                done.push(id.clone());
            }
        }
        for id in done {
            pending.remove(&id);
        }
        if let Some(r) = rss_bytes(server_pid) {
            rss_peak = rss_peak.max(r);
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let rss_end = rss_bytes(server_pid);

    // The audit.
    let listed = all_task_ids(&client).await?;
    let mut counts: HashMap<&str, usize> = HashMap::new();
    for id in &listed {
        *counts.entry(id.as_str()).or_default() += 1;
    }
    let models = client.list_models(None).await.context("listing models")?;
    let mut models_per_task: HashMap<&str, usize> = HashMap::new();
    for m in &models {
        *models_per_task.entry(m.task_id.as_str()).or_default() += 1;
    }
    let (mut lost, mut duplicated, mut stuck) = (Vec::new(), Vec::new(), Vec::new());
    let mut states: HashMap<String, usize> = HashMap::new();
    let mut failures: HashMap<String, usize> = HashMap::new();
    for s in &submitted {
        if counts.get(s.id.as_str()) != Some(&1) {
            lost.push(format!(
                "{}: listed {} times",
                s.id,
                counts.get(s.id.as_str()).unwrap_or(&0)
            ));
            continue;
        }
        let t = match client.get_task(&s.id).await {
            Ok(t) => t,
            Err(e) => {
                lost.push(format!("{}: {e}", s.id));
                continue;
            }
        };
        let state = pb::TaskState::try_from(t.state).map_or("unknown".to_string(), |s| s.as_str_name().to_string());
        *states.entry(format!("{}:{state}", s.kind)).or_default() += 1;
        if !final_state(t.state) {
            stuck.push(format!("{} ({}) {state} after {} attempts", s.id, s.kind, t.attempts));
        }
        if t.state == pb::TaskState::Failed as i32 {
            let why: String = t.error.chars().take(80).collect();
            *failures.entry(why).or_default() += 1;
        }
        if s.kind == "evaluate" {
            let eps = client.all_episodes(&s.id).await.context("listing episodes")?;
            let indices: HashSet<Option<u32>> = eps.iter().map(|e| e.index).collect();
            if eps.len() > s.episodes as usize || indices.len() != eps.len() {
                duplicated.push(format!(
                    "{}: {} episodes, {} indices, of {}",
                    s.id,
                    eps.len(),
                    indices.len(),
                    s.episodes
                ));
            } else if t.state == pb::TaskState::Succeeded as i32 && eps.len() != s.episodes as usize {
                lost.push(format!(
                    "{}: succeeded with {} of {} episodes",
                    s.id,
                    eps.len(),
                    s.episodes
                ));
            }
        } else if models_per_task.get(s.id.as_str()).copied().unwrap_or(0) > 1 {
            duplicated.push(format!("{}: {} model versions", s.id, models_per_task[s.id.as_str()]));
        }
    }
    let pct = |p: f64| {
        plan_lat
            .get(((plan_lat.len() as f64 * p) as usize).min(plan_lat.len().saturating_sub(1)))
            .map_or(f64::NAN, |d| d.as_secs_f64() * 1e3)
    };
    let mib = |b: Option<u64>| b.map(|b| b as f64 / (1 << 20) as f64);
    let report = json!({
        "seconds": a.seconds,
        "seed": a.seed,
        "workers": a.workers,
        "submitted": submitted.len(),
        "submitted_by_kind": {
            "evaluate": submitted.iter().filter(|s| s.kind == "evaluate").count(),
            "train": submitted.iter().filter(|s| s.kind == "train").count(),
        },
        "cancel_requests": submitted.iter().filter(|s| s.cancelled).count(),
        "submit_errors": submit_errors.len(),
        "worker_kills": kills,
        "final_states": states,
        "failure_reasons": failures,
        "lost": lost,
        "duplicated": duplicated,
        "stuck": stuck,
        "plan": {"calls": plan_ok, "errors": plan_failed, "p50_ms": pct(0.5), "p99_ms": pct(0.99)},
        "server_rss_mib": {"after_warmup": mib(rss_warm), "peak": mib(Some(rss_peak)), "end": mib(rss_end)},
    });
    if a.json {
        println!("{report}");
    } else {
        println!(
            "soak {} s, seed {}: {} tasks submitted ({} cancel requests), {} worker kills; lost {}, duplicated {}, stuck {}",
            a.seconds,
            a.seed,
            submitted.len(),
            report["cancel_requests"],
            kills,
            lost.len(),
            duplicated.len(),
            stuck.len()
        );
        println!("final states: {}", report["final_states"]);
        println!(
            "plan: {} calls, {} errors, p50 {:.2} ms, p99 {:.2} ms",
            plan_ok,
            plan_failed,
            pct(0.5),
            pct(0.99)
        );
        println!("server resident memory (MiB): {}", report["server_rss_mib"]);
        for l in lost.iter().chain(&duplicated).chain(&stuck) {
            println!("  {l}");
        }
    }
    drop(workers);
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
    if !(lost.is_empty() && duplicated.is_empty() && stuck.is_empty()) {
        bail!(
            "soak: {} lost, {} duplicated, {} stuck",
            lost.len(),
            duplicated.len(),
            stuck.len()
        );
    }
    Ok(())
}

fn final_state(s: i32) -> bool {
    [
        pb::TaskState::Succeeded,
        pb::TaskState::Failed,
        pb::TaskState::Cancelled,
    ]
    .iter()
    .any(|f| *f as i32 == s)
}

fn plan_request() -> pb::PlanRequest {
    pb::PlanRequest {
        object: "T".into(),
        pose: Some(pb::Pose {
            x: 0.03,
            y: -0.12,
            theta: 0.2,
        }),
        goal: Some(pb::Pose::default()),
        push_point: 3,
        ..Default::default()
    }
}

async fn connect(url: &str) -> Result<Client> {
    let end = Instant::now() + Duration::from_secs(30);
    loop {
        match Client::connect(url, None).await {
            Ok(c) => return Ok(c),
            Err(e) if Instant::now() > end => return Err(e).with_context(|| format!("connecting to {url}")),
            Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    }
}
