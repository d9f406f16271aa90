//! One cell as a controller sees it (docs/cell-protocol.md, revision 2):
//! the subscriptions, the commands, and every wait of the live loop.
//!
//! zenoh's callbacks feed one channel, each message stamped with its
//! arrival; the link's owner (one OS thread per cell) drains it while it
//! waits. Every wait is bounded and, while it waits, the link
//!
//! - re-sends the command in force every `command_timeout_s / 3`
//!   (keepalive), LIFT and LOWER included;
//! - **holds** (publishes HALT) when mocap or heartbeats pause for their
//!   hold limit, and **resumes** when they come back: the interrupted
//!   motion ends as [`Interrupt::Halted`], which the plant recovers from;
//!   only a pause past the lost limit aborts;
//! - follows the cell's word on the command it waits for (PusherState:
//!   `last_command_seq`, `moving`, `status`, `halt_cause`, `rejected_seq`,
//!   `height`): completion ends the wait, the cell's own command timeout is
//!   recoverable, a rejection of our command or a halt we did not ask for
//!   aborts with the cell's reason;
//! - on a cell with exclusive control (revision 3, `claim_ttl_s > 0`),
//!   renews its claim every `claim_ttl_s / 4`, and aborts if the cell
//!   refuses one of its commands or names another holder. The claim is
//!   taken when the link opens (waiting up to the connect timeout for a
//!   claim held by someone else to be released or to lapse) and released
//!   when the link is dropped.
//!
//! Each link has its own controller name, `{LiveConfig::controller}#{pid}.{n}`,
//! so that two controllers of the same configuration (two live slots of a
//! worker, two `switchpush live` processes) never share a claim.

//!
//! The link is split by concern:
//!
//! - `open`: subscribing to the cell, and waiting for it when the link
//!   opens;
//! - `claim`: exclusive control (revision 3): taking, renewing and
//!   releasing the claim;
//! - `command`: the commands the controller sends (motions, keepalives,
//!   HALT);
//! - `wait`: the bounded waits, and the health and command-outcome checks
//!   they make;
//! - `state`: taking events in, and what they say about the cell.

mod claim;
mod command;
mod open;
mod state;
mod wait;

use super::{LiveConfig, LiveError};
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::sync::mpsc::{Receiver, Sender};
use std::time::{Duration, Instant};
use switchpush_cell::CellKeys;
use switchpush_cell::msg::{CellDescription, CommandMode, Heartbeat, MocapSample, PusherCommand, PusherState};
use switchpush_core::geometry::Pose;
use switchpush_core::plant::PlantError;

pub(crate) enum Event {
    Description(CellDescription),
    Heartbeat(Heartbeat, Instant),
    Mocap(MocapSample, Instant),
    Pusher(PusherState, Instant),
    Cancel(String),
}

/// Cancels a live episode from another thread: the pusher halts and the
/// episode ends aborted with the given reason.
#[derive(Clone)]
pub struct CancelHandle(Sender<Event>);

impl CancelHandle {
    pub fn cancel(&self, reason: &str) {
        // The episode may already be over; then there is nothing to cancel.
        let _ = self.0.send(Event::Cancel(reason.to_string()));
    }
}

/// Why a wait ended before its condition held.
#[derive(Debug)]
pub(crate) enum Interrupt {
    /// The episode cannot go on; the pusher has been halted.
    Abort(PlantError),
    /// The motion in force was halted — by us, holding on paused mocap or
    /// heartbeats, or by the cell's own command timeout — and the cell is
    /// live again: recoverable.
    Halted(String),
    /// The wait's deadline passed (the caller says what that means).
    Deadline,
}

impl From<PlantError> for Interrupt {
    fn from(e: PlantError) -> Self {
        Interrupt::Abort(e)
    }
}

/// How many recent mocap samples the link keeps (for filtered estimates).
const HISTORY: usize = 64;

/// One cell, as a controller sees it.
pub struct CellLink {
    pub(crate) keys: CellKeys,
    pub(crate) config: LiveConfig,
    pub(crate) description: CellDescription,
    rx: Receiver<Event>,
    tx: Sender<Event>,
    publisher: zenoh::pubsub::Publisher<'static>,
    claim_publisher: zenoh::pubsub::Publisher<'static>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// Our `controller` string: the configured name made unique.
    name: String,
    /// Whether we hold (or renew) a claim on the cell, and when we last
    /// sent it.
    claimed: Option<Instant>,
    /// The seq of our last HALT: a cell halted by it reports it as its
    /// `last_command_seq` ...
    our_halt: u64,
    /// ... and whether the cell went HALTED by a HALT we did not send (a
    /// second controller's, or an operator's): the episode aborts, even
    /// between two of our commands.
    foreign_halt: bool,
    seq: u64,
    /// Recent mocap samples, oldest first, with their arrival.
    pub(crate) mocap: VecDeque<(MocapSample, Instant)>,
    pub(crate) pusher: Option<(PusherState, Instant)>,
    heartbeat: Option<(Heartbeat, Instant)>,
    /// The motion command in force, for keepalives, and when it was last sent.
    active: Option<(PusherCommand, Instant)>,
    /// The seq of the motion command whose outcome a wait is following.
    awaiting: Option<(u64, CommandMode)>,
    /// Why we hold (the pusher halted by us on paused mocap or heartbeats).
    holding: Option<String>,
    /// Arrival of the sample the next command is computed on.
    pub(crate) pending_latency: Option<Instant>,
    /// When the last measurement was taken (for the latency breakdown).
    pub(crate) measured_at: Option<Instant>,
    /// The seq of the sample the last measurement returned.
    pub(crate) last_measured_seq: Option<u64>,
    latencies: Vec<Duration>,
    latency_parts: Vec<[Duration; 3]>,
    heartbeat_hold: Duration,
    /// Set from elsewhere (the worker's supervisor) to cancel.
    cancel_flag: Option<Arc<AtomicBool>>,
    /// Every recovered interruption, for the episode's record.
    pub(crate) recoveries: Vec<String>,
}

impl CellLink {
    fn cell_error(&self, message: String) -> LiveError {
        LiveError::Cell {
            cell: self.keys.cell_id.clone(),
            message,
        }
    }

    /// Our name in the commands' `controller` field and in our claim.
    pub fn controller_name(&self) -> &str {
        &self.name
    }

    pub fn description(&self) -> &CellDescription {
        &self.description
    }

    pub fn cancel_handle(&self) -> CancelHandle {
        CancelHandle(self.tx.clone())
    }

    /// A flag that cancels the episode when raised (checked at least every
    /// 5 ms while the link waits).
    pub fn set_cancel_flag(&mut self, flag: Arc<AtomicBool>) {
        self.cancel_flag = Some(flag);
    }

    /// The latest mocap pose of the object.
    pub fn latest_pose(&self) -> Pose {
        self.pose()
    }

    /// Sample arrival → command publication, for every command computed on
    /// a fresh sample.
    pub fn latencies(&self) -> &[Duration] {
        &self.latencies
    }

    /// The latencies split in three: sample arrival → measurement taken
    /// (queueing and wake-up), measurement → publish (the MPC step),
    /// the publish call itself.
    pub fn latency_parts(&self) -> &[[Duration; 3]] {
        &self.latency_parts
    }
}

impl Drop for CellLink {
    fn drop(&mut self) {
        self.release();
    }
}
