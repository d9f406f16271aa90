//! Helpers shared by the tests that run the `switchpush` binary (each
//! test binary uses some of them).

#![allow(dead_code)]

use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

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
