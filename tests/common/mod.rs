//! Helpers shared by the tests that run the `switchpush` binary (each
//! test binary uses some of them).

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};
use switchpush_sdk::proto::worker_service_client::WorkerServiceClient;
use switchpush_sdk::{AuthChannel, Bearer, Client};

/// A child process, killed (and waited for) on drop.
pub struct Killed(pub Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Awaits `f`, failing the test if it takes longer than `secs`.
pub async fn step<T>(what: &str, secs: u64, f: impl Future<Output = T>) -> T {
    match tokio::time::timeout(Duration::from_secs(secs), f).await {
        Ok(v) => v,
        Err(_) => panic!("{what}: timed out after {secs} s"),
    }
}

/// Runs the CLI with `args`, killing it after `limit`.
pub fn run(args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_switchpush"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let end = Instant::now() + limit;
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > end {
            let _ = child.kill();
            panic!("{args:?}: still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// Runs `switchpush cell-check ARGS --json`, which must pass (exit 0, no
/// failed check); its JSON report.
pub fn cell_check_passes(args: &[&str], limit: Duration) -> serde_json::Value {
    let args: Vec<&str> = ["cell-check"].iter().chain(args).chain(&["--json"]).copied().collect();
    let out = run(&args, limit);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["failed"], 0, "{v}");
    v
}

/// A `switchpush serve --no-worker` child on ephemeral loopback ports,
/// killed with SIGKILL on drop.
pub struct Serve {
    child: Child,
    /// Its gRPC URL, `http://127.0.0.1:PORT`.
    pub grpc: String,
}

impl Serve {
    /// Starts it on `db` (a file path or a database URL) and waits for the
    /// line saying where it listens.
    pub async fn start(db: impl AsRef<std::ffi::OsStr>) -> Serve {
        let mut child = Command::new(env!("CARGO_BIN_EXE_switchpush"))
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
            .env_remove("SWITCHPUSH_CONFIG")
            .env_remove("SWITCHPUSH_DB")
            .env_remove("SWITCHPUSH_GRPC_ADDR")
            .env_remove("SWITCHPUSH_HTTP_ADDR")
            .env_remove("SWITCHPUSH_CLIENT_TOKENS")
            .env_remove("SWITCHPUSH_WORKER_TOKENS")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn switchpush serve");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = tokio::sync::oneshot::channel();
        // Read the first line, then keep draining so the child never blocks.
        std::thread::spawn(move || {
            let mut lines = BufReader::new(stdout).lines();
            let first = lines.next().and_then(Result::ok).unwrap_or_default();
            let _ = tx.send(first);
            for _ in lines {}
        });
        let line = step("serve start", 60, rx).await.expect("a line");
        // "switchpush serving gRPC on 127.0.0.1:PORT, REST on http://…"
        let grpc = line
            .strip_prefix("switchpush serving gRPC on ")
            .and_then(|rest| rest.split(',').next())
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
            .to_string();
        Serve {
            child,
            grpc: format!("http://{grpc}"),
        }
    }

    pub async fn client(&self) -> Client {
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

    pub fn worker(&self) -> WorkerServiceClient<AuthChannel> {
        worker_client(&self.grpc)
    }

    /// kill -9: no shutdown, no flush, nothing completed.
    pub fn kill(&mut self) {
        self.child.kill().expect("SIGKILL");
        let _ = self.child.wait();
    }
}

impl Drop for Serve {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A WorkerService client of the server at `url` (no token).
pub fn worker_client(url: &str) -> WorkerServiceClient<AuthChannel> {
    let channel = switchpush_sdk::lazy_channel(url).expect("channel");
    WorkerServiceClient::with_interceptor(channel, Bearer::new(None).expect("bearer"))
        .max_encoding_message_size(64 << 20)
}
