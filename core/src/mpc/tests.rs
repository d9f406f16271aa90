//! Tests of the MPC controller. Every check that solves runs both solvers
//! where it can ([`MpcController::cross_check`]) and compares them.

use super::*;
use crate::mcr::McrParams;
use nalgebra::Point2;

/// A contact on the left face of a box-like object: c = (−0.05, cy),
/// inward normal +x.
fn controller(config: MpcConfig, cy: f64) -> MpcController {
    MpcController::new(
        config,
        Vector2::new(-0.05, cy),
        Vector2::new(1.0, 0.0),
        LimitSurface::with_h(0.04),
    )
    .unwrap()
}

fn round(start: [f64; 3], target: [f64; 3]) -> Mcr {
    Mcr::for_round(
        Point2::new(start[0], start[1]),
        Point2::new(target[0], target[1]),
        &McrParams::default(),
    )
}

/// The default configuration with clarabel solved to 10⁻⁹, so that its
/// answer is the reference a 10⁻⁶ comparison of the exact fast path needs
/// (at the default 10⁻⁶ clarabel's first input is a few 10⁻⁶ m off).
fn checked() -> MpcConfig {
    MpcConfig {
        tol: 1e-9,
        ..MpcConfig::default()
    }
}

/// Solves with both solvers through [`MpcController::cross_check`], checks
/// that they agree whenever the fast path answers (eq. 8's cost within
/// 10⁻⁶ relative, the first input within 10⁻⁶ m, the fast plan inside the
/// box and the sticking cone), and returns what `solve` would have.
fn solve_both(mpc: &mut MpcController, com: [f64; 3], target: [f64; 3], mcr: &Mcr) -> MpcSolution {
    let check = mpc.cross_check(com, target, mcr).unwrap();
    match check.fast {
        Ok(fast) => {
            let (jf, jc) = (check.fast_cost.unwrap(), check.clarabel_cost);
            assert!(
                (jf - jc).abs() <= 1e-6 * jc.abs().max(1.0),
                "costs differ: fast {jf}, clarabel {jc} (from {com:?})"
            );
            let du = (fast.u[0] - check.clarabel.u[0]).norm();
            assert!(
                du <= 1e-6,
                "first inputs differ by {du} m: {:?} vs {:?}",
                fast.u[0],
                check.clarabel.u[0]
            );
            assert_eq!(fast.solver, MpcSolver::ActiveSet);
            assert!(fast.mcr_slack <= 1e-9, "the fast path answered outside the MCR");
            fast
        }
        Err(why) => {
            // The fast path hands over only when eq. 10's optimum leaves the
            // region, which clarabel's solution confirms.
            assert!(
                matches!(why, FastFailure::SlackNeeded { .. } | FastFailure::McrUnreachable),
                "fast path failed: {why}"
            );
            assert!(
                check.clarabel.mcr_slack > 1e-7,
                "the fast path handed over ({why}) but clarabel keeps the plan inside (slack {})",
                check.clarabel.mcr_slack
            );
            check.clarabel
        }
    }
}

#[test]
fn pushes_along_normal_at_full_speed_when_far() {
    for theta in [0.0, std::f64::consts::FRAC_PI_2, -2.5] {
        let mut mpc = controller(checked(), 0.0);
        // Behind the target along the world direction of n.
        let dir = Vector2::new(theta.cos(), theta.sin());
        let p = -dir * 0.2;
        let com = [p.x, p.y, theta];
        let target = [0.0, 0.0, theta];
        let sol = solve_both(&mut mpc, com, target, &round(com, target));
        let u0 = sol.u[0];
        assert!((u0.x - 0.01).abs() < 1e-6, "u0 = {u0:?}");
        assert!(u0.y.abs() < 1e-6, "u0 = {u0:?}");
        assert_eq!(sol.u.len(), 10);
        assert_eq!(sol.predicted.len(), 11);
        assert!(sol.mcr_slack < 1e-6);
    }
}

#[test]
fn inputs_satisfy_box_and_sticking() {
    for sticking in [StickingConstraint::MotionCone, StickingConstraint::FrictionCone] {
        for (cy, mu) in [(0.0, 0.6), (0.03, 0.6), (-0.04, 0.2), (0.02, 1.5)] {
            let config = MpcConfig {
                sticking,
                mu_c: mu,
                ..checked()
            };
            let c = Vector2::new(-0.05, cy);
            let n = Vector2::new(1.0, 0.0);
            let ls = LimitSurface::with_h(0.04);
            let cone = MotionCone::new(c, n, mu, ls);
            let mut mpc = MpcController::new(config, c, n, ls).unwrap();
            for k in 0..8 {
                let a = k as f64 * 0.8;
                let com = [0.12 * a.cos(), 0.12 * a.sin(), 0.3 * k as f64 - 1.0];
                let target = [0.0, 0.0, 0.0];
                let sol = solve_both(&mut mpc, com, target, &round(com, target));
                for u in &sol.u {
                    assert!(u.x.abs() <= 0.01 + 1e-12 && u.y.abs() <= 0.01 + 1e-12);
                    if u.norm() < 1e-7 {
                        continue;
                    }
                    match sticking {
                        StickingConstraint::MotionCone => {
                            assert!(cone.contains(*u, 1e-5), "{u:?} outside the motion cone");
                        }
                        StickingConstraint::FrictionCone => {
                            // Eq. 9, row by row, with a tolerance relative to |u|.
                            let (t, n) = (cone.t(), cone.n);
                            assert!((-n * mu + t).dot(u) <= 1e-5 * u.norm(), "{u:?} outside eq. 9");
                            assert!((-n * mu - t).dot(u) <= 1e-5 * u.norm(), "{u:?} outside eq. 9");
                        }
                    }
                }
            }
        }
    }
}

#[test]
#[allow(clippy::needless_range_loop)]
fn predictions_follow_the_linearised_model() {
    let mut mpc = controller(checked(), 0.02);
    let mut com = [-0.1, 0.05, 0.4];
    let target = [0.0, 0.0, 0.0];
    let mcr = round(com, target);
    for _ in 0..3 {
        let sol = solve_both(&mut mpc, com, target, &mcr);
        let b = mpc.b_matrix();
        let th = mpc.linearisation_angles().to_vec();
        assert_eq!(th[0], com[2]);
        assert_eq!(sol.predicted[0], [com[0], com[1], wrap_angle(com[2])]);
        let mut theta = com[2]; // unwrapped θ_j of the rollout
        for j in 0..10 {
            let (p, q) = (sol.predicted[j], sol.predicted[j + 1]);
            let d = b * sol.u[j];
            // x_{j+1} = x_j + R(θ̄_j) B_xy u_j + J_j (θ_j − θ̄_j).
            let jac = mpc.jac[j] * (theta - th[j]);
            let r = nalgebra::Rotation2::new(th[j]) * Vector2::new(d.x, d.y) + jac;
            assert!((q[0] - p[0] - r.x).abs() < 1e-15);
            assert!((q[1] - p[1] - r.y).abs() < 1e-15);
            theta += d.z;
            assert!(wrap_angle(q[2] - p[2] - d.z).abs() < 1e-15);
            // clarabel's own state variables agree with the rollout of
            // the plan (the fast path's, within their agreement).
            let xs = mpc.sparse.as_ref().unwrap().state(j + 1);
            assert!((xs[0] - q[0]).abs() < 1e-6 && (xs[1] - q[1]).abs() < 1e-6);
            assert!(wrap_angle(xs[2] - q[2]).abs() < 1e-6);
        }
        // The next solve linearises around this plan, shifted by one
        // step and re-integrated from the new measured angle.
        com = sol.predicted[1];
        let sol2 = solve_both(&mut mpc, com, target, &mcr);
        let th2 = mpc.linearisation_angles();
        assert_eq!(th2[0], com[2]);
        for i in 1..10 {
            let dth = b[(2, 0)] * sol.u[i].x + b[(2, 1)] * sol.u[i].y;
            assert!((th2[i] - th2[i - 1] - dth).abs() < 1e-15);
            // J_i = R'(θ̄_i) B_xy ū_i with ū_i the shifted plan.
            let d = b * sol.u[(i + 1).min(9)];
            let (sn, cs) = th2[i].sin_cos();
            let j = Vector2::new(-sn * d.x - cs * d.y, cs * d.x - sn * d.y);
            assert!((mpc.jac[i] - j).norm() < 1e-15);
        }
        assert_eq!(mpc.jac[0], Vector2::zeros());
        com = sol2.predicted[1];
    }
}

#[test]
fn closed_loop_on_own_model_converges() {
    let mut mpc = controller(checked(), 0.01);
    let start = [-0.15, 0.03, 0.1];
    let target = [0.0, 0.0, 0.0];
    let mcr = round(start, target);
    let mut x = start;
    let d0 = (x[0].hypot(x[1])).max(1e-12);
    let b = mpc.b_matrix();
    let mut guessed = 0;
    for k in 0..60 {
        let sol = solve_both(&mut mpc, x, target, &mcr);
        // After the first step the last step's active set, shifted, is
        // usually the optimal one: the fast path then takes no active-set
        // change at all (`dense_qp::DenseQp::try_active_set`), and its
        // answer is still the one clarabel's is compared with above.
        if k > 0 && sol.solver == MpcSolver::ActiveSet && sol.iterations == 0 {
            guessed += 1;
        }
        x = step(&b, x[2], Vector2::zeros(), x, sol.u[0]);
    }
    let d = x[0].hypot(x[1]);
    assert!(d < 0.2 * d0, "distance {d} from {d0}; state {x:?}");
    assert!(guessed >= 30, "only {guessed} of 59 solves kept the shifted active set");
}

#[test]
fn mcr_slack_zero_inside_positive_when_unreachable() {
    let mut mpc = controller(checked(), 0.0);
    let com = [-0.1, 0.0, 0.0];
    let target = [0.0, 0.0, 0.0];
    let sol = solve_both(&mut mpc, com, target, &round(com, target));
    assert!(sol.mcr_slack < 1e-6, "slack {}", sol.mcr_slack);
    assert!(
        sol.predicted
            .iter()
            .all(|p| round(com, target).level(Point2::new(p[0], p[1])) <= 1.0 + 1e-6)
    );
    // A region 1 m away: the hard constraint is infeasible, the soft one
    // is solved with a positive slack.
    let far = Mcr::for_round(Point2::new(1.0, 1.0), Point2::new(1.01, 1.0), &McrParams::default());
    let sol = solve_both(&mut mpc, com, target, &far);
    assert!(sol.status == "Solved" || sol.status == "AlmostSolved");
    assert!(sol.mcr_slack > 10.0, "slack {}", sol.mcr_slack);
}

#[test]
fn frictionless_contact_is_a_ray() {
    for sticking in [StickingConstraint::MotionCone, StickingConstraint::FrictionCone] {
        let config = MpcConfig {
            mu_c: 0.0,
            sticking,
            ..checked()
        };
        let c = Vector2::new(-0.05, 0.02);
        let n = Vector2::new(1.0, 0.0);
        let ls = LimitSurface::with_h(0.04);
        let mut mpc = MpcController::new(config, c, n, ls).unwrap();
        assert!(mpc.contact.ray);
        let v = match sticking {
            StickingConstraint::MotionCone => MotionCone::new(c, n, 0.0, ls).edges().0,
            StickingConstraint::FrictionCone => n,
        };
        let com = [-0.15, 0.0, 0.0];
        let target = [0.0, 0.0, 0.0];
        let sol = solve_both(&mut mpc, com, target, &round(com, target));
        assert!(sol.u[0].norm() > 1e-3, "u0 = {:?}", sol.u[0]);
        for u in &sol.u {
            assert!(cross(v, *u).abs() < 1e-7, "{u:?} off the ray {v:?}");
            assert!(v.dot(u) >= -1e-9);
        }
    }
}

#[test]
fn bad_config_names_the_field() {
    let cases: Vec<(MpcConfig, &str)> = vec![
        (
            MpcConfig {
                horizon: 0,
                ..MpcConfig::default()
            },
            "horizon",
        ),
        (
            MpcConfig {
                horizon: 51,
                ..MpcConfig::default()
            },
            "horizon",
        ),
        (
            MpcConfig {
                u_max: [-0.01, 0.01],
                ..MpcConfig::default()
            },
            "u_max[0]",
        ),
        (
            MpcConfig {
                u_max: [0.01, f64::NAN],
                ..MpcConfig::default()
            },
            "u_max[1]",
        ),
        (
            MpcConfig {
                q_pos: f64::NAN,
                ..MpcConfig::default()
            },
            "q_pos",
        ),
        (
            MpcConfig {
                q_theta: -1.0,
                ..MpcConfig::default()
            },
            "q_theta",
        ),
        (
            MpcConfig {
                q_terminal: 0.0,
                ..MpcConfig::default()
            },
            "q_terminal",
        ),
        (
            MpcConfig {
                r: 0.0,
                ..MpcConfig::default()
            },
            "r",
        ),
        (
            MpcConfig {
                mcr_penalty: f64::INFINITY,
                ..MpcConfig::default()
            },
            "mcr_penalty",
        ),
        (
            MpcConfig {
                mu_c: -0.1,
                ..MpcConfig::default()
            },
            "mu_c",
        ),
        (
            MpcConfig {
                max_iter: 0,
                ..MpcConfig::default()
            },
            "max_iter",
        ),
        (
            MpcConfig {
                tol: 0.0,
                ..MpcConfig::default()
            },
            "tol",
        ),
    ];
    for (config, field) in cases {
        let err = MpcController::new(
            config,
            Vector2::new(-0.05, 0.0),
            Vector2::new(1.0, 0.0),
            LimitSurface::with_h(0.04),
        )
        .unwrap_err();
        assert!(err.to_string().starts_with(&format!("{field}: ")), "{err} for {field}");
    }
    let ls = LimitSurface::with_h(0.04);
    let err = MpcController::new(MpcConfig::default(), Vector2::new(-0.05, 0.0), Vector2::zeros(), ls).unwrap_err();
    assert!(err.to_string().starts_with("n: "));
    let mut mpc = controller(MpcConfig::default(), 0.0);
    let mcr = round([0.1, 0.0, 0.0], [0.0; 3]);
    let err = mpc.solve([f64::NAN, 0.0, 0.0], [0.0; 3], &mcr).unwrap_err();
    assert_eq!(err, MpcError::NonFinite { input: "com" });
    let err = mpc.solve([0.1, 0.0, 0.0], [0.0, f64::INFINITY, 0.0], &mcr).unwrap_err();
    assert_eq!(err, MpcError::NonFinite { input: "target" });
}

#[test]
fn config_round_trips_through_serde() {
    let c = MpcConfig {
        sticking: StickingConstraint::FrictionCone,
        ..MpcConfig::default()
    };
    let s = serde_json::to_string(&c).unwrap();
    assert!(s.contains("\"friction_cone\""));
    let back: MpcConfig = serde_json::from_str(&s).unwrap();
    assert_eq!(back, c);
    assert_eq!(MpcConfig::default().horizon, 10);
    assert_eq!(MpcConfig::default().u_max, [0.01, 0.01]);
    assert_eq!(MpcConfig::default().mu_c, 0.6);
}
