//! The physics variations of the rapier world, each measured against the
//! nominal world in the direction it should change the physics (World and
//! CellLogic directly: no zenoh, no wall clock).

use std::f64::consts::PI;
use switchpush_cell::msg::{CellDescription, CommandMode, ProtocolVersion, PusherCommand, Workspace};
use switchpush_core::{Object, ObjectSpec};
use switchpush_gateway_sim::logic::CellLogic;
use switchpush_gateway_sim::{
    ARRIVAL_SPEED, ARRIVAL_TOLERANCE_M, FrictionField, PhysicsConfig, PhysicsVariation, PressureGradient, PusherDrive,
    Variation, World,
};

fn square() -> Object {
    let spec: ObjectSpec = serde_json::from_str(
        r#"{"name": "square", "polygon": [[-0.05, -0.05], [0.05, -0.05], [0.05, 0.05], [-0.05, 0.05]]}"#,
    )
    .unwrap();
    Object::from_spec(&spec).unwrap()
}

const FAR: [f64; 2] = [-0.28, -0.28];

fn with(variation: PhysicsVariation) -> PhysicsConfig {
    PhysicsConfig {
        variation,
        ..Default::default()
    }
}

/// Settles the object at `start`, pushes from `from` along `dir` by `dist`
/// at 0.05 m/s, lets everything come to rest; the final pose and world.
fn push(
    object: &Object,
    cfg: &PhysicsConfig,
    start: [f64; 3],
    from: [f64; 2],
    dir: [f64; 2],
    dist: f64,
) -> ([f64; 3], World) {
    let z = cfg.lowered_z();
    let mut w = World::new(object, cfg, start, FAR, false).unwrap();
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
    for _ in 0..400 {
        w.step();
    }
    (w.object_pose(), w)
}

/// A central +x push of the square (through its centre, from the left).
fn central_push(cfg: &PhysicsConfig) -> [f64; 3] {
    let r = cfg.pusher_radius;
    push(&square(), cfg, [0.0; 3], [-0.05 - r - 0.002, 0.0], [1.0, 0.0], 0.08).0
}

#[test]
fn a_com_offset_turns_a_central_push_the_predicted_way() {
    // The push line y = 0 passes below a CoM moved to +y: the moment
    // about the CoM is counter-clockwise, θ grows; mirrored for −y.
    let nominal = central_push(&PhysicsConfig::default());
    let up = central_push(&with(PhysicsVariation {
        com_offset: [0.0, 0.005],
        ..Default::default()
    }));
    let down = central_push(&with(PhysicsVariation {
        com_offset: [0.0, -0.005],
        ..Default::default()
    }));
    eprintln!(
        "θ nominal {:.4}, CoM +5 mm {:.4}, CoM −5 mm {:.4}",
        nominal[2], up[2], down[2]
    );
    assert!(nominal[2].abs() < 0.01, "nominal turned {}", nominal[2]);
    assert!(
        up[2] > nominal[2] + 0.03,
        "CoM +y: θ {} (nominal {})",
        up[2],
        nominal[2]
    );
    assert!(
        down[2] < nominal[2] - 0.03,
        "CoM −y: θ {} (nominal {})",
        down[2],
        nominal[2]
    );
    assert!(
        (up[2] + down[2]).abs() < 0.3 * up[2].abs(),
        "mirror images: {} vs {}",
        up[2],
        down[2]
    );
    // The offset is where the body's CoM is.
    let w = World::new(
        &square(),
        &with(PhysicsVariation {
            com_offset: [0.003, -0.004],
            ..Default::default()
        }),
        [0.0; 3],
        FAR,
        false,
    )
    .unwrap();
    assert_eq!(w.com(), [0.003, -0.004]);
}

#[test]
fn a_pressure_gradient_moves_the_centre_of_friction_and_turns_a_central_push() {
    let gradient = |direction: f64, strength: f64| {
        with(PhysicsVariation {
            pressure: Some(PressureGradient { direction, strength }),
            ..Default::default()
        })
    };
    // The centre of friction moves along ĝ by s/R · Var(centroids):
    // for the 0.1 m square on a 5 × 5 grid, Var = (a²/12)(1 − 1/25).
    let w = World::new(&square(), &gradient(PI / 2.0, 0.5), [0.0; 3], FAR, false).unwrap();
    assert_eq!(w.parts().len(), 25, "a 5 × 5 grid of 2 cm supports");
    let c = w.friction_centre();
    let predicted = 0.5 / (0.05f64 * 2f64.sqrt()) * (0.01 / 12.0) * (1.0 - 1.0 / 25.0);
    eprintln!("centre of friction {c:?}, predicted (0, {predicted:.5})");
    assert!(c[0].abs() < 1e-9, "{c:?}");
    assert!((c[1] - predicted).abs() < 0.02 * predicted, "{c:?} vs {predicted}");
    let mean: f64 = w.part_weights().iter().sum::<f64>() / 25.0;
    assert!((mean - 1.0).abs() < 1e-9, "equal areas: mean weight {mean}");

    // Split but uniform: a central push still translates.
    let uniform = central_push(&gradient(0.0, 0.0));
    // Friction concentrated towards +y: its resultant acts above the
    // push line, so the object turns counter-clockwise; towards −y,
    // clockwise.
    let up = central_push(&gradient(PI / 2.0, 0.8));
    let down = central_push(&gradient(-PI / 2.0, 0.8));
    eprintln!(
        "θ split uniform {:.4}, gradient +y {:.4}, −y {:.4}",
        uniform[2], up[2], down[2]
    );
    assert!(uniform[2].abs() < 0.01, "uniform split support turned {}", uniform[2]);
    assert!(up[2] > uniform[2] + 0.03, "gradient +y: θ {}", up[2]);
    assert!(down[2] < uniform[2] - 0.03, "gradient −y: θ {}", down[2]);
    // A gradient along the push changes no moment: it barely turns.
    let along = central_push(&gradient(0.0, 0.8));
    assert!(along[2].abs() < 0.3 * up[2].abs(), "gradient along x: θ {}", along[2]);
}

/// Puts the square at rest at (x, y), gives it `v` along +y and returns
/// how far it slides.
fn slide(cfg: &PhysicsConfig, x: f64, v: f64) -> f64 {
    let mut w = World::new(&square(), cfg, [x, 0.0, 0.0], FAR, false).unwrap();
    for _ in 0..100 {
        w.step();
    }
    let p0 = w.object_pose();
    w.set_object_velocity([0.0, v, 0.0]);
    for _ in 0..480 {
        w.step();
    }
    let p1 = w.object_pose();
    assert!(w.object_velocity().0 < 1e-3, "still sliding");
    (p1[0] - p0[0]).hypot(p1[1] - p0[1])
}

#[test]
fn table_friction_that_varies_over_the_table_changes_the_slide_distance() {
    let g = 9.81;
    let v = 0.3;
    // Nominal: d = v² / (2 μ g) with μ_table = 0.3 (the unsplit prism
    // rests on its corners and slides ~14 % farther).
    let nominal = slide(&PhysicsConfig::default(), 0.1, v);
    let expect = |mu: f64| v * v / (2.0 * mu * g);
    eprintln!(
        "nominal slide {:.2} mm (Coulomb {:.2} mm)",
        nominal * 1e3,
        expect(0.3) * 1e3
    );
    assert!(
        (nominal - expect(0.3)).abs() < 0.2 * expect(0.3),
        "nominal slide {nominal}"
    );
    // μ(x) = 0.3 (1 + 0.5 sin(2π x / 0.4)): 0.45 at x = 0.1, 0.15 at x = −0.1,
    // constant along the slide (+y).
    let field = with(PhysicsVariation {
        friction_field: Some(FrictionField {
            amplitude: 0.5,
            wavelength: 0.4,
            direction: 0.0,
            phase: 0.0,
        }),
        ..Default::default()
    });
    let w = World::new(&square(), &field, [0.0; 3], FAR, false).unwrap();
    assert!((w.table_friction_at(0.1, 0.3) - 0.45).abs() < 1e-12);
    let sticky = slide(&field, 0.1, v);
    let slippery = slide(&field, -0.1, v);
    eprintln!(
        "slide at μ 0.45: {:.2} mm (Coulomb {:.2}), at μ 0.15: {:.2} mm (Coulomb {:.2})",
        sticky * 1e3,
        expect(0.45) * 1e3,
        slippery * 1e3,
        expect(0.15) * 1e3
    );
    assert!((sticky - expect(0.45)).abs() < 0.15 * expect(0.45), "μ 0.45: {sticky}");
    assert!(
        (slippery - expect(0.15)).abs() < 0.15 * expect(0.15),
        "μ 0.15: {slippery}"
    );
    assert!(slippery > 2.5 * sticky, "{slippery} vs {sticky}");
}

/// Pushes the square's left face at its centre along `angle` from +x by
/// 0.06 m; returns (object pose, how far the contact slid along the face
/// in {B}).
fn oblique_push(mu_pusher: f64, angle: f64) -> ([f64; 3], f64) {
    let cfg = PhysicsConfig {
        mu_pusher,
        ..Default::default()
    };
    let r = cfg.pusher_radius;
    let from = [-0.05 - r - 0.001, 0.0];
    let (pose, w) = push(&square(), &cfg, [0.0; 3], from, [angle.cos(), angle.sin()], 0.06);
    // The pusher centre in {B}: its y is where along the face it touched.
    let p = w.pusher_position();
    let (s, c) = pose[2].sin_cos();
    let (dx, dy) = (p[0] - pose[0], p[1] - pose[1]);
    let yb = -s * dx + c * dy;
    (pose, yb)
}

#[test]
fn a_frictionless_pusher_slides_along_the_edge_of_an_oblique_push() {
    let angle = 15f64.to_radians();
    let (stick, stick_slide) = oblique_push(0.9, angle);
    let (slip, slip_slide) = oblique_push(0.0, angle);
    eprintln!(
        "μ_c 0.9: object {stick:?}, contact slid {:.2} mm; μ_c 0: object {slip:?}, slid {:.2} mm",
        stick_slide * 1e3,
        slip_slide * 1e3
    );
    // With friction the contact sticks and the object goes along the push.
    assert!(stick_slide.abs() < 0.004, "μ_c 0.9: slid {stick_slide}");
    // Without, no tangential force: the pusher slides up the face (its
    // own y travel is 0.06 sin 15° = 15.5 mm, less what the object's
    // clockwise turn takes back) ...
    assert!(slip_slide > 0.006, "μ_c 0: slid only {slip_slide}");
    assert!(slip_slide > stick_slide + 0.006, "{slip_slide} vs {stick_slide}");
    // ... and the object does not go its way.
    assert!(stick[1] > 0.004, "sticking: y {}", stick[1]);
    assert!(
        slip[1] < 0.5 * stick[1],
        "y: frictionless {} vs sticking {}",
        slip[1],
        stick[1]
    );
    // The preset.
    let v = Variation::draw(5).frictionless();
    assert_eq!(v.mu_pusher, 0.0);
}

fn desc(can_lift: bool) -> CellDescription {
    CellDescription {
        protocol_version: ProtocolVersion::ProtocolVersion1 as i32,
        cell_id: "t".into(),
        workspace: Some(Workspace {
            x_min: -0.3,
            x_max: 0.3,
            y_min: -0.3,
            y_max: 0.3,
        }),
        pusher_radius: 0.012,
        can_lift,
        mocap_rate_hz: 120.0,
        max_speed: 0.1,
        command_timeout_s: 0.3,
        object: "T".into(),
        simulated: true,
        heartbeat_period_s: 0.02,
        claim_ttl_s: 0.0,
    }
}

fn cmd(seq: u64, mode: CommandMode, x: f64, y: f64, speed: f64) -> PusherCommand {
    PusherCommand {
        seq,
        mode: mode as i32,
        x,
        y,
        speed,
        controller: "c".into(),
        stamp: 0.0,
    }
}

/// A world without an object in the way and the logic of a planar cell.
fn pusher_rig(drive: PusherDrive) -> (World, CellLogic, PhysicsConfig) {
    let cfg = with(PhysicsVariation {
        drive,
        ..Default::default()
    });
    let w = World::new(&square(), &cfg, [0.2, 0.2, 0.0], [-0.2, -0.2], false).unwrap();
    let logic = CellLogic::new(&desc(false), cfg.lowered_z(), cfg.lifted_z(), cfg.lift_speed);
    (w, logic, cfg)
}

fn accept(w: &mut World, l: &mut CellLogic, c: &PusherCommand) {
    let was = l.moving();
    let v = l.on_command(c, w.time(), w.pusher_position());
    assert_eq!(v, switchpush_gateway_sim::logic::Verdict::Accepted);
    w.command_accepted(c, was);
}

#[test]
fn a_pd_pusher_lags_by_kv_over_kp_times_v_and_completes_on_its_actual_position() {
    let (kp, kv) = (400.0, 40.0);
    let v = 0.05;
    let target = [0.0, -0.2];
    let mut finish = [0.0; 2];
    for (k, drive) in [PusherDrive::Kinematic, PusherDrive::Pd { kp, kv }]
        .into_iter()
        .enumerate()
    {
        let (mut w, mut l, _) = pusher_rig(drive);
        accept(&mut w, &mut l, &cmd(1, CommandMode::MoveTo, target[0], target[1], v));
        let mut lags = Vec::new();
        let mut steps = 0u64;
        while l.moving() {
            // Keepalives every 0.1 s, as the controller sends them: the
            // same target, a new seq. They must not reset the reference.
            if steps > 0 && steps.is_multiple_of(48) {
                accept(
                    &mut w,
                    &mut l,
                    &cmd(2 + steps / 48, CommandMode::MoveTo, target[0], target[1], v),
                );
            }
            w.step_with(&mut l);
            steps += 1;
            assert!(steps < 10_000, "never completed");
            let t = w.time();
            if (1.0..3.0).contains(&t) {
                lags.push(w.pusher_reference()[0] - w.pusher_position()[0]);
            }
        }
        let p = w.pusher_position();
        let speed = w.pusher_velocity()[0].hypot(w.pusher_velocity()[1]);
        assert!(
            (p[0] - target[0]).hypot(p[1] - target[1]) <= ARRIVAL_TOLERANCE_M && speed < ARRIVAL_SPEED,
            "{drive:?}: completed at {p:?}, {speed} m/s"
        );
        finish[k] = w.time();
        let mean = lags.iter().sum::<f64>() / lags.len() as f64;
        let spread = lags.iter().map(|x| (x - mean).abs()).fold(0.0, f64::max);
        let predicted = drive.lag_time() * v;
        eprintln!(
            "{drive:?}: steady lag {:.3} mm (predicted {:.3}), ±{:.4} mm, completed at {:.3} s",
            mean * 1e3,
            predicted * 1e3,
            spread * 1e3,
            finish[k]
        );
        assert!(
            (mean - predicted).abs() <= 0.03 * predicted + 1e-6,
            "lag {mean} vs {predicted}"
        );
        assert!(
            spread < 0.05 * predicted + 1e-6,
            "the lag varies by {spread}: keepalives reset it?"
        );
    }
    // The straight line takes 0.2 / 0.05 = 4 s; the PD one completes about
    // one lag time later.
    assert!((finish[0] - 4.0).abs() < 0.01, "kinematic {}", finish[0]);
    assert!(
        finish[1] > finish[0] + 0.05 && finish[1] < finish[0] + 0.5,
        "PD {}",
        finish[1]
    );
}

#[test]
fn a_pd_pusher_starts_new_lines_where_it_is_and_brakes_on_halt() {
    let (mut w, mut l, _) = pusher_rig(PusherDrive::pd_from(20.0, 1.0));
    accept(&mut w, &mut l, &cmd(1, CommandMode::MoveTo, 0.0, -0.2, 0.05));
    for _ in 0..480 {
        w.step_with(&mut l);
    }
    // A new target: the line starts from the actual pusher.
    let before = w.pusher_position();
    accept(&mut w, &mut l, &cmd(2, CommandMode::MoveTo, 0.0, 0.0, 0.05));
    let r = w.pusher_reference();
    assert_eq!([r[0], r[1]], [before[0], before[1]]);
    for _ in 0..480 {
        w.step_with(&mut l);
    }
    // HALT: the reference stops where the pusher is; it comes to rest
    // within a few mm (v·kv/kp = 5 mm is the PD's own scale).
    let at_halt = w.pusher_position();
    accept(&mut w, &mut l, &cmd(3, CommandMode::Halt, 0.0, 0.0, 0.0));
    for _ in 0..480 {
        w.step_with(&mut l);
    }
    // `moving` is false once the pusher is still (docs/cell-protocol.md).
    assert!(!l.moving());
    let rest = w.pusher_position();
    let coast = (rest[0] - at_halt[0]).hypot(rest[1] - at_halt[1]);
    eprintln!("coasted {:.2} mm after HALT", coast * 1e3);
    // (Had the reference stayed 5 mm ahead, it would have gone there.)
    assert!(coast < 0.001, "coasted {coast} m");
    assert!(w.pusher_velocity()[0].hypot(w.pusher_velocity()[1]) < 1e-4);
}

#[test]
fn every_object_stays_put_under_drawn_variations() {
    for seed in 0..3u64 {
        let v = Variation::draw(seed);
        let mut cfg = PhysicsConfig::default();
        let mut mocap = switchpush_gateway_sim::MocapConfig::default();
        v.apply(&mut cfg, &mut mocap);
        for o in Object::builtins() {
            let start = [0.1, -0.05, 2.5];
            let mut w = World::new(&o, &cfg, start, FAR, false).unwrap();
            assert!(w.parts().len() > 2, "{}: split support", o.name());
            for _ in 0..240 {
                w.step();
            }
            let p = w.object_pose();
            let moved = (p[0] - start[0]).hypot(p[1] - start[1]);
            assert!(moved < 1e-4, "{} seed {seed}: drifted {moved} m", o.name());
            assert!((p[2] - start[2]).abs() < 1e-3, "{} seed {seed}: turned", o.name());
            assert_eq!(w.parts_on_table().iter().filter(|t| **t).count(), w.parts().len());
        }
    }
}

/// With a split support (pressure gradient or friction field) the pusher
/// meets the footprint's own convex pieces, not the grid cells: pressed on
/// the seams between cells it does not sink in (it used to, 0.6–0.7 mm in
/// a 4 cm push and, live, 12 mm: embedded, it carried the T along a planar
/// relocation), and it stays as shallow as on the nominal cell.
#[test]
fn a_split_support_does_not_let_the_pusher_sink_into_the_object() {
    let t = Object::builtin("T").unwrap();
    let deepest = |variation: PhysicsVariation| {
        let cfg = with(variation);
        let (r, z) = (cfg.pusher_radius, cfg.lowered_z());
        let mut w = World::new(&t, &cfg, [0.0; 3], FAR, false).unwrap();
        for _ in 0..200 {
            w.step();
        }
        // T point 4 (Table 1: (0.064, -0.037)), pushed 4 cm along -x.
        let rest = w.object_pose();
        w.reset(rest, [0.064 + r + 0.005, -0.037, z]);
        let mut deepest: f64 = 0.0;
        let mut n = 0;
        while !w.drive([0.064 + r - 0.04, -0.037, z], 0.02) {
            let (p, q) = (w.object_pose(), w.pusher_position());
            let body = switchpush_core::Pose::new(p[0], p[1], p[2]).to_body(nalgebra::Point2::new(q[0], q[1]));
            deepest = deepest.max(r - t.polygon().signed_distance(body));
            n += 1;
            assert!(n < 100_000, "the pusher never arrived");
        }
        deepest
    };
    let nominal = deepest(PhysicsVariation::default());
    for direction in [0.0, PI / 2.0] {
        let split = deepest(PhysicsVariation {
            pressure: Some(PressureGradient {
                strength: 0.5,
                direction,
            }),
            ..Default::default()
        });
        assert!(
            split < 0.0002 && split < nominal + 0.0001,
            "pressure towards {direction}: the pusher sank {:.3} mm into the object (nominal {:.3} mm)",
            split * 1e3,
            nominal * 1e3
        );
    }
}
