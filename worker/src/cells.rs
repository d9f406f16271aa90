//! The cells this worker sees: a worker with live episodes listens to
//! every cell's description, heartbeat, mocap and pusher state on zenoh,
//! and tells the server what it sees 20 times a second
//! (`WorkerService.ReportCells`), so the dashboard can show each cell
//! live with no zenoh link of its own. A cell an operator asked to HALT on
//! the dashboard comes back in the answer, and gets a HALT from here at
//! once (a HALT is obeyed from anyone, docs/cell-protocol.md §6).

use crate::Ctx;
use serde_json::json;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use switchpush_cell::msg::{
    CellDescription, CommandMode, HaltCause, Heartbeat, MocapSample, PusherCommand, PusherState,
};
use switchpush_cell::{CellKeys, decode, encode};
use switchpush_proto::v1 as pb;
use tokio::sync::watch;
use zenoh::Wait;

/// How often the cells are reported while any is seen (20 Hz, on a fixed
/// schedule: the dashboard draws a cell at least 10 times a second), and
/// while none is.
const REPORT_EVERY: Duration = Duration::from_millis(50);
const IDLE_REPORT_EVERY: Duration = Duration::from_secs(1);
/// A cell not heard for this long is no longer reported.
const FORGET_AFTER: Duration = Duration::from_secs(5);

/// What was last heard of one cell.
#[derive(Default)]
struct Heard {
    description: Option<CellDescription>,
    heartbeat: Option<Heartbeat>,
    mocap: Option<MocapSample>,
    pusher: Option<PusherState>,
    /// The last message of any kind, and the last heartbeat.
    at: Option<Instant>,
    heartbeat_at: Option<Instant>,
}

type Seen = Arc<Mutex<HashMap<String, Heard>>>;

fn lock(s: &Seen) -> std::sync::MutexGuard<'_, HashMap<String, Heard>> {
    s.lock().unwrap_or_else(|p| p.into_inner())
}

/// Files one sample under its cell (`switchpush/cells/{id}/{what}`);
/// anything that does not decode is dropped.
fn file(seen: &Seen, key: &str, bytes: &[u8]) {
    let Some(rest) = key
        .strip_prefix(switchpush_cell::keys::PREFIX)
        .and_then(|r| r.strip_prefix('/'))
    else {
        return;
    };
    let Some((id, what)) = rest.split_once('/') else {
        return;
    };
    if switchpush_cell::keys::validate_cell_id(id).is_err() {
        return;
    }
    let mut g = lock(seen);
    if g.len() >= 1024 && !g.contains_key(id) {
        return;
    }
    let h = g.entry(id.to_string()).or_default();
    let now = Instant::now();
    // Only what decodes counts as heard.
    let heard = match what {
        "description" => decode::<CellDescription>(bytes)
            .map(|m| h.description = Some(m))
            .is_ok(),
        "heartbeat" => decode::<Heartbeat>(bytes)
            .map(|m| {
                h.heartbeat = Some(m);
                h.heartbeat_at = Some(now);
            })
            .is_ok(),
        "mocap/object" => decode::<MocapSample>(bytes).map(|m| h.mocap = Some(m)).is_ok(),
        "pusher/state" => decode::<PusherState>(bytes).map(|m| h.pusher = Some(m)).is_ok(),
        _ => false,
    };
    if heard {
        h.at = Some(now);
    }
}

/// How long without a heartbeat before a cell is reported SILENT: three
/// of its heartbeat periods, at least a second.
fn silent_after(h: &Heard) -> Duration {
    let period = h
        .description
        .as_ref()
        .map(|d| d.heartbeat_period_s)
        .filter(|p| p.is_finite() && *p > 0.0)
        .unwrap_or(0.1);
    Duration::from_secs_f64((3.0 * period).clamp(1.0, 60.0))
}

/// At most `max` bytes of `s`, cut on a character boundary.
fn truncate(s: &str, max: usize) -> String {
    let mut end = s.len().min(max);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    s[..end].to_string()
}

fn description_json(d: &CellDescription) -> String {
    let w = d.workspace.unwrap_or_default();
    json!({
        "cell_id": d.cell_id, "protocol_version": d.protocol_version,
        "workspace": {"x_min": w.x_min, "x_max": w.x_max, "y_min": w.y_min, "y_max": w.y_max},
        "pusher_radius": d.pusher_radius, "can_lift": d.can_lift, "mocap_rate_hz": d.mocap_rate_hz,
        "max_speed": d.max_speed, "command_timeout_s": d.command_timeout_s, "object": d.object,
        "simulated": d.simulated, "heartbeat_period_s": d.heartbeat_period_s, "claim_ttl_s": d.claim_ttl_s,
    })
    .to_string()
}

/// The report of what is heard now (forgetting cells gone quiet).
fn reports(seen: &Seen) -> Vec<pb::CellReport> {
    let mut g = lock(seen);
    g.retain(|_, h| h.at.is_some_and(|t| t.elapsed() < FORGET_AFTER));
    let mut out: Vec<pb::CellReport> = g
        .iter()
        .map(|(id, h)| {
            let silent = h.heartbeat_at.map(|t| t.elapsed()).filter(|e| *e > silent_after(h));
            let (status, reason, claimed_by) = match &h.heartbeat {
                Some(_) if silent.is_some() => (
                    "SILENT".to_string(),
                    format!(
                        "no heartbeat for {} ms (its last said {})",
                        silent.unwrap_or_default().as_millis(),
                        h.heartbeat
                            .as_ref()
                            .map(|hb| switchpush_cell::cell_status(hb.status)
                                .as_str_name()
                                .trim_start_matches("CELL_STATUS_"))
                            .unwrap_or("")
                    ),
                    String::new(),
                ),
                Some(hb) => {
                    let status = switchpush_cell::cell_status(hb.status);
                    let name = status.as_str_name().trim_start_matches("CELL_STATUS_").to_string();
                    let cause = switchpush_cell::halt_cause(hb.halt_cause);
                    let mut reason = hb.reason.clone();
                    if cause != HaltCause::Unspecified {
                        let c = cause.as_str_name().trim_start_matches("HALT_CAUSE_");
                        reason = if reason.is_empty() {
                            c.to_string()
                        } else {
                            format!("{c}: {reason}")
                        };
                    }
                    (name, reason, hb.claimed_by.clone())
                }
                None => ("UNKNOWN".to_string(), String::new(), String::new()),
            };
            pb::CellReport {
                cell_id: id.clone(),
                description_json: h
                    .description
                    .as_ref()
                    .map(description_json)
                    .filter(|j| j.len() <= 16_384)
                    .unwrap_or_default(),
                status,
                reason: truncate(&reason, 1000),
                heard_ms_ago: h
                    .heartbeat_at
                    .or(h.at)
                    .map_or(0, |t| t.elapsed().as_millis().min(u32::MAX as u128) as u32),
                claimed_by: truncate(&claimed_by, 250),
                object: h.mocap.as_ref().map(|m| pb::Pose {
                    x: m.x,
                    y: m.y,
                    theta: m.theta,
                }),
                pusher: h.pusher.as_ref().map(|p| pb::Vec2 { x: p.x, y: p.y }),
                pusher_lifted: h.pusher.as_ref().is_some_and(|p| p.lifted),
            }
        })
        .collect();
    out.sort_by(|a, b| a.cell_id.cmp(&b.cell_id));
    out.truncate(256);
    out
}

/// Publishes a HALT to a cell, as this worker's dashboard relay.
fn halt(session: &zenoh::Session, worker_id: &str, cell_id: &str) {
    let Ok(keys) = CellKeys::new(cell_id) else {
        return;
    };
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    let cmd = PusherCommand {
        // Microseconds since the epoch: increasing across restarts.
        seq: now.as_micros().min(u64::MAX as u128) as u64,
        mode: CommandMode::Halt as i32,
        controller: format!("{worker_id}/dashboard"),
        stamp: now.as_secs_f64(),
        ..Default::default()
    };
    match session
        .put(keys.command, encode(&cmd))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .priority(zenoh::qos::Priority::RealTime)
        .express(true)
        .wait()
    {
        Ok(()) => tracing::warn!(cell = %cell_id, "HALT sent, as an operator asked on the dashboard"),
        Err(e) => tracing::error!(cell = %cell_id, "could not send the dashboard's HALT: {e}"),
    }
}

/// Listens to every cell and reports them until `stop`; a zenoh session
/// that cannot be opened is retried every 10 s (saying why once).
pub(crate) async fn watch_cells(ctx: Arc<Ctx>, mut stop: watch::Receiver<bool>) {
    let mut warned = false;
    let session = loop {
        match ctx.config.zenoh.open().await {
            Ok(s) => break s,
            Err(e) => {
                if !warned {
                    tracing::warn!("cells are not reported to the dashboard: opening zenoh: {e} (retrying every 10 s)");
                    warned = true;
                }
                if crate::nap(Duration::from_secs(10), &mut stop).await {
                    return;
                }
            }
        }
    };
    let seen: Seen = Arc::default();
    let filed = seen.clone();
    let subscriber = session
        .declare_subscriber(format!("{}/**", switchpush_cell::keys::PREFIX))
        .callback(move |s| file(&filed, s.key_expr().as_str(), &s.payload().to_bytes()))
        .await;
    let _subscriber = match subscriber {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!("cells are not reported to the dashboard: subscribing: {e}");
            return;
        }
    };
    let mut client = ctx.worker.clone();
    let mut failing = false;
    let mut next = tokio::time::Instant::now();
    loop {
        let cells = reports(&seen);
        let every = if cells.is_empty() {
            IDLE_REPORT_EVERY
        } else {
            REPORT_EVERY
        };
        let req = pb::ReportCellsRequest {
            worker_id: ctx.config.worker_id.clone(),
            cells,
        };
        match client.report_cells(req).await {
            Ok(r) => {
                failing = false;
                for cell in r.into_inner().halt_cells {
                    halt(&session, &ctx.config.worker_id, &cell);
                }
            }
            Err(e) if !failing => {
                tracing::warn!("reporting cells: {}", e.message());
                failing = true;
            }
            Err(_) => {}
        }
        // A fixed rate, whatever the report's round trip took.
        next += every;
        let now = tokio::time::Instant::now();
        if next < now {
            next = now;
        }
        if crate::nap(next - now, &mut stop).await {
            break;
        }
    }
    let _ = session.close().await;
}
