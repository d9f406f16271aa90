//! The physical world of a simulated cell, in rapier3d: a table, the object
//! as a prism of its footprint, and a kinematic pusher sphere.
//!
//! {W} is rapier's world frame: the table top is the plane z = 0, z up,
//! gravity −9.81 m/s² along z. The object's rigid body frame is {B} at table
//! level (its colliders span 0 ≤ z ≤ height), so the body's translation and
//! yaw are the object pose (x, y, θ) that the mocap reports. See the crate
//! documentation for the modelling choices.

use crate::decompose::convex_pieces;
use crate::error::SimError;
use rapier3d::prelude::*;
use switchpush_core::{Object, wrap_angle};

/// The physical parameters of a simulated cell.
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsConfig {
    /// Fixed physics step (s). Default 1/480 s; at most 0.01 s.
    pub dt: f64,
    /// Object mass (kg). Default 0.2.
    pub mass: f64,
    /// Object–table Coulomb friction. Default 0.3.
    pub mu_table: f64,
    /// Pusher–object Coulomb friction μ_c. Default 0.6 (paper, Table 3).
    pub mu_pusher: f64,
    /// Height of the object's prism (m). Default 0.03.
    pub height: f64,
    /// Radius of the pusher sphere (m), the description's `pusher_radius`.
    /// Default 0.012.
    pub pusher_radius: f64,
    /// Gap between the lifted pusher's bottom and the object's top (m).
    /// Default 0.01.
    pub lift_clearance: f64,
    /// Vertical speed of LIFT and LOWER (m/s). Default 0.25 (0.15 s for
    /// the default heights, well under the command timeout).
    pub lift_speed: f64,
    /// Velocity-solver iterations per step. Default 8.
    pub solver_iterations: usize,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        PhysicsConfig {
            dt: 1.0 / 480.0,
            mass: 0.2,
            mu_table: 0.3,
            mu_pusher: 0.6,
            height: 0.03,
            pusher_radius: 0.012,
            lift_clearance: 0.01,
            lift_speed: 0.25,
            solver_iterations: 8,
        }
    }
}

impl PhysicsConfig {
    /// Checks every field; the error names it (`physics.<field>`).
    pub fn validate(&self) -> Result<(), SimError> {
        let positive = |f: &str, v: f64, max: f64| {
            if v.is_finite() && v > 0.0 && v <= max {
                Ok(())
            } else {
                Err(SimError::config(
                    format!("physics.{f}"),
                    format!("must be in (0, {max}], got {v}"),
                ))
            }
        };
        positive("dt", self.dt, 0.01)?;
        positive("mass", self.mass, 100.0)?;
        positive("height", self.height, 1.0)?;
        positive("pusher_radius", self.pusher_radius, 0.2)?;
        positive("lift_clearance", self.lift_clearance, 1.0)?;
        positive("lift_speed", self.lift_speed, 10.0)?;
        for (f, v) in [("mu_table", self.mu_table), ("mu_pusher", self.mu_pusher)] {
            if !(v.is_finite() && (0.0..=5.0).contains(&v)) {
                return Err(SimError::config(
                    format!("physics.{f}"),
                    format!("must be in [0, 5], got {v}"),
                ));
            }
        }
        if !(1..=100).contains(&self.solver_iterations) {
            return Err(SimError::config(
                "physics.solver_iterations",
                format!("must be 1 to 100, got {}", self.solver_iterations),
            ));
        }
        Ok(())
    }

    /// The pusher centre's height when lowered: the object's mid-height.
    pub fn lowered_z(&self) -> f64 {
        self.height / 2.0
    }

    /// The pusher centre's height when lifted, clear of the object.
    pub fn lifted_z(&self) -> f64 {
        self.height + self.pusher_radius + self.lift_clearance
    }
}

/// A table, an object and a kinematic pusher, stepped at a fixed dt.
pub struct World {
    pw: PhysicsWorld,
    config: PhysicsConfig,
    object: RigidBodyHandle,
    parts: Vec<ColliderHandle>,
    part_polygons: Vec<Vec<[f64; 2]>>,
    table: ColliderHandle,
    pusher: RigidBodyHandle,
    pusher_collider: ColliderHandle,
    /// The pusher centre in {W}, authoritative in f64.
    pusher_pos: [f64; 3],
    steps: u64,
}

fn v3(x: f64, y: f64, z: f64) -> Vector {
    Vector::new(x as f32, y as f32, z as f32)
}

impl World {
    /// A world with the object at rest at `pose` (x, y, θ of {B} in {W})
    /// and the pusher centre at (`pusher[0]`, `pusher[1]`), lifted or
    /// lowered.
    pub fn new(
        object: &Object,
        config: &PhysicsConfig,
        pose: [f64; 3],
        pusher: [f64; 2],
        lifted: bool,
    ) -> Result<World, SimError> {
        config.validate()?;
        if !pose.iter().chain(pusher.iter()).all(|v| v.is_finite()) {
            return Err(SimError::config(
                "pose",
                "object pose and pusher position must be finite",
            ));
        }
        let footprint = object.polygon().to_xy();
        let pieces = convex_pieces(&footprint).ok_or_else(|| SimError::Geometry {
            object: object.name().to_string(),
            message: "the footprint is not a simple polygon: no convex decomposition".into(),
        })?;
        let mut pw = PhysicsWorld::new();
        pw.gravity = Vector::new(0.0, 0.0, -9.81);
        let ip = &mut pw.integration_parameters;
        ip.dt = config.dt as f32;
        // Objects are ~0.1 m: scale rapier's tolerances (slop 0.5 mm,
        // contact prediction 2 mm) to them instead of to 1 m.
        ip.length_unit = 0.1;
        ip.num_solver_iterations = config.solver_iterations;
        // One Coulomb cone per contact point, so the table's friction is
        // distributed over the footprint's contacts (the friction torque the
        // limit surface abstracts emerges from it), and every part keeps
        // its own contacts.
        ip.friction_model = FrictionModel::Coulomb;
        ip.contact_clustering = false;
        // Recycled contacts may be stale by millimetres: never for pushing.
        ip.contact_recycling = false;

        // The table: a thick fixed slab whose top is z = 0.
        let (_, table) = pw.insert(
            RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.05)),
            ColliderBuilder::cuboid(2.0, 2.0, 0.05)
                .friction(config.mu_table as f32)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .restitution(0.0),
        );

        // The object: mass properties of a uniform prism about the
        // object's CoM; colliders massless.
        let poly = object.polygon();
        let area = poly.area();
        let com = object.com();
        let m2 = poly.second_moments();
        let d = com - poly.centroid();
        let h = config.height;
        let per_area = config.mass / area;
        let izz = per_area * (m2.polar() + area * d.norm_squared());
        let ixx = per_area * (m2.ixx + area * d.y * d.y) + config.mass * h * h / 12.0;
        let iyy = per_area * (m2.iyy + area * d.x * d.x) + config.mass * h * h / 12.0;
        let mprops = MassProperties::new(v3(com.x, com.y, h / 2.0), config.mass as f32, v3(ixx, iyy, izz));
        let body = RigidBodyBuilder::dynamic()
            .translation(v3(pose[0], pose[1], 0.0))
            .rotation(v3(0.0, 0.0, pose[2]))
            // All six degrees of freedom stay free: the tilt, however
            // small, is what balances the table's normal forces about the
            // CoM (locking it leaves the pressure distribution to the
            // solver, and a T pushed through its CoM then turns).
            .additional_mass_properties(mprops)
            .can_sleep(true);
        let object_handle = pw.insert_body(body);
        let mut parts = Vec::with_capacity(pieces.len());
        for (k, piece) in pieces.iter().enumerate() {
            let pts: Vec<Vector> = piece
                .iter()
                .flat_map(|p| [v3(p[0], p[1], 0.0), v3(p[0], p[1], h)])
                .collect();
            let builder = ColliderBuilder::convex_hull(&pts).ok_or_else(|| SimError::Geometry {
                object: object.name().to_string(),
                message: format!("convex part {k} is degenerate"),
            })?;
            let collider = builder
                .density(0.0)
                .friction(1.0)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .restitution(0.0);
            parts.push(pw.insert_collider(collider, Some(object_handle)));
        }

        // The pusher: a position-based kinematic sphere.
        let z = if lifted { config.lifted_z() } else { config.lowered_z() };
        let (pusher_body, pusher_collider) = pw.insert(
            RigidBodyBuilder::kinematic_position_based().translation(v3(pusher[0], pusher[1], z)),
            ColliderBuilder::ball(config.pusher_radius as f32)
                .friction(config.mu_pusher as f32)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .restitution(0.0),
        );
        Ok(World {
            pw,
            config: config.clone(),
            object: object_handle,
            parts,
            part_polygons: pieces,
            table,
            pusher: pusher_body,
            pusher_collider,
            pusher_pos: [pusher[0], pusher[1], z],
            steps: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PhysicsConfig {
        &self.config
    }

    /// Advances one step of `dt`, the pusher moving (kinematically) to
    /// `pusher_next` during it.
    pub fn step_to(&mut self, pusher_next: [f64; 3]) {
        self.pusher_pos = pusher_next;
        let [x, y, z] = pusher_next;
        if let Some(b) = self.pw.bodies.get_mut(self.pusher) {
            b.set_next_kinematic_translation(v3(x, y, z));
        }
        self.pw.step();
        self.steps += 1;
    }

    /// Advances one step with the pusher held still.
    pub fn step(&mut self) {
        self.step_to(self.pusher_pos);
    }

    /// Advances one step, moving the pusher toward `target` at `speed`
    /// (m/s) in a straight line. Returns true once the pusher is there.
    pub fn drive(&mut self, target: [f64; 3], speed: f64) -> bool {
        let (next, arrived) = advance(self.pusher_pos, target, speed * self.config.dt);
        self.step_to(next);
        arrived
    }

    /// Simulated time since the world was built (s).
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.config.dt
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The object's true pose (x, y, θ) of {B} in {W}, θ in (−π, π].
    pub fn object_pose(&self) -> [f64; 3] {
        let Some(b) = self.pw.bodies.get(self.object) else {
            return [f64::NAN; 3];
        };
        let t = b.translation();
        let ax = *b.rotation() * Vector::X;
        [t.x as f64, t.y as f64, wrap_angle((ax.y as f64).atan2(ax.x as f64))]
    }

    /// The height of the object's frame above the table (m): 0 at rest,
    /// up to rapier's contact slop.
    pub fn object_z(&self) -> f64 {
        self.pw
            .bodies
            .get(self.object)
            .map_or(f64::NAN, |b| b.translation().z as f64)
    }

    /// The object's linear speed in the plane (m/s) and yaw rate (rad/s).
    pub fn object_velocity(&self) -> (f64, f64) {
        let Some(b) = self.pw.bodies.get(self.object) else {
            return (f64::NAN, f64::NAN);
        };
        let v = b.linvel();
        ((v.x as f64).hypot(v.y as f64), b.angvel().z as f64)
    }

    /// Whether the object's body is asleep (at rest, not simulated).
    pub fn object_sleeping(&self) -> bool {
        self.pw.bodies.get(self.object).is_some_and(|b| b.is_sleeping())
    }

    /// The pusher's centre in {W}.
    pub fn pusher_position(&self) -> [f64; 3] {
        self.pusher_pos
    }

    /// Whether the pusher touches the object.
    pub fn pusher_touching(&self) -> bool {
        self.parts_touching_pusher().iter().any(|t| *t)
    }

    /// The convex parts of the footprint, in {B}, one collider each.
    pub fn parts(&self) -> &[Vec<[f64; 2]>] {
        &self.part_polygons
    }

    /// Whether two colliders touch: a contact point closer than 0.1 mm
    /// (rapier also keeps speculative contacts up to 2 mm apart; those do
    /// not count).
    fn touching(&self, a: ColliderHandle, b: ColliderHandle) -> bool {
        self.pw
            .narrow_phase
            .contact_pair(a, b)
            .is_some_and(|p| p.manifolds().iter().any(|m| m.points.iter().any(|c| c.dist <= 1e-4)))
    }

    /// For each part, whether it rests on the table with a normal force
    /// (active contacts and a positive contact impulse in the last step).
    pub fn parts_on_table(&self) -> Vec<bool> {
        self.parts
            .iter()
            .map(|&c| {
                self.pw
                    .narrow_phase
                    .contact_pair(c, self.table)
                    .is_some_and(|p| p.has_any_active_contact() && p.total_impulse_magnitude() > 0.0)
            })
            .collect()
    }

    /// For each part, whether the pusher touches it.
    pub fn parts_touching_pusher(&self) -> Vec<bool> {
        self.parts
            .iter()
            .map(|&c| self.touching(c, self.pusher_collider))
            .collect()
    }

    /// Puts the object at rest at `pose` and the pusher at `pusher`
    /// (teleporting both).
    pub fn reset(&mut self, pose: [f64; 3], pusher: [f64; 3]) {
        if let Some(b) = self.pw.bodies.get_mut(self.object) {
            b.set_position(
                Pose::from_parts(v3(pose[0], pose[1], 0.0), Rotation::from_rotation_z(pose[2] as f32)),
                true,
            );
            b.set_linvel(Vector::ZERO, true);
            b.set_angvel(Vector::ZERO, true);
        }
        if let Some(b) = self.pw.bodies.get_mut(self.pusher) {
            b.set_position(Pose::from_translation(v3(pusher[0], pusher[1], pusher[2])), true);
        }
        self.pusher_pos = pusher;
    }
}

/// One step of straight-line motion from `from` toward `to` covering at
/// most `max_step`; returns the new position and whether it is `to`.
pub fn advance(from: [f64; 3], to: [f64; 3], max_step: f64) -> ([f64; 3], bool) {
    let d = [to[0] - from[0], to[1] - from[1], to[2] - from[2]];
    let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if dist <= max_step || !dist.is_finite() {
        return (to, true);
    }
    let k = max_step / dist;
    ([from[0] + d[0] * k, from[1] + d[1] * k, from[2] + d[2] * k], false)
}
