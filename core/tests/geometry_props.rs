//! Property tests of the polygon type on random star-shaped footprints
//! (simple, generally non-convex), moved by random rigid motions.

use nalgebra::{Point2, Vector2};
use proptest::prelude::*;
use switchpush_core::geometry::{Polygon, Pose};
use switchpush_core::limit_surface::mean_distance;

/// A star-shaped polygon about `(cx, cy)`: sorted angles, random radii.
fn star() -> impl Strategy<Value = (Vec<[f64; 2]>, [f64; 2])> {
    (3usize..12, -0.1f64..0.1, -0.1f64..0.1).prop_flat_map(|(n, cx, cy)| {
        (
            proptest::collection::vec((0.0f64..1.0, 0.02f64..0.12), n),
            Just([cx, cy]),
        )
            .prop_map(move |(raw, c)| {
                let mut pts: Vec<(f64, f64)> = raw
                    .iter()
                    .enumerate()
                    // Angles spread over the circle with jitter, so they stay sorted.
                    .map(|(i, (j, r))| ((i as f64 + 0.4 * j) * std::f64::consts::TAU / n as f64, *r))
                    .collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                (
                    pts.iter()
                        .map(|(a, r)| [c[0] + r * a.cos(), c[1] + r * a.sin()])
                        .collect(),
                    c,
                )
            })
    })
}

fn pose() -> impl Strategy<Value = Pose> {
    (-0.3f64..0.3, -0.3f64..0.3, -3.1f64..3.1).prop_map(|(x, y, t)| Pose::new(x, y, t))
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn star_polygons_are_valid_and_contain_their_kernel((xy, c) in star()) {
        let p = Polygon::from_xy(&xy).unwrap();
        prop_assert!(p.area() > 0.0);
        prop_assert!(p.contains(Point2::new(c[0], c[1])));
        // Reversed input is the same polygon (orientation normalised).
        let mut rev = xy.clone();
        rev.reverse();
        let q = Polygon::from_xy(&rev).unwrap();
        prop_assert!(rel(p.area(), q.area()) < 1e-12);
        prop_assert!((p.centroid() - q.centroid()).norm() < 1e-12);
    }

    #[test]
    fn rigid_motion_preserves_area_moments_and_mean_distance((xy, _c) in star(), pose in pose()) {
        let p = Polygon::from_xy(&xy).unwrap();
        let moved = Polygon::new(p.vertices().iter().map(|v| pose.to_world(*v)).collect()).unwrap();
        prop_assert!(rel(p.area(), moved.area()) < 1e-9);
        prop_assert!((pose.to_world(p.centroid()) - moved.centroid()).norm() < 1e-12);
        prop_assert!(rel(p.second_moments().polar(), moved.second_moments().polar()) < 1e-8);
        let h = mean_distance(&p, p.centroid());
        let hm = mean_distance(&moved, moved.centroid());
        prop_assert!(rel(h, hm) < 1e-9, "{} vs {}", h, hm);
        // Mean distance is minimal-ish near the centroid: never below the
        // value for a disk of the same area about its centre (2R/3), which
        // is the smallest for any shape.
        let disk = 2.0 / 3.0 * (p.area() / std::f64::consts::PI).sqrt();
        prop_assert!(h >= disk * (1.0 - 1e-9));
    }

    #[test]
    fn second_moments_satisfy_parallel_axis((xy, _c) in star()) {
        let p = Polygon::from_xy(&xy).unwrap();
        let m = p.second_moments();
        // ∫|r|² about the origin via the shoelace formula, directly.
        let v = p.vertices();
        let n = v.len();
        let mut j0 = 0.0;
        for i in 0..n {
            let (a, b) = (v[i], v[(i + 1) % n]);
            let k = a.x * b.y - b.x * a.y;
            j0 += k * (a.x * a.x + a.x * b.x + b.x * b.x + a.y * a.y + a.y * b.y + b.y * b.y);
        }
        j0 /= 12.0;
        let c = p.centroid().coords;
        prop_assert!(rel(j0, m.polar() + p.area() * c.norm_squared()) < 1e-9);
        // Inertia tensor is positive definite.
        prop_assert!(m.ixx > 0.0 && m.iyy > 0.0 && m.ixx * m.iyy - m.ixy * m.ixy > 0.0);
    }

    #[test]
    fn boundary_projection_is_closest((xy, _c) in star(), qx in -0.3f64..0.3, qy in -0.3f64..0.3) {
        let p = Polygon::from_xy(&xy).unwrap();
        let q = Point2::new(qx, qy);
        let bp = p.project_to_boundary(q);
        // On its edge ...
        let (a, b) = p.edge(bp.edge);
        let on = a + (b - a) * bp.t;
        prop_assert!((on - bp.point).norm() < 1e-15);
        // ... and no farther than any vertex or sampled boundary point.
        for v in p.vertices() {
            prop_assert!(bp.distance <= (v - q).norm() + 1e-15);
        }
        let per = p.perimeter();
        for k in 0..200 {
            let (s, _) = p.point_at_arc_length(per * k as f64 / 200.0);
            prop_assert!(bp.distance <= (s - q).norm() + 1e-12);
        }
        // Signed distance agrees with containment.
        let sd = p.signed_distance(q);
        prop_assert_eq!(sd < 0.0, p.contains(q) && bp.distance > 1e-12);
        prop_assert!((sd.abs() - bp.distance).abs() < 1e-15);
        prop_assert!(p.distance(q) >= 0.0);
    }

    #[test]
    fn inward_normals_point_inside((xy, _c) in star()) {
        let p = Polygon::from_xy(&xy).unwrap();
        for i in 0..p.len() {
            let (a, b) = p.edge(i);
            let mid = a + (b - a) * 0.5;
            let n = p.inward_normal(i);
            prop_assert!((n.norm() - 1.0).abs() < 1e-12);
            prop_assert!(n.dot(&(b - a)).abs() < 1e-12);
            let eps = 1e-6;
            prop_assert!(p.contains(mid + n * eps), "edge {}", i);
            prop_assert!(!p.contains(mid - n * eps), "edge {}", i);
        }
    }

    #[test]
    fn interior_angles_sum_to_polygon_total((xy, _c) in star()) {
        let p = Polygon::from_xy(&xy).unwrap();
        let sum: f64 = (0..p.len()).map(|i| p.interior_angle(i)).sum();
        let expect = (p.len() as f64 - 2.0) * std::f64::consts::PI;
        prop_assert!((sum - expect).abs() < 1e-9);
    }

    #[test]
    fn scaled_up_beyond_a_metre_is_rejected((xy, _c) in star(), k in 10.0f64..1e4) {
        let big: Vec<[f64; 2]> = xy.iter().map(|v| [v[0] * k, v[1] * k]).collect();
        let diag = {
            let p = Polygon::from_xy(&xy).unwrap();
            let (lo, hi) = p.bounds();
            (hi - lo).norm() * k
        };
        let r = Polygon::from_xy(&big);
        prop_assert_eq!(r.is_err(), diag > 1.0);
    }
}

#[test]
fn pose_vectors_rotate_only() {
    let pose = Pose::new(0.3, -0.1, 1.2);
    let v = Vector2::new(0.01, 0.02);
    assert!((pose.vec_to_body(pose.vec_to_world(v)) - v).norm() < 1e-16);
    assert!((pose.vec_to_world(v).norm() - v.norm()).abs() < 1e-16);
}
