//! The handle to a running simulated cell: its snapshot, fault injection,
//! resets, and stopping it.

use super::{CellSnapshot, KILL, RUN, Request, STOP, Shared};
use crate::error::SimError;
use crate::msg::{CellDescription, CellReset};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use switchpush_cell::CellKeys;

/// A running simulated cell. Dropping it stops the cell ([`Self::stop`]).
pub struct SimCellHandle {
    pub(super) shared: Arc<Shared>,
    pub(super) thread: Option<JoinHandle<()>>,
    pub(super) keys: CellKeys,
    pub(super) description: CellDescription,
    pub(super) requests: mpsc::Sender<Request>,
}

impl SimCellHandle {
    /// The description the cell publishes.
    pub fn description(&self) -> &CellDescription {
        &self.description
    }

    /// The cell's key expressions.
    pub fn keys(&self) -> &CellKeys {
        &self.keys
    }

    /// The latest state of the simulation.
    pub fn snapshot(&self) -> CellSnapshot {
        self.shared
            .snapshot
            .lock()
            .map(|s| s.clone())
            .unwrap_or_else(|e| e.into_inner().clone())
    }

    /// The object's true pose (x, y, θ) of {B} in {W}, for tests.
    pub fn true_pose(&self) -> [f64; 3] {
        self.snapshot().object
    }

    /// Whether the physics thread still runs.
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Polls the snapshot (every 2 ms) until `pred` holds or `timeout`
    /// passes.
    pub fn wait_for(&self, timeout: Duration, pred: impl Fn(&CellSnapshot) -> bool) -> Option<CellSnapshot> {
        let end = Instant::now() + timeout;
        loop {
            let s = self.snapshot();
            if pred(&s) {
                return Some(s);
            }
            if Instant::now() >= end || !self.is_running() {
                return None;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Applies a reset directly (as if received on the sim/reset key).
    pub fn reset(&self, reset: CellReset) -> Result<(), SimError> {
        self.request(Request::Reset(reset))
    }

    /// Fault injection: `Some(reason)` puts the cell in FAULT (it stops,
    /// its heartbeat reports FAULT with `reason`, it rejects every motion
    /// command); `None` clears the fault (the cell is then HALTED). A
    /// reset also clears it.
    pub fn set_fault(&self, fault: Option<String>) -> Result<(), SimError> {
        self.request(Request::Fault(fault))
    }

    /// Fault injection: stops (or resumes) publishing mocap samples, as
    /// when tracking is lost; measurements go on, so seq numbers jump.
    pub fn set_mocap_paused(&self, paused: bool) {
        self.shared.mocap_paused.store(paused, Ordering::SeqCst);
    }

    /// Fault injection: stops (or resumes) publishing heartbeats, all else
    /// going on.
    pub fn set_heartbeat_paused(&self, paused: bool) {
        self.shared.heartbeat_paused.store(paused, Ordering::SeqCst);
    }

    fn request(&self, r: Request) -> Result<(), SimError> {
        self.requests
            .send(r)
            .map_err(|_| SimError::Thread("the cell is not running".into()))
    }

    /// Stops the cell gracefully: halts the pusher, publishes a last
    /// heartbeat (HALTED, "cell stopped") and undeclares everything.
    pub fn stop(mut self) -> Result<(), SimError> {
        self.shutdown(STOP)
    }

    /// Stops the cell abruptly, like a killed process: nothing more is
    /// published, not even a last heartbeat.
    pub fn kill(mut self) {
        let _ = self.shutdown(KILL);
    }

    fn shutdown(&mut self, how: u8) -> Result<(), SimError> {
        let _ = self
            .shared
            .state
            .compare_exchange(RUN, how, Ordering::SeqCst, Ordering::SeqCst);
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| SimError::Thread("the physics thread panicked".into())),
            None => Ok(()),
        }
    }
}

impl Drop for SimCellHandle {
    fn drop(&mut self) {
        let _ = self.shutdown(STOP);
    }
}
