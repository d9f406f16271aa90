//! `switchpush cell-check`: drives a cell through the cell protocol
//! (docs/cell-protocol.md, revision 2) and prints what conforms and what
//! does not, as a table or JSON. Exits with status 1 if any check fails.

use super::live::ZenohArgs;
use crate::args;
use anyhow::{Result, bail};
use clap::Args;
use std::time::Duration;
use switchpush_cell::{CheckOptions, CheckReport, check_cell};

#[derive(Args)]
pub struct CellCheckArgs {
    /// The cell's id (its key expressions are switchpush/cells/ID/...).
    #[arg(long)]
    cell: String,
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Print JSON: {"cell", "passed", "failed", "skipped", "checks": [{"name", "outcome", "message"}]}.
    #[arg(long)]
    json: bool,
    /// Keep the lowered pusher at least this far from the object's origin (m):
    /// more than the object's largest extent from its origin plus the pusher radius.
    #[arg(long = "object-clearance", default_value = "0.15", value_parser = args::finite)]
    object_clearance: f64,
    /// Speed of the test motions (m/s), at most the cell's max_speed.
    #[arg(long, default_value = "0.05", value_parser = args::finite)]
    speed: f64,
    /// How long to wait for the cell's description and first messages (ms).
    #[arg(long = "connect-timeout-ms", default_value_t = 3000)]
    connect_timeout_ms: u64,
    /// How long to measure the rates while the cell is still (ms), at least 1500.
    #[arg(long = "rate-window-ms", default_value_t = 2500)]
    rate_window_ms: u64,
    /// Do not send CellReset, even to a simulated cell.
    #[arg(long = "no-reset")]
    no_reset: bool,
}

pub fn run(a: CellCheckArgs) -> Result<()> {
    if a.object_clearance <= 0.0 {
        bail!("--object-clearance: must be > 0, got {}", a.object_clearance);
    }
    if a.speed <= 0.0 {
        bail!("--speed: must be > 0, got {}", a.speed);
    }
    if a.rate_window_ms < 1500 {
        bail!("--rate-window-ms: must be at least 1500, got {}", a.rate_window_ms);
    }
    switchpush_cell::keys::validate_cell_id(&a.cell).map_err(|e| anyhow::anyhow!("--cell: {e}"))?;
    let opts = CheckOptions {
        connect_timeout: Duration::from_millis(a.connect_timeout_ms),
        rate_window: Duration::from_millis(a.rate_window_ms),
        object_clearance: a.object_clearance,
        speed: a.speed,
        reset: !a.no_reset,
        ..CheckOptions::default()
    };
    let session = a.zenoh.controller().open_blocking()?;
    let report = check_cell(&session, &a.cell, &opts);
    if a.json {
        println!("{}", serde_json::to_string(&report_json(&report))?);
    } else {
        print!("{}", report_table(&report));
    }
    if report.failed() > 0 {
        bail!("{} of {} checks failed", report.failed(), report.checks.len());
    }
    Ok(())
}

pub fn report_json(r: &CheckReport) -> serde_json::Value {
    serde_json::json!({
        "cell": r.cell_id,
        "passed": r.passed(),
        "failed": r.failed(),
        "skipped": r.skipped(),
        "elapsed_s": r.elapsed.as_secs_f64(),
        "checks": r.checks.iter().map(|c| serde_json::json!({
            "name": c.name,
            "outcome": match c.outcome {
                switchpush_cell::Outcome::Pass => "pass",
                switchpush_cell::Outcome::Fail => "fail",
                switchpush_cell::Outcome::Skipped => "skipped",
            },
            "message": c.message,
        })).collect::<Vec<_>>(),
    })
}

pub fn report_table(r: &CheckReport) -> String {
    let width = r.checks.iter().map(|c| c.name.len()).max().unwrap_or(5).max(5);
    let mut out = format!("cell {}: {:<width$}  {:<7}  message\n", r.cell_id, "check", "result");
    for c in &r.checks {
        out += &format!(
            "{:<pad$}{:<width$}  {:<7}  {}\n",
            "",
            c.name,
            c.outcome.as_str(),
            c.message,
            pad = r.cell_id.len() + 7
        );
    }
    out += &format!(
        "{} passed, {} failed, {} skipped in {:.1} s\n",
        r.passed(),
        r.failed(),
        r.skipped(),
        r.elapsed.as_secs_f64()
    );
    out
}
