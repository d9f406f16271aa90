//! A [`CellLink`] as the world of an episode: core's executor runs the same
//! rounds on a cell as in simulation.
//!
//! - **Measure**: the first mocap sample not used before (every decision
//!   and every MPC step works on a fresh sample).
//! - **Relocate**: on a pose filtered over the latest samples, LIFT, MOVE_TO
//!   the approach point `r + clearance` outside the push point, LOWER (or,
//!   in the plane, MOVE_TOs around the footprint); then one slow PUSH_STEP
//!   along the inward normal closes the clearance. Each motion waits for the
//!   cell to report it complete.
//! - **Push**: PUSH_STEP to the reported pusher position plus the MPC's
//!   displacement; wait until the cell reports it complete, then for a
//!   sample that arrived after that report.
//! - **Settle**: retreat the pusher clear, then average a window of fresh
//!   samples once the object is seen at rest; success is judged on that.
//!
//! Interruptions the cell recovers from (a hold on paused mocap, the cell's
//! own command timeout) end the motion early and the round goes on from a
//! fresh measurement; more than `max_recoveries` in a row abort.

use super::link::{CellLink, Interrupt};
use nalgebra::{Point2, Vector2};
use std::time::{Duration, Instant};
use switchpush_cell::Bounds;
use switchpush_cell::msg::{CommandMode, PusherHeight};
use switchpush_core::geometry::{Pose, wrap_angle};
use switchpush_core::object::Object;
use switchpush_core::plant::{Approach, Plant, PlantError, Settled, mean_pose};
use switchpush_core::relocation::{self, RelocationMode};
use switchpush_core::sim::Workspace;

/// A [`CellLink`] as the world of an episode.
pub struct LivePlant<'a> {
    pub(crate) link: &'a mut CellLink,
    object: &'a Object,
    /// Interruptions recovered from since the last completed motion.
    in_a_row: usize,
    /// When the last motion completed (the cell's report arrived).
    last_still: Option<Instant>,
}

impl<'a> LivePlant<'a> {
    pub fn new(link: &'a mut CellLink, object: &'a Object) -> LivePlant<'a> {
        LivePlant {
            link,
            object,
            in_a_row: 0,
            last_still: None,
        }
    }

    /// Records a recovered interruption, or aborts past the limit.
    fn recover(&mut self, reason: String) -> Result<(), PlantError> {
        self.in_a_row += 1;
        if self.in_a_row > self.link.config.max_recoveries {
            let n = self.link.config.max_recoveries;
            return Err(self
                .link
                .abort(format!("more than {n} interruptions in a row; the last: {reason}")));
        }
        tracing::warn!(cell = %self.link.keys.cell_id, "recovering: {reason}");
        self.link.recoveries.push(reason);
        Ok(())
    }

    /// Sends one motion and waits until the cell reports it complete
    /// (`Ok(true)`), or it was interrupted and recovered (`Ok(false)`).
    fn motion(&mut self, mode: CommandMode, x: f64, y: f64, speed: f64) -> Result<bool, PlantError> {
        let (px, py, _) = self.link.pusher_at();
        let seq = self.link.send(mode, x, y, speed)?;
        let v = speed.min(self.link.description.max_speed).max(1e-6);
        let travel = match mode {
            CommandMode::MoveTo | CommandMode::PushStep => (x - px).hypot(y - py).min(10.0) / v,
            _ => 2.0,
        };
        let deadline = Instant::now() + Duration::from_secs_f64(travel + 2.0);
        let want = match mode {
            CommandMode::Lift => Some(PusherHeight::Lifted),
            CommandMode::Lower => Some(PusherHeight::Lowered),
            _ => None,
        };
        let what = match mode {
            CommandMode::MoveTo | CommandMode::PushStep => {
                format!(
                    "the cell did not report {} to ({x:.4}, {y:.4}) complete",
                    mode.as_str_name()
                )
            }
            _ => format!("the cell did not report {} complete", mode.as_str_name()),
        };
        let r = self
            .link
            .wait_until(deadline, |l| l.completed(seq) && want.is_none_or(|h| l.height() == h));
        self.link.settle_command();
        match r {
            Ok(()) => {
                self.in_a_row = 0;
                self.last_still = self.link.pusher_at().2;
                Ok(true)
            }
            Err(Interrupt::Halted(reason)) => {
                self.recover(reason)?;
                self.last_still = None;
                Ok(false)
            }
            Err(Interrupt::Abort(e)) => Err(e),
            Err(Interrupt::Deadline) => Err(self.link.abort(format!("timeout: {what}"))),
        }
    }

    /// Waits for a mocap sample that arrived after `after`.
    fn sample_after(&mut self, after: Option<Instant>, what: &str) -> Result<(), PlantError> {
        let deadline = Instant::now() + self.link.config.mocap_lost + Duration::from_millis(100);
        match self.link.wait_until(deadline, |l| {
            l.mocap.back().is_some_and(|(_, at)| after.is_none_or(|a| *at > a))
        }) {
            Ok(()) | Err(Interrupt::Halted(_)) => Ok(()),
            Err(Interrupt::Abort(e)) => Err(e),
            Err(Interrupt::Deadline) => Err(self.link.abort(format!("timeout: {what}"))),
        }
    }

    /// The pose the relocation is planned on: the mean of the samples that
    /// arrived since the pusher last stopped (at most 12), else the latest.
    fn filtered_pose(&self) -> Pose {
        self.link
            .mean_since(self.last_still, 12)
            .map_or_else(|| self.link.pose(), |(p, _)| p)
    }

    /// One attempt at bringing the pusher to the approach point and closing
    /// in; `Ok(false)` if it was interrupted (try again).
    fn relocate_once(&mut self, approach: &Approach) -> Result<bool, PlantError> {
        self.link.poll()?;
        let pose = self.filtered_pose();
        let standoff_body = approach.target_body + approach.outward_body * approach.clearance;
        let standoff = pose.to_world(standoff_body);
        let touch = pose.to_world(approach.target_body);
        let speed = self.link.description.max_speed;
        let lift = matches!(approach.mode, RelocationMode::Lift { .. }) && self.link.description.can_lift;
        let workspace = self.link.description.workspace.unwrap_or_default();
        // Out of reach on this pose (fresher than the decision's): say so
        // before anything moves, so the executor picks another point.
        let out_of_reach = |what: &str, p: Point2<f64>| {
            tracing::info!(cell = %self.link.keys.cell_id, x = p.x, y = p.y, "{what} is outside the workspace on the settled pose: the point is out of reach from here");
            PlantError::Unreachable(format!(
                "the {what} ({:.4}, {:.4}), planned on the settled pose, is outside the workspace x [{}, {}], y [{}, {}]",
                p.x, p.y, workspace.x_min, workspace.x_max, workspace.y_min, workspace.y_max
            ))
        };
        if !workspace.contains(standoff.x, standoff.y, 0.0) {
            return Err(out_of_reach("approach", standoff));
        }
        if lift {
            if !self.motion(CommandMode::Lift, 0.0, 0.0, 0.0)?
                || !self.motion(CommandMode::MoveTo, standoff.x, standoff.y, speed)?
                || !self.motion(CommandMode::Lower, 0.0, 0.0, 0.0)?
            {
                return Ok(false);
            }
        } else {
            // In the plane, around the footprint, from wherever the pusher is.
            let r = self.pusher_radius();
            let from = pose.to_body(self.pusher());
            let Some(path) = relocation::plan(self.object.polygon(), r, from, standoff_body, RelocationMode::Planar)
            else {
                return Err(PlantError::Unreachable(
                    "no collision-free planar path to the push point from where the pusher is".into(),
                ));
            };
            if let Some(w) = path
                .waypoints
                .iter()
                .skip(1)
                .map(|w| pose.to_world(*w))
                .find(|w| !workspace.contains(w.x, w.y, 0.0))
            {
                return Err(out_of_reach("planar path's waypoint", w));
            }
            // Planned and checked first: then nothing moves for a point out
            // of reach.
            if self.link.height() != PusherHeight::Lowered
                && self.link.description.can_lift
                && !self.motion(CommandMode::Lower, 0.0, 0.0, 0.0)?
            {
                return Ok(false);
            }
            tracing::debug!(
                cell = %self.link.keys.cell_id,
                pose = ?pose.as_array(),
                pusher_body = ?[from.x, from.y],
                gap = self.object.polygon().signed_distance(from) - r,
                waypoints = ?path.waypoints.iter().map(|w| [w.x, w.y]).collect::<Vec<_>>(),
                "planar relocation path (in the object frame)"
            );
            for w in path.waypoints.iter().skip(1) {
                let w = pose.to_world(*w);
                if !self.motion(CommandMode::MoveTo, w.x, w.y, speed)? {
                    return Ok(false);
                }
            }
        }
        let approach_speed = self.link.config.approach_speed;
        self.motion(CommandMode::PushStep, touch.x, touch.y, approach_speed)
    }
}

impl Plant for LivePlant<'_> {
    /// The first sample not measured before: the latest one if it is new,
    /// else the next one to arrive (so every decision and every MPC step
    /// works on a fresh sample, e.g. right after a relocation).
    fn measure(&mut self) -> Result<Pose, PlantError> {
        self.link.poll()?;
        let last = self.link.last_measured_seq;
        if self.link.mocap.back().is_some_and(|(m, _)| Some(m.seq) == last) {
            let deadline = Instant::now() + self.link.config.mocap_lost + Duration::from_millis(100);
            match self
                .link
                .wait_until(deadline, |l| l.mocap.back().is_some_and(|(m, _)| Some(m.seq) != last))
            {
                Ok(()) | Err(Interrupt::Halted(_)) => {}
                Err(Interrupt::Abort(e)) => return Err(e),
                Err(Interrupt::Deadline) => return Err(self.link.abort("timeout: no fresh mocap sample".into())),
            }
        }
        self.link.last_measured_seq = self.link.mocap.back().map(|(m, _)| m.seq);
        self.link.pending_latency = self.link.mocap.back().map(|(_, at)| *at);
        self.link.measured_at = Some(Instant::now());
        Ok(self.link.pose())
    }

    fn truth(&self) -> Pose {
        self.link.pose()
    }

    fn pusher(&self) -> Point2<f64> {
        let (x, y, _) = self.link.pusher_at();
        Point2::new(x, y)
    }

    fn pusher_radius(&self) -> f64 {
        self.link.description.pusher_radius
    }

    fn relocate(&mut self, approach: &Approach) -> Result<(), PlantError> {
        self.link.pending_latency = None;
        let attempts = self.link.config.max_recoveries + 1;
        for _ in 0..attempts {
            if self.relocate_once(approach)? {
                // Samples from before the pusher arrived are history: the
                // round's first step waits for one taken after.
                self.link.last_measured_seq = self.link.mocap.back().map(|(m, _)| m.seq);
                return Ok(());
            }
        }
        Err(self.link.abort(format!("relocation interrupted {attempts} times")))
    }

    fn push(&mut self, displacement: Vector2<f64>, speed: f64) -> Result<(), PlantError> {
        let (px, py, _) = self.link.pusher_at();
        if displacement.norm() > 1e-7 {
            let (x, y) = (px + displacement.x, py + displacement.y);
            self.motion(CommandMode::PushStep, x, y, speed)?;
        }
        // The next step is solved on a sample that arrived after the cell
        // reported the step complete.
        let still = self.link.pusher_at().2;
        self.sample_after(still, "no mocap sample after a push step")
    }

    fn out_of_workspace(&self) -> bool {
        let p = self.link.pose();
        !self.link.in_workspace(p.x, p.y)
    }

    fn workspace(&self) -> Workspace {
        let w = self.link.description.workspace.unwrap_or_default();
        Workspace {
            min: [w.x_min, w.y_min],
            max: [w.x_max, w.y_max],
        }
    }

    /// Retreats the pusher in the plane (skipped if the retreat would leave
    /// the workspace), then waits for the object to be at rest: a window of
    /// `samples` fresh samples whose two halves' means agree within
    /// `settle_position` and `settle_angle` (insensitive to mocap noise,
    /// sensitive to drift). Not at rest within `settle_timeout`: the last
    /// window's mean, `settled = false`.
    fn settle(&mut self, retreat: Vector2<f64>, samples: usize) -> Result<Settled, PlantError> {
        let (px, py, _) = self.link.pusher_at();
        let (x, y) = (px + retreat.x, py + retreat.y);
        if retreat.norm() > 1e-7 && self.link.in_workspace(x, y) {
            let speed = self.link.config.approach_speed;
            self.motion(CommandMode::MoveTo, x, y, speed)?;
        }
        let since = self.link.pusher_at().2;
        let window = samples.max(8);
        let deadline = Instant::now() + self.link.config.settle_timeout;
        let (tol_p, tol_a) = (self.link.config.settle_position, self.link.config.settle_angle);
        let at_rest = |l: &CellLink| {
            let fresh: Vec<Pose> = l
                .mocap
                .iter()
                .rev()
                .filter(|(_, at)| since.is_none_or(|s| *at > s))
                .take(window)
                .map(|(m, _)| Pose::new(m.x, m.y, m.theta))
                .collect();
            if fresh.len() < window {
                return false;
            }
            let (a, b) = fresh.split_at(window / 2);
            let (Some(a), Some(b)) = (mean_pose(a), mean_pose(b)) else {
                return false;
            };
            (a.x - b.x).hypot(a.y - b.y) <= tol_p && wrap_angle(a.theta - b.theta).abs() <= tol_a
        };
        let settled = match self.link.wait_until(deadline, at_rest) {
            Ok(()) => true,
            // Not at rest in time, or interrupted: judge on what was seen.
            Err(Interrupt::Halted(_) | Interrupt::Deadline) => false,
            Err(Interrupt::Abort(e)) => return Err(e),
        };
        let poses = self.link.poses_since(since, window);
        Ok(Settled::of(&poses, settled).unwrap_or(Settled {
            pose: self.link.pose(),
            settled,
            samples: 1,
            standard_error: [0.0, 0.0],
        }))
    }
}
