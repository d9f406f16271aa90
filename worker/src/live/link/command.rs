//! The commands the controller sends: checked motion commands, their
//! keepalives, and HALT (with the abort that goes with it).

use super::CellLink;
use std::time::Instant;
use switchpush_cell::msg::{CommandMode, PusherCommand};
use switchpush_cell::{check_command, encode};
use switchpush_core::plant::PlantError;
use zenoh::Wait;

impl CellLink {
    /// Halts the pusher (best effort: the cell also halts by itself when
    /// commands stop) and returns the abort.
    pub(crate) fn abort(&mut self, reason: String) -> PlantError {
        self.halt();
        tracing::warn!(cell = %self.keys.cell_id, "episode aborted: {reason}");
        PlantError::Aborted(reason)
    }

    /// Publishes HALT.
    pub fn halt(&mut self) {
        self.active = None;
        self.awaiting = None;
        let cmd = self.command(CommandMode::Halt, 0.0, 0.0, 0.0);
        self.our_halt = cmd.seq;
        if let Err(e) = self.publisher.put(encode(&cmd)).wait() {
            tracing::error!(cell = %self.keys.cell_id, "could not publish HALT: {e}");
        }
    }

    fn command(&mut self, mode: CommandMode, x: f64, y: f64, speed: f64) -> PusherCommand {
        self.seq += 1;
        PusherCommand {
            seq: self.seq,
            mode: mode as i32,
            x,
            y,
            speed,
            controller: self.name.clone(),
            stamp: 0.0,
        }
    }

    /// Whether (x, y) is a target the cell accepts: inside the workspace,
    /// which bounds the pusher centre (docs/cell-protocol.md §5).
    pub(crate) fn in_workspace(&self, x: f64, y: f64) -> bool {
        let w = self.description.workspace.unwrap_or_default();
        x.is_finite() && y.is_finite() && x >= w.x_min && x <= w.x_max && y >= w.y_min && y <= w.y_max
    }

    /// Checks and publishes a motion command (the wait that follows tracks
    /// its outcome). One whose target is outside the workspace is never
    /// published: the link halts and aborts instead. Speed is clamped to
    /// the cell's limit.
    pub(crate) fn send(&mut self, mode: CommandMode, x: f64, y: f64, speed: f64) -> Result<u64, PlantError> {
        let d = &self.description;
        let speed = speed.min(d.max_speed);
        let planar = matches!(mode, CommandMode::MoveTo | CommandMode::PushStep);
        if planar && !self.in_workspace(x, y) {
            let w = d.workspace.unwrap_or_default();
            return Err(self.abort(format!(
                "safety: refused to send {} to ({x:.4}, {y:.4}), outside the workspace x [{}, {}], y [{}, {}]",
                mode.as_str_name(),
                w.x_min,
                w.x_max,
                w.y_min,
                w.y_max
            )));
        }
        let cmd = self.command(mode, x, y, speed);
        if let Err(e) = check_command(&cmd, &self.description) {
            return Err(self.abort(format!("safety: refused to send {}: {e}", mode.as_str_name())));
        }
        let seq = cmd.seq;
        tracing::debug!(cell = %self.keys.cell_id, seq, mode = mode.as_str_name(), x, y, speed, "command");
        let before = Instant::now();
        self.publisher
            .put(encode(&cmd))
            .wait()
            .map_err(|e| self.abort(format!("zenoh: {e}")))?;
        let now = Instant::now();
        // The control loop's latency: a push step computed on the sample
        // the last measurement returned. (Relocation commands follow the
        // selector's decision, not a fresh sample; they are not counted.)
        if let Some(arrival) = self.pending_latency.take()
            && mode == CommandMode::PushStep
        {
            self.latencies.push(now - arrival);
            let measured = self.measured_at.unwrap_or(arrival).max(arrival);
            self.latency_parts.push([
                measured - arrival,
                before.saturating_duration_since(measured),
                now - before,
            ]);
        }
        self.active = Some((cmd, now));
        self.awaiting = Some((seq, mode));
        self.holding = None;
        Ok(seq)
    }

    /// Re-sends the command in force with a new seq (a keepalive).
    pub(super) fn keepalive(&mut self) -> Result<(), PlantError> {
        let Some((cmd, _)) = self.active.clone() else {
            return Ok(());
        };
        let mut again = self.command(CommandMode::Halt, 0.0, 0.0, 0.0);
        again.mode = cmd.mode;
        again.x = cmd.x;
        again.y = cmd.y;
        again.speed = cmd.speed;
        self.publisher
            .put(encode(&again))
            .wait()
            .map_err(|e| self.abort(format!("zenoh: {e}")))?;
        self.active = Some((cmd, Instant::now()));
        Ok(())
    }

    /// The motion command we wait on is over (completed or given up).
    pub(crate) fn settle_command(&mut self) {
        self.active = None;
        self.awaiting = None;
    }
}
