//! `switchpush soak` for a short run: submissions, cancels, a worker killed
//! with SIGKILL every few seconds and Plan load against `serve`, then the
//! audit: nothing lost, duplicated or stuck, and the report says so with
//! the figures BENCHMARKS.md quotes. Loopback only; the command has its
//! own deadlines and this test a limit on the whole run.

mod common;

use std::time::Duration;

#[test]
fn a_short_soak_loses_duplicates_and_strands_nothing() {
    let out = common::run(
        &[
            "soak",
            "--seconds",
            "15",
            "--workers",
            "2",
            "--kill-every",
            "4",
            "--plan-clients",
            "1",
            "--drain-seconds",
            "150",
            "--seed",
            "3",
            "--json",
        ],
        Duration::from_secs(300),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON report");
    for k in ["lost", "duplicated", "stuck"] {
        assert_eq!(r[k].as_array().map(Vec::len), Some(0), "{k}: {r}");
    }
    // The load really happened: tasks of both kinds, kills, Plan calls.
    assert!(r["submitted_by_kind"]["evaluate"].as_u64().unwrap() >= 5, "{r}");
    assert!(r["submitted_by_kind"]["train"].as_u64().unwrap() >= 1, "{r}");
    assert!(r["worker_kills"].as_u64().unwrap() >= 3, "{r}");
    assert!(r["plan"]["calls"].as_u64().unwrap() > 0, "{r}");
    let succeeded = r["final_states"]["evaluate:TASK_STATE_SUCCEEDED"].as_u64().unwrap_or(0);
    assert!(succeeded >= 1, "no evaluation succeeded: {r}");
    assert!(r["server_rss_mib"]["peak"].as_f64().unwrap() > 0.0, "{r}");
}
