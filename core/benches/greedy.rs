//! One greedy decision (issue 14): the greedy selector simulates a round
//! from every feasible push point with the executor's model and takes the
//! one that ends closest to the goal. The look-aheads run in parallel on
//! rayon's pool; the same decisions on a one-thread pool, in the same run,
//! give the parallel speed-up.
//!
//! The decisions are the first ones of the paper's three canonical cases
//! (position (0.1, 0.1, 0), angle (0, 0, −π/2), combined (−0.1, 0.1, −3π/4),
//! to the origin) for T and L. It prints the median and p90 of each over
//! 30 rounds of the six decisions, then criterion times each kind.
//!
//! Run: `cargo bench --workspace --bench greedy`.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::{Duration, Instant};
use switchpush_core::executor::{DecisionState, ExecConfig, Executor, GreedySelector, Selector};
use switchpush_core::{Object, Pose};

fn decisions() -> Vec<(Executor, Pose)> {
    let starts = [
        Pose::new(0.1, 0.1, 0.0),
        Pose::new(0.0, 0.0, -std::f64::consts::FRAC_PI_2),
        Pose::new(-0.1, 0.1, -3.0 * std::f64::consts::FRAC_PI_4),
    ];
    let mut out = Vec::new();
    for name in ["T", "L"] {
        for start in starts {
            let exec = Executor::new(Object::builtin(name).expect("built-in"), ExecConfig::default()).expect("config");
            out.push((exec, start));
        }
    }
    out
}

fn decide(exec: &Executor, start: Pose) -> u32 {
    let state = DecisionState::one_off(exec.object(), start, Pose::default());
    GreedySelector.select(&state, exec).expect("a greedy decision")
}

fn times(cases: &[(Executor, Pose)], pool: &rayon::ThreadPool) -> (Vec<Duration>, Vec<u32>) {
    let (mut t, mut chosen) = (Vec::new(), Vec::new());
    for _ in 0..30 {
        for (exec, start) in cases {
            let t0 = Instant::now();
            chosen.push(pool.install(|| decide(exec, *start)));
            t.push(t0.elapsed());
        }
    }
    t.sort();
    (t, chosen)
}

fn bench_greedy(c: &mut Criterion) {
    let cases = decisions();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let parallel = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    let serial = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
    let _ = times(&cases, &parallel);
    let (tp, cp) = times(&cases, &parallel);
    let (ts, cs) = times(&cases, &serial);
    assert_eq!(cp, cs, "the greedy choice depends on the thread count");
    let ms = |t: &[Duration], q: f64| t[((t.len() - 1) as f64 * q).round() as usize].as_secs_f64() * 1e3;
    eprintln!(
        "greedy decision over {} decisions: {threads} threads median {:.2} ms, p90 {:.2} ms; 1 thread median {:.2} ms, p90 {:.2} ms; speed-up {:.2}; same choices",
        tp.len(),
        ms(&tp, 0.5),
        ms(&tp, 0.9),
        ms(&ts, 0.5),
        ms(&ts, 0.9),
        ms(&ts, 0.5) / ms(&tp, 0.5)
    );
    let mut group = c.benchmark_group("greedy_decision");
    group.sample_size(20);
    for (label, pool) in [("parallel", &parallel), ("one_thread", &serial)] {
        group.bench_function(format!("T_combined_{label}"), |b| {
            let (exec, start) = &cases[2];
            b.iter(|| pool.install(|| black_box(decide(exec, black_box(*start)))));
        });
    }
    group.finish();
}

criterion_group!(benches, bench_greedy);
criterion_main!(benches);
