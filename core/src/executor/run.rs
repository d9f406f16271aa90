//! An episode in progress ([`EpisodeRun`]): the plant, what has been
//! measured and recorded so far, which points are feasible, and the
//! episode's on-line model estimate; and what a selector sees of it for
//! the next decision.

use super::{DecisionState, EpisodeEnd, ModelParams, Round, TrajectoryPoint};
use crate::estimate::ParamEstimator;
use crate::feasibility::{Feasibility, StallMemory};
use crate::geometry::{Pose, wrap_angle};
use crate::model_check::ModelCheck;
use crate::object::Object;
use crate::plant::{Plant, Settled};
use crate::sim::Simulator;
use nalgebra::Point2;
use std::time::{Duration, Instant};

/// An episode in progress: the plant (by default the simulator) and
/// everything recorded so far. Made by [`Executor::start`] (or
/// [`Executor::start_with`] for another plant), advanced one round (one MDP
/// step of the paper's Sec. 3.3) at a time by [`Executor::step`], and closed
/// into an [`Episode`] by [`Executor::finish`].
///
/// [`Episode`]: super::Episode
/// [`Executor::start`]: super::Executor::start
/// [`Executor::start_with`]: super::Executor::start_with
/// [`Executor::step`]: super::Executor::step
/// [`Executor::finish`]: super::Executor::finish
pub struct EpisodeRun<P: Plant = Simulator> {
    pub(super) plant: P,
    pub(super) abort_reason: Option<String>,
    pub(super) goal: Pose,
    pub(super) measured: Pose,
    pub(super) rounds: Vec<Round>,
    pub(super) end: Option<EpisodeEnd>,
    pub(super) trajectory: Vec<TrajectoryPoint>,
    pub(super) solve_times: Vec<Duration>,
    /// Solves clarabel answered.
    pub(super) clarabel_solves: usize,
    pub(super) control_steps: usize,
    pub(super) sim_time: f64,
    pub(super) pusher_travel: f64,
    pub(super) record: bool,
    pub(super) wall: Instant,
    /// Pose at the last record, for the path metrics.
    pub(super) last_pose: Option<Pose>,
    pub(super) path_length: f64,
    pub(super) angle_path: f64,
    /// Rounds that did not move the object, by start state.
    pub(super) stalls: StallMemory,
    /// Which points may be chosen for the next decision.
    pub(super) feasibility: Feasibility,
    /// The settled estimate of the last goal check, if it is current.
    pub(super) settled: Option<Settled>,
    /// The episode's on-line estimate of h and μ_c (`ExecConfig::adapt`).
    pub(super) estimator: Option<ParamEstimator>,
    /// How well the nominal and estimated models have predicted the pushes.
    pub(super) model_check: ModelCheck,
}

impl<P: Plant> EpisodeRun<P> {
    /// Accumulates the path metrics and, when recording, the trajectory.
    pub(super) fn record(&mut self, round: usize) {
        let pose = self.plant.truth();
        if let Some(last) = self.last_pose {
            self.path_length += ((pose.x - last.x).powi(2) + (pose.y - last.y).powi(2)).sqrt();
            self.angle_path += wrap_angle(pose.theta - last.theta).abs();
        }
        self.last_pose = Some(pose);
        if self.record {
            let p = self.plant.pusher();
            self.trajectory.push(TrajectoryPoint {
                t: self.sim_time,
                pose: pose.as_array(),
                pusher: [p.x, p.y],
                round,
            });
        }
    }

    /// The latest measured pose of {B}.
    pub fn measured(&self) -> Pose {
        self.measured
    }

    pub fn goal(&self) -> Pose {
        self.goal
    }

    /// Why the episode ended, once it has.
    pub fn end(&self) -> Option<EpisodeEnd> {
        self.end
    }

    pub fn rounds(&self) -> &[Round] {
        &self.rounds
    }

    /// The plant, for inspection.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// Records that the plant aborted the episode.
    pub(super) fn abort(&mut self, reason: String) {
        self.abort_reason = Some(reason);
    }

    /// What a selector sees for the next decision.
    pub fn decision_state<'a>(&'a self, object: &'a Object) -> DecisionState<'a> {
        let previous = self.rounds.last().map(|r| r.point);
        DecisionState {
            object,
            pose: self.measured,
            goal: self.goal,
            decision: self.rounds.len(),
            previous,
            pusher: self.pusher_on_table(),
            feasibility: Some(&self.feasibility),
            model: self.model(),
        }
    }

    /// The estimated model, once trusted: h once its posterior spread is
    /// within 10 %, μ_c once a sliding push has been seen (docs/control.md).
    ///
    /// Of the trusted estimate, the nominal model and their two mixes, the
    /// one that has predicted the episode's pushes best
    /// ([`crate::model_check`]); `None` when that is the nominal model.
    pub fn model(&self) -> Option<ModelParams> {
        let e = self.estimator.as_ref()?;
        let h_ok = e.h_trusted(0.1);
        let mu_ok = e.slides() > 0;
        if !(h_ok || mu_ok) {
            return None;
        }
        let nominal = [e.nominal_h(), e.nominal_mu_c()];
        let estimate = [
            if h_ok { e.h() } else { nominal[0] },
            if mu_ok { e.mu_c() } else { nominal[1] },
        ];
        let [h, mu_c] = self.model_check.choose(nominal, estimate);
        ([h, mu_c] != nominal).then_some(ModelParams { h, mu_c })
    }

    /// The estimator, for inspection.
    pub fn estimator(&self) -> Option<&ParamEstimator> {
        self.estimator.as_ref()
    }

    /// Which points may be chosen for the next decision.
    pub fn feasibility(&self) -> &Feasibility {
        &self.feasibility
    }

    /// The pusher's centre if it is in the workspace (a pusher parked
    /// outside it is lifted above the first point).
    pub(super) fn pusher_on_table(&self) -> Option<Point2<f64>> {
        let p = self.plant.pusher();
        self.plant.workspace().contains(p.x, p.y).then_some(p)
    }
}

impl EpisodeRun<Simulator> {
    /// The simulator (true state), for inspection.
    pub fn sim(&self) -> &Simulator {
        &self.plant
    }
}
