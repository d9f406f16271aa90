//! The parameter estimator against the quasi-static simulator whose physics
//! differ from the nominal model: a different limit-surface `h`, a different
//! contact friction, a CoM offset, with and without 0.5 mm / 2 mrad mocap
//! noise. Prints the convergence tables (`cargo test -p switchpush-core
//! --test estimate -- --nocapture`).

use nalgebra::{Rotation2, Vector2};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use switchpush_core::estimate::{EstimatorConfig, Observed, ParamEstimator, PushObservation, RejectReason};
use switchpush_core::sim::{PoseNoise, SimConfig, Simulator};
use switchpush_core::{LimitSurface, Object, Pose};

const MOCAP: PoseNoise = PoseNoise {
    sigma_xy: 5e-4,
    sigma_theta: 2e-3,
};

/// How the test pushes: `len` metres per push, at an angle from the inward
/// normal drawn uniformly from `angle` (rad) with a random sign.
#[derive(Clone, Copy)]
struct Pushes {
    len: f64,
    angle: [f64; 2],
}

/// `n` single pushes in `object`'s simulator (`sim_object`'s physics, which
/// may differ from `object`'s nominal CoM), cycling over the push points,
/// each from a fresh random pose, observed through the simulator's noisy
/// measurements. Contacts and the CoM are the nominal object's.
fn observe_pushes(
    object: &Object,
    sim_object: &Object,
    config: SimConfig,
    seed: u64,
    n: usize,
    how: Pushes,
) -> Vec<PushObservation> {
    let mut sim = Simulator::new(sim_object, config, seed).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let points = object.push_points();
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        let pp = points[k % points.len()];
        let pose = Pose::new(
            rng.random_range(-0.05..0.05),
            rng.random_range(-0.05..0.05),
            rng.random_range(-3.1..3.1),
        );
        sim.reset_at_push_point(sim_object, pose, pp.id).unwrap();
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let a = sign * rng.random_range(how.angle[0]..=how.angle[1]);
        let dir_body = Rotation2::new(a) * pp.normal;
        let pose_before = sim.measured_pose();
        let pusher_before = sim.pusher();
        let d = sim.pose().vec_to_world(dir_body) * how.len;
        sim.step(d, how.len / 0.05).unwrap();
        out.push(PushObservation {
            contact_body: pp.position - object.com(),
            normal_body: pp.normal,
            pose_before,
            pose_after: sim.measured_pose(),
            pusher_before,
            pusher_after: sim.pusher(),
            com_body: object.com(),
        });
    }
    out
}

fn sim_config(h: Option<f64>, mu_c: f64, noise: PoseNoise) -> SimConfig {
    SimConfig {
        h,
        mu_c,
        noise,
        ..SimConfig::default()
    }
}

const STICKY: Pushes = Pushes {
    len: 0.008,
    angle: [0.0, 0.3],
};
const SLIDY: Pushes = Pushes {
    len: 0.015,
    angle: [1.0, 1.35],
};

/// The relative error of `h` after each of `checkpoints` pushes, per seed.
fn h_errors(
    object: &Object,
    factor: f64,
    noise: PoseNoise,
    seeds: std::ops::Range<u64>,
    checkpoints: &[usize],
) -> Vec<Vec<f64>> {
    let h0 = object.limit_surface().h;
    let n = *checkpoints.last().unwrap();
    seeds
        .map(|seed| {
            let obs = observe_pushes(
                object,
                object,
                sim_config(Some(factor * h0), 0.6, noise),
                seed,
                n,
                STICKY,
            );
            let mut e = ParamEstimator::new(object.limit_surface(), 0.6, EstimatorConfig::default()).unwrap();
            let mut errs = Vec::new();
            for (i, o) in obs.iter().enumerate() {
                e.observe(o);
                if checkpoints.contains(&(i + 1)) {
                    errs.push((e.h() / (factor * h0) - 1.0).abs());
                }
            }
            errs
        })
        .collect()
}

fn mean_max(errs: &[Vec<f64>], j: usize) -> (f64, f64) {
    let col: Vec<f64> = errs.iter().map(|e| e[j]).collect();
    let mean = col.iter().sum::<f64>() / col.len() as f64;
    (mean, col.iter().cloned().fold(0.0, f64::max))
}

#[test]
fn h_converges_on_a_simulator_with_a_different_h() {
    let checkpoints = [1, 2, 3, 5, 10, 20, 40];
    for name in ["T", "triangle"] {
        let object = Object::builtin(name).unwrap();
        println!(
            "{name}: nominal h = {:.4} m; |h error| / h (mean, max over 20 seeds)",
            object.limit_surface().h
        );
        println!("pushes | 0.6x noise-free | 1.6x noise-free | 0.6x 0.5mm/2mrad | 1.6x 0.5mm/2mrad");
        let mut tables = Vec::new();
        for noise in [PoseNoise::default(), MOCAP] {
            for factor in [0.6, 1.6] {
                tables.push(h_errors(&object, factor, noise, 0..20, &checkpoints));
            }
        }
        for (j, n) in checkpoints.iter().enumerate() {
            let cells: Vec<String> = tables
                .iter()
                .map(|t| {
                    let (m, x) = mean_max(t, j);
                    format!("{:5.1}% / {:5.1}%", 100.0 * m, 100.0 * x)
                })
                .collect();
            println!("{n:6} | {}", cells.join(" | "));
        }
        // Noise-free: every seed within 10 % after 5 pushes, 4 % after 20.
        for t in &tables[..2] {
            assert!(
                mean_max(t, 3).1 < 0.10,
                "{name}: noise-free after 5 pushes {:?}",
                mean_max(t, 3)
            );
            assert!(
                mean_max(t, 5).1 < 0.04,
                "{name}: noise-free after 20 pushes {:?}",
                mean_max(t, 5)
            );
        }
        // With mocap noise: mean within 10 % after 20 pushes, every seed
        // within 20 % after 40.
        for t in &tables[2..] {
            assert!(
                mean_max(t, 5).0 < 0.10,
                "{name}: noisy after 20 pushes {:?}",
                mean_max(t, 5)
            );
            assert!(
                mean_max(t, 6).1 < 0.20,
                "{name}: noisy after 40 pushes {:?}",
                mean_max(t, 6)
            );
        }
    }
}

/// The estimate of `μ_c` after each checkpoint, and of `h`, for one seed.
fn mu_run(object: &Object, mu_true: f64, noise: PoseNoise, seed: u64, checkpoints: &[usize]) -> (Vec<f64>, f64, usize) {
    let n = *checkpoints.last().unwrap();
    let obs = observe_pushes(object, object, sim_config(None, mu_true, noise), seed, n, SLIDY);
    let mut e = ParamEstimator::new(object.limit_surface(), 0.6, EstimatorConfig::default()).unwrap();
    let mut mus = Vec::new();
    for (i, o) in obs.iter().enumerate() {
        e.observe(o);
        if checkpoints.contains(&(i + 1)) {
            mus.push(e.mu_c());
        }
    }
    (mus, e.h(), e.slides())
}

#[test]
fn mu_c_converges_from_sliding_pushes() {
    let object = Object::builtin("T").unwrap();
    let h0 = object.limit_surface().h;
    let checkpoints = [1, 3, 5, 10, 20, 40];
    println!("T: μ_c estimate from sliding pushes (nominal 0.6), mean |error| over 10 seeds");
    println!(
        "true μ_c | noise | {}",
        checkpoints.map(|c| format!("{c:>6}")).join(" ")
    );
    for mu_true in [0.0, 0.3, 0.9] {
        for (label, noise) in [("none", PoseNoise::default()), ("mocap", MOCAP)] {
            let runs: Vec<_> = (0..10)
                .map(|s| mu_run(&object, mu_true, noise, 100 + s, &checkpoints))
                .collect();
            let mean_err: Vec<f64> = (0..checkpoints.len())
                .map(|j| runs.iter().map(|r| (r.0[j] - mu_true).abs()).sum::<f64>() / runs.len() as f64)
                .collect();
            println!(
                "{mu_true:8.1} | {label:5} | {}",
                mean_err
                    .iter()
                    .map(|e| format!("{e:6.3}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            for r in &runs {
                assert!(r.2 >= 10, "only {} of 40 pushes slid", r.2);
                let last = *r.0.last().unwrap();
                if mu_true > 0.6 && label == "mocap" {
                    // Above the nominal, under mocap noise the slides are
                    // too small to detect: it must at least not move away.
                    assert!(last >= 0.59, "μ {mu_true} {label}: estimate {last}");
                } else {
                    // Within 20 % (or 0.05 absolute for the frictionless pusher).
                    let tol = (0.2 * mu_true).max(0.05);
                    assert!((last - mu_true).abs() < tol, "μ {mu_true} {label}: estimate {last}");
                }
                // h is estimated from the sliding pushes too, from the
                // force-free relation c × v = h² ω only (about a tenth of
                // the information of a sticking push), so more loosely.
                let tol = if label == "mocap" { 0.2 } else { 0.05 };
                assert!((r.1 / h0 - 1.0).abs() < tol, "μ {mu_true} {label}: h {} vs {h0}", r.1);
            }
        }
    }
}

#[test]
fn noise_only_observations_leave_the_nominal() {
    let object = Object::builtin("T").unwrap();
    let mut sim = Simulator::new(&object, sim_config(None, 0.6, MOCAP), 5).unwrap();
    let mut e = ParamEstimator::new(object.limit_surface(), 0.6, EstimatorConfig::default()).unwrap();
    let mut reasons = [0usize; 3];
    for k in 0..60 {
        let pp = object.push_points()[k % 6];
        let pose = Pose::new(0.0, 0.0, 0.1 * k as f64);
        sim.reset_at_push_point(&object, pose, pp.id).unwrap();
        // Back off 6 mm, then: stand still, move away, or move 4 mm towards
        // the object (not reaching it).
        let out = pose.vec_to_world(-pp.normal);
        sim.place_pusher(sim.pusher() + out * 0.006).unwrap();
        let d = match k % 3 {
            0 => out * 2e-4,
            1 => out * 0.005,
            _ => -out * 0.004,
        };
        let pose_before = sim.measured_pose();
        let pusher_before = sim.pusher();
        sim.step(d, 0.1).unwrap();
        assert_eq!(sim.pose(), pose, "the object must not have moved");
        let r = e.observe(&PushObservation {
            contact_body: pp.position - object.com(),
            normal_body: pp.normal,
            pose_before,
            pose_after: sim.measured_pose(),
            pusher_before,
            pusher_after: sim.pusher(),
            com_body: object.com(),
        });
        match r {
            Observed::Rejected(RejectReason::PusherStill { .. }) => reasons[0] += 1,
            Observed::Rejected(RejectReason::Separating) => reasons[1] += 1,
            Observed::Rejected(RejectReason::ObjectStill { .. }) => reasons[2] += 1,
            other => panic!("push {k}: {other:?}"),
        }
    }
    assert_eq!(reasons, [20, 20, 20]);
    assert_eq!(e.samples(), 0);
    assert_eq!(e.rejected(), 60);
    assert_eq!(e.h(), object.limit_surface().h);
    assert_eq!(e.mu_c(), 0.6);
}

#[test]
fn estimates_are_deterministic() {
    let object = Object::builtin("L").unwrap();
    let h0 = object.limit_surface().h;
    let run = |seed: u64| {
        let mut obs = observe_pushes(
            &object,
            &object,
            sim_config(Some(1.4 * h0), 0.4, MOCAP),
            seed,
            15,
            STICKY,
        );
        obs.extend(observe_pushes(
            &object,
            &object,
            sim_config(Some(1.4 * h0), 0.4, MOCAP),
            seed,
            15,
            SLIDY,
        ));
        let mut e = ParamEstimator::new(object.limit_surface(), 0.6, EstimatorConfig::default()).unwrap();
        let results: Vec<Observed> = obs.iter().map(|o| e.observe(o)).collect();
        (e.h().to_bits(), e.mu_c().to_bits(), e.h_std().to_bits(), results)
    };
    let (a, b) = (run(9), run(9));
    assert_eq!(a, b);
    assert_ne!(a.0, run(10).0, "a different noise seed must change the estimate");
}

#[test]
fn com_offset_is_identified_when_enabled() {
    let nominal = Object::builtin("T").unwrap();
    let offset = Vector2::new(0.004, -0.003);
    let mut spec = nominal.to_spec();
    let com = nominal.com() + offset;
    spec.com = Some([com.x, com.y]);
    let truth = Object::from_spec(&spec).unwrap();
    let h_true = truth.limit_surface().h;
    let config = EstimatorConfig {
        estimate_com: true,
        ..EstimatorConfig::default()
    };
    println!("T, CoM offset (4, -3) mm: |δ error| (mm), |h error| (%)");
    for (label, noise, n, tol_mm) in [("none", PoseNoise::default(), 30, 0.5), ("mocap", MOCAP, 120, 2.0)] {
        let obs = observe_pushes(&nominal, &truth, sim_config(None, 0.6, noise), 3, n, STICKY);
        let mut e = ParamEstimator::new(nominal.limit_surface(), 0.6, config).unwrap();
        let mut fixed = ParamEstimator::new(nominal.limit_surface(), 0.6, EstimatorConfig::default()).unwrap();
        for o in &obs {
            e.observe(o);
            fixed.observe(o);
        }
        let err = (e.com_offset() - offset).norm();
        println!(
            "{label}: {n} pushes, δ = ({:.2}, {:.2}) mm, error {:.2} mm, h error {:.1} % (without the CoM fit: {:.1} %)",
            1e3 * e.com_offset().x,
            1e3 * e.com_offset().y,
            1e3 * err,
            100.0 * (e.h() / h_true - 1.0).abs(),
            100.0 * (fixed.h() / h_true - 1.0).abs()
        );
        assert!(err < tol_mm * 1e-3, "{label}: δ error {err}");
        assert!((e.h() / h_true - 1.0).abs() < 0.1, "{label}: h {} vs {h_true}", e.h());
        assert_eq!(fixed.com_offset(), Vector2::zeros());
    }
    // The estimator's limit surface carries the estimate.
    let e = ParamEstimator::new(LimitSurface::with_h(0.05), 0.6, config).unwrap();
    assert_eq!(e.limit_surface().h, e.h());
}
