//! The simulator against the mechanics it claims: eq. 1 when sticking, the
//! motion cone's stick/slide boundary, separation, and Mason's voting
//! theorem for the sense of rotation.

use nalgebra::{Point2, Vector2};
use switchpush_core::motion_cone::ContactMode;
use switchpush_core::object::{ObjectSpec, PushPointsSpec};
use switchpush_core::sim::{PoseNoise, Randomization, SimConfig, Simulator, Workspace};
use switchpush_core::{MotionCone, Object, Pose};

/// A 100 x 60 mm box with its frame at its centre and push points given on
/// its bottom edge (y = -0.03) and right edge.
fn boxy(points: Vec<[f64; 2]>) -> Object {
    Object::from_spec(&ObjectSpec {
        name: "box".into(),
        polygon: vec![[-0.05, -0.03], [0.05, -0.03], [0.05, 0.03], [-0.05, 0.03]],
        com: None,
        h: None,
        pusher_radius: None,
        push_points: Some(PushPointsSpec::Given(points)),
    })
    .unwrap()
}

fn sim(object: &Object, mu_c: f64) -> Simulator {
    Simulator::new(
        object,
        SimConfig {
            mu_c,
            ..SimConfig::default()
        },
        7,
    )
    .unwrap()
}

/// Eq. 1 written out, independently of `LimitSurface::b_matrix`.
fn eq1(h: f64, c: Vector2<f64>, u: Vector2<f64>) -> [f64; 3] {
    let d = h * h + c.x * c.x + c.y * c.y;
    [
        ((h * h + c.x * c.x) * u.x + c.x * c.y * u.y) / d,
        ((h * h + c.y * c.y) * u.y + c.x * c.y * u.x) / d,
        (c.x * u.y - c.y * u.x) / d,
    ]
}

#[test]
fn push_through_com_along_normal_translates() {
    let obj = boxy(vec![[0.0, -0.03]]);
    let mut s = sim(&obj, 0.6);
    s.reset_at_push_point(&obj, Pose::new(0.01, -0.02, 0.4), 1).unwrap();
    let start = s.pose();
    let v = start.vec_to_world(Vector2::new(0.0, 0.05)); // along the inward normal
    let samples = s.push_constant(v, 1.0, 0.05).unwrap();
    let end = s.pose();
    assert!(
        (end.theta - start.theta).abs() < 1e-12,
        "rotated by {}",
        end.theta - start.theta
    );
    let moved = Vector2::new(end.x - start.x, end.y - start.y);
    assert!((moved - v).norm() < 1e-9, "moved {moved:?}, pushed {v:?}");
    assert!(samples.iter().skip(1).all(|x| x.mode == ContactMode::Stick));
}

/// Mason's voting theorem: the two friction-cone edges and the pushing
/// direction each vote for a sense of rotation by the side of the CoM their
/// line passes; the object turns the way of the majority.
fn votes(c: Vector2<f64>, n: Vector2<f64>, mu: f64, v: Vector2<f64>) -> f64 {
    let t = Vector2::new(-n.y, n.x);
    let sense = |d: Vector2<f64>| (c.x * d.y - c.y * d.x).signum();
    sense(n + t * mu) + sense(n - t * mu) + sense(v)
}

#[test]
fn off_centre_pushes_rotate_as_the_voting_theorem_says() {
    let mut checked = 0;
    for i in 0..9 {
        let x = -0.04 + 0.01 * i as f64;
        if x.abs() < 1e-9 {
            continue;
        }
        let obj = boxy(vec![[x, -0.03]]);
        for j in 0..13 {
            let a = -1.2 + 0.2 * j as f64; // direction off the normal (rad)
            let v_body = Vector2::new(-a.sin(), a.cos()) * 0.02;
            let mut s = sim(&obj, 0.4);
            s.reset_at_push_point(&obj, Pose::new(0.0, 0.0, 0.0), 1).unwrap();
            let c = Vector2::new(x, -0.03) - obj.com().coords;
            let vote = votes(c, Vector2::new(0.0, 1.0), 0.4, v_body);
            s.step(v_body * 0.01, 0.01).unwrap();
            let w = s.pose().theta;
            assert_eq!(w.signum(), vote.signum(), "x={x}, a={a}: turned {w}, votes {vote}");
            checked += 1;
        }
    }
    assert!(checked > 90);
}

#[test]
fn inside_the_motion_cone_sticks_and_follows_eq1_exactly() {
    let obj = boxy(vec![[0.025, -0.03]]);
    let h = obj.limit_surface().h;
    let c = Vector2::new(0.025, -0.03) - obj.com().coords;
    let cone = MotionCone::new(c, Vector2::new(0.0, 1.0), 0.6, obj.limit_surface());
    let (vp, vm) = cone.edges();
    let inside = (vp * 0.3 + vm * 0.7).normalize();
    // One tiny sub-step: the object's motion is eq. 1 to first order, with
    // the second-order SE(2) term far below the tolerance.
    let mut s = sim(&obj, 0.6);
    let pose0 = Pose::new(0.0, 0.0, 0.0);
    s.reset_at_push_point(&obj, pose0, 1).unwrap();
    let u = inside * 1e-6;
    let r = s.step(u, 1e-3).unwrap();
    assert_eq!(r.mode, ContactMode::Stick);
    let expect = eq1(h, c, u);
    let com0 = pose0.to_world(obj.com());
    let com1 = s.pose().to_world(obj.com());
    assert!((com1.x - com0.x - expect[0]).abs() < 1e-10);
    assert!((com1.y - com0.y - expect[1]).abs() < 1e-10);
    assert!((s.pose().theta - expect[2]).abs() < 1e-14);

    // A long sticking push: the disk does not slip, but as the object turns
    // the contact rolls along the edge by r·Δθ (a translating disk on a
    // rotating edge); with a point-like pusher it stays put.
    for radius in [0.012, 1e-4] {
        let config = SimConfig {
            pusher_radius: Some(radius),
            ..SimConfig::default()
        };
        let mut s = Simulator::new(&obj, config, 7).unwrap();
        s.reset_at_push_point(&obj, pose0, 1).unwrap();
        let contact_body = |s: &Simulator| s.pose().to_body(s.pusher());
        let before = contact_body(&s);
        let samples = s.push_constant(inside * 0.02, 1.0, 0.1).unwrap();
        assert!(
            samples.iter().skip(1).all(|x| x.mode == ContactMode::Stick),
            "{samples:?}"
        );
        let rolled = (contact_body(&s) - before).norm();
        let expect = radius * s.pose().theta.abs();
        assert!(s.pose().theta.abs() > 0.1, "the push turns the object");
        // Integration error of the straight sub-steps is ~2e-5 m over the push.
        assert!(
            (rolled - expect).abs() < 0.03 * expect + 2e-5,
            "r = {radius}: rolled {rolled}, r·Δθ = {expect}"
        );
    }
}

#[test]
fn outside_the_motion_cone_slides_along_the_edge() {
    let obj = boxy(vec![[0.025, -0.03]]);
    let c = Vector2::new(0.025, -0.03) - obj.com().coords;
    let cone = MotionCone::new(c, Vector2::new(0.0, 1.0), 0.6, obj.limit_surface());
    let (vp, _) = cone.edges();
    // Rotate the + edge further counter-clockwise: outside the cone.
    let a: f64 = 0.15;
    let out = Vector2::new(vp.x * a.cos() - vp.y * a.sin(), vp.x * a.sin() + vp.y * a.cos());
    let mut s = sim(&obj, 0.6);
    s.reset_at_push_point(&obj, Pose::default(), 1).unwrap();
    let before = s.pose().to_body(s.pusher());
    let r = s.step(out * 0.005, 0.1).unwrap();
    assert_eq!(r.mode, ContactMode::Slide);
    assert_eq!(r.substeps[0], 0, "no sub-step may stick");
    let after = s.pose().to_body(s.pusher());
    // The pusher slid along the bottom edge (towards -x, the + edge side),
    // staying in contact.
    assert!(after.x < before.x - 1e-4, "{before:?} -> {after:?}");
    assert!(s.gap().abs() < 1e-6);
    // The object moved as the + friction edge pushes it: its CoM velocity
    // direction is that edge's limit-surface image.
    let expect = obj.limit_surface().twist_from_force(c, Vector2::new(-0.6, 1.0));
    let w = s.pose().theta;
    assert_eq!(w.signum(), expect.z.signum());
}

#[test]
fn frictionless_pusher_slides_on_every_off_centre_push() {
    let obj = boxy(vec![[0.03, -0.03]]);
    for a in [-0.6f64, -0.2, 0.0, 0.2, 0.6] {
        let mut s = sim(&obj, 0.0);
        s.reset_at_push_point(&obj, Pose::default(), 1).unwrap();
        let r = s.step(Vector2::new(-a.sin(), a.cos()) * 0.002, 0.1).unwrap();
        assert_eq!(r.mode, ContactMode::Slide, "direction {a}");
        assert_eq!(r.substeps[0], 0);
    }
}

#[test]
fn moving_away_separates_and_leaves_the_object() {
    let obj = boxy(vec![[0.02, -0.03]]);
    let mut s = sim(&obj, 0.6);
    s.reset_at_push_point(&obj, Pose::new(0.05, 0.05, 1.0), 1).unwrap();
    let start = s.pose();
    let away = start.vec_to_world(Vector2::new(0.3, -1.0)) * 0.01;
    let r = s.step(away, 0.1).unwrap();
    assert_eq!(r.mode, ContactMode::Separate);
    assert_eq!(s.pose(), start);
    assert!(s.gap() > 0.005);
}

#[test]
fn approaching_pusher_starts_pushing_at_impact() {
    let obj = boxy(vec![[0.0, -0.03]]);
    let mut s = sim(&obj, 0.6);
    // Pusher 10 mm below the contact, moving 30 mm straight up.
    s.reset(Pose::default(), Point2::new(0.0, -0.03 - 0.012 - 0.01))
        .unwrap();
    let samples = s.push_constant(Vector2::new(0.0, 0.03), 1.0, 0.1).unwrap();
    assert!((s.pose().y - 0.02).abs() < 1e-9, "object moved {}", s.pose().y);
    assert_eq!(samples[1].mode, ContactMode::Separate);
    assert_eq!(samples.last().unwrap().mode, ContactMode::Stick);
}

#[test]
fn contact_never_penetrates_during_long_rotating_pushes() {
    for name in ["T", "L", "triangle", "trapezoid"] {
        let obj = Object::builtin(name).unwrap();
        for pp in obj.push_points() {
            let mut s = sim(&obj, 0.6);
            s.reset_at_push_point(&obj, Pose::new(0.0, 0.0, 0.3), pp.id).unwrap();
            let dir = s
                .pose()
                .vec_to_world(pp.normal + Vector2::new(-pp.normal.y, pp.normal.x) * 0.1);
            for _ in 0..50 {
                s.step(dir * 0.001, 0.02).unwrap();
                assert!(s.gap() > -1e-7, "{name} #{}: overlap {}", pp.id, -s.gap());
            }
            // The object moved: a pusher driving into it cannot pass through
            // (it may slide off a corner, so not necessarily all the way).
            assert!(s.pose().position().coords.norm() > 0.002, "{name} #{}", pp.id);
        }
    }
}

#[test]
fn workspace_flag() {
    let obj = boxy(vec![[0.0, -0.03]]);
    let config = SimConfig {
        workspace: Workspace {
            min: [-0.1, -0.1],
            max: [0.1, 0.1],
        },
        ..SimConfig::default()
    };
    let mut s = Simulator::new(&obj, config, 1).unwrap();
    s.reset_at_push_point(&obj, Pose::new(0.0, 0.08, 0.0), 1).unwrap();
    assert!(!s.out_of_workspace());
    s.push_constant(Vector2::new(0.0, 0.05), 1.0, 0.1).unwrap();
    assert!(s.out_of_workspace());
}

#[test]
fn randomisation_and_noise_are_seeded() {
    let obj = Object::builtin("T").unwrap();
    let config = SimConfig {
        noise: PoseNoise {
            sigma_xy: 0.001,
            sigma_theta: 0.01,
        },
        randomization: Randomization {
            mu_c: Some([0.3, 0.9]),
            h_scale: Some([0.8, 1.2]),
        },
        ..SimConfig::default()
    };
    let run = |seed: u64| {
        let mut s = Simulator::new(&obj, config, seed).unwrap();
        s.reset_at_push_point(&obj, Pose::default(), 1).unwrap();
        let samples = s.push_constant(Vector2::new(0.01, -0.04), 0.5, 0.05).unwrap();
        (s.mu_c(), s.limit_surface().h, samples)
    };
    let (mu1, h1, a) = run(11);
    let (mu1b, h1b, b) = run(11);
    assert_eq!((mu1, h1), (mu1b, h1b));
    assert_eq!(a, b);
    let mut mus = Vec::new();
    for seed in 0..50 {
        let s = Simulator::new(&obj, config, seed).unwrap();
        assert!((0.3..=0.9).contains(&s.mu_c()));
        let scale = s.limit_surface().h / obj.limit_surface().h;
        assert!((0.8..=1.2).contains(&scale));
        mus.push(s.mu_c());
    }
    let spread =
        mus.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - mus.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(spread > 0.4, "μ_c barely varies across seeds: {spread}");

    // Measured poses scatter around the true one with the configured σ.
    let mut s = Simulator::new(&obj, config, 3).unwrap();
    s.reset(Pose::new(0.1, -0.1, 0.5), Point2::new(1.0, 1.0)).unwrap();
    let n = 4000;
    let (mut sum, mut sq) = (0.0, 0.0);
    for _ in 0..n {
        let m = s.measured_pose();
        sum += m.x - 0.1;
        sq += (m.x - 0.1) * (m.x - 0.1);
    }
    let mean = sum / n as f64;
    let sd = (sq / n as f64 - mean * mean).sqrt();
    assert!(mean.abs() < 1e-4, "mean {mean}");
    assert!((sd - 0.001).abs() < 1e-4, "sd {sd}");
    assert_eq!(
        s.pose(),
        Pose::new(0.1, -0.1, 0.5),
        "measuring does not move the object"
    );
}
