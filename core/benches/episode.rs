//! Benchmark of whole canonical episodes (the paper's Sec. 4.4 cases) with
//! the greedy selector, which simulates one MPC round from every push point
//! before each decision, and with the random selector for scale.
//!
//! Run: `cargo bench -p switchpush-core --bench episode`.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use switchpush_core::executor::{ExecConfig, Executor, GreedySelector, RandomSelector};
use switchpush_core::{Object, Pose};

fn bench_episodes(c: &mut Criterion) {
    let mut group = c.benchmark_group("episode");
    group.sample_size(20);
    let cases = [
        ("position", Pose::new(0.1, 0.1, 0.0)),
        ("angle", Pose::new(0.0, 0.0, -std::f64::consts::FRAC_PI_2)),
        ("combined", Pose::new(-0.1, 0.1, -3.0 * std::f64::consts::FRAC_PI_4)),
    ];
    for name in ["T", "L", "triangle", "trapezoid"] {
        let exec = Executor::new(Object::builtin(name).expect("built-in"), ExecConfig::default()).expect("config");
        for (case, start) in cases {
            if name != "T" && case != "combined" {
                continue;
            }
            group.bench_function(format!("greedy_{name}_{case}"), |b| {
                b.iter(|| {
                    let e = exec
                        .run_episode(black_box(start), Pose::default(), &mut GreedySelector, 0)
                        .expect("episode");
                    assert!(e.success);
                    black_box(e.decisions)
                })
            });
        }
    }
    let exec = Executor::new(Object::builtin("T").expect("built-in"), ExecConfig::default()).expect("config");
    group.bench_function("random_T_combined", |b| {
        b.iter(|| {
            let start = Pose::new(-0.1, 0.1, -3.0 * std::f64::consts::FRAC_PI_4);
            let e = exec
                .run_episode(black_box(start), Pose::default(), &mut RandomSelector::new(1), 1)
                .expect("episode");
            black_box(e.decisions)
        })
    });
    group.finish();
}

criterion_group!(benches, bench_episodes);
criterion_main!(benches);
