//! The switching executor end to end in the quasi-static simulator: the
//! paper's three canonical cases, episode metrics, SP-PP primitives, and
//! failure handling.

use switchpush_core::executor::{
    EpisodeEnd, ExecConfig, Executor, FixedSelector, GreedySelector, Method, RandomSelector, RoundEnd,
};
use switchpush_core::mpc::{MpcSolver, StickingConstraint};
use switchpush_core::relocation::RelocationMode;
use switchpush_core::sim::PoseNoise;
use switchpush_core::{Object, Pose};

use switchpush_core::eval::CANONICAL_CASES as CANONICAL;

fn pose(p: [f64; 3]) -> Pose {
    Pose::new(p[0], p[1], p[2])
}

#[test]
fn canonical_cases_succeed_for_every_object_with_greedy_sp_mpc() {
    for relocation in [RelocationMode::default(), RelocationMode::Planar] {
        let config = ExecConfig {
            relocation,
            ..ExecConfig::default()
        };
        for object in Object::builtins() {
            let exec = Executor::new(object.clone(), config).unwrap();
            for (case, start) in CANONICAL {
                let e = exec
                    .run_episode(pose(start), Pose::default(), &mut GreedySelector, 0)
                    .unwrap();
                let f = e.final_pose;
                assert!(
                    e.success,
                    "{} {case} ({relocation:?}): ended {:?} after {} decisions at {f:?}",
                    object.name(),
                    e.end,
                    e.decisions
                );
                assert!((f[0].powi(2) + f[1].powi(2)).sqrt() < 0.015 && f[2].abs() < 0.0436);
                assert!(e.decisions <= 10, "{} {case}: {} decisions", object.name(), e.decisions);
                assert_eq!(e.rounds.last().unwrap().end, RoundEnd::Goal);
            }
        }
    }
}

/// The fast MPC path loses no success: every canonical case of every object
/// succeeds with clarabel on every step as with the default solver, the
/// fast path answers every solve of the default's episodes, and the two
/// end within the success tolerances of each other.
#[test]
fn the_fast_mpc_path_and_clarabel_succeed_on_the_same_canonical_cases() {
    for object in Object::builtins() {
        for (case, start) in CANONICAL {
            let run = |solver| {
                let mut config = ExecConfig::default();
                config.mpc.solver = solver;
                let exec = Executor::new(object.clone(), config).unwrap();
                exec.run_episode(pose(start), Pose::default(), &mut GreedySelector, 0)
                    .unwrap()
            };
            let (fast, reference) = (run(MpcSolver::ActiveSet), run(MpcSolver::Clarabel));
            assert!(fast.success && reference.success, "{} {case}", object.name());
            assert_eq!(
                fast.mpc_solve_us.clarabel,
                0,
                "{} {case}: the fast path handed over",
                object.name()
            );
            assert_eq!(reference.mpc_solve_us.clarabel, reference.mpc_solve_us.count);
            let (f, r) = (fast.final_pose, reference.final_pose);
            assert!(
                (f[0] - r[0]).hypot(f[1] - r[1]) < 0.03,
                "{} {case}: {f:?} vs {r:?}",
                object.name()
            );
        }
    }
}

#[test]
fn episode_metrics_add_up() {
    let object = Object::builtin("L").unwrap();
    let config = ExecConfig::default();
    let exec = Executor::new(object, config).unwrap();
    let e = exec
        .run_episode(
            Pose::new(-0.1, 0.1, -2.356),
            Pose::default(),
            &mut RandomSelector::new(4),
            4,
        )
        .unwrap();
    assert_eq!(e.decisions, e.rounds.len());
    assert_eq!(e.control_steps, e.rounds.iter().map(|r| r.steps).sum::<usize>());
    let switches = e.rounds.windows(2).filter(|w| w[0].point != w[1].point).count();
    assert_eq!(e.switches, switches);
    let travel: f64 = e.rounds.iter().map(|r| r.relocation_distance + r.push_distance).sum();
    assert!(
        (e.pusher_travel - travel).abs() < 1e-9,
        "{} vs {travel}",
        e.pusher_travel
    );
    assert!((e.sim_time_s - e.pusher_travel / config.pusher_speed).abs() < 1e-9);
    // The first round's relocation is free; later ones cost at least the lift.
    assert_eq!(e.rounds[0].relocation_distance, 0.0);
    assert!(e.rounds.iter().skip(1).all(|r| r.relocation_distance >= 0.06));
    // Path metrics from the recorded trajectory.
    let mut path = 0.0;
    let mut turn = 0.0;
    for w in e.trajectory.windows(2) {
        path += ((w[1].pose[0] - w[0].pose[0]).powi(2) + (w[1].pose[1] - w[0].pose[1]).powi(2)).sqrt();
        turn += switchpush_core::wrap_angle(w[1].pose[2] - w[0].pose[2]).abs();
    }
    assert!((e.path_length - path).abs() < 1e-9 && (e.angle_path - turn).abs() < 1e-9);
    // The combined case moves at least the straight-line distance and turns
    // at least 3π/4.
    assert!(e.path_length >= 0.1 * 2f64.sqrt() - 0.015);
    assert!(e.angle_path >= 2.356 - 0.0436);
    assert!(e.mpc_solve_us.count > 0 && e.mpc_solve_us.median > 0.0 && e.mpc_solve_us.max >= e.mpc_solve_us.median);
}

#[test]
fn episodes_are_deterministic_for_a_seed() {
    let object = Object::builtin("triangle").unwrap();
    let mut config = ExecConfig::default();
    config.sim.noise = PoseNoise {
        sigma_xy: 0.001,
        sigma_theta: 0.005,
    };
    let exec = Executor::new(object, config).unwrap();
    let run = |seed| {
        let e = exec
            .run_episode(
                Pose::new(0.1, -0.05, 1.0),
                Pose::default(),
                &mut RandomSelector::new(seed),
                seed,
            )
            .unwrap();
        (
            e.rounds.iter().map(|r| (r.point, r.steps, r.end)).collect::<Vec<_>>(),
            e.final_pose,
        )
    };
    assert_eq!(run(9), run(9));
    assert_ne!(run(9), run(10));
}

#[test]
fn sp_pp_primitives_push_the_paper_distances() {
    let object = Object::builtin("T").unwrap();
    let config = ExecConfig {
        method: Method::SpPp,
        max_decisions: 1,
        ..ExecConfig::default()
    };
    let exec = Executor::new(object, config).unwrap();
    let start = Pose::new(0.08, -0.03, 0.2);
    // #1–#4 translate: pushed by the ∞-norm of the position error.
    for id in 1..=4 {
        let e = exec
            .run_episode(start, Pose::default(), &mut FixedSelector(id), 0)
            .unwrap();
        let r = &e.rounds[0];
        assert_eq!(r.end, RoundEnd::PrimitiveDone);
        assert!((r.push_distance - 0.08).abs() < 1e-12, "#{id}: {}", r.push_distance);
    }
    // #5 and #6 rotate: 0.025 m, and they turn the object.
    for id in [5, 6] {
        let e = exec
            .run_episode(start, Pose::default(), &mut FixedSelector(id), 0)
            .unwrap();
        assert!((e.rounds[0].push_distance - 0.025).abs() < 1e-12);
        assert!(
            (e.final_pose[2] - 0.2).abs() > 0.05,
            "#{id} turned only to {}",
            e.final_pose[2]
        );
    }
}

#[test]
fn solver_failure_ends_the_round_without_panicking() {
    let object = Object::builtin("T").unwrap();
    let mut config = ExecConfig {
        max_decisions: 3,
        ..ExecConfig::default()
    };
    // clarabel on every step, and its interior-point method cannot converge
    // in one iteration.
    config.mpc.solver = MpcSolver::Clarabel;
    config.mpc.max_iter = 1;
    let exec = Executor::new(object, config).unwrap();
    let start = Pose::new(0.1, 0.1, 0.0);
    let e = exec
        .run_episode(start, Pose::default(), &mut FixedSelector(3), 0)
        .unwrap();
    assert!(e.rounds.iter().all(|r| r.end == RoundEnd::SolverFailed && r.steps == 0));
    // The pusher halted: the object never moved.
    assert_eq!(e.final_pose, start.as_array());
    // A round that did not move the object is not repeated from the same
    // state: the fixed selector's second choice of point 3 ends the
    // episode, saying why, after one round.
    assert_eq!(e.end, EpisodeEnd::Aborted);
    assert_eq!(e.rounds.len(), 1);
    let why = e.abort_reason.unwrap();
    assert!(
        why.starts_with("fixed:3: selector: chose push point 3, which is not feasible now: a round from it did not move the object from (0.1000, 0.1000, 0.000)"),
        "{why}"
    );
}

#[test]
fn leaving_the_workspace_ends_the_episode() {
    let object = Object::builtin("T").unwrap();
    let config = ExecConfig {
        method: Method::SpPp,
        ..ExecConfig::default()
    };
    let exec = Executor::new(object, config).unwrap();
    // #3 is on the bottom edge: it pushes +y, straight off the table's top
    // edge at y = 0.25; the ∞-norm of the error is 0.24.
    let e = exec
        .run_episode(Pose::new(0.0, 0.24, 0.0), Pose::default(), &mut FixedSelector(3), 0)
        .unwrap();
    assert_eq!(e.end, EpisodeEnd::OutOfWorkspace);
    assert!(!e.success);
    assert_eq!(e.rounds.last().unwrap().end, RoundEnd::OutOfWorkspace);
    assert!(e.final_pose[1] > 0.25);
}

#[test]
fn friction_cone_option_and_noise_still_reach_the_goal() {
    let object = Object::builtin("trapezoid").unwrap();
    let mut config = ExecConfig::default();
    config.mpc.sticking = StickingConstraint::FrictionCone;
    config.sim.noise = PoseNoise {
        sigma_xy: 0.0005,
        sigma_theta: 0.002,
    };
    let exec = Executor::new(object, config).unwrap();
    let e = exec
        .run_episode(Pose::new(0.1, 0.1, 0.0), Pose::default(), &mut GreedySelector, 3)
        .unwrap();
    assert!(e.success, "{:?} after {} decisions", e.end, e.decisions);
}

#[test]
fn bad_configuration_names_the_field() {
    let object = Object::builtin("T").unwrap();
    let config = ExecConfig {
        goal_position: 0.0,
        ..ExecConfig::default()
    };
    let err = Executor::new(object.clone(), config).err().unwrap();
    assert!(err.to_string().starts_with("goal_position:"), "{err}");
    let config = ExecConfig {
        max_decisions: 0,
        ..ExecConfig::default()
    };
    assert!(
        Executor::new(object.clone(), config)
            .err()
            .unwrap()
            .to_string()
            .starts_with("max_decisions:")
    );
    let exec = Executor::new(object, ExecConfig::default()).unwrap();
    let err = exec
        .run_episode(Pose::new(0.1, 0.0, 0.0), Pose::default(), &mut FixedSelector(42), 0)
        .unwrap_err();
    assert!(err.to_string().contains("42"), "{err}");
}

/// A settled estimate just inside the tolerance is not success when its
/// noise could put the truth outside: the margin is twice its standard
/// error (0.5 mm mocap noise, 12 samples: ≈ 0.3 mm).
#[test]
fn success_needs_the_settled_estimate_inside_by_twice_its_standard_error() {
    use switchpush_core::plant::Settled;
    let exec = Executor::new(Object::builtin("T").unwrap(), ExecConfig::default()).unwrap();
    let goal = Pose::default();
    let at = |x: f64| Pose::new(x, 0.0, 0.0);
    assert!(exec.at_goal(&at(0.0148), &goal));
    assert!(!exec.at_goal_within(&at(0.0148), &goal, [0.0003, 0.0]));
    assert!(exec.at_goal_within(&at(0.0145), &goal, [0.0003, 0.0]));
    let noisy: Vec<Pose> = (0..12)
        .map(|i| at(0.0148 + if i % 2 == 0 { 0.0005 } else { -0.0005 }))
        .collect();
    let s = Settled::of(&noisy, true).unwrap();
    assert!(s.standard_error[0] > 0.0001, "{:?}", s.standard_error);
    assert!(!exec.at_goal_within(&s.pose, &goal, [2.0 * s.standard_error[0], 2.0 * s.standard_error[1]]));
}

/// The greedy selector's parallel look-ahead chooses what a one-thread run
/// chooses, from many states and for every object.
#[test]
fn the_greedy_choice_does_not_depend_on_the_thread_count() {
    use switchpush_core::executor::{DecisionState, Selector};
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
    let mut chosen = std::collections::HashSet::new();
    for object in Object::builtins() {
        let exec = Executor::new(object.clone(), ExecConfig::default()).unwrap();
        for k in 0..6 {
            let a = k as f64 * 1.1;
            let start = Pose::new(0.12 * a.cos(), 0.1 * a.sin(), 2.0 - 0.7 * k as f64);
            let state = DecisionState::one_off(&object, start, Pose::default());
            let serial = one.install(|| GreedySelector.select(&state, &exec)).unwrap();
            let parallel = three.install(|| GreedySelector.select(&state, &exec)).unwrap();
            assert_eq!(serial, parallel, "{} from {start:?}", object.name());
            chosen.insert((object.name().to_string(), serial));
        }
    }
    // Not one point chosen everywhere: the states differ enough to matter.
    assert!(chosen.len() > Object::builtins().len(), "{chosen:?}");
}
