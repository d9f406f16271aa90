//! A round (one MDP step of Sec. 3.3): the pusher relocates to the chosen
//! point, then pushes from it, by SP-PP's open-loop primitive (Sec. 4.1)
//! or by SP-MPC's MPC (eq. 10) inside the round's MCR; and the look-ahead,
//! a round under the nominal model (or an episode's estimate).

use super::{EpisodeRun, ExecError, Executor, Method, ModelParams, Round, RoundEnd, aborted};
use crate::estimate::PushObservation;
use crate::geometry::Pose;
use crate::limit_surface::LimitSurface;
use crate::mcr::Mcr;
use crate::mpc::{MpcController, MpcSolver};
use crate::object::PushPoint;
use crate::plant::{Approach, Plant, PlantError};
use crate::relocation;
use crate::sim::{SimConfig, Simulator};
use nalgebra::{Point2, Vector2};

impl Executor {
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

    /// Relocates the pusher to point `id`, then pushes from it.
    pub(super) fn run_round<P: Plant>(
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
