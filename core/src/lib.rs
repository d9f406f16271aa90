//! # switchpush-core
//!
//! The pushing science of switchpush, organised like the method section of
//! Zhang et al., "Switching Pushing Skill Combined MPC and Deep Reinforcement
//! Learning for Planar Non-prehensile Manipulation" (the paper in
//! `shared/paper/`), with the places where the paper is loose made exact as
//! `shared/DESIGN.md` says.
//!
//! - [`geometry`]: simple polygons (convex or not) and planar poses.
//! - [`object`]: pushable objects, their centre of mass and [`PushPoint`] sets,
//!   including the paper's four objects (Table 1).
//! - [`limit_surface`]: the ellipsoidal limit surface and eq. 1's `B` matrix.
//! - [`motion_cone`]: which pusher velocities keep a contact sticking.
//! - [`mcr`]: motion-constraint regions (Fig. 4).
//! - [`mpc`]: the MPC pushing controller of eq. 10, solved with clarabel.
//! - [`relocation`]: moving the pusher between push points, over or around.
//! - [`executor`]: rounds and episodes of switching pushing, the selectors
//!   (fixed, random, greedy) and the SP-PP baseline.
//! - [`eval`]: evaluation over random starts (the paper's testing details).
//! - [`sim`]: a quasi-static simulator of one disk pusher and one object with
//!   stick, slide and separation.
//!
//! Frames: the world {W} and the object frame {B} of Table 1. A pose is the
//! pose of {B} in {W}; angles are wrapped to (-π, π]. SI units throughout.
//!
//! This crate is synchronous and deterministic for a seed; it has no
//! networking and no database.

pub mod error;
pub mod estimate;
pub mod eval;
pub mod executor;
pub mod feasibility;
pub mod geometry;
pub mod learn;
pub mod limit_surface;
pub mod mcr;
pub mod model_check;
pub mod motion_cone;
pub mod mpc;
pub mod object;
pub mod plant;
pub mod relocation;
pub mod selector;
pub mod sim;

pub use error::{GeometryError, ObjectError, SimError};
pub use geometry::{Polygon, Pose, wrap_angle};
pub use limit_surface::LimitSurface;
pub use mcr::{Mcr, McrParams};
pub use motion_cone::{ContactMode, MotionCone};
pub use object::{Object, ObjectSpec, PushPoint};
pub use sim::{SimConfig, Simulator};
