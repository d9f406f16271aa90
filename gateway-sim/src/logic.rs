//! The command state machine of a cell, as cell.proto (revision 2)
//! specifies it, without physics or networking: which command is accepted,
//! ignored or rejected, where the pusher's reference goes next, when a
//! motion is complete, how high the pusher is, and when the cell halts by
//! itself (and why). [`Quirks`] are deliberate violations of the protocol,
//! one at a time, for testing conformance checkers (`switchpush cell-check`).

use crate::msg::{CellClaim, CellDescription, CellStatus, CommandMode, HaltCause, PusherCommand, PusherHeight};

/// Deliberate violations of the cell protocol, all off by default. Each is
/// a single deviation, so that a conformance checker can be shown to name
/// it (gateway-sim/tests/cell_check.rs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Quirks {
    /// Never halts by itself: no command timeout.
    pub no_command_timeout: bool,
    /// Counts the command timeout from the last *received* command: an
    /// ignored duplicate restarts it.
    pub timeout_counts_ignored: bool,
    /// Accepts (and executes) targets outside the workspace.
    pub accept_outside_workspace: bool,
    /// Accepts (and executes) speeds above `max_speed`.
    pub ignore_speed_limit: bool,
    /// Reports `height = UNSPECIFIED` always (like a revision 1 cell).
    pub height_unreported: bool,
    /// A LOWER halted part-way reports `height = LOWERED` instead of BETWEEN.
    pub halted_lower_reports_lowered: bool,
    /// Executes a command whose seq is not greater than the last accepted one.
    pub accept_duplicate_seq: bool,
    /// Reports `halt_cause = UNSPECIFIED` always.
    pub halt_cause_unreported: bool,
    /// Publishes heartbeats at a quarter of the advertised rate.
    pub slow_heartbeat: bool,
    /// A CellReset leaves `last_command_seq` as it was.
    pub keep_seq_on_reset: bool,
    /// Executes motion commands from any controller, whoever holds the
    /// claim (exclusive control not enforced; claims still reported).
    pub ignore_claims: bool,
}

impl Quirks {
    /// Every quirk alone, by the name of its field.
    pub fn each() -> Vec<(&'static str, Quirks)> {
        let one = |f: fn(&mut Quirks)| {
            let mut q = Quirks::default();
            f(&mut q);
            q
        };
        vec![
            ("no_command_timeout", one(|q| q.no_command_timeout = true)),
            ("timeout_counts_ignored", one(|q| q.timeout_counts_ignored = true)),
            ("accept_outside_workspace", one(|q| q.accept_outside_workspace = true)),
            ("ignore_speed_limit", one(|q| q.ignore_speed_limit = true)),
            ("height_unreported", one(|q| q.height_unreported = true)),
            (
                "halted_lower_reports_lowered",
                one(|q| q.halted_lower_reports_lowered = true),
            ),
            ("accept_duplicate_seq", one(|q| q.accept_duplicate_seq = true)),
            ("halt_cause_unreported", one(|q| q.halt_cause_unreported = true)),
            ("slow_heartbeat", one(|q| q.slow_heartbeat = true)),
            ("keep_seq_on_reset", one(|q| q.keep_seq_on_reset = true)),
            ("ignore_claims", one(|q| q.ignore_claims = true)),
        ]
    }
}

/// What a cell did with a command.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Executed (or already satisfied).
    Accepted,
    /// Not a HALT and its seq is not greater than the last accepted one in
    /// this controller session: a duplicate or a reordered message.
    Ignored,
    /// Not executed; the cell halted and reports the reason.
    Rejected(String),
    /// Revision 3: not executed because another controller holds the
    /// claim; nothing else changes (the cell does not halt), the heartbeat
    /// reports the refusal.
    Refused(String),
}

/// What a cell did with a [`CellClaim`].
#[derive(Debug, Clone, PartialEq)]
pub enum ClaimVerdict {
    /// The sender holds the claim (new, or renewed).
    Granted,
    /// The holder gave the claim up.
    Released,
    /// A release from a controller that does not hold the claim, or a
    /// claim on a cell without claims: nothing happens.
    Ignored,
    /// Another controller holds the claim.
    Refused(String),
}

/// The last refusal (revision 3): who, which seq (0 for a claim), why.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Refusal {
    pub controller: String,
    pub seq: u64,
    pub reason: String,
}

/// What the cell reports in its heartbeat and pusher state.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub status: CellStatus,
    /// Why HALTED or FAULT, empty otherwise.
    pub reason: String,
    pub halt_cause: HaltCause,
    pub rejected_seq: u64,
    pub height: PusherHeight,
    pub lifted: bool,
    pub moving: bool,
    pub last_command_seq: u64,
    /// Revision 3: the holder of the claim (empty if none) ...
    pub claimed_by: String,
    /// ... and how long it lasts unless renewed (s; 0 if none).
    pub claim_remaining_s: f64,
    /// The last refusal (empty if none since start or reset).
    pub refused: Refusal,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    /// Straight line to `target` at `speed` (m/s); `at` is the reference,
    /// which started at the measured pusher position at acceptance.
    Line { target: [f64; 3], speed: f64, at: [f64; 3] },
    /// Vertical, to height `z`, from the reference `at` (which started at
    /// the measured position at acceptance).
    Vertical { z: f64, up: bool, at: [f64; 3] },
}

/// A motion is complete when the measured centre is this close to its
/// target (m) ...
pub const ARRIVAL_TOLERANCE: f64 = 1e-3;
/// ... and slower than this (m/s).
pub const STILL_SPEED: f64 = 5e-3;

/// The cell's command state.
#[derive(Debug, Clone)]
pub struct CellLogic {
    desc: CellDescription,
    /// The description the commands are checked against (the quirks may
    /// widen the workspace or the speed limit).
    checked_against: CellDescription,
    quirks: Quirks,
    lowered_z: f64,
    lifted_z: f64,
    lift_speed: f64,
    motion: Option<Motion>,
    /// How high the pusher is; None until first observed (start, reset).
    height: Option<PusherHeight>,
    /// Whether the last vertical motion went up.
    last_vertical_up: Option<bool>,
    /// Where a still pusher is held; None: where it is next measured.
    hold: Option<[f64; 3]>,
    /// The measured position at the previous step, for the speed.
    last_p: Option<[f64; 3]>,
    /// Halted while moving and not yet still.
    settling: bool,
    status: CellStatus,
    reason: String,
    halt_cause: HaltCause,
    last_seq: u64,
    rejected_seq: u64,
    session_controller: Option<String>,
    /// Sim time of the last accepted command (for the command timeout).
    last_accepted: f64,
    /// Sim time of the last command received, whatever happened to it.
    last_received: f64,
    /// An injected fault: status FAULT with this reason until cleared.
    fault: Option<String>,
    /// Revision 3: the controller holding the claim, and when it lapses
    /// (sim time).
    claim: Option<(String, f64)>,
    refused: Refusal,
    /// The latest sim time seen (for the claim's remaining time).
    now: f64,
}

fn dist3(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

impl CellLogic {
    pub fn new(desc: &CellDescription, lowered_z: f64, lifted_z: f64, lift_speed: f64) -> CellLogic {
        CellLogic {
            desc: desc.clone(),
            checked_against: desc.clone(),
            quirks: Quirks::default(),
            lowered_z,
            lifted_z,
            lift_speed,
            motion: None,
            height: None,
            last_vertical_up: None,
            hold: None,
            last_p: None,
            settling: false,
            status: CellStatus::Ready,
            reason: String::new(),
            halt_cause: HaltCause::Unspecified,
            last_seq: 0,
            rejected_seq: 0,
            session_controller: None,
            last_accepted: f64::NEG_INFINITY,
            last_received: f64::NEG_INFINITY,
            fault: None,
            claim: None,
            refused: Refusal::default(),
            now: 0.0,
        }
    }

    /// The same cell with deliberate protocol violations.
    pub fn with_quirks(mut self, quirks: Quirks) -> CellLogic {
        self.quirks = quirks;
        let mut d = self.desc.clone();
        if quirks.accept_outside_workspace
            && let Some(w) = d.workspace.as_mut()
        {
            (w.x_min, w.x_max, w.y_min, w.y_max) = (f64::MIN, f64::MAX, f64::MIN, f64::MAX);
        }
        if quirks.ignore_speed_limit {
            d.max_speed = f64::MAX;
        }
        self.checked_against = d;
        self
    }

    pub fn quirks(&self) -> Quirks {
        self.quirks
    }

    /// After a sim reset: still, READY, `last_command_seq = 0`,
    /// `rejected_seq = 0`, a fresh controller session; the height is read
    /// from the pusher's next position.
    pub fn reset(&mut self) {
        self.fault = None;
        self.motion = None;
        self.height = None;
        self.last_vertical_up = None;
        self.hold = None;
        self.last_p = None;
        self.settling = false;
        self.status = CellStatus::Ready;
        self.reason.clear();
        self.halt_cause = HaltCause::Unspecified;
        if !self.quirks.keep_seq_on_reset {
            self.last_seq = 0;
        }
        self.rejected_seq = 0;
        self.session_controller = None;
        self.claim = None;
        self.refused = Refusal::default();
    }

    /// Whether the cell serves one controller at a time (revision 3).
    pub fn claims(&self) -> bool {
        self.desc.claim_ttl_s > 0.0
    }

    /// The holder of a live claim at `now`.
    fn holder(&self, now: f64) -> Option<&str> {
        self.claim
            .as_ref()
            .filter(|(_, until)| now <= *until)
            .map(|(who, _)| who.as_str())
    }

    /// The holder of the claim and how long it lasts, as of the last tick.
    pub fn claim(&self) -> Option<(&str, f64)> {
        let now = self.now;
        self.holder(now).map(|who| {
            (
                who,
                self.claim.as_ref().map_or(0.0, |(_, until)| (until - now).max(0.0)),
            )
        })
    }

    /// The last refusal.
    pub fn refusal(&self) -> &Refusal {
        &self.refused
    }

    /// `who` holds the claim for `claim_ttl_s` from `now` (at least).
    fn hold_claim(&mut self, who: &str, now: f64) {
        let until = now + self.desc.claim_ttl_s;
        match &mut self.claim {
            Some((holder, u)) if holder == who => *u = u.max(until),
            _ => self.claim = Some((who.to_string(), until)),
        }
    }

    fn refuse(&mut self, controller: &str, seq: u64, reason: String) -> String {
        self.refused = Refusal {
            controller: controller.to_string(),
            seq,
            reason: reason.clone(),
        };
        reason
    }

    /// Why `who` may not command the cell now: another controller holds a
    /// live claim (None: it may).
    fn claimed_by_other(&self, who: &str, now: f64) -> Option<String> {
        if !self.claims() {
            return None;
        }
        let holder = self.holder(now)?;
        (holder != who).then(|| {
            let left = self.claim.as_ref().map_or(0.0, |(_, u)| (u - now).max(0.0));
            format!("the cell is claimed by {holder:?} ({left:.1} s left unless renewed)")
        })
    }

    /// Handles a (validated) claim at sim time `now` (revision 3, §6.4).
    pub fn on_claim(&mut self, claim: &CellClaim, now: f64) -> ClaimVerdict {
        self.now = self.now.max(now);
        if !self.claims() {
            return ClaimVerdict::Ignored;
        }
        let holder = self.holder(now).map(str::to_string);
        if claim.release {
            return if holder.as_deref() == Some(claim.controller.as_str()) {
                self.claim = None;
                ClaimVerdict::Released
            } else {
                ClaimVerdict::Ignored
            };
        }
        match self.claimed_by_other(&claim.controller, now) {
            Some(why) => ClaimVerdict::Refused(self.refuse(&claim.controller, 0, format!("CellClaim: {why}"))),
            None => {
                self.hold_claim(&claim.controller, now);
                ClaimVerdict::Granted
            }
        }
    }

    /// How long without any command ends a controller session, so that a
    /// new controller may start its seq afresh (docs/cell-protocol.md).
    pub fn session_idle_s(&self) -> f64 {
        (3.0 * self.desc.command_timeout_s).max(1.0)
    }

    pub fn status(&self) -> CellStatus {
        if self.fault.is_some() {
            CellStatus::Fault
        } else {
            self.status
        }
    }

    pub fn reason(&self) -> &str {
        self.fault.as_deref().unwrap_or(&self.reason)
    }

    /// Why the cell is HALTED (UNSPECIFIED otherwise).
    pub fn halt_cause(&self) -> HaltCause {
        if self.status() == CellStatus::Halted {
            self.halt_cause
        } else {
            HaltCause::Unspecified
        }
    }

    /// The seq of the last rejected command (0 if none since start/reset).
    pub fn rejected_seq(&self) -> u64 {
        self.rejected_seq
    }

    /// Puts the cell in FAULT (stops, rejects every motion command) or,
    /// with None, clears the fault (the cell is then HALTED).
    pub fn set_fault(&mut self, fault: Option<String>) {
        match fault {
            Some(reason) => {
                self.stop_motion(None);
                self.fault = Some(reason);
            }
            None if self.fault.is_some() => {
                self.fault = None;
                self.halt_with(HaltCause::Other, "fault cleared".into());
            }
            None => {}
        }
    }

    pub fn last_command_seq(&self) -> u64 {
        self.last_seq
    }

    /// Whether a motion is being executed, or the pusher is still moving
    /// after a HALT.
    pub fn moving(&self) -> bool {
        self.motion.is_some() || self.settling
    }

    fn derived_height(&self, z: f64) -> PusherHeight {
        if !self.desc.can_lift || (z - self.lowered_z).abs() <= ARRIVAL_TOLERANCE {
            PusherHeight::Lowered
        } else if z >= self.lifted_z - ARRIVAL_TOLERANCE {
            PusherHeight::Lifted
        } else {
            PusherHeight::Between
        }
    }

    /// How high the pusher (at `z`) is: LOWERED, LIFTED or BETWEEN (a
    /// planar cell: always LOWERED).
    pub fn height(&self, z: f64) -> PusherHeight {
        if !self.desc.can_lift {
            return PusherHeight::Lowered;
        }
        self.height.unwrap_or_else(|| self.derived_height(z))
    }

    fn observe(&mut self, z: f64) {
        if self.height.is_none() {
            self.height = Some(self.derived_height(z));
        }
    }

    /// Whether the pusher at `z` is fully lifted clear (height LIFTED).
    pub fn is_lifted(&self, z: f64) -> bool {
        self.height(z) == PusherHeight::Lifted
    }

    /// Whether the pusher at `z` is fully down (height LOWERED).
    pub fn is_lowered(&self, z: f64) -> bool {
        self.height(z) == PusherHeight::Lowered
    }

    /// What the cell reports, the pusher being at height `z` (with the
    /// quirks' deviations).
    pub fn report(&self, z: f64) -> Report {
        let status = self.status();
        let height = self.height(z);
        let reported = if self.quirks.height_unreported {
            PusherHeight::Unspecified
        } else if self.quirks.halted_lower_reports_lowered
            && height == PusherHeight::Between
            && self.motion.is_none()
            && self.last_vertical_up == Some(false)
        {
            PusherHeight::Lowered
        } else {
            height
        };
        Report {
            status,
            reason: if matches!(status, CellStatus::Halted | CellStatus::Fault) {
                self.reason().to_string()
            } else {
                String::new()
            },
            halt_cause: if self.quirks.halt_cause_unreported {
                HaltCause::Unspecified
            } else {
                self.halt_cause()
            },
            rejected_seq: self.rejected_seq,
            height: reported,
            lifted: height == PusherHeight::Lifted,
            moving: self.moving(),
            last_command_seq: self.last_seq,
            claimed_by: self.claim().map(|(w, _)| w.to_string()).unwrap_or_default(),
            claim_remaining_s: self.claim().map_or(0.0, |(_, left)| left),
            refused: self.refused.clone(),
        }
    }

    /// Stops the motion; the pusher is held at `at` (None: where it is
    /// next measured).
    fn stop_motion(&mut self, at: Option<[f64; 3]>) {
        if self.motion.take().is_some() {
            self.settling = true;
        }
        self.hold = at;
    }

    /// Stops all motion and reports `reason`, with cause OTHER.
    pub fn halt(&mut self, reason: String) {
        self.halt_with(HaltCause::Other, reason);
    }

    /// Stops all motion: status HALTED with `cause` and `reason`.
    pub fn halt_with(&mut self, cause: HaltCause, reason: String) {
        self.stop_motion(None);
        self.status = CellStatus::Halted;
        self.halt_cause = cause;
        self.reason = reason;
    }

    /// Handles a decoded (not yet validated) command at sim time `now`,
    /// the pusher centre being (measured) at `pusher`.
    pub fn on_command(&mut self, cmd: &PusherCommand, now: f64, pusher: [f64; 3]) -> Verdict {
        self.observe(pusher[2]);
        self.now = self.now.max(now);
        let new_session = self.session_controller.as_deref() != Some(cmd.controller.as_str())
            || now - self.last_received > self.session_idle_s();
        self.last_received = now;
        let halt = cmd.mode == CommandMode::Halt as i32;
        // Revision 3: HALT from anyone; anything else only from the holder
        // of a live claim (or anyone on an unclaimed cell).
        let other = self.claimed_by_other(&cmd.controller, now);
        if !halt
            && let Some(why) = other.clone()
            && !self.quirks.ignore_claims
        {
            let reason = format!(
                "PusherCommand.controller: {why}; {:?} may only send HALT",
                cmd.controller
            );
            return Verdict::Refused(self.refuse(&cmd.controller, cmd.seq, reason));
        }
        // A HALT from a controller that does not hold the claim stops the
        // cell but leaves the holder's seq session alone.
        let from_holder = other.is_none();
        if let Some(fault) = &self.fault {
            // Nothing moves in FAULT; HALT is still "accepted".
            if halt {
                if from_holder {
                    self.last_seq = self.last_seq.max(cmd.seq);
                }
                return Verdict::Accepted;
            }
            let reason = format!("the cell is in FAULT: {fault}");
            self.rejected_seq = cmd.seq;
            return Verdict::Rejected(reason);
        }
        if halt {
            if from_holder {
                self.last_seq = self.last_seq.max(cmd.seq);
                if self.claims() && self.holder(now) == Some(cmd.controller.as_str()) {
                    self.hold_claim(&cmd.controller, now);
                }
            }
            self.last_accepted = now;
            let who = if cmd.controller.is_empty() {
                String::new()
            } else {
                format!(" from {}", cmd.controller)
            };
            self.halt_with(HaltCause::HaltCommand, format!("halted by HALT (seq {}{who})", cmd.seq));
            self.hold = Some(pusher);
            return Verdict::Accepted;
        }
        if !new_session && cmd.seq <= self.last_seq && !self.quirks.accept_duplicate_seq {
            if self.quirks.timeout_counts_ignored {
                self.last_accepted = now;
            }
            return Verdict::Ignored;
        }
        match self.plan(cmd, pusher) {
            Err(reason) => {
                self.halt_with(
                    HaltCause::Rejected,
                    format!("rejected command seq {}: {reason}", cmd.seq),
                );
                self.hold = Some(pusher);
                self.rejected_seq = cmd.seq;
                Verdict::Rejected(reason)
            }
            Ok(motion) => {
                self.last_seq = cmd.seq;
                self.session_controller = Some(cmd.controller.clone());
                // Accepted: renews the sender's claim, or claims an
                // unclaimed cell for it (revision 3).
                if self.claims() && !cmd.controller.is_empty() && (from_holder || self.holder(now).is_none()) {
                    self.hold_claim(&cmd.controller, now);
                }
                self.last_accepted = now;
                self.reason.clear();
                self.halt_cause = HaltCause::Unspecified;
                match motion {
                    Some(m) => {
                        if let Motion::Vertical { up, .. } = m {
                            self.height = Some(PusherHeight::Between);
                            self.last_vertical_up = Some(up);
                        }
                        self.motion = Some(m);
                        self.settling = false;
                        self.status = CellStatus::Moving;
                    }
                    None => {
                        self.stop_motion(None);
                        self.status = CellStatus::Ready;
                    }
                }
                Verdict::Accepted
            }
        }
    }

    /// The motion a valid command asks for (None: already there), or why
    /// it is rejected.
    fn plan(&self, cmd: &PusherCommand, p: [f64; 3]) -> Result<Option<Motion>, String> {
        switchpush_cell::check_command(cmd, &self.checked_against).map_err(|e| e.to_string())?;
        let mode =
            CommandMode::try_from(cmd.mode).map_err(|_| format!("PusherCommand.mode: unknown mode {}", cmd.mode))?;
        let height = self.height(p[2]);
        let vertical = |up: bool| {
            let done = if up {
                PusherHeight::Lifted
            } else {
                PusherHeight::Lowered
            };
            let z = if up { self.lifted_z } else { self.lowered_z };
            (height != done).then_some(Motion::Vertical { z, up, at: p })
        };
        match mode {
            CommandMode::Lift | CommandMode::Lower if !self.desc.can_lift => Err(format!(
                "PusherCommand.mode: {} is not supported: this cell cannot lift (can_lift = false)",
                mode.as_str_name()
            )),
            CommandMode::Lift => Ok(vertical(true)),
            CommandMode::Lower => Ok(vertical(false)),
            CommandMode::PushStep if height == PusherHeight::Lifted => {
                Err("PusherCommand.mode: PUSH_STEP while the pusher is lifted (LOWER first)".to_string())
            }
            CommandMode::PushStep if height != PusherHeight::Lowered => Err(format!(
                "PusherCommand.mode: PUSH_STEP while the pusher is between lowered and lifted (z = {:.4} m, \
                 height BETWEEN); LOWER first",
                p[2]
            )),
            CommandMode::MoveTo if height == PusherHeight::Between => Err(format!(
                "PusherCommand.mode: MOVE_TO while the pusher is between lowered and lifted (z = {:.4} m); \
                 wait for LIFT or LOWER to finish",
                p[2]
            )),
            CommandMode::MoveTo | CommandMode::PushStep => {
                let z = if height == PusherHeight::Lifted {
                    self.lifted_z
                } else {
                    self.lowered_z
                };
                let target = [cmd.x, cmd.y, z];
                // A keepalive (the line in force re-sent: same target and
                // speed) continues it: its reference is not pulled back to
                // a pusher that lags it (decision 2).
                if let Some(Motion::Line { target: t, speed, at }) = self.motion
                    && t == target
                    && speed == cmd.speed
                {
                    return Ok(Some(Motion::Line { target, speed, at }));
                }
                let there = (cmd.x - p[0]).hypot(cmd.y - p[1]) <= 1e-9;
                Ok((!there).then_some(Motion::Line {
                    target,
                    speed: cmd.speed,
                    at: p,
                }))
            }
            CommandMode::Halt | CommandMode::Unspecified => {
                Err(format!("PusherCommand.mode: unexpected mode {}", cmd.mode))
            }
        }
    }

    /// Checks the command timeout at sim time `now`: every motion,
    /// vertical ones included, counted from the last accepted command.
    pub fn tick(&mut self, now: f64) {
        self.now = self.now.max(now);
        if self.claim.as_ref().is_some_and(|(_, until)| now > *until) {
            self.claim = None;
        }
        if self.motion.is_some()
            && !self.quirks.no_command_timeout
            && now - self.last_accepted > self.desc.command_timeout_s
        {
            self.halt_with(
                HaltCause::CommandTimeout,
                format!(
                    "command timeout: no command accepted for {:.3} s while moving (limit {} s; last seq {})",
                    now - self.last_accepted,
                    self.desc.command_timeout_s,
                    self.last_seq
                ),
            );
        }
    }

    /// The pusher's reference for the next step of `dt`, the pusher being
    /// measured at `p`; completes the motion when the measured centre is
    /// within [`ARRIVAL_TOLERANCE`] of the target and slower than
    /// [`STILL_SPEED`].
    pub fn next_pusher(&mut self, p: [f64; 3], dt: f64) -> [f64; 3] {
        self.observe(p[2]);
        let speed = match self.last_p {
            Some(q) if dt > 0.0 => dist3(p, q) / dt,
            _ => 0.0,
        };
        self.last_p = Some(p);
        let still = speed < STILL_SPEED;
        let Some(motion) = self.motion else {
            if self.settling && still {
                self.settling = false;
            }
            return *self.hold.get_or_insert(p);
        };
        let (target, step, at) = match motion {
            Motion::Line { target, speed, at } => (target, speed * dt, at),
            Motion::Vertical { z, at, .. } => ([at[0], at[1], z], self.lift_speed * dt, at),
        };
        let (next, arrived) = crate::physics::advance(at, target, step);
        if arrived && dist3(p, target) <= ARRIVAL_TOLERANCE && still {
            if let Motion::Vertical { up, .. } = motion {
                self.height = Some(if up {
                    PusherHeight::Lifted
                } else {
                    PusherHeight::Lowered
                });
            }
            self.motion = None;
            self.hold = Some(target);
            self.status = CellStatus::Ready;
            return target;
        }
        self.motion = Some(match motion {
            Motion::Line { target, speed, .. } => Motion::Line {
                target,
                speed,
                at: next,
            },
            Motion::Vertical { z, up, .. } => Motion::Vertical { z, up, at: next },
        });
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{ProtocolVersion, Workspace};

    fn desc(can_lift: bool) -> CellDescription {
        CellDescription {
            protocol_version: ProtocolVersion::ProtocolVersion1 as i32,
            cell_id: "t".into(),
            workspace: Some(Workspace {
                x_min: -0.3,
                x_max: 0.3,
                y_min: -0.3,
                y_max: 0.3,
            }),
            pusher_radius: 0.012,
            can_lift,
            mocap_rate_hz: 120.0,
            max_speed: 0.1,
            command_timeout_s: 0.3,
            object: "T".into(),
            simulated: true,
            heartbeat_period_s: 0.02,
            claim_ttl_s: 0.0,
        }
    }

    fn cmd(seq: u64, mode: CommandMode, x: f64, y: f64, speed: f64) -> PusherCommand {
        PusherCommand {
            seq,
            mode: mode as i32,
            x,
            y,
            speed,
            controller: "c".into(),
            stamp: 0.0,
        }
    }

    const LO: f64 = 0.015;
    const HI: f64 = 0.062;

    #[test]
    fn seq_ordering_halt_and_rejections() {
        let mut l = CellLogic::new(&desc(true), LO, HI, 0.25);
        let p = [0.0, 0.0, LO];
        assert_eq!(
            l.on_command(&cmd(5, CommandMode::MoveTo, 0.1, 0.0, 0.05), 0.0, p),
            Verdict::Accepted
        );
        assert_eq!(l.status(), CellStatus::Moving);
        assert_eq!(
            l.on_command(&cmd(5, CommandMode::MoveTo, 0.2, 0.0, 0.05), 0.01, p),
            Verdict::Ignored
        );
        assert_eq!(
            l.on_command(&cmd(3, CommandMode::MoveTo, 0.2, 0.0, 0.05), 0.02, p),
            Verdict::Ignored
        );
        assert_eq!(l.last_command_seq(), 5);
        // HALT with any seq.
        assert_eq!(
            l.on_command(&cmd(0, CommandMode::Halt, f64::NAN, 0.0, 0.0), 0.03, p),
            Verdict::Accepted
        );
        assert_eq!(
            (l.status(), l.halt_cause()),
            (CellStatus::Halted, HaltCause::HaltCommand)
        );
        // Moving until the pusher is still: the next step.
        assert!(l.moving());
        l.next_pusher(p, 0.01);
        assert!(!l.moving());
        // Out of the workspace: rejected, names the field.
        let v = l.on_command(&cmd(6, CommandMode::MoveTo, 0.4, 0.0, 0.05), 0.04, p);
        assert!(
            matches!(&v, Verdict::Rejected(r) if r.starts_with("PusherCommand.x/y")),
            "{v:?}"
        );
        assert!(l.reason().contains("PusherCommand.x/y"));
        let v = l.on_command(&cmd(7, CommandMode::MoveTo, 0.1, 0.0, 0.5), 0.05, p);
        assert!(
            matches!(&v, Verdict::Rejected(r) if r.starts_with("PusherCommand.speed")),
            "{v:?}"
        );
        let mut unknown = cmd(8, CommandMode::MoveTo, 0.1, 0.0, 0.05);
        unknown.mode = 42;
        let v = l.on_command(&unknown, 0.06, p);
        assert!(
            matches!(&v, Verdict::Rejected(r) if r.contains("unknown mode 42")),
            "{v:?}"
        );
        // A new controller session starts afresh.
        let mut other = cmd(1, CommandMode::MoveTo, 0.1, 0.0, 0.05);
        other.controller = "d".into();
        assert_eq!(l.on_command(&other, 0.07, p), Verdict::Accepted);
        // So does the same controller after a long silence.
        assert_eq!(
            l.on_command(&cmd(1, CommandMode::Halt, 0.0, 0.0, 0.0), 0.08, p),
            Verdict::Accepted
        );
        assert_eq!(
            l.on_command(&cmd(1, CommandMode::MoveTo, 0.1, 0.0, 0.05), 0.09, p),
            Verdict::Accepted
        );
        assert_eq!(
            l.on_command(&cmd(1, CommandMode::MoveTo, 0.1, 0.1, 0.05), 0.10, p),
            Verdict::Ignored
        );
        assert_eq!(
            l.on_command(&cmd(1, CommandMode::MoveTo, 0.1, 0.1, 0.05), 5.0, p),
            Verdict::Accepted
        );
    }

    fn claim(who: &str, release: bool) -> CellClaim {
        CellClaim {
            controller: who.into(),
            release,
            stamp: 0.0,
        }
    }

    #[test]
    fn one_controller_at_a_time_but_halt_from_anyone() {
        let mut d = desc(true);
        d.claim_ttl_s = 2.0;
        let mut l = CellLogic::new(&d, LO, HI, 0.25);
        let p = [0.0, 0.0, LO];
        let from = |who: &str, seq: u64, mode: CommandMode| {
            let mut c = cmd(seq, mode, 0.1, 0.0, 0.05);
            c.controller = who.into();
            c
        };
        assert_eq!(l.on_claim(&claim("a", false), 0.0), ClaimVerdict::Granted);
        l.tick(0.1);
        let (who, left) = l.claim().unwrap();
        assert!(who == "a" && (left - 1.9).abs() < 1e-9, "{who} {left}");
        // b can neither claim nor move the cell; nothing else changes.
        assert!(
            matches!(l.on_claim(&claim("b", false), 0.2), ClaimVerdict::Refused(r) if r.contains("claimed by \"a\""))
        );
        assert_eq!(
            l.on_command(&from("a", 1, CommandMode::MoveTo), 0.3, p),
            Verdict::Accepted
        );
        let v = l.on_command(&from("b", 9, CommandMode::MoveTo), 0.4, p);
        assert!(
            matches!(&v, Verdict::Refused(r) if r.starts_with("PusherCommand.controller: the cell is claimed by \"a\"")),
            "{v:?}"
        );
        assert_eq!(
            (l.status(), l.last_command_seq(), l.rejected_seq()),
            (CellStatus::Moving, 1, 0)
        );
        assert_eq!((l.refusal().controller.as_str(), l.refusal().seq), ("b", 9));
        let r = l.report(LO);
        assert_eq!((r.claimed_by.as_str(), r.refused.seq), ("a", 9));
        // b's release is ignored; b's HALT halts, a's seqs are untouched.
        assert_eq!(l.on_claim(&claim("b", true), 0.5), ClaimVerdict::Ignored);
        assert_eq!(
            l.on_command(&from("b", 50, CommandMode::Halt), 0.5, p),
            Verdict::Accepted
        );
        assert_eq!(
            (l.status(), l.halt_cause(), l.last_command_seq()),
            (CellStatus::Halted, HaltCause::HaltCommand, 1)
        );
        assert!(l.reason().contains("from b"), "{}", l.reason());
        assert_eq!(
            l.on_command(&from("a", 2, CommandMode::MoveTo), 0.6, p),
            Verdict::Accepted
        );
        // Accepted commands renew: the claim runs 2 s from the last one.
        l.tick(2.5);
        assert_eq!(l.claim().map(|(w, _)| w), Some("a"));
        l.tick(2.61);
        assert_eq!(l.claim(), None, "lapsed 2 s after the last renewal");
        // Unclaimed: b's accepted command claims it for b.
        assert_eq!(
            l.on_command(&from("b", 51, CommandMode::Halt), 2.7, p),
            Verdict::Accepted
        );
        assert_eq!(l.claim(), None, "a HALT does not claim");
        assert_eq!(
            l.on_command(&from("b", 52, CommandMode::MoveTo), 2.7, p),
            Verdict::Accepted
        );
        assert_eq!(l.claim().map(|(w, _)| w), Some("b"));
        assert_eq!(l.on_claim(&claim("b", true), 2.8), ClaimVerdict::Released);
        assert_eq!(l.claim(), None);
        // A reset clears the claim and the refusal.
        l.on_claim(&claim("a", false), 2.9);
        l.reset();
        assert_eq!((l.claim(), l.refusal().seq), (None, 0));
        // A cell without claims (revision 2) ignores them.
        let mut old = CellLogic::new(&desc(true), LO, HI, 0.25);
        assert_eq!(old.on_claim(&claim("a", false), 0.0), ClaimVerdict::Ignored);
        assert_eq!(
            old.on_command(&from("b", 1, CommandMode::MoveTo), 0.1, p),
            Verdict::Accepted
        );
    }

    #[test]
    fn lift_rules() {
        let mut l = CellLogic::new(&desc(true), LO, HI, 0.25);
        let mut p = [0.0, 0.0, HI];
        let v = l.on_command(&cmd(1, CommandMode::PushStep, 0.1, 0.0, 0.05), 0.0, p);
        assert!(
            matches!(&v, Verdict::Rejected(r) if r.contains("PUSH_STEP while the pusher is lifted")),
            "{v:?}"
        );
        assert_eq!(
            l.on_command(&cmd(2, CommandMode::MoveTo, 0.1, 0.0, 0.05), 0.0, p),
            Verdict::Accepted
        );
        assert_eq!(
            l.on_command(&cmd(3, CommandMode::Lower, 0.0, 0.0, 0.0), 0.0, p),
            Verdict::Accepted
        );
        p = l.next_pusher(p, 0.01);
        assert!(p[2] < HI && p[2] > LO);
        assert!(!l.is_lifted(p[2]) && !l.is_lowered(p[2]));
        let v = l.on_command(&cmd(4, CommandMode::MoveTo, 0.1, 0.0, 0.05), 0.01, p);
        assert!(matches!(v, Verdict::Rejected(_)));
        assert_eq!(
            l.on_command(&cmd(5, CommandMode::Lower, 0.0, 0.0, 0.0), 0.02, p),
            Verdict::Accepted
        );
        for _ in 0..100 {
            p = l.next_pusher(p, 0.01);
        }
        assert_eq!(p[2], LO);
        assert!(l.is_lowered(p[2]) && l.status() == CellStatus::Ready);
        // A fault stops everything until cleared.
        l.on_command(&cmd(6, CommandMode::MoveTo, 0.1, 0.1, 0.05), 2.0, p);
        l.set_fault(Some("e-stop pressed".into()));
        l.next_pusher(p, 0.01);
        assert_eq!(
            (l.status(), l.reason(), l.moving()),
            (CellStatus::Fault, "e-stop pressed", false)
        );
        assert!(matches!(
            l.on_command(&cmd(7, CommandMode::MoveTo, 0.1, 0.1, 0.05), 2.1, p),
            Verdict::Rejected(_)
        ));
        assert_eq!(l.status(), CellStatus::Fault);
        l.set_fault(None);
        assert_eq!(l.status(), CellStatus::Halted);
        assert_eq!(
            l.on_command(&cmd(8, CommandMode::MoveTo, 0.1, 0.1, 0.05), 2.2, p),
            Verdict::Accepted
        );
        let mut planar = CellLogic::new(&desc(false), LO, HI, 0.25);
        let v = planar.on_command(&cmd(1, CommandMode::Lift, 0.0, 0.0, 0.0), 0.0, p);
        assert!(matches!(&v, Verdict::Rejected(r) if r.contains("cannot lift")), "{v:?}");
    }

    #[test]
    fn command_timeout_halts_only_while_moving() {
        let mut l = CellLogic::new(&desc(true), LO, HI, 0.25);
        let p = [0.0, 0.0, LO];
        l.tick(10.0);
        assert_eq!(l.status(), CellStatus::Ready);
        l.on_command(&cmd(1, CommandMode::MoveTo, 0.2, 0.0, 0.05), 10.0, p);
        l.tick(10.29);
        assert_eq!(l.status(), CellStatus::Moving);
        l.on_command(&cmd(2, CommandMode::MoveTo, 0.2, 0.0, 0.05), 10.29, p);
        l.tick(10.5);
        assert_eq!(l.status(), CellStatus::Moving);
        l.tick(10.6);
        assert_eq!(l.status(), CellStatus::Halted);
        assert!(l.reason().starts_with("command timeout"), "{}", l.reason());
    }
}
