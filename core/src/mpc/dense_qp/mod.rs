//! A small dense strictly convex QP solver: Goldfarb and Idnani's dual
//! active-set method (D. Goldfarb, A. Idnani, "A numerically stable dual
//! method for solving strictly convex quadratic programs", Math. Prog. 27,
//! 1983), for the condensed pushing MPC of [`super::condensed`].
//!
//! ```text
//!   minimise ½ xᵀ H x + fᵀ x   subject to   aᵢ·x ≤ bᵢ (i ∈ I),  aᵢ·x = bᵢ (i ∈ E)
//! ```
//!
//! with `H` symmetric positive definite. The method starts from the
//! unconstrained minimum `−H⁻¹ f` and adds the most violated constraint at
//! a time, dropping any whose multiplier would turn negative; every
//! iterate is optimal for the constraints active so far, so it ends after
//! about as many steps as constraints are active at the solution. It keeps
//! `J = L⁻ᵀ Q` (with `H = L Lᵀ`) and the upper-triangular `R` of the
//! active normals, `Jᵀ N = [R; 0]`, updated by Givens rotations.
//!
//! Why hand-written: the Rust ports of this method (`quadprog`) are
//! GPL-2.0, which this Apache-2.0 project cannot take; OSQP (`osqp`) is a
//! first-order method that needs its polishing step and a C build to reach
//! the 10⁻⁶ agreement with clarabel the tests ask for; clarabel itself is
//! the reference the fast path is checked against. The problems here have
//! at most 2·[`super::MAX_HORIZON`] variables.
//!
//! A constraint row is stored densely over a contiguous range of variables
//! (the input box and the sticking rows touch one step's two inputs).

use std::fmt;

mod guess;

/// Why a solve ended without a solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QpFailure {
    /// `H` is not numerically positive definite.
    NotPositiveDefinite,
    /// The constraints cannot all be met.
    Infeasible,
    /// An equality row is linearly dependent on the others.
    DependentEquality,
    /// The iteration limit was reached.
    IterationLimit,
    /// A non-finite number appeared.
    NonFinite,
}

impl fmt::Display for QpFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            QpFailure::NotPositiveDefinite => "the Hessian is not positive definite",
            QpFailure::Infeasible => "the constraints are infeasible",
            QpFailure::DependentEquality => "an equality constraint is dependent on the others",
            QpFailure::IterationLimit => "the iteration limit was reached",
            QpFailure::NonFinite => "a non-finite value appeared",
        })
    }
}

#[derive(Debug, Clone, Copy)]
struct Row {
    /// First variable of the row.
    lo: usize,
    /// Offset of the coefficients in `DenseQp::coef`.
    off: usize,
    len: usize,
    /// Right-hand side `b`.
    rhs: f64,
    /// `1/‖a‖`, the normalisation applied.
    scale: f64,
    eq: bool,
}

/// The solver's constraint set and workspace, reused across solves (no
/// allocation once the sizes have been seen).
#[derive(Debug, Default)]
pub(crate) struct DenseQp {
    n: usize,
    rows: Vec<Row>,
    coef: Vec<f64>,
    /// `J`, column-major n×n.
    j: Vec<f64>,
    /// `R`, column-major n×n, upper triangular in its first `iq` columns.
    r: Vec<f64>,
    x: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    rdir: Vec<f64>,
    /// Multipliers of the active constraints, in `active` order.
    mult: Vec<f64>,
    active: Vec<usize>,
    is_active: Vec<bool>,
    iq: usize,
    /// Workspace of [`DenseQp::try_active_set`].
    guess: guess::GuessWork,
}

/// Violation tolerance on `a·x − b` (the rows are normalised, the
/// variables of order 1).
const FEAS_TOL: f64 = 1e-11;

impl DenseQp {
    /// Starts a new problem in `n` variables with no constraints.
    pub fn reset(&mut self, n: usize) {
        self.n = n;
        self.rows.clear();
        self.coef.clear();
    }

    /// Adds `a·x[lo..lo + a.len()] ≤ b` (normalised) and returns its index.
    pub fn push_le(&mut self, lo: usize, a: &[f64], b: f64) -> usize {
        self.push(lo, a, b, false);
        self.rows.len() - 1
    }

    /// Adds `a·x[lo..lo + a.len()] = b`; the row is normalised.
    pub fn push_eq(&mut self, lo: usize, a: &[f64], b: f64) {
        self.push(lo, a, b, true);
    }

    fn push(&mut self, lo: usize, a: &[f64], b: f64, eq: bool) {
        debug_assert!(lo + a.len() <= self.n);
        let norm = a.iter().map(|v| v * v).sum::<f64>().sqrt();
        let s = if norm > 0.0 { 1.0 / norm } else { 1.0 };
        let off = self.coef.len();
        self.coef.extend(a.iter().map(|v| v * s));
        self.rows.push(Row {
            lo,
            off,
            len: a.len(),
            rhs: b * s,
            scale: s,
            eq,
        });
    }

    /// Number of constraint rows.
    pub fn rows_len(&self) -> usize {
        self.rows.len()
    }

    /// The solution of the last successful solve.
    pub fn x(&self) -> &[f64] {
        &self.x
    }

    /// `a_i·x − b_i` for row `i` at `x` (positive when violated).
    fn violation(&self, i: usize, x: &[f64]) -> f64 {
        let row = self.rows[i];
        let a = &self.coef[row.off..row.off + row.len];
        let x = &x[row.lo..row.lo + row.len];
        // The box rows (one variable) and the sticking rows (two) are most
        // of the scan: no iterator for them.
        let ax = match (a, x) {
            ([a0], [x0]) => a0 * x0,
            ([a0, a1], [x0, x1]) => a0 * x0 + a1 * x1,
            _ => a.iter().zip(x).map(|(a, x)| a * x).sum::<f64>(),
        };
        ax - row.rhs
    }

    /// `d = Jᵀ n` with `n = −a_i` (the method's constraints are `n·x ≥ −b`).
    fn set_d(&mut self, i: usize) {
        let row = self.rows[i];
        let n = self.n;
        let a = &self.coef[row.off..row.off + row.len];
        for c in 0..n {
            let col = &self.j[c * n + row.lo..c * n + row.lo + row.len];
            self.d[c] = -col.iter().zip(a).map(|(j, a)| j * a).sum::<f64>();
        }
    }

    /// `z = J₂ d₂` (the primal step) and `rdir = R⁻¹ d₁` (the dual step).
    fn directions(&mut self) {
        let (n, iq) = (self.n, self.iq);
        self.z.fill(0.0);
        for c in iq..n {
            let dc = self.d[c];
            if dc != 0.0 {
                for (z, j) in self.z.iter_mut().zip(&self.j[c * n..(c + 1) * n]) {
                    *z += j * dc;
                }
            }
        }
        for i in (0..iq).rev() {
            let mut s = self.d[i];
            for k in i + 1..iq {
                s -= self.r[k * n + i] * self.rdir[k];
            }
            self.rdir[i] = s / self.r[i * n + i];
        }
    }

    /// `‖d₂‖²`, the curvature `zᵀ n` along the primal step.
    fn curvature(&self) -> f64 {
        self.d[self.iq..self.n].iter().map(|v| v * v).sum()
    }

    /// Adds the constraint whose `d = Jᵀ n` is in `self.d` to the active
    /// set: rotates `d₂` onto its first entry and appends it to `R`.
    fn add_active(&mut self, i: usize, mult: f64) -> bool {
        let (n, iq) = (self.n, self.iq);
        for c in (iq + 1..n).rev() {
            let (a, b) = (self.d[c - 1], self.d[c]);
            if b == 0.0 {
                continue;
            }
            let h = a.hypot(b);
            let (cs, sn) = (a / h, b / h);
            self.d[c - 1] = h;
            self.d[c] = 0.0;
            rotate_columns(&mut self.j, n, c - 1, c, cs, sn);
        }
        let dn = self.d[..=iq].iter().map(|v| v * v).sum::<f64>().sqrt();
        let pivot = self.d[iq].abs();
        if pivot.is_nan() || pivot <= 1e-13 * dn.max(f64::MIN_POSITIVE) {
            return false;
        }
        self.r[iq * n..iq * n + iq + 1].copy_from_slice(&self.d[..=iq]);
        self.active.push(i);
        self.mult.push(mult);
        self.is_active[i] = true;
        self.iq += 1;
        true
    }

    /// Drops the active constraint at position `k`, restoring `R`'s
    /// triangular form with rotations that `J` follows.
    fn drop_active(&mut self, k: usize) {
        let n = self.n;
        let i = self.active.remove(k);
        self.mult.remove(k);
        self.is_active[i] = false;
        let iq = self.iq;
        for c in k..iq - 1 {
            self.r.copy_within((c + 1) * n..(c + 1) * n + c + 2, c * n);
        }
        for c in k..iq - 1 {
            let (a, b) = (self.r[c * n + c], self.r[c * n + c + 1]);
            if b == 0.0 {
                continue;
            }
            let h = a.hypot(b);
            let (cs, sn) = (a / h, b / h);
            for col in c..iq - 1 {
                let (t1, t2) = (self.r[col * n + c], self.r[col * n + c + 1]);
                self.r[col * n + c] = cs * t1 + sn * t2;
                self.r[col * n + c + 1] = -sn * t1 + cs * t2;
            }
            rotate_columns(&mut self.j, n, c, c + 1, cs, sn);
        }
        self.iq -= 1;
    }

    /// Solves the QP with Hessian `h` (row-major n×n, symmetric; its lower
    /// triangle is overwritten by the Cholesky factor) and linear term
    /// `f`. Returns the number of active-set changes.
    pub fn solve(&mut self, h: &mut [f64], f: &[f64], max_iter: usize) -> Result<usize, QpFailure> {
        let n = self.n;
        debug_assert!(h.len() == n * n && f.len() == n);
        let m = self.rows.len();
        for v in [&mut self.x, &mut self.d, &mut self.z, &mut self.rdir] {
            v.clear();
            v.resize(n, 0.0);
        }
        self.j.clear();
        self.j.resize(n * n, 0.0);
        self.r.clear();
        self.r.resize(n * n, 0.0);
        self.mult.clear();
        self.active.clear();
        self.is_active.clear();
        self.is_active.resize(m, false);
        self.iq = 0;

        // H = L Lᵀ (lower triangle of h, row-major).
        if !cholesky(h, n) {
            return Err(QpFailure::NotPositiveDefinite);
        }
        // J = L⁻ᵀ: column c of J is row c of L⁻¹. Solve L y = e_c for each c
        // (y = column c of L⁻¹, zero above c), and scatter it into row c
        // of J.
        for c in 0..n {
            for i in c..n {
                let row_i = &h[i * n..i * n + i + 1];
                let e = if i == c { 1.0 } else { 0.0 };
                self.d[i] = (e - dot(&row_i[c..i], &self.d[c..i])) / row_i[i];
            }
            for i in c..n {
                // (L⁻¹)[i][c] = J[c][i]: J column i, row c.
                self.j[i * n + c] = self.d[i];
            }
            self.d[c..].fill(0.0);
        }
        // x = −H⁻¹ f = −J Jᵀ f.
        for c in 0..n {
            let col = &self.j[c * n..(c + 1) * n];
            self.d[c] = col.iter().zip(f).map(|(j, f)| j * f).sum();
        }
        for c in 0..n {
            let dc = self.d[c];
            for (x, j) in self.x.iter_mut().zip(&self.j[c * n..(c + 1) * n]) {
                *x -= j * dc;
            }
        }

        // Equalities first: each is a full step onto its hyperplane.
        for i in 0..m {
            if !self.rows[i].eq {
                continue;
            }
            self.set_d(i);
            self.directions();
            let curv = self.curvature();
            if curv.is_nan() || curv <= 0.0 {
                return Err(QpFailure::DependentEquality);
            }
            // s = n·x − c = b − a·x; step t = −s / (zᵀn).
            let t = self.violation(i, &self.x) / curv;
            self.step_primal(t);
            let q = self.iq;
            for k in 0..q {
                self.mult[k] -= t * self.rdir[k];
            }
            if !self.add_active(i, t) {
                return Err(QpFailure::DependentEquality);
            }
        }

        let mut changes = 0;
        loop {
            // The most violated inactive inequality.
            let mut p = None;
            let mut worst = FEAS_TOL;
            for i in 0..m {
                if self.is_active[i] || self.rows[i].eq {
                    continue;
                }
                let v = self.violation(i, &self.x);
                if !v.is_finite() {
                    return Err(QpFailure::NonFinite);
                }
                if v > worst {
                    worst = v;
                    p = Some(i);
                }
            }
            let Some(p) = p else {
                return Ok(changes);
            };
            let mut u_p = 0.0;
            loop {
                changes += 1;
                if changes > max_iter {
                    return Err(QpFailure::IterationLimit);
                }
                self.set_d(p);
                self.directions();
                // Partial step: the first active inequality whose
                // multiplier reaches zero.
                let (mut t1, mut drop) = (f64::INFINITY, None);
                for k in 0..self.iq {
                    if self.rows[self.active[k]].eq {
                        continue;
                    }
                    let rk = self.rdir[k];
                    if rk > 0.0 {
                        let ratio = self.mult[k] / rk;
                        if ratio < t1 {
                            t1 = ratio;
                            drop = Some(k);
                        }
                    }
                }
                let curv = self.curvature();
                let viol = self.violation(p, &self.x);
                let t2 = if curv > 1e-24 { viol / curv } else { f64::INFINITY };
                let t = t1.min(t2);
                if !t.is_finite() {
                    return Err(QpFailure::Infeasible);
                }
                for k in 0..self.iq {
                    self.mult[k] -= t * self.rdir[k];
                }
                u_p += t;
                if t2.is_finite() {
                    self.step_primal(t);
                }
                if t2 <= t1 {
                    if !self.add_active(p, u_p) {
                        return Err(QpFailure::Infeasible);
                    }
                    break;
                }
                let Some(k) = drop else {
                    return Err(QpFailure::Infeasible);
                };
                self.drop_active(k);
            }
        }
    }

    fn step_primal(&mut self, t: f64) {
        for (x, z) in self.x.iter_mut().zip(&self.z) {
            *x += t * z;
        }
    }

    /// The multiplier of row `i` (as pushed, before normalisation) at the
    /// last solution: `H x + f + Σ λᵢ aᵢ = 0`; 0 when the row is inactive.
    pub fn multiplier(&self, i: usize) -> f64 {
        self.active
            .iter()
            .position(|&a| a == i)
            .map_or(0.0, |k| self.mult[k] * self.rows[i].scale)
    }

    /// The rows active at the last solution (in no particular order).
    pub fn active(&self) -> &[usize] {
        &self.active
    }

    /// Row `i`'s normalised coefficients over all variables, and its `b`.
    #[cfg(test)]
    pub fn row(&self, i: usize) -> (Vec<f64>, f64) {
        let row = self.rows[i];
        let mut a = vec![0.0; self.n];
        a[row.lo..row.lo + row.len].copy_from_slice(&self.coef[row.off..row.off + row.len]);
        (a, row.rhs)
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

/// `M = L Lᵀ` in place (row-major `k × k`, lower triangle read and
/// written); false when `M` is not numerically positive definite.
fn cholesky(m: &mut [f64], k: usize) -> bool {
    for i in 0..k {
        let (above, rest) = m.split_at_mut(i * k);
        let row_i = &mut rest[..k];
        for p in 0..i {
            let row_p = &above[p * k..p * k + p + 1];
            row_i[p] = (row_i[p] - dot(&row_i[..p], &row_p[..p])) / row_p[p];
        }
        let s = row_i[i] - dot(&row_i[..i], &row_i[..i]);
        if !(s > 0.0 && s.is_finite()) {
            return false;
        }
        row_i[i] = s.sqrt();
    }
    true
}

/// Applies the rotation `(c, s)` to columns `p` and `q` of the column-major
/// n×n matrix `m`: `m_p ← c m_p + s m_q`, `m_q ← −s m_p + c m_q`.
fn rotate_columns(m: &mut [f64], n: usize, p: usize, q: usize, c: f64, s: f64) {
    debug_assert!(p < q);
    let (left, right) = m.split_at_mut(q * n);
    let (mp, mq) = (&mut left[p * n..(p + 1) * n], &mut right[..n]);
    for (a, b) in mp.iter_mut().zip(mq.iter_mut()) {
        let (t1, t2) = (*a, *b);
        *a = c * t1 + s * t2;
        *b = -s * t1 + c * t2;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// KKT conditions of the last solve: stationarity `H x + f + Σ λ a = 0`,
    /// primal feasibility, λ ≥ 0 on inequalities, complementarity.
    fn check_kkt(qp: &DenseQp, h: &[f64], f: &[f64]) {
        let n = qp.n;
        let x = qp.x();
        let mut g: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|k| h[i * n + k] * x[k]).sum::<f64>() + f[i])
            .collect();
        let scale = g.iter().map(|v| v.abs()).fold(1.0, f64::max);
        for i in 0..qp.rows_len() {
            let (a, b) = qp.row(i);
            let ax: f64 = a.iter().zip(x).map(|(a, x)| a * x).sum();
            // The normalised row's multiplier.
            let lam = qp.multiplier(i) / qp.rows[i].scale;
            if qp.rows[i].eq {
                assert!((ax - b).abs() < 1e-9, "equality {i}: {ax} vs {b}");
            } else {
                assert!(ax - b < 1e-9, "row {i} violated by {}", ax - b);
                assert!(lam >= -1e-9 * scale, "row {i} multiplier {lam}");
                assert!(lam.abs() < 1e-12 || (ax - b).abs() < 1e-9, "row {i} complementarity");
            }
            for (gk, ak) in g.iter_mut().zip(&a) {
                *gk += lam * ak;
            }
        }
        let worst = g.iter().map(|v| v.abs()).fold(0.0, f64::max);
        assert!(worst < 1e-8 * scale, "stationarity residual {worst} (scale {scale})");
    }

    #[test]
    fn unconstrained_minimum_and_a_single_active_constraint() {
        // min ½(x² + y²) + x s.t. x + 2y ≥ 1, i.e. −x − 2y ≤ −1: (−0.6, 0.8).
        let mut qp = DenseQp::default();
        qp.reset(2);
        qp.push_le(0, &[-1.0, -2.0], -1.0);
        let h0 = [1.0, 0.0, 0.0, 1.0];
        let mut h = h0;
        qp.solve(&mut h, &[1.0, 0.0], 10).unwrap();
        assert!(
            (qp.x()[0] + 0.6).abs() < 1e-12 && (qp.x()[1] - 0.8).abs() < 1e-12,
            "{:?}",
            qp.x()
        );
        check_kkt(&qp, &h0, &[1.0, 0.0]);
        // Without constraints: −H⁻¹ f.
        qp.reset(2);
        let mut h = h0;
        qp.solve(&mut h, &[1.0, -3.0], 10).unwrap();
        assert_eq!(qp.x(), &[-1.0, 3.0]);
    }

    /// A random problem in the shape of the MPC's: `H = M Mᵀ + n I/10`
    /// and `f` large, so that the unconstrained optimum is far outside the
    /// box and many bounds are active; pairwise cones on consecutive
    /// variables; and, every third case, one equality. Returns `H`, `f`.
    fn random_problem(qp: &mut DenseQp, rng: &mut ChaCha8Rng, case: usize) -> (Vec<f64>, Vec<f64>) {
        let n = 2 + case % 19;
        let m: Vec<f64> = (0..n * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut h0 = vec![0.0; n * n];
        for i in 0..n {
            for k in 0..n {
                h0[i * n + k] = (0..n).map(|p| m[i * n + p] * m[k * n + p]).sum::<f64>();
            }
            h0[i * n + i] += 0.1 * n as f64;
        }
        let f: Vec<f64> = (0..n).map(|_| rng.random_range(-20.0..20.0)).collect();
        qp.reset(n);
        for k in 0..n {
            qp.push_le(k, &[1.0], 1.0);
            qp.push_le(k, &[-1.0], 1.0);
        }
        for k in (0..n - 1).step_by(2) {
            qp.push_le(k, &[-1.0, 0.3], 0.0);
        }
        if case.is_multiple_of(3) {
            qp.push_eq(0, &[1.0, 1.0], 0.25);
        }
        (h0, f)
    }

    #[test]
    fn random_box_and_coupled_problems_meet_the_kkt_conditions() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut qp = DenseQp::default();
        for case in 0..200 {
            let (h0, f) = random_problem(&mut qp, &mut rng, case);
            let mut h = h0.clone();
            qp.solve(&mut h, &f, 500).unwrap();
            check_kkt(&qp, &h0, &f);
        }
    }

    #[test]
    fn a_guessed_active_set_is_accepted_only_at_the_optimum() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut qp = DenseQp::default();
        let (mut accepted, mut rejected, mut from_empty) = (0, 0, 0);
        for case in 0..300 {
            let (h0, f) = random_problem(&mut qp, &mut rng, case);
            let mut h = h0.clone();
            qp.solve(&mut h, &f, 500).unwrap();
            let x0 = qp.x().to_vec();
            let lam0: Vec<f64> = (0..qp.rows_len()).map(|i| qp.multiplier(i)).collect();
            let act = qp.active().to_vec();
            let inequalities = act.iter().filter(|&&i| !qp.rows[i].eq).count();

            // The optimum's own active set: the same point and multipliers.
            assert!(
                qp.try_active_set(&h0, &f, &act),
                "case {case}: its own active set refused"
            );
            check_kkt(&qp, &h0, &f);
            for (a, b) in qp.x().iter().zip(&x0) {
                assert!((a - b).abs() < 1e-9, "case {case}: {:?} vs {x0:?}", qp.x());
            }
            for (i, l0) in lam0.iter().enumerate() {
                assert!(
                    (qp.multiplier(i) - l0).abs() < 1e-7 * l0.abs().max(1.0),
                    "case {case} row {i}"
                );
            }
            // From no rows held: where the rounds reach an answer it is the
            // optimum.
            if qp.try_active_set(&h0, &f, &[]) {
                from_empty += 1;
                for (a, b) in qp.x().iter().zip(&x0) {
                    assert!(
                        (a - b).abs() < 1e-9,
                        "case {case}: from no rows, {:?} vs {x0:?}",
                        qp.x()
                    );
                }
                check_kkt(&qp, &h0, &f);
            } else {
                assert!(inequalities > 0, "case {case}: an unconstrained optimum refused");
            }
            // A perturbed problem: the old set is accepted only where it is
            // still optimal, and then gives the cold solve's point.
            let f2: Vec<f64> = f.iter().map(|v| v + rng.random_range(-2.0..2.0)).collect();
            let ok = qp.try_active_set(&h0, &f2, &act);
            let xa = qp.x().to_vec();
            let mut h = h0.clone();
            qp.solve(&mut h, &f2, 500).unwrap();
            let same_set = {
                let mut a = act.clone();
                let mut b = qp.active().to_vec();
                a.sort_unstable();
                b.sort_unstable();
                a == b
            };
            if ok {
                accepted += 1;
                for (a, b) in xa.iter().zip(qp.x()) {
                    assert!((a - b).abs() < 1e-9, "case {case}: accepted a wrong point");
                }
            } else {
                rejected += 1;
                assert!(!same_set, "case {case}: refused the optimal set");
            }
        }
        // Both outcomes happen: a close guess is mended in a few rounds, a
        // far one (no rows, when tens bind) runs out of them.
        assert!(
            accepted > 200 && from_empty < 250,
            "perturbed: accepted {accepted}, refused {rejected}; from no rows: {from_empty} of 300"
        );
    }

    #[test]
    fn infeasible_and_indefinite_problems_say_why() {
        let mut qp = DenseQp::default();
        qp.reset(1);
        qp.push_le(0, &[1.0], -1.0);
        qp.push_le(0, &[-1.0], -1.0);
        let mut h = [1.0];
        assert_eq!(qp.solve(&mut h, &[0.0], 10), Err(QpFailure::Infeasible));
        qp.reset(2);
        let mut h = [1.0, 2.0, 2.0, 1.0];
        assert_eq!(qp.solve(&mut h, &[0.0, 0.0], 10), Err(QpFailure::NotPositiveDefinite));
        assert_eq!(QpFailure::Infeasible.to_string(), "the constraints are infeasible");
    }
}
