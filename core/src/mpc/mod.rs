//! The MPC pushing controller of the paper's Sec. 3.2 ("Pushing Controller
//! Design"), eq. 10, posed as a small second-order cone program and solved
//! with clarabel.
//!
//! ## Model (eq. 2, eq. 3)
//! For a sticking push at contact point `c` (relative to the CoM, in {B}),
//! eq. 2 gives the CoM motion in the object frame, `Δx_B = B(c, h) u`, with
//! `u` the pusher displacement in {B} ([`LimitSurface::b_matrix`]). The
//! controller's state is the CoM pose `x = (x, y, θ)` in the world {W}, so the
//! position rows are rotated by `R(θ)` (DESIGN.md point 3) and eq. 3 becomes
//!
//! ```text
//!   x_{i+1} = x_i + blockdiag(R(θ̄_i), 1) B u_i,        i = 0, …, N−1,
//! ```
//!
//! bilinear in `(θ_i, u_i)`. We linearise it around a nominal trajectory
//! `(θ̄_i, ū_i)`: `ū` is the previous solve's plan shifted by one step (its
//! last input repeated), and `θ̄` is that plan's angle integrated from the
//! measured `θ_0` (so `θ̄_0 = θ_0` exactly). The first-order model is
//!
//! ```text
//!   p_{i+1} = p_i + R(θ̄_i) B_xy u_i + J_i (θ_i − θ̄_i),   J_i = R'(θ̄_i) B_xy ū_i,
//!   θ_{i+1} = θ_i + B_θ u_i                                (exact),
//! ```
//!
//! re-linearised and re-solved every control step (a real-time-iteration
//! scheme). On the first solve, after [`MpcController::reset`] or after a
//! failed solve, `ū = 0`, so `θ̄_i = θ_0` and `J_i = 0`: the rotation is
//! frozen at the current angle. The `J_i` term matters: without it the
//! model cannot see that turning the object turns its future push
//! direction, and a closed loop greedily rotates the object into a pose from
//! which the contact can no longer reach the target.
//!
//! ## Cost (eq. 8)
//! `J = Σ_{i=1..N} ‖x_i − x*‖²_Q + ‖u_{i−1}‖²_R + ρ Σ_i s_i`, with
//! `Q = diag(q_pos, q_pos, q_θ)` (the last stage multiplied by
//! `q_terminal`), `R = r I` and `ρ` the MCR slack penalty. The angle error
//! is taken the short way round: `θ*` is replaced by `θ_0 + wrap(θ* − θ_0)`.
//!
//! ## Constraints (eq. 9, eq. 10)
//! - Input box (eq. 9's third line, Table 3): `|u_x| ≤ u_max,x`,
//!   `|u_y| ≤ u_max,y` per step, in {B}.
//! - Sticking: `u_i` in the cone spanned by two unit edge directions
//!   `v−, v+` — two linear inequalities `v− × u ≥ 0`, `u × v+ ≥ 0` per step.
//!   With [`StickingConstraint::FrictionCone`] the edges are the friction
//!   cone's, `n ± μ_c t`, which is exactly the paper's eq. 9. With the
//!   default [`StickingConstraint::MotionCone`] they are the motion cone's
//!   ([`MotionCone::edges`]).
//! - MCR (eq. 10's `x ∈ MCRs`, Fig. 4): for every predicted position
//!   `‖S (p_i − c_mcr)‖ ≤ 1 + s_i`, `s_i ≥ 0`, a 3-dimensional second-order
//!   cone per step ([`Mcr::scale_matrix`]).
//!
//! ## Two solvers, one problem
//! - **The fast path** ([`MpcSolver::ActiveSet`], the default;
//!   `mpc/condensed.rs`): the dynamics are condensed into the `2N` inputs and the
//!   QP without the MCR cones is solved from a guess of its active set (the
//!   last step's, shifted), else by Goldfarb and Idnani's dual
//!   active-set method (`mpc/dense_qp/`). If every predicted position of its
//!   optimum lies in the MCR, that optimum is exactly eq. 10's (a relaxation
//!   whose optimum is feasible is optimal); otherwise the region is imposed
//!   exactly by sequential QPs with the cones linearised (Newton's method on
//!   the KKT conditions). When eq. 10 would leave the region on purpose, or
//!   anything but a clean solve comes back, the controller asks clarabel and
//!   says why in [`MpcSolution::fallback`]. A median of about 19 µs for
//!   N = 10 (BENCHMARKS.md, issue 14).
//! - **The reference** ([`MpcSolver::Clarabel`]; `mpc/sparse.rs`): the sparse
//!   cone program in `u`, `x` and `s` (6N variables), solved by clarabel's
//!   interior-point method, built on first use for the contact and then only
//!   updated (≈ 9 iterations, ≈ 180 µs). [`MpcController::cross_check`]
//!   solves one linearisation with both and returns both, which is how the
//!   tests and the benchmark compare them.
//!
//! [`MpcSolution::solve_time`] is measured with [`Instant`], not taken from
//! clarabel (whose own timer is unreliable after data updates).
//!
//! ## Where we depart from the paper
//! - **Motion cone instead of eq. 9** (DESIGN.md point 4). Eq. 9 bounds the
//!   pusher *velocity* by the friction cone, but under the limit-surface
//!   model of eq. 1 the contact sticks exactly when the pusher velocity lies
//!   in the *motion cone* — the friction-cone edges mapped through the limit
//!   surface. Eq. 9 is kept as [`StickingConstraint::FrictionCone`], with
//!   `n·u ≥ 0` made explicit (it is implied for `μ_c > 0`; for `μ_c = 0`
//!   eq. 9 alone would also admit pulling).
//! - **μ_c = 0** (or any cone narrower than [`RAY_SIN`]): the cone is a
//!   single ray `v`; two opposite inequalities would leave the interior
//!   point method no interior, so it is posed as `v × u = 0` (equality) and
//!   `v·u ≥ 0`.
//! - **Softened MCR** (DESIGN.md point 6). The paper states `x ∈ MCRs` as a
//!   hard constraint, which makes the problem infeasible as soon as a
//!   disturbance puts the object outside, or when the region cannot be
//!   reached. The slack `s_i` with a large linear (exact) penalty keeps the
//!   QP always feasible and is zero whenever the hard constraint can be met
//!   at a marginal cost below the penalty.
//! - **Angle weight.** Eq. 8 leaves `Q` open and its state mixes metres and
//!   radians. We weight the angle as a length: `q_θ = q_pos l²` with a
//!   characteristic length `l = 0.05 m` (the order of the limit-surface `h`
//!   and half the size of the paper's 0.13 m objects), so a 1 rad error
//!   costs as much as a 5 cm position error.
//! - **Units of the weights.** `q_pos = 10⁴ m⁻²` makes a 1 cm error cost 1,
//!   which keeps the solver's absolute tolerances meaningful; `r = 10³`
//!   (one tenth of `q_pos`) lets the input saturate at `u_max` when far
//!   and still approach the target without chattering.

mod condensed;
mod dense_qp;
pub use dense_qp::QpFailure;
mod sparse;
#[cfg(test)]
mod tests;

pub use condensed::FastFailure;

use crate::geometry::wrap_angle;
use crate::limit_surface::LimitSurface;
use crate::mcr::Mcr;
use crate::motion_cone::MotionCone;
use condensed::Condensed;
use nalgebra::{Matrix2, Matrix3x2, Vector2};
use serde::{Deserialize, Serialize};
use sparse::SparseQp;
use std::time::{Duration, Instant};
use thiserror::Error;

/// Largest horizon accepted by [`MpcConfig`].
pub const MAX_HORIZON: usize = 50;
/// A sticking cone whose edges `v−, v+` satisfy `v− × v+ < RAY_SIN` (the sine
/// of its opening angle) is treated as the single ray along its bisector.
pub const RAY_SIN: f64 = 1e-6;
/// Characteristic length (m) behind the default angle weight,
/// `q_theta = q_pos · l²`.
pub const ANGLE_WEIGHT_LENGTH: f64 = 0.05;

/// Which cone constrains the pusher displacement to keep the contact sticking.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StickingConstraint {
    /// The motion cone of the contact under the limit surface
    /// ([`MotionCone::edges`]); DESIGN.md point 4. The default.
    #[default]
    MotionCone,
    /// The paper's eq. 9: the pusher displacement within the friction cone
    /// `|t·u| ≤ μ_c n·u`.
    FrictionCone,
}

/// Which solver answers [`MpcController::solve`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MpcSolver {
    /// The condensed active-set QP, with clarabel whenever it gives no
    /// clean answer (module docs). The default.
    #[default]
    ActiveSet,
    /// clarabel on the sparse cone program, always.
    Clarabel,
}

/// Parameters of the MPC pushing controller. [`Default`] gives Table 3's
/// values where the paper has them and the documented choices of the module
/// docs otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MpcConfig {
    /// Prediction horizon `N` (Table 3: 10), 1..=[`MAX_HORIZON`].
    pub horizon: usize,
    /// Per-step input bound `[u_max,x, u_max,y]` (m) in {B} (Table 3:
    /// `[0.01, 0.01]`).
    pub u_max: [f64; 2],
    /// Weight of the squared position error (m⁻²); default 10⁴.
    pub q_pos: f64,
    /// Weight of the squared angle error (rad⁻²); default
    /// `q_pos · (0.05 m)² = 25`.
    pub q_theta: f64,
    /// Multiplier of `Q` on the last stage `x_N` (1 = plain eq. 8).
    pub q_terminal: f64,
    /// Weight of the squared input (m⁻²), `R = r I`; default 10³.
    pub r: f64,
    /// Linear penalty on each MCR slack `s_i` (per unit of the MCR's level
    /// `‖S(p − c)‖`); default 10⁴.
    pub mcr_penalty: f64,
    /// Sticking constraint (default: the motion cone).
    pub sticking: StickingConstraint,
    /// Pusher–object friction coefficient `μ_c` (Table 3: 0.6), `≥ 0`.
    pub mu_c: f64,
    /// clarabel's interior-point iteration limit (default 50; a solve takes
    /// about 10).
    pub max_iter: u32,
    /// clarabel's tolerance: absolute and relative duality gap and
    /// feasibility (default 10⁻⁶).
    pub tol: f64,
    /// Which solver answers (default: the fast path with clarabel as its
    /// fallback).
    pub solver: MpcSolver,
}

impl Default for MpcConfig {
    fn default() -> Self {
        let q_pos = 1e4;
        MpcConfig {
            horizon: 10,
            u_max: [0.01, 0.01],
            q_pos,
            q_theta: q_pos * ANGLE_WEIGHT_LENGTH * ANGLE_WEIGHT_LENGTH,
            q_terminal: 1.0,
            r: 1e3,
            mcr_penalty: 1e4,
            sticking: StickingConstraint::MotionCone,
            mu_c: 0.6,
            max_iter: 50,
            tol: 1e-6,
            solver: MpcSolver::ActiveSet,
        }
    }
}

impl MpcConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), MpcError> {
        let bad = |field: &'static str, reason: String| Err(MpcError::InvalidConfig { field, reason });
        if !(1..=MAX_HORIZON).contains(&self.horizon) {
            return bad("horizon", format!("must be 1..={MAX_HORIZON}, got {}", self.horizon));
        }
        for (i, &u) in self.u_max.iter().enumerate() {
            if !(u.is_finite() && u > 0.0 && u <= 1.0) {
                let field = if i == 0 { "u_max[0]" } else { "u_max[1]" };
                return bad(field, format!("must be finite and in (0, 1] m, got {u}"));
            }
        }
        let positive = [
            ("q_pos", self.q_pos),
            ("q_terminal", self.q_terminal),
            ("r", self.r),
            ("mcr_penalty", self.mcr_penalty),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0 && v <= 1e12) {
                return bad(field, format!("must be finite and in (0, 1e12], got {v}"));
            }
        }
        if !(self.q_theta.is_finite() && (0.0..=1e12).contains(&self.q_theta)) {
            return bad(
                "q_theta",
                format!("must be finite and in [0, 1e12], got {}", self.q_theta),
            );
        }
        if !(self.mu_c.is_finite() && (0.0..=10.0).contains(&self.mu_c)) {
            return bad("mu_c", format!("must be finite and in [0, 10], got {}", self.mu_c));
        }
        if !(1..=1000).contains(&self.max_iter) {
            return bad("max_iter", format!("must be 1..=1000, got {}", self.max_iter));
        }
        if !(self.tol.is_finite() && self.tol >= 1e-12 && self.tol <= 1e-2) {
            return bad("tol", format!("must be in [1e-12, 1e-2], got {}", self.tol));
        }
        Ok(())
    }
}

/// The result of one MPC solve.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcSolution {
    /// The `N` planned pusher displacements `u_0..u_{N−1}` in {B} (m); the
    /// first is the one to apply. Clamped to the box (by at most the solver
    /// tolerance).
    pub u: Vec<Vector2<f64>>,
    /// The `N + 1` predicted CoM states `(x, y, θ)` in {W} under the
    /// linearised model, from the current state (first) on; θ wrapped to
    /// (−π, π].
    pub predicted: Vec<[f64; 3]>,
    /// The largest MCR violation of the predicted positions,
    /// `max_i (‖S(p_i − c)‖ − 1)⁺` (0 when all are inside).
    pub mcr_slack: f64,
    /// Interior-point iterations (clarabel) or active-set changes (the
    /// fast path).
    pub iterations: u32,
    /// Wall time of the whole [`MpcController::solve`] call (data update,
    /// solve and read-out), measured with [`Instant`].
    pub solve_time: Duration,
    /// The solver's status: `Solved` or `AlmostSolved` (clarabel),
    /// `ActiveSet` (the fast path).
    pub status: String,
    /// The solver that answered.
    pub solver: MpcSolver,
    /// Why the fast path handed this solve to clarabel (`None` when it
    /// answered, or when clarabel was asked directly).
    pub fallback: Option<FastFailure>,
}

/// Errors of the MPC controller. Messages name the field or input at fault.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MpcError {
    /// A configuration field out of range.
    #[error("{field}: {reason}")]
    InvalidConfig {
        /// The [`MpcConfig`] field.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A bad contact description given to [`MpcController::new`].
    #[error("{field}: {reason}")]
    InvalidContact {
        /// `c`, `n` or `ls.h`.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A non-finite input to [`MpcController::solve`].
    #[error("{input}: must be finite")]
    NonFinite {
        /// `com`, `target` or `mcr`.
        input: &'static str,
    },
    /// The solver could not be set up or its data not updated.
    #[error("solver setup: {0}")]
    Setup(String),
    /// The solver ended without a solution.
    #[error("solver: ended with status {status} after {iterations} iterations")]
    Solver {
        /// clarabel's status.
        status: String,
        /// Iterations taken.
        iterations: u32,
    },
}

/// A contact's constant data, shared by both solvers.
#[derive(Debug, Clone)]
pub(crate) struct Contact {
    /// Eq. 2's `B(c, h)`.
    b: Matrix3x2<f64>,
    /// Rows `a` of the sticking inequalities `a·u ≤ 0`: two, or one (the
    /// first) for a ray.
    stick_rows: [[f64; 2]; 2],
    /// The ray's equality row `a·u = 0` (zero when the cone is not a ray).
    ray_row: [f64; 2],
    ray: bool,
}

/// One linearisation's inputs, checked: the target taken the short way
/// round, and the MCR as `‖S (p − centre)‖ ≤ 1`.
#[derive(Debug, Clone, Copy)]
struct Prepared {
    com: [f64; 3],
    target: [f64; 3],
    s_mat: Matrix2<f64>,
    centre: Vector2<f64>,
}

/// The two solvers' answers to one linearisation
/// ([`MpcController::cross_check`]), with eq. 8's cost of each.
#[derive(Debug, Clone)]
pub struct CrossCheck {
    /// The fast path's solution, or why it handed over.
    pub fast: Result<MpcSolution, FastFailure>,
    /// clarabel's solution.
    pub clarabel: MpcSolution,
    /// Eq. 8's cost (with the slack penalty) of the fast path's inputs.
    pub fast_cost: Option<f64>,
    /// Eq. 8's cost of clarabel's inputs.
    pub clarabel_cost: f64,
}

/// The MPC pushing controller for one contact (eq. 10). The fast path's
/// workspace is reused across solves; clarabel's solver is built the first
/// time it is needed and then only updated.
pub struct MpcController {
    config: MpcConfig,
    contact: Contact,
    condensed: Condensed,
    sparse: Option<SparseQp>,
    /// Linearisation angles θ̄_0..θ̄_{N−1} of the last solve.
    theta_bar: Vec<f64>,
    /// Rotation Jacobians J_0..J_{N−1} of the last solve (J_0 = 0).
    jac: Vec<Vector2<f64>>,
    /// Inputs of the last successful solve (empty after a reset).
    prev_u: Vec<Vector2<f64>>,
    /// Scratch for the fast path's inputs.
    fast_u: Vec<Vector2<f64>>,
}

impl std::fmt::Debug for MpcController {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MpcController")
            .field("config", &self.config)
            .field("b", &self.contact.b)
            .field("ray", &self.contact.ray)
            .field("theta_bar", &self.theta_bar)
            .finish_non_exhaustive()
    }
}

fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

impl MpcController {
    /// Builds the controller for one contact.
    ///
    /// `c`: the contact point relative to the CoM in {B}; `n`: the unit
    /// inward normal in {B} (normalised here); `ls`: the object's limit
    /// surface.
    pub fn new(config: MpcConfig, c: Vector2<f64>, n: Vector2<f64>, ls: LimitSurface) -> Result<Self, MpcError> {
        config.validate()?;
        if !(c.x.is_finite() && c.y.is_finite()) {
            return Err(MpcError::InvalidContact {
                field: "c",
                reason: "must be finite".into(),
            });
        }
        let n_norm = n.norm();
        if !(n_norm.is_finite() && n_norm > 1e-9) {
            return Err(MpcError::InvalidContact {
                field: "n",
                reason: "must be a finite non-zero vector".into(),
            });
        }
        let n = n / n_norm;
        if !(ls.h.is_finite() && ls.h > 0.0) {
            return Err(MpcError::InvalidContact {
                field: "ls.h",
                reason: format!("must be finite and positive, got {}", ls.h),
            });
        }
        let b = ls.b_matrix(c);
        let cone = MotionCone::new(c, n, config.mu_c, ls);
        let (vp, vm) = match config.sticking {
            StickingConstraint::MotionCone => cone.edges(),
            StickingConstraint::FrictionCone => {
                let (fp, fm) = cone.friction_edges();
                (fp.normalize(), fm.normalize())
            }
        };
        if !(vp.iter().chain(vm.iter()).all(|v| v.is_finite()) && b.iter().all(|v| v.is_finite())) {
            return Err(MpcError::InvalidContact {
                field: "c",
                reason: "gives a non-finite sticking cone".into(),
            });
        }
        let ray = cross(vm, vp) < RAY_SIN;
        let (stick_rows, ray_row) = if ray {
            let v = (vp + vm).normalize();
            // v × u = 0 and v·u ≥ 0 (the row −v·u ≤ 0).
            ([[-v.x, -v.y], [0.0, 0.0]], [-v.y, v.x])
        } else {
            // v− × u ≥ 0 and u × v+ ≥ 0.
            ([[vm.y, -vm.x], [-vp.y, vp.x]], [0.0, 0.0])
        };
        let contact = Contact {
            b,
            stick_rows,
            ray_row,
            ray,
        };
        let nh = config.horizon;
        let sparse = match config.solver {
            MpcSolver::Clarabel => Some(SparseQp::new(&config, &contact)?),
            MpcSolver::ActiveSet => None,
        };
        Ok(MpcController {
            config,
            contact,
            condensed: Condensed::default(),
            sparse,
            theta_bar: vec![0.0; nh],
            jac: vec![Vector2::zeros(); nh],
            prev_u: Vec::with_capacity(nh),
            fast_u: Vec::with_capacity(nh),
        })
    }

    /// The configuration this controller was built with.
    pub fn config(&self) -> &MpcConfig {
        &self.config
    }

    /// Eq. 2's `B(c, h)` of this contact.
    pub fn b_matrix(&self) -> Matrix3x2<f64> {
        self.contact.b
    }

    /// The angles `θ̄_0..θ̄_{N−1}` the last solve linearised the rotation
    /// around (unwrapped, `θ̄_0` = the measured θ).
    pub fn linearisation_angles(&self) -> &[f64] {
        &self.theta_bar
    }

    /// Forgets the previous solution, so that the next solve linearises
    /// around the current angle only (e.g. at the start of a round).
    pub fn reset(&mut self) {
        self.prev_u.clear();
    }

    /// Solves eq. 10 from the current CoM state `com = (x, y, θ)` in {W}
    /// towards `target = (x*, y*, θ*)` in {W}, within the round's MCR.
    pub fn solve(&mut self, com: [f64; 3], target: [f64; 3], mcr: &Mcr) -> Result<MpcSolution, MpcError> {
        let t0 = Instant::now();
        let p = self.prepare(com, target, mcr)?;
        let answer = match self.config.solver {
            MpcSolver::ActiveSet => match self.solve_fast(&p) {
                Ok(iterations) => Ok((iterations, "ActiveSet".to_string(), MpcSolver::ActiveSet, None)),
                Err(why) => self
                    .solve_clarabel(&p)
                    .map(|(i, s)| (i, s, MpcSolver::Clarabel, Some(why))),
            },
            MpcSolver::Clarabel => self.solve_clarabel(&p).map(|(i, s)| (i, s, MpcSolver::Clarabel, None)),
        };
        let (iterations, status, solver, fallback) = match answer {
            Ok(a) => a,
            Err(e) => {
                self.prev_u.clear();
                return Err(e);
            }
        };
        let sol = self.finish(&p, iterations, status, solver, fallback, t0);
        match &sol {
            Ok(s) => {
                self.prev_u.clear();
                self.prev_u.extend_from_slice(&s.u);
            }
            Err(_) => self.prev_u.clear(),
        }
        sol
    }

    /// Solves the linearisation `solve` would, with both solvers, and
    /// returns both answers and their costs. The controller then continues
    /// from the fast path's plan when it has one (clarabel's otherwise), as
    /// `solve` would.
    pub fn cross_check(&mut self, com: [f64; 3], target: [f64; 3], mcr: &Mcr) -> Result<CrossCheck, MpcError> {
        let t0 = Instant::now();
        let p = self.prepare(com, target, mcr)?;
        let fast = match self.solve_fast(&p) {
            Ok(iterations) => Ok(self.finish(&p, iterations, "ActiveSet".into(), MpcSolver::ActiveSet, None, t0)?),
            Err(why) => Err(why),
        };
        let t1 = Instant::now();
        let clarabel = match self.solve_clarabel(&p) {
            Ok((iterations, status)) => self.finish(&p, iterations, status, MpcSolver::Clarabel, None, t1),
            Err(e) => Err(e),
        };
        let clarabel = match clarabel {
            Ok(c) => c,
            Err(e) => {
                self.prev_u.clear();
                return Err(e);
            }
        };
        let fast_cost = fast.as_ref().ok().map(|s| self.cost(&p, &s.u));
        let clarabel_cost = self.cost(&p, &clarabel.u);
        let keep = fast.as_ref().map_or(&clarabel.u, |s| &s.u).clone();
        self.prev_u = keep;
        Ok(CrossCheck {
            fast,
            clarabel,
            fast_cost,
            clarabel_cost,
        })
    }

    /// Checks the inputs and sets the linearisation: the previous plan
    /// shifted by one step, re-integrated from the measured angle.
    fn prepare(&mut self, com: [f64; 3], target: [f64; 3], mcr: &Mcr) -> Result<Prepared, MpcError> {
        if !com.iter().all(|v| v.is_finite()) {
            return Err(MpcError::NonFinite { input: "com" });
        }
        if !target.iter().all(|v| v.is_finite()) {
            return Err(MpcError::NonFinite { input: "target" });
        }
        let s_mat = mcr.scale_matrix();
        let centre = mcr.center().coords;
        if !(s_mat.iter().all(|v| v.is_finite()) && centre.iter().all(|v| v.is_finite())) {
            return Err(MpcError::NonFinite { input: "mcr" });
        }
        let nh = self.config.horizon;
        let theta0 = com[2];
        let target = [target[0], target[1], theta0 + wrap_angle(target[2] - theta0)];
        let b = &self.contact.b;
        let warm = self.prev_u.len() == nh;
        self.theta_bar[0] = theta0;
        for i in 1..nh {
            // Shifted guess: ũ_{i−1} = previous u_i.
            let du = if warm {
                b[(2, 0)] * self.prev_u[i].x + b[(2, 1)] * self.prev_u[i].y
            } else {
                0.0
            };
            self.theta_bar[i] = self.theta_bar[i - 1] + du;
        }
        // Jacobian of the rotated position step with respect to θ_i at the
        // nominal (θ̄_i, ū_i): J_i = R'(θ̄_i) B_xy ū_i, ū_i the shifted plan.
        for i in 0..nh {
            self.jac[i] = if i > 0 && warm {
                let ub = self.prev_u[(i + 1).min(nh - 1)];
                let d = b * ub;
                let (sn, cs) = self.theta_bar[i].sin_cos();
                Vector2::new(-sn * d.x - cs * d.y, cs * d.x - sn * d.y)
            } else {
                Vector2::zeros()
            };
        }
        Ok(Prepared {
            com,
            target,
            s_mat,
            centre,
        })
    }

    fn nominal(&self) -> Nominal<'_> {
        Nominal {
            theta_bar: &self.theta_bar,
            jac: &self.jac,
        }
    }

    /// The fast path; its inputs are left in `fast_u`.
    fn solve_fast(&mut self, p: &Prepared) -> Result<u32, FastFailure> {
        let warm = self.prev_u.len() == self.config.horizon;
        let nom = Nominal {
            theta_bar: &self.theta_bar,
            jac: &self.jac,
        };
        self.condensed.solve(
            &self.config,
            &self.contact,
            nom,
            p.com,
            p.target,
            &p.s_mat,
            p.centre,
            warm,
            &mut self.fast_u,
        )
    }

    /// clarabel; its inputs are left in `fast_u` too.
    fn solve_clarabel(&mut self, p: &Prepared) -> Result<(u32, String), MpcError> {
        if self.sparse.is_none() {
            self.sparse = Some(SparseQp::new(&self.config, &self.contact)?);
        }
        let nom = Nominal {
            theta_bar: &self.theta_bar,
            jac: &self.jac,
        };
        let Some(sparse) = self.sparse.as_mut() else {
            return Err(MpcError::Setup("clarabel was not built".into()));
        };
        let s = sparse.solve(&self.config, &self.contact, nom, p.com, p.target, &p.s_mat, p.centre)?;
        self.fast_u.clear();
        self.fast_u.extend_from_slice(&s.u);
        Ok((s.iterations, s.status))
    }

    /// Clamps the inputs in `fast_u` to the box and rolls the linearised
    /// model out from the current state.
    fn finish(
        &self,
        p: &Prepared,
        iterations: u32,
        status: String,
        solver: MpcSolver,
        fallback: Option<FastFailure>,
        t0: Instant,
    ) -> Result<MpcSolution, MpcError> {
        let [ux_max, uy_max] = self.config.u_max;
        let mut u = Vec::with_capacity(self.fast_u.len());
        for v in &self.fast_u {
            if !(v.x.is_finite() && v.y.is_finite()) {
                return Err(MpcError::Solver {
                    status: "NonFiniteSolution".into(),
                    iterations,
                });
            }
            u.push(Vector2::new(v.x.clamp(-ux_max, ux_max), v.y.clamp(-uy_max, uy_max)));
        }
        let (predicted, mcr_slack) = self.rollout(p, &u);
        Ok(MpcSolution {
            u,
            predicted,
            mcr_slack,
            iterations,
            solve_time: t0.elapsed(),
            status,
            solver,
            fallback,
        })
    }

    /// The linearised model rolled out from `p.com` under `u`, θ wrapped,
    /// and the largest MCR violation of the positions.
    fn rollout(&self, p: &Prepared, u: &[Vector2<f64>]) -> (Vec<[f64; 3]>, f64) {
        let nom = self.nominal();
        let mut predicted = Vec::with_capacity(u.len() + 1);
        let mut x = p.com;
        predicted.push([x[0], x[1], wrap_angle(x[2])]);
        let mut slack: f64 = 0.0;
        for (j, uj) in u.iter().enumerate() {
            x = step(&self.contact.b, nom.theta_bar[j], nom.jac[j], x, *uj);
            predicted.push([x[0], x[1], wrap_angle(x[2])]);
            let level = (p.s_mat * (Vector2::new(x[0], x[1]) - p.centre)).norm();
            slack = slack.max(level - 1.0);
        }
        (predicted, slack)
    }

    /// Eq. 8's cost of `u` under the current linearisation, with the MCR
    /// slack penalty at the smallest slacks `u` allows.
    fn cost(&self, p: &Prepared, u: &[Vector2<f64>]) -> f64 {
        let c = &self.config;
        let nom = self.nominal();
        let mut x = p.com;
        let mut j = 0.0;
        for (i, uj) in u.iter().enumerate() {
            x = step(&self.contact.b, nom.theta_bar[i], nom.jac[i], x, *uj);
            let w = if i + 1 == u.len() { c.q_terminal } else { 1.0 };
            let e = [x[0] - p.target[0], x[1] - p.target[1], x[2] - p.target[2]];
            j += w * (c.q_pos * (e[0] * e[0] + e[1] * e[1]) + c.q_theta * e[2] * e[2]);
            j += c.r * uj.norm_squared();
            let level = (p.s_mat * (Vector2::new(x[0], x[1]) - p.centre)).norm();
            j += c.mcr_penalty * (level - 1.0).max(0.0);
        }
        j
    }
}

/// The nominal trajectory a solve linearises around: angles θ̄_i and
/// rotation Jacobians J_i, i = 0..N−1.
#[derive(Clone, Copy)]
pub(crate) struct Nominal<'a> {
    theta_bar: &'a [f64],
    jac: &'a [Vector2<f64>],
}

/// One step of the linearised model (eq. 3 in {W}):
/// `x + blockdiag(R(θ̄), 1) B u + (J (θ − θ̄), 0)`.
fn step(b: &Matrix3x2<f64>, theta_bar: f64, jac: Vector2<f64>, x: [f64; 3], u: Vector2<f64>) -> [f64; 3] {
    let d = b * u;
    let (sn, cs) = theta_bar.sin_cos();
    let dth = x[2] - theta_bar;
    [
        x[0] + cs * d.x - sn * d.y + jac.x * dth,
        x[1] + sn * d.x + cs * d.y + jac.y * dth,
        x[2] + d.z,
    ]
}
