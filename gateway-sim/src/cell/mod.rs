//! A simulated cell on zenoh: the physics thread, its publications and
//! subscriptions, and the handle that controls it.
//!
//! - `config`: what a cell is ([`SimCellConfig`]) and the checks on it,
//!   placements included;
//! - `runner`: starting a cell ([`SimCell`]) and its physics thread;
//! - `handle`: the handle that controls a running cell ([`SimCellHandle`]);
//! - here: what the handle and the physics thread share (the
//!   [`CellSnapshot`], requests, the run state).

mod config;
mod handle;
mod runner;

pub use config::{DEFAULT_CLAIM_TTL_S, SimCellConfig, park_position};
pub use handle::SimCellHandle;
pub use runner::SimCell;

use crate::msg::{CellReset, CellStatus};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU8};

/// How far the simulation may fall behind the wall clock (s) before it
/// gives up catching up and re-anchors (counted in `overruns`).
pub const MAX_LAG_S: f64 = 0.2;

/// What a cell is doing, as its physics thread last saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct CellSnapshot {
    /// Simulated time (s), the cell's clock and the stamps' time base.
    pub time: f64,
    /// The object's true pose (x, y, θ), without mocap noise or latency.
    pub object: [f64; 3],
    /// The pusher's centre (x, y, z) in {W}.
    pub pusher: [f64; 3],
    pub lifted: bool,
    pub moving: bool,
    pub touching: bool,
    pub status: CellStatus,
    pub reason: String,
    pub last_command_seq: u64,
    /// The controller holding the claim (revision 3), if any.
    pub claimed_by: Option<String>,
    /// Physics steps taken.
    pub steps: u64,
    /// Times the physics fell more than [`MAX_LAG_S`] behind the wall clock.
    pub overruns: u64,
    /// Mean wall time of one physics step (µs).
    pub mean_step_us: f64,
    pub commands_accepted: u64,
    pub commands_ignored: u64,
    pub commands_rejected: u64,
    /// Commands refused because another controller held the claim.
    pub commands_refused: u64,
    /// Claims granted (new or renewed), refused, released.
    pub claims_granted: u64,
    pub claims_refused: u64,
    pub claims_released: u64,
    /// Payloads that did not decode (commands or resets), dropped.
    pub payloads_dropped: u64,
    pub resets: u64,
    /// Resets refused (bad placement), reported in the heartbeat.
    pub resets_rejected: u64,
    /// Publications zenoh refused.
    pub publish_failures: u64,
    pub mocap_measured: u64,
    pub mocap_dropped: u64,
    /// Whether the physics thread is still running.
    pub running: bool,
}

/// Requests from the handle to the physics thread.
enum Request {
    Reset(CellReset),
    Fault(Option<String>),
}

const RUN: u8 = 0;
const STOP: u8 = 1;
const KILL: u8 = 2;

struct Shared {
    state: AtomicU8,
    mocap_paused: AtomicBool,
    heartbeat_paused: AtomicBool,
    snapshot: Mutex<CellSnapshot>,
}
