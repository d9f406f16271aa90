//! # switchpush-gateway-sim
//!
//! A simulated lab cell: it speaks the cell protocol
//! (`proto/switchpush/cell/v1/cell.proto`, `docs/cell-protocol.md`) on
//! zenoh exactly as a real cell would, and stands in for the physical world
//! with rapier3d. Its dynamics share nothing with `switchpush-core`'s
//! quasi-static simulator or its limit-surface and motion-cone models (only
//! the object's footprint and CoM come from core), so a policy trained in
//! core and run here is a real transfer test.
//!
//! ```no_run
//! use switchpush_gateway_sim::{SimCell, SimCellConfig};
//! use switchpush_cell::ZenohOptions;
//! let object = switchpush_core::Object::builtin("T")?;
//! let cell = SimCell::start_with(SimCellConfig::new("lab1", object, [0.1, 0.1, 0.0]), &ZenohOptions::cell())?;
//! println!("true pose {:?}", cell.true_pose());
//! cell.stop()?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! ## The physical model ([`physics`])
//!
//! - **World.** {W} is rapier's frame: the table is a fixed slab whose top
//!   is z = 0, gravity is −9.81 m/s² along z. rapier runs in f32: positions
//!   within ±0.3 m resolve to ~3·10⁻⁸ m, and an object at rest drifts by
//!   ~10 µm while it settles in its first tenth of a second, then sleeps
//!   (no drift at all) until something touches it.
//! - **Object.** A prism of its footprint, `height` tall (default 0.03 m),
//!   of mass `mass` (0.2 kg) with the inertia of a uniform prism about the
//!   object's CoM. Its rigid body frame is {B} at table level, so the
//!   body's translation and yaw *are* the pose (x, y, θ) the mocap reports.
//!   All six degrees of freedom are free: the tiny tilt the contacts allow
//!   is what balances the table's normal forces about the CoM, as on a real
//!   table (with tilt locked the pressure distribution is left to the
//!   solver, and a T pushed through its CoM visibly turns).
//! - **Convex parts.** rapier collides convex shapes, and the T and the L
//!   are not convex. The footprint is decomposed exactly ([`decompose`]):
//!   ear-clipping triangulation, then Hertel–Mehlhorn merging of triangles
//!   across diagonals whose removal keeps a piece convex. That gives the
//!   T and the L two parts each (their two rectangles), a convex object
//!   one, and any simple polygon at most four times the optimum. Each part
//!   is its own convex-hull collider (the prism over the piece) on the one
//!   rigid body, so every part carries weight and can be pushed. We chose
//!   this over parry's VHACD because it is exact (no approximation of the
//!   footprint, no overlap) and deterministic.
//! - **Friction.** Coulomb, one friction cone per contact point (rapier's
//!   `FrictionModel::Coulomb`, no contact clustering), so the friction
//!   torque the limit surface abstracts emerges from the distributed table
//!   contacts rather than being modelled. Coefficients combine by product:
//!   the object's colliders have μ = 1, the table μ_table (0.3), the pusher
//!   μ_c (0.6, paper Table 3). No restitution. Contact recycling is off
//!   (it may leave contacts millimetres stale) and rapier's length unit is
//!   0.1 m, so its slop is 0.5 mm and contacts are predicted 2 mm ahead.
//! - **Pusher.** A sphere of radius `pusher_radius` (0.012 m, the
//!   description's), a position-based kinematic body driven along straight
//!   lines at the commanded speed. Lowered, its centre is at the object's
//!   mid-height, so it touches the prism's side on its equator, like the
//!   disk of the protocol; lifted, it is `lift_clearance` (0.01 m) above the
//!   object's top. LIFT and LOWER are vertical motions at `lift_speed`
//!   (0.25 m/s, 0.15 s with the defaults).
//! - **Time.** A fixed step `dt` (1/480 s: 0.2 mm of pusher travel per step
//!   at 0.1 m/s), 8 solver iterations. The physics thread keeps pace with
//!   the wall clock: it runs the steps that are due, then sleeps; if it
//!   falls more than [`cell::MAX_LAG_S`] behind (an overloaded machine) it
//!   re-anchors instead of racing, and counts an overrun. A pushing step
//!   costs about 20 µs on one core (a resting object sleeps: ~3 µs), so
//!   one cell uses ~1 % of a core and many cells fit in one process.
//!
//! ## Physics that differ from the training simulator ([`variation`])
//!
//! Each selectable in [`PhysicsConfig::variation`] and [`MocapConfig`]:
//! a gradient of the friction-weighted support pressure (the footprint
//! split into a grid of supports with per-support friction), table
//! friction varying over {W}, a CoM offset, a PD-driven pusher that lags
//! its reference (completion judged on the actual pusher), a frictionless
//! pusher (`mu_pusher = 0`), mocap latency with jitter, noise and drops.
//! [`Variation::draw`] draws all of them for one seed, in the ranges a
//! real lab sees, and [`Variation::apply`] writes them into a cell's
//! configuration.
//!
//! ## The protocol side ([`cell`], [`logic`], [`mocap`])
//!
//! Commands are handled exactly as cell.proto says (see [`logic`]); the
//! mocap measures the true pose at its rate with seeded Gaussian noise,
//! latency and dropouts (stamps are the simulated time of the measurement);
//! descriptions, heartbeats and pusher states are published on schedule in
//! simulated time, which is the cell's clock. Publication uses zenoh's
//! synchronous API from the physics thread, so no async runtime is needed
//! by the caller.

pub mod cell;
pub mod decompose;
pub mod error;
pub mod logic;
pub mod mocap;
pub mod physics;
pub mod variation;

/// The messages of the cell protocol.
pub use switchpush_cell::msg;

pub use cell::{CellSnapshot, DEFAULT_CLAIM_TTL_S, SimCell, SimCellConfig, SimCellHandle, park_position};
pub use error::SimError;
pub use mocap::{MocapConfig, MocapModel};
pub use physics::{ARRIVAL_SPEED, ARRIVAL_TOLERANCE_M, PhysicsConfig, World};
pub use variation::{
    FrictionField, PhysicsVariation, PressureGradient, PusherDrive, Variation, VariationPart, VariationRanges,
};

/// A free TCP endpoint on loopback (`tcp/127.0.0.1:PORT`), found by binding
/// port 0, for tests and benchmarks.
pub fn free_loopback_endpoint() -> Result<String, SimError> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}
