//! Learning (issue 4): rewards, Q-targets, determinism, checkpoint resume,
//! model files, the learned selector, and that training learns.

use std::path::PathBuf;
use switchpush_core::Object;
use switchpush_core::Pose;
use switchpush_core::executor::{ExecConfig, Executor, Selector};
use switchpush_core::learn::reward::{self, StepOutcome};
use switchpush_core::learn::{
    EpochMetrics, LearnError, ModelFile, OptimizerKind, QPolicy, TrainConfig, Trainer, q_targets, state_features,
};
use switchpush_core::object::PushPointsSpec;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("switchpush-learn-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn t_object() -> Object {
    Object::builtin("T").unwrap()
}

/// Short episodes and few updates: a debug-build epoch in well under a second.
fn small() -> (ExecConfig, TrainConfig) {
    let exec = ExecConfig {
        max_decisions: 8,
        ..ExecConfig::default()
    };
    let config = TrainConfig {
        episodes_per_epoch: 3,
        batch_size: 16,
        warmup: 16,
        updates_per_step: 2,
        target_update: 10,
        ..TrainConfig::default()
    };
    (exec, config)
}

/// The deterministic part of an epoch's metrics (wall times dropped).
fn det(m: &EpochMetrics) -> EpochMetrics {
    EpochMetrics {
        wall_s: 0.0,
        env_s: 0.0,
        net_s: 0.0,
        eval_s: 0.0,
        total_wall_s: 0.0,
        ..m.clone()
    }
}

fn outcome(before: f64, after: f64, oow: bool, goal: bool) -> StepOutcome {
    StepOutcome {
        error_before: before,
        error_after: after,
        norm: 0.1,
        out_of_workspace: oow,
        at_goal: goal,
    }
}

#[test]
fn reward_out_of_workspace_is_checked_first() {
    // Out of workspace and "at goal" at once (the cases of eq. 11 overlap).
    let r = reward::reward(&outcome(0.1, 0.01, true, true), 0.9);
    assert_eq!(r.env, -100.0);
    assert!(r.terminal);
    let r = reward::reward(&outcome(0.1, 0.2, true, false), 0.9);
    assert_eq!(r.env, -100.0);
}

#[test]
fn reward_goal_before_progress() {
    // At the goal although the weighted error grew: +100, not −1.
    let r = reward::reward(&outcome(0.005, 0.01, false, true), 0.9);
    assert_eq!(r.env, 100.0);
    assert!(r.terminal);
}

#[test]
fn reward_closer_and_not_closer() {
    let r = reward::reward(&outcome(0.1, 0.05, false, false), 0.9);
    assert_eq!((r.env, r.terminal), (1.0, false));
    let r = reward::reward(&outcome(0.1, 0.1, false, false), 0.9);
    assert_eq!(r.env, -1.0, "no progress is −1 (eq. 11's ≥)");
    let r = reward::reward(&outcome(0.1, 0.15, false, false), 0.9);
    assert_eq!(r.env, -1.0);
    // Shaping F = α Φ(s′) − Φ(s), Φ = −e / N with N = 0.1.
    let want = 0.9 * (-0.15 / 0.1) - (-0.1 / 0.1);
    assert!((r.shaping - want).abs() < 1e-12);
    assert!((r.total - (-1.0 + want)).abs() < 1e-12);
}

#[test]
fn weighted_error_and_state_features() {
    let goal = Pose::new(0.1, 0.0, std::f64::consts::FRAC_PI_2);
    // 0.05 m ahead of the goal along its own x axis (world +y), rotated by +0.2.
    let pose = Pose::new(0.1, 0.05, std::f64::consts::FRAC_PI_2 + 0.2);
    let f = state_features(&pose, &goal, &[0.25, 0.25, std::f64::consts::PI]);
    assert!((f[0] - 0.2).abs() < 1e-6 && f[1].abs() < 1e-6, "{f:?}");
    assert!((f[2] as f64 - 0.2 / std::f64::consts::PI).abs() < 1e-6);
    let e = reward::weighted_error(&pose, &goal, 0.1);
    assert!((e - (0.05f64.powi(2) + 0.02f64.powi(2)).sqrt()).abs() < 1e-12);
}

#[test]
fn q_targets_on_a_hand_built_batch() {
    // Two actions. Row 0: online prefers action 1, target values (3, 7).
    // Row 1: online prefers action 0, target values (5, 2). Row 2: terminal.
    let rewards = [1.0, -1.0, 100.0];
    let terminal = [false, false, true];
    let next_online = [0.0, 1.0, 4.0, 3.0, 9.0, 9.0];
    let next_target = [3.0, 7.0, 5.0, 2.0, 50.0, 50.0];
    let all = [u64::MAX; 3];
    let y = q_targets(&rewards, &terminal, &all, &next_online, &next_target, 2, 0.9, true);
    assert_eq!(y, vec![1.0 + 0.9 * 7.0, -1.0 + 0.9 * 5.0, 100.0]);
    // Double DQN differs from max over the target where the nets disagree.
    let next_online = [1.0, 0.0, 4.0, 3.0, 9.0, 9.0];
    let y = q_targets(&rewards, &terminal, &all, &next_online, &next_target, 2, 0.9, true);
    assert_eq!(y[0], 1.0 + 0.9 * 3.0);
    let y = q_targets(&rewards, &terminal, &all, &next_online, &next_target, 2, 0.9, false);
    assert_eq!(y[0], 1.0 + 0.9 * 7.0);
    assert_eq!(y[2], 100.0, "terminal transitions do not bootstrap");
    // The argmax is over the points feasible in s': row 0 with only
    // action 1 feasible takes it even where the nets prefer action 0; a
    // next state with none feasible (the episode aborts) does not bootstrap.
    let masks = [0b10, 0b00, u64::MAX];
    let y = q_targets(&rewards, &terminal, &masks, &next_online, &next_target, 2, 0.9, true);
    assert_eq!(y[0], 1.0 + 0.9 * 7.0);
    assert_eq!(y[1], -1.0, "no feasible point in s': no bootstrap");
    let y = q_targets(
        &rewards,
        &terminal,
        &[0b01, 0b10, 0],
        &next_online,
        &next_target,
        2,
        0.9,
        false,
    );
    assert_eq!(y[..2], [1.0 + 0.9 * 3.0, -1.0 + 0.9 * 2.0]);
}

#[test]
fn config_errors_name_the_field() {
    let c = TrainConfig {
        gamma: 1.5,
        ..TrainConfig::default()
    };
    assert!(c.validate().unwrap_err().to_string().starts_with("gamma:"));
    let mut c = TrainConfig::default();
    c.optimizer.learning_rate = 0.0;
    assert!(
        c.validate()
            .unwrap_err()
            .to_string()
            .starts_with("optimizer.learning_rate:")
    );
    let c: Result<TrainConfig, _> = serde_json::from_str(r#"{"gamma": 0.9, "nope": 1}"#);
    assert!(c.is_err(), "unknown fields are refused");
    let c: TrainConfig = serde_json::from_str(r#"{"batch_size": 8}"#).unwrap();
    assert_eq!(c.gamma, 0.9, "missing fields take the defaults");
    assert_eq!(c.optimizer.dampening, 0.0);
}

#[test]
fn training_is_deterministic_and_resumes_bit_for_bit() {
    let (exec, config) = small();
    // Straight: 3 epochs.
    let mut a = Trainer::new(t_object(), exec, config.clone(), 11).unwrap();
    for _ in 0..3 {
        a.train_epoch(false).unwrap();
    }
    // Same seed again: 2 epochs, checkpoint, resume in a new trainer, 1 more.
    let mut b = Trainer::new(t_object(), exec, config.clone(), 11).unwrap();
    for _ in 0..2 {
        b.train_epoch(false).unwrap();
    }
    assert!(b.updates() > 0, "the small setting must reach the gradient updates");
    let path = tmp("resume.ckpt");
    b.save_checkpoint(&path).unwrap();
    drop(b);
    let mut c = Trainer::resume(&path, t_object()).unwrap();
    assert_eq!(c.epoch(), 2);
    c.train_epoch(false).unwrap();
    assert_eq!(c.online_weights().unwrap(), a.online_weights().unwrap());
    assert_eq!(c.target_weights(), a.target_weights());
    assert_eq!(c.replay(), a.replay());
    assert_eq!(c.updates(), a.updates());
    let (ma, mc): (Vec<_>, Vec<_>) = (
        a.metrics().iter().map(det).collect(),
        c.metrics().iter().map(det).collect(),
    );
    assert_eq!(ma, mc);
    // And a different seed gives different weights.
    let mut d = Trainer::new(t_object(), exec, config, 12).unwrap();
    d.train_epoch(false).unwrap();
    assert_ne!(d.online_weights().unwrap(), a.online_weights().unwrap());
}

#[test]
fn adam_resumes_bit_for_bit_too() {
    let (exec, mut config) = small();
    config.optimizer.kind = OptimizerKind::Adam;
    config.episodes_per_epoch = 2;
    let mut a = Trainer::new(t_object(), exec, config.clone(), 5).unwrap();
    a.train_epoch(false).unwrap();
    a.train_epoch(false).unwrap();
    let mut b = Trainer::new(t_object(), exec, config, 5).unwrap();
    b.train_epoch(false).unwrap();
    let path = tmp("adam.ckpt");
    b.save_checkpoint(&path).unwrap();
    let mut c = Trainer::resume(&path, t_object()).unwrap();
    c.train_epoch(false).unwrap();
    assert_eq!(c.online_weights().unwrap(), a.online_weights().unwrap());
}

#[test]
fn checkpoint_errors() {
    let (exec, mut config) = small();
    config.episodes_per_epoch = 1;
    let mut t = Trainer::new(t_object(), exec, config, 3).unwrap();
    t.train_epoch(false).unwrap();
    let path = tmp("errors.ckpt");
    t.save_checkpoint(&path).unwrap();
    // Another object.
    let e = Trainer::resume(&path, Object::builtin("L").unwrap()).err().unwrap();
    assert!(matches!(e, LearnError::Mismatch { field: "object", .. }), "{e}");
    // A flipped byte in the body.
    let text = std::fs::read_to_string(&path).unwrap();
    let bad = text.replacen("\"epoch\":1", "\"epoch\":2", 1);
    assert_ne!(bad, text);
    std::fs::write(&path, bad).unwrap();
    let e = Trainer::resume(&path, t_object()).err().unwrap();
    assert!(matches!(e, LearnError::Corrupt { .. }), "{e}");
    // Missing file.
    let e = Trainer::resume(&tmp("none.ckpt"), t_object()).err().unwrap();
    assert!(matches!(e, LearnError::Io { .. }), "{e}");
}

#[test]
fn model_file_round_trip_and_errors() {
    let (exec, mut config) = small();
    config.episodes_per_epoch = 2;
    let mut t = Trainer::new(t_object(), exec, config, 9).unwrap();
    t.train_epoch(false).unwrap();
    let path = tmp("t.spm");
    let model = t.model_file(None).unwrap();
    model.save(&path).unwrap();
    let back = ModelFile::load(&path).unwrap();
    assert_eq!(back, model);
    assert_eq!(back.object.push_points.len(), 6);
    // The default network: two hidden layers of 64.
    assert_eq!(back.network.layer_sizes, vec![3, 64, 64, 6]);
    assert_eq!(back.metrics.epochs, 1);

    // The loaded policy computes what the trainer's does.
    let policy = QPolicy::load(&path, &t_object()).unwrap();
    let live = t.policy().unwrap();
    let (pose, goal) = (Pose::new(0.1, -0.07, 2.0), Pose::default());
    assert_eq!(policy.q_values_at(&pose, &goal), live.q_values_at(&pose, &goal));
    assert_eq!(policy.point_ids(), &[1, 2, 3, 4, 5, 6]);

    // The plain-Rust forward pass matches burn's.
    let inputs: Vec<[f32; 3]> = (0..20)
        .map(|i| {
            let p = Pose::new(0.2 - 0.02 * i as f64, 0.01 * i as f64 - 0.1, 0.3 * i as f64 - 3.0);
            state_features(&p, &goal, &t.state_scale())
        })
        .collect();
    let burn = t.burn_q_values(&inputs).unwrap();
    for (x, b) in inputs.iter().zip(&burn) {
        let plain = live.network().forward(x);
        for (p, q) in plain.iter().zip(b) {
            assert!((p - q).abs() <= 1e-5 * (1.0 + q.abs()), "{p} vs {q}");
        }
    }

    // Another object.
    let e = QPolicy::load(&path, &Object::builtin("L").unwrap()).unwrap_err();
    assert!(matches!(e, LearnError::Mismatch { field: "object", .. }), "{e}");
    assert!(e.to_string().contains("\"T\""), "{e}");
    // The same name with another push-point set (one point moved).
    let mut spec = t_object().to_spec();
    let Some(PushPointsSpec::Given(points)) = &mut spec.push_points else {
        panic!("to_spec gives the points")
    };
    points.swap(0, 1);
    let other = Object::from_spec(&spec).unwrap();
    let e = QPolicy::load(&path, &other).unwrap_err();
    assert!(
        matches!(
            e,
            LearnError::Mismatch {
                field: "object.push_points",
                ..
            }
        ),
        "{e}"
    );
    // Another h.
    let e = QPolicy::load(&path, &t_object().with_h(0.05).unwrap()).unwrap_err();
    assert!(matches!(e, LearnError::Mismatch { field: "object.h", .. }), "{e}");

    // Corrupted weights: the sha256 does not match.
    let text = std::fs::read_to_string(&path).unwrap();
    let i = text.find("\"weights\": \"").unwrap() + 12;
    let mut bytes = text.into_bytes();
    bytes[i] = if bytes[i] == b'0' { b'1' } else { b'0' };
    let bad = tmp("bad.spm");
    std::fs::write(&bad, &bytes).unwrap();
    let e = QPolicy::load(&bad, &t_object()).unwrap_err();
    assert!(matches!(e, LearnError::Corrupt { .. }), "{e}");
    // Another version, another format, not JSON.
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    v["version"] = 99.into();
    std::fs::write(&bad, v.to_string()).unwrap();
    assert!(matches!(
        ModelFile::load(&bad).unwrap_err(),
        LearnError::Version { found: 99, .. }
    ));
    v["format"] = "something-else".into();
    std::fs::write(&bad, v.to_string()).unwrap();
    assert!(matches!(ModelFile::load(&bad).unwrap_err(), LearnError::Format { .. }));
    std::fs::write(&bad, "not json").unwrap();
    assert!(matches!(ModelFile::load(&bad).unwrap_err(), LearnError::Format { .. }));
}

#[test]
fn q_policy_is_a_selector() {
    let (exec, mut config) = small();
    config.episodes_per_epoch = 1;
    let t = Trainer::new(t_object(), exec, config, 1).unwrap();
    let path = tmp("sel.spm");
    t.model_file(None).unwrap().save(&path).unwrap();
    let mut policy = QPolicy::load(&path, &t_object()).unwrap();
    let ex = Executor::new(t_object(), exec).unwrap();
    let run = ex.start(Pose::new(0.05, 0.05, 0.5), Pose::default(), 0, false).unwrap();
    let state = run.decision_state(ex.object());
    let id = policy.select(&state, &ex).unwrap();
    let q = policy.q_values(&state);
    assert_eq!(q.len(), 6);
    let best = q.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
    assert_eq!(q[(id - 1) as usize], best);
    let e = ex.run_to_end(run, &mut policy).unwrap();
    assert!(e.decisions >= 1);
}

/// Learning works: with γ = 0, Q(s, c) must regress the one-step reward
/// of eq. 11 + 12 (±1 plus shaping for the non-terminal SP-MPC rounds).
/// After a short run the squared error of Q(s, c) against the rewards of
/// the visited non-terminal transitions must be well below the untrained
/// network's; a broken gradient, loss, optimizer step or action indexing
/// would leave it there. (The rare ±100 terminal rewards are left out of
/// the measure: the Huber loss fits them slowly by design.)
#[test]
fn a_short_run_improves_the_q_fit() {
    const EPOCHS: usize = 6;
    let exec = ExecConfig {
        max_decisions: 6,
        ..ExecConfig::default()
    };
    let mut config = TrainConfig {
        gamma: 0.0,
        episodes_per_epoch: 4,
        batch_size: 16,
        warmup: 8,
        updates_per_step: 10,
        ..TrainConfig::default()
    };
    config.optimizer.kind = OptimizerKind::Adam;
    config.optimizer.learning_rate = 0.01;
    let mut t = Trainer::new(t_object(), exec, config, 4).unwrap();
    let untrained = t.policy().unwrap();
    for _ in 0..EPOCHS {
        t.train_epoch(false).unwrap();
    }
    let trained = t.policy().unwrap();
    let fit = |p: &QPolicy| {
        let r = t.replay();
        let (mut se, mut n) = (0.0, 0);
        for i in 0..r.len() {
            let tr = r.get(i).unwrap();
            if tr.terminal {
                continue;
            }
            let q = p.network().forward(&tr.state)[tr.action as usize];
            se += ((q - tr.reward) as f64).powi(2);
            n += 1;
        }
        se / n.max(1) as f64
    };
    let (before, after) = (fit(&untrained), fit(&trained));
    assert!(t.replay().len() >= 40, "{} transitions", t.replay().len());
    eprintln!("fit {before} {after}");
    assert!(after < 0.5 * before, "Q-fit did not improve: {before:.3} -> {after:.3}");
}
