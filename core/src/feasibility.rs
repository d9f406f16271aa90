//! Which push points may be chosen now.
//!
//! A selector that picks a point the pusher cannot get to wastes the
//! episode (live, the cell refuses the approach and the episode aborts).
//! So before every decision the executor works out, for every push point,
//! whether
//!
//! 1. its **approach** — the pusher centre `r + clearance` outside the point
//!    along the outward normal, on the measured pose, where the pusher is
//!    lowered (or arrives, in the plane) before it closes in — is inside the
//!    workspace (which bounds the pusher centre, docs/cell-protocol.md) by
//!    [`WORKSPACE_MARGIN`] and
//!    clear of the whole footprint (a point near a concave corner may not
//!    be);
//! 2. a planar pusher has a collision-free **path** to it around the object
//!    whose every waypoint is inside the workspace by [`WORKSPACE_MARGIN`]
//!    (a lifting pusher moves in a straight line between two points of the
//!    convex workspace);
//! 3. it does not **repeat a stalled round**: a round from this point that
//!    did not move the object (the pusher pushed less than
//!    [`NO_MOVE_POSITION`], or the object moved less than it and
//!    [`NO_MOVE_ANGLE`]) from (nearly) the same measured state
//!    ([`SAME_STATE_POSITION`], [`SAME_STATE_ANGLE`]) would do the same
//!    again, so that point is masked from that state on. This is what ends
//!    the "70 lift/move/lower cycles and no push" loop for every selector:
//!    the greedy look-ahead and the policy's argmax both see the mask.
//!
//! The learned policy's argmax, its ε-greedy exploration and its training
//! use the same mask. An episode is aborted only when no point is feasible,
//! with every point's reason.
//!
//! The margin is there because a plant plans the relocation again on a
//! fresher pose than the decision's (live: the mean of the samples since
//! the pusher stopped): noise and settling move a path that grazed the
//! edge out of the workspace. Should the plant still find the point out of
//! reach ([`crate::plant::PlantError::Unreachable`]), nothing moves, the
//! round is `unreachable` and unplayed, and the point is masked from that
//! state like a stalled round, so the next decision picks another.

use crate::geometry::{Pose, wrap_angle};
use crate::object::Object;
use crate::relocation::{self, RelocationMode};
use crate::sim::Workspace;
use nalgebra::Point2;
use std::fmt;

/// A round that moved the object less than this (m) and
/// [`NO_MOVE_ANGLE`] did not move it.
pub const NO_MOVE_POSITION: f64 = 0.001;
/// 0.5° (rad).
pub const NO_MOVE_ANGLE: f64 = 0.0087;
/// Two measured states closer than this (m) and [`SAME_STATE_ANGLE`] are
/// the same state for the stall memory (a few mocap noise σ).
pub const SAME_STATE_POSITION: f64 = 0.003;
/// 2° (rad).
pub const SAME_STATE_ANGLE: f64 = 0.035;
/// The approach position must keep the pusher this far (m) from every
/// part of the footprint (two mocap noise σ of 0.5 mm).
pub const MIN_APPROACH_GAP: f64 = 0.001;

/// How far inside the workspace (m) a point's approach and planar path
/// must be when judged: more than the pose a plant plans on can differ from
/// the decision's (mocap noise 0.5 mm, an object settling by a millimetre
/// or two after a push).
pub const WORKSPACE_MARGIN: f64 = 0.003;

/// Whether `p` is inside `w` by [`WORKSPACE_MARGIN`].
fn well_inside(w: &Workspace, p: Point2<f64>) -> bool {
    let m = WORKSPACE_MARGIN;
    p.x >= w.min[0] + m && p.x <= w.max[0] - m && p.y >= w.min[1] + m && p.y <= w.max[1] - m
}

/// Why a point cannot be chosen now.
#[derive(Debug, Clone, PartialEq)]
pub enum Infeasible {
    /// The approach position is outside the workspace.
    ApproachOutside { x: f64, y: f64 },
    /// The approach position is closer to the footprint than the pusher
    /// radius plus [`MIN_APPROACH_GAP`] (a concave corner).
    ApproachBlocked { gap: f64 },
    /// A planar pusher has no collision-free path to the point.
    NoPath,
    /// The planar path leaves the workspace at this waypoint.
    PathOutside { x: f64, y: f64 },
    /// A round from this point did not move the object from this state.
    RepeatsStall { from: [f64; 3] },
}

impl fmt::Display for Infeasible {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Infeasible::ApproachOutside { x, y } => {
                write!(f, "approach ({x:.4}, {y:.4}) is outside the workspace")
            }
            Infeasible::ApproachBlocked { gap } => {
                write!(f, "approach is {:.1} mm from the footprint (concave corner)", gap * 1e3)
            }
            Infeasible::NoPath => write!(f, "no collision-free planar path"),
            Infeasible::PathOutside { x, y } => {
                write!(f, "planar path leaves the workspace at ({x:.4}, {y:.4})")
            }
            Infeasible::RepeatsStall { from } => write!(
                f,
                "a round from it did not move the object from ({:.4}, {:.4}, {:.3})",
                from[0], from[1], from[2]
            ),
        }
    }
}

/// The verdict for every push point of an object, in the object's order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Feasibility {
    points: Vec<(u32, Option<Infeasible>)>,
}

impl Feasibility {
    /// Every point of `object` feasible.
    pub fn all(object: &Object) -> Feasibility {
        Feasibility {
            points: object.push_points().iter().map(|p| (p.id, None)).collect(),
        }
    }

    pub fn is_feasible(&self, id: u32) -> bool {
        self.points.iter().any(|(i, why)| *i == id && why.is_none())
    }

    /// Why `id` is infeasible (`None` if it is feasible or unknown).
    pub fn reason(&self, id: u32) -> Option<&Infeasible> {
        self.points.iter().find(|(i, _)| *i == id).and_then(|(_, w)| w.as_ref())
    }

    /// One flag per push point, in the object's order (the policy's output
    /// order).
    pub fn mask(&self) -> Vec<bool> {
        self.points.iter().map(|(_, w)| w.is_none()).collect()
    }

    pub fn any(&self) -> bool {
        self.points.iter().any(|(_, w)| w.is_none())
    }

    /// Every infeasible point and why, e.g. `point 1: approach (…) is
    /// outside the workspace; point 3: …`.
    pub fn describe(&self) -> String {
        let parts: Vec<String> = self
            .points
            .iter()
            .filter_map(|(id, w)| w.as_ref().map(|w| format!("point {id}: {w}")))
            .collect();
        if parts.is_empty() {
            "every point is feasible".into()
        } else {
            parts.join("; ")
        }
    }
}

/// Rounds that did not move the object, and the states they started from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StallMemory {
    entries: Vec<(u32, Pose)>,
}

impl StallMemory {
    /// Remembers a round from `point` that started at `start` and ended at
    /// `finish`, the pusher travelling `pushed` (m) while pushing, if it did
    /// not move the object: if it pushed less than [`NO_MOVE_POSITION`]
    /// (the MPC's best input from there was to stay put), or the measured
    /// pose moved less than [`NO_MOVE_POSITION`] and [`NO_MOVE_ANGLE`]. The
    /// pushed distance is the pusher's own, exact position; two noisy
    /// measurements of an object at rest differ by more than 1 mm about a
    /// third of the time under 0.5 mm mocap noise, so the poses alone let
    /// a round that never touched the object pass for one that moved it.
    pub fn note(&mut self, point: u32, start: Pose, finish: Pose, pushed: f64) {
        let moved = pushed >= NO_MOVE_POSITION
            && ((finish.x - start.x).hypot(finish.y - start.y) >= NO_MOVE_POSITION
                || wrap_angle(finish.theta - start.theta).abs() >= NO_MOVE_ANGLE);
        if !moved {
            self.entries.push((point, start));
        }
    }

    /// The start of a stalled round from `point` near `pose`, if any.
    pub fn repeats(&self, point: u32, pose: &Pose) -> Option<Pose> {
        self.entries
            .iter()
            .find(|(p, s)| {
                *p == point
                    && (s.x - pose.x).hypot(s.y - pose.y) < SAME_STATE_POSITION
                    && wrap_angle(s.theta - pose.theta).abs() < SAME_STATE_ANGLE
            })
            .map(|(_, s)| *s)
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// What feasibility is judged against.
#[derive(Debug, Clone, Copy)]
pub struct FeasibilityInput<'a> {
    pub object: &'a Object,
    pub pusher_radius: f64,
    /// Approach clearance beyond the radius (m).
    pub clearance: f64,
    pub workspace: Workspace,
    pub mode: RelocationMode,
    /// Measured pose of {B}.
    pub pose: Pose,
    /// Where the pusher is, if it is on the table (planar paths start
    /// there); `None` when it is parked lifted above the first point.
    pub pusher: Option<Point2<f64>>,
    pub stalls: &'a StallMemory,
}

/// Judges every push point.
pub fn judge(input: &FeasibilityInput<'_>) -> Feasibility {
    let points = input
        .object
        .push_points()
        .iter()
        .map(|pp| {
            let why = judge_point(input, pp.id);
            (pp.id, why)
        })
        .collect();
    Feasibility { points }
}

fn judge_point(input: &FeasibilityInput<'_>, id: u32) -> Option<Infeasible> {
    let pp = input.object.push_point(id)?;
    let r = input.pusher_radius;
    let polygon = input.object.polygon();
    let approach_body = pp.position - pp.normal * (r + input.clearance);
    let approach = input.pose.to_world(approach_body);
    if !well_inside(&input.workspace, approach) {
        return Some(Infeasible::ApproachOutside {
            x: approach.x,
            y: approach.y,
        });
    }
    let gap = polygon.distance(approach_body) - r;
    if gap < MIN_APPROACH_GAP.min(input.clearance) {
        return Some(Infeasible::ApproachBlocked { gap });
    }
    if let (RelocationMode::Planar, Some(pusher)) = (input.mode, input.pusher) {
        let from = input.pose.to_body(pusher);
        let Some(path) = relocation::plan(polygon, r, from, approach_body, RelocationMode::Planar) else {
            return Some(Infeasible::NoPath);
        };
        if let Some(w) = path
            .waypoints
            .iter()
            .map(|w| input.pose.to_world(*w))
            .find(|w| !well_inside(&input.workspace, *w))
        {
            return Some(Infeasible::PathOutside { x: w.x, y: w.y });
        }
    }
    if let Some(s) = input.stalls.repeats(id, &input.pose) {
        return Some(Infeasible::RepeatsStall { from: s.as_array() });
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_round_that_never_pushed_is_a_stall_whatever_the_noisy_poses_say() {
        let mut m = StallMemory::default();
        // Two samples of an object at rest, 1.5 mm apart by noise alone.
        let start = Pose::new(0.0, 0.02, 0.1);
        let finish = Pose::new(0.0012, 0.0209, 0.1);
        m.note(4, start, finish, 0.0);
        assert_eq!(m.repeats(4, &Pose::new(0.0011, 0.0205, 0.1)), Some(start));
        assert_eq!(m.repeats(3, &start), None, "only the point that stalled is masked");
        // Far from that state the point may be tried again.
        assert_eq!(m.repeats(4, &Pose::new(0.01, 0.02, 0.1)), None);
    }

    #[test]
    fn a_round_that_pushed_and_moved_the_object_is_not_a_stall() {
        let mut m = StallMemory::default();
        let start = Pose::new(0.0, 0.02, 0.1);
        m.note(2, start, Pose::new(0.0, 0.015, 0.1), 0.005);
        assert!(m.is_empty());
        // Pushed, but the object did not follow (separation, or a push
        // against the table's friction that the object resisted).
        m.note(2, start, Pose::new(0.0002, 0.0201, 0.1), 0.004);
        assert_eq!(m.repeats(2, &start), Some(start));
    }
}
