//! Encoding, decoding and validation of cell messages. A payload that does
//! not decode, or decodes to a message that fails validation, is an error
//! naming the message and the field; receivers drop it and never act on it.

use crate::msg::{
    CellClaim, CellDescription, CellReset, CellStatus, CommandMode, HaltCause, Heartbeat, MocapSample, PusherCommand,
    PusherHeight, PusherState, Workspace,
};
use prost::Message;
use thiserror::Error;

/// Errors of the cell protocol.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum CellError {
    /// A payload that is not the expected protobuf message.
    #[error("{message_type}: cannot decode the payload: {reason}")]
    Decode { message_type: &'static str, reason: String },
    /// A message or setting with a bad field.
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
    /// zenoh refused a configuration or an operation.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

impl CellError {
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> CellError {
        CellError::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// A message of the protocol that can be checked on receipt.
pub trait Validate {
    const NAME: &'static str;
    fn validate(&self) -> Result<(), CellError>;
}

/// Encodes a message for the wire.
pub fn encode<M: Message>(m: &M) -> Vec<u8> {
    m.encode_to_vec()
}

/// Decodes and validates a payload.
pub fn decode<M: Message + Default + Validate>(bytes: &[u8]) -> Result<M, CellError> {
    let m = M::decode(bytes).map_err(|e| CellError::Decode {
        message_type: M::NAME,
        reason: e.to_string(),
    })?;
    m.validate()?;
    Ok(m)
}

/// The relative tolerance of the speed bound: a MOVE_TO or PUSH_STEP is
/// accepted iff `0 < speed <= max_speed * (1 + SPEED_TOLERANCE)`.
pub const SPEED_TOLERANCE: f64 = 1e-6;

/// A received `CellStatus` value; a value this revision does not know reads
/// as UNSPECIFIED (a later revision may add values, so it is not an error).
pub fn cell_status(v: i32) -> CellStatus {
    CellStatus::try_from(v).unwrap_or(CellStatus::Unspecified)
}

/// A received `HaltCause` value; an unknown one reads as OTHER.
pub fn halt_cause(v: i32) -> HaltCause {
    HaltCause::try_from(v).unwrap_or(HaltCause::Other)
}

/// A received `PusherHeight` value; an unknown one reads as UNSPECIFIED
/// (the receiver then falls back to `lifted`, as for a revision 1 cell).
pub fn pusher_height(v: i32) -> PusherHeight {
    PusherHeight::try_from(v).unwrap_or(PusherHeight::Unspecified)
}

/// How high the pusher of `s` is: its `height`, or for a cell that does not
/// say (revision 1), LIFTED if `lifted` and LOWERED otherwise.
pub fn effective_height(s: &PusherState) -> PusherHeight {
    match pusher_height(s.height) {
        PusherHeight::Unspecified if s.lifted => PusherHeight::Lifted,
        PusherHeight::Unspecified => PusherHeight::Lowered,
        h => h,
    }
}

fn finite(name: &'static str, field: &str, v: f64) -> Result<(), CellError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(CellError::invalid(
            format!("{name}.{field}"),
            format!("must be finite, got {v}"),
        ))
    }
}

fn positive(name: &'static str, field: &str, v: f64) -> Result<(), CellError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(CellError::invalid(
            format!("{name}.{field}"),
            format!("must be a finite number > 0, got {v}"),
        ))
    }
}

/// Geometry of a [`Workspace`].
pub trait Bounds {
    /// Whether (x, y) is inside, at least `margin` from every edge.
    fn contains(&self, x: f64, y: f64, margin: f64) -> bool;
    /// The nearest point to (x, y) at least `margin` inside.
    fn clamp(&self, x: f64, y: f64, margin: f64) -> (f64, f64);
}

impl Bounds for Workspace {
    fn contains(&self, x: f64, y: f64, margin: f64) -> bool {
        x >= self.x_min + margin && x <= self.x_max - margin && y >= self.y_min + margin && y <= self.y_max - margin
    }

    fn clamp(&self, x: f64, y: f64, margin: f64) -> (f64, f64) {
        let cx = |v: f64, lo: f64, hi: f64| if lo > hi { (lo + hi) / 2.0 } else { v.clamp(lo, hi) };
        (
            cx(x, self.x_min + margin, self.x_max - margin),
            cx(y, self.y_min + margin, self.y_max - margin),
        )
    }
}

impl Validate for CellDescription {
    const NAME: &'static str = "CellDescription";
    fn validate(&self) -> Result<(), CellError> {
        const N: &str = "CellDescription";
        if self.protocol_version != crate::PROTOCOL_VERSION as i32 {
            return Err(CellError::invalid(
                "CellDescription.protocol_version",
                format!(
                    "this controller speaks version 1, the cell says {}",
                    self.protocol_version
                ),
            ));
        }
        crate::keys::validate_cell_id(&self.cell_id)
            .map_err(|e| CellError::invalid("CellDescription.cell_id", e.to_string()))?;
        let Some(w) = &self.workspace else {
            return Err(CellError::invalid("CellDescription.workspace", "is missing"));
        };
        for (f, v) in [
            ("x_min", w.x_min),
            ("x_max", w.x_max),
            ("y_min", w.y_min),
            ("y_max", w.y_max),
        ] {
            finite(N, &format!("workspace.{f}"), v)?;
        }
        if w.x_min >= w.x_max || w.y_min >= w.y_max {
            return Err(CellError::invalid(
                "CellDescription.workspace",
                format!(
                    "needs x_min < x_max and y_min < y_max, got x [{}, {}], y [{}, {}]",
                    w.x_min, w.x_max, w.y_min, w.y_max
                ),
            ));
        }
        positive(N, "pusher_radius", self.pusher_radius)?;
        positive(N, "mocap_rate_hz", self.mocap_rate_hz)?;
        positive(N, "max_speed", self.max_speed)?;
        positive(N, "command_timeout_s", self.command_timeout_s)?;
        positive(N, "heartbeat_period_s", self.heartbeat_period_s)?;
        if !(self.claim_ttl_s.is_finite() && (0.0..=MAX_CLAIM_TTL_S).contains(&self.claim_ttl_s)) {
            return Err(CellError::invalid(
                "CellDescription.claim_ttl_s",
                format!(
                    "must be 0 (no claims) or a finite number of seconds up to {MAX_CLAIM_TTL_S}, got {}",
                    self.claim_ttl_s
                ),
            ));
        }
        Ok(())
    }
}

/// The longest claim a cell may advertise (s).
pub const MAX_CLAIM_TTL_S: f64 = 3600.0;

/// The longest `controller` string of a [`CellClaim`].
pub const MAX_CONTROLLER_LEN: usize = 128;

impl Validate for Heartbeat {
    const NAME: &'static str = "Heartbeat";
    fn validate(&self) -> Result<(), CellError> {
        finite(Self::NAME, "stamp", self.stamp)?;
        if !(self.claim_remaining_s.is_finite() && self.claim_remaining_s >= 0.0) {
            return Err(CellError::invalid(
                "Heartbeat.claim_remaining_s",
                format!("must be a finite number >= 0, got {}", self.claim_remaining_s),
            ));
        }
        Ok(())
    }
}

impl Validate for CellClaim {
    const NAME: &'static str = "CellClaim";
    fn validate(&self) -> Result<(), CellError> {
        let n = self.controller.chars().count();
        if n == 0 || n > MAX_CONTROLLER_LEN {
            return Err(CellError::invalid(
                "CellClaim.controller",
                format!("must be 1 to {MAX_CONTROLLER_LEN} characters, got {n}"),
            ));
        }
        finite(Self::NAME, "stamp", self.stamp)
    }
}

impl Validate for MocapSample {
    const NAME: &'static str = "MocapSample";
    fn validate(&self) -> Result<(), CellError> {
        for (f, v) in [
            ("stamp", self.stamp),
            ("x", self.x),
            ("y", self.y),
            ("theta", self.theta),
        ] {
            finite(Self::NAME, f, v)?;
        }
        if let Some(q) = self.quality
            && !(0.0..=1.0).contains(&q)
        {
            return Err(CellError::invalid(
                "MocapSample.quality",
                format!("must be in [0, 1], got {q}"),
            ));
        }
        Ok(())
    }
}

impl Validate for PusherState {
    const NAME: &'static str = "PusherState";
    /// Finite stamp and position, and `height` not contradicting `lifted`
    /// (lifted = true iff height = LIFTED, when the height is given). An
    /// enum value this revision does not know is not an error.
    fn validate(&self) -> Result<(), CellError> {
        for (f, v) in [("stamp", self.stamp), ("x", self.x), ("y", self.y)] {
            finite(Self::NAME, f, v)?;
        }
        let h = pusher_height(self.height);
        if h != PusherHeight::Unspecified && (h == PusherHeight::Lifted) != self.lifted {
            return Err(CellError::invalid(
                "PusherState.height",
                format!("{} contradicts lifted = {}", h.as_str_name(), self.lifted),
            ));
        }
        Ok(())
    }
}

impl Validate for PusherCommand {
    const NAME: &'static str = "PusherCommand";
    fn validate(&self) -> Result<(), CellError> {
        let mode = CommandMode::try_from(self.mode)
            .map_err(|_| CellError::invalid("PusherCommand.mode", format!("unknown mode {}", self.mode)))?;
        match mode {
            CommandMode::Unspecified => Err(CellError::invalid("PusherCommand.mode", "is unspecified")),
            CommandMode::MoveTo | CommandMode::PushStep => {
                finite(Self::NAME, "x", self.x)?;
                finite(Self::NAME, "y", self.y)?;
                positive(Self::NAME, "speed", self.speed)
            }
            CommandMode::Lift | CommandMode::Lower | CommandMode::Halt => Ok(()),
        }
    }
}

/// Checks a motion command against a cell: target inside the workspace,
/// speed within the limit. What a cell must check before executing, and
/// what a controller checks before publishing.
pub fn check_command(cmd: &PusherCommand, cell: &CellDescription) -> Result<(), CellError> {
    cmd.check_against(cell)
}

trait CheckAgainst {
    fn check_against(&self, cell: &CellDescription) -> Result<(), CellError>;
}

impl CheckAgainst for PusherCommand {
    fn check_against(&self, cell: &CellDescription) -> Result<(), CellError> {
        self.validate()?;
        let mode = CommandMode::try_from(self.mode).unwrap_or(CommandMode::Unspecified);
        if !matches!(mode, CommandMode::MoveTo | CommandMode::PushStep) {
            return Ok(());
        }
        let w = cell.workspace.unwrap_or_default();
        if !w.contains(self.x, self.y, 0.0) {
            return Err(CellError::invalid(
                "PusherCommand.x/y",
                format!(
                    "target ({:.4}, {:.4}) is outside the workspace x [{}, {}], y [{}, {}]",
                    self.x, self.y, w.x_min, w.x_max, w.y_min, w.y_max
                ),
            ));
        }
        if self.speed > cell.max_speed * (1.0 + SPEED_TOLERANCE) {
            return Err(CellError::invalid(
                "PusherCommand.speed",
                format!("{} m/s is over the cell's limit of {} m/s", self.speed, cell.max_speed),
            ));
        }
        Ok(())
    }
}

impl Validate for CellReset {
    const NAME: &'static str = "CellReset";
    fn validate(&self) -> Result<(), CellError> {
        for (f, v) in [
            ("x", self.x),
            ("y", self.y),
            ("theta", self.theta),
            ("pusher_x", self.pusher_x),
            ("pusher_y", self.pusher_y),
        ] {
            finite(Self::NAME, f, v)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::ProtocolVersion;

    pub(crate) fn description() -> CellDescription {
        CellDescription {
            protocol_version: ProtocolVersion::ProtocolVersion1 as i32,
            cell_id: "lab1".into(),
            workspace: Some(Workspace {
                x_min: -0.3,
                x_max: 0.3,
                y_min: -0.3,
                y_max: 0.3,
            }),
            pusher_radius: 0.012,
            can_lift: true,
            mocap_rate_hz: 120.0,
            max_speed: 0.1,
            command_timeout_s: 0.3,
            object: "T".into(),
            simulated: true,
            heartbeat_period_s: 0.02,
            claim_ttl_s: 2.0,
        }
    }

    #[test]
    fn claims_are_validated() {
        let mut d = description();
        d.claim_ttl_s = -1.0;
        assert!(
            d.validate()
                .unwrap_err()
                .to_string()
                .starts_with("CellDescription.claim_ttl_s:")
        );
        d.claim_ttl_s = 0.0;
        assert!(d.validate().is_ok(), "0: a revision 2 cell without claims");
        let c = CellClaim {
            controller: String::new(),
            release: false,
            stamp: 0.0,
        };
        assert_eq!(
            decode::<CellClaim>(&encode(&c)).unwrap_err().to_string(),
            "CellClaim.controller: must be 1 to 128 characters, got 0"
        );
        let c = CellClaim {
            controller: "worker-1#12.1".into(),
            ..c
        };
        assert_eq!(decode::<CellClaim>(&encode(&c)).unwrap(), c);
        let h = Heartbeat {
            claim_remaining_s: f64::NAN,
            ..Default::default()
        };
        assert!(
            h.validate()
                .unwrap_err()
                .to_string()
                .starts_with("Heartbeat.claim_remaining_s")
        );
    }

    #[test]
    fn round_trip_and_validation() {
        let d = description();
        let back: CellDescription = decode(&encode(&d)).unwrap();
        assert_eq!(back, d);
        let mut bad = d.clone();
        bad.max_speed = f64::NAN;
        assert_eq!(
            decode::<CellDescription>(&encode(&bad)).unwrap_err().to_string(),
            "CellDescription.max_speed: must be a finite number > 0, got NaN"
        );
        let mut bad = d.clone();
        bad.workspace = Some(Workspace {
            x_min: 0.3,
            x_max: -0.3,
            y_min: -0.3,
            y_max: 0.3,
        });
        assert!(
            decode::<CellDescription>(&encode(&bad))
                .unwrap_err()
                .to_string()
                .starts_with("CellDescription.workspace:")
        );
        let mut bad = d;
        bad.protocol_version = 2;
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .starts_with("CellDescription.protocol_version")
        );
    }

    #[test]
    fn garbage_is_a_decode_error_naming_the_message() {
        let err = decode::<MocapSample>(&[0xff, 0xff, 0xff]).unwrap_err().to_string();
        assert!(err.starts_with("MocapSample: cannot decode"), "{err}");
        let s = MocapSample {
            seq: 1,
            stamp: 0.0,
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            quality: Some(1.5),
        };
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "MocapSample.quality: must be in [0, 1], got 1.5"
        );
    }

    #[test]
    fn commands_are_checked_against_the_cell() {
        let d = description();
        let cmd = |mode: CommandMode, x: f64, speed: f64| PusherCommand {
            seq: 1,
            mode: mode as i32,
            x,
            y: 0.0,
            speed,
            controller: "t".into(),
            stamp: 0.0,
        };
        assert!(cmd(CommandMode::PushStep, 0.1, 0.05).check_against(&d).is_ok());
        let e = cmd(CommandMode::PushStep, 0.31, 0.05)
            .check_against(&d)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("PusherCommand.x/y: target (0.3100"), "{e}");
        let e = cmd(CommandMode::MoveTo, 0.0, 0.2)
            .check_against(&d)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("PusherCommand.speed"), "{e}");
        // The speed bound's tolerance is 1e-6 of max_speed.
        assert!(
            cmd(CommandMode::MoveTo, 0.0, 0.1 * (1.0 + 0.9e-6))
                .check_against(&d)
                .is_ok()
        );
        assert!(
            cmd(CommandMode::MoveTo, 0.0, 0.1 * (1.0 + 1.1e-6))
                .check_against(&d)
                .is_err()
        );
        assert!(cmd(CommandMode::Halt, f64::NAN, 0.0).check_against(&d).is_ok());
        assert!(cmd(CommandMode::MoveTo, 0.0, 0.0).check_against(&d).is_err());
        let mut unknown = cmd(CommandMode::Halt, 0.0, 0.0);
        unknown.mode = 99;
        assert_eq!(
            unknown.validate().unwrap_err().to_string(),
            "PusherCommand.mode: unknown mode 99"
        );
    }

    #[test]
    fn pusher_height_must_agree_with_lifted() {
        let mut s = PusherState {
            lifted: true,
            height: PusherHeight::Lowered as i32,
            ..Default::default()
        };
        assert_eq!(
            s.validate().unwrap_err().to_string(),
            "PusherState.height: PUSHER_HEIGHT_LOWERED contradicts lifted = true"
        );
        s.height = PusherHeight::Lifted as i32;
        assert!(s.validate().is_ok());
        assert_eq!(effective_height(&s), PusherHeight::Lifted);
        // A revision 1 cell: no height, `lifted` says it.
        s.height = 0;
        assert!(s.validate().is_ok());
        assert_eq!(effective_height(&s), PusherHeight::Lifted);
        s.lifted = false;
        assert_eq!(effective_height(&s), PusherHeight::Lowered);
        s.height = PusherHeight::Between as i32;
        assert_eq!(effective_height(&s), PusherHeight::Between);
        // Unknown values (a later revision) are not errors.
        s.height = 9;
        s.halt_cause = 9;
        assert!(s.validate().is_ok());
        assert_eq!(halt_cause(s.halt_cause), HaltCause::Other);
        assert_eq!(cell_status(17), CellStatus::Unspecified);
    }

    #[test]
    fn workspace_clamp_stays_inside() {
        let w = description().workspace.unwrap();
        assert_eq!(w.clamp(1.0, -1.0, 0.01), (0.29, -0.29));
        assert!(w.contains(0.0, 0.0, 0.29));
        assert!(!w.contains(0.0, 0.0, 0.31));
    }
}
