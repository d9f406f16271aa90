//! `switchpush cell-check` as a lab runs it: against a `switchpush cell-sim`
//! process (planar, with mocap noise and drops) it passes and exits 0, with
//! JSON naming every check; against a cell that is not there it exits 1 and
//! its last line says how many checks failed. Loopback, multicast off, every
//! process waited for with a deadline.

use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};
use switchpush_gateway_sim::free_loopback_endpoint;

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs the CLI, killing it after `limit`.
fn run(args: &[&str], limit: Duration) -> Output {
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

#[test]
fn cell_check_passes_on_cell_sim_and_fails_on_a_missing_cell() {
    let ep = free_loopback_endpoint().unwrap();
    let _cell = Killed(
        Command::new(env!("CARGO_BIN_EXE_switchpush"))
            .args([
                "cell-sim",
                "--cell",
                "cc1",
                "--object",
                "L",
                "--from",
                "0.1,0.1,0",
                "--planar",
                "--zenoh-listen",
                &ep,
                "--mocap-noise-xy",
                "0.0005",
                "--mocap-drop",
                "0.05",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    let out = run(
        &[
            "cell-check",
            "--cell",
            "cc1",
            "--zenoh-connect",
            &ep,
            "--json",
            "--connect-timeout-ms",
            "10000",
            "--rate-window-ms",
            "1500",
        ],
        Duration::from_secs(90),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["failed"], 0, "{v}");
    let checks = v["checks"].as_array().unwrap();
    assert_eq!(checks.len(), switchpush_cell::CHECKS.len());
    let outcome = |name: &str| checks.iter().find(|c| c["name"] == name).unwrap()["outcome"].clone();
    for name in ["command_timeout", "reject_lift_on_planar", "reset", "mocap_rate"] {
        assert_eq!(outcome(name), "pass", "{name}: {v}");
    }
    assert_eq!(outcome("lift"), "skipped");

    // No such cell: everything fails or is skipped, exit status 1.
    let out = run(
        &[
            "cell-check",
            "--cell",
            "nobody",
            "--zenoh-connect",
            &ep,
            "--connect-timeout-ms",
            "300",
        ],
        Duration::from_secs(30),
    );
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("description") && stdout.contains("FAIL"), "{stdout}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.trim().lines().last(),
        Some(format!("error: 1 of {} checks failed", switchpush_cell::CHECKS.len()).as_str()),
        "{stderr}"
    );
}
