//! Benchmark of one MPC solve (eq. 10, N = 10) for the T object's push point
//! 3 with the motion cone and an active MCR, from a fixed state. The solver
//! is built once; every iteration only updates data and solves.
//!
//! Besides criterion's figures it prints the median and p99 of the
//! controller's own `Instant`-timed `solve_time` over 2000 solves and the
//! mean interior-point iteration count.
//!
//! Two cases: the CoM at (0.1, 0.1, 0) with the target at the origin, where
//! point 3 (bottom face, normal +y) cannot help and the optimum is u = 0 with
//! the sticking constraints active; and (0.03, −0.12, 0.2), where the push is
//! productive and the first input saturates.
//!
//! Run: `cargo bench -p switchpush-core --bench mpc`.

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Point2;
use std::hint::black_box;
use std::time::Duration;
use switchpush_core::mpc::{MpcConfig, MpcController};
use switchpush_core::{Mcr, McrParams, Object};

/// The benchmark's case: the T object's push point 3, from the CoM at
/// `start` to the origin, with the round's MCR.
fn setup_from(start: [f64; 3]) -> (MpcController, [f64; 3], [f64; 3], Mcr) {
    let object = Object::builtin("T").expect("builtin T object");
    let pp = *object.push_point(3).expect("T has push point 3");
    let c = pp.position - object.com();
    let ls = object.limit_surface();
    let mpc = MpcController::new(MpcConfig::default(), c, pp.normal, ls).expect("MPC setup");
    let com = start;
    let target = [0.0, 0.0, 0.0];
    let mcr = Mcr::for_round(
        Point2::new(com[0], com[1]),
        Point2::new(target[0], target[1]),
        &McrParams::default(),
    );
    (mpc, com, target, mcr)
}

fn report_own_timing(label: &str, start: [f64; 3]) {
    let (mut mpc, com, target, mcr) = setup_from(start);
    // Warm-up.
    for _ in 0..200 {
        mpc.solve(com, target, &mcr).expect("solve");
    }
    let n = 2000;
    let mut times: Vec<Duration> = Vec::with_capacity(n);
    let mut iters = 0u64;
    let mut status = String::new();
    let mut first_u = None;
    for _ in 0..n {
        let sol = mpc.solve(com, target, &mcr).expect("solve");
        times.push(sol.solve_time);
        iters += u64::from(sol.iterations);
        first_u.get_or_insert(sol.u[0]);
        status = sol.status;
    }
    times.sort();
    let median = times[n / 2];
    let p99 = times[(n * 99) / 100];
    let u0 = first_u.unwrap_or_default();
    eprintln!(
        "mpc own timing [{label}] over {n} solves: median {:.1} µs, p99 {:.1} µs, max {:.1} µs, mean iterations {:.2}, status {status}, u0 = ({:.5}, {:.5})",
        median.as_secs_f64() * 1e6,
        p99.as_secs_f64() * 1e6,
        times[n - 1].as_secs_f64() * 1e6,
        iters as f64 / n as f64,
        u0.x,
        u0.y,
    );
}

fn bench_mpc(c: &mut Criterion) {
    report_own_timing("spec: T pp3 from (0.1, 0.1, 0)", [0.1, 0.1, 0.0]);
    // A case where push point 3 is productive (the target is ahead of the
    // push, off to one side), so the plan is non-trivial.
    report_own_timing("T pp3 from (0.03, -0.12, 0.2)", [0.03, -0.12, 0.2]);
    for (name, start) in [
        ("mpc_solve_t_pp3_n10", [0.1, 0.1, 0.0]),
        ("mpc_solve_t_pp3_n10_pushing", [0.03, -0.12, 0.2]),
    ] {
        let (mut mpc, com, target, mcr) = setup_from(start);
        c.bench_function(name, |b| {
            b.iter(|| {
                let sol = mpc
                    .solve(black_box(com), black_box(target), black_box(&mcr))
                    .expect("solve");
                black_box(sol.u[0])
            })
        });
    }
}

criterion_group!(benches, bench_mpc);
criterion_main!(benches);
