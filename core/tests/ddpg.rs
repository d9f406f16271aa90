//! The DDPG-HER baseline (issue 13): determinism for a seed whatever the
//! thread count, the episode's ends and success test, model files, and the
//! training run's outcome.

use switchpush_core::executor::{EpisodeEnd, ExecConfig, Executor};
use switchpush_core::learn::ddpg::{
    self, DdpgConfig, DdpgModelFile, DdpgPolicy, DdpgTrainer, env, simulate_episode, train_ddpg,
};
use switchpush_core::learn::{LearnError, LoopPlan};
use switchpush_core::sim::Simulator;
use switchpush_core::{Object, Pose};

fn tiny(threads: usize) -> DdpgConfig {
    DdpgConfig {
        hidden: vec![16, 16],
        batch_size: 32,
        episode_steps: 30,
        rollouts_per_cycle: 3,
        rollout_threads: threads,
        updates_per_cycle: 4,
        cycles_per_epoch: 3,
        test_episodes: 2,
        ..DdpgConfig::default()
    }
}

fn trainer(threads: usize, seed: u64) -> DdpgTrainer {
    DdpgTrainer::new(
        Object::builtin("T").unwrap(),
        ExecConfig::default(),
        tiny(threads),
        DdpgTrainer::default_targets(),
        seed,
    )
    .unwrap()
}

#[test]
fn a_run_is_the_same_for_a_seed_on_one_thread_or_three() {
    let run = |threads| {
        let mut t = trainer(threads, 11);
        let m: Vec<_> = (0..2).map(|_| t.train_epoch(false).unwrap()).collect();
        (t.model_file(None).weights_sha256, m)
    };
    let (a, ma) = run(1);
    let (b, mb) = run(3);
    assert_eq!(a, b, "the weights depend on the thread count");
    for (x, y) in ma.iter().zip(&mb) {
        assert_eq!(
            (x.env_steps, x.updates, x.successes, x.test_success, x.critic_loss),
            (y.env_steps, y.updates, y.successes, y.test_success, y.critic_loss)
        );
    }
    // Another seed is another run.
    let mut t = trainer(1, 12);
    t.train_epoch(false).unwrap();
    t.train_epoch(false).unwrap();
    assert_ne!(t.model_file(None).weights_sha256, a);
    // Updates happened: 3 cycles × 4 updates per epoch once the buffer
    // holds a batch.
    assert!(ma[1].updates >= 12, "{:?}", ma[1].updates);
}

/// An actor that always asks for the same action.
struct Constant([f32; 2]);

impl env::Actor for Constant {
    fn act(&mut self, _: &[f32; env::OBS]) -> [f32; 2] {
        self.0
    }
}

fn run(start: Pose, goal: Pose, action: [f32; 2], steps: usize) -> switchpush_core::executor::Episode {
    let exec = Executor::new(Object::builtin("T").unwrap(), ExecConfig::default()).unwrap();
    let mut sim = Simulator::new(exec.object(), exec.config().sim, 0).unwrap();
    sim.reset(start, nalgebra::Point2::new(1e3, 1e3)).unwrap();
    let config = DdpgConfig {
        episode_steps: steps,
        ..DdpgConfig::default()
    };
    let first = exec.object().push_points()[0].id;
    env::run_episode(&exec, &config, &mut Constant(action), sim, goal, first, true)
        .unwrap()
        .0
}

#[test]
fn an_episode_ends_as_the_executors_do_and_records_what_it_did() {
    // At the goal from the start: success on a settled estimate, no step.
    let e = run(Pose::new(0.05, 0.0, 0.1), Pose::new(0.05, 0.0, 0.1), [1.0, 0.0], 50);
    assert!(e.success && e.settled, "{e:?}");
    assert_eq!((e.end, e.control_steps), (EpisodeEnd::Success, 0));
    // Standing still: the budget runs out, nothing moved.
    let e = run(Pose::new(0.05, 0.0, 0.1), Pose::default(), [0.0, 0.0], 40);
    assert_eq!(
        (e.end, e.control_steps, e.decisions),
        (EpisodeEnd::DecisionLimit, 40, 40)
    );
    assert_eq!((e.pusher_travel, e.path_length), (0.0, 0.0));
    assert!(!e.success && e.final_error[0] > 0.04);
    // Pushing one way for ever: the object leaves the table, and every
    // step moved the pusher by at most the bound.
    let mut all = Vec::new();
    for a in [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]] {
        let e = run(Pose::new(0.15, 0.15, 0.0), Pose::default(), a, 2000);
        assert!(e.pusher_travel <= 0.01 * std::f64::consts::SQRT_2 * e.control_steps as f64 + 1e-9);
        assert_eq!(e.trajectory.len(), e.control_steps + 1);
        all.push(e.end);
    }
    assert!(all.contains(&EpisodeEnd::OutOfWorkspace), "{all:?}");
}

#[test]
fn model_files_round_trip_and_refuse_corruption_and_other_objects() {
    let mut t = trainer(2, 5);
    t.train_epoch(false).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.json");
    t.model_file(None).save(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(DdpgModelFile::is_one(&text));
    let t_obj = Object::builtin("T").unwrap();
    let p = DdpgPolicy::load(&path, &t_obj).unwrap();
    // The policy is the trainer's actor: the same episode.
    let exec = Executor::new(t_obj.clone(), ExecConfig::default()).unwrap();
    let start = Pose::new(0.1, -0.05, 1.0);
    let a = simulate_episode(&exec, &p, start, Pose::default(), 3, true).unwrap();
    let b = simulate_episode(&exec, &t.policy(), start, Pose::default(), 3, true).unwrap();
    assert_eq!(a.final_pose, b.final_pose);
    assert_eq!(a.control_steps, b.control_steps);
    // Another object.
    let e = DdpgPolicy::load(&path, &Object::builtin("L").unwrap()).unwrap_err();
    assert!(matches!(e, LearnError::Mismatch { field: "object", .. }), "{e}");
    // A flipped weight.
    let m: serde_json::Value = serde_json::from_str(&text).unwrap();
    let w = m["weights"].as_str().unwrap();
    let flipped = format!("{}{}", if w.starts_with('0') { "1" } else { "0" }, &w[1..]);
    let bad = text.replacen(w, &flipped, 1);
    let e = DdpgModelFile::parse(&bad, "bad.json").unwrap_err();
    assert!(matches!(e, LearnError::Corrupt { .. }), "{e}");
    // A DQN model file is not one.
    assert!(!DdpgModelFile::is_one(r#"{"format": "switchpush-dqn-model"}"#));
    let e = DdpgModelFile::parse(r#"{"format": "switchpush-dqn-model", "version": 1}"#, "x").unwrap_err();
    assert!(e.to_string().contains("expected \"switchpush-ddpg-her-model\""), "{e}");
}

#[test]
fn a_run_to_the_targets_ends_at_its_cap_saying_why() {
    let mut t = trainer(2, 7);
    let plan = LoopPlan {
        epochs: None,
        max_epochs: Some(2),
        eval_episodes: 3,
        eval_seed: 7,
    };
    let mut seen = Vec::new();
    let out = train_ddpg(&mut t, &plan, &mut |_, m| -> Result<(), LearnError> {
        seen.push(m.epoch);
        Ok(())
    })
    .unwrap()
    .expect("not cancelled");
    assert_eq!(seen, [1, 2]);
    assert!(!out.targets_met);
    assert!(
        out.outcome.starts_with("stopped at the cap of 2 epochs"),
        "{}",
        out.outcome
    );
    assert_eq!(out.final_eval.map(|e| e.episodes), Some(3));
    assert_eq!(out.model.metrics.epochs, 2);
    assert_eq!(out.model.method, "ddpg-her");
    // The same starts as every method's evaluation for the seed.
    let (summary, episodes) = ddpg::evaluate(
        t.executor(),
        &t.policy(),
        &switchpush_core::eval::EvalConfig {
            episodes: 3,
            seed: 7,
            ..Default::default()
        },
        2,
    )
    .unwrap();
    let starts = switchpush_core::eval::starts(
        t.executor(),
        &switchpush_core::eval::EvalConfig {
            episodes: 3,
            seed: 7,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(summary.episodes, 3);
    for (e, (s, seed)) in episodes.iter().zip(&starts) {
        assert_eq!((e.start, e.seed), (s.as_array(), *seed));
    }
    // A raised cancel stops the next epoch.
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    t.set_cancel(flag);
    assert!(matches!(t.train_epoch(false), Err(LearnError::Cancelled)));
}

#[test]
fn a_task_configuration_names_its_bad_fields_and_takes_the_worker_keys() {
    let (c, n, s) = DdpgConfig::from_task_json(
        r#"{"preset": "paper", "tau": 0.1, "eval_episodes": 4}"#,
        "train.config_json",
    )
    .unwrap();
    assert_eq!(
        (c.hidden.clone(), c.tau, n, s),
        (vec![256, 256, 256], 0.1, Some(4), None)
    );
    for (bad, field) in [
        (r#"{"tau": 0}"#, "train.config_json.tau:"),
        (r#"{"batch_size": 100000}"#, "train.config_json.batch_size:"),
        (r#"{"preset": "fast"}"#, "train.config_json.preset:"),
        (r#"{"eval_episodes": -1}"#, "train.config_json.eval_episodes:"),
        ("[]", "train.config_json: must be a JSON object"),
    ] {
        let e = DdpgConfig::from_task_json(bad, "train.config_json").unwrap_err();
        assert!(e.starts_with(field), "{bad}: {e}");
    }
}

#[test]
fn a_resumed_run_ends_as_the_uninterrupted_one_and_a_bad_checkpoint_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.ckpt");
    let mut a = trainer(2, 11);
    a.train_epoch(false).unwrap();
    a.train_epoch(false).unwrap();
    a.save_checkpoint(&path).unwrap();
    let mut b = DdpgTrainer::resume(&path, Object::builtin("T").unwrap(), None).unwrap();
    assert_eq!((b.epoch(), b.metrics()), (a.epoch(), a.metrics()));
    for _ in 0..2 {
        let (ma, mb) = (a.train_epoch(false).unwrap(), b.train_epoch(false).unwrap());
        // Everything but the wall times is the same.
        assert_eq!(
            (ma.critic_loss, ma.actor_loss, ma.successes, ma.env_steps, ma.replay),
            (mb.critic_loss, mb.actor_loss, mb.successes, mb.env_steps, mb.replay)
        );
    }
    let obs = [0.2f32; env::OBS];
    assert_eq!(a.policy().action(&obs), b.policy().action(&obs));
    // Another object.
    let e = DdpgTrainer::resume(&path, Object::builtin("L").unwrap(), None)
        .err()
        .unwrap();
    assert!(matches!(e, LearnError::Mismatch { field: "object", .. }), "{e}");
    // A byte changed anywhere after the header.
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    let bad = dir.path().join("bad.ckpt");
    std::fs::write(&bad, &bytes).unwrap();
    let e = DdpgTrainer::resume(&bad, Object::builtin("T").unwrap(), None)
        .err()
        .unwrap();
    assert!(matches!(e, LearnError::Corrupt { .. }), "{e}");
    // Not a checkpoint at all.
    std::fs::write(&bad, b"{}").unwrap();
    let e = DdpgTrainer::resume(&bad, Object::builtin("T").unwrap(), None)
        .err()
        .unwrap();
    assert!(
        e.to_string().contains("header") || e.to_string().contains("switchpush-ddpg-her-checkpoint"),
        "{e}"
    );
}

#[test]
fn twin_critics_change_the_run_and_resume_exactly() {
    let twin = |threads: usize| DdpgConfig {
        twin_critics: true,
        target_noise: 0.2,
        ..tiny(threads)
    };
    let make = |config: DdpgConfig| {
        DdpgTrainer::new(
            Object::builtin("T").unwrap(),
            ExecConfig::default(),
            config,
            DdpgTrainer::default_targets(),
            11,
        )
        .unwrap()
    };
    let (mut a, mut one) = (make(twin(2)), trainer(2, 11));
    for _ in 0..2 {
        let (ma, mo) = (a.train_epoch(false).unwrap(), one.train_epoch(false).unwrap());
        // The same rollouts in the first epoch (the second critic is drawn
        // after the actor and the first critic), but other targets, so
        // other losses.
        assert_ne!(ma.critic_loss, mo.critic_loss);
    }
    assert_ne!(a.model_file(None).weights_sha256, one.model_file(None).weights_sha256);
    // The same seed on another thread count is the same run.
    let mut c = make(twin(1));
    c.train_epoch(false).unwrap();
    c.train_epoch(false).unwrap();
    assert_eq!(c.model_file(None).weights_sha256, a.model_file(None).weights_sha256);
    // A checkpoint carries the second critic, its optimiser and its target.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("twin.ckpt");
    a.save_checkpoint(&path).unwrap();
    let mut b = DdpgTrainer::resume(&path, Object::builtin("T").unwrap(), None).unwrap();
    for _ in 0..2 {
        let (ma, mb) = (a.train_epoch(false).unwrap(), b.train_epoch(false).unwrap());
        assert_eq!(
            (ma.critic_loss, ma.actor_loss, ma.mean_q, ma.env_steps),
            (mb.critic_loss, mb.actor_loss, mb.mean_q, mb.env_steps)
        );
    }
    assert_eq!(a.model_file(None).weights_sha256, b.model_file(None).weights_sha256);
    // A single critic's checkpoint has no second one (and reads as
    // before the field existed); bad settings are named.
    let single = dir.path().join("one.ckpt");
    one.save_checkpoint(&single).unwrap();
    let text = std::fs::read(&single).unwrap();
    assert!(!String::from_utf8_lossy(&text[..text.len().min(1 << 20)]).contains("\"twin\""));
    for (bad, field) in [
        (r#"{"target_noise": 1.5}"#, "c.target_noise:"),
        (r#"{"twin_critics": 1}"#, "c.twin_critics"),
    ] {
        let e = DdpgConfig::from_json(bad, "c").unwrap_err();
        assert!(e.starts_with(field), "{bad}: {e}");
    }
}

#[test]
fn before_the_trigger_screens_keep_the_best_actor_and_change_no_training() {
    let run = |screen_every: usize| {
        let config = DdpgConfig {
            screen_every,
            ..tiny(2)
        };
        let mut t = DdpgTrainer::new(
            Object::builtin("T").unwrap(),
            switchpush_core::executor::ExecConfig::default(),
            config,
            DdpgTrainer::default_targets(),
            13,
        )
        .unwrap();
        let plan = LoopPlan {
            epochs: None,
            max_epochs: Some(3),
            eval_episodes: 0,
            eval_seed: 7,
        };
        let out = train_ddpg(&mut t, &plan, &mut |_, _| -> Result<(), LearnError> { Ok(()) })
            .unwrap()
            .expect("not cancelled");
        (t, out)
    };
    let (screened, out) = run(1);
    let (plain, plain_out) = run(0);
    let losses = |t: &DdpgTrainer| t.metrics().iter().map(|m| m.critic_loss).collect::<Vec<_>>();
    assert_eq!(losses(&screened), losses(&plain), "a screen changed training");
    let screens: Vec<f64> = screened
        .metrics()
        .iter()
        .map(|m| {
            let s = m.screen.expect("a screen every epoch");
            assert_eq!((s.episodes, s.aborted), (30, false));
            s.success_rate
        })
        .collect();
    assert!(plain.metrics().iter().all(|m| m.screen.is_none()));
    // Stopped at the cap, the run compared its screened actors (all
    // three: fewer than FINALISTS) on fresh starts and kept the best of
    // them; the number it recorded is that actor's, on those starts.
    let best = screens.iter().cloned().fold(f64::MIN, f64::max);
    assert_eq!(screened.progress().best_success, Some(best), "{screens:?}");
    let chosen = screened.progress().chosen.expect("finalists compared");
    assert_eq!((chosen.finalists, chosen.episodes), (3.min(ddpg::FINALISTS), 120));
    assert_eq!(screened.kept_epoch(), chosen.epoch);
    assert_eq!(chosen.screen, screens[chosen.epoch - 1]);
    let exec = Executor::new(Object::builtin("T").unwrap(), ExecConfig::default()).unwrap();
    let policy = DdpgPolicy::from_model(out.model.clone(), exec.object()).unwrap();
    let (again, _) = ddpg::evaluate(
        &exec,
        &policy,
        &switchpush_core::eval::EvalConfig {
            episodes: chosen.episodes,
            seed: chosen.seed,
            ..Default::default()
        },
        3,
    )
    .unwrap();
    assert_eq!(again.success_rate, chosen.success);
    // Those starts are none of the screens' or the final evaluation's.
    assert!(![1000013, 2000013, 7].contains(&chosen.seed), "{}", chosen.seed);
    assert!(
        out.outcome.contains(&format!(
            "the actor of epoch {}, the best of the 3 best-screened actors",
            chosen.epoch
        )),
        "{}",
        out.outcome
    );
    assert!(
        plain_out.outcome.contains("no held-out evaluation ran"),
        "{}",
        plain_out.outcome
    );
}
