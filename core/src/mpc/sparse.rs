//! The reference solve of eq. 10: the sparse second-order cone program of
//! the module docs, solved with clarabel.
//!
//! The variables are `u_0..u_{N−1}`, `x_1..x_N` and `s_1..s_N` (6N in all);
//! the dynamics are equality rows, the input box, the sticking inequalities
//! and the slacks' signs are non-negative rows, and each MCR constraint is a
//! 3-dimensional second-order cone. The sparsity pattern, the cones and `P`
//! are fixed when the solver is built for a contact; each solve only
//! overwrites the values of `A` (rotations and `S`), `q` (target) and `b`
//! (current state, MCR centre) in the one clarabel solver this owns
//! (clarabel 0.11 has no warm start).
//!
//! Solver settings (tuned with `cargo bench --bench mpc`): verbose off,
//! presolve off, Ruiz equilibration on, qdldl, iterative refinement off (it
//! doubled the per-iteration cost), gap/feasibility tolerance
//! [`MpcConfig::tol`] = 10⁻⁶. A solve takes about 9 interior-point
//! iterations.

use super::{Contact, MpcConfig, MpcError, Nominal};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SecondOrderConeT, SolverStatus,
    SupportedConeT, ZeroConeT,
};
use nalgebra::{Matrix2, Matrix3x2, Vector2};

/// What one clarabel solve returned.
pub(super) struct SparseSolve {
    /// The raw inputs `u_0..u_{N−1}` (not clamped).
    pub u: Vec<Vector2<f64>>,
    pub iterations: u32,
    pub status: String,
}

/// The sparse problem and the clarabel solver that owns its factorisation.
pub(super) struct SparseQp {
    layout: Layout,
    solver: DefaultSolver<f64>,
    /// Permutation from triplet order to CSC value order.
    perm: Vec<usize>,
    trip: Triplets,
    a_nz: Vec<f64>,
    q: Vec<f64>,
    bvec: Vec<f64>,
}

impl SparseQp {
    /// Builds the problem's structure and the solver for one contact.
    pub fn new(config: &MpcConfig, contact: &Contact) -> Result<SparseQp, MpcError> {
        let nh = config.horizon;
        let n_stick = if contact.ray { 1 } else { 2 };
        let layout = Layout {
            n: nh,
            n_zero: if contact.ray { 4 * nh } else { 3 * nh },
            n_stick,
            ray: contact.ray,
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
        let mut trip = Triplets::default();
        let theta_init = vec![0.3; nh];
        let s_init = Matrix2::new(20.0, 3.0, -3.0, 40.0);
        let jac_init = vec![Vector2::new(-3e-3, 5e-3); nh];
        let nom_init = Nominal {
            theta_bar: &theta_init,
            jac: &jac_init,
        };
        assemble_a(&layout, contact, nom_init, &s_init, &mut trip);
        let nnz = trip.vals.len();
        let mut order: Vec<usize> = (0..nnz).collect();
        order.sort_by_key(|&k| (trip.cols[k], trip.rows[k]));
        let mut perm = vec![0; nnz];
        let mut rowval = Vec::with_capacity(nnz);
        let mut a_nz = Vec::with_capacity(nnz);
        let mut a_colptr = vec![0usize; nv + 1];
        for (pos, &k) in order.iter().enumerate() {
            perm[k] = pos;
            rowval.push(trip.rows[k]);
            a_nz.push(trip.vals[k]);
            a_colptr[trip.cols[k] + 1] += 1;
        }
        for col in 0..nv {
            a_colptr[col + 1] += a_colptr[col];
        }
        let m = layout.n_con();
        let a = CscMatrix::new(m, nv, a_colptr, rowval, a_nz.clone());
        a.check_format().map_err(|e| MpcError::Setup(format!("A: {e}")))?;

        let mut q = vec![0.0; nv];
        let mut bvec = vec![0.0; m];
        fill_q(&layout, config, [0.0; 3], &mut q);
        fill_b(
            &layout,
            config,
            [0.1, 0.1, 0.0],
            nom_init,
            &s_init,
            Vector2::new(0.05, 0.05),
            &mut bvec,
        );

        let mut cones: Vec<SupportedConeT<f64>> =
            vec![ZeroConeT(layout.n_zero), NonnegativeConeT(4 * nh + n_stick * nh + nh)];
        cones.extend((0..nh).map(|_| SecondOrderConeT(3)));

        let settings = solver_settings(config)?;
        let solver =
            DefaultSolver::new(&p, &q, &a, &bvec, &cones, settings).map_err(|e| MpcError::Setup(e.to_string()))?;
        if !solver.is_data_update_allowed() {
            return Err(MpcError::Setup("data updates not allowed".into()));
        }
        Ok(SparseQp {
            layout,
            solver,
            perm,
            trip,
            a_nz,
            q,
            bvec,
        })
    }

    /// Solves eq. 10 linearised around `nom` from `com` towards `target`
    /// (already wrapped the short way) within the MCR `‖S (p − centre)‖ ≤ 1`.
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
    ) -> Result<SparseSolve, MpcError> {
        // Values of A, q, b; the structure is unchanged.
        self.trip.clear();
        assemble_a(&self.layout, contact, nom, s_mat, &mut self.trip);
        for (k, &v) in self.trip.vals.iter().enumerate() {
            self.a_nz[self.perm[k]] = v;
        }
        fill_q(&self.layout, config, target, &mut self.q);
        fill_b(&self.layout, config, com, nom, s_mat, centre, &mut self.bvec);
        let upd = |e: clarabel::solver::DataUpdateError| MpcError::Setup(e.to_string());
        self.solver.update_A(&self.a_nz).map_err(upd)?;
        self.solver.update_q(&self.q).map_err(upd)?;
        self.solver.update_b(&self.bvec).map_err(upd)?;

        self.solver.solve();
        let sol = &self.solver.solution;
        let (status, iterations) = (sol.status, sol.iterations);
        if !matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
            return Err(MpcError::Solver {
                status: format!("{status:?}"),
                iterations,
            });
        }
        let u = (0..self.layout.n)
            .map(|j| Vector2::new(sol.x[self.layout.iu(j)], sol.x[self.layout.iu(j) + 1]))
            .collect();
        Ok(SparseSolve {
            u,
            iterations,
            status: format!("{status:?}"),
        })
    }

    /// The solver's own state variable `x_i`, i = 1..=N, of the last solve.
    #[cfg(test)]
    pub fn state(&self, i: usize) -> [f64; 3] {
        let ix = self.layout.ix(i);
        let x = &self.solver.solution.x;
        [x[ix], x[ix + 1], x[ix + 2]]
    }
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
fn assemble_a(l: &Layout, contact: &Contact, nom: Nominal<'_>, s: &Matrix2<f64>, t: &mut Triplets) {
    let n = l.n;
    let (b, stick_rows, ray_row): (&Matrix3x2<f64>, _, _) = (&contact.b, &contact.stick_rows, contact.ray_row);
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
