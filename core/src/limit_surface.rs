//! The ellipsoidal limit surface (Goyal et al.; Lee & Cutkosky) and the
//! kinematics of a sticking single-point push, the paper's eq. 1 and eq. 2.
//!
//! For an object sliding on a table with support pressure `p(r)`, the
//! friction wrench needed to move it lies on a convex limit surface. Its
//! ellipsoidal approximation in the object frame, centred at the CoM, is
//!
//! ```text
//!   (f_x/f_max)² + (f_y/f_max)² + (m/m_max)² = 1,   h = m_max / f_max,
//! ```
//!
//! and the object's body twist is normal to it: `V ∝ (f_x, f_y, m/h²)`.
//!
//! ## Where we depart from the paper
//! Table 3 gives `h = 0.5` without a unit. As a length it is four times the
//! size of the 0.13 m objects and would make every push almost a pure
//! translation, so (DESIGN.md, point 2) we derive `h` from the footprint
//! instead: under uniform pressure `f_max = μ N` and `m_max = μ N ⟨|r|⟩`, so
//! `h` is the mean distance of the footprint from the CoM,
//! `h = (1/A) ∫_A |r − r_com| dA`, which [`mean_distance`] integrates exactly
//! over the polygon. [`LimitSurface::with_h`] overrides it.

use crate::geometry::{Polygon, cross, perp};
use nalgebra::{Matrix2, Matrix3x2, Point2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// The ellipsoidal limit surface of an object, parametrised by `h` (m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LimitSurface {
    /// Ratio of the maximum friction moment to the maximum friction force
    /// (m); Table 3's `h`.
    pub h: f64,
}

impl LimitSurface {
    /// The limit surface of a footprint under uniform pressure about `com`.
    pub fn from_footprint(polygon: &Polygon, com: Point2<f64>) -> Self {
        LimitSurface {
            h: mean_distance(polygon, com),
        }
    }

    /// A limit surface with a given `h` (an override of the derived value).
    pub fn with_h(h: f64) -> Self {
        LimitSurface { h }
    }

    /// Eq. 2's matrix `B(c, h)`: the CoM motion in {B}, `(Δx, Δy, Δω)`,
    /// produced by a sticking pusher displacement `u` at contact point `c`
    /// (relative to the CoM, in {B}): `Δx = B u` (eq. 1).
    pub fn b_matrix(&self, c: Vector2<f64>) -> Matrix3x2<f64> {
        let h2 = self.h * self.h;
        let d = h2 + c.x * c.x + c.y * c.y;
        // Eq. 1 / eq. 2, row by row.
        Matrix3x2::new(
            (h2 + c.x * c.x) / d,
            c.x * c.y / d,
            c.x * c.y / d,
            (h2 + c.y * c.y) / d,
            -c.y / d,
            c.x / d,
        )
    }

    /// The body twist `(v_x, v_y, ω)` at the CoM produced by a contact force
    /// `f` applied at `c` (both in {B}, `c` relative to the CoM), up to a
    /// positive scale: the normal of the ellipsoid at wrench `(f, c × f)`.
    pub fn twist_from_force(&self, c: Vector2<f64>, f: Vector2<f64>) -> Vector3<f64> {
        Vector3::new(f.x, f.y, cross(c, f) / (self.h * self.h))
    }

    /// The matrix `M(c)` mapping a contact force direction `f` to the
    /// velocity of the contact point it produces, `v_c = M f`.
    /// `M = I + perp(c) perp(c)ᵀ / h²` is symmetric positive definite.
    pub fn force_to_contact_velocity(&self, c: Vector2<f64>) -> Matrix2<f64> {
        let pc = perp(c);
        Matrix2::identity() + pc * pc.transpose() / (self.h * self.h)
    }
}

/// Velocity of the body point at `c` (relative to the CoM) under the body
/// twist `v = (v_x, v_y, ω)`.
pub fn point_velocity(twist: &Vector3<f64>, c: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(twist.x, twist.y) + perp(c) * twist.z
}

/// Exact mean distance `(1/A) ∫_A |r − o| dA` of a polygon from a point `o`.
///
/// The polygon is decomposed into the signed triangles (o, a, b) of its edges,
/// which is exact for any simple polygon and any `o`. Over one triangle, with
/// `d` the distance from `o` to the edge's line and `s` the position along it,
/// `∫∫ ρ dA = (d/3) ∫ √(d² + s²) ds`, which has the closed form below.
pub fn mean_distance(polygon: &Polygon, o: Point2<f64>) -> f64 {
    let mut total = 0.0;
    for (a, b) in polygon.edges() {
        let (a, b) = (a - o, b - o);
        let ab = b - a;
        let len = ab.norm();
        let e = ab / len;
        let k = cross(a, b);
        let d = k.abs() / len;
        if d <= 1e-15 {
            continue;
        }
        let (sa, sb) = (a.dot(&e), b.dot(&e));
        let prim = |s: f64| 0.5 * (s * (d * d + s * s).sqrt() + d * d * (s / d).asinh());
        total += k.signum() * d / 3.0 * (prim(sb) - prim(sa));
    }
    total / polygon.area()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_distance_of_square_about_centre() {
        // Known closed form: a (√2 + ln(1 + √2)) / 6 for a square of side a.
        let a = 0.1;
        let sq = Polygon::from_xy(&[
            [-a / 2.0, -a / 2.0],
            [a / 2.0, -a / 2.0],
            [a / 2.0, a / 2.0],
            [-a / 2.0, a / 2.0],
        ])
        .unwrap();
        let expect = a * (2f64.sqrt() + (1.0 + 2f64.sqrt()).ln()) / 6.0;
        let got = mean_distance(&sq, Point2::origin());
        assert!((got - expect).abs() < 1e-14, "{got} vs {expect}");
        // About a corner: a (√2 + ln(1 + √2)) / 3.
        let corner = mean_distance(&sq, Point2::new(-a / 2.0, -a / 2.0));
        assert!((corner - 2.0 * expect).abs() < 1e-14);
    }

    #[test]
    fn mean_distance_matches_quadrature_on_concave_polygon() {
        let l = crate::geometry::l_shape();
        let o = l.centroid();
        let n = 1000;
        let (mut sum, mut count) = (0.0, 0usize);
        for i in 0..n {
            for j in 0..n {
                let p = Point2::new((i as f64 + 0.5) * 0.1 / n as f64, (j as f64 + 0.5) * 0.1 / n as f64);
                if l.contains(p) {
                    sum += (p - o).norm();
                    count += 1;
                }
            }
        }
        let quad = sum / count as f64;
        let exact = mean_distance(&l, o);
        assert!((quad - exact).abs() < 1e-6, "{quad} vs {exact}");
    }

    #[test]
    fn b_matrix_is_eq1() {
        let ls = LimitSurface::with_h(0.04);
        let c = Vector2::new(0.03, -0.05);
        let u = Vector2::new(0.002, 0.007);
        let dx = ls.b_matrix(c) * u;
        let h2 = 0.04f64 * 0.04;
        let den = h2 + c.x * c.x + c.y * c.y;
        assert!((dx.x - ((h2 + c.x * c.x) * u.x + c.x * c.y * u.y) / den).abs() < 1e-16);
        assert!((dx.y - ((h2 + c.y * c.y) * u.y + c.x * c.y * u.x) / den).abs() < 1e-16);
        assert!((dx.z - (c.x * u.y - c.y * u.x) / den).abs() < 1e-16);
        // The contact point of the object moves with the pusher: eq. 1 is
        // the sticking kinematics.
        let vc = point_velocity(&dx, c);
        assert!((vc - u).norm() < 1e-16);
    }

    #[test]
    fn force_twist_and_contact_velocity_agree() {
        let ls = LimitSurface::with_h(0.035);
        let c = Vector2::new(-0.02, 0.04);
        let f = Vector2::new(0.3, 1.0);
        let v = ls.twist_from_force(c, f);
        let vc = point_velocity(&v, c);
        assert!((vc - ls.force_to_contact_velocity(c) * f).norm() < 1e-12);
        // And eq. 1 applied to that contact velocity gives back the twist.
        let back = ls.b_matrix(c) * vc;
        assert!((back - v).norm() < 1e-12);
    }
}
