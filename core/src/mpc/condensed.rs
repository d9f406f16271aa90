//! The fast solve of eq. 10: the dynamics condensed into the inputs, the
//! MCR checked on the result, and a dense active-set QP
//! ([`super::dense_qp`]) over the `2N` inputs alone.
//!
//! ## Condensing
//! The linearised model of the module docs is affine in the inputs, so every
//! predicted state is `x_i = c_i + G_i v` with `v = u ⊘ u_max` (the inputs
//! scaled to the unit box) and, from `x_0 = (p_0, θ_0)`,
//!
//! ```text
//!   G_θ,i+1 = G_θ,i + B_θ D E_i,             c_θ,i = θ_0,
//!   G_p,i+1 = G_p,i + R(θ̄_i) B_xy D E_i + J_i G_θ,i,
//!   c_p,i+1 = c_p,i + J_i (θ_0 − θ̄_i),
//! ```
//!
//! (`E_i` selects step i's two inputs, `D = diag(u_max)`). Eq. 8's cost is
//! then `½ vᵀ H v + fᵀ v + const` with `H = 2 (r D² ⊗ I + Σ_i w_i G_iᵀ Q G_i)`,
//! which is positive definite (`r > 0`), and the input box and the sticking
//! rows stay per-step constraints on `v`.
//!
//! ## The MCR, exactly
//! The MCR constraints `φ_i(v) = ‖S (p_i(v) − c)‖ − 1 ≤ s_i` are convex in
//! `v` (a norm of an affine map). The fast path first solves the QP without
//! them (a relaxation of eq. 10 with the slacks at zero). When every
//! predicted position of its optimum is inside the region, that optimum is
//! feasible for eq. 10 and optimal for a relaxation of it, hence eq. 10's
//! own optimum: nothing is approximated.
//!
//! Otherwise it solves eq. 10 with the slacks at zero by sequential
//! quadratic programming: each QP has every `φ_i` linearised at the current
//! plan (`φ_i(v_k) + ∇φ_iᵀ (v − v_k) ≤ 0`, an outer approximation of the
//! region) and the Hessian of the Lagrangian,
//! `H + Σ λ_i G_p,iᵀ Sᵀ (I − ŵŵᵀ) S G_p,i / ‖w‖` (`w = S (p_i − c)`), so
//! that near the solution it is Newton's method on the KKT conditions and
//! converges quadratically. It stops when every position is inside to
//! [`MCR_INSIDE_TOL`] and the plan moves by less than [`SQP_STEP_TOL`]. The
//! zero slacks are then optimal for eq. 10 exactly when every multiplier
//! `λ_i ≤ mcr_penalty` (the slack's price); a larger one means eq. 10 would
//! leave the region on purpose, and the fast path hands the solve to
//! clarabel ([`FastFailure::SlackNeeded`]), as it does when the iteration
//! does not converge in [`SQP_MAX_ITER`] steps.
//!
//! ## Guessing the active set
//! Every QP is first tried from a guess of its active set
//! ([`DenseQp::try_active_set`]): the last solve's final one shifted a step
//! as its plan is (the last step's rows repeated), or within an SQP the
//! previous iterate's. Rows are matched by what they are ([`RowKey`]: the
//! step, and which of its rows or its MCR cut), not by index, since the
//! cut rows differ from QP to QP. An accepted guess is the QP's optimum
//! (its KKT conditions are checked); a refused one costs two cheap rounds
//! before the dual method starts from scratch.

use super::dense_qp::{DenseQp, QpFailure};
use super::{Contact, MpcConfig, Nominal};
use nalgebra::{Matrix2, Vector2};
use std::fmt;

/// Tolerance on the MCR level `‖S (p − c)‖ − 1` under which a predicted
/// position counts as inside (its slack cost, `mcr_penalty` times this, is
/// far below clarabel's own tolerance).
pub(super) const MCR_INSIDE_TOL: f64 = 1e-10;

/// Largest plan change (of the scaled inputs `v`, whose box is `[−1, 1]`)
/// at which the SQP counts as converged: 10⁻⁴ of `u_max` (10⁻⁶ m). It
/// converges quadratically, so the plan it stops at is within about the
/// square of that of the optimum (the benchmark's 1440 closed-loop problems
/// agree with clarabel to 2·10⁻⁷ m); the region itself is held to
/// [`MCR_INSIDE_TOL`] whatever the step.
pub(super) const SQP_STEP_TOL: f64 = 1e-4;
/// Positions deeper inside the MCR than this (of the level `‖S (p − c)‖`)
/// get no linearised cut in an SQP iteration unless their multiplier is
/// positive: fewer rows, the same fixed point.
pub(super) const SQP_CUT_MARGIN: f64 = 0.25;
/// SQP iterations before the fast path gives up (it takes 2 to 4).
pub(super) const SQP_MAX_ITER: usize = 12;

/// Why the fast path did not answer (the controller then asks clarabel).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FastFailure {
    /// Eq. 10's optimum leaves the MCR on purpose: keeping the plan inside
    /// would cost more than the slack's price (`multiplier` > `mcr_penalty`).
    SlackNeeded {
        /// The largest MCR multiplier of the plan kept inside.
        multiplier: f64,
    },
    /// No plan of the linearised model keeps every predicted position in
    /// the MCR (a QP over an outer approximation of it was infeasible).
    McrUnreachable,
    /// The SQP over the MCR constraints did not converge.
    NotConverged {
        /// Iterations taken.
        iterations: usize,
        /// The largest `‖S (p_i − c)‖ − 1` of the last plan.
        excess: f64,
    },
    /// The dense QP ended without a solution.
    Qp(QpFailure),
}

impl fmt::Display for FastFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FastFailure::SlackNeeded { multiplier } => write!(
                f,
                "the plan leaves the MCR on purpose (its multiplier {multiplier:.3e} exceeds mcr_penalty)"
            ),
            FastFailure::McrUnreachable => f.write_str("no plan keeps the predictions inside the MCR"),
            FastFailure::NotConverged { iterations, excess } => write!(
                f,
                "the SQP over the MCR did not converge in {iterations} iterations (a position {excess:.2e} outside)"
            ),
            FastFailure::Qp(q) => write!(f, "the active-set QP failed: {q}"),
        }
    }
}

/// The condensed problem's workspace, reused across solves.
#[derive(Debug, Default)]
pub(super) struct Condensed {
    /// `G`, row-major 3N × 2N: rows `3(i−1)..3i` are `G_i`.
    g: Vec<f64>,
    /// `c`, 3N: the states under zero input.
    c: Vec<f64>,
    /// The cost's `H` and `f` (kept: each QP overwrites its own copy).
    h0: Vec<f64>,
    f0: Vec<f64>,
    h: Vec<f64>,
    f: Vec<f64>,
    qp: DenseQp,
    /// SQP state: the plan, the MCR multipliers and the cut rows.
    v: Vec<f64>,
    lam: Vec<f64>,
    cut_rows: Vec<usize>,
    /// The last solve's plan, and its MCR multipliers when the region
    /// bound it (empty otherwise): the next solve's warm start.
    prev_v: Vec<f64>,
    prev_lam: Vec<f64>,
    grad: Vec<f64>,
    /// The active rows of the last QP solved, as [`RowKey`]s, and those of
    /// the last solve's final QP (the next solve's guess, shifted a step).
    keys: Vec<RowKey>,
    prev_keys: Vec<RowKey>,
    guess: Vec<usize>,
}

/// Rows per step of [`Condensed::linear_rows`]: the ray's equality or a
/// second sticking row, one sticking row, and the four bounds.
const ROWS_PER_STEP: usize = 6;

/// A QP row by what it is rather than by its index, so that an active set
/// carries over from one QP to the next: the step, and the row's place
/// among that step's linear rows (below [`ROWS_PER_STEP`]) or
/// [`ROWS_PER_STEP`] for the step's MCR cut.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct RowKey {
    step: u16,
    kind: u8,
}

/// Where a QP's guess of its active set comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Guess {
    /// No guess: the dual method from the unconstrained minimum.
    Cold,
    /// The last solve's final active set, shifted a step as the plan is.
    Shifted,
    /// The active set of the QP just solved (the SQP's previous iterate).
    Last,
}

impl Condensed {
    /// Solves the relaxed QP for the current linearisation; returns the
    /// unclamped inputs `u_0..u_{N−1}` and the active-set changes taken.
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &mut self,
        config: &MpcConfig,
        contact: &Contact,
        nom: Nominal<'_>,
        com: [f64; 3],
        target: [f64; 3],
        s_mat: &Matrix2<f64>,
        centre: Vector2<f64>,
        warm: bool,
        out: &mut Vec<Vector2<f64>>,
    ) -> Result<u32, FastFailure> {
        let r = self.solve_inner(config, contact, nom, com, target, s_mat, centre, warm, out);
        if r.is_err() {
            self.prev_lam.clear();
            self.prev_keys.clear();
        }
        r
    }

    #[allow(clippy::too_many_arguments)]
    fn solve_inner(
        &mut self,
        config: &MpcConfig,
        contact: &Contact,
        nom: Nominal<'_>,
        com: [f64; 3],
        target: [f64; 3],
        s_mat: &Matrix2<f64>,
        centre: Vector2<f64>,
        warm: bool,
        out: &mut Vec<Vector2<f64>>,
    ) -> Result<u32, FastFailure> {
        let n = config.horizon;
        let nv = 2 * n;
        let [dx, dy] = config.u_max;
        let b = &contact.b;
        self.condense(n, b, nom, com, [dx, dy]);

        // Cost: H = 2 (r D² + Σ w_i G_iᵀ Q G_i), f = 2 Σ w_i G_iᵀ Q (c_i − x*).
        let (h0, f0) = (&mut self.h0, &mut self.f0);
        h0.clear();
        h0.resize(nv * nv, 0.0);
        f0.clear();
        f0.resize(nv, 0.0);
        for k in 0..n {
            h0[(2 * k) * nv + 2 * k] = 2.0 * config.r * dx * dx;
            h0[(2 * k + 1) * nv + 2 * k + 1] = 2.0 * config.r * dy * dy;
        }
        let weights = [config.q_pos, config.q_pos, config.q_theta];
        for i in 1..=n {
            let w = if i == n { config.q_terminal } else { 1.0 };
            let cols = 2 * i;
            for (k, &qk) in weights.iter().enumerate() {
                let wq = 2.0 * w * qk;
                let row = 3 * (i - 1) + k;
                let g = &self.g[row * nv..row * nv + cols];
                let e = self.c[row] - target[k];
                for a in 0..cols {
                    let ga = wq * g[a];
                    if ga == 0.0 {
                        continue;
                    }
                    f0[a] += ga * e;
                    for (h, gb) in h0[a * nv..a * nv + cols].iter_mut().zip(g) {
                        *h += ga * gb;
                    }
                }
            }
        }

        let max_changes = 20 * nv + 50;
        let mut changes = 0;
        // Warm start: when the MCR bound the last plan, start the SQP from
        // that plan and its multipliers, shifted by one step (the relaxed
        // QP would only find the region binding again). Exact either way:
        // the SQP's fixed point is eq. 10's optimum.
        let warm_guess = warm && self.prev_v.len() == nv;
        let warm = warm && self.prev_lam.len() == n && self.prev_v.len() == nv;
        let mut excess;
        if warm {
            self.v.clear();
            self.v.extend_from_slice(&self.prev_v[2..]);
            self.v.extend_from_slice(&self.prev_v[nv - 2..]);
            self.lam.clear();
            self.lam.extend_from_slice(&self.prev_lam[1..]);
            self.lam.push(self.prev_lam[n - 1]);
            excess = f64::INFINITY;
        } else {
            // The relaxation: no MCR rows.
            self.h.clone_from(&self.h0);
            self.f.clone_from(&self.f0);
            self.linear_rows(config, contact);
            let guess = if warm_guess { Guess::Shifted } else { Guess::Cold };
            changes = self.qp_solve(n, guess, false, max_changes).map_err(FastFailure::Qp)?;
            self.v.clear();
            self.v.extend_from_slice(self.qp.x());
            excess = self.excess(n, s_mat, centre);
            if !excess.is_finite() {
                return Err(FastFailure::Qp(QpFailure::NonFinite));
            }
            self.lam.clear();
            self.lam.resize(n, 0.0);
        }
        self.prev_lam.clear();
        if excess > MCR_INSIDE_TOL {
            // SQP over the MCR constraints with zero slacks.
            let mut converged = false;
            for it in 0..SQP_MAX_ITER {
                self.h.clone_from(&self.h0);
                self.f.clone_from(&self.f0);
                self.linear_rows(config, contact);
                self.cut_rows.clear();
                for i in 1..=n {
                    let cols = 2 * i;
                    let (p, gp) = position(&self.g, &self.c, &self.v, i, nv);
                    let w = s_mat * (p - centre);
                    let wn = w.norm();
                    if wn.is_nan() || wn <= 1e-12 {
                        // At the region's centre: far inside, no cut.
                        self.cut_rows.push(usize::MAX);
                        continue;
                    }
                    // A position well inside, with no multiplier, needs no cut
                    // this iteration (the final check covers every position).
                    if wn < 1.0 - SQP_CUT_MARGIN && self.lam[i - 1] == 0.0 {
                        self.cut_rows.push(usize::MAX);
                        continue;
                    }
                    // ∇_p φ = Sᵀ w / ‖w‖; ∇_v φ = G_pᵀ ∇_p φ.
                    let gpp = s_mat.transpose() * w / wn;
                    self.grad.clear();
                    self.grad.extend((0..cols).map(|a| gp[0][a] * gpp.x + gp[1][a] * gpp.y));
                    let phi = wn - 1.0;
                    let gv: f64 = self.grad.iter().zip(&self.v).map(|(g, v)| g * v).sum();
                    self.cut_rows.push(self.qp.push_le(0, &self.grad, gv - phi));
                    // λ_i ∇²φ_i = λ_i G_pᵀ Sᵀ (I − ŵŵᵀ) S G_p / ‖w‖, and its
                    // share of the linear term, −λ_i ∇²φ_i v_k.
                    let lam = self.lam[i - 1];
                    if lam > 0.0 {
                        let wh = w / wn;
                        let proj = nalgebra::Matrix2::identity() - wh * wh.transpose();
                        let m = s_mat.transpose() * proj * s_mat * (lam / wn);
                        let mv = |a: usize| {
                            (
                                m[(0, 0)] * gp[0][a] + m[(0, 1)] * gp[1][a],
                                m[(1, 0)] * gp[0][a] + m[(1, 1)] * gp[1][a],
                            )
                        };
                        for a in 0..cols {
                            let (ma0, ma1) = mv(a);
                            let mut hv = 0.0;
                            let hrow = &mut self.h[a * nv..a * nv + cols];
                            for (b, h) in hrow.iter_mut().enumerate() {
                                let hab = ma0 * gp[0][b] + ma1 * gp[1][b];
                                *h += hab;
                                hv += hab * self.v[b];
                            }
                            self.f[a] -= hv;
                        }
                    }
                }
                // Every QP's region contains eq. 10's (the cuts are outer
                // approximations), so an infeasible one proves that no plan
                // stays inside: the slacks are needed.
                // The first iterate of a warm start is the last solve's
                // plan, so its active set is the guess; after that (and
                // after the relaxation) the previous QP's.
                let guess = if it == 0 && warm { Guess::Shifted } else { Guess::Last };
                changes += self.qp_solve(n, guess, true, max_changes).map_err(|e| match e {
                    QpFailure::Infeasible => FastFailure::McrUnreachable,
                    e => FastFailure::Qp(e),
                })?;
                let step = self
                    .v
                    .iter()
                    .zip(self.qp.x())
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                self.v.clear();
                self.v.extend_from_slice(self.qp.x());
                for i in 0..n {
                    let r = self.cut_rows[i];
                    self.lam[i] = if r == usize::MAX { 0.0 } else { self.qp.multiplier(r) };
                }
                excess = self.excess(n, s_mat, centre);
                if !excess.is_finite() {
                    return Err(FastFailure::Qp(QpFailure::NonFinite));
                }
                if excess <= MCR_INSIDE_TOL && step <= SQP_STEP_TOL {
                    converged = true;
                    break;
                }
                if it + 1 == SQP_MAX_ITER {
                    return Err(FastFailure::NotConverged {
                        iterations: SQP_MAX_ITER,
                        excess,
                    });
                }
            }
            debug_assert!(converged);
            let worst = self.lam.iter().copied().fold(0.0, f64::max);
            if worst > config.mcr_penalty {
                return Err(FastFailure::SlackNeeded { multiplier: worst });
            }
            if worst > 0.0 {
                self.prev_lam.clone_from(&self.lam);
            }
        }
        self.prev_v.clone_from(&self.v);
        std::mem::swap(&mut self.prev_keys, &mut self.keys);
        out.clear();
        out.extend((0..n).map(|j| Vector2::new(self.v[2 * j] * dx, self.v[2 * j + 1] * dy)));
        Ok(changes as u32)
    }

    /// Solves the QP in `self.qp` with `self.h`, `self.f`: first by
    /// trying the `guess` of its active set (one KKT solve, accepted only
    /// when it is the optimum: [`DenseQp::try_active_set`]), else by the
    /// dual method from scratch. Records the active set found in
    /// `self.keys`. `cuts`: whether rows past the linear ones are the MCR
    /// cuts of `self.cut_rows`. Returns the active-set changes taken (0
    /// for an accepted guess).
    fn qp_solve(&mut self, n: usize, guess: Guess, cuts: bool, max_changes: usize) -> Result<usize, QpFailure> {
        let linear = ROWS_PER_STEP * n;
        self.guess.clear();
        let row_of = |key: RowKey, cut_rows: &[usize]| -> Option<usize> {
            let step = key.step as usize;
            if step >= n {
                None
            } else if (key.kind as usize) < ROWS_PER_STEP {
                Some(step * ROWS_PER_STEP + key.kind as usize)
            } else if cuts {
                cut_rows.get(step).copied().filter(|&r| r != usize::MAX)
            } else {
                None
            }
        };
        match guess {
            Guess::Cold => {}
            Guess::Last => {
                for &k in &self.keys {
                    self.guess.extend(row_of(k, &self.cut_rows));
                }
            }
            Guess::Shifted => {
                for &k in &self.prev_keys {
                    let step = k.step as usize;
                    if step >= 1 {
                        self.guess.extend(row_of(
                            RowKey {
                                step: k.step - 1,
                                kind: k.kind,
                            },
                            &self.cut_rows,
                        ));
                    }
                    // The plan's last step repeats: so does its active set.
                    if step + 1 == n {
                        self.guess.extend(row_of(k, &self.cut_rows));
                    }
                }
            }
        }
        let changes = if guess != Guess::Cold && self.qp.try_active_set(&self.h, &self.f, &self.guess) {
            0
        } else {
            self.qp.solve(&mut self.h, &self.f, max_changes)?
        };
        self.keys.clear();
        for &r in self.qp.active() {
            let key = if r < linear {
                RowKey {
                    step: (r / ROWS_PER_STEP) as u16,
                    kind: (r % ROWS_PER_STEP) as u8,
                }
            } else if let Some(step) = self.cut_rows.iter().position(|&c| c == r).filter(|_| cuts) {
                RowKey {
                    step: step as u16,
                    kind: ROWS_PER_STEP as u8,
                }
            } else {
                continue;
            };
            self.keys.push(key);
        }
        Ok(changes)
    }

    /// The input box, the sticking rows (`a·u ≤ 0`) and, for a ray, its
    /// equality, on the scaled inputs.
    fn linear_rows(&mut self, config: &MpcConfig, contact: &Contact) {
        let n = config.horizon;
        let [dx, dy] = config.u_max;
        let qp = &mut self.qp;
        qp.reset(2 * n);
        for j in 0..n {
            let lo = 2 * j;
            if contact.ray {
                let e = contact.ray_row;
                qp.push_eq(lo, &[e[0] * dx, e[1] * dy], 0.0);
            }
            let rows = if contact.ray { 1 } else { 2 };
            for a in &contact.stick_rows[..rows] {
                qp.push_le(lo, &[a[0] * dx, a[1] * dy], 0.0);
            }
            qp.push_le(lo, &[1.0], 1.0);
            qp.push_le(lo, &[-1.0], 1.0);
            qp.push_le(lo + 1, &[1.0], 1.0);
            qp.push_le(lo + 1, &[-1.0], 1.0);
        }
        debug_assert_eq!(qp.rows_len(), ROWS_PER_STEP * n);
    }

    /// The largest `‖S (p_i − c)‖ − 1` of the current plan.
    fn excess(&self, n: usize, s_mat: &Matrix2<f64>, centre: Vector2<f64>) -> f64 {
        (1..=n)
            .map(|i| (s_mat * (position(&self.g, &self.c, &self.v, i, 2 * n).0 - centre)).norm() - 1.0)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Fills `G` and `c` by the recursion of the module docs.
    fn condense(&mut self, n: usize, b: &nalgebra::Matrix3x2<f64>, nom: Nominal<'_>, com: [f64; 3], d: [f64; 2]) {
        let nv = 2 * n;
        self.g.clear();
        self.g.resize(3 * n * nv, 0.0);
        self.c.clear();
        self.c.resize(3 * n, 0.0);
        let theta0 = com[2];
        let mut cp = Vector2::new(com[0], com[1]);
        for i in 0..n {
            let (sn, cs) = nom.theta_bar[i].sin_cos();
            // blockdiag(R(θ̄_i), 1) B D.
            let bd = |r: usize, k: usize| b[(r, k)] * d[k];
            let step = [
                [cs * bd(0, 0) - sn * bd(1, 0), cs * bd(0, 1) - sn * bd(1, 1)],
                [sn * bd(0, 0) + cs * bd(1, 0), sn * bd(0, 1) + cs * bd(1, 1)],
                [bd(2, 0), bd(2, 1)],
            ];
            let jac = nom.jac[i];
            let (next, prev) = (3 * i, 3 * i as isize - 3);
            // Rows of x_{i+1} from those of x_i (x_0 has G = 0).
            for k in 0..3 {
                let dst = (next + k) * nv;
                if prev >= 0 {
                    let src = (prev as usize + k) * nv;
                    self.g.copy_within(src..src + 2 * i, dst);
                    if k < 2 && jac[k] != 0.0 {
                        let th = (prev as usize + 2) * nv;
                        for a in 0..2 * i {
                            self.g[dst + a] += jac[k] * self.g[th + a];
                        }
                    }
                }
                self.g[dst + 2 * i] = step[k][0];
                self.g[dst + 2 * i + 1] = step[k][1];
            }
            cp += jac * (theta0 - nom.theta_bar[i]);
            self.c[next] = cp.x;
            self.c[next + 1] = cp.y;
            self.c[next + 2] = theta0;
        }
    }
}

/// The predicted position `p_i = c_p,i + G_p,i v`, and the two rows of
/// `G_p,i` (over `v_0..v_{2i−1}`).
fn position<'a>(g: &'a [f64], c: &[f64], v: &[f64], i: usize, nv: usize) -> (Vector2<f64>, [&'a [f64]; 2]) {
    let row = 3 * (i - 1);
    let g0 = &g[row * nv..row * nv + 2 * i];
    let g1 = &g[(row + 1) * nv..(row + 1) * nv + 2 * i];
    let dot = |g: &[f64]| g.iter().zip(v).map(|(g, v)| g * v).sum::<f64>();
    (Vector2::new(c[row] + dot(g0), c[row + 1] + dot(g1)), [g0, g1])
}
