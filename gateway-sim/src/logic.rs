//! The command state machine of a cell, as cell.proto specifies it,
//! without physics or networking: which command is accepted, ignored or
//! rejected, where the pusher goes next, and when the cell halts by itself.

use crate::msg::{CellDescription, CellStatus, CommandMode, PusherCommand};

/// What the cell did with a command.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Executed (or already satisfied).
    Accepted,
    /// Not a HALT and its seq is not greater than the last accepted one in
    /// this controller session: a duplicate or a reordered message.
    Ignored,
    /// Not executed; the cell halted and reports the reason.
    Rejected(String),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    /// Straight line to `target` at `speed` (m/s), at constant height.
    Line { target: [f64; 3], speed: f64 },
    /// Vertical, to height `z`.
    Vertical { z: f64 },
}

/// The cell's command state.
#[derive(Debug, Clone)]
pub struct CellLogic {
    desc: CellDescription,
    lowered_z: f64,
    lifted_z: f64,
    lift_speed: f64,
    motion: Option<Motion>,
    status: CellStatus,
    reason: String,
    last_seq: u64,
    session_controller: Option<String>,
    /// Sim time of the last accepted command (for the command timeout).
    last_accepted: f64,
    /// Sim time of the last command received, whatever happened to it.
    last_received: f64,
    /// An injected fault: status FAULT with this reason until cleared.
    fault: Option<String>,
}

const EPS_Z: f64 = 1e-9;

impl CellLogic {
    pub fn new(desc: &CellDescription, lowered_z: f64, lifted_z: f64, lift_speed: f64) -> CellLogic {
        CellLogic {
            desc: desc.clone(),
            lowered_z,
            lifted_z,
            lift_speed,
            motion: None,
            status: CellStatus::Ready,
            reason: String::new(),
            last_seq: 0,
            session_controller: None,
            last_accepted: f64::NEG_INFINITY,
            last_received: f64::NEG_INFINITY,
            fault: None,
        }
    }

    /// After a sim reset: still, READY, a fresh controller session.
    pub fn reset(&mut self) {
        self.fault = None;
        self.motion = None;
        self.status = CellStatus::Ready;
        self.reason.clear();
        self.last_seq = 0;
        self.session_controller = None;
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

    /// Puts the cell in FAULT (stops, rejects every motion command) or,
    /// with None, clears the fault (the cell is then HALTED).
    pub fn set_fault(&mut self, fault: Option<String>) {
        match fault {
            Some(reason) => {
                self.motion = None;
                self.fault = Some(reason);
            }
            None if self.fault.is_some() => {
                self.fault = None;
                self.halt("fault cleared".into());
            }
            None => {}
        }
    }

    pub fn last_command_seq(&self) -> u64 {
        self.last_seq
    }

    /// Whether a motion is being executed.
    pub fn moving(&self) -> bool {
        self.motion.is_some()
    }

    /// Whether the pusher at `z` is lifted clear (and not on its way down).
    pub fn is_lifted(&self, z: f64) -> bool {
        !matches!(self.motion, Some(Motion::Vertical { .. })) && z >= self.lifted_z - EPS_Z
    }

    /// Whether the pusher at `z` is down at the object's mid-height.
    pub fn is_lowered(&self, z: f64) -> bool {
        !matches!(self.motion, Some(Motion::Vertical { .. })) && (z - self.lowered_z).abs() <= EPS_Z
    }

    /// Stops all motion and reports `reason`.
    pub fn halt(&mut self, reason: String) {
        self.motion = None;
        self.status = CellStatus::Halted;
        self.reason = reason;
    }

    /// Handles a decoded (not yet validated) command at sim time `now`,
    /// the pusher centre being at `pusher`.
    pub fn on_command(&mut self, cmd: &PusherCommand, now: f64, pusher: [f64; 3]) -> Verdict {
        let new_session = self.session_controller.as_deref() != Some(cmd.controller.as_str())
            || now - self.last_received > self.session_idle_s();
        self.last_received = now;
        if let Some(fault) = &self.fault {
            // Nothing moves in FAULT; HALT is still "accepted".
            if cmd.mode == CommandMode::Halt as i32 {
                self.last_seq = self.last_seq.max(cmd.seq);
                return Verdict::Accepted;
            }
            return Verdict::Rejected(format!("the cell is in FAULT: {fault}"));
        }
        if cmd.mode == CommandMode::Halt as i32 {
            self.last_seq = self.last_seq.max(cmd.seq);
            self.last_accepted = now;
            let who = if cmd.controller.is_empty() {
                String::new()
            } else {
                format!(" from {}", cmd.controller)
            };
            self.halt(format!("halted by HALT (seq {}{who})", cmd.seq));
            return Verdict::Accepted;
        }
        if !new_session && cmd.seq <= self.last_seq {
            return Verdict::Ignored;
        }
        match self.plan(cmd, pusher) {
            Err(reason) => {
                self.halt(format!("rejected command seq {}: {reason}", cmd.seq));
                Verdict::Rejected(reason)
            }
            Ok(motion) => {
                self.last_seq = cmd.seq;
                self.session_controller = Some(cmd.controller.clone());
                self.last_accepted = now;
                self.reason.clear();
                self.motion = motion;
                self.status = if motion.is_some() {
                    CellStatus::Moving
                } else {
                    CellStatus::Ready
                };
                Verdict::Accepted
            }
        }
    }

    /// The motion a valid command asks for (None: already there), or why
    /// it is rejected.
    fn plan(&self, cmd: &PusherCommand, p: [f64; 3]) -> Result<Option<Motion>, String> {
        switchpush_cell::check_command(cmd, &self.desc).map_err(|e| e.to_string())?;
        let mode =
            CommandMode::try_from(cmd.mode).map_err(|_| format!("PusherCommand.mode: unknown mode {}", cmd.mode))?;
        let z = p[2];
        let vertical = |target: f64| {
            if (z - target).abs() <= EPS_Z {
                None
            } else {
                Some(Motion::Vertical { z: target })
            }
        };
        match mode {
            CommandMode::Lift | CommandMode::Lower if !self.desc.can_lift => Err(format!(
                "PusherCommand.mode: {} is not supported: this cell cannot lift (can_lift = false)",
                mode.as_str_name()
            )),
            CommandMode::Lift => Ok(vertical(self.lifted_z)),
            CommandMode::Lower => Ok(vertical(self.lowered_z)),
            CommandMode::PushStep if !self.is_lowered(z) => {
                Err("PusherCommand.mode: PUSH_STEP while the pusher is lifted (LOWER first)".to_string())
            }
            CommandMode::MoveTo if !self.is_lowered(z) && !self.is_lifted(z) => Err(format!(
                "PusherCommand.mode: MOVE_TO while the pusher is between lowered and lifted (z = {z:.4} m); \
                 wait for LIFT or LOWER to finish"
            )),
            CommandMode::MoveTo | CommandMode::PushStep => {
                let target = [cmd.x, cmd.y, z];
                let there = (cmd.x - p[0]).hypot(cmd.y - p[1]) <= 1e-9;
                Ok((!there).then_some(Motion::Line {
                    target,
                    speed: cmd.speed,
                }))
            }
            CommandMode::Halt | CommandMode::Unspecified => {
                Err(format!("PusherCommand.mode: unexpected mode {}", cmd.mode))
            }
        }
    }

    /// Checks the command timeout at sim time `now`.
    pub fn tick(&mut self, now: f64) {
        if self.motion.is_some() && now - self.last_accepted > self.desc.command_timeout_s {
            self.halt(format!(
                "command timeout: no command for {:.3} s while moving (limit {} s; last seq {})",
                now - self.last_accepted,
                self.desc.command_timeout_s,
                self.last_seq
            ));
        }
    }

    /// Where the pusher goes in the next step of `dt` from `p`.
    pub fn next_pusher(&mut self, p: [f64; 3], dt: f64) -> [f64; 3] {
        let (next, arrived) = match self.motion {
            None => return p,
            Some(Motion::Line { target, speed }) => crate::physics::advance(p, target, speed * dt),
            Some(Motion::Vertical { z }) => crate::physics::advance(p, [p[0], p[1], z], self.lift_speed * dt),
        };
        if arrived {
            self.motion = None;
            self.status = CellStatus::Ready;
        }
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
        assert_eq!(l.status(), CellStatus::Halted);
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
