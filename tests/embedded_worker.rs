//! `serve`'s embedded worker is a supervised child process (issue 11,
//! finding 1): when it dies mid-task (here kill -9, as the kernel's OOM
//! killer would) the server keeps serving, the task's attempt ends at once
//! with the reason (not after its 600 s lease), a new child takes over, and
//! a task that killed its worker on every attempt is quarantined saying why.
//! Stopping `serve` stops the child; killing `serve` does too (its stdin
//! closes).
//!
//! `switchpush serve` runs as a child process on ephemeral loopback ports;
//! its zenoh peer listens on an ephemeral loopback port (no cell, no
//! multicast). Every wait has a deadline.

mod common;

use common::step;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};
use switchpush_sdk::Client;
use switchpush_sdk::proto as pb;

/// `switchpush serve` with its embedded worker, killed on drop.
struct Serve {
    child: Child,
    grpc: String,
    lines: Receiver<String>,
}

impl Serve {
    fn start(db: &Path, max_attempts: u32) -> Serve {
        let mut child = Command::new(env!("CARGO_BIN_EXE_switchpush"))
            .arg("serve")
            .arg("--db")
            .arg(db)
            .args(["--grpc-addr", "127.0.0.1:0", "--http-addr", "127.0.0.1:0"])
            .args(["--lease-seconds", "600", "--max-attempts", &max_attempts.to_string()])
            .args(["--zenoh-listen", "tcp/127.0.0.1:0"])
            .env_remove("SWITCHPUSH_CONFIG")
            .env_remove("SWITCHPUSH_DB")
            .env_remove("SWITCHPUSH_GRPC_ADDR")
            .env_remove("SWITCHPUSH_HTTP_ADDR")
            .env_remove("SWITCHPUSH_CLIENT_TOKENS")
            .env_remove("SWITCHPUSH_WORKER_TOKENS")
            .env("RUST_LOG", "warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn switchpush serve");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let first = lines.recv_timeout(Duration::from_secs(30)).expect("serve's first line");
        let grpc = first
            .strip_prefix("switchpush serving gRPC on ")
            .and_then(|rest| rest.split(',').next())
            .unwrap_or_else(|| panic!("unexpected first line {first:?}"))
            .to_string();
        Serve {
            child,
            grpc: format!("http://{grpc}"),
            lines,
        }
    }

    /// The pid in the next line starting with `prefix` ("embedded worker:
    /// pid N", "embedded worker restarted: pid N").
    fn pid_line(&self, prefix: &str) -> u32 {
        let end = Instant::now() + Duration::from_secs(60);
        while Instant::now() < end {
            if let Ok(line) = self.lines.recv_timeout(Duration::from_millis(200))
                && let Some(pid) = line.strip_prefix(prefix)
            {
                return pid.trim().parse().unwrap_or_else(|_| panic!("{line:?}"));
            }
        }
        panic!("no line {prefix:?} within 60 s");
    }

    async fn client(&self) -> Client {
        step("connect", 20, async {
            loop {
                match Client::connect(&self.grpc, None).await {
                    Ok(c) => return c,
                    Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
                }
            }
        })
        .await
    }
}

impl Drop for Serve {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn alive(pid: u32) -> bool {
    // A zombie has ended too: its state letter is Z.
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat.rsplit(')').next().unwrap_or("").trim_start().starts_with('Z'),
        Err(_) => false,
    }
}

fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .expect("run kill")
        .success();
    assert!(ok, "kill {sig} {pid}");
}

async fn wait_gone(pid: u32, secs: u64) {
    step(&format!("process {pid} ends"), secs, async {
        while alive(pid) {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await
}

fn temp_db(name: &str) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("switchpush-embedded-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    (dir.join("s.db"), dir)
}

/// An evaluation far too long to end during the test.
async fn submit_long_evaluation(c: &Client) -> String {
    let spec = pb::submit_task_request::Spec::Evaluate(pb::EvaluateSpec {
        object: "T".into(),
        selector: "greedy".into(),
        episodes: 10_000,
        ..Default::default()
    });
    let req = pb::SubmitTaskRequest {
        spec: Some(spec),
        ..Default::default()
    };
    c.tasks().submit_task(req).await.expect("submit").into_inner().id
}

async fn task(c: &Client, id: &str) -> pb::Task {
    c.tasks()
        .get_task(pb::GetTaskRequest { id: id.into() })
        .await
        .expect("get task")
        .into_inner()
}

/// Polls the task until `pred` holds (the server answering all along).
async fn until(c: &Client, id: &str, what: &str, secs: u64, pred: impl Fn(&pb::Task) -> bool) -> pb::Task {
    step(what, secs, async {
        loop {
            let t = task(c, id).await;
            if pred(&t) {
                return t;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    })
    .await
}

fn running(t: &pb::Task, attempt: u32) -> bool {
    t.state == pb::TaskState::Running as i32 && t.attempts == attempt
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_that_dies_mid_task_never_takes_the_server_down() {
    let (db, dir) = temp_db("crash");
    let mut serve = Serve::start(&db, 2);
    let first = serve.pid_line("embedded worker: pid ");
    let c = serve.client().await;
    let id = submit_long_evaluation(&c).await;
    until(&c, &id, "the first attempt runs", 60, |t| running(t, 1)).await;

    // The worker dies as the OOM killer would kill it.
    signal(first, "-KILL");
    let t = until(&c, &id, "the attempt ends", 30, |t| !t.last_failure.is_empty()).await;
    assert!(
        t.last_failure.contains("embedded worker process") && t.last_failure.contains("killed by signal 9 (SIGKILL)"),
        "{}",
        t.last_failure
    );
    // Well before its 600 s lease: the supervisor released it.
    assert_ne!(t.state, pb::TaskState::Failed as i32, "{t:?}");
    assert!(serve.child.try_wait().unwrap().is_none(), "serve itself kept running");

    // A new child takes over and runs the task's second attempt.
    let second = serve.pid_line("embedded worker restarted: pid ");
    assert_ne!(second, first);
    until(&c, &id, "the second attempt runs", 60, |t| running(t, 2)).await;

    // It dies too: the task used its two attempts and is quarantined.
    signal(second, "-KILL");
    let t = until(&c, &id, "quarantine", 30, |t| t.state == pb::TaskState::Failed as i32).await;
    assert!(t.error.starts_with("quarantined after 2 attempts"), "{}", t.error);
    assert!(t.error.contains("SIGKILL"), "{}", t.error);

    // A task after it runs on the next child: the server and the
    // supervisor are intact.
    let third = serve.pid_line("embedded worker restarted: pid ");
    let next = submit_long_evaluation(&c).await;
    until(&c, &next, "a new task runs", 60, |t| running(t, 1)).await;

    // Ctrl-C (SIGINT) stops serve, and serve stops its child.
    signal(serve.child.id(), "-INT");
    let serve_pid = serve.child.id();
    step("serve stops", 40, async {
        while serve.child.try_wait().unwrap().is_none() {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    assert!(!alive(third), "the embedded worker outlived serve {serve_pid}");
    let _ = std::fs::remove_dir_all(dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_server_takes_its_embedded_worker_with_it() {
    let (db, dir) = temp_db("orphan");
    let mut serve = Serve::start(&db, 3);
    let worker = serve.pid_line("embedded worker: pid ");
    assert!(alive(worker));
    serve.child.kill().expect("SIGKILL serve");
    let _ = serve.child.wait();
    // Its stdin closed: the worker stops by itself, leaving no process
    // that holds leases for a server that is gone.
    wait_gone(worker, 20).await;
    let _ = std::fs::remove_dir_all(dir);
}
