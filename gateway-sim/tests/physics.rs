//! The rapier world of the simulated cell, stepped as fast as it goes (no
//! zenoh, no wall clock).

use switchpush_core::{Object, ObjectSpec};
use switchpush_gateway_sim::{PhysicsConfig, World};

fn square() -> Object {
    let spec: ObjectSpec = serde_json::from_str(
        r#"{"name": "square", "polygon": [[-0.05, -0.05], [0.05, -0.05], [0.05, 0.05], [-0.05, 0.05]]}"#,
    )
    .unwrap();
    Object::from_spec(&spec).unwrap()
}

const FAR: [f64; 2] = [-0.28, -0.28];

/// Settles `object` at the origin, then pushes from `from` (pusher centre)
/// by `dist` along the unit vector `dir` at 0.05 m/s and lets it come to
/// rest. Returns the final pose.
fn push(object: &Object, from: [f64; 2], dir: [f64; 2], dist: f64) -> ([f64; 3], World) {
    let cfg = PhysicsConfig::default();
    let z = cfg.lowered_z();
    let mut w = World::new(object, &cfg, [0.0, 0.0, 0.0], FAR, false).unwrap();
    for _ in 0..100 {
        w.step();
    }
    let rest = w.object_pose();
    w.reset(rest, [from[0], from[1], z]);
    let target = [from[0] + dir[0] * dist, from[1] + dir[1] * dist, z];
    let mut n = 0;
    while !w.drive(target, 0.05) {
        n += 1;
        assert!(n < 100_000, "the pusher never arrived");
    }
    for _ in 0..200 {
        w.step();
    }
    (w.object_pose(), w)
}

#[test]
fn pushing_a_square_through_its_com_translates_it() {
    let r = PhysicsConfig::default().pusher_radius;
    // From the left, 2 mm clear, 0.1 m to the right: the object moves
    // 0.098 m.
    let (p, _) = push(&square(), [-0.05 - r - 0.002, 0.0], [1.0, 0.0], 0.1);
    assert!((p[0] - 0.098).abs() < 0.002, "x {}", p[0]);
    assert!(p[1].abs() < 0.001, "y {}", p[1]);
    assert!(p[2].abs() < 0.01, "θ {}", p[2]);
}

#[test]
fn pushing_the_t_through_its_com_translates_it() {
    let t = Object::builtin("T").unwrap();
    let r = PhysicsConfig::default().pusher_radius;
    let (lo, _) = t.polygon().bounds();
    // Up through the CoM from under the crossbar.
    let (p, _) = push(&t, [t.com().x, lo.y - r - 0.002], [0.0, 1.0], 0.1);
    assert!((p[1] - 0.098).abs() < 0.002, "y {}", p[1]);
    assert!(p[0].abs() < 0.002, "x {}", p[0]);
    assert!(p[2].abs() < 0.02, "θ {}", p[2]);
}

#[test]
fn pushing_off_centre_rotates_the_expected_way() {
    let r = PhysicsConfig::default().pusher_radius;
    // Pushing +x above the CoM makes a clockwise moment (θ decreases),
    // below it a counter-clockwise one.
    let (above, _) = push(&square(), [-0.05 - r - 0.002, 0.025], [1.0, 0.0], 0.06);
    let (below, _) = push(&square(), [-0.05 - r - 0.002, -0.025], [1.0, 0.0], 0.06);
    assert!(above[2] < -0.1, "above: θ {}", above[2]);
    assert!(below[2] > 0.1, "below: θ {}", below[2]);
    assert!(
        (above[2] + below[2]).abs() < 0.02,
        "mirror images: {} vs {}",
        above[2],
        below[2]
    );
    assert!(
        above[0] > 0.01 && below[0] > 0.01,
        "both moved forward: {above:?} {below:?}"
    );
}

#[test]
fn an_untouched_object_stays_put() {
    let cfg = PhysicsConfig::default();
    let mut objects = Object::builtins();
    objects.push(square());
    for o in objects {
        let start = [0.1, -0.05, 2.5];
        let mut w = World::new(&o, &cfg, start, FAR, false).unwrap();
        let mut worst: f64 = 0.0;
        let mut worst_theta: f64 = 0.0;
        let steps = (1.0 / cfg.dt).round() as usize;
        for _ in 0..steps {
            w.step();
            let p = w.object_pose();
            worst = worst.max((p[0] - start[0]).hypot(p[1] - start[1]));
            worst_theta = worst_theta.max((p[2] - start[2]).abs());
        }
        assert!(worst < 1e-4, "{}: drifted {worst} m in 1 s", o.name());
        assert!(worst_theta < 1e-3, "{}: turned {worst_theta} rad in 1 s", o.name());
        assert!(w.object_z().abs() < 5e-4, "{}: z {}", o.name(), w.object_z());
    }
}

#[test]
fn a_lifted_pusher_passes_over_the_object() {
    let cfg = PhysicsConfig::default();
    let t = Object::builtin("T").unwrap();
    let start = [0.0, 0.0, 0.3];
    let mut w = World::new(&t, &cfg, start, [-0.15, 0.0], true).unwrap();
    assert_eq!(w.pusher_position()[2], cfg.lifted_z());
    let mut n = 0;
    // Across the object and back, lifted.
    for target in [[0.15, 0.0, cfg.lifted_z()], [-0.15, 0.01, cfg.lifted_z()]] {
        while !w.drive(target, 0.1) {
            n += 1;
            assert!(n < 100_000);
            assert!(!w.pusher_touching(), "touching at {:?}", w.pusher_position());
        }
    }
    let p = w.object_pose();
    assert!((p[0] - start[0]).hypot(p[1] - start[1]) < 1e-4, "moved to {p:?}");
    assert!((p[2] - start[2]).abs() < 1e-3);
    // The same path lowered does move it: the test is not vacuous.
    w.reset(p, [-0.15, 0.0, cfg.lowered_z()]);
    while !w.drive([0.0, 0.0, cfg.lowered_z()], 0.1) {}
    let q = w.object_pose();
    assert!((q[0] - p[0]).abs() > 0.01, "the lowered pusher should push: {q:?}");
}

#[test]
fn non_convex_objects_get_contacts_on_every_part() {
    let cfg = PhysicsConfig::default();
    let r = cfg.pusher_radius;
    for name in ["T", "L"] {
        let o = Object::builtin(name).unwrap();
        let probe = World::new(&o, &cfg, [0.0; 3], FAR, false).unwrap();
        let parts = probe.parts().to_vec();
        assert_eq!(parts.len(), 2, "{name}: {parts:?}");
        // Every part carries weight.
        let mut w = probe;
        for _ in 0..50 {
            w.step();
        }
        assert_eq!(w.parts_on_table(), vec![true; parts.len()], "{name}: table contacts");
        // Every part stops the pusher: push 1 cm into the middle of its
        // longest edge on the object's boundary.
        for (k, part) in parts.iter().enumerate() {
            let n = part.len();
            let (a, b) = (0..n)
                .map(|i| (part[i], part[(i + 1) % n]))
                .filter(|(a, b)| {
                    let m = nalgebra::Point2::new((a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0);
                    o.polygon().boundary_distance(m) < 1e-9
                })
                .max_by(|x, y| {
                    let l = |(a, b): &([f64; 2], [f64; 2])| (b[0] - a[0]).hypot(b[1] - a[1]);
                    l(x).total_cmp(&l(y))
                })
                .expect("a part has a boundary edge");
            let len = (b[0] - a[0]).hypot(b[1] - a[1]);
            let out = [(b[1] - a[1]) / len, -(b[0] - a[0]) / len];
            let m = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            let from = [m[0] + out[0] * (r + 0.002), m[1] + out[1] * (r + 0.002)];
            let mut w = World::new(&o, &cfg, [0.0; 3], from, false).unwrap();
            let target = [
                m[0] + out[0] * (r - 0.010),
                m[1] + out[1] * (r - 0.010),
                cfg.lowered_z(),
            ];
            let mut touched = false;
            let mut steps = 0;
            while !w.drive(target, 0.05) {
                touched |= w.parts_touching_pusher()[k];
                steps += 1;
                assert!(steps < 10_000);
            }
            let p = w.object_pose();
            assert!(touched, "{name}: part {k} never touched");
            assert!(
                p[0].hypot(p[1]) > 0.005,
                "{name}: part {k} pushed 1 cm, object moved to {p:?}"
            );
        }
    }
}

#[test]
fn contact_is_reported_only_when_touching() {
    let cfg = PhysicsConfig::default();
    let r = cfg.pusher_radius;
    let z = cfg.lowered_z();
    // 2 mm clear of the left side: inside rapier's speculative margin, not touching.
    let mut w = World::new(&square(), &cfg, [0.0; 3], [-0.05 - r - 0.002, 0.0], false).unwrap();
    for _ in 0..20 {
        w.step();
        assert!(!w.pusher_touching());
    }
    let mut touched_at = None;
    while !w.drive([-0.05 - r + 0.003, 0.0, z], 0.01) {
        if touched_at.is_none() && w.pusher_touching() {
            touched_at = Some(w.pusher_position()[0]);
        }
    }
    let x = touched_at.expect("never touched");
    // Contact within a step or two (0.2 mm at 0.01 m/s... 21 µm per step) of the side.
    assert!((x - (-0.05 - r)).abs() < 2e-4, "touched at x = {x}");
    assert!(w.pusher_touching());
}

#[test]
fn bad_settings_name_the_field() {
    let bad = PhysicsConfig {
        mass: -1.0,
        ..Default::default()
    };
    let e = World::new(&square(), &bad, [0.0; 3], FAR, false)
        .err()
        .unwrap()
        .to_string();
    assert!(e.starts_with("physics.mass:"), "{e}");
    let bad = PhysicsConfig {
        mu_table: f64::NAN,
        ..Default::default()
    };
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.starts_with("physics.mu_table:"), "{e}");
}
