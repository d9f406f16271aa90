//! The episode loop (Fig. 2): an episode started in a plant, then one
//! decision and its round at a time until it ends. Success is judged only
//! on a settled estimate (the pusher halted and retreated, the object at
//! rest); the run is closed into its [`Episode`] and metrics.

use super::{
    Episode, EpisodeEnd, EpisodeRun, ExecError, Executor, ModelEstimate, Round, RoundEnd, Selector, SolveStats, aborted,
};
use crate::estimate::{EstimatorConfig, ParamEstimator};
use crate::feasibility::{self, Feasibility, FeasibilityInput, StallMemory};
use crate::geometry::{Pose, wrap_angle};
use crate::model_check::ModelCheck;
use crate::plant::{Plant, PlantError};
use crate::sim::Simulator;
use nalgebra::{Point2, Vector2};
use std::time::Instant;

impl Executor {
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
    pub(super) fn open<P: Plant>(&self, mut plant: P, goal: Pose, record: bool) -> Result<EpisodeRun<P>, ExecError> {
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
}
