//! One MPC step (eq. 10, N = 10): the fast path (condensed active-set QP,
//! with its SQP when the MCR binds) against clarabel, on the same problems.
//!
//! The problems are closed loops: for the T and L objects, every push point
//! and the paper's three canonical starts (position (0.1, 0.1, 0), angle
//! (0, 0, −π/2), combined (−0.1, 0.1, −3π/4), to the origin), the controller
//! pushes for 40 steps on eq. 2's exact (nonlinear) model within the round's
//! MCR. The recorded states are then replayed through a fresh controller of
//! each solver, so that each warm-starts from its own previous plan as in
//! use, and every solve is timed with the controller's own `solve_time`.
//!
//! It prints, for each solver, the median, p99 and maximum of those times,
//! the ratio of the medians, how many solves the fast path handed to
//! clarabel, and the largest difference of the first inputs; criterion then
//! times a pass over all problems with each solver.
//!
//! Run: `cargo bench --workspace --bench mpc`.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point2, Vector2};
use std::hint::black_box;
use std::time::Duration;
use switchpush_core::mpc::{MpcConfig, MpcController, MpcSolver};
use switchpush_core::{Mcr, McrParams, Object};

/// One closed loop: the contact, the MCR and the states to solve from.
struct Case {
    c: Vector2<f64>,
    n: Vector2<f64>,
    object: Object,
    mcr: Mcr,
    states: Vec<[f64; 3]>,
}

const TARGET: [f64; 3] = [0.0, 0.0, 0.0];

fn controller(case: &Case, solver: MpcSolver) -> MpcController {
    controller_with(
        case,
        MpcConfig {
            solver,
            ..MpcConfig::default()
        },
    )
}

fn controller_with(case: &Case, config: MpcConfig) -> MpcController {
    MpcController::new(config, case.c, case.n, case.object.limit_surface()).expect("MPC setup")
}

fn cases() -> Vec<Case> {
    let starts = [
        [0.1, 0.1, 0.0],
        [0.0, 0.0, -std::f64::consts::FRAC_PI_2],
        [-0.1, 0.1, -3.0 * std::f64::consts::FRAC_PI_4],
    ];
    let mut out = Vec::new();
    for name in ["T", "L"] {
        let object = Object::builtin(name).expect("builtin object");
        for pp in object.push_points() {
            for start in starts {
                let c = pp.position - object.com();
                let mcr = Mcr::for_round(
                    Point2::new(start[0], start[1]),
                    Point2::new(TARGET[0], TARGET[1]),
                    &McrParams::default(),
                );
                let mut case = Case {
                    c,
                    n: pp.normal,
                    object: object.clone(),
                    mcr,
                    states: Vec::new(),
                };
                let mut mpc = controller(&case, MpcSolver::Clarabel);
                let b = mpc.b_matrix();
                let mut x = start;
                for _ in 0..40 {
                    case.states.push(x);
                    let Ok(sol) = mpc.solve(x, TARGET, &case.mcr) else {
                        break;
                    };
                    // Eq. 2 exactly: the body-frame motion rotated by θ.
                    let d = b * sol.u[0];
                    let (sn, cs) = x[2].sin_cos();
                    x = [x[0] + cs * d.x - sn * d.y, x[1] + sn * d.x + cs * d.y, x[2] + d.z];
                }
                out.push(case);
            }
        }
    }
    out
}

/// Replays every case through a fresh controller of `solver`; returns the
/// solve times, the first inputs and the solves clarabel answered.
fn replay(cases: &[Case], solver: MpcSolver) -> (Vec<Duration>, Vec<Vector2<f64>>, usize) {
    let (mut times, mut firsts, mut clarabel) = (Vec::new(), Vec::new(), 0);
    for case in cases {
        let mut mpc = controller(case, solver);
        for &x in &case.states {
            let sol = mpc.solve(x, TARGET, &case.mcr).expect("solve");
            times.push(sol.solve_time);
            firsts.push(sol.u[0]);
            clarabel += (sol.solver == MpcSolver::Clarabel) as usize;
        }
    }
    (times, firsts, clarabel)
}

/// Both solvers on the same linearisations (`cross_check`, clarabel at
/// 10⁻¹¹): the largest first-input difference (m), the largest relative cost
/// difference, how many problems the fast path handed over, and how many
/// clarabel could not solve to 10⁻¹¹ (its `InsufficientProgress` near its
/// precision's limit: no reference for that problem).
fn agreement(cases: &[Case]) -> (f64, f64, usize, usize) {
    let (mut du, mut dj, mut handed, mut no_reference) = (0.0f64, 0.0f64, 0, 0);
    for case in cases {
        let config = MpcConfig {
            tol: 1e-11,
            ..MpcConfig::default()
        };
        let mut mpc = controller_with(case, config);
        for &x in &case.states {
            let Ok(check) = mpc.cross_check(x, TARGET, &case.mcr) else {
                no_reference += 1;
                continue;
            };
            match (&check.fast, check.fast_cost) {
                (Ok(fast), Some(jf)) => {
                    du = du.max((fast.u[0] - check.clarabel.u[0]).norm());
                    // Positive: the fast path's plan costs more than clarabel's.
                    let rel = (jf - check.clarabel_cost) / check.clarabel_cost.abs().max(1.0);
                    dj = dj.max(rel);
                }
                _ => handed += 1,
            }
        }
    }
    (du, dj, handed, no_reference)
}

fn quantile(sorted: &[Duration], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize].as_secs_f64() * 1e6
}

fn bench_mpc(c: &mut Criterion) {
    let cases = cases();
    // Warm-up, then the figures.
    let _ = replay(&cases, MpcSolver::ActiveSet);
    let _ = replay(&cases, MpcSolver::Clarabel);
    let (mut fast, fast_u, handed) = replay(&cases, MpcSolver::ActiveSet);
    let (mut refr, ref_u, _) = replay(&cases, MpcSolver::Clarabel);
    fast.sort();
    refr.sort();
    let replay_du = fast_u
        .iter()
        .zip(&ref_u)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    let (du, dj, cross_handed, no_reference) = agreement(&cases);
    let report = |label: &str, t: &[Duration]| {
        eprintln!(
            "mpc step [{label}] over {} solves: median {:.1} µs, p99 {:.1} µs, max {:.1} µs",
            t.len(),
            quantile(t, 0.5),
            quantile(t, 0.99),
            quantile(t, 1.0)
        );
    };
    report("fast path", &fast);
    report("clarabel", &refr);
    eprintln!(
        "mpc step: clarabel/fast median ratio {:.1}; the fast path handed {handed} of {} solves to clarabel; the two closed loops' first inputs differ by at most {replay_du:.2e} m",
        quantile(&refr, 0.5) / quantile(&fast, 0.5),
        fast.len()
    );
    eprintln!(
        "mpc step, same linearisations (clarabel at 1e-11): first inputs differ by at most {du:.2e} m, costs by at most {dj:.2e} relative; {cross_handed} handed to clarabel; {no_reference} without a reference (clarabel short of 1e-11)"
    );

    for (name, solver) in [
        ("mpc_step_pass_fast", MpcSolver::ActiveSet),
        ("mpc_step_pass_clarabel", MpcSolver::Clarabel),
    ] {
        c.bench_function(name, |b| {
            b.iter(|| black_box(replay(black_box(&cases), solver).0.len()));
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).measurement_time(Duration::from_secs(10));
    targets = bench_mpc
}
criterion_main!(benches);
