//! What a simulated cell is: its configuration, the description it
//! publishes, and the checks on both (object and pusher placements
//! included, also applied to resets).

use crate::error::SimError;
use crate::logic::Quirks;
use crate::mocap::MocapConfig;
use crate::msg::{CellDescription, ProtocolVersion, Workspace};
use crate::physics::PhysicsConfig;
use switchpush_cell::Bounds;
use switchpush_core::{Object, Pose};

/// How long a claim on a simulated cell lasts unless renewed (s).
pub const DEFAULT_CLAIM_TTL_S: f64 = 2.0;

/// Where a pusher waits clear of an object at `start`: the workspace
/// corner farthest from it, inset by the pusher radius and 5 mm.
pub fn park_position(w: &Workspace, pusher_radius: f64, start: [f64; 3]) -> [f64; 2] {
    let m = pusher_radius + 0.005;
    let corners = [
        [w.x_min + m, w.y_min + m],
        [w.x_max - m, w.y_min + m],
        [w.x_max - m, w.y_max - m],
        [w.x_min + m, w.y_max - m],
    ];
    let d = |c: &[f64; 2]| (c[0] - start[0]).hypot(c[1] - start[1]);
    corners
        .into_iter()
        .fold(corners[0], |best, c| if d(&c) > d(&best) { c } else { best })
}

/// Everything a simulated cell is.
#[derive(Debug, Clone)]
pub struct SimCellConfig {
    /// The cell id of the key expressions (`[A-Za-z0-9_-]{1,64}`).
    pub cell_id: String,
    /// The object on the table (its geometry only).
    pub object: Object,
    /// Where the object starts, at rest: (x, y, θ) of {B} in {W}.
    pub start: [f64; 3],
    /// Where the pusher centre starts; None: the workspace corner farthest
    /// from the object.
    pub pusher_start: Option<[f64; 2]>,
    /// Whether the pusher starts lifted (only if `can_lift`).
    pub pusher_lifted: bool,
    /// Whether the pusher can lift (false: a planar cell).
    pub can_lift: bool,
    /// Where the pusher centre may go. Default [−0.3, 0.3]² m.
    pub workspace: Workspace,
    /// Fastest pusher speed (m/s). Default 0.1.
    pub max_speed: f64,
    /// Self-halt after this long without a command while moving (s). Default 0.3.
    pub command_timeout_s: f64,
    /// Heartbeat period (s). Default 0.02.
    pub heartbeat_period_s: f64,
    /// Description period (s), at most 1. Default 1.
    pub description_period_s: f64,
    /// Exclusive control (revision 3): how long a claim lasts unless
    /// renewed (s). Default 2; 0: no claims (a revision 2 cell).
    pub claim_ttl_s: f64,
    pub mocap: MocapConfig,
    pub physics: PhysicsConfig,
    /// Deliberate protocol violations, for testing conformance checkers.
    /// All off by default.
    pub quirks: Quirks,
}

impl SimCellConfig {
    /// Defaults for `object` starting at `start` in cell `cell_id`.
    pub fn new(cell_id: &str, object: Object, start: [f64; 3]) -> SimCellConfig {
        SimCellConfig {
            cell_id: cell_id.to_string(),
            object,
            start,
            pusher_start: None,
            pusher_lifted: false,
            can_lift: true,
            workspace: Workspace {
                x_min: -0.3,
                x_max: 0.3,
                y_min: -0.3,
                y_max: 0.3,
            },
            max_speed: 0.1,
            command_timeout_s: 0.3,
            heartbeat_period_s: 0.02,
            description_period_s: 1.0,
            claim_ttl_s: DEFAULT_CLAIM_TTL_S,
            mocap: MocapConfig::default(),
            physics: PhysicsConfig::default(),
            quirks: Quirks::default(),
        }
    }

    /// What the cell publishes on its description key.
    pub fn description(&self) -> CellDescription {
        CellDescription {
            protocol_version: ProtocolVersion::ProtocolVersion1 as i32,
            cell_id: self.cell_id.clone(),
            workspace: Some(self.workspace),
            pusher_radius: self.physics.pusher_radius,
            can_lift: self.can_lift,
            mocap_rate_hz: self.mocap.rate_hz,
            max_speed: self.max_speed,
            command_timeout_s: self.command_timeout_s,
            object: self.object.name().to_string(),
            simulated: true,
            heartbeat_period_s: self.heartbeat_period_s,
            claim_ttl_s: self.claim_ttl_s,
        }
    }

    /// The pusher's starting centre: the configured one, or the inset
    /// workspace corner farthest from the object.
    pub fn pusher_start_xy(&self) -> [f64; 2] {
        if let Some(p) = self.pusher_start {
            return p;
        }
        park_position(&self.workspace, self.physics.pusher_radius, self.start)
    }

    /// Checks every setting; the error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        switchpush_cell::keys::validate_cell_id(&self.cell_id)?;
        self.physics.validate()?;
        self.mocap.validate()?;
        let in_range = |f: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v > lo && v <= hi {
                Ok(())
            } else {
                Err(SimError::config(f, format!("must be in ({lo}, {hi}], got {v}")))
            }
        };
        in_range("max_speed", self.max_speed, 0.0, 2.0)?;
        in_range("command_timeout_s", self.command_timeout_s, 0.0, 60.0)?;
        in_range("heartbeat_period_s", self.heartbeat_period_s, 0.0, 1.0)?;
        in_range("description_period_s", self.description_period_s, 0.0, 1.0)?;
        if !(self.claim_ttl_s == 0.0
            || (self.claim_ttl_s.is_finite() && self.claim_ttl_s >= 0.1 && self.claim_ttl_s <= 600.0))
        {
            return Err(SimError::config(
                "claim_ttl_s",
                format!("must be 0 (no claims) or in [0.1, 600] s, got {}", self.claim_ttl_s),
            ));
        }
        if self.mocap.rate_hz * self.physics.dt > 1.0 + 1e-9 {
            return Err(SimError::config(
                "mocap.rate_hz",
                format!(
                    "{} Hz is faster than the physics ({} Hz)",
                    self.mocap.rate_hz,
                    1.0 / self.physics.dt
                ),
            ));
        }
        self.description().validate_fields()?;
        if self.pusher_lifted && !self.can_lift {
            return Err(SimError::config(
                "pusher_lifted",
                "a cell that cannot lift cannot start lifted",
            ));
        }
        check_placement(self, self.start, self.pusher_start_xy(), self.pusher_lifted)
            .map_err(|(f, m)| SimError::config(f, m))
    }
}

trait ValidateFields {
    fn validate_fields(&self) -> Result<(), SimError>;
}

impl ValidateFields for CellDescription {
    fn validate_fields(&self) -> Result<(), SimError> {
        use switchpush_cell::Validate;
        self.validate().map_err(SimError::from)
    }
}

/// Checks an object pose and a pusher position: both inside the
/// workspace, and a lowered pusher clear of the object.
pub(super) fn check_placement(
    c: &SimCellConfig,
    pose: [f64; 3],
    pusher: [f64; 2],
    lifted: bool,
) -> Result<(), (&'static str, String)> {
    let w = c.workspace;
    if !pose.iter().chain(pusher.iter()).all(|v| v.is_finite()) {
        return Err(("start", "object pose and pusher position must be finite".into()));
    }
    if !w.contains(pose[0], pose[1], 0.0) {
        return Err((
            "start",
            format!(
                "the object's origin ({:.4}, {:.4}) is outside the workspace",
                pose[0], pose[1]
            ),
        ));
    }
    if !w.contains(pusher[0], pusher[1], 0.0) {
        return Err((
            "pusher_start",
            format!(
                "the pusher ({:.4}, {:.4}) is outside the workspace",
                pusher[0], pusher[1]
            ),
        ));
    }
    if !lifted {
        let p = Pose::new(pose[0], pose[1], pose[2]).to_body(nalgebra::Point2::new(pusher[0], pusher[1]));
        let poly = c.object.polygon();
        if poly.contains(p) || poly.boundary_distance(p) < c.physics.pusher_radius {
            return Err((
                "pusher_start",
                format!(
                    "the lowered pusher at ({:.4}, {:.4}) overlaps the object",
                    pusher[0], pusher[1]
                ),
            ));
        }
    }
    Ok(())
}
