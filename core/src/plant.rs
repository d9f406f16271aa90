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
        let pose = mean_pose(&poses).unwrap_or_else(|| self.pose());
        Ok(Settled {
            pose,
            settled: true,
            samples: poses.len(),
        })
    }
}
