//! Pushable objects: a footprint in the object frame {B}, its centre of mass,
//! its limit surface and its set of push points `C` (the paper's Sec. 3.3,
//! "Pushing point set").
//!
//! The paper's four objects (T, L, triangle, trapezoid) are reconstructed
//! from Table 1 as DESIGN.md point 1 says: the dimension figure (Fig. 7b) is
//! missing, so each footprint is a polygon chosen so that every Table 1 push
//! point lies on its boundary (within 1 mm, not at a vertex) and its area
//! centroid is within 3 mm of Table 1's CoM. `docs/objects.md` gives the
//! dimensions and the reasons for them.
//!
//! Custom objects are any simple polygon, with push points either given
//! (validated: on the boundary, away from vertices, reachable by the pusher
//! disk) or generated evenly along the reachable contour.

use crate::error::ObjectError;
use crate::geometry::Polygon;
use crate::limit_surface::LimitSurface;
use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

/// Radius of the paper's pusher, "a floating ball with a radius of 1.2 cm"
/// (Sec. 4.3, Fig. 7).
pub const DEFAULT_PUSHER_RADIUS: f64 = 0.012;
/// A given push point must be this close to the boundary (m).
pub const ON_BOUNDARY_TOLERANCE: f64 = 0.001;
/// A given push point must be at least this far from every vertex (m), so
/// that its contact normal is well defined.
pub const MIN_VERTEX_CLEARANCE: f64 = 0.002;
/// Generated push points keep at least this far from convex vertices (m).
pub const GENERATED_VERTEX_CLEARANCE: f64 = 0.006;
/// Number of generated push points when a custom object gives none; the
/// paper's sets have six (Table 1, Table 2's output layer).
pub const DEFAULT_PUSH_POINT_COUNT: usize = 6;
/// Most push points an object may have.
pub const MAX_PUSH_POINTS: usize = 64;

/// One element of the push-point set `C`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushPoint {
    /// 1-based id, matching Table 1's numbering for the paper objects.
    pub id: u32,
    /// Position on the boundary, in {B}.
    pub position: Point2<f64>,
    /// Unit inward normal of the boundary at `position`, in {B}.
    pub normal: Vector2<f64>,
    /// The polygon edge the point lies on.
    pub edge: usize,
}

impl PushPoint {
    /// Where the pusher disk's centre is when it touches this point, in {B}.
    pub fn pusher_centre(&self, pusher_radius: f64) -> Point2<f64> {
        self.position - self.normal * pusher_radius
    }
}

/// A pushable object.
#[derive(Debug, Clone, PartialEq)]
pub struct Object {
    name: String,
    polygon: Polygon,
    com: Point2<f64>,
    limit_surface: LimitSurface,
    h_derived: bool,
    pusher_radius: f64,
    push_points: Vec<PushPoint>,
}

/// How push points are given in an [`ObjectSpec`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PushPointsSpec {
    /// Explicit points in {B}, numbered 1, 2, ... in this order.
    Given(Vec<[f64; 2]>),
    /// Generate this many, evenly along the reachable contour.
    Generate { count: usize },
}

/// The description of a custom object, as read from a file or a request.
/// All lengths in metres, in the object frame {B}.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    pub name: String,
    /// Footprint vertices in order (either orientation).
    pub polygon: Vec<[f64; 2]>,
    /// Centre of mass; the area centroid when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub com: Option<[f64; 2]>,
    /// Limit-surface `h` override; derived from the footprint when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub h: Option<f64>,
    /// Pusher radius (m); 0.012 when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pusher_radius: Option<f64>,
    /// Push points; six generated when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub push_points: Option<PushPointsSpec>,
}

/// Table 1 of the paper: CoM and push points #1–#6 in {B} (m).
pub struct Table1Entry {
    pub name: &'static str,
    pub com: [f64; 2],
    pub points: [[f64; 2]; 6],
}

/// The paper's Table 1, verbatim.
pub const TABLE1: [Table1Entry; 4] = [
    Table1Entry {
        name: "T",
        com: [0.0, -0.029],
        points: [
            [0.002, 0.053],
            [-0.066, -0.039],
            [0.0, -0.078],
            [0.064, -0.037],
            [-0.035, -0.078],
            [0.031, -0.078],
        ],
    },
    Table1Entry {
        name: "L",
        com: [0.025, -0.025],
        points: [
            [0.027, -0.002],
            [-0.027, -0.020],
            [0.027, -0.064],
            [0.104, -0.025],
            [0.092, -0.010],
            [0.088, -0.064],
        ],
    },
    Table1Entry {
        name: "triangle",
        com: [0.0, 0.006],
        points: [
            [-0.020, 0.082],
            [-0.039, 0.006],
            [0.0, -0.039],
            [0.051, 0.002],
            [0.052, -0.002],
            [0.006, 0.064],
        ],
    },
    Table1Entry {
        name: "trapezoid",
        com: [0.011, -0.004],
        points: [
            [0.010, 0.053],
            [-0.032, 0.0],
            [0.012, -0.051],
            [0.063, -0.004],
            [-0.012, -0.051],
            [0.063, 0.018],
        ],
    },
];

/// Our reconstructed footprints of the paper's objects in {B} (m),
/// counter-clockwise; see `docs/objects.md` for the dimensions.
pub const PAPER_FOOTPRINTS: [(&str, &[[f64; 2]]); 4] = [
    // T: crossbar 130 x 46 mm at the bottom, stem 46 x 85 mm on top.
    (
        "T",
        &[
            [-0.0655, -0.078],
            [0.0645, -0.078],
            [0.0645, -0.032],
            [0.023, -0.032],
            [0.023, 0.053],
            [-0.023, 0.053],
            [-0.023, -0.032],
            [-0.0655, -0.032],
        ],
    ),
    // L: foot 131.5 mm long along y = -0.0645, leg 51-55 mm wide up to
    // y = 0.037; the inner edges lean a little and the outer heel corner is
    // cut (10 x 20 mm) to bring the centroid to Table 1's CoM.
    (
        "L",
        &[
            [-0.028, -0.0645],
            [0.0935, -0.0645],
            [0.1035, -0.0445],
            [0.1035, -0.0095],
            [0.0275, -0.0165],
            [0.024, 0.037],
            [-0.027, 0.037],
        ],
    ),
    // Triangle: sides of 125.6, 145.0 and 149.3 mm.
    ("triangle", &[[-0.0535, -0.0495], [0.07, -0.0265], [-0.016, 0.0965]]),
    // Trapezoid (right-angled): bottom 130.5 mm, top 58 mm, height 104 mm.
    (
        "trapezoid",
        &[[-0.068, -0.0505], [0.0625, -0.0505], [0.0625, 0.0535], [0.0045, 0.0535]],
    ),
];

/// Names of the built-in objects.
pub fn builtin_names() -> Vec<&'static str> {
    PAPER_FOOTPRINTS.iter().map(|(n, _)| *n).collect()
}

impl Object {
    /// One of the paper's four objects by name (case-insensitive), with
    /// Table 1's push points projected onto the reconstructed boundary.
    pub fn builtin(name: &str) -> Result<Object, ObjectError> {
        let (i, (canonical, footprint)) = PAPER_FOOTPRINTS
            .iter()
            .enumerate()
            .find(|(_, (n, _))| n.eq_ignore_ascii_case(name))
            .ok_or_else(|| ObjectError::UnknownObject {
                name: name.to_string(),
                known: builtin_names().join(", "),
            })?;
        let spec = ObjectSpec {
            name: canonical.to_string(),
            polygon: footprint.to_vec(),
            com: None,
            h: None,
            pusher_radius: None,
            push_points: Some(PushPointsSpec::Given(TABLE1[i].points.to_vec())),
        };
        Object::from_spec(&spec)
    }

    /// All four paper objects.
    pub fn builtins() -> Vec<Object> {
        // The footprints and Table 1 are constants checked by the tests.
        builtin_names()
            .into_iter()
            .map(|n| Object::builtin(n).expect("built-in objects are valid"))
            .collect()
    }

    /// Builds and validates an object from its description.
    pub fn from_spec(spec: &ObjectSpec) -> Result<Object, ObjectError> {
        validate_name(&spec.name)?;
        let polygon = Polygon::from_xy(&spec.polygon)?;
        let pusher_radius = spec.pusher_radius.unwrap_or(DEFAULT_PUSHER_RADIUS);
        if !(pusher_radius.is_finite() && pusher_radius > 0.0 && pusher_radius <= 0.1) {
            return Err(ObjectError::BadPusherRadius(pusher_radius));
        }
        let com = match spec.com {
            None => polygon.centroid(),
            Some([x, y]) => {
                if !x.is_finite() || !y.is_finite() {
                    return Err(ObjectError::ComNonFinite);
                }
                let c = Point2::new(x, y);
                if !polygon.contains(c) {
                    return Err(ObjectError::ComOutside { x, y });
                }
                c
            }
        };
        let (limit_surface, h_derived) = match spec.h {
            None => (LimitSurface::from_footprint(&polygon, com), true),
            Some(h) if h.is_finite() && h > 0.0 => (LimitSurface::with_h(h), false),
            Some(h) => return Err(ObjectError::BadH(h)),
        };
        let push_points = match &spec.push_points {
            Some(PushPointsSpec::Given(points)) => validate_push_points(&polygon, points, pusher_radius)?,
            Some(PushPointsSpec::Generate { count }) => generate_push_points(&polygon, *count, pusher_radius)?,
            None => generate_push_points(&polygon, DEFAULT_PUSH_POINT_COUNT, pusher_radius)?,
        };
        Ok(Object {
            name: spec.name.clone(),
            polygon,
            com,
            limit_surface,
            h_derived,
            pusher_radius,
            push_points,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// The footprint in {B}.
    pub fn polygon(&self) -> &Polygon {
        &self.polygon
    }

    /// Centre of mass in {B}.
    pub fn com(&self) -> Point2<f64> {
        self.com
    }

    pub fn limit_surface(&self) -> LimitSurface {
        self.limit_surface
    }

    /// Whether `h` was derived from the footprint (not overridden).
    pub fn h_derived(&self) -> bool {
        self.h_derived
    }

    pub fn pusher_radius(&self) -> f64 {
        self.pusher_radius
    }

    pub fn push_points(&self) -> &[PushPoint] {
        &self.push_points
    }

    pub fn push_point(&self, id: u32) -> Option<&PushPoint> {
        self.push_points.iter().find(|p| p.id == id)
    }

    /// The Table 1 entry when this is one of the paper's objects.
    pub fn table1(&self) -> Option<&'static Table1Entry> {
        TABLE1.iter().find(|e| e.name == self.name)
    }

    /// A copy with a different limit surface (an `h` override).
    pub fn with_h(&self, h: f64) -> Result<Object, ObjectError> {
        if !(h.is_finite() && h > 0.0) {
            return Err(ObjectError::BadH(h));
        }
        let mut o = self.clone();
        o.limit_surface = LimitSurface::with_h(h);
        o.h_derived = false;
        Ok(o)
    }

    /// The description this object can be rebuilt from.
    pub fn to_spec(&self) -> ObjectSpec {
        ObjectSpec {
            name: self.name.clone(),
            polygon: self.polygon.to_xy(),
            com: Some([self.com.x, self.com.y]),
            h: if self.h_derived {
                None
            } else {
                Some(self.limit_surface.h)
            },
            pusher_radius: Some(self.pusher_radius),
            push_points: Some(PushPointsSpec::Given(
                self.push_points.iter().map(|p| [p.position.x, p.position.y]).collect(),
            )),
        }
    }
}

fn validate_name(name: &str) -> Result<(), ObjectError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if ok {
        Ok(())
    } else {
        Err(ObjectError::BadName(name.to_string()))
    }
}

/// Whether a disk of radius `r` touching the boundary at `p` (unit inward
/// normal `n`) stays clear of the rest of the polygon.
pub fn reachable(polygon: &Polygon, p: Point2<f64>, n: Vector2<f64>, r: f64) -> bool {
    let centre = p - n * r;
    polygon.signed_distance(centre) >= r * (1.0 - 1e-6)
}

/// Arc-length distance along the boundary from a point on edge `edge` at
/// parameter `t` to the nearest vertex.
fn vertex_clearance(polygon: &Polygon, edge: usize, t: f64) -> (usize, f64) {
    let (a, b) = polygon.edge(edge);
    let len = (b - a).norm();
    let n = polygon.len();
    if t * len <= (1.0 - t) * len {
        (edge, t * len)
    } else {
        ((edge + 1) % n, (1.0 - t) * len)
    }
}

fn validate_push_points(polygon: &Polygon, points: &[[f64; 2]], r: f64) -> Result<Vec<PushPoint>, ObjectError> {
    if points.is_empty() || points.len() > MAX_PUSH_POINTS {
        return Err(ObjectError::BadPushPointCount(format!(
            "need 1 to {MAX_PUSH_POINTS} push points, got {}",
            points.len()
        )));
    }
    let mut out = Vec::with_capacity(points.len());
    for (index, &[x, y]) in points.iter().enumerate() {
        if !x.is_finite() || !y.is_finite() {
            return Err(ObjectError::PushPointNonFinite { index });
        }
        let q = Point2::new(x, y);
        let bp = polygon.project_to_boundary(q);
        if bp.distance > ON_BOUNDARY_TOLERANCE {
            return Err(ObjectError::PushPointOffBoundary {
                index,
                x,
                y,
                distance_m: bp.distance,
                tolerance_m: ON_BOUNDARY_TOLERANCE,
            });
        }
        let (vertex, clearance) = vertex_clearance(polygon, bp.edge, bp.t);
        if clearance < MIN_VERTEX_CLEARANCE {
            return Err(ObjectError::PushPointAtVertex {
                index,
                x,
                y,
                vertex,
                distance_m: clearance,
                min_m: MIN_VERTEX_CLEARANCE,
            });
        }
        let normal = polygon.inward_normal(bp.edge);
        if !reachable(polygon, bp.point, normal, r) {
            return Err(ObjectError::PushPointUnreachable {
                index,
                x,
                y,
                radius_m: r,
            });
        }
        out.push(PushPoint {
            id: index as u32 + 1,
            position: bp.point,
            normal,
            edge: bp.edge,
        });
    }
    Ok(out)
}

/// Generates `count` push points evenly along the part of the contour a
/// pusher of radius `r` can reach, keeping clear of convex vertices (where
/// the normal is undefined) and of concave corners (where the disk does not
/// fit). The reachable contour is sampled every 0.25 mm; the points sit at
/// the centres of `count` equal parts of its total length.
pub fn generate_push_points(polygon: &Polygon, count: usize, r: f64) -> Result<Vec<PushPoint>, ObjectError> {
    if count == 0 || count > MAX_PUSH_POINTS {
        return Err(ObjectError::BadPushPointCount(format!(
            "count must be 1 to {MAX_PUSH_POINTS}, got {count}"
        )));
    }
    const STEP: f64 = 0.000_25;
    // Reachable samples as (edge, t), each standing for STEP of contour.
    let mut samples: Vec<(usize, f64)> = Vec::new();
    for edge in 0..polygon.len() {
        let (a, b) = polygon.edge(edge);
        let len = (b - a).norm();
        let normal = polygon.inward_normal(edge);
        let k = (len / STEP).floor() as usize;
        for i in 0..k {
            let t = (i as f64 + 0.5) / k as f64;
            let s = t * len;
            if s < GENERATED_VERTEX_CLEARANCE || len - s < GENERATED_VERTEX_CLEARANCE {
                continue;
            }
            if reachable(polygon, a + (b - a) * t, normal, r) {
                samples.push((edge, t));
            }
        }
    }
    if samples.len() < count {
        return Err(ObjectError::NotEnoughContour {
            asked: count,
            fit: samples.len(),
        });
    }
    let mut out = Vec::with_capacity(count);
    for j in 0..count {
        let idx = ((j as f64 + 0.5) * samples.len() as f64 / count as f64).floor() as usize;
        let (edge, t) = samples[idx.min(samples.len() - 1)];
        let (a, b) = polygon.edge(edge);
        out.push(PushPoint {
            id: j as u32 + 1,
            position: a + (b - a) * t,
            normal: polygon.inward_normal(edge),
            edge,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_objects_match_table1() {
        for entry in &TABLE1 {
            let obj = Object::builtin(entry.name).unwrap();
            let com = Point2::new(entry.com[0], entry.com[1]);
            let err = (obj.polygon().centroid() - com).norm();
            assert!(
                err <= 0.003,
                "{}: centroid {:?} is {err} m from Table 1's CoM",
                entry.name,
                obj.polygon().centroid()
            );
            for (i, p) in entry.points.iter().enumerate() {
                let q = Point2::new(p[0], p[1]);
                let bp = obj.polygon().project_to_boundary(q);
                assert!(
                    bp.distance <= 0.001,
                    "{} #{}: {} m off the boundary",
                    entry.name,
                    i + 1,
                    bp.distance
                );
                let nearest_vertex = obj
                    .polygon()
                    .vertices()
                    .iter()
                    .map(|v| (v - q).norm())
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    nearest_vertex >= 0.002,
                    "{} #{} is {nearest_vertex} m from a vertex",
                    entry.name,
                    i + 1
                );
                let pp = obj.push_point(i as u32 + 1).unwrap();
                assert!((pp.position - q).norm() <= 0.001);
            }
        }
    }

    #[test]
    fn unknown_object_is_named() {
        let err = Object::builtin("hexagon").unwrap_err();
        assert_eq!(
            err.to_string(),
            "object: unknown built-in object \"hexagon\"; known objects are T, L, triangle, trapezoid"
        );
        assert_eq!(Object::builtin("t").unwrap().name(), "T");
    }

    fn l_spec() -> ObjectSpec {
        ObjectSpec {
            name: "ell".into(),
            polygon: vec![
                [0.0, 0.0],
                [0.1, 0.0],
                [0.1, 0.05],
                [0.05, 0.05],
                [0.05, 0.1],
                [0.0, 0.1],
            ],
            com: None,
            h: None,
            pusher_radius: None,
            push_points: None,
        }
    }

    #[test]
    fn generated_points_are_on_reachable_contour() {
        let mut spec = l_spec();
        spec.push_points = Some(PushPointsSpec::Generate { count: 12 });
        let obj = Object::from_spec(&spec).unwrap();
        assert_eq!(obj.push_points().len(), 12);
        let concave = Point2::new(0.05, 0.05);
        for p in obj.push_points() {
            let bp = obj.polygon().project_to_boundary(p.position);
            assert!(bp.distance < 1e-12);
            // Clear of every vertex, and a disk of radius r fits at a concave
            // corner of 90° only from r away.
            for v in obj.polygon().vertices() {
                assert!((v - p.position).norm() >= GENERATED_VERTEX_CLEARANCE - 1e-9);
            }
            assert!((p.position - concave).norm() >= 0.012 - 3e-4, "{:?}", p.position);
            assert!(reachable(obj.polygon(), p.position, p.normal, 0.012));
        }
        // Evenly spread: consecutive ids differ by similar contour length.
        let ids: std::collections::HashSet<_> = obj.push_points().iter().map(|p| p.edge).collect();
        assert_eq!(ids.len(), 6, "every edge of the L gets push points");
    }

    #[test]
    fn given_points_are_validated() {
        let mut spec = l_spec();
        spec.push_points = Some(PushPointsSpec::Given(vec![[0.05, 0.0], [0.05, 0.03]]));
        let err = Object::from_spec(&spec).unwrap_err();
        assert!(
            matches!(err, ObjectError::PushPointOffBoundary { index: 1, .. }),
            "{err}"
        );
        assert!(err.to_string().starts_with("push_points[1]:"));

        spec.push_points = Some(PushPointsSpec::Given(vec![[0.1, 0.0005]]));
        assert!(matches!(
            Object::from_spec(&spec),
            Err(ObjectError::PushPointAtVertex {
                index: 0,
                vertex: 1,
                ..
            })
        ));

        // 5 mm from the concave corner: a 12 mm disk does not fit there.
        spec.push_points = Some(PushPointsSpec::Given(vec![[0.055, 0.05]]));
        assert!(matches!(
            Object::from_spec(&spec),
            Err(ObjectError::PushPointUnreachable { index: 0, .. })
        ));

        spec.push_points = Some(PushPointsSpec::Given(vec![[0.08, 0.05]]));
        let obj = Object::from_spec(&spec).unwrap();
        assert!((obj.push_points()[0].normal - Vector2::new(0.0, -1.0)).norm() < 1e-15);
    }

    #[test]
    fn spec_fields_are_checked() {
        let mut spec = l_spec();
        spec.name = "bad name!".into();
        assert!(matches!(Object::from_spec(&spec), Err(ObjectError::BadName(_))));
        let mut spec = l_spec();
        spec.com = Some([0.09, 0.09]);
        assert_eq!(
            Object::from_spec(&spec).unwrap_err().to_string(),
            "com: (0.09, 0.09) is not inside the polygon"
        );
        let mut spec = l_spec();
        spec.h = Some(-1.0);
        assert!(matches!(Object::from_spec(&spec), Err(ObjectError::BadH(_))));
        let mut spec = l_spec();
        spec.pusher_radius = Some(0.0);
        assert!(matches!(Object::from_spec(&spec), Err(ObjectError::BadPusherRadius(_))));
        let json = r#"{"name": "x", "polygon": [[0,0],[0.1,0],[0,0.1]], "colour": "red"}"#;
        let e = serde_json::from_str::<ObjectSpec>(json).unwrap_err();
        assert!(e.to_string().contains("colour"), "{e}");
    }

    #[test]
    fn spec_round_trip() {
        let t = Object::builtin("T").unwrap();
        let again = Object::from_spec(&t.to_spec()).unwrap();
        assert_eq!(again.push_points().len(), 6);
        assert!((again.limit_surface().h - t.limit_surface().h).abs() < 1e-15);
        for (a, b) in t.push_points().iter().zip(again.push_points()) {
            assert!((a.position - b.position).norm() < 1e-15);
        }
    }
}
