//! Planar geometry: simple polygons (convex or not) for object footprints, and
//! planar poses of the object frame {B} in the world frame {W}.
//!
//! A [`Polygon`] is validated once, on construction, and is immutable after:
//! every other module may rely on it being simple, counter-clockwise, finite,
//! of non-zero area and of a size a table-top pusher can handle.

use crate::error::GeometryError;
use nalgebra::{Point2, Rotation2, Vector2};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Smallest object we accept, measured as its bounding-box diagonal (m).
pub const MIN_OBJECT_SIZE: f64 = 0.005;
/// Largest object we accept, measured as its bounding-box diagonal (m).
/// A single-point pusher on a table top handles objects well below a metre.
pub const MAX_OBJECT_SIZE: f64 = 1.0;
/// Vertex count above which a footprint is rejected (validation is O(n²)).
pub const MAX_VERTICES: usize = 1024;

/// Wraps an angle to (-π, π], the paper's range for ω (Sec. 3.3, "State").
pub fn wrap_angle(a: f64) -> f64 {
    if a.is_finite() && a > -PI && a <= PI {
        return a;
    }
    let mut w = a.rem_euclid(2.0 * PI); // [0, 2π)
    if w > PI {
        w -= 2.0 * PI;
    }
    w
}

/// 2-D cross product (z component of a × b).
#[inline]
pub fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// `v` rotated by +90°.
#[inline]
pub fn perp(v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}

/// The pose (x, y, θ) of the object frame {B} in the world frame {W}.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    /// Rotation of {B} about the world z axis, wrapped to (-π, π].
    pub theta: f64,
}

impl Pose {
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose {
            x,
            y,
            theta: wrap_angle(theta),
        }
    }

    pub fn position(&self) -> Point2<f64> {
        Point2::new(self.x, self.y)
    }

    pub fn rotation(&self) -> Rotation2<f64> {
        Rotation2::new(self.theta)
    }

    /// Maps a point given in {B} to {W}.
    pub fn to_world(&self, p: Point2<f64>) -> Point2<f64> {
        self.position() + self.rotation() * p.coords
    }

    /// Maps a point given in {W} to {B}.
    pub fn to_body(&self, p: Point2<f64>) -> Point2<f64> {
        Point2::from(self.rotation().inverse() * (p - self.position()))
    }

    /// Maps a direction given in {B} to {W}.
    pub fn vec_to_world(&self, v: Vector2<f64>) -> Vector2<f64> {
        self.rotation() * v
    }

    /// Maps a direction given in {W} to {B}.
    pub fn vec_to_body(&self, v: Vector2<f64>) -> Vector2<f64> {
        self.rotation().inverse() * v
    }

    pub fn as_array(&self) -> [f64; 3] {
        [self.x, self.y, self.theta]
    }

    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }
}

/// The closest point of a polygon's boundary to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundaryPoint {
    pub point: Point2<f64>,
    /// Index of the edge from vertex `edge` to vertex `edge + 1`.
    pub edge: usize,
    /// Position along that edge, 0 at its first vertex, 1 at its second.
    pub t: f64,
    /// Distance from the query point to `point`.
    pub distance: f64,
}

/// Second moments of area about the centroid (m⁴).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SecondMoments {
    /// ∫ (y - ȳ)² dA
    pub ixx: f64,
    /// ∫ (x - x̄)² dA
    pub iyy: f64,
    /// ∫ (x - x̄)(y - ȳ) dA
    pub ixy: f64,
}

impl SecondMoments {
    /// Polar moment ∫ |r - r̄|² dA.
    pub fn polar(&self) -> f64 {
        self.ixx + self.iyy
    }
}

/// A validated simple polygon with counter-clockwise vertices.
#[derive(Debug, Clone, PartialEq)]
pub struct Polygon {
    vertices: Vec<Point2<f64>>,
    area: f64,
    centroid: Point2<f64>,
    /// Per edge `i`: `v_{i+1} − v_i` and its squared length, for
    /// [`Polygon::project_to_boundary`] (the simulator's hottest loop).
    edge_vecs: Vec<(Vector2<f64>, f64)>,
}

fn edge_vecs(v: &[Point2<f64>]) -> Vec<(Vector2<f64>, f64)> {
    let n = v.len();
    (0..n)
        .map(|i| {
            let ab = v[(i + 1) % n] - v[i];
            (ab, ab.norm_squared())
        })
        .collect()
}

impl Polygon {
    /// Builds and validates a polygon from its vertices in order (either
    /// orientation; it is stored counter-clockwise).
    pub fn new(vertices: Vec<Point2<f64>>) -> Result<Self, GeometryError> {
        let n = vertices.len();
        if n < 3 {
            return Err(GeometryError::TooFewVertices(n));
        }
        if n > MAX_VERTICES {
            return Err(GeometryError::TooManyVertices {
                got: n,
                max: MAX_VERTICES,
            });
        }
        for (index, v) in vertices.iter().enumerate() {
            if !v.x.is_finite() || !v.y.is_finite() {
                return Err(GeometryError::NonFinite { index, x: v.x, y: v.y });
            }
        }
        let (mut lo, mut hi) = (vertices[0], vertices[0]);
        for v in &vertices {
            lo = Point2::new(lo.x.min(v.x), lo.y.min(v.y));
            hi = Point2::new(hi.x.max(v.x), hi.y.max(v.y));
        }
        let size = (hi - lo).norm();
        if !(MIN_OBJECT_SIZE..=MAX_OBJECT_SIZE).contains(&size) {
            return Err(GeometryError::BadSize {
                size_m: size,
                min_m: MIN_OBJECT_SIZE,
                max_m: MAX_OBJECT_SIZE,
            });
        }
        // Zero-length edges, relative to the object's size.
        let eps = size * 1e-9;
        for i in 0..n {
            let j = (i + 1) % n;
            if (vertices[j] - vertices[i]).norm() <= eps {
                return Err(GeometryError::DuplicateVertex { a: i, b: j });
            }
        }
        let signed = signed_area(&vertices);
        if signed.abs() <= size * size * 1e-9 {
            return Err(GeometryError::ZeroArea);
        }
        check_simple(&vertices)?;
        let mut vertices = vertices;
        if signed < 0.0 {
            vertices.reverse();
        }
        let area = signed.abs();
        let centroid = centroid_of(&vertices, area);
        Ok(Polygon {
            edge_vecs: edge_vecs(&vertices),
            vertices,
            area,
            centroid,
        })
    }

    /// Builds a polygon from `[x, y]` pairs.
    pub fn from_xy(xy: &[[f64; 2]]) -> Result<Self, GeometryError> {
        Self::new(xy.iter().map(|p| Point2::new(p[0], p[1])).collect())
    }

    pub fn vertices(&self) -> &[Point2<f64>] {
        &self.vertices
    }

    pub fn len(&self) -> usize {
        self.vertices.len()
    }

    /// Always false: a valid polygon has at least 3 vertices.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The vertices as `[x, y]` pairs.
    pub fn to_xy(&self) -> Vec<[f64; 2]> {
        self.vertices.iter().map(|p| [p.x, p.y]).collect()
    }

    /// Edge `i` as (start, end).
    pub fn edge(&self, i: usize) -> (Point2<f64>, Point2<f64>) {
        let n = self.vertices.len();
        (self.vertices[i % n], self.vertices[(i + 1) % n])
    }

    pub fn edges(&self) -> impl Iterator<Item = (Point2<f64>, Point2<f64>)> + '_ {
        (0..self.len()).map(move |i| self.edge(i))
    }

    /// Area (m²), positive.
    pub fn area(&self) -> f64 {
        self.area
    }

    /// Area centroid; the centre of mass under uniform density.
    pub fn centroid(&self) -> Point2<f64> {
        self.centroid
    }

    pub fn perimeter(&self) -> f64 {
        self.edges().map(|(a, b)| (b - a).norm()).sum()
    }

    /// Axis-aligned bounding box as (min, max).
    pub fn bounds(&self) -> (Point2<f64>, Point2<f64>) {
        let mut lo = self.vertices[0];
        let mut hi = self.vertices[0];
        for v in &self.vertices {
            lo = Point2::new(lo.x.min(v.x), lo.y.min(v.y));
            hi = Point2::new(hi.x.max(v.x), hi.y.max(v.y));
        }
        (lo, hi)
    }

    /// Second moments of area about the centroid (exact, by the shoelace
    /// decomposition of the polygon into signed triangles).
    pub fn second_moments(&self) -> SecondMoments {
        let c = self.centroid.coords;
        let (mut ixx, mut iyy, mut ixy) = (0.0, 0.0, 0.0);
        for (a, b) in self.edges() {
            let (a, b) = (a.coords - c, b.coords - c);
            let k = cross(a, b);
            ixx += k * (a.y * a.y + a.y * b.y + b.y * b.y);
            iyy += k * (a.x * a.x + a.x * b.x + b.x * b.x);
            ixy += k * (a.x * b.y + 2.0 * a.x * a.y + 2.0 * b.x * b.y + b.x * a.y);
        }
        SecondMoments {
            ixx: ixx / 12.0,
            iyy: iyy / 12.0,
            ixy: ixy / 24.0,
        }
    }

    /// Unit inward normal of edge `i` (left of the edge for a CCW polygon).
    pub fn inward_normal(&self, i: usize) -> Vector2<f64> {
        let (a, b) = self.edge(i);
        perp(b - a).normalize()
    }

    /// Interior angle at vertex `i` in (0, 2π); greater than π at a concave
    /// (reflex) vertex.
    pub fn interior_angle(&self, i: usize) -> f64 {
        let n = self.len();
        let prev = self.vertices[(i + n - 1) % n];
        let v = self.vertices[i];
        let next = self.vertices[(i + 1) % n];
        let d_in = v - prev;
        let d_out = next - v;
        let turn = cross(d_in, d_out).atan2(d_in.dot(&d_out)); // left turn > 0
        PI - turn
    }

    /// The closest boundary point to `q`.
    pub fn project_to_boundary(&self, q: Point2<f64>) -> BoundaryPoint {
        let mut best = BoundaryPoint {
            point: self.vertices[0],
            edge: 0,
            t: 0.0,
            distance: f64::INFINITY,
        };
        // Compared squared (the simulator's hottest loop): one square root
        // at the end.
        let mut best_sq = f64::INFINITY;
        for (i, (a, &(ab, len_sq))) in self.vertices.iter().zip(&self.edge_vecs).enumerate() {
            let t = ((q - a).dot(&ab) / len_sq).clamp(0.0, 1.0);
            let p = a + ab * t;
            let d_sq = (q - p).norm_squared();
            if d_sq < best_sq {
                best_sq = d_sq;
                best = BoundaryPoint {
                    point: p,
                    edge: i,
                    t,
                    distance: d_sq,
                };
            }
        }
        best.distance = best.distance.sqrt();
        best
    }

    /// Whether `q` is strictly inside by the crossing rule (a point on the
    /// boundary may fall either way).
    fn crossing_inside(&self, q: Point2<f64>) -> bool {
        let mut inside = false;
        for (a, b) in self.edges() {
            if (a.y > q.y) != (b.y > q.y) {
                let x = a.x + (q.y - a.y) * (b.x - a.x) / (b.y - a.y);
                if q.x < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Whether `q` is inside the polygon or on its boundary (crossing rule).
    pub fn contains(&self, q: Point2<f64>) -> bool {
        self.crossing_inside(q) || self.project_to_boundary(q).distance <= 1e-12
    }

    /// The closest boundary point to `q` and whether `q` is inside or on
    /// the boundary ([`Polygon::contains`]), from one projection.
    pub fn project_and_contains(&self, q: Point2<f64>) -> (BoundaryPoint, bool) {
        let bp = self.project_to_boundary(q);
        let inside = bp.distance <= 1e-12 || self.crossing_inside(q);
        (bp, inside)
    }

    /// Unsigned distance from `q` to the boundary.
    pub fn boundary_distance(&self, q: Point2<f64>) -> f64 {
        self.project_to_boundary(q).distance
    }

    /// Signed distance: negative inside, positive outside.
    pub fn signed_distance(&self, q: Point2<f64>) -> f64 {
        let (bp, inside) = self.project_and_contains(q);
        if inside { -bp.distance } else { bp.distance }
    }

    /// Distance from `q` to the polygon as a region (0 inside).
    pub fn distance(&self, q: Point2<f64>) -> f64 {
        self.signed_distance(q).max(0.0)
    }

    /// Boundary point at arc length `s` from vertex 0 (wrapping), with the
    /// edge it lies on.
    pub fn point_at_arc_length(&self, s: f64) -> (Point2<f64>, usize) {
        let per = self.perimeter();
        let mut s = s.rem_euclid(per);
        for (i, (a, b)) in self.edges().enumerate() {
            let len = (b - a).norm();
            if s <= len || i + 1 == self.len() {
                let t = (s / len).clamp(0.0, 1.0);
                return (a + (b - a) * t, i);
            }
            s -= len;
        }
        (self.vertices[0], 0)
    }

    /// This polygon moved rigidly by `pose` ({B} → {W}).
    pub fn transformed(&self, pose: &Pose) -> Polygon {
        let vertices: Vec<_> = self.vertices.iter().map(|p| pose.to_world(*p)).collect();
        Polygon {
            edge_vecs: edge_vecs(&vertices),
            vertices,
            area: self.area,
            centroid: pose.to_world(self.centroid),
        }
    }
}

fn signed_area(v: &[Point2<f64>]) -> f64 {
    let n = v.len();
    (0..n).map(|i| cross(v[i].coords, v[(i + 1) % n].coords)).sum::<f64>() / 2.0
}

fn centroid_of(v: &[Point2<f64>], area: f64) -> Point2<f64> {
    // Computed relative to the first vertex for numerical stability.
    let o = v[0].coords;
    let n = v.len();
    let mut c = Vector2::zeros();
    let mut a2 = 0.0;
    for i in 0..n {
        let p = v[i].coords - o;
        let q = v[(i + 1) % n].coords - o;
        let k = cross(p, q);
        a2 += k;
        c += (p + q) * k;
    }
    debug_assert!((a2.abs() / 2.0 - area).abs() <= 1e-9 * area.max(1e-12));
    Point2::from(o + c / (3.0 * a2))
}

/// Orientation of the triple (a, b, c): >0 left turn, <0 right, 0 collinear.
fn orient(a: Point2<f64>, b: Point2<f64>, c: Point2<f64>) -> f64 {
    cross(b - a, c - a)
}

fn on_segment(a: Point2<f64>, b: Point2<f64>, p: Point2<f64>) -> bool {
    p.x >= a.x.min(b.x) && p.x <= a.x.max(b.x) && p.y >= a.y.min(b.y) && p.y <= a.y.max(b.y)
}

/// Whether closed segments ab and cd share a point.
pub(crate) fn segments_intersect(a: Point2<f64>, b: Point2<f64>, c: Point2<f64>, d: Point2<f64>) -> bool {
    let (o1, o2, o3, o4) = (orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b));
    if ((o1 > 0.0 && o2 < 0.0) || (o1 < 0.0 && o2 > 0.0)) && ((o3 > 0.0 && o4 < 0.0) || (o3 < 0.0 && o4 > 0.0)) {
        return true;
    }
    (o1 == 0.0 && on_segment(a, b, c))
        || (o2 == 0.0 && on_segment(a, b, d))
        || (o3 == 0.0 && on_segment(c, d, a))
        || (o4 == 0.0 && on_segment(c, d, b))
}

fn check_simple(v: &[Point2<f64>]) -> Result<(), GeometryError> {
    let n = v.len();
    for i in 0..n {
        let (a, b) = (v[i], v[(i + 1) % n]);
        for j in (i + 1)..n {
            let (c, d) = (v[j], v[(j + 1) % n]);
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            if adjacent {
                // Adjacent edges share one vertex; they must not fold back
                // onto each other (collinear and overlapping).
                let (shared, p, q) = if j == i + 1 { (b, a, d) } else { (a, b, c) };
                if orient(p, shared, q) == 0.0 && (p - shared).dot(&(q - shared)) > 0.0 {
                    return Err(GeometryError::SelfIntersecting { a: i, b: j });
                }
                continue;
            }
            if segments_intersect(a, b, c, d) {
                return Err(GeometryError::SelfIntersecting { a: i, b: j });
            }
        }
    }
    Ok(())
}

/// A 100 mm L with its reflex vertex at (0.05, 0.05), for tests.
#[cfg(test)]
pub(crate) fn l_shape() -> Polygon {
    Polygon::from_xy(&[
        [0.0, 0.0],
        [0.1, 0.0],
        [0.1, 0.05],
        [0.05, 0.05],
        [0.05, 0.1],
        [0.0, 0.1],
    ])
    .expect("a valid polygon")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(a: f64) -> Polygon {
        Polygon::from_xy(&[[0.0, 0.0], [a, 0.0], [a, a], [0.0, a]]).unwrap()
    }

    #[test]
    fn wrap_angle_range() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
    }

    #[test]
    fn square_properties() {
        let s = square(0.1);
        assert!((s.area() - 0.01).abs() < 1e-15);
        assert!((s.centroid() - Point2::new(0.05, 0.05)).norm() < 1e-15);
        let m = s.second_moments();
        let expect = 0.1f64.powi(4) / 12.0;
        assert!((m.ixx - expect).abs() < 1e-15 && (m.iyy - expect).abs() < 1e-15);
        assert!(m.ixy.abs() < 1e-18);
        assert!((s.inward_normal(0) - Vector2::new(0.0, 1.0)).norm() < 1e-15);
        assert!(s.contains(Point2::new(0.05, 0.05)));
        assert!(!s.contains(Point2::new(0.15, 0.05)));
        assert!((s.signed_distance(Point2::new(0.05, 0.04)) + 0.04).abs() < 1e-15);
        assert!((s.distance(Point2::new(0.13, 0.14)) - 0.05).abs() < 1e-12);
    }

    #[test]
    fn clockwise_input_is_reversed() {
        let p = Polygon::from_xy(&[[0.0, 0.0], [0.0, 0.1], [0.1, 0.1], [0.1, 0.0]]).unwrap();
        assert!(signed_area(p.vertices()) > 0.0);
        assert_eq!(p.vertices()[0], Point2::new(0.1, 0.0));
    }

    #[test]
    fn rejects_invalid_polygons() {
        assert_eq!(
            Polygon::from_xy(&[[0.0, 0.0], [0.1, 0.0]]),
            Err(GeometryError::TooFewVertices(2))
        );
        assert!(matches!(
            Polygon::from_xy(&[[0.0, 0.0], [f64::NAN, 0.0], [0.0, 0.1]]),
            Err(GeometryError::NonFinite { index: 1, .. })
        ));
        // A bow tie.
        assert!(matches!(
            Polygon::from_xy(&[[0.0, 0.0], [0.1, 0.1], [0.1, 0.0], [0.0, 0.05]]),
            Err(GeometryError::SelfIntersecting { .. })
        ));
        assert_eq!(
            Polygon::from_xy(&[[0.0, 0.0], [0.05, 0.0], [0.1, 0.0]]),
            Err(GeometryError::ZeroArea)
        );
        // 5 km.
        let err = Polygon::from_xy(&[[0.0, 0.0], [5000.0, 0.0], [0.0, 5000.0]]).unwrap_err();
        assert!(matches!(err, GeometryError::BadSize { .. }));
        assert!(err.to_string().contains("7071"), "{err}");
        assert!(matches!(
            Polygon::from_xy(&[[0.0, 0.0], [0.1, 0.0], [0.1, 0.0], [0.0, 0.1]]),
            Err(GeometryError::DuplicateVertex { a: 1, b: 2 })
        ));
        // An edge folding back on its neighbour.
        assert!(matches!(
            Polygon::from_xy(&[[0.0, 0.0], [0.1, 0.0], [0.05, 0.0], [0.0, 0.1]]),
            Err(GeometryError::SelfIntersecting { .. })
        ));
    }

    #[test]
    fn concave_polygon_angles_and_containment() {
        // An L: the vertex at (0.05, 0.05) is reflex.
        let l = l_shape();
        assert!((l.area() - 0.0075).abs() < 1e-15);
        assert!((l.interior_angle(3) - 1.5 * PI).abs() < 1e-12);
        assert!((l.interior_angle(0) - 0.5 * PI).abs() < 1e-12);
        assert!(!l.contains(Point2::new(0.08, 0.08)));
        assert!(l.contains(Point2::new(0.02, 0.08)));
        // Centroid of the L: two rectangles.
        let c = (Vector2::new(0.05, 0.025) * 0.005 + Vector2::new(0.025, 0.075) * 0.0025) / 0.0075;
        assert!((l.centroid().coords - c).norm() < 1e-15);
    }

    #[test]
    fn pose_round_trip() {
        let pose = Pose::new(0.1, -0.2, 2.0);
        let p = Point2::new(0.03, 0.04);
        let w = pose.to_world(p);
        assert!((pose.to_body(w) - p).norm() < 1e-15);
        // Rotating (0.03, 0.04) by 2 rad and adding the translation.
        let expect = Point2::new(
            0.1 + 0.03 * 2f64.cos() - 0.04 * 2f64.sin(),
            -0.2 + 0.03 * 2f64.sin() + 0.04 * 2f64.cos(),
        );
        assert!((w - expect).norm() < 1e-15);
    }
}
