//! The physical world of a simulated cell, in rapier3d: a table, the object
//! as a prism of its footprint, and a pusher sphere (exact, or lagging its
//! reference through a PD law).
//!
//! {W} is rapier's world frame: the table top is the plane z = 0, z up,
//! gravity −9.81 m/s² along z. The object's rigid body frame is {B} at table
//! level (its colliders span 0 ≤ z ≤ height), so the body's translation and
//! yaw are the object pose (x, y, θ) that the mocap reports. See the crate
//! documentation for the modelling choices, and [`crate::variation`] for
//! the physics that differ from the training simulator.
//!
//! The pusher has a *reference* (where the cell's command logic puts it)
//! and an *actual* position (where it is, what the cell reports). With
//! [`PusherDrive::Kinematic`] they are the same; with [`PusherDrive::Pd`]
//! the actual follows the reference through ẍ = k_p (r − x) − k_v ẋ in the
//! plane, and [`World::step_with`] holds the logic's completion until the
//! actual pusher has arrived ([`ARRIVAL_TOLERANCE_M`], [`ARRIVAL_SPEED`]).

use crate::decompose::convex_pieces;
use crate::error::SimError;
use crate::logic::CellLogic;
use crate::msg::{CommandMode, PusherCommand};
use crate::variation::{FrictionField, PhysicsVariation, PusherDrive};
use rapier3d::prelude::*;
use switchpush_core::{Object, wrap_angle};

/// A motion is complete when the actual pusher centre is this close to
/// its target (m): protocol revision 2, decision 4.
pub const ARRIVAL_TOLERANCE_M: f64 = 1e-3;
/// ... and slower than this (m/s).
pub const ARRIVAL_SPEED: f64 = 5e-3;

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
    /// Physics that differ from the training simulator (default: none).
    pub variation: PhysicsVariation,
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
            variation: PhysicsVariation::default(),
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
        self.variation.validate(self.dt)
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
    hooks: SupportFriction,
    config: PhysicsConfig,
    object: RigidBodyHandle,
    parts: Vec<ColliderHandle>,
    /// The colliders the pusher touches: the parts, or with a split
    /// support the footprint's convex pieces.
    shape: Vec<ColliderHandle>,
    part_polygons: Vec<Vec<[f64; 2]>>,
    /// Each part's weight of the table friction (pressure gradient).
    part_weights: Vec<f64>,
    /// The body's centre of mass in {B}.
    com: [f64; 2],
    table: ColliderHandle,
    pusher: RigidBodyHandle,
    pusher_collider: ColliderHandle,
    /// The pusher centre in {W}, authoritative in f64.
    pusher_pos: [f64; 3],
    /// Where the command logic puts the pusher; = `pusher_pos` when exact.
    pusher_ref: [f64; 3],
    /// The pusher's actual velocity (m/s).
    pusher_vel: [f64; 3],
    /// Whether [`World::step_with`] last stepped a motion of the logic.
    line_active: bool,
    /// The target of the last MOVE_TO/PUSH_STEP accepted (keepalives).
    line_target: Option<[f64; 2]>,
    steps: u64,
}

/// Collision groups with a split support: the grid cells touch only the
/// table, the footprint's convex pieces only the pusher. The table is in
/// its own group only (a collider in every group would meet the pieces).
const SUPPORT: Group = Group::GROUP_1;
const SHAPE: Group = Group::GROUP_2;
const PUSHER: Group = Group::GROUP_3;
const TABLE: Group = Group::GROUP_4;

/// The contact hook of a split support: sets each table–part manifold's
/// friction to μ_table · weight(part) · field(contact points).
struct SupportFriction {
    active: bool,
    table: Option<ColliderHandle>,
    mu_table: f64,
    field: Option<FrictionField>,
}

impl PhysicsHooks for SupportFriction {
    fn modify_solver_contacts(&self, ctx: &mut ContactModificationContext) {
        let Some(table) = self.table.filter(|_| self.active) else {
            return;
        };
        let part = if ctx.collider1 == table {
            ctx.collider2
        } else if ctx.collider2 == table {
            ctx.collider1
        } else {
            return;
        };
        let weight = ctx.colliders.get(part).map_or(1.0, |c| weight_of(c.user_data));
        let field = self.field;
        let Some(m) = ctx.rigid_mut() else {
            return;
        };
        let factor = match field {
            Some(f) if !m.solver_contacts.is_empty() => {
                let n = m.solver_contacts.len() as f64;
                let (sx, sy) = m.solver_contacts.iter().fold((0.0, 0.0), |(x, y), c| {
                    (
                        x + (c.anchor1.x + c.anchor2.x) as f64 / 2.0,
                        y + (c.anchor1.y + c.anchor2.y) as f64 / 2.0,
                    )
                });
                f.factor(sx / n, sy / n)
            }
            _ => 1.0,
        };
        *m.friction = (self.mu_table * weight * factor).max(0.0) as f32;
    }
}

/// A part's friction weight, stored in its collider's user data.
fn weight_of(user_data: u128) -> f64 {
    f32::from_bits(user_data as u32) as f64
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
        let mut pieces = convex_pieces(&footprint).ok_or_else(|| SimError::Geometry {
            object: object.name().to_string(),
            message: "the footprint is not a simple polygon: no convex decomposition".into(),
        })?;
        let var = &config.variation;
        // The footprint's own convex pieces: what the pusher touches.
        let shape_pieces = pieces.clone();
        if var.split_support() {
            pieces = split_on_grid(&pieces, var.support_cell);
        }
        let com = object.com();
        let com = [com.x + var.com_offset[0], com.y + var.com_offset[1]];
        let part_weights = support_weights(&pieces, com, var);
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

        // The table: a thick fixed slab whose top is z = 0. With a split
        // support, its contacts go through the friction hook.
        let split = var.split_support();
        let (_, table) = pw.insert(
            RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, -0.05)),
            ColliderBuilder::cuboid(2.0, 2.0, 0.05)
                .collision_groups(InteractionGroups::new(TABLE, Group::ALL, InteractionTestMode::And))
                .friction(config.mu_table as f32)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .restitution(0.0)
                .active_hooks(if split {
                    ActiveHooks::MODIFY_SOLVER_CONTACTS
                } else {
                    ActiveHooks::empty()
                }),
        );

        // The object: mass properties of a uniform prism about the
        // registered CoM, moved by the CoM offset (inertia kept: a few mm
        // change it by < 1 %); colliders massless.
        let poly = object.polygon();
        let area = poly.area();
        let registered = object.com();
        let m2 = poly.second_moments();
        let d = registered - poly.centroid();
        let h = config.height;
        let per_area = config.mass / area;
        let izz = per_area * (m2.polar() + area * d.norm_squared());
        let ixx = per_area * (m2.ixx + area * d.y * d.y) + config.mass * h * h / 12.0;
        let iyy = per_area * (m2.iyy + area * d.x * d.x) + config.mass * h * h / 12.0;
        let mprops = MassProperties::new(v3(com[0], com[1], h / 2.0), config.mass as f32, v3(ixx, iyy, izz));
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
        // A massless prism of height `h` over a convex piece, in `groups`.
        let prism = |k: usize, piece: &[[f64; 2]], groups: InteractionGroups, user_data: u128| {
            let pts: Vec<Vector> = piece
                .iter()
                .flat_map(|p| [v3(p[0], p[1], 0.0), v3(p[0], p[1], h)])
                .collect();
            let builder = ColliderBuilder::convex_hull(&pts).ok_or_else(|| SimError::Geometry {
                object: object.name().to_string(),
                message: format!("convex part {k} is degenerate"),
            })?;
            Ok::<_, SimError>(
                builder
                    .density(0.0)
                    .friction(1.0)
                    .friction_combine_rule(CoefficientCombineRule::Multiply)
                    .restitution(0.0)
                    .collision_groups(groups)
                    .user_data(user_data),
            )
        };
        let support_groups = if split {
            InteractionGroups::new(SUPPORT, TABLE, InteractionTestMode::And)
        } else {
            InteractionGroups::all()
        };
        let mut parts = Vec::with_capacity(pieces.len());
        for (k, piece) in pieces.iter().enumerate() {
            let weight = (part_weights[k] as f32).to_bits() as u128;
            parts.push(pw.insert_collider(prism(k, piece, support_groups, weight)?, Some(object_handle)));
        }
        // A split support's grid cells carry the table contact only: a
        // sphere pressed on the seam between two cells meets their inner
        // faces and slides into the object between them (seen: the pusher
        // embedded 12 mm deep, carrying the object along a relocation). The
        // pusher collides with the footprint's own convex pieces instead,
        // which never touch the table.
        let shape = if split {
            let groups = InteractionGroups::new(SHAPE, PUSHER, InteractionTestMode::And);
            let mut shape = Vec::with_capacity(shape_pieces.len());
            for (k, piece) in shape_pieces.iter().enumerate() {
                shape.push(pw.insert_collider(prism(k, piece, groups, 0)?, Some(object_handle)));
            }
            shape
        } else {
            parts.clone()
        };

        // The pusher: a position-based kinematic sphere.
        let z = if lifted { config.lifted_z() } else { config.lowered_z() };
        let (pusher_body, pusher_collider) = pw.insert(
            RigidBodyBuilder::kinematic_position_based().translation(v3(pusher[0], pusher[1], z)),
            ColliderBuilder::ball(config.pusher_radius as f32)
                .friction(config.mu_pusher as f32)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .restitution(0.0)
                .collision_groups(InteractionGroups::new(PUSHER, SHAPE | TABLE, InteractionTestMode::And)),
        );
        Ok(World {
            pw,
            hooks: SupportFriction {
                active: split,
                table: Some(table),
                mu_table: config.mu_table,
                field: var.friction_field,
            },
            config: config.clone(),
            object: object_handle,
            parts,
            shape,
            part_polygons: pieces,
            part_weights,
            com,
            table,
            pusher: pusher_body,
            pusher_collider,
            pusher_pos: [pusher[0], pusher[1], z],
            pusher_ref: [pusher[0], pusher[1], z],
            pusher_vel: [0.0; 3],
            line_active: false,
            line_target: None,
            steps: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PhysicsConfig {
        &self.config
    }

    /// Advances one step of `dt`, the pusher's reference moving to
    /// `reference` during it: the pusher goes exactly there (kinematic) or
    /// follows it through the PD law in the plane (the height is exact).
    pub fn step_to(&mut self, reference: [f64; 3]) {
        let dt = self.config.dt;
        let old = self.pusher_pos;
        let mut next = reference;
        if let PusherDrive::Pd { kp, kv } = self.config.variation.drive {
            // Semi-implicit Euler of ẍ = kp (r − x) − kv ẋ.
            for i in 0..2 {
                let a = kp * (reference[i] - old[i]) - kv * self.pusher_vel[i];
                self.pusher_vel[i] += a * dt;
                next[i] = old[i] + self.pusher_vel[i] * dt;
            }
        } else {
            for i in 0..2 {
                self.pusher_vel[i] = (next[i] - old[i]) / dt;
            }
        }
        self.pusher_vel[2] = (next[2] - old[2]) / dt;
        self.pusher_ref = reference;
        self.pusher_pos = next;
        let [x, y, z] = next;
        if let Some(b) = self.pw.bodies.get_mut(self.pusher) {
            b.set_next_kinematic_translation(v3(x, y, z));
        }
        self.pw.step_with_events(&self.hooks, &());
        self.steps += 1;
    }

    /// Advances one step with the pusher's reference held still.
    pub fn step(&mut self) {
        self.step_to(self.pusher_ref);
    }

    /// Advances one step, moving the pusher's reference toward `target`
    /// at `speed` (m/s) in a straight line. Returns true once the
    /// reference is there (the actual pusher, if it lags, is not yet).
    pub fn drive(&mut self, target: [f64; 3], speed: f64) -> bool {
        let (next, arrived) = advance(self.pusher_ref, target, speed * self.config.dt);
        self.step_to(next);
        arrived
    }

    /// One step of the pusher as the cell's command `logic` drives it: the
    /// logic is given the *actual* pusher position and returns the
    /// reference (its own straight line at the commanded speed, or where it
    /// holds); the pusher follows the reference, exactly or through the PD
    /// law. The logic judges completion on the actual position (within
    /// 1 mm of the target and slower than 5 mm/s, docs/cell-protocol.md),
    /// starts a new line where the pusher actually is, and holds where it
    /// was when a motion stops, so a PD pusher brakes there.
    pub fn step_with(&mut self, logic: &mut CellLogic) {
        let reference = logic.next_pusher(self.pusher_pos, self.config.dt);
        self.step_to(reference);
    }

    /// Tells the pusher drive that the logic accepted `cmd` (`was_moving`:
    /// whether a motion was in force before it). A new MOVE_TO/PUSH_STEP
    /// starts from the actual pusher (decision 5); a keepalive (the same
    /// target while moving) leaves the reference alone (decision 2); any
    /// other accepted command stops the horizontal reference where the
    /// pusher is (decision 8).
    pub fn command_accepted(&mut self, cmd: &PusherCommand, was_moving: bool) {
        match CommandMode::try_from(cmd.mode) {
            Ok(CommandMode::MoveTo | CommandMode::PushStep) => {
                let target = [cmd.x, cmd.y];
                if !(was_moving && self.line_target == Some(target)) {
                    self.hold_pusher();
                    self.line_target = Some(target);
                }
            }
            _ => {
                self.hold_pusher();
                self.line_target = None;
            }
        }
    }

    /// Puts the reference where the pusher is in the plane (its height
    /// is the reference's anyway).
    pub fn hold_pusher(&mut self) {
        self.pusher_ref[0] = self.pusher_pos[0];
        self.pusher_ref[1] = self.pusher_pos[1];
    }

    /// Whether the pusher may lag its reference (a PD drive).
    pub fn pusher_lags(&self) -> bool {
        !matches!(self.config.variation.drive, PusherDrive::Kinematic)
    }

    /// Whether the actual pusher is within [`ARRIVAL_TOLERANCE_M`] of
    /// `target` and slower than [`ARRIVAL_SPEED`].
    pub fn pusher_settled_at(&self, target: [f64; 3]) -> bool {
        let p = self.pusher_pos;
        let v = self.pusher_vel;
        let d = ((p[0] - target[0]).powi(2) + (p[1] - target[1]).powi(2) + (p[2] - target[2]).powi(2)).sqrt();
        let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        d <= ARRIVAL_TOLERANCE_M && speed < ARRIVAL_SPEED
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

    /// The pusher's actual centre in {W}.
    pub fn pusher_position(&self) -> [f64; 3] {
        self.pusher_pos
    }

    /// Where the command logic puts the pusher (= the actual position
    /// unless the drive lags).
    pub fn pusher_reference(&self) -> [f64; 3] {
        self.pusher_ref
    }

    /// The pusher's actual velocity (m/s).
    pub fn pusher_velocity(&self) -> [f64; 3] {
        self.pusher_vel
    }

    /// The body's centre of mass in {B} (the registered CoM plus the
    /// variation's offset).
    pub fn com(&self) -> [f64; 2] {
        self.com
    }

    /// Each part's weight of the table friction ([`Self::parts`] order):
    /// 1 without a pressure gradient, area-weighted mean 1 with one.
    pub fn part_weights(&self) -> &[f64] {
        &self.part_weights
    }

    /// The centre of friction in {B} for a uniform normal pressure: the
    /// friction-weighted centroid of the parts.
    pub fn friction_centre(&self) -> [f64; 2] {
        let (mut a, mut x, mut y) = (0.0, 0.0, 0.0);
        for (piece, w) in self.part_polygons.iter().zip(&self.part_weights) {
            let (ai, c) = area_centroid(piece);
            a += ai * w;
            x += ai * w * c[0];
            y += ai * w * c[1];
        }
        [x / a, y / a]
    }

    /// The table's friction with the object at (x, y) in {W}, before the
    /// pressure weights: μ_table times the friction field.
    pub fn table_friction_at(&self, x: f64, y: f64) -> f64 {
        self.config.mu_table * self.config.variation.friction_field.map_or(1.0, |f| f.factor(x, y))
    }

    /// Sets the object's velocity (vx, vy in {W}, m/s; yaw rate, rad/s),
    /// waking it: for tests of sliding, and fault injection.
    pub fn set_object_velocity(&mut self, v: [f64; 3]) {
        if let Some(b) = self.pw.bodies.get_mut(self.object) {
            b.set_linvel(v3(v[0], v[1], 0.0), true);
            b.set_angvel(v3(0.0, 0.0, v[2]), true);
        }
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

    /// For each collider the pusher meets (each part; with a split support
    /// each convex piece of the footprint), whether the pusher touches it.
    pub fn parts_touching_pusher(&self) -> Vec<bool> {
        self.shape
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
        self.pusher_ref = pusher;
        self.pusher_vel = [0.0; 3];
        self.line_active = false;
        self.line_target = None;
    }
}

/// Area and centroid of a convex (or any simple) polygon.
fn area_centroid(p: &[[f64; 2]]) -> (f64, [f64; 2]) {
    let n = p.len();
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (u, v) = (p[i], p[(i + 1) % n]);
        let c = u[0] * v[1] - v[0] * u[1];
        a += c;
        cx += (u[0] + v[0]) * c;
        cy += (u[1] + v[1]) * c;
    }
    let a = a / 2.0;
    if a.abs() < 1e-15 {
        return (0.0, p.first().copied().unwrap_or([0.0, 0.0]));
    }
    (a, [cx / (6.0 * a), cy / (6.0 * a)])
}

/// Grid lines over [lo, hi]: every coordinate in `breaks` (the footprint's
/// own vertex coordinates, so no sliver is cut), and between consecutive
/// ones equal parts no longer than `cell`.
fn grid_lines(mut breaks: Vec<f64>, cell: f64) -> Vec<f64> {
    breaks.sort_by(f64::total_cmp);
    breaks.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let mut lines = Vec::new();
    for w in breaks.windows(2) {
        let n = ((w[1] - w[0]) / cell).ceil().max(1.0) as usize;
        for k in 0..n {
            lines.push(w[0] + (w[1] - w[0]) * k as f64 / n as f64);
        }
    }
    if let Some(last) = breaks.last() {
        lines.push(*last);
    }
    lines
}

/// The convex polygon `p` (counter-clockwise) clipped to the half-plane
/// where `inside` (a signed distance, linear in the point) is ≥ 0.
fn clip(p: &[[f64; 2]], inside: impl Fn([f64; 2]) -> f64) -> Vec<[f64; 2]> {
    let n = p.len();
    let mut out = Vec::with_capacity(n + 2);
    for i in 0..n {
        let (a, b) = (p[i], p[(i + 1) % n]);
        let (da, db) = (inside(a), inside(b));
        if da >= 0.0 {
            out.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            let t = da / (da - db);
            out.push([a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]);
        }
    }
    out.dedup_by(|a, b| (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-9);
    if out.len() > 1 && (out[0][0] - out[out.len() - 1][0]).hypot(out[0][1] - out[out.len() - 1][1]) < 1e-9 {
        out.pop();
    }
    out
}

/// The convex pieces split along a grid of cells no larger than `cell`
/// whose lines include every vertex coordinate of the pieces: convex
/// pieces again, covering the same area, none thinner than the
/// footprint's own features.
pub fn split_on_grid(pieces: &[Vec<[f64; 2]>], cell: f64) -> Vec<Vec<[f64; 2]>> {
    let all = pieces.iter().flatten();
    let xs = grid_lines(all.clone().map(|p| p[0]).collect(), cell);
    let ys = grid_lines(all.map(|p| p[1]).collect(), cell);
    let mut out = Vec::new();
    for piece in pieces {
        for x in xs.windows(2) {
            for y in ys.windows(2) {
                let mut q = clip(piece, |p| p[0] - x[0]);
                q = clip(&q, |p| x[1] - p[0]);
                q = clip(&q, |p| p[1] - y[0]);
                q = clip(&q, |p| y[1] - p[1]);
                if q.len() >= 3 && area_centroid(&q).0 > 1e-8 {
                    out.push(q);
                }
            }
        }
    }
    out
}

/// Each piece's friction weight: 1 + s·ĝ·(c − com)/R (R the largest
/// distance of a vertex from the CoM), at least 0, normalised to an
/// area-weighted mean of 1; all 1 without a gradient.
fn support_weights(pieces: &[Vec<[f64; 2]>], com: [f64; 2], var: &PhysicsVariation) -> Vec<f64> {
    let Some(g) = var.pressure else {
        return vec![1.0; pieces.len()];
    };
    let r = pieces
        .iter()
        .flatten()
        .map(|p| (p[0] - com[0]).hypot(p[1] - com[1]))
        .fold(0.0, f64::max)
        .max(1e-9);
    let (gx, gy) = (g.direction.cos(), g.direction.sin());
    let raw: Vec<(f64, f64)> = pieces
        .iter()
        .map(|p| {
            let (a, c) = area_centroid(p);
            let w = 1.0 + g.strength * (gx * (c[0] - com[0]) + gy * (c[1] - com[1])) / r;
            (a, w.max(0.0))
        })
        .collect();
    let area: f64 = raw.iter().map(|(a, _)| a).sum();
    let mean = raw.iter().map(|(a, w)| a * w).sum::<f64>() / area.max(1e-15);
    raw.iter().map(|(_, w)| w / mean.max(1e-9)).collect()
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
