//! `switchpush cell-check` as a lab runs it: against a `switchpush cell-sim`
//! process (planar, with mocap noise and drops) it passes and exits 0, with
//! JSON naming every check; against a cell that is not there it exits 1 and
//! its last line says how many checks failed. Loopback, multicast off, every
//! process waited for with a deadline.

mod common;

use common::{Killed, cell_check_passes, run};
use std::process::{Command, Stdio};
use std::time::Duration;
use switchpush_gateway_sim::free_loopback_endpoint;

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
    let v = cell_check_passes(
        &[
            "--cell",
            "cc1",
            "--zenoh-connect",
            &ep,
            "--connect-timeout-ms",
            "10000",
            "--rate-window-ms",
            "1500",
        ],
        Duration::from_secs(90),
    );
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
