//! Training the push-point policy (issue 14): one epoch, and one whole run
//! to the targets, of SP-MPC with the default configuration (Adam, 64-64).
//! It first times one run per object, then criterion times T's.
//!
//! The whole run is `train_loop` with the stopping rule (training success
//! ≥ 0.75, then the held-out greedy evaluations) and no final evaluation,
//! from seed 1, as `switchpush train --object T --eval-episodes 0` runs it.
//! It prints how many epochs the run took and whether it met the targets.
//!
//! Run: `cargo bench --workspace --bench training`.

use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Duration;
use switchpush_core::Object;
use switchpush_core::executor::ExecConfig;
use switchpush_core::learn::{
    EpochMetrics, LearnError, LoopEnd, LoopHooks, LoopPlan, TrainConfig, Trainer, train_loop,
};

struct Quiet;

impl LoopHooks for Quiet {
    type Error = LearnError;
    fn epoch_done(&mut self, _: &Trainer, _: &EpochMetrics) -> Result<(), LearnError> {
        Ok(())
    }
}

fn trainer(object: &str) -> Trainer {
    Trainer::new(
        Object::builtin(object).expect("built-in"),
        ExecConfig::default(),
        TrainConfig::default(),
        1,
    )
    .expect("trainer")
}

fn run_to_targets(object: &str) -> (usize, bool) {
    let mut t = trainer(object);
    let plan = LoopPlan {
        epochs: None,
        max_epochs: None,
        eval_episodes: 0,
        eval_seed: 0,
    };
    match train_loop(&mut t, &plan, &mut Quiet).expect("training") {
        LoopEnd::Finished(out) => (t.epoch(), out.targets_met),
        LoopEnd::Cancelled => unreachable!("nothing cancels it"),
    }
}

fn bench_training(c: &mut Criterion) {
    for object in ["T", "L", "triangle", "trapezoid"] {
        let t0 = std::time::Instant::now();
        let (epochs, met) = run_to_targets(object);
        eprintln!(
            "training {object} to the targets: {epochs} epochs, targets met: {met}, {:.2} s",
            t0.elapsed().as_secs_f64()
        );
    }
    let mut group = c.benchmark_group("training");
    group.sample_size(10).measurement_time(Duration::from_secs(20));
    group.bench_function("epoch_T", |b| {
        b.iter_batched(
            || trainer("T"),
            |mut t| black_box(t.train_epoch(false).expect("epoch").episodes),
            criterion::BatchSize::LargeInput,
        )
    });
    group.bench_function("run_to_targets_T", |b| b.iter(|| black_box(run_to_targets("T"))));
    group.finish();
}

criterion_group!(benches, bench_training);
criterion_main!(benches);
