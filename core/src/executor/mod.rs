//! The switching executor (the paper's Fig. 2): rounds of pushing from one
//! chosen point, and episodes of rounds until the object reaches its goal.
//!
//! A [`Round`]: the [`Selector`] picks a push point; the pusher relocates to
//! it ([`crate::relocation`]); then, for SP-MPC, the MPC of eq. 10 pushes
//! from it inside the round's MCR, re-solved every control step on the
//! measured pose, until the goal is reached, the measured CoM leaves the
//! MCR, progress stalls, the contact drifts away from the point, or the
//! round's step limit. For SP-PP (Sec. 4.1) the round is one open-loop push
//! primitive. An [`Episode`] is rounds until success (DESIGN.md point 9:
//! ‖Δp‖ < 0.015 m and |Δθ| < 2.5° by default, settable per episode), out of
//! workspace, or 70 decisions.
//!
//! Every decision is among the feasible points only ([`crate::feasibility`]:
//! an approach inside the workspace, a relocation path, no repeat of a round
//! that did not move the object from this state); with none left the episode
//! aborts, saying why for each point. Success is only declared on a settled
//! estimate ([`Plant::settle`](crate::plant::Plant::settle)): when a
//! measurement first meets the tolerance the pusher halts, retreats by the
//! approach clearance, and the plant averages fresh samples of the object
//! at rest; if that estimate misses, the round ends `goal_not_settled` and
//! the episode goes on.
//!
//! Positions in the MPC and the MCR are those of the CoM (eq. 1 moves the
//! CoM); success and the reward use the pose of {B}, the paper's state.

mod config;
mod episode;
mod record;
mod round;
mod run;

pub use config::{ExecConfig, Method};
pub use record::{Episode, EpisodeEnd, ModelEstimate, Round, RoundEnd, SolveStats, TrajectoryPoint};
pub use run::EpisodeRun;

use crate::feasibility::{self, FeasibilityInput, StallMemory};
use crate::geometry::{Pose, wrap_angle};
use crate::object::{Object, PushPoint};
use crate::plant::{PlantError, Settled};
use crate::relocation::{self, RelocationMode};
use thiserror::Error;

pub use crate::selector::{DecisionState, FixedSelector, GreedySelector, ModelParams, RandomSelector, Selector};

/// Errors of the executor (configuration and set-up, never a solver hiccup:
/// those end a round and are reported in it).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ExecError {
    #[error("{field}: {message}")]
    BadConfig { field: &'static str, message: String },
    #[error(transparent)]
    Sim(#[from] crate::error::SimError),
    #[error("selector: chose push point {0}, which this object does not have")]
    BadChoice(u32),
    #[error("selector: {0}")]
    Selector(String),
    #[error("selector: chose push point {id}, which is not feasible now: {reason}")]
    Infeasible { id: u32, reason: String },
}

/// Runs rounds and episodes for one object with one configuration.
pub struct Executor {
    object: Object,
    config: ExecConfig,
    /// Characteristic length weighting angle errors (m): the radius of
    /// gyration of the footprint about the CoM.
    length: f64,
}

impl Executor {
    pub fn new(object: Object, config: ExecConfig) -> Result<Executor, ExecError> {
        config.validate()?;
        let m = object.polygon().second_moments();
        let length = (m.polar() / object.polygon().area()).sqrt();
        Ok(Executor { object, config, length })
    }

    pub fn object(&self) -> &Object {
        &self.object
    }

    pub fn config(&self) -> &ExecConfig {
        &self.config
    }

    /// Characteristic length (m) that weights angle errors.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Pose error `‖Δp‖ + ℓ |Δθ|` of {B} against the goal (m).
    pub fn error(&self, pose: &Pose, goal: &Pose) -> f64 {
        let dp = ((pose.x - goal.x).powi(2) + (pose.y - goal.y).powi(2)).sqrt();
        dp + self.length * wrap_angle(pose.theta - goal.theta).abs()
    }

    /// Whether `pose` meets the success thresholds.
    pub fn at_goal(&self, pose: &Pose, goal: &Pose) -> bool {
        self.at_goal_within(pose, goal, [0.0, 0.0])
    }

    /// Whether `pose` meets the success thresholds less `margin` (position
    /// m, angle rad): a settled estimate's margin for its own noise.
    pub fn at_goal_within(&self, pose: &Pose, goal: &Pose, margin: [f64; 2]) -> bool {
        let dp = ((pose.x - goal.x).powi(2) + (pose.y - goal.y).powi(2)).sqrt();
        dp < self.config.goal_position - margin[0]
            && wrap_angle(pose.theta - goal.theta).abs() < self.config.goal_angle - margin[1]
    }

    /// Whether a settled estimate is success: at rest, and within the
    /// tolerances by twice its standard error.
    pub(crate) fn settled_at_goal(&self, s: &Settled, goal: &Pose) -> bool {
        let [sp, sa] = s.standard_error;
        s.settled && self.at_goal_within(&s.pose, goal, [2.0 * sp, 2.0 * sa])
    }

    /// The CoM state (x, y, θ) in {W} of a pose of {B}.
    pub fn com_state(&self, pose: &Pose) -> [f64; 3] {
        let c = pose.to_world(self.object.com());
        [c.x, c.y, pose.theta]
    }

    fn push_point(&self, id: u32) -> Result<&PushPoint, ExecError> {
        self.object.push_point(id).ok_or(ExecError::BadChoice(id))
    }

    /// Whether the pusher can relocate to point `id` from where it is (a
    /// lifting pusher always can; a planar one needs a path around).
    pub fn reachable(&self, state: &DecisionState<'_>, id: u32) -> bool {
        let (Some(pusher), RelocationMode::Planar) = (state.pusher, self.config.relocation) else {
            return true;
        };
        let Some(pp) = self.object.push_point(id) else {
            return false;
        };
        let r = self.config.sim.pusher_radius.unwrap_or(self.object.pusher_radius());
        relocation::plan(
            self.object.polygon(),
            r,
            state.pose.to_body(pusher),
            pp.pusher_centre(r),
            RelocationMode::Planar,
        )
        .is_some()
    }

    /// Whether an episode may start from `pose`: the whole footprint on the
    /// table (inside the workspace) and every push point's approach inside
    /// it, so that no side of the object starts out of the pusher's reach.
    /// Evaluation and training draw their random starts from these poses
    /// (an object hanging over the table's edge is not a start a lab has).
    pub fn start_is_reachable(&self, pose: Pose) -> bool {
        let ws = self.config.sim.workspace;
        let on_table = self.object.polygon().vertices().iter().all(|v| {
            let w = pose.to_world(*v);
            ws.contains(w.x, w.y)
        });
        on_table
            && feasibility::judge(&FeasibilityInput {
                object: &self.object,
                pusher_radius: self.config.sim.pusher_radius.unwrap_or(self.object.pusher_radius()),
                clearance: self.config.approach_clearance,
                workspace: ws,
                mode: RelocationMode::default(),
                pose,
                pusher: None,
                stalls: &StallMemory::default(),
            })
            .mask()
            .iter()
            .all(|&ok| ok)
    }
}

/// The reason of an abort, or the simulator error to propagate.
fn aborted(e: PlantError) -> Result<String, ExecError> {
    match e {
        PlantError::Aborted(reason) | PlantError::Unreachable(reason) => Ok(reason),
        PlantError::Sim(e) => Err(e.into()),
    }
}
