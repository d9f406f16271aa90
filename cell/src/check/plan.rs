//! Where the checker may move the pusher: a straight "track" in the
//! workspace, at least the object clearance from the object's origin over
//! its whole length, and a path to it. The description has no footprint,
//! so the object is taken as a disk of radius `object_clearance` around its
//! mocap origin (docs/cell-protocol.md, "Checking your cell").

use crate::msg::Workspace;

/// A segment `start + s·dir`, `s` in `[0, length]`, clear of the object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Track {
    pub start: [f64; 2],
    pub dir: [f64; 2],
    pub length: f64,
}

impl Track {
    pub fn at(&self, s: f64) -> [f64; 2] {
        let s = s.clamp(0.0, self.length);
        [self.start[0] + s * self.dir[0], self.start[1] + s * self.dir[1]]
    }

    /// The parameter of the point of the track nearest to `p`.
    pub fn param(&self, p: [f64; 2]) -> f64 {
        let s = (p[0] - self.start[0]) * self.dir[0] + (p[1] - self.start[1]) * self.dir[1];
        s.clamp(0.0, self.length)
    }

    /// A point of the track `d` from `p`'s place on it, in the direction
    /// with more room (or as far as the track allows).
    pub fn away(&self, p: [f64; 2], d: f64) -> [f64; 2] {
        let s = self.param(p);
        if self.length - s >= s {
            self.at(s + d)
        } else {
            self.at(s - d)
        }
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The smallest distance from `o` to the segment `a`–`b`.
pub(crate) fn segment_distance(a: [f64; 2], b: [f64; 2], o: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let l2 = d[0] * d[0] + d[1] * d[1];
    let t = if l2 == 0.0 {
        0.0
    } else {
        (((o[0] - a[0]) * d[0] + (o[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0)
    };
    dist([a[0] + t * d[0], a[1] + t * d[1]], o)
}

/// Whether the segment `a`–`b` keeps `clearance` from `o`, or at least
/// never gets closer to it than `a` already is.
pub(crate) fn clear(a: [f64; 2], b: [f64; 2], o: [f64; 2], clearance: f64) -> bool {
    segment_distance(a, b, o) >= clearance.min(dist(a, o)) - 1e-9
}

fn inset(w: &Workspace, m: f64) -> Option<Workspace> {
    let r = Workspace {
        x_min: w.x_min + m,
        x_max: w.x_max - m,
        y_min: w.y_min + m,
        y_max: w.y_max - m,
    };
    (r.x_min < r.x_max && r.y_min < r.y_max).then_some(r)
}

fn corners(w: &Workspace) -> [[f64; 2]; 4] {
    [
        [w.x_min, w.y_min],
        [w.x_max, w.y_min],
        [w.x_max, w.y_max],
        [w.x_min, w.y_max],
    ]
}

/// The longest axis-aligned track from a corner of the workspace inset by
/// `margin`, every point at least `clearance` from `object`.
pub(crate) fn track(w: &Workspace, margin: f64, object: [f64; 2], clearance: f64) -> Option<Track> {
    let w = inset(w, margin)?;
    let mut best: Option<Track> = None;
    for c in corners(&w) {
        if dist(c, object) < clearance {
            continue;
        }
        let dx = if c[0] == w.x_min { 1.0 } else { -1.0 };
        let dy = if c[1] == w.y_min { 1.0 } else { -1.0 };
        for (dir, full) in [([dx, 0.0], w.x_max - w.x_min), ([0.0, dy], w.y_max - w.y_min)] {
            let far = [c[0] + full * dir[0], c[1] + full * dir[1]];
            // The longest prefix of the edge that keeps the clearance.
            let (mut lo, mut hi) = (0.0, full);
            if segment_distance(c, far, object) < clearance {
                for _ in 0..50 {
                    let mid = (lo + hi) / 2.0;
                    let p = [c[0] + mid * dir[0], c[1] + mid * dir[1]];
                    if segment_distance(c, p, object) >= clearance {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
            } else {
                lo = full;
            }
            if best.is_none_or(|b| lo > b.length) {
                best = Some(Track {
                    start: c,
                    dir,
                    length: lo,
                });
            }
        }
    }
    best
}

/// A path in the plane from `from` to `to` (at most one waypoint, a corner
/// of the workspace inset by `margin`) whose every segment is [`clear`].
pub(crate) fn path(
    w: &Workspace,
    margin: f64,
    from: [f64; 2],
    to: [f64; 2],
    object: [f64; 2],
    clearance: f64,
) -> Option<Vec<[f64; 2]>> {
    if clear(from, to, object, clearance) {
        return Some(vec![to]);
    }
    let w = inset(w, margin)?;
    corners(&w)
        .into_iter()
        .filter(|c| clear(from, *c, object, clearance) && clear(*c, to, object, clearance))
        .min_by(|a, b| (dist(from, *a) + dist(*a, to)).total_cmp(&(dist(from, *b) + dist(*b, to))))
        .map(|c| vec![c, to])
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: Workspace = Workspace {
        x_min: -0.3,
        x_max: 0.3,
        y_min: -0.3,
        y_max: 0.3,
    };

    #[test]
    fn the_track_keeps_the_clearance() {
        let o = [0.1, 0.1];
        let t = track(&W, 0.017, o, 0.15).unwrap();
        assert!(t.length > 0.4, "{t:?}");
        for i in 0..=100 {
            let p = t.at(t.length * i as f64 / 100.0);
            assert!(dist(p, o) >= 0.15 - 1e-9, "{p:?}");
            assert!(p[0].abs() <= 0.283 + 1e-12 && p[1].abs() <= 0.283 + 1e-12);
        }
        // An object in the middle of a small workspace leaves no room.
        let small = Workspace {
            x_min: -0.1,
            x_max: 0.1,
            y_min: -0.1,
            y_max: 0.1,
        };
        assert!(track(&small, 0.017, [0.0, 0.0], 0.15).is_none());
    }

    #[test]
    fn paths_go_around_the_object() {
        let o = [0.0, 0.0];
        let direct = path(&W, 0.017, [-0.25, -0.25], [-0.25, 0.25], o, 0.15).unwrap();
        assert_eq!(direct, vec![[-0.25, 0.25]]);
        let around = path(&W, 0.017, [-0.2, 0.0], [0.2, 0.0], o, 0.15);
        assert!(
            around.is_none() || around.as_ref().is_some_and(|p| p.len() == 2),
            "{around:?}"
        );
        // Moving away from an object the pusher is near is allowed.
        assert!(clear([0.05, 0.0], [0.2, 0.0], o, 0.15));
        assert!(!clear([0.2, 0.0], [0.05, 0.0], o, 0.15));
        let t = Track {
            start: [0.0, 0.0],
            dir: [1.0, 0.0],
            length: 0.1,
        };
        let a = t.away([0.02, 0.01], 0.03);
        assert!((a[0] - 0.05).abs() < 1e-12 && a[1] == 0.0, "{a:?}");
        assert!((t.away([0.08, 0.0], 0.03)[0] - 0.05).abs() < 1e-12);
        assert!((t.param([0.02, 0.01]) - 0.02).abs() < 1e-12);
    }
}
