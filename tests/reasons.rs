//! Every episode that does not succeed says why, in what a user reads:
//!
//! - `live_json_and_log_say_why_an_episode_aborted`: `switchpush live
//!   --json` against a child `switchpush cell-sim` that is killed once the
//!   pusher is down; the JSON has `"end": "aborted"` with a non-empty
//!   `abort_reason` (and the same `reason`), stderr has a WARN line with
//!   it (RUST_LOG unset), and `--tolerance` is echoed.
//! - `episode_json_gives_the_reason_and_tolerance_of_a_failed_episode`:
//!   `switchpush episode --json` for an episode that cannot succeed (a
//!   fixed push point) has a `reason` naming its end (`decision_limit`),
//!   and the `--tolerance` it was judged with.
//! - `tolerance_flags_are_checked_naming_the_flag`: out-of-bounds
//!   `--tolerance` values are refused by `episode`, `live` and `tasks
//!   submit` before anything runs.
//!
//! zenoh only on loopback with multicast scouting off.

use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::Duration;
use switchpush_cell::msg::PusherState;
use switchpush_cell::{CellKeys, ZenohOptions, decode};
use switchpush_gateway_sim::free_loopback_endpoint;
use zenoh::Wait;

/// Runs `f` on a thread and fails the test if it takes longer than `limit`.
fn within<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(limit).expect("the step did not finish in time")
}

fn switchpush() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_switchpush"));
    c.env_remove("RUST_LOG").env("NO_COLOR", "1");
    c
}

/// A child `switchpush cell-sim`, killed on drop.
struct CellProcess(Arc<Mutex<Child>>);

impl CellProcess {
    fn start(cell: &str, endpoint: &str, from: &str) -> CellProcess {
        let child = switchpush()
            .args(["cell-sim", "--cell", cell, "--object", "T", "--from", from])
            .args(["--zenoh-listen", endpoint, "--lifted"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        CellProcess(Arc::new(Mutex::new(child)))
    }

    fn kill(&self) {
        let mut c = self.0.lock().unwrap();
        let _ = c.kill();
        let _ = c.wait();
    }
}

impl Drop for CellProcess {
    fn drop(&mut self) {
        self.kill();
    }
}

#[test]
fn live_json_and_log_say_why_an_episode_aborted() {
    let endpoint = free_loopback_endpoint().unwrap();
    let cell = CellProcess::start("why1", &endpoint, "-0.1,0.1,-2.356");
    // Watch the cell's pusher: once it is down after a few commands (the
    // episode is pushing), kill the cell.
    let session = ZenohOptions {
        connect: vec![endpoint.clone()],
        ..Default::default()
    }
    .open_blocking()
    .unwrap();
    let keys = CellKeys::new("why1").unwrap();
    let killed = Arc::new(AtomicBool::new(false));
    let (k, child) = (killed.clone(), cell.0.clone());
    let _sub = session
        .declare_subscriber(keys.pusher_state)
        .callback(move |s| {
            if let Ok(p) = decode::<PusherState>(&s.payload().to_bytes())
                && p.last_command_seq >= 3
                && !p.lifted
                && !k.swap(true, Ordering::SeqCst)
            {
                let mut c = child.lock().unwrap();
                let _ = c.kill();
                let _ = c.wait();
            }
        })
        .wait()
        .unwrap();
    let out = within(Duration::from_secs(180), move || {
        switchpush()
            .args([
                "live",
                "--cell",
                "why1",
                "--object",
                "T",
                "--to",
                "0,0,0",
                "--selector",
                "greedy",
            ])
            .args(["--zenoh-connect", &endpoint, "--connect-timeout-ms", "20000"])
            .args(["--tolerance", "0.002,0.5", "--json", "--no-trajectory"])
            .output()
            .unwrap()
    });
    assert!(killed.load(Ordering::SeqCst), "the pusher never went down");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["end"], "aborted", "{v}");
    assert_eq!(v["success"], false);
    let reason = v["abort_reason"].as_str().expect("abort_reason is a string");
    assert!(!reason.trim().is_empty(), "{v}");
    assert_eq!(v["reason"], reason);
    // The log says it too, at the default filter.
    let warn = stderr
        .lines()
        .find(|l| l.contains("WARN") && l.contains(reason))
        .unwrap_or_else(|| panic!("no WARN line with {reason:?} in:\n{stderr}"));
    assert!(warn.contains("why1"), "{warn}");
    assert_eq!(v["tolerance"]["position"], 0.002);
    assert!((v["tolerance"]["angle"].as_f64().unwrap() - 0.5_f64.to_radians()).abs() < 1e-12);
    drop(cell);
}

#[test]
fn episode_json_gives_the_reason_and_tolerance_of_a_failed_episode() {
    // Pushing one fixed point (1) never turns the T by -3π/4: its round
    // stalls, and the same point from the same state is not feasible again
    // (no stalled-round loop), so the episode ends aborted after one round
    // with that reason (deterministic: no noise by default).
    let out = within(Duration::from_secs(300), || {
        switchpush()
            .args(["episode", "--object", "T", "--from=-0.1,0.1,-2.356", "--to", "0,0,0"])
            .args([
                "--selector",
                "fixed:1",
                "--tolerance",
                "0.01,2",
                "--json",
                "--no-trajectory",
            ])
            .output()
            .unwrap()
    });
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["end"], "aborted", "{v}");
    assert_eq!(v["decisions"], 1);
    let reason = v["reason"].as_str().unwrap();
    assert!(
        reason.starts_with("fixed:1: selector: chose push point 1, which is not feasible now: a round from it did not move the object from (-0.1000, 0.1000, -2.356)"),
        "{reason}"
    );
    assert_eq!(v["abort_reason"], v["reason"], "{v}");
    assert_eq!(v["tolerance"]["position"], 0.01);
    assert!((v["tolerance"]["angle"].as_f64().unwrap() - 2_f64.to_radians()).abs() < 1e-12);
}

#[test]
fn tolerance_flags_are_checked_naming_the_flag() {
    for (args, want) in [
        (
            vec![
                "episode",
                "--object",
                "T",
                "--from",
                "0.1,0.1,0",
                "--tolerance",
                "0.001,0.5",
            ],
            "position 0.001 m must be 0.002 to 0.1 m",
        ),
        (
            vec![
                "live",
                "--cell",
                "c",
                "--object",
                "T",
                "--to",
                "0,0,0",
                "--tolerance",
                "0.01,0.2",
            ],
            "angle 0.2° must be 0.5°",
        ),
        (
            vec![
                "tasks",
                "submit",
                "live-episode",
                "--cell",
                "c",
                "--object",
                "T",
                "--tolerance",
                "0.01",
            ],
            "expected POS,ANGLE_DEG",
        ),
        (
            vec!["tasks", "submit", "evaluate", "--object", "T", "--tolerance", "0.5,1"],
            "position 0.5 m must be",
        ),
    ] {
        let out = within(Duration::from_secs(30), move || {
            switchpush().args(&args).output().unwrap()
        });
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert!(stderr.contains("--tolerance") && stderr.contains(want), "{stderr}");
    }
}
