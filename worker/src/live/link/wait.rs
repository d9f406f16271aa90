//! The bounded waits of the live loop, and what they check while they
//! wait: cancels, faults, foreign halts, the claim, paused mocap or
//! heartbeats (hold and resume), and the cell's word on the command in
//! force.

use super::{CellLink, Event, Interrupt};
use std::sync::atomic::Ordering;
use std::sync::mpsc::RecvTimeoutError;
use std::time::{Duration, Instant};
use switchpush_cell::msg::{CellStatus, HaltCause, Heartbeat};
use switchpush_core::plant::PlantError;

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

impl CellLink {
    /// Processes events until `done` holds, keeping the cell alive and
    /// safe (module docs); gives up at `deadline`.
    pub(crate) fn wait_until(
        &mut self,
        deadline: Instant,
        mut done: impl FnMut(&CellLink) -> bool,
    ) -> Result<(), Interrupt> {
        let keepalive = Duration::from_secs_f64((self.description.command_timeout_s / 3.0).clamp(0.001, 60.0));
        loop {
            // Everything that arrived first: a thread that was not scheduled
            // for a while must not mistake queued samples for a pause.
            self.drain()?;
            let now = Instant::now();
            self.renew_claim(now);
            self.check_health(now)?;
            if let Some(reason) = self.check_command_outcome()? {
                return Err(Interrupt::Halted(reason));
            }
            if let Some(reason) = &self.holding
                && self.live_again(now)
            {
                let reason = reason.clone();
                self.holding = None;
                return Err(Interrupt::Halted(reason));
            }
            if self.holding.is_none() && done(self) {
                return Ok(());
            }
            if now >= deadline {
                return Err(Interrupt::Deadline);
            }
            if let Some((_, sent)) = &self.active
                && now - *sent >= keepalive
            {
                self.keepalive()?;
            }
            // Wake at least every 5 ms so a raised cancel flag and the
            // keepalive and hold limits are seen in time.
            let timeout = deadline.saturating_duration_since(now).min(Duration::from_millis(5));
            match self.rx.recv_timeout(timeout) {
                Ok(Event::Cancel(reason)) => {
                    return Err(Interrupt::Abort(self.abort(format!("cancelled: {reason}"))));
                }
                Ok(e) => self.absorb(e),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(Interrupt::Abort(self.abort("the link's channel closed".into())));
                }
            }
        }
    }

    /// Whether mocap and heartbeats flow again after a hold.
    fn live_again(&self, now: Instant) -> bool {
        let fresh = |at: Option<Instant>, limit: Duration| at.is_some_and(|at| now - at <= limit);
        fresh(self.mocap.back().map(|(_, at)| *at), self.config.stale_mocap)
            && fresh(self.heartbeat.as_ref().map(|(_, at)| *at), self.heartbeat_hold)
    }

    /// Drains waiting events without blocking and checks the cell's health.
    pub(crate) fn poll(&mut self) -> Result<(), PlantError> {
        self.drain()?;
        let now = Instant::now();
        self.renew_claim(now);
        self.check_health(now)
    }

    /// Takes in every event waiting in the channel, without blocking.
    fn drain(&mut self) -> Result<(), PlantError> {
        while let Ok(e) = self.rx.try_recv() {
            if let Event::Cancel(reason) = e {
                return Err(self.abort(format!("cancelled: {reason}")));
            }
            self.absorb(e);
        }
        Ok(())
    }

    /// Cancel, fault, and paused mocap or heartbeats: holds at the hold
    /// limits (halting a motion in force), aborts at the lost limits.
    fn check_health(&mut self, now: Instant) -> Result<(), PlantError> {
        if self.cancel_flag.as_ref().is_some_and(|f| f.load(Ordering::SeqCst)) {
            return Err(self.abort("cancelled: the task was cancelled or its worker stopped".into()));
        }
        if let Some((h, _)) = &self.heartbeat
            && h.status == CellStatus::Fault as i32
        {
            let reason = h.reason.clone();
            return Err(self.abort(format!("cell fault: {reason}")));
        }
        if std::mem::take(&mut self.foreign_halt) {
            let halted =
                |h: &Heartbeat| h.status == CellStatus::Halted as i32 && h.halt_cause == HaltCause::HaltCommand as i32;
            let why = self.reason_when(halted);
            return Err(self.abort(format!("halted by a HALT we did not send: {why}")));
        }
        if self.claimed.is_some()
            && let Some((h, _)) = &self.heartbeat
            && !h.claimed_by.is_empty()
            && h.claimed_by != self.name
        {
            let holder = h.claimed_by.clone();
            return Err(self.abort(format!(
                "lost the claim on the cell: it is claimed by {holder:?} (ours: {})",
                self.name
            )));
        }
        let gaps = [
            (
                "stale mocap: no sample",
                self.mocap.back().map(|(_, at)| *at),
                self.config.stale_mocap,
                self.config.mocap_lost,
            ),
            (
                "cell lost: no heartbeat",
                self.heartbeat.as_ref().map(|(_, at)| *at),
                self.heartbeat_hold,
                self.config.heartbeat_lost,
            ),
        ];
        for (what, at, hold, lost) in gaps {
            let Some(at) = at else {
                return Err(self.abort(format!("{what} at all")));
            };
            let gap = now.saturating_duration_since(at);
            if gap > lost {
                return Err(self.abort(format!(
                    "{what} for {:.0} ms (hold at {:.0} ms, abort at {:.0} ms)",
                    ms(gap),
                    ms(hold),
                    ms(lost)
                )));
            }
            if gap > hold && self.active.is_some() && self.holding.is_none() {
                let reason = format!("{what} for {:.0} ms (hold limit {:.0} ms)", ms(gap), ms(hold));
                tracing::warn!(cell = %self.keys.cell_id, "holding: {reason}");
                self.halt();
                self.holding = Some(reason);
            }
        }
        Ok(())
    }

    /// The cell's word on the motion command we wait for: `Some(reason)`
    /// when its own command timeout halted it (recoverable); an abort when
    /// it rejected our command or halted for a reason we did not give.
    ///
    /// The pusher state tells the outcome, the heartbeat carries the
    /// reason, and the two travel on different keys (§12: zenoh does not
    /// order them), so the reason is taken from the first heartbeat that
    /// reports the same outcome (the same halt cause), waited for up to the
    /// heartbeat hold limit. The cell has halted itself already; our HALT
    /// (in the abort) goes after, since it replaces the cell's reason.
    fn check_command_outcome(&mut self) -> Result<Option<String>, PlantError> {
        let (Some((seq, mode)), Some((p, _))) = (self.awaiting, &self.pusher) else {
            return Ok(None);
        };
        let (rejected, accepted) = (p.rejected_seq, p.last_command_seq);
        if let Some((h, _)) = &self.heartbeat
            && h.refused_controller == self.name
            && h.refused_seq >= seq
        {
            let reason = format!(
                "cell refused command seq {} ({}): {}",
                h.refused_seq,
                mode.as_str_name(),
                h.refused_reason
            );
            return Err(self.abort(reason));
        }
        if rejected >= seq {
            let why = self.reason_when(|h| h.rejected_seq >= seq && h.halt_cause == HaltCause::Rejected as i32);
            let reason = format!("cell rejected command seq {rejected} ({}): {why}", mode.as_str_name());
            return Err(self.abort(reason));
        }
        if accepted < seq || self.status() != CellStatus::Halted {
            return Ok(None);
        }
        let cause = self.halt_cause() as i32;
        let halted = move |h: &Heartbeat| h.status == CellStatus::Halted as i32 && h.halt_cause == cause;
        if cause == HaltCause::CommandTimeout as i32 {
            self.settle_command();
            let why = self.reason_when(halted);
            let reason = format!("the cell's command timeout halted {}: {why}", mode.as_str_name());
            tracing::warn!(cell = %self.keys.cell_id, "{reason}");
            return Ok(Some(reason));
        }
        let why = self.reason_when(halted);
        let reason = format!("halted by the cell during {}: {why}", mode.as_str_name());
        Err(self.abort(reason))
    }

    /// The reason in the latest heartbeat that `reports` the outcome the
    /// pusher state showed, waiting for one up to the heartbeat hold limit;
    /// "(the cell gave no reason)" when none comes or its reason is empty.
    fn reason_when(&mut self, reports: impl Fn(&Heartbeat) -> bool) -> String {
        let deadline = Instant::now() + self.heartbeat_hold;
        let told = |link: &CellLink| link.heartbeat.as_ref().is_some_and(|(h, _)| reports(h));
        while !told(self) {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            match self.rx.recv_timeout(left) {
                // A cancel now changes nothing: the episode ends anyway.
                Ok(Event::Cancel(_)) => {}
                Ok(e) => self.absorb(e),
                Err(_) => break,
            }
        }
        self.heartbeat
            .as_ref()
            .filter(|(h, _)| reports(h))
            .map(|(h, _)| h.reason.clone())
            .filter(|r| !r.is_empty())
            .unwrap_or_else(|| "(the cell gave no reason)".into())
    }
}
