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
//! estimate ([`Plant::settle`]): when a measurement first meets the
//! tolerance the pusher halts, retreats by the approach clearance, and the
//! plant averages fresh samples of the object at rest; if that estimate
//! misses, the round ends `goal_not_settled` and the episode goes on.
//!
//! Positions in the MPC and the MCR are those of the CoM (eq. 1 moves the
//! CoM); success and the reward use the pose of {B}, the paper's state.

mod config;
mod record;

pub use config::{ExecConfig, Method};
pub use record::{Episode, EpisodeEnd, ModelEstimate, Round, RoundEnd, SolveStats, TrajectoryPoint};

use crate::estimate::{EstimatorConfig, ParamEstimator, PushObservation};
use crate::feasibility::{self, Feasibility, FeasibilityInput, StallMemory};
use crate::geometry::{Pose, wrap_angle};
use crate::limit_surface::LimitSurface;
use crate::mcr::Mcr;
use crate::model_check::ModelCheck;
use crate::mpc::{MpcController, MpcSolver};
use crate::object::{Object, PushPoint};
use crate::plant::{Approach, Plant, PlantError, Settled};
use crate::relocation::{self, RelocationMode};
use crate::sim::{SimConfig, Simulator};
use nalgebra::{Point2, Vector2};
use std::time::{Duration, Instant};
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

/// An episode in progress: the plant (by default the simulator) and
/// everything recorded so far. Made by [`Executor::start`] (or
/// [`Executor::start_with`] for another plant), advanced one round (one MDP
/// step of the paper's Sec. 3.3) at a time by [`Executor::step`], and closed
/// into an [`Episode`] by [`Executor::finish`].
pub struct EpisodeRun<P: Plant = Simulator> {
    plant: P,
    abort_reason: Option<String>,
    goal: Pose,
    measured: Pose,
    rounds: Vec<Round>,
    end: Option<EpisodeEnd>,
    trajectory: Vec<TrajectoryPoint>,
    solve_times: Vec<Duration>,
    /// Solves clarabel answered.
    clarabel_solves: usize,
    control_steps: usize,
    sim_time: f64,
    pusher_travel: f64,
    record: bool,
    wall: Instant,
    /// Pose at the last record, for the path metrics.
    last_pose: Option<Pose>,
    path_length: f64,
    angle_path: f64,
    /// Rounds that did not move the object, by start state.
    stalls: StallMemory,
    /// Which points may be chosen for the next decision.
    feasibility: Feasibility,
    /// The settled estimate of the last goal check, if it is current.
    settled: Option<Settled>,
    /// The episode's on-line estimate of h and μ_c (`ExecConfig::adapt`).
    estimator: Option<ParamEstimator>,
    /// How well the nominal and estimated models have predicted the pushes.
    model_check: ModelCheck,
}

impl<P: Plant> EpisodeRun<P> {
    /// Accumulates the path metrics and, when recording, the trajectory.
    fn record(&mut self, round: usize) {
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
    fn abort(&mut self, reason: String) {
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
    fn pusher_on_table(&self) -> Option<Point2<f64>> {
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

    /// The pose one round from point `id` ends at under the nominal model,
    /// starting from `pose` with the pusher already at the point.
    pub fn lookahead(&self, pose: Pose, goal: Pose, id: u32) -> Result<Pose, ExecError> {
        self.lookahead_with(pose, goal, id, None)
    }

    /// [`Executor::lookahead`] under `model` (an episode's estimate) instead
    /// of the nominal h and μ_c.
    pub fn lookahead_with(
        &self,
        pose: Pose,
        goal: Pose,
        id: u32,
        model: Option<ModelParams>,
    ) -> Result<Pose, ExecError> {
        let mut nominal = SimConfig {
            noise: Default::default(),
            randomization: Default::default(),
            ..self.config.sim
        };
        if let Some(m) = model {
            nominal.h = Some(m.h);
            nominal.mu_c = m.mu_c;
        }
        let mut sim = Simulator::new(&self.object, nominal, 0)?;
        sim.reset_at_push_point(&self.object, pose, id)?;
        let mut run = self.open(sim, goal, false)?;
        self.push_from(&mut run, goal, id, 0)?;
        Ok(run.plant.pose())
    }

    /// Starts a simulated episode from `start` to `goal`, with per-episode
    /// randomness (noise, μ_c, h) from `seed`. The pusher begins lifted
    /// above the first point chosen, so the first relocation is free.
    pub fn start(&self, start: Pose, goal: Pose, seed: u64, record: bool) -> Result<EpisodeRun, ExecError> {
        let mut sim = Simulator::new(&self.object, self.config.sim, seed)?;
        sim.reset(start, Point2::new(1e3, 1e3))?;
        self.start_with(sim, goal, record)
    }

    /// Starts an episode in a prepared plant (object placed, pusher
    /// anywhere clear of it): a simulator, or a live cell.
    pub fn start_with<P: Plant>(&self, plant: P, goal: Pose, record: bool) -> Result<EpisodeRun<P>, ExecError> {
        let mut run = self.open(plant, goal, record)?;
        if self.config.adapt {
            let config = EstimatorConfig::default();
            run.estimator = ParamEstimator::new(self.object.limit_surface(), self.config.sim.mu_c, config).ok();
        }
        // Already there on the first sample: judge it settled, as always.
        if run.abort_reason.is_none() && self.at_goal(&run.measured, &run.goal) {
            self.settle(&mut run, Vector2::zeros());
        }
        self.conclude(&mut run);
        Ok(run)
    }

    /// A run in `plant` with nothing judged yet (the look-ahead's).
    fn open<P: Plant>(&self, mut plant: P, goal: Pose, record: bool) -> Result<EpisodeRun<P>, ExecError> {
        let (measured, abort_reason) = match plant.measure() {
            Ok(m) => (m, None),
            Err(PlantError::Aborted(reason) | PlantError::Unreachable(reason)) => (plant.truth(), Some(reason)),
            Err(PlantError::Sim(e)) => return Err(e.into()),
        };
        let run = EpisodeRun {
            plant,
            abort_reason,
            goal,
            measured,
            rounds: Vec::new(),
            end: None,
            trajectory: Vec::new(),
            solve_times: Vec::new(),
            clarabel_solves: 0,
            control_steps: 0,
            sim_time: 0.0,
            pusher_travel: 0.0,
            record,
            wall: Instant::now(),
            last_pose: None,
            path_length: 0.0,
            angle_path: 0.0,
            stalls: StallMemory::default(),
            feasibility: Feasibility::all(&self.object),
            settled: None,
            estimator: None,
            model_check: ModelCheck::default(),
        };
        Ok(run)
    }

    /// Which points may be chosen from the run's current state.
    pub fn feasibility_of<P: Plant>(&self, run: &EpisodeRun<P>) -> Feasibility {
        feasibility::judge(&FeasibilityInput {
            object: &self.object,
            pusher_radius: run.plant.pusher_radius(),
            clearance: self.config.approach_clearance,
            workspace: run.plant.workspace(),
            mode: self.config.relocation,
            pose: run.measured,
            pusher: run.pusher_on_table(),
            stalls: &run.stalls,
        })
    }

    /// Ends the run if it is over; otherwise works out the feasible points
    /// for the next decision, aborting if there are none.
    fn conclude<P: Plant>(&self, run: &mut EpisodeRun<P>) {
        run.end = self.check_end(run);
        if run.end.is_some() {
            return;
        }
        run.feasibility = self.feasibility_of(run);
        if !run.feasibility.any() {
            run.abort(format!("no feasible push point: {}", run.feasibility.describe()));
            run.end = Some(EpisodeEnd::Aborted);
        }
    }

    /// Halts the pusher, retreats it by `retreat`, and replaces the
    /// measured pose by the settled estimate.
    fn settle<P: Plant>(&self, run: &mut EpisodeRun<P>, retreat: Vector2<f64>) {
        match run.plant.settle(retreat, self.config.settle_samples) {
            Ok(s) => {
                run.pusher_travel += retreat.norm();
                run.sim_time += retreat.norm() / self.config.pusher_speed;
                run.measured = s.pose;
                run.settled = Some(s);
            }
            Err(e) => match aborted(e) {
                Ok(reason) => run.abort(reason),
                Err(e) => run.abort(format!("settling: {e}")),
            },
        }
    }

    /// Whether the episode is over: at the goal, out of the workspace, or
    /// out of decisions.
    fn check_end<P: Plant>(&self, run: &EpisodeRun<P>) -> Option<EpisodeEnd> {
        let settled_at_goal = run.settled.is_some_and(|s| self.settled_at_goal(&s, &run.goal));
        if run.abort_reason.is_some() {
            Some(EpisodeEnd::Aborted)
        } else if settled_at_goal {
            Some(EpisodeEnd::Success)
        } else if run.plant.out_of_workspace() {
            Some(EpisodeEnd::OutOfWorkspace)
        } else if run.rounds.len() >= self.config.max_decisions {
            Some(EpisodeEnd::DecisionLimit)
        } else {
            None
        }
    }

    /// Plays one round from push point `id` (one MDP step). Fails if the
    /// episode is already over or the point does not exist.
    pub fn step<'r, P: Plant>(&self, run: &'r mut EpisodeRun<P>, id: u32) -> Result<&'r Round, ExecError> {
        if let Some(end) = run.end {
            return Err(ExecError::Selector(format!("the episode is over ({end:?})")));
        }
        self.push_point(id)?;
        if let Some(why) = run.feasibility.reason(id) {
            return Err(ExecError::Infeasible {
                id,
                reason: why.to_string(),
            });
        }
        let index = run.rounds.len();
        let first = index == 0;
        let measured = run.measured;
        let goal = run.goal;
        run.settled = None;
        let mut round = self.run_round(run, measured, goal, id, index, first)?;
        run.measured = Pose::new(round.finish[0], round.finish[1], round.finish[2]);
        if run.abort_reason.is_none() && (round.end == RoundEnd::Goal || self.at_goal(&run.measured, &goal)) {
            // Judge success only on a settled estimate, the pusher halted
            // and clear of the object.
            let pp = *self.push_point(id)?;
            let retreat = run.measured.vec_to_world(-pp.normal) * self.config.approach_clearance;
            self.settle(run, retreat);
            // The retreat is a repositioning move of the round.
            round.relocation_distance += retreat.norm();
            if round.end == RoundEnd::Goal && !run.settled.is_some_and(|s| self.settled_at_goal(&s, &goal)) {
                round.end = RoundEnd::GoalNotSettled;
            }
            round.finish = run.measured.as_array();
        }
        run.stalls.note(
            id,
            Pose::new(round.start[0], round.start[1], round.start[2]),
            run.measured,
            round.push_distance,
        );
        run.rounds.push(round);
        self.conclude(run);
        Ok(&run.rounds[index])
    }

    /// Closes a run into its episode and metrics.
    pub fn finish<P: Plant>(&self, run: EpisodeRun<P>) -> Episode {
        self.finish_into(run).0
    }

    /// Closes a run into its episode, and gives the plant back (a live
    /// cell to release).
    pub fn finish_into<P: Plant>(&self, run: EpisodeRun<P>) -> (Episode, P) {
        let end = run.end.unwrap_or(EpisodeEnd::DecisionLimit);
        let model = run.model();
        let rounds = run.rounds;
        let switches = rounds.windows(2).filter(|w| w[0].point != w[1].point).count();
        let mut times = run.solve_times;
        let estimate = run.measured;
        let final_error = [
            (estimate.x - run.goal.x).hypot(estimate.y - run.goal.y),
            wrap_angle(estimate.theta - run.goal.theta).abs(),
        ];
        let episode = Episode {
            success: end == EpisodeEnd::Success,
            end,
            decisions: rounds.len(),
            control_steps: run.control_steps,
            switches,
            path_length: run.path_length,
            angle_path: run.angle_path,
            pusher_travel: run.pusher_travel,
            sim_time_s: run.sim_time,
            wall_time_s: run.wall.elapsed().as_secs_f64(),
            mpc_solve_us: SolveStats::from(&mut times, run.clarabel_solves),
            final_pose: run.plant.truth().as_array(),
            final_estimate: estimate.as_array(),
            final_error,
            settled: run.settled.is_some_and(|s| s.settled),
            goal: run.goal.as_array(),
            rounds,
            trajectory: run.trajectory,
            abort_reason: run.abort_reason,
            estimate: run.estimator.as_ref().map(|e| ModelEstimate {
                used: model,
                check_pushes: run.model_check.pushes(),
                h: e.h(),
                mu_c: e.mu_c(),
                h_std: e.h_std(),
                mu_c_std: e.mu_std(),
                nominal_h: e.nominal_h(),
                nominal_mu_c: e.nominal_mu_c(),
                samples: e.samples(),
                slides: e.slides(),
                rejected: e.rejected(),
            }),
        };
        (episode, run.plant)
    }

    /// Runs one simulated episode from `start` to `goal` with `selector`
    /// choosing every round's point.
    pub fn run_episode(
        &self,
        start: Pose,
        goal: Pose,
        selector: &mut dyn Selector,
        seed: u64,
    ) -> Result<Episode, ExecError> {
        let run = self.start(start, goal, seed, true)?;
        self.run_to_end(run, selector)
    }

    /// Plays rounds chosen by `selector` until the episode ends.
    pub fn run_to_end<P: Plant>(
        &self,
        mut run: EpisodeRun<P>,
        selector: &mut dyn Selector,
    ) -> Result<Episode, ExecError> {
        while run.end.is_none() {
            self.decide_and_step(&mut run, selector)?;
        }
        Ok(self.finish(run))
    }

    /// One decision and its round. A selector that chooses an infeasible
    /// point (a fixed one) ends the episode aborted, saying so, rather than
    /// failing it: the episode and its reason are kept.
    pub fn decide_and_step<P: Plant>(
        &self,
        run: &mut EpisodeRun<P>,
        selector: &mut dyn Selector,
    ) -> Result<(), ExecError> {
        let state = run.decision_state(&self.object);
        let id = selector.select(&state, self)?;
        match self.step(run, id) {
            Ok(_) => Ok(()),
            Err(e @ ExecError::Infeasible { .. }) => {
                run.abort(format!("{}: {e}", selector.name()));
                run.end = Some(EpisodeEnd::Aborted);
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    /// Relocates the pusher to point `id`, then pushes from it.
    fn run_round<P: Plant>(
        &self,
        run: &mut EpisodeRun<P>,
        measured: Pose,
        goal: Pose,
        id: u32,
        index: usize,
        first: bool,
    ) -> Result<Round, ExecError> {
        let pp = *self.push_point(id)?;
        let r = run.plant.pusher_radius();
        // Relocation is planned on the measured pose but executed on the
        // true one: the disk is placed where the cell would put it.
        let target_body = pp.pusher_centre(r);
        let from_body = measured.to_body(run.plant.pusher());
        let mut relocation_path = Vec::new();
        let mut relocation_distance = 0.0;
        if !first {
            let mode = self.config.relocation;
            let Some(path) = relocation::plan(self.object.polygon(), r, from_body, target_body, mode) else {
                return Ok(Round::unplayed(id, RoundEnd::Unreachable, measured, relocation_path));
            };
            relocation_distance = path.distance;
            relocation_path = path
                .waypoints
                .iter()
                .map(|p| {
                    let w = measured.to_world(*p);
                    [w.x, w.y]
                })
                .collect();
        }
        // Bring the pusher to the point (the simulator places it touching
        // on the true pose, as a real cell moves until contact).
        let approach = Approach {
            target_body,
            outward_body: -pp.normal,
            path_world: relocation_path.iter().map(|p| Point2::new(p[0], p[1])).collect(),
            mode: self.config.relocation,
            clearance: self.config.approach_clearance,
        };
        let start = measured;
        match run.plant.relocate(&approach) {
            Ok(()) => {}
            // Out of reach from here after all: nothing moved; the round is
            // unplayed and the stall memory masks the point from this state.
            Err(PlantError::Unreachable(_)) => {
                return Ok(Round::unplayed(id, RoundEnd::Unreachable, measured, relocation_path));
            }
            Err(e) => {
                run.abort(aborted(e)?);
                return Ok(Round::unplayed(id, RoundEnd::Aborted, measured, relocation_path));
            }
        }
        run.pusher_travel += relocation_distance;
        run.sim_time += relocation_distance / self.config.pusher_speed;
        run.record(index);
        let model = run.model();
        let (steps, end, push_distance, mcr) = self.push_from(run, goal, id, index)?;
        let finish = if end == RoundEnd::Aborted {
            run.measured
        } else {
            match run.plant.measure() {
                Ok(m) => m,
                Err(e) => {
                    run.abort(aborted(e)?);
                    run.measured
                }
            }
        };
        Ok(Round {
            point: id,
            steps,
            end,
            relocation_distance,
            push_distance,
            start: start.as_array(),
            finish: finish.as_array(),
            model,
            mcr,
            relocation_path,
        })
    }

    /// Pushes from point `id` (the pusher touching it) until the round ends.
    /// Returns (steps, end, push distance, MCR).
    fn push_from<P: Plant>(
        &self,
        run: &mut EpisodeRun<P>,
        goal: Pose,
        id: u32,
        index: usize,
    ) -> Result<(usize, RoundEnd, f64, Option<Mcr>), ExecError> {
        let pp = *self.push_point(id)?;
        match self.config.method {
            Method::SpPp => {
                let (d, end) = self.primitive(run, &pp, goal, index)?;
                Ok((1, end, d, None))
            }
            Method::SpMpc => self.mpc_round(run, &pp, goal, index),
        }
    }

    /// SP-PP (Sec. 4.1): points #1–#4 push along the direction from the
    /// point to the CoM by the ∞-norm of the position error; #5 and #6 push
    /// perpendicular to it (the side that presses into the object) by
    /// 0.025 m. Open loop: one straight pusher move.
    fn primitive<P: Plant>(
        &self,
        run: &mut EpisodeRun<P>,
        pp: &PushPoint,
        goal: Pose,
        index: usize,
    ) -> Result<(f64, RoundEnd), ExecError> {
        let measured = match run.plant.measure() {
            Ok(m) => m,
            Err(e) => {
                run.abort(aborted(e)?);
                return Ok((0.0, RoundEnd::Aborted));
            }
        };
        run.measured = measured;
        let to_com = self.object.com() - pp.position;
        let dir_body = to_com.try_normalize(1e-12).unwrap_or(pp.normal);
        let (dir_body, dist) = if pp.id <= 4 {
            let err = ((measured.x - goal.x).abs()).max((measured.y - goal.y).abs());
            (dir_body, err)
        } else {
            let p = Vector2::new(-dir_body.y, dir_body.x);
            let p = if p.dot(&pp.normal) >= 0.0 { p } else { -p };
            (p, self.config.rotation_primitive)
        };
        let d_world = measured.vec_to_world(dir_body) * dist;
        // Executed in 1 cm segments so the trajectory is recorded.
        let n = ((dist / 0.01).ceil() as usize).max(1);
        for _ in 0..n {
            let seg = d_world / n as f64;
            let to = run.plant.pusher() + seg;
            if !run.plant.workspace().contains(to.x, to.y) {
                return Ok((dist, RoundEnd::WorkspaceLimit));
            }
            if let Err(e) = run.plant.push(seg, self.config.pusher_speed) {
                run.abort(aborted(e)?);
                return Ok((dist, RoundEnd::Aborted));
            }
            run.sim_time += seg.norm() / self.config.pusher_speed;
            run.pusher_travel += seg.norm();
            run.control_steps += 1;
            run.record(index);
            if run.plant.out_of_workspace() {
                return Ok((dist, RoundEnd::OutOfWorkspace));
            }
        }
        Ok((dist, RoundEnd::PrimitiveDone))
    }

    fn mpc_round<P: Plant>(
        &self,
        run: &mut EpisodeRun<P>,
        pp: &PushPoint,
        goal: Pose,
        index: usize,
    ) -> Result<(usize, RoundEnd, f64, Option<Mcr>), ExecError> {
        let target = self.com_state(&goal);
        let mut measured = match run.plant.measure() {
            Ok(m) => m,
            Err(e) => {
                run.abort(aborted(e)?);
                return Ok((0, RoundEnd::Aborted, 0.0, None));
            }
        };
        run.measured = measured;
        let c = pp.position - self.object.com();
        let mut mpc_config = self.config.mpc;
        mpc_config.mu_c = self.config.sim.mu_c;
        let mut surface = self.object.limit_surface();
        if let Some(m) = run.model() {
            mpc_config.mu_c = m.mu_c;
            surface = LimitSurface::with_h(m.h);
        }
        // Fine positioning: a round that starts close to the goal pushes in
        // short steps, and judges progress on a scale of the tolerance.
        let fine = self.error(&measured, &goal) < self.config.fine_radius;
        let mut stall_progress = self.config.stall_progress;
        if fine {
            let step = self.config.fine_step;
            mpc_config.u_max = [mpc_config.u_max[0].min(step), mpc_config.u_max[1].min(step)];
            stall_progress = stall_progress.min(self.config.goal_position / 4.0);
        }
        let mut mpc = match MpcController::new(mpc_config, c, pp.normal, surface) {
            Ok(m) => m,
            Err(_) => return Ok((0, RoundEnd::SolverFailed, 0.0, None)),
        };
        let start_com = self.com_state(&measured);
        let mcr = Mcr::for_round(
            Point2::new(start_com[0], start_com[1]),
            Point2::new(target[0], target[1]),
            &self.config.mcr,
        );
        let mut history = vec![self.error(&measured, &goal)];
        let mut pushed = 0.0;
        for step in 0..self.config.round_steps {
            let com = self.com_state(&measured);
            let sol = match mpc.solve(com, target, &mcr) {
                Ok(s) => s,
                Err(_) => return Ok((step, RoundEnd::SolverFailed, pushed, Some(mcr))),
            };
            run.solve_times.push(sol.solve_time);
            run.clarabel_solves += (sol.solver == MpcSolver::Clarabel) as usize;
            let u = sol.u.first().copied().unwrap_or_else(Vector2::zeros);
            if !(u.x.is_finite() && u.y.is_finite()) {
                return Ok((step, RoundEnd::SolverFailed, pushed, Some(mcr)));
            }
            let d = measured.vec_to_world(u);
            let len = d.norm();
            let to = run.plant.pusher() + d;
            if !run.plant.workspace().contains(to.x, to.y) {
                return Ok((step, RoundEnd::WorkspaceLimit, pushed, Some(mcr)));
            }
            let (pose_before, pusher_before) = (measured, run.plant.pusher());
            if let Err(e) = run.plant.push(d, self.config.pusher_speed) {
                run.abort(aborted(e)?);
                return Ok((step, RoundEnd::Aborted, pushed, Some(mcr)));
            }
            run.sim_time += len / self.config.pusher_speed;
            run.pusher_travel += len;
            pushed += len;
            run.control_steps += 1;
            run.record(index);
            measured = match run.plant.measure() {
                Ok(m) => m,
                Err(e) => {
                    run.abort(aborted(e)?);
                    return Ok((step + 1, RoundEnd::Aborted, pushed, Some(mcr)));
                }
            };
            run.measured = measured;
            if let Some(est) = run.estimator.as_mut() {
                let obs = PushObservation {
                    contact_body: c,
                    normal_body: pp.normal,
                    pose_before,
                    pose_after: measured,
                    pusher_before,
                    pusher_after: run.plant.pusher(),
                    com_body: self.object.com(),
                };
                // Predicted by every candidate before the estimator learns from it.
                let nominal = [est.nominal_h(), est.nominal_mu_c()];
                run.model_check
                    .observe(&obs, nominal, [est.h(), est.mu_c()], self.length);
                est.observe(&obs);
            }
            if run.plant.out_of_workspace() {
                return Ok((step + 1, RoundEnd::OutOfWorkspace, pushed, Some(mcr)));
            }
            if self.at_goal(&measured, &goal) {
                return Ok((step + 1, RoundEnd::Goal, pushed, Some(mcr)));
            }
            let com = self.com_state(&measured);
            if !mcr.contains(Point2::new(com[0], com[1])) {
                return Ok((step + 1, RoundEnd::LeftMcr, pushed, Some(mcr)));
            }
            let contact = measured.to_body(run.plant.pusher());
            if (contact - pp.pusher_centre(run.plant.pusher_radius())).norm() > self.config.max_contact_drift {
                return Ok((step + 1, RoundEnd::ContactLost, pushed, Some(mcr)));
            }
            history.push(self.error(&measured, &goal));
            let k = self.config.stall_steps;
            if history.len() > k {
                let then = history[history.len() - 1 - k];
                if then - history[history.len() - 1] < stall_progress {
                    return Ok((step + 1, RoundEnd::Stalled, pushed, Some(mcr)));
                }
            }
        }
        Ok((self.config.round_steps, RoundEnd::StepLimit, pushed, Some(mcr)))
    }
}

/// The reason of an abort, or the simulator error to propagate.
fn aborted(e: PlantError) -> Result<String, ExecError> {
    match e {
        PlantError::Aborted(reason) | PlantError::Unreachable(reason) => Ok(reason),
        PlantError::Sim(e) => Err(e.into()),
    }
}
