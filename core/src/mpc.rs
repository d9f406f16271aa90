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
//! The QP is kept sparse: the variables are `u_0..u_{N−1}`, `x_1..x_N` and
//! `s_1..s_N` (6N in all), the dynamics are equality rows. Its sparsity
//! pattern, cones and `P` are fixed when the controller is built for a
//! contact; each solve only overwrites the values of `A` (rotations and
//! `S`), `q` (target) and `b` (current state, MCR centre) in the one
//! clarabel solver the controller owns (clarabel 0.11 has no warm start).
//!
//! Solver settings (tuned with `cargo bench -p switchpush-core --bench mpc`):
//! verbose off, presolve off, Ruiz equilibration on, qdldl, iterative
//! refinement off (it doubled the per-iteration cost), gap/feasibility
//! tolerance [`MpcConfig::tol`] = 10⁻⁶. A solve takes about 9 interior-point
//! iterations, ≈ 150 µs median on the 2-core development machine.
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

use crate::geometry::wrap_angle;
use crate::limit_surface::LimitSurface;
use crate::mcr::Mcr;
use crate::motion_cone::MotionCone;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT, SolverStatus,
    SupportedConeT, ZeroConeT,
};
use nalgebra::{Matrix2, Matrix3x2, Vector2};
use serde::{Deserialize, Serialize};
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
    /// Interior-point iteration limit of the solver (default 50; a solve
    /// takes about 10).
    pub max_iter: u32,
    /// Solver tolerance: absolute and relative duality gap and feasibility
    /// (default 10⁻⁶).
    pub tol: f64,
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
    /// Interior-point iterations.
    pub iterations: u32,
    /// Wall time of the whole [`MpcController::solve`] call (data update,
    /// solve and read-out), measured with [`Instant`].
    pub solve_time: Duration,
    /// The solver's status (`Solved` or `AlmostSolved`).
    pub status: String,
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

/// Sparse-matrix entries in a fixed order: the structure (rows, columns) is
/// generated by the same code every time, only the values change.
#[derive(Debug, Default)]
struct Triplets {
    rows: Vec<usize>,
    cols: Vec<usize>,
    vals: Vec<f64>,
}

impl Triplets {
    fn clear(&mut self) {
        self.rows.clear();
        self.cols.clear();
        self.vals.clear();
    }

    fn push(&mut self, r: usize, c: usize, v: f64) {
        self.rows.push(r);
        self.cols.push(c);
        self.vals.push(v);
    }
}

/// Index layout of the QP.
#[derive(Debug, Clone, Copy)]
struct Layout {
    n: usize,
    /// Rows of the zero cone: 3N dynamics (+ N ray equalities).
    n_zero: usize,
    /// Sticking inequality rows per step (2, or 1 for a ray).
    n_stick: usize,
    ray: bool,
}

impl Layout {
    fn iu(&self, j: usize) -> usize {
        2 * j
    }
    /// Column of state x_i, i = 1..=N.
    fn ix(&self, i: usize) -> usize {
        2 * self.n + 3 * (i - 1)
    }
    /// Column of slack s_i, i = 1..=N.
    fn is(&self, i: usize) -> usize {
        5 * self.n + (i - 1)
    }
    fn n_var(&self) -> usize {
        6 * self.n
    }
    fn row_box(&self) -> usize {
        self.n_zero
    }
    fn row_stick(&self) -> usize {
        self.row_box() + 4 * self.n
    }
    fn row_slack(&self) -> usize {
        self.row_stick() + self.n_stick * self.n
    }
    fn row_soc(&self) -> usize {
        self.row_slack() + self.n
    }
    fn n_con(&self) -> usize {
        self.row_soc() + 3 * self.n
    }
}

/// The MPC pushing controller for one contact (eq. 10). It owns one clarabel
/// solver, built once in [`MpcController::new`]; [`MpcController::solve`]
/// only updates values.
pub struct MpcController {
    config: MpcConfig,
    layout: Layout,
    /// Eq. 2's `B(c, h)`.
    b: Matrix3x2<f64>,
    /// Rows `a` of the sticking inequalities `a·u ≤ 0` in clarabel's form
    /// (`s = −a·u ≥ 0`), and the ray equality row when the cone is a ray.
    stick_rows: [[f64; 2]; 2],
    ray_row: [f64; 2],
    solver: DefaultSolver<f64>,
    /// Permutation from triplet order to CSC value order.
    perm: Vec<usize>,
    trip: Triplets,
    a_nz: Vec<f64>,
    q: Vec<f64>,
    bvec: Vec<f64>,
    /// Linearisation angles θ̄_0..θ̄_{N−1} of the last solve.
    theta_bar: Vec<f64>,
    /// Rotation Jacobians J_0..J_{N−1} of the last solve (J_0 = 0).
    jac: Vec<Vector2<f64>>,
    /// Inputs of the last successful solve (empty after a reset).
    prev_u: Vec<Vector2<f64>>,
}

impl std::fmt::Debug for MpcController {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MpcController")
            .field("config", &self.config)
            .field("b", &self.b)
            .field("ray", &self.layout.ray)
            .field("theta_bar", &self.theta_bar)
            .finish_non_exhaustive()
    }
}

fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

impl MpcController {
    /// Builds the controller and its solver for one contact.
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
        if !(vp.iter().chain(vm.iter()).all(|v| v.is_finite())) {
            return Err(MpcError::InvalidContact {
                field: "c",
                reason: "gives a non-finite sticking cone".into(),
            });
        }
        let ray = cross(vm, vp) < RAY_SIN;
        let (stick_rows, ray_row, n_stick) = if ray {
            let v = (vp + vm).normalize();
            // v × u = 0 (zero cone) and v·u ≥ 0, i.e. s = v·u: A row = −v.
            ([[-v.x, -v.y], [0.0, 0.0]], [-v.y, v.x], 1)
        } else {
            // v− × u ≥ 0 and u × v+ ≥ 0.
            ([[vm.y, -vm.x], [-vp.y, vp.x]], [0.0, 0.0], 2)
        };
        let nh = config.horizon;
        let layout = Layout {
            n: nh,
            n_zero: if ray { 4 * nh } else { 3 * nh },
            n_stick,
            ray,
        };

        // P: upper triangular, diagonal, constant for this controller.
        let nv = layout.n_var();
        let mut p_diag = vec![0.0; nv];
        for j in 0..nh {
            p_diag[layout.iu(j)] = 2.0 * config.r;
            p_diag[layout.iu(j) + 1] = 2.0 * config.r;
        }
        for i in 1..=nh {
            let w = if i == nh { config.q_terminal } else { 1.0 };
            p_diag[layout.ix(i)] = 2.0 * w * config.q_pos;
            p_diag[layout.ix(i) + 1] = 2.0 * w * config.q_pos;
            p_diag[layout.ix(i) + 2] = 2.0 * w * config.q_theta;
        }
        // Slacks: no quadratic term (an exact linear penalty), so they have
        // no P entry.
        let p_cols: Vec<usize> = (0..5 * nh).collect();
        let mut colptr = Vec::with_capacity(nv + 1);
        for col in 0..=nv {
            colptr.push(col.min(5 * nh));
        }
        let p = CscMatrix::new(nv, nv, colptr, p_cols, p_diag[..5 * nh].to_vec());

        // A: structure from a representative linearisation with no zero
        // values (θ̄ = 0.3, a generic S), so that equilibration sees typical
        // magnitudes; the pattern itself never depends on the values.
        let mut ctl_trip = Triplets::default();
        let theta_init = vec![0.3; nh];
        let s_init = Matrix2::new(20.0, 3.0, -3.0, 40.0);
        let jac_init = vec![Vector2::new(-3e-3, 5e-3); nh];
        assemble_a(
            &layout,
            &b,
            &stick_rows,
            ray_row,
            Nominal {
                theta_bar: &theta_init,
                jac: &jac_init,
            },
            &s_init,
            &mut ctl_trip,
        );
        let nnz = ctl_trip.vals.len();
        let mut order: Vec<usize> = (0..nnz).collect();
        order.sort_by_key(|&k| (ctl_trip.cols[k], ctl_trip.rows[k]));
        let mut perm = vec![0; nnz];
        let mut rowval = Vec::with_capacity(nnz);
        let mut a_nz = Vec::with_capacity(nnz);
        let mut a_colptr = vec![0usize; nv + 1];
        for (pos, &k) in order.iter().enumerate() {
            perm[k] = pos;
            rowval.push(ctl_trip.rows[k]);
            a_nz.push(ctl_trip.vals[k]);
            a_colptr[ctl_trip.cols[k] + 1] += 1;
        }
        for col in 0..nv {
            a_colptr[col + 1] += a_colptr[col];
        }
        let m = layout.n_con();
        let a = CscMatrix::new(m, nv, a_colptr, rowval, a_nz.clone());
        a.check_format().map_err(|e| MpcError::Setup(format!("A: {e}")))?;

        let mut q = vec![0.0; nv];
        let mut bvec = vec![0.0; m];
        fill_q(&layout, &config, [0.0; 3], &mut q);
        fill_b(
            &layout,
            &config,
            [0.1, 0.1, 0.0],
            Nominal {
                theta_bar: &theta_init,
                jac: &jac_init,
            },
            &s_init,
            Vector2::new(0.05, 0.05),
            &mut bvec,
        );

        let mut cones: Vec<SupportedConeT<f64>> =
            vec![ZeroConeT(layout.n_zero), NonnegativeConeT(4 * nh + n_stick * nh + nh)];
        cones.extend((0..nh).map(|_| SecondOrderConeT(3)));

        let settings = solver_settings(&config)?;
        let solver =
            DefaultSolver::new(&p, &q, &a, &bvec, &cones, settings).map_err(|e| MpcError::Setup(e.to_string()))?;
        if !solver.is_data_update_allowed() {
            return Err(MpcError::Setup("data updates not allowed".into()));
        }
        Ok(MpcController {
            config,
            layout,
            b,
            stick_rows,
            ray_row,
            solver,
            perm,
            trip: ctl_trip,
            a_nz,
            q,
            bvec,
            theta_bar: vec![0.0; nh],
            jac: vec![Vector2::zeros(); nh],
            prev_u: Vec::with_capacity(nh),
        })
    }

    /// The configuration this controller was built with.
    pub fn config(&self) -> &MpcConfig {
        &self.config
    }

    /// Eq. 2's `B(c, h)` of this contact.
    pub fn b_matrix(&self) -> Matrix3x2<f64> {
        self.b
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
        let nh = self.layout.n;
        let theta0 = com[2];
        let target = [target[0], target[1], theta0 + wrap_angle(target[2] - theta0)];

        // Linearisation angles: the previous plan shifted by one step,
        // re-integrated from the measured angle.
        self.theta_bar[0] = theta0;
        for i in 1..nh {
            // Shifted guess: ũ_{i−1} = previous u_i.
            let du = if self.prev_u.len() == nh {
                self.b[(2, 0)] * self.prev_u[i].x + self.b[(2, 1)] * self.prev_u[i].y
            } else {
                0.0
            };
            self.theta_bar[i] = self.theta_bar[i - 1] + du;
        }
        // Jacobian of the rotated position step with respect to θ_i at the
        // nominal (θ̄_i, ū_i): J_i = R'(θ̄_i) B_xy ū_i, ū_i the shifted plan.
        for i in 0..nh {
            self.jac[i] = if i > 0 && self.prev_u.len() == nh {
                let ub = self.prev_u[(i + 1).min(nh - 1)];
                let d = self.b * ub;
                let (sn, cs) = self.theta_bar[i].sin_cos();
                Vector2::new(-sn * d.x - cs * d.y, cs * d.x - sn * d.y)
            } else {
                Vector2::zeros()
            };
        }

        // Values of A, q, b; the structure is unchanged.
        self.trip.clear();
        assemble_a(
            &self.layout,
            &self.b,
            &self.stick_rows,
            self.ray_row,
            Nominal {
                theta_bar: &self.theta_bar,
                jac: &self.jac,
            },
            &s_mat,
            &mut self.trip,
        );
        for (k, &v) in self.trip.vals.iter().enumerate() {
            self.a_nz[self.perm[k]] = v;
        }
        fill_q(&self.layout, &self.config, target, &mut self.q);
        fill_b(
            &self.layout,
            &self.config,
            com,
            Nominal {
                theta_bar: &self.theta_bar,
                jac: &self.jac,
            },
            &s_mat,
            centre,
            &mut self.bvec,
        );
        let upd = |e: clarabel::solver::DataUpdateError| MpcError::Setup(e.to_string());
        self.solver.update_A(&self.a_nz).map_err(upd)?;
        self.solver.update_q(&self.q).map_err(upd)?;
        self.solver.update_b(&self.bvec).map_err(upd)?;

        self.solver.solve();
        let sol = &self.solver.solution;
        let status = sol.status;
        let iterations = sol.iterations;
        if !matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            self.prev_u.clear();
            return Err(MpcError::Solver {
                status: format!("{status:?}"),
                iterations,
            });
        }
        let [ux_max, uy_max] = self.config.u_max;
        let mut u = Vec::with_capacity(nh);
        for j in 0..nh {
            let (ux, uy) = (sol.x[self.layout.iu(j)], sol.x[self.layout.iu(j) + 1]);
            if !(ux.is_finite() && uy.is_finite()) {
                self.prev_u.clear();
                return Err(MpcError::Solver {
                    status: "NonFiniteSolution".into(),
                    iterations,
                });
            }
            u.push(Vector2::new(ux.clamp(-ux_max, ux_max), uy.clamp(-uy_max, uy_max)));
        }

        // Predicted states: the linearised model rolled out from `com`.
        let mut predicted = Vec::with_capacity(nh + 1);
        let mut x = com;
        predicted.push([x[0], x[1], wrap_angle(x[2])]);
        let mut mcr_slack: f64 = 0.0;
        for (j, uj) in u.iter().enumerate() {
            x = step(&self.b, self.theta_bar[j], self.jac[j], x, *uj);
            predicted.push([x[0], x[1], wrap_angle(x[2])]);
            let level = (s_mat * (Vector2::new(x[0], x[1]) - centre)).norm();
            mcr_slack = mcr_slack.max(level - 1.0);
        }
        self.prev_u.clear();
        self.prev_u.extend_from_slice(&u);
        Ok(MpcSolution {
            u,
            predicted,
            mcr_slack,
            iterations,
            solve_time: t0.elapsed(),
            status: format!("{status:?}"),
        })
    }
}

/// The nominal trajectory a solve linearises around: angles θ̄_i and
/// rotation Jacobians J_i, i = 0..N−1.
#[derive(Clone, Copy)]
struct Nominal<'a> {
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

fn solver_settings(config: &MpcConfig) -> Result<DefaultSettings<f64>, MpcError> {
    // Tuned on the benchmark (core/benches/mpc.rs): iterative refinement
    // roughly doubles the cost of each interior-point iteration (even one
    // refinement step needs a full KKT residual) and buys no accuracy this
    // small, equilibrated problem needs, so it is off; equilibration stays
    // on (without it clarabel needs ~50% more iterations). Presolve and zero
    // dropping are off so that data updates keep the sparsity pattern.
    DefaultSettingsBuilder::<f64>::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .max_iter(config.max_iter)
        .tol_gap_abs(config.tol)
        .tol_gap_rel(config.tol)
        .tol_feas(config.tol)
        .equilibrate_enable(true)
        .direct_solve_method("qdldl".to_string())
        .iterative_refinement_enable(false)
        .build()
        .map_err(|e| MpcError::Setup(e.to_string()))
}

/// All entries of `A` in a fixed order. Only the values depend on
/// `theta_bar` and `s`; every entry is pushed even when its value is zero.
fn assemble_a(
    l: &Layout,
    b: &Matrix3x2<f64>,
    stick_rows: &[[f64; 2]; 2],
    ray_row: [f64; 2],
    nom: Nominal<'_>,
    s: &Matrix2<f64>,
    t: &mut Triplets,
) {
    let n = l.n;
    let (theta_bar, jac) = (nom.theta_bar, nom.jac);
    // Dynamics: x_{i+1} − x_i − G_i u_i = 0 (x_0 on the right-hand side).
    for (i, &th) in theta_bar.iter().enumerate().take(n) {
        let (sn, cs) = th.sin_cos();
        // G = blockdiag(R(θ̄), 1) B, 3×2.
        let g = [
            [cs * b[(0, 0)] - sn * b[(1, 0)], cs * b[(0, 1)] - sn * b[(1, 1)]],
            [sn * b[(0, 0)] + cs * b[(1, 0)], sn * b[(0, 1)] + cs * b[(1, 1)]],
            [b[(2, 0)], b[(2, 1)]],
        ];
        for (k, gk) in g.iter().enumerate() {
            let row = 3 * i + k;
            t.push(row, l.iu(i), -gk[0]);
            t.push(row, l.iu(i) + 1, -gk[1]);
            t.push(row, l.ix(i + 1) + k, 1.0);
            if i > 0 {
                t.push(row, l.ix(i) + k, -1.0);
                // −J_i θ_i on the position rows.
                if k < 2 {
                    t.push(row, l.ix(i) + 2, -jac[i][k]);
                }
            }
        }
    }
    // Ray equalities v × u = 0.
    if l.ray {
        for j in 0..n {
            t.push(3 * n + j, l.iu(j), ray_row[0]);
            t.push(3 * n + j, l.iu(j) + 1, ray_row[1]);
        }
    }
    // Box: ±u ≤ u_max.
    for j in 0..n {
        let r = l.row_box() + 4 * j;
        t.push(r, l.iu(j), 1.0);
        t.push(r + 1, l.iu(j), -1.0);
        t.push(r + 2, l.iu(j) + 1, 1.0);
        t.push(r + 3, l.iu(j) + 1, -1.0);
    }
    // Sticking.
    for j in 0..n {
        for (k, a) in stick_rows.iter().enumerate().take(l.n_stick) {
            let r = l.row_stick() + l.n_stick * j + k;
            t.push(r, l.iu(j), a[0]);
            t.push(r, l.iu(j) + 1, a[1]);
        }
    }
    // Slack ≥ 0.
    for i in 1..=n {
        t.push(l.row_slack() + i - 1, l.is(i), -1.0);
    }
    // MCR cones: (1 + s_i, S (p_i − c)) ∈ SOC(3).
    for i in 1..=n {
        let r = l.row_soc() + 3 * (i - 1);
        t.push(r, l.is(i), -1.0);
        for k in 0..2 {
            t.push(r + 1 + k, l.ix(i), -s[(k, 0)]);
            t.push(r + 1 + k, l.ix(i) + 1, -s[(k, 1)]);
        }
    }
}

/// `q`: `−2 Q_i x*` on the states, the slack penalty on the slacks.
fn fill_q(l: &Layout, c: &MpcConfig, target: [f64; 3], q: &mut [f64]) {
    q.fill(0.0);
    for i in 1..=l.n {
        let w = if i == l.n { c.q_terminal } else { 1.0 };
        q[l.ix(i)] = -2.0 * w * c.q_pos * target[0];
        q[l.ix(i) + 1] = -2.0 * w * c.q_pos * target[1];
        q[l.ix(i) + 2] = -2.0 * w * c.q_theta * target[2];
        q[l.is(i)] = c.mcr_penalty;
    }
}

/// `b`: `x_0` in the first dynamics rows, `u_max` in the box rows, and
/// `(1, −S c)` in each MCR cone.
fn fill_b(
    l: &Layout,
    c: &MpcConfig,
    x0: [f64; 3],
    nom: Nominal<'_>,
    s: &Matrix2<f64>,
    centre: Vector2<f64>,
    b: &mut [f64],
) {
    let (theta_bar, jac) = (nom.theta_bar, nom.jac);
    b.fill(0.0);
    b[..3].copy_from_slice(&x0);
    for i in 1..l.n {
        b[3 * i] = -jac[i].x * theta_bar[i];
        b[3 * i + 1] = -jac[i].y * theta_bar[i];
    }
    for j in 0..l.n {
        let r = l.row_box() + 4 * j;
        b[r] = c.u_max[0];
        b[r + 1] = c.u_max[0];
        b[r + 2] = c.u_max[1];
        b[r + 3] = c.u_max[1];
    }
    let sc = s * centre;
    for i in 0..l.n {
        let r = l.row_soc() + 3 * i;
        b[r] = 1.0;
        b[r + 1] = -sc.x;
        b[r + 2] = -sc.y;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mcr::McrParams;
    use nalgebra::Point2;

    /// A contact on the left face of a box-like object: c = (−0.05, cy),
    /// inward normal +x.
    fn controller(config: MpcConfig, cy: f64) -> MpcController {
        MpcController::new(
            config,
            Vector2::new(-0.05, cy),
            Vector2::new(1.0, 0.0),
            LimitSurface::with_h(0.04),
        )
        .unwrap()
    }

    fn round(start: [f64; 3], target: [f64; 3]) -> Mcr {
        Mcr::for_round(
            Point2::new(start[0], start[1]),
            Point2::new(target[0], target[1]),
            &McrParams::default(),
        )
    }

    #[test]
    fn pushes_along_normal_at_full_speed_when_far() {
        for theta in [0.0, std::f64::consts::FRAC_PI_2, -2.5] {
            let mut mpc = controller(MpcConfig::default(), 0.0);
            // Behind the target along the world direction of n.
            let dir = Vector2::new(theta.cos(), theta.sin());
            let p = -dir * 0.2;
            let com = [p.x, p.y, theta];
            let target = [0.0, 0.0, theta];
            let sol = mpc.solve(com, target, &round(com, target)).unwrap();
            let u0 = sol.u[0];
            assert!((u0.x - 0.01).abs() < 1e-6, "u0 = {u0:?}");
            assert!(u0.y.abs() < 1e-6, "u0 = {u0:?}");
            assert_eq!(sol.u.len(), 10);
            assert_eq!(sol.predicted.len(), 11);
            assert!(sol.mcr_slack < 1e-6);
        }
    }

    #[test]
    fn inputs_satisfy_box_and_sticking() {
        for sticking in [StickingConstraint::MotionCone, StickingConstraint::FrictionCone] {
            for (cy, mu) in [(0.0, 0.6), (0.03, 0.6), (-0.04, 0.2), (0.02, 1.5)] {
                let config = MpcConfig {
                    sticking,
                    mu_c: mu,
                    ..MpcConfig::default()
                };
                let c = Vector2::new(-0.05, cy);
                let n = Vector2::new(1.0, 0.0);
                let ls = LimitSurface::with_h(0.04);
                let cone = MotionCone::new(c, n, mu, ls);
                let mut mpc = MpcController::new(config, c, n, ls).unwrap();
                for k in 0..8 {
                    let a = k as f64 * 0.8;
                    let com = [0.12 * a.cos(), 0.12 * a.sin(), 0.3 * k as f64 - 1.0];
                    let target = [0.0, 0.0, 0.0];
                    let sol = mpc.solve(com, target, &round(com, target)).unwrap();
                    for u in &sol.u {
                        assert!(u.x.abs() <= 0.01 + 1e-12 && u.y.abs() <= 0.01 + 1e-12);
                        if u.norm() < 1e-7 {
                            continue;
                        }
                        match sticking {
                            StickingConstraint::MotionCone => {
                                assert!(cone.contains(*u, 1e-5), "{u:?} outside the motion cone");
                            }
                            StickingConstraint::FrictionCone => {
                                // Eq. 9, row by row, with a tolerance relative to |u|.
                                let (t, n) = (cone.t(), cone.n);
                                assert!((-n * mu + t).dot(u) <= 1e-5 * u.norm(), "{u:?} outside eq. 9");
                                assert!((-n * mu - t).dot(u) <= 1e-5 * u.norm(), "{u:?} outside eq. 9");
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn predictions_follow_the_linearised_model() {
        let mut mpc = controller(MpcConfig::default(), 0.02);
        let mut com = [-0.1, 0.05, 0.4];
        let target = [0.0, 0.0, 0.0];
        let mcr = round(com, target);
        for _ in 0..3 {
            let sol = mpc.solve(com, target, &mcr).unwrap();
            let b = mpc.b_matrix();
            let th = mpc.linearisation_angles().to_vec();
            assert_eq!(th[0], com[2]);
            assert_eq!(sol.predicted[0], [com[0], com[1], wrap_angle(com[2])]);
            let mut theta = com[2]; // unwrapped θ_j of the rollout
            for j in 0..10 {
                let (p, q) = (sol.predicted[j], sol.predicted[j + 1]);
                let d = b * sol.u[j];
                // x_{j+1} = x_j + R(θ̄_j) B_xy u_j + J_j (θ_j − θ̄_j).
                let jac = mpc.jac[j] * (theta - th[j]);
                let r = nalgebra::Rotation2::new(th[j]) * Vector2::new(d.x, d.y) + jac;
                assert!((q[0] - p[0] - r.x).abs() < 1e-15);
                assert!((q[1] - p[1] - r.y).abs() < 1e-15);
                theta += d.z;
                assert!(wrap_angle(q[2] - p[2] - d.z).abs() < 1e-15);
                // The solver's own state variables agree with the rollout.
                let ix = mpc.layout.ix(j + 1);
                let xs = &mpc.solver.solution.x[ix..ix + 3];
                assert!((xs[0] - q[0]).abs() < 1e-6 && (xs[1] - q[1]).abs() < 1e-6);
                assert!(wrap_angle(xs[2] - q[2]).abs() < 1e-6);
            }
            // The next solve linearises around this plan, shifted by one
            // step and re-integrated from the new measured angle.
            com = sol.predicted[1];
            let sol2 = mpc.solve(com, target, &mcr).unwrap();
            let th2 = mpc.linearisation_angles();
            assert_eq!(th2[0], com[2]);
            for i in 1..10 {
                let dth = b[(2, 0)] * sol.u[i].x + b[(2, 1)] * sol.u[i].y;
                assert!((th2[i] - th2[i - 1] - dth).abs() < 1e-15);
                // J_i = R'(θ̄_i) B_xy ū_i with ū_i the shifted plan.
                let d = b * sol.u[(i + 1).min(9)];
                let (sn, cs) = th2[i].sin_cos();
                let j = Vector2::new(-sn * d.x - cs * d.y, cs * d.x - sn * d.y);
                assert!((mpc.jac[i] - j).norm() < 1e-15);
            }
            assert_eq!(mpc.jac[0], Vector2::zeros());
            com = sol2.predicted[1];
        }
    }

    #[test]
    fn closed_loop_on_own_model_converges() {
        let mut mpc = controller(MpcConfig::default(), 0.01);
        let start = [-0.15, 0.03, 0.1];
        let target = [0.0, 0.0, 0.0];
        let mcr = round(start, target);
        let mut x = start;
        let d0 = (x[0].hypot(x[1])).max(1e-12);
        let b = mpc.b_matrix();
        for _ in 0..60 {
            let sol = mpc.solve(x, target, &mcr).unwrap();
            x = step(&b, x[2], Vector2::zeros(), x, sol.u[0]);
        }
        let d = x[0].hypot(x[1]);
        assert!(d < 0.2 * d0, "distance {d} from {d0}; state {x:?}");
    }

    #[test]
    fn mcr_slack_zero_inside_positive_when_unreachable() {
        let mut mpc = controller(MpcConfig::default(), 0.0);
        let com = [-0.1, 0.0, 0.0];
        let target = [0.0, 0.0, 0.0];
        let sol = mpc.solve(com, target, &round(com, target)).unwrap();
        assert!(sol.mcr_slack < 1e-6, "slack {}", sol.mcr_slack);
        assert!(
            sol.predicted
                .iter()
                .all(|p| round(com, target).level(Point2::new(p[0], p[1])) <= 1.0 + 1e-6)
        );
        // A region 1 m away: the hard constraint is infeasible, the soft one
        // is solved with a positive slack.
        let far = Mcr::for_round(Point2::new(1.0, 1.0), Point2::new(1.01, 1.0), &McrParams::default());
        let sol = mpc.solve(com, target, &far).unwrap();
        assert!(sol.status == "Solved" || sol.status == "AlmostSolved");
        assert!(sol.mcr_slack > 10.0, "slack {}", sol.mcr_slack);
    }

    #[test]
    fn frictionless_contact_is_a_ray() {
        for sticking in [StickingConstraint::MotionCone, StickingConstraint::FrictionCone] {
            let config = MpcConfig {
                mu_c: 0.0,
                sticking,
                ..MpcConfig::default()
            };
            let c = Vector2::new(-0.05, 0.02);
            let n = Vector2::new(1.0, 0.0);
            let ls = LimitSurface::with_h(0.04);
            let mut mpc = MpcController::new(config, c, n, ls).unwrap();
            assert!(mpc.layout.ray);
            let v = match sticking {
                StickingConstraint::MotionCone => MotionCone::new(c, n, 0.0, ls).edges().0,
                StickingConstraint::FrictionCone => n,
            };
            let com = [-0.15, 0.0, 0.0];
            let target = [0.0, 0.0, 0.0];
            let sol = mpc.solve(com, target, &round(com, target)).unwrap();
            assert!(sol.u[0].norm() > 1e-3, "u0 = {:?}", sol.u[0]);
            for u in &sol.u {
                assert!(cross(v, *u).abs() < 1e-7, "{u:?} off the ray {v:?}");
                assert!(v.dot(u) >= -1e-9);
            }
        }
    }

    #[test]
    fn bad_config_names_the_field() {
        let cases: Vec<(MpcConfig, &str)> = vec![
            (
                MpcConfig {
                    horizon: 0,
                    ..MpcConfig::default()
                },
                "horizon",
            ),
            (
                MpcConfig {
                    horizon: 51,
                    ..MpcConfig::default()
                },
                "horizon",
            ),
            (
                MpcConfig {
                    u_max: [-0.01, 0.01],
                    ..MpcConfig::default()
                },
                "u_max[0]",
            ),
            (
                MpcConfig {
                    u_max: [0.01, f64::NAN],
                    ..MpcConfig::default()
                },
                "u_max[1]",
            ),
            (
                MpcConfig {
                    q_pos: f64::NAN,
                    ..MpcConfig::default()
                },
                "q_pos",
            ),
            (
                MpcConfig {
                    q_theta: -1.0,
                    ..MpcConfig::default()
                },
                "q_theta",
            ),
            (
                MpcConfig {
                    q_terminal: 0.0,
                    ..MpcConfig::default()
                },
                "q_terminal",
            ),
            (
                MpcConfig {
                    r: 0.0,
                    ..MpcConfig::default()
                },
                "r",
            ),
            (
                MpcConfig {
                    mcr_penalty: f64::INFINITY,
                    ..MpcConfig::default()
                },
                "mcr_penalty",
            ),
            (
                MpcConfig {
                    mu_c: -0.1,
                    ..MpcConfig::default()
                },
                "mu_c",
            ),
            (
                MpcConfig {
                    max_iter: 0,
                    ..MpcConfig::default()
                },
                "max_iter",
            ),
            (
                MpcConfig {
                    tol: 0.0,
                    ..MpcConfig::default()
                },
                "tol",
            ),
        ];
        for (config, field) in cases {
            let err = MpcController::new(
                config,
                Vector2::new(-0.05, 0.0),
                Vector2::new(1.0, 0.0),
                LimitSurface::with_h(0.04),
            )
            .unwrap_err();
            assert!(err.to_string().starts_with(&format!("{field}: ")), "{err} for {field}");
        }
        let ls = LimitSurface::with_h(0.04);
        let err = MpcController::new(MpcConfig::default(), Vector2::new(-0.05, 0.0), Vector2::zeros(), ls).unwrap_err();
        assert!(err.to_string().starts_with("n: "));
        let mut mpc = controller(MpcConfig::default(), 0.0);
        let mcr = round([0.1, 0.0, 0.0], [0.0; 3]);
        let err = mpc.solve([f64::NAN, 0.0, 0.0], [0.0; 3], &mcr).unwrap_err();
        assert_eq!(err, MpcError::NonFinite { input: "com" });
        let err = mpc.solve([0.1, 0.0, 0.0], [0.0, f64::INFINITY, 0.0], &mcr).unwrap_err();
        assert_eq!(err, MpcError::NonFinite { input: "target" });
    }

    #[test]
    fn config_round_trips_through_serde() {
        let c = MpcConfig {
            sticking: StickingConstraint::FrictionCone,
            ..MpcConfig::default()
        };
        let s = serde_json::to_string(&c).unwrap();
        assert!(s.contains("\"friction_cone\""));
        let back: MpcConfig = serde_json::from_str(&s).unwrap();
        assert_eq!(back, c);
        assert_eq!(MpcConfig::default().horizon, 10);
        assert_eq!(MpcConfig::default().u_max, [0.01, 0.01]);
        assert_eq!(MpcConfig::default().mu_c, 0.6);
    }
}
