//! Solving a [`DenseQp`] from a guess of its active set: a few rounds of
//! the primal–dual active-set strategy, each one KKT solve with the
//! guessed rows held as equalities (the bounds by fixing their variable,
//! the other rows through a Schur complement), accepted only at a point
//! that meets the KKT conditions. The MPC guesses from the last step's
//! active set, shifted a step as its plan is, or from the SQP's previous
//! iterate; when the guess does not converge the dual method of
//! [`DenseQp::solve`] starts from scratch.

use super::{DenseQp, FEAS_TOL, cholesky, dot};

/// The workspace of a guessed active set's KKT solve.
#[derive(Debug, Default)]
pub(super) struct GuessWork {
    /// Per variable: the bound row fixing it, or `usize::MAX` when free.
    fixed_by: Vec<usize>,
    /// The free variables, in order, and each variable's place among them
    /// (`usize::MAX` when fixed).
    free: Vec<usize>,
    free_pos: Vec<usize>,
    /// The rows held, and the general (not single-variable) ones of them.
    set: Vec<usize>,
    general: Vec<usize>,
    /// `H_FF`'s Cholesky factor, row-major `nf × nf` (lower triangle).
    l: Vec<f64>,
    /// `V = L⁻¹ Aᵀ`: `L⁻¹ a_g` for each general row `a_g` (over the free
    /// variables), `nf` each, and where each row's first nonzero is.
    w: Vec<f64>,
    first: Vec<usize>,
    /// The Schur complement `A H_FF⁻¹ Aᵀ` (row-major) and its factor, and
    /// which general rows it kept (the others were dependent).
    s: Vec<f64>,
    keep: Vec<bool>,
    /// The Schur system's right-hand side, then the general rows'
    /// multipliers.
    lam: Vec<f64>,
    /// `z = L⁻¹ r` of the free variables' right-hand side `r`, then `x_F`.
    y: Vec<f64>,
    /// The full gradient `H x + f`, and the scale of the multipliers'
    /// tolerance.
    grad: Vec<f64>,
    scale: f64,
}

/// A guessed active set is accepted when every inequality's multiplier is
/// at least `−MULT_TOL` times the scale of the gradient: a multiplier that
/// negative moves the optimum by about as little, far below the 10⁻⁶ the
/// solver is held to.
const MULT_TOL: f64 = 1e-10;

/// Rounds of [`DenseQp::try_active_set`] before it gives up.
const GUESS_ROUNDS: usize = 2;

impl DenseQp {
    /// Solves the QP from `guess`, a guess of its active set (row indices;
    /// every equality is added to it), by a few rounds of the primal–dual
    /// active-set strategy: hold the set's rows as equalities and solve the
    /// KKT system — the single-variable rows by fixing their variable, the
    /// others through the Schur complement of `H` on the free variables —
    /// then drop the inequalities whose multiplier is negative and add the
    /// rows the point violates, until nothing changes. The point it stops at
    /// meets every row (to the tolerance of [`DenseQp::solve`]) with no
    /// negative multiplier (to [`MULT_TOL`]): the KKT conditions, which a
    /// strictly convex QP's optimum alone meets, so the answer is the one
    /// `solve` would give, from one to [`GUESS_ROUNDS`] linear solves
    /// instead of one rotation sequence per active row.
    ///
    /// Returns false when the rounds run out or a set's rows are dependent
    /// (the strategy need not converge in general); the solver's state is
    /// then undefined until the next `solve`. `h` is only read.
    pub fn try_active_set(&mut self, h: &[f64], f: &[f64], guess: &[usize]) -> bool {
        let mut gw = std::mem::take(&mut self.guess);
        let ok = self.try_with(&mut gw, h, f, guess);
        self.guess = gw;
        ok
    }

    fn try_with(&mut self, gw: &mut GuessWork, h: &[f64], f: &[f64], guess: &[usize]) -> bool {
        let m = self.rows.len();
        gw.set.clear();
        gw.set
            .extend(guess.iter().copied().chain((0..m).filter(|&i| self.rows[i].eq)));
        for _ in 0..GUESS_ROUNDS {
            if !self.kkt_on(gw, h, f) {
                return false;
            }
            let tol = MULT_TOL * gw.scale;
            gw.set.clear();
            let mut changed = false;
            for (k, &i) in self.active.iter().enumerate() {
                if self.rows[i].eq || self.mult[k] >= -tol {
                    gw.set.push(i);
                } else {
                    changed = true;
                }
            }
            for i in 0..m {
                if !self.is_active[i] && self.violation(i, &self.x) > FEAS_TOL {
                    gw.set.push(i);
                    changed = true;
                }
            }
            if !changed {
                for (v, &i) in self.mult.iter_mut().zip(&self.active) {
                    if !self.rows[i].eq {
                        *v = v.max(0.0);
                    }
                }
                return true;
            }
        }
        false
    }

    /// The KKT point of the QP with the rows of `gw.set` held as
    /// equalities: fills `x`, `active`, `mult` (of any sign) and
    /// `gw.scale`; false when the set's rows are dependent or hold one
    /// variable at both bounds, or a value is not finite.
    fn kkt_on(&mut self, gw: &mut GuessWork, h: &[f64], f: &[f64]) -> bool {
        let n = self.n;
        let m = self.rows.len();
        debug_assert!(h.len() == n * n && f.len() == n);
        gw.fixed_by.clear();
        gw.fixed_by.resize(n, usize::MAX);
        gw.general.clear();
        self.is_active.clear();
        self.is_active.resize(m, false);
        self.x.clear();
        self.x.resize(n, 0.0);
        for &i in &gw.set {
            if i >= m {
                return false;
            }
            if self.is_active[i] {
                continue;
            }
            self.is_active[i] = true;
            let row = self.rows[i];
            if row.len == 1 && !row.eq {
                let j = row.lo;
                if gw.fixed_by[j] != usize::MAX {
                    return false;
                }
                gw.fixed_by[j] = i;
                self.x[j] = row.rhs / self.coef[row.off];
            } else {
                gw.general.push(i);
            }
        }
        gw.free.clear();
        gw.free.extend((0..n).filter(|&j| gw.fixed_by[j] == usize::MAX));
        let nf = gw.free.len();
        // Equalities first, so that a dependent row dropped below is never
        // one of them.
        let rows = &self.rows;
        gw.general.sort_by_key(|&i| !rows[i].eq);
        let ng = gw.general.len();
        // H_FF = L Lᵀ, and z = L⁻¹ (−f_F − H_FB x_B): the free variables'
        // unconstrained optimum is L⁻ᵀ z.
        gw.l.clear();
        gw.l.resize(nf * nf, 0.0);
        gw.y.clear();
        for (a, &ja) in gw.free.iter().enumerate() {
            for (b, &jb) in gw.free[..=a].iter().enumerate() {
                gw.l[a * nf + b] = h[ja * n + jb];
            }
            let hx_b: f64 = (0..n)
                .filter(|&j| gw.fixed_by[j] != usize::MAX)
                .map(|j| h[ja * n + j] * self.x[j])
                .sum();
            gw.y.push(-f[ja] - hx_b);
        }
        if !cholesky(&mut gw.l, nf) {
            return false;
        }
        forward_from(&gw.l, nf, &mut gw.y, 0);
        // V = L⁻¹ Aᵀ over the free variables (a row's leading zeros stay
        // zero: its solve starts at its first free variable), so that the
        // Schur complement is S = A H_FF⁻¹ Aᵀ = Vᵀ V and its right-hand
        // side A H_FF⁻¹ r − b = Vᵀ z − b, with b less the fixed variables'
        // share.
        gw.free_pos.clear();
        gw.free_pos.resize(n, usize::MAX);
        for (a, &j) in gw.free.iter().enumerate() {
            gw.free_pos[j] = a;
        }
        gw.w.clear();
        gw.w.resize(ng * nf, 0.0);
        gw.first.clear();
        gw.lam.clear();
        for (g, &i) in gw.general.iter().enumerate() {
            let row = self.rows[i];
            let vg = &mut gw.w[g * nf..(g + 1) * nf];
            let mut b = row.rhs;
            let mut first = nf;
            for (k, &c) in self.coef[row.off..row.off + row.len].iter().enumerate() {
                let j = row.lo + k;
                match gw.free_pos[j] {
                    usize::MAX => b -= c * self.x[j],
                    pos => {
                        vg[pos] = c;
                        first = first.min(pos);
                    }
                }
            }
            forward_from(&gw.l, nf, vg, first);
            gw.first.push(first);
            gw.lam.push(dot(&vg[first..], &gw.y[first..]) - b);
        }
        gw.keep.clear();
        gw.keep.resize(ng, true);
        if ng > 0 {
            gw.s.clear();
            gw.s.resize(ng * ng, 0.0);
            for g in 0..ng {
                for k in 0..=g {
                    let from = gw.first[g].max(gw.first[k]);
                    gw.s[g * ng + k] = dot(&gw.w[g * nf + from..(g + 1) * nf], &gw.w[k * nf + from..(k + 1) * nf]);
                }
            }
            // A row dependent on those before it is let go (it is then
            // checked like any inactive row); an equality must not be.
            cholesky_dropping(&mut gw.s, ng, &mut gw.keep);
            for (g, &i) in gw.general.iter().enumerate() {
                if !gw.keep[g] {
                    if self.rows[i].eq {
                        return false;
                    }
                    self.is_active[i] = false;
                }
            }
            chol_solve_kept(&gw.s, ng, &gw.keep, &mut gw.lam);
        }
        // x_F = L⁻ᵀ (z − V λ).
        for g in 0..ng {
            if gw.keep[g] {
                let lg = gw.lam[g];
                let vg = &gw.w[g * nf..(g + 1) * nf];
                for (y, v) in gw.y[gw.first[g]..].iter_mut().zip(&vg[gw.first[g]..]) {
                    *y -= v * lg;
                }
            }
        }
        backward(&gw.l, nf, &mut gw.y);
        for (a, &j) in gw.free.iter().enumerate() {
            self.x[j] = gw.y[a];
        }
        // The multipliers: the general rows' from the Schur solve, each
        // bound's from stationarity on its variable,
        // (H x + f)_j + Σ λ_g a_gj + μ_j a_j = 0.
        gw.grad.clear();
        gw.grad
            .extend((0..n).map(|j| dot(&h[j * n..(j + 1) * n], &self.x) + f[j]));
        gw.scale = gw.grad.iter().chain(f).fold(1.0_f64, |s, v| s.max(v.abs()));
        self.active.clear();
        self.mult.clear();
        for (g, &i) in gw.general.iter().enumerate() {
            if !gw.keep[g] {
                continue;
            }
            let row = self.rows[i];
            for (k, &c) in self.coef[row.off..row.off + row.len].iter().enumerate() {
                gw.grad[row.lo + k] += gw.lam[g] * c;
            }
            self.active.push(i);
            self.mult.push(gw.lam[g]);
        }
        for j in 0..n {
            let i = gw.fixed_by[j];
            if i != usize::MAX {
                self.active.push(i);
                self.mult.push(-gw.grad[j] / self.coef[self.rows[i].off]);
            }
        }
        self.x.iter().chain(&self.mult).all(|v| v.is_finite())
    }
}

/// Relative pivot under which [`cholesky_dropping`] counts a row as
/// dependent on the rows before it.
const DEPENDENT_PIVOT: f64 = 1e-10;

/// [`cholesky`] of a positive semidefinite `M`, letting go of each row
/// whose pivot falls under [`DEPENDENT_PIVOT`] of its diagonal (a row
/// dependent on the kept ones before it): its `keep` becomes false and
/// its row of `L` zero, so the kept rows' factor is that of their own
/// (positive definite) block.
fn cholesky_dropping(m: &mut [f64], k: usize, keep: &mut [bool]) {
    for i in 0..k {
        let (above, rest) = m.split_at_mut(i * k);
        let row_i = &mut rest[..k];
        let diag = row_i[i];
        for p in 0..i {
            row_i[p] = if keep[p] {
                let row_p = &above[p * k..p * k + p + 1];
                (row_i[p] - dot(&row_i[..p], &row_p[..p])) / row_p[p]
            } else {
                0.0
            };
        }
        let s = diag - dot(&row_i[..i], &row_i[..i]);
        if s > DEPENDENT_PIVOT * diag.abs() && s.is_finite() {
            row_i[i] = s.sqrt();
        } else {
            keep[i] = false;
            row_i[..=i].fill(0.0);
        }
    }
}

/// Solves `L Lᵀ x = b` in place over the kept rows of [`cholesky_dropping`]'s factor;
/// the others' entries of `b` become 0.
fn chol_solve_kept(l: &[f64], k: usize, keep: &[bool], b: &mut [f64]) {
    for i in 0..k {
        b[i] = if keep[i] {
            (b[i] - dot(&l[i * k..i * k + i], &b[..i])) / l[i * k + i]
        } else {
            0.0
        };
    }
    for i in (0..k).rev() {
        if keep[i] {
            let s: f64 = (i + 1..k).map(|p| l[p * k + i] * b[p]).sum();
            b[i] = (b[i] - s) / l[i * k + i];
        }
    }
}

/// `b ← L⁻¹ b` in place, with `L` from [`cholesky`], for a `b` whose
/// entries before `start` are zero (and stay so).
fn forward_from(l: &[f64], k: usize, b: &mut [f64], start: usize) {
    for i in start..k {
        b[i] = (b[i] - dot(&l[i * k + start..i * k + i], &b[start..i])) / l[i * k + i];
    }
}

/// `b ← L⁻ᵀ b` in place, with `L` from [`cholesky`].
fn backward(l: &[f64], k: usize, b: &mut [f64]) {
    for i in (0..k).rev() {
        let s: f64 = (i + 1..k).map(|p| l[p * k + i] * b[p]).sum();
        b[i] = (b[i] - s) / l[i * k + i];
    }
}
