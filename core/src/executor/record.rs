//! What an episode records: why rounds and episodes end, the rounds, the
//! trajectory and the metrics.

use crate::geometry::Pose;
use crate::mcr::Mcr;
use crate::selector::ModelParams;
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Why a round ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoundEnd {
    Goal,
    LeftMcr,
    Stalled,
    StepLimit,
    /// The contact slid farther than `max_contact_drift` from the point.
    ContactLost,
    /// The MPC reported a failure; the pusher halted.
    SolverFailed,
    OutOfWorkspace,
    /// A planar pusher found no path to the point.
    Unreachable,
    /// The SP-PP primitive was executed.
    PrimitiveDone,
    /// The plant aborted the episode (a live cell went stale, a cancel).
    Aborted,
    /// The next push step would take the pusher out of the workspace.
    WorkspaceLimit,
    /// The goal was reached on a single measurement, but the settled
    /// estimate (pusher halted and clear) misses it: the episode goes on.
    GoalNotSettled,
}

impl RoundEnd {
    pub fn as_str(&self) -> &'static str {
        match self {
            RoundEnd::Goal => "goal",
            RoundEnd::LeftMcr => "left_mcr",
            RoundEnd::Stalled => "stalled",
            RoundEnd::StepLimit => "step_limit",
            RoundEnd::ContactLost => "contact_lost",
            RoundEnd::SolverFailed => "solver_failed",
            RoundEnd::OutOfWorkspace => "out_of_workspace",
            RoundEnd::Unreachable => "unreachable",
            RoundEnd::PrimitiveDone => "primitive_done",
            RoundEnd::Aborted => "aborted",
            RoundEnd::WorkspaceLimit => "workspace_limit",
            RoundEnd::GoalNotSettled => "goal_not_settled",
        }
    }
}

/// Why an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeEnd {
    Success,
    OutOfWorkspace,
    DecisionLimit,
    /// The plant stopped the episode; [`Episode::abort_reason`] says why.
    Aborted,
}

/// One recorded state of an episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrajectoryPoint {
    /// Simulated time (s).
    pub t: f64,
    /// True pose of {B}.
    pub pose: [f64; 3],
    /// Pusher disk centre in {W}.
    pub pusher: [f64; 2],
    /// Index of the round (0-based).
    pub round: usize,
}

/// One round of an episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Round {
    pub point: u32,
    pub steps: usize,
    pub end: RoundEnd,
    /// Pusher travel to reach the point (m).
    pub relocation_distance: f64,
    /// Pusher travel while pushing (m).
    pub push_distance: f64,
    /// Measured pose of {B} at the round's start and end.
    pub start: [f64; 3],
    pub finish: [f64; 3],
    /// The estimated model the round's MPC used, when it used one
    /// (`ExecConfig::adapt`, once trusted); absent: the nominal model.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelParams>,
    /// The round's MCR (SP-MPC only), for drawing; recorded as
    /// `{"center": [x, y], "axis": [ux, uy], "a": m, "b": m}` (a circle has
    /// `a` = `b` = its radius).
    #[serde(serialize_with = "mcr_record", skip_serializing_if = "Option::is_none")]
    pub mcr: Option<Mcr>,
    /// The pusher's relocation path in {W} (for drawing).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub relocation_path: Vec<[f64; 2]>,
}

/// An MCR as a round records it: centre, unit major axis and semi-axes.
fn mcr_record<S: serde::Serializer>(mcr: &Option<Mcr>, s: S) -> Result<S::Ok, S::Error> {
    use crate::mcr::McrShape;
    #[derive(Serialize)]
    struct Record {
        center: [f64; 2],
        axis: [f64; 2],
        a: f64,
        b: f64,
    }
    match mcr.as_ref().map(|m| m.shape) {
        Some(McrShape::Ellipse { center, axis, a, b }) => Record {
            center: [center.x, center.y],
            axis: [axis.x, axis.y],
            a,
            b,
        }
        .serialize(s),
        Some(McrShape::Circle { center, radius }) => Record {
            center: [center.x, center.y],
            axis: [1.0, 0.0],
            a: radius,
            b: radius,
        }
        .serialize(s),
        None => s.serialize_none(),
    }
}

impl Round {
    /// A round that ended before any push (no path to the point, or the
    /// plant aborted during relocation).
    pub(super) fn unplayed(point: u32, end: RoundEnd, measured: Pose, relocation_path: Vec<[f64; 2]>) -> Round {
        let m = measured.as_array();
        Round {
            point,
            steps: 0,
            end,
            relocation_distance: 0.0,
            push_distance: 0.0,
            start: m,
            finish: m,
            model: None,
            mcr: None,
            relocation_path,
        }
    }
}

/// The outcome and metrics of one episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Episode {
    pub success: bool,
    pub end: EpisodeEnd,
    pub decisions: usize,
    pub control_steps: usize,
    /// Rounds whose point differs from the previous round's.
    pub switches: usize,
    /// Path length of the {B} origin (m).
    pub path_length: f64,
    /// Σ|Δθ| (rad).
    pub angle_path: f64,
    /// Pusher travel, relocation included (m).
    pub pusher_travel: f64,
    /// Simulated time at the configured pusher speed (s).
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    /// MPC solve times (µs).
    pub mpc_solve_us: SolveStats,
    pub final_pose: [f64; 3],
    /// The controller's final estimate of the pose (the settled estimate
    /// when the last round reached the goal, else the last measurement).
    pub final_estimate: [f64; 3],
    /// Position (m) and angle (rad) error of `final_estimate`.
    pub final_error: [f64; 2],
    /// Whether `final_estimate` is a settled one (pusher halted and clear,
    /// object at rest); success is only ever declared on a settled one.
    pub settled: bool,
    pub goal: [f64; 3],
    pub rounds: Vec<Round>,
    pub trajectory: Vec<TrajectoryPoint>,
    /// Why the plant aborted the episode, when it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub abort_reason: Option<String>,
    /// The on-line estimate of h and μ_c at the end (`ExecConfig::adapt`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimate: Option<ModelEstimate>,
}

/// What the episode's estimator concluded, beside the nominal values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ModelEstimate {
    /// The estimates (m, –).
    pub h: f64,
    pub mu_c: f64,
    /// Their posterior standard deviations.
    pub h_std: f64,
    pub mu_c_std: f64,
    /// The nominal values they started from.
    pub nominal_h: f64,
    pub nominal_mu_c: f64,
    /// The model the next round would have pushed with (`None`: the
    /// nominal one), chosen by [`crate::model_check`] on
    /// `check_pushes` predicted pushes.
    pub used: Option<ModelParams>,
    pub check_pushes: usize,
    /// Accepted observations, those in which the contact slid, and rejected ones.
    pub samples: usize,
    pub slides: usize,
    pub rejected: usize,
}

/// Median and maximum of the MPC solve times (µs), how many solves there
/// were, and how many of them clarabel answered (the fast path handed them
/// over: the MCR constrained the plan, or the QP failed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct SolveStats {
    pub median: f64,
    pub max: f64,
    pub count: usize,
    pub clarabel: usize,
}

impl SolveStats {
    pub(super) fn from(times: &mut [Duration], clarabel: usize) -> SolveStats {
        if times.is_empty() {
            return SolveStats::default();
        }
        times.sort();
        let us = |d: Duration| d.as_secs_f64() * 1e6;
        SolveStats {
            median: us(times[times.len() / 2]),
            max: us(times[times.len() - 1]),
            count: times.len(),
            clarabel,
        }
    }
}
