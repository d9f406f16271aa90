//! A quasi-static simulator of one disk pusher and one object on a table
//! (DESIGN.md point 5), the training environment of the paper's Sec. 4.3.
//!
//! The pusher is kinematic: it is moved by commanded displacements. Each
//! command is cut into sub-steps of at most [`SimConfig::max_substep`] of
//! pusher travel. In a sub-step the contact, if any, is found geometrically
//! (the closest boundary point to the disk centre, which handles edges,
//! vertices and concave footprints alike) and resolved by the contact's
//! [`MotionCone`]: sticking moves the object by eq. 1, a pusher velocity
//! outside the cone slides along the cone edge, and one without a component
//! into the object separates. A pusher that is not touching moves freely
//! until its time of impact, found by bisection, and pushes for the rest of
//! the sub-step. The object's pose is integrated exactly for a constant
//! body twist (the SE(2) exponential), with the CoM offset of {B} handled.
//!
//! This is deliberately not the MPC's prediction model (eq. 2 linearised
//! over a horizon): the simulator includes sliding, separation and contact
//! changes, so a controller that works here is not working against itself.
//!
//! Randomness (per-episode `μ_c` and `h`, pose-measurement noise) comes from
//! ChaCha8 streams seeded by the caller: a seed fixes the episode.

use crate::error::SimError;
use crate::geometry::{Polygon, Pose, wrap_angle};
use crate::limit_surface::LimitSurface;
use crate::motion_cone::{ContactMode, MotionCone};
use crate::object::Object;
use nalgebra::{Point2, Rotation2, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Gap (m) below which the pusher counts as touching the object.
const CONTACT_TOLERANCE: f64 = 1e-7;

/// An axis-aligned rectangular workspace in {W}.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Workspace {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Default for Workspace {
    /// The paper's "0.5 × 0.5 meter rectangular workspace" (Sec. 4.3,
    /// "Training details"), centred on the origin.
    fn default() -> Self {
        Workspace {
            min: [-0.25, -0.25],
            max: [0.25, 0.25],
        }
    }
}

impl Workspace {
    /// Whether a position is inside (boundary included).
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.min[0] && x <= self.max[0] && y >= self.min[1] && y <= self.max[1]
    }
}

/// Gaussian noise added to measured poses.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseNoise {
    /// Standard deviation of x and y (m).
    pub sigma_xy: f64,
    /// Standard deviation of θ (rad).
    pub sigma_theta: f64,
}

/// Per-episode randomisation of the contact and support friction model.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Randomization {
    /// Draw `μ_c` uniformly from this range for each episode.
    pub mu_c: Option<[f64; 2]>,
    /// Multiply `h` by a factor drawn uniformly from this range.
    pub h_scale: Option<[f64; 2]>,
}

impl PoseNoise {
    /// A lab's motion capture: 0.5 mm and 2 mrad (the cells' default
    /// noise, docs/cell-protocol.md).
    pub const MOCAP: PoseNoise = PoseNoise {
        sigma_xy: 0.0005,
        sigma_theta: 0.002,
    };
}

impl Randomization {
    /// Domain randomisation for training policies that must hold on
    /// physics we did not write: μ_c from 0.3 to 0.9 around Table 3's 0.6
    /// (the range `cell-sim --randomize` draws the pusher's friction from),
    /// and h from 0.6× to 1.6× the object's (the range the on-line
    /// estimator is tested over, tests/estimate.rs: the support pressure
    /// and table friction a lab's table has move the limit surface's
    /// ratio).
    pub const DOMAIN: Randomization = Randomization {
        mu_c: Some([0.3, 0.9]),
        h_scale: Some([0.6, 1.6]),
    };
}

/// Simulator settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    /// Pusher–object friction coefficient (Table 3: μ_c = 0.6).
    pub mu_c: f64,
    /// Limit-surface `h` override (m); the object's own when `None`.
    pub h: Option<f64>,
    /// Pusher radius override (m); the object's own (0.012) when `None`.
    pub pusher_radius: Option<f64>,
    /// Longest pusher travel in one integration sub-step (m).
    pub max_substep: f64,
    pub workspace: Workspace,
    pub noise: PoseNoise,
    pub randomization: Randomization,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            mu_c: 0.6,
            h: None,
            pusher_radius: None,
            max_substep: 1e-4,
            workspace: Workspace::default(),
            noise: PoseNoise::default(),
            randomization: Randomization::default(),
        }
    }
}

fn check_finite(field: &'static str, value: f64) -> Result<(), SimError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(SimError::NonFinite { field, value })
    }
}

fn bad(field: &'static str, message: impl Into<String>) -> SimError {
    SimError::BadConfig {
        field,
        message: message.into(),
    }
}

impl SimConfig {
    /// Checks every field, naming the first one that is wrong.
    pub fn validate(&self) -> Result<(), SimError> {
        check_finite("mu_c", self.mu_c)?;
        if !(0.0..=10.0).contains(&self.mu_c) {
            return Err(bad("mu_c", format!("must be in [0, 10], got {}", self.mu_c)));
        }
        if let Some(h) = self.h {
            check_finite("h", h)?;
            if h <= 0.0 {
                return Err(bad("h", format!("must be positive, got {h}")));
            }
        }
        if let Some(r) = self.pusher_radius {
            check_finite("pusher_radius", r)?;
            if !(r > 0.0 && r <= 0.1) {
                return Err(bad("pusher_radius", format!("must be in (0, 0.1] m, got {r}")));
            }
        }
        check_finite("max_substep", self.max_substep)?;
        if !(self.max_substep > 0.0 && self.max_substep <= 0.01) {
            return Err(bad(
                "max_substep",
                format!("must be in (0, 0.01] m, got {}", self.max_substep),
            ));
        }
        let w = &self.workspace;
        for v in w.min.iter().chain(w.max.iter()) {
            check_finite("workspace", *v)?;
        }
        if !(w.min[0] < w.max[0] && w.min[1] < w.max[1]) {
            return Err(bad("workspace", "min must be below max on both axes"));
        }
        check_finite("noise.sigma_xy", self.noise.sigma_xy)?;
        check_finite("noise.sigma_theta", self.noise.sigma_theta)?;
        if self.noise.sigma_xy < 0.0 || self.noise.sigma_theta < 0.0 {
            return Err(bad("noise", "standard deviations must not be negative"));
        }
        for (field, range) in [
            ("randomization.mu_c", self.randomization.mu_c),
            ("randomization.h_scale", self.randomization.h_scale),
        ] {
            if let Some([lo, hi]) = range {
                check_finite(field, lo)?;
                check_finite(field, hi)?;
                if !(lo >= 0.0 && lo <= hi) {
                    return Err(bad(field, format!("need 0 <= low <= high, got [{lo}, {hi}]")));
                }
            }
        }
        if let Some([lo, _]) = self.randomization.h_scale
            && lo <= 0.0
        {
            return Err(bad("randomization.h_scale", "the low end must be positive"));
        }
        Ok(())
    }
}

/// What one commanded pusher move did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Contact mode of the last sub-step.
    pub mode: ContactMode,
    /// Number of sub-steps in each mode: stick, slide, separate.
    pub substeps: [u32; 3],
}

/// One recorded state of a simulated push.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimSample {
    pub t: f64,
    pub pose: [f64; 3],
    pub pusher: [f64; 2],
    pub mode: ContactMode,
    /// The pose as measured, when pose noise is configured.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measured: Option<[f64; 3]>,
}

/// The quasi-static pusher–object simulator.
#[derive(Debug, Clone)]
pub struct Simulator {
    polygon: Polygon,
    com: Point2<f64>,
    ls: LimitSurface,
    mu_c: f64,
    radius: f64,
    config: SimConfig,
    pose: Pose,
    pusher: Point2<f64>,
    time: f64,
    noise_rng: ChaCha8Rng,
    /// The last closest-point query of a substep and its answer, so the
    /// next substep, which starts from the same point, does not project
    /// again (the polygon is fixed; the key is the query's exact bits).
    last_projection: Option<([u64; 2], Projection)>,
}

/// A closest-point query's answer: the boundary point (in {B}), the unit
/// normal from the disk into the object, the signed distance.
type Projection = (Point2<f64>, Vector2<f64>, f64);

/// The exact bits of a closest-point query: the key of
/// `Simulator::last_projection` (the same point gives the same answer).
fn query_bits(q: Point2<f64>) -> [u64; 2] {
    [q.x.to_bits(), q.y.to_bits()]
}

impl Simulator {
    /// A simulator for `object` with the object at the origin and the pusher
    /// far away. Per-episode parameters are drawn from `seed`.
    pub fn new(object: &Object, config: SimConfig, seed: u64) -> Result<Self, SimError> {
        config.validate()?;
        let mut param_rng = ChaCha8Rng::seed_from_u64(seed);
        param_rng.set_stream(1);
        let mut noise_rng = ChaCha8Rng::seed_from_u64(seed);
        noise_rng.set_stream(2);
        let mut h = config.h.unwrap_or(object.limit_surface().h);
        let mut mu_c = config.mu_c;
        if let Some([lo, hi]) = config.randomization.mu_c {
            mu_c = if hi > lo { param_rng.random_range(lo..=hi) } else { lo };
        }
        if let Some([lo, hi]) = config.randomization.h_scale {
            h *= if hi > lo { param_rng.random_range(lo..=hi) } else { lo };
        }
        let radius = config.pusher_radius.unwrap_or(object.pusher_radius());
        Ok(Simulator {
            polygon: object.polygon().clone(),
            com: object.com(),
            ls: LimitSurface::with_h(h),
            mu_c,
            radius,
            config,
            pose: Pose::default(),
            pusher: Point2::new(1e3, 1e3),
            time: 0.0,
            noise_rng,
            last_projection: None,
        })
    }

    /// Places the object and the pusher (disk centre, in {W}). Fails if the
    /// pusher would overlap the object.
    pub fn reset(&mut self, pose: Pose, pusher: Point2<f64>) -> Result<(), SimError> {
        for (field, v) in [("pose.x", pose.x), ("pose.y", pose.y), ("pose.theta", pose.theta)] {
            check_finite(field, v)?;
        }
        check_finite("pusher.x", pusher.x)?;
        check_finite("pusher.y", pusher.y)?;
        let gap = self.polygon.signed_distance(pose.to_body(pusher)) - self.radius;
        if gap < -1e-9 {
            return Err(bad(
                "pusher",
                format!("the pusher overlaps the object by {:.6} m", -gap),
            ));
        }
        self.pose = Pose::new(pose.x, pose.y, pose.theta);
        self.pusher = pusher;
        self.time = 0.0;
        Ok(())
    }

    /// Moves the pusher (disk centre, in {W}) without touching the object,
    /// as a lifted or relocating pusher does. Fails if it would overlap.
    pub fn place_pusher(&mut self, pusher: Point2<f64>) -> Result<(), SimError> {
        check_finite("pusher.x", pusher.x)?;
        check_finite("pusher.y", pusher.y)?;
        let gap = self.polygon.signed_distance(self.pose.to_body(pusher)) - self.radius;
        if gap < -1e-9 {
            return Err(bad(
                "pusher",
                format!("the pusher overlaps the object by {:.6} m", -gap),
            ));
        }
        self.pusher = pusher;
        Ok(())
    }

    /// Places the object at `pose` and the pusher touching push point `id`.
    pub fn reset_at_push_point(&mut self, object: &Object, pose: Pose, id: u32) -> Result<(), SimError> {
        let pp = object.push_point(id).ok_or_else(|| SimError::UnknownPushPoint {
            id,
            known: object
                .push_points()
                .iter()
                .map(|p| p.id.to_string())
                .collect::<Vec<_>>()
                .join(", "),
        })?;
        let centre = Pose::new(pose.x, pose.y, pose.theta).to_world(pp.pusher_centre(self.radius));
        self.reset(pose, centre)
    }

    /// True pose of {B} in {W}.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// The pose as a motion-capture system would report it: the true pose
    /// plus Gaussian noise from the configured [`PoseNoise`].
    pub fn measured_pose(&mut self) -> Pose {
        let PoseNoise { sigma_xy, sigma_theta } = self.config.noise;
        let mut p = self.pose;
        if sigma_xy > 0.0
            && let Ok(n) = Normal::new(0.0, sigma_xy)
        {
            p.x += n.sample(&mut self.noise_rng);
            p.y += n.sample(&mut self.noise_rng);
        }
        if sigma_theta > 0.0
            && let Ok(n) = Normal::new(0.0, sigma_theta)
        {
            p.theta = wrap_angle(p.theta + n.sample(&mut self.noise_rng));
        }
        p
    }

    /// Pusher disk centre in {W}.
    pub fn pusher(&self) -> Point2<f64> {
        self.pusher
    }

    pub fn time(&self) -> f64 {
        self.time
    }

    /// This episode's pusher–object friction coefficient.
    pub fn mu_c(&self) -> f64 {
        self.mu_c
    }

    /// This episode's limit surface.
    pub fn limit_surface(&self) -> LimitSurface {
        self.ls
    }

    pub fn pusher_radius(&self) -> f64 {
        self.radius
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Whether the object's frame origin has left the workspace (the
    /// paper's state is the position of {B}, Sec. 3.3).
    pub fn out_of_workspace(&self) -> bool {
        !self.config.workspace.contains(self.pose.x, self.pose.y)
    }

    /// Gap between the pusher disk and the object (negative: overlap).
    pub fn gap(&self) -> f64 {
        self.polygon.signed_distance(self.pose.to_body(self.pusher)) - self.radius
    }

    /// Moves the pusher by `displacement` (in {W}) over `dt` seconds.
    pub fn step(&mut self, displacement: Vector2<f64>, dt: f64) -> Result<StepReport, SimError> {
        check_finite("displacement.x", displacement.x)?;
        check_finite("displacement.y", displacement.y)?;
        check_finite("dt", dt)?;
        let len = displacement.norm();
        let n = ((len / self.config.max_substep).ceil() as u32).max(1);
        let d = displacement / n as f64;
        let mut report = StepReport {
            mode: ContactMode::Separate,
            substeps: [0; 3],
        };
        for _ in 0..n {
            let mode = self.substep(d);
            report.mode = mode;
            report.substeps[match mode {
                ContactMode::Stick => 0,
                ContactMode::Slide => 1,
                ContactMode::Separate => 2,
            }] += 1;
        }
        self.time += dt;
        Ok(report)
    }

    /// Moves the pusher at constant `velocity` (in {W}) for `seconds`,
    /// recording a sample every `record_dt` seconds (and the start).
    pub fn push_constant(
        &mut self,
        velocity: Vector2<f64>,
        seconds: f64,
        record_dt: f64,
    ) -> Result<Vec<SimSample>, SimError> {
        check_finite("velocity.x", velocity.x)?;
        check_finite("velocity.y", velocity.y)?;
        check_finite("seconds", seconds)?;
        check_finite("record_dt", record_dt)?;
        if !(0.0..=3600.0).contains(&seconds) {
            return Err(bad("seconds", format!("must be in [0, 3600], got {seconds}")));
        }
        if record_dt.is_nan() || record_dt <= 0.0 {
            return Err(bad("record_dt", format!("must be positive, got {record_dt}")));
        }
        let steps = (seconds / record_dt).round().max(1.0) as usize;
        if steps > 1_000_000 {
            return Err(bad("record_dt", "more than 1,000,000 samples asked for"));
        }
        let dt = seconds / steps as f64;
        let start_mode = if self.gap() <= CONTACT_TOLERANCE && velocity.norm() > 0.0 {
            self.contact_response(self.pose.vec_to_body(velocity))
                .map_or(ContactMode::Separate, |r| r.mode)
        } else {
            ContactMode::Separate
        };
        let mut out = Vec::with_capacity(steps + 1);
        let first = self.sample(start_mode);
        out.push(first);
        for _ in 0..steps {
            let r = self.step(velocity * dt, dt)?;
            let s = self.sample(r.mode);
            out.push(s);
        }
        Ok(out)
    }

    fn sample(&mut self, mode: ContactMode) -> SimSample {
        let noisy = self.config.noise.sigma_xy > 0.0 || self.config.noise.sigma_theta > 0.0;
        let measured = noisy.then(|| self.measured_pose().as_array());
        SimSample {
            t: self.time,
            pose: self.pose.as_array(),
            pusher: [self.pusher.x, self.pusher.y],
            mode,
            measured,
        }
    }

    /// The motion cone at the current contact, if the pusher touches.
    pub fn contact(&self) -> Option<MotionCone> {
        let q = self.pose.to_body(self.pusher);
        (self.gap_body(q) <= CONTACT_TOLERANCE).then(|| self.cone_at(q))
    }

    /// Gap between the pusher disk centred at `q` (in {B}) and the object.
    fn gap_body(&self, q: Point2<f64>) -> f64 {
        self.polygon.signed_distance(q) - self.radius
    }

    /// Closest boundary point to `q` (in {B}) and the unit normal pointing
    /// from the disk into the object there.
    fn closest_with_normal(&self, q: Point2<f64>) -> Projection {
        let (bp, inside) = self.polygon.project_and_contains(q);
        let sd = if inside { -bp.distance } else { bp.distance };
        let n = if inside || bp.distance < 1e-12 {
            self.polygon.inward_normal(bp.edge)
        } else {
            (bp.point - q) / bp.distance
        };
        (bp.point, n, sd)
    }

    /// The motion cone at the boundary point closest to the disk at `q`.
    fn cone_at(&self, q: Point2<f64>) -> MotionCone {
        let (p, n, _) = self.closest_with_normal(q);
        MotionCone::new(p - self.com, n, self.mu_c, self.ls)
    }

    fn contact_response(&self, u_body: Vector2<f64>) -> Option<crate::motion_cone::ContactResponse> {
        self.contact().map(|mc| mc.respond(u_body))
    }

    fn substep(&mut self, d: Vector2<f64>) -> ContactMode {
        let q = self.pose.to_body(self.pusher);
        let u = self.pose.vec_to_body(d);
        let mut remaining = 1.0;
        // One projection of `q` gives the gap (`gap_body`) and, when the
        // disk touches already, the cone there (`cone_at`); the previous
        // substep's last projection was usually of this very point.
        let (p, n, sd) = match self.last_projection.take() {
            Some((k, projection)) if k == query_bits(q) => projection,
            _ => self.closest_with_normal(q),
        };
        let mut start_cone = None;
        if sd - self.radius <= CONTACT_TOLERANCE {
            start_cone = Some(MotionCone::new(p - self.com, n, self.mu_c, self.ls));
        } else {
            if self.gap_body(q + u) > CONTACT_TOLERANCE {
                self.pusher += d;
                return ContactMode::Separate;
            }
            // Time of impact by bisection on the gap along the move; `hi`
            // is the touching side of the bracket.
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..50 {
                let mid = 0.5 * (lo + hi);
                if self.gap_body(q + u * mid) > CONTACT_TOLERANCE {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            self.pusher += d * hi;
            remaining = 1.0 - hi;
        }
        let mc = match start_cone {
            Some(mc) => mc,
            None => self.cone_at(self.pose.to_body(self.pusher)),
        };
        let response = mc.respond(u * remaining);
        self.pusher += d * remaining;
        if response.mode == ContactMode::Separate {
            self.restore_contact(false);
        } else {
            self.apply_twist(response.twist);
            self.restore_contact(true);
        }
        response.mode
    }

    /// Removes the O(step²) error left by integrating a straight pusher
    /// path against a rotating object: the object is moved along the
    /// contact normal until the disk just touches it. With `close_gap` a gap
    /// is closed as well (the contact was pushing, so it persists); without,
    /// only an overlap is removed.
    fn restore_contact(&mut self, close_gap: bool) {
        // Several passes: a disk wedged in a concave corner touches two
        // edges, and moving out of one can press into the other; each pass
        // removes the overlap at the current closest point (and a pass
        // converges at once for a single contact).
        for pass in 0..8 {
            let q = self.pose.to_body(self.pusher);
            let projection = self.closest_with_normal(q);
            let (_, n_body, sd) = projection;
            let overlap = self.radius - sd;
            let close = close_gap && pass == 0 && overlap < 0.0 && -overlap <= 10.0 * CONTACT_TOLERANCE;
            if overlap <= 1e-12 && !close {
                // Nothing moves after this query: the next substep starts here.
                self.last_projection = Some((query_bits(q), projection));
                break;
            }
            let shift = self.pose.vec_to_world(n_body) * overlap;
            self.pose = Pose::new(self.pose.x + shift.x, self.pose.y + shift.y, self.pose.theta);
        }
    }

    /// Integrates a constant body twist `(vx, vy, ω)` at the CoM exactly.
    fn apply_twist(&mut self, twist: Vector3<f64>) {
        let (vx, vy, w) = (twist.x, twist.y, twist.z);
        let (s, c) = if w.abs() < 1e-9 {
            // Series of sin(w)/w and (1 - cos w)/w.
            (1.0 - w * w / 6.0, w / 2.0 - w * w * w / 24.0)
        } else {
            (w.sin() / w, (1.0 - w.cos()) / w)
        };
        let disp_body = Vector2::new(s * vx - c * vy, c * vx + s * vy);
        let com_world = self.pose.to_world(self.com) + self.pose.rotation() * disp_body;
        let theta = self.pose.theta + w;
        let pos = com_world - Rotation2::new(theta) * self.com.coords;
        self.pose = Pose::new(pos.x, pos.y, theta);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_errors_name_the_field() {
        let c = SimConfig {
            mu_c: -0.1,
            ..SimConfig::default()
        };
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "mu_c: must be in [0, 10], got -0.1"
        );
        let c = SimConfig {
            max_substep: 0.0,
            ..SimConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().starts_with("max_substep:"));
        let c = SimConfig {
            randomization: Randomization {
                mu_c: Some([0.5, 0.4]),
                h_scale: None,
            },
            ..SimConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().starts_with("randomization.mu_c:"));
        let c = SimConfig {
            workspace: Workspace {
                min: [0.0, 0.0],
                max: [0.0, 1.0],
            },
            ..SimConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().starts_with("workspace:"));
    }

    #[test]
    fn overlapping_reset_is_refused() {
        let obj = Object::builtin("T").unwrap();
        let mut sim = Simulator::new(&obj, SimConfig::default(), 1).unwrap();
        let err = sim.reset(Pose::default(), Point2::new(0.0, 0.0)).unwrap_err();
        assert!(err.to_string().starts_with("pusher: the pusher overlaps"), "{err}");
    }
}
