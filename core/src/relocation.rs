//! Relocating the pusher between push points (DESIGN.md point 8).
//!
//! Switching push points moves the pusher. A cell that can lift goes over
//! the object: up, across in a straight line, down. A planar cell cannot, so
//! its pusher disk must go around the object: we plan a shortest path in the
//! object frame on a visibility graph whose nodes ring the footprint's
//! vertices at a clearance, keeping every point of the path at least the
//! pusher radius plus a margin away from the footprint (convex or not).
//! Relocation distance and time count in the episode metrics.

use crate::geometry::Polygon;
use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

/// How the pusher moves between push points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RelocationMode {
    /// Lift by `height` (m), move across, lower.
    Lift { height: f64 },
    /// Stay on the table and go around the object.
    Planar,
}

impl Default for RelocationMode {
    fn default() -> Self {
        RelocationMode::Lift { height: 0.03 }
    }
}

/// A planned relocation in the object frame {B}.
#[derive(Debug, Clone, PartialEq)]
pub struct RelocationPath {
    /// Waypoints of the disk centre, from the start to the approach point.
    pub waypoints: Vec<Point2<f64>>,
    /// Total pusher travel, including lifting and lowering (m).
    pub distance: f64,
    /// Whether the pusher was lifted.
    pub lifted: bool,
}

/// Clearance, beyond the pusher radius, kept by planar paths (m).
pub const PLANAR_MARGIN: f64 = 0.003;

/// Plans the pusher's move from `from` to `to` (disk centres in {B}) around
/// or over `polygon`. Returns `None` if no planar path exists (the target is
/// not reachable by the disk).
pub fn plan(
    polygon: &Polygon,
    radius: f64,
    from: Point2<f64>,
    to: Point2<f64>,
    mode: RelocationMode,
) -> Option<RelocationPath> {
    match mode {
        RelocationMode::Lift { height } => Some(RelocationPath {
            waypoints: vec![from, to],
            distance: (to - from).norm() + 2.0 * height.max(0.0),
            lifted: true,
        }),
        RelocationMode::Planar => plan_planar(polygon, radius, from, to),
    }
}

/// Whether the disk can slide from `a` to `b` keeping at least `clear`
/// from the polygon, checked every `spacing` along the segment.
fn segment_clear(polygon: &Polygon, a: Point2<f64>, b: Point2<f64>, clear: f64, spacing: f64) -> bool {
    let len = (b - a).norm();
    let n = ((len / spacing).ceil() as usize).max(1);
    (0..=n).all(|i| polygon.distance(a + (b - a) * (i as f64 / n as f64)) >= clear)
}

fn plan_planar(polygon: &Polygon, radius: f64, from: Point2<f64>, to: Point2<f64>) -> Option<RelocationPath> {
    // Between graph nodes the disk keeps `radius + margin`, checked every
    // margin/4 so that it cannot dip below `radius` in between. The two ends
    // may touch the object, so edges to them need only `radius`, checked
    // every 0.1 mm.
    let clear = radius + PLANAR_MARGIN;
    // An end that already overlaps a little (a wedged pusher) must not get
    // worse on its way out.
    let touch_from = (radius * (1.0 - 1e-6)).min(polygon.distance(from) - 1e-9);
    let touch_to = (radius * (1.0 - 1e-6)).min(polygon.distance(to) - 1e-9);
    let ring = 2.0 * clear;
    let mut nodes = vec![from, to];
    let verts = polygon.vertices();
    let n = verts.len();
    for i in 0..n {
        let prev = verts[(i + n - 1) % n];
        let v = verts[i];
        let next = verts[(i + 1) % n];
        let e1 = (v - prev).normalize();
        let e2 = (next - v).normalize();
        // Outward directions: both edge normals and their bisector.
        let n1 = Vector2::new(e1.y, -e1.x);
        let n2 = Vector2::new(e2.y, -e2.x);
        for dir in [n1, n2, (n1 + n2).try_normalize(1e-12).unwrap_or(n1)] {
            for k in [0.75, 1.0, 1.5] {
                let p = v + dir * ring * k;
                if polygon.distance(p) >= clear {
                    nodes.push(p);
                }
            }
        }
    }
    // Points backed off from the ends along their local outward direction.
    for end in [from, to] {
        let bp = polygon.project_to_boundary(end);
        let d = end - bp.point;
        let dir = if d.norm() > 1e-12 {
            d / d.norm()
        } else {
            -polygon.inward_normal(bp.edge)
        };
        for k in [1.1, 1.5, 2.5] {
            let p = bp.point + dir * clear * k;
            if polygon.distance(p) >= clear {
                nodes.push(p);
            }
        }
    }
    let m = nodes.len();
    let edge_ok = |u: usize, v: usize| {
        if u == 0 || v == 0 {
            segment_clear(polygon, nodes[u], nodes[v], touch_from, 1e-4)
        } else if u == 1 || v == 1 {
            segment_clear(polygon, nodes[u], nodes[v], touch_to, 1e-4)
        } else {
            segment_clear(polygon, nodes[u], nodes[v], clear, PLANAR_MARGIN / 4.0)
        }
    };
    // Dijkstra on the visibility graph (m is small: a few nodes per vertex).
    let mut dist = vec![f64::INFINITY; m];
    let mut prev: Vec<Option<usize>> = vec![None; m];
    let mut done = vec![false; m];
    dist[0] = 0.0;
    for _ in 0..m {
        let Some(u) = (0..m)
            .filter(|&i| !done[i] && dist[i].is_finite())
            .min_by(|&i, &j| dist[i].total_cmp(&dist[j]))
        else {
            break;
        };
        done[u] = true;
        if u == 1 {
            break;
        }
        for v in 0..m {
            if done[v] || v == u {
                continue;
            }
            let w = (nodes[v] - nodes[u]).norm();
            if dist[u] + w < dist[v] && edge_ok(u, v) {
                dist[v] = dist[u] + w;
                prev[v] = Some(u);
            }
        }
    }
    if !dist[1].is_finite() {
        return None;
    }
    let mut path = vec![nodes[1]];
    let mut cur = 1;
    while let Some(p) = prev[cur] {
        path.push(nodes[p]);
        cur = p;
    }
    path.reverse();
    Some(RelocationPath {
        waypoints: path,
        distance: dist[1],
        lifted: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn u_shape() -> Polygon {
        Polygon::from_xy(&[
            [0.0, 0.0],
            [0.12, 0.0],
            [0.12, 0.1],
            [0.08, 0.1],
            [0.08, 0.04],
            [0.04, 0.04],
            [0.04, 0.1],
            [0.0, 0.1],
        ])
        .unwrap()
    }

    #[test]
    fn lift_goes_straight_over() {
        let p = u_shape();
        let r = plan(
            &p,
            0.012,
            Point2::new(0.06, -0.012),
            Point2::new(0.06, 0.112),
            RelocationMode::Lift { height: 0.03 },
        )
        .unwrap();
        assert!(r.lifted);
        assert!((r.distance - (0.124 + 0.06)).abs() < 1e-12);
    }

    #[test]
    fn planar_paths_join_every_pair_of_paper_push_points() {
        for obj in crate::Object::builtins() {
            let r = obj.pusher_radius();
            for a in obj.push_points() {
                for b in obj.push_points() {
                    let p = plan(
                        obj.polygon(),
                        r,
                        a.pusher_centre(r),
                        b.pusher_centre(r),
                        RelocationMode::Planar,
                    );
                    let p = p.unwrap_or_else(|| panic!("{}: no path #{} -> #{}", obj.name(), a.id, b.id));
                    let straight = (b.pusher_centre(r) - a.pusher_centre(r)).norm();
                    assert!(p.distance >= straight - 1e-12);
                }
            }
        }
    }

    #[test]
    fn planar_path_goes_around_and_keeps_clear() {
        let p = u_shape();
        // From below the base to the floor of the slot between the arms.
        let from = Point2::new(0.06, -0.012);
        let to = Point2::new(0.06, 0.052);
        let r = plan(&p, 0.012, from, to, RelocationMode::Planar).unwrap();
        assert!(!r.lifted);
        assert_eq!(r.waypoints.first(), Some(&from));
        assert_eq!(r.waypoints.last(), Some(&to));
        // Around an arm: longer than the straight line through the object,
        // at least down-around-up the 0.1 m tall arm.
        assert!(r.distance > 0.2, "{}", r.distance);
        // Every point of the path keeps the disk off the object.
        for w in r.waypoints.windows(2) {
            for i in 0..=200 {
                let q = w[0] + (w[1] - w[0]) * (i as f64 / 200.0);
                assert!(
                    p.distance(q) >= 0.012 * (1.0 - 1e-6) - 1e-7,
                    "{q:?} at {}",
                    p.distance(q)
                );
            }
        }
    }
}
