//! The world an [`crate::executor::Executor`] acts on.
//!
//! An episode needs three things from the world: a measurement of the
//! object's pose, a way to bring the pusher to a push point, and a way to
//! push. The quasi-static [`Simulator`] is one [`Plant`]; a lab cell on the
//! network (the worker's live executor) is another. The executor's rounds
//! (selector, relocation, MPC inside the MCR) are the same for both, so a
//! policy trained in simulation runs unchanged on a cell.

use crate::error::SimError;
use crate::geometry::Pose;
use crate::relocation::RelocationMode;
use crate::sim::{Simulator, Workspace};
use nalgebra::{Point2, Vector2};
use thiserror::Error;

/// Why a plant could not do what it was asked.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlantError {
    /// A bad request to the simulator (a non-finite displacement, …).
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The world stopped the episode: stale measurements, a lost cell, a
    /// cancel. The pusher has been halted; the reason is recorded in the
    /// episode, which ends as aborted.
    #[error("aborted: {0}")]
    Aborted(String),
    /// The pusher cannot be brought to the point from where things are now
    /// (live: the relocation planned on the settled pose leaves the
    /// workspace, or no collision-free path exists). Nothing moved; the
    /// round is unplayed (`unreachable`) and the point masked from this
    /// state, and the episode goes on with another point.
    #[error("unreachable: {0}")]
    Unreachable(String),
}

/// Where a round's pusher must go: the disk centre touching the chosen push
/// point, in {B}, and the planned path to it in {W} (from the measured
/// pose; empty for the first round).
#[derive(Debug, Clone, PartialEq)]
pub struct Approach {
    /// Disk centre touching the push point, in {B}.
    pub target_body: Point2<f64>,
    /// Outward normal of the object at the push point, in {B}.
    pub outward_body: Vector2<f64>,
    /// Waypoints in {W}, start and end included; empty when the pusher
    /// starts lifted above the first point.
    pub path_world: Vec<Point2<f64>>,
    pub mode: RelocationMode,
    /// How far beyond touching (m) a cell brings the pusher before it
    /// closes in on the point (where a lifting cell lowers it).
    pub clearance: f64,
}

/// A settled, filtered estimate of the object's pose, taken with the
/// pusher halted and clear of the object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settled {
    /// The estimate of the pose of {B} (mean of the window; circular mean
    /// for θ).
    pub pose: Pose,
    /// Whether the object was seen at rest (a window of fresh samples
    /// within the spread limits) before the settle timeout.
    pub settled: bool,
    /// How many samples the estimate averages.
    pub samples: usize,
    /// Standard error of the estimate from the samples' spread: position
    /// (m, of the 2-D mean) and angle (rad). Success needs the estimate
    /// within the tolerance less twice these (a noise-only one-sided
    /// confidence of about 97.7 % that the true pose is within it).
    pub standard_error: [f64; 2],
}

impl Settled {
    /// The estimate from a window of measurements: their mean pose and
    /// its standard error; `None` for no poses.
    pub fn of(poses: &[Pose], settled: bool) -> Option<Settled> {
        let pose = mean_pose(poses)?;
        let n = poses.len() as f64;
        let standard_error = if poses.len() < 2 {
            [0.0, 0.0]
        } else {
            let var_p = poses
                .iter()
                .map(|p| (p.x - pose.x).powi(2) + (p.y - pose.y).powi(2))
                .sum::<f64>()
                / (n - 1.0);
            let var_a = poses
                .iter()
                .map(|p| crate::geometry::wrap_angle(p.theta - pose.theta).powi(2))
                .sum::<f64>()
                / (n - 1.0);
            [(var_p / n).sqrt(), (var_a / n).sqrt()]
        };
        Some(Settled {
            pose,
            settled,
            samples: poses.len(),
            standard_error,
        })
    }
}

/// The mean of poses, θ by its circular mean. `None` for no poses.
pub fn mean_pose(poses: &[Pose]) -> Option<Pose> {
    if poses.is_empty() {
        return None;
    }
    let n = poses.len() as f64;
    let (x, y) = poses.iter().fold((0.0, 0.0), |(x, y), p| (x + p.x, y + p.y));
    let (s, c) = poses
        .iter()
        .fold((0.0, 0.0), |(s, c), p| (s + p.theta.sin(), c + p.theta.cos()));
    Some(Pose::new(x / n, y / n, s.atan2(c)))
}

/// The world an episode runs in.
pub trait Plant {
    /// The latest measurement of the pose of {B} in {W}.
    fn measure(&mut self) -> Result<Pose, PlantError>;

    /// The best-known true pose, for the recorded trajectory: the
    /// simulator's ground truth, or a cell's latest measurement.
    fn truth(&self) -> Pose;

    /// The pusher disk's centre in {W}.
    fn pusher(&self) -> Point2<f64>;

    fn pusher_radius(&self) -> f64;

    /// Brings the pusher to the push point, ready to push from it.
    fn relocate(&mut self, approach: &Approach) -> Result<(), PlantError>;

    /// Moves the pusher by `displacement` (in {W}) at `speed` (m/s),
    /// pushing the object if it is in the way; returns when the move is
    /// done and a measurement after it is available.
    fn push(&mut self, displacement: Vector2<f64>, speed: f64) -> Result<(), PlantError>;

    /// Whether the object's origin has left the workspace.
    fn out_of_workspace(&self) -> bool;

    /// The workspace: it bounds the pusher centre and the object's origin.
    fn workspace(&self) -> Workspace;

    /// Halts the pusher, moves it by `retreat` (in {W}, away from the
    /// object), and returns a settled, filtered estimate of the object's
    /// pose from `samples` fresh measurements. Success is judged on it.
    fn settle(&mut self, retreat: Vector2<f64>, samples: usize) -> Result<Settled, PlantError>;
}

/// The quasi-static simulator as a plant: measurements are the true pose
/// plus the configured noise, the pusher is placed touching the point on
/// the true pose (a real cell moves until contact), pushes are sub-stepped
/// quasi-statically.
impl Plant for Simulator {
    fn measure(&mut self) -> Result<Pose, PlantError> {
        Ok(self.measured_pose())
    }

    fn truth(&self) -> Pose {
        self.pose()
    }

    fn pusher(&self) -> Point2<f64> {
        Simulator::pusher(self)
    }

    fn pusher_radius(&self) -> f64 {
        Simulator::pusher_radius(self)
    }

    fn relocate(&mut self, approach: &Approach) -> Result<(), PlantError> {
        let target = self.pose().to_world(approach.target_body);
        Ok(self.place_pusher(target)?)
    }

    fn push(&mut self, displacement: Vector2<f64>, speed: f64) -> Result<(), PlantError> {
        self.step(displacement, displacement.norm() / speed)?;
        Ok(())
    }

    fn out_of_workspace(&self) -> bool {
        Simulator::out_of_workspace(self)
    }

    fn workspace(&self) -> Workspace {
        self.config().workspace
    }

    /// The quasi-static object is at rest the moment the pusher stops; the
    /// estimate averages `samples` noisy measurements. A retreat that would
    /// overlap the object (it cannot, along the outward normal) is skipped.
    fn settle(&mut self, retreat: Vector2<f64>, samples: usize) -> Result<Settled, PlantError> {
        // A retreat that would overlap is skipped: the quasi-static object
        // does not feel a pusher that is still.
        let away = Simulator::pusher(self) + retreat;
        let _ = self.place_pusher(away);
        let poses: Vec<Pose> = (0..samples.max(1)).map(|_| self.measured_pose()).collect();
        Ok(Settled::of(&poses, true).unwrap_or(Settled {
            pose: self.pose(),
            settled: true,
            samples: 0,
            standard_error: [0.0, 0.0],
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_settled_estimate_carries_the_standard_error_of_its_mean() {
        // Four samples ±1 mm about (0.01, 0), ±0.01 rad about 0.
        let poses = [
            Pose::new(0.011, 0.0, 0.01),
            Pose::new(0.009, 0.0, -0.01),
            Pose::new(0.010, 0.001, 0.01),
            Pose::new(0.010, -0.001, -0.01),
        ];
        let s = Settled::of(&poses, true).unwrap();
        assert!((s.pose.x - 0.010).abs() < 1e-12 && s.pose.y.abs() < 1e-12 && s.pose.theta.abs() < 1e-12);
        assert_eq!(s.samples, 4);
        // Σ|d|² = 4e-6 over n − 1 = 3, /n = 4: √(1/3) mm.
        assert!(
            (s.standard_error[0] - (1e-6f64 / 3.0).sqrt()).abs() < 1e-12,
            "{:?}",
            s.standard_error
        );
        assert!(
            (s.standard_error[1] - (4e-4f64 / 12.0).sqrt()).abs() < 1e-12,
            "{:?}",
            s.standard_error
        );
        assert_eq!(Settled::of(&poses[..1], true).unwrap().standard_error, [0.0, 0.0]);
        assert!(Settled::of(&[], true).is_none());
    }
}
