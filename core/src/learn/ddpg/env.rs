//! The direct-control pushing environment of the DDPG-HER baseline: what
//! the actor sees ([`observe`]), what its action does ([`displacement`]),
//! the sparse reward ([`reward`]), the episode's start, and one episode
//! on any [`Plant`] ([`run_episode`]: the simulator, or a lab cell, where
//! every action is one PUSH_STEP).
//!
//! Everything an episode is judged by is the switching executor's: the same
//! start poses (`eval::draw_start`), workspace, success thresholds and
//! settled-estimate test ([`Executor::settled_at_goal`]), and the same
//! [`Episode`] record, so the two methods' numbers compare directly.

use super::super::{LearnError, error_in_goal_frame};
use super::DdpgConfig;
use crate::executor::{Episode, EpisodeEnd, Executor, SolveStats, TrajectoryPoint};
use crate::geometry::{Polygon, Pose, wrap_angle};
use crate::plant::{Approach, Plant, PlantError};
use crate::sim::Workspace;
use nalgebra::{Point2, Vector2};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// A recorded trajectory's `round` is the control step over this.
pub const DRAWING_BLOCK: usize = 20;

/// Observation size: see [`observe`].
pub const OBS: usize = 17;
/// The first version's observation (entries 0–11 of [`observe`]): model
/// files of actors trained on it still load and act, reading only these.
pub const OBS_POSE_ONLY: usize = 12;
/// Action size: a pusher displacement in {B}.
pub const ACTIONS: usize = 2;
/// The pusher's position in {B} is divided by this (m): about the size
/// of the paper's objects.
pub const PUSHER_SCALE: f64 = 0.1;

/// What the observation needs of the scene besides the poses: the table
/// and the object's outline and the pusher's size, for the contact
/// entries.
#[derive(Debug, Clone, Copy)]
pub struct Scene<'a> {
    pub workspace: Workspace,
    /// The object's outline in {B}.
    pub polygon: &'a Polygon,
    pub pusher_radius: f64,
}

impl<'a> Scene<'a> {
    /// The scene of an executor's object on its simulator's table, with
    /// `pusher_radius` (the plant's).
    pub fn of(exec: &'a Executor, workspace: Workspace, pusher_radius: f64) -> Scene<'a> {
        Scene {
            workspace,
            polygon: exec.object().polygon(),
            pusher_radius,
        }
    }

    /// The simulator's scene for training: its table, and its pusher
    /// radius (the configured one, else the object's).
    pub fn simulated(exec: &'a Executor) -> Scene<'a> {
        let sim = exec.config().sim;
        Scene::of(
            exec,
            sim.workspace,
            sim.pusher_radius.unwrap_or(exec.object().pusher_radius()),
        )
    }
}

/// The actor's and critic's input for a measured pose, the pusher's
/// centre and a goal (all in {W}), every entry in about [−1, 1]:
///
/// - 0–3: the pose error in the goal frame (`error_in_goal_frame`, the
///   DQN's state) as `Δx / sx`, `Δy / sy`, `sin Δθ`, `cos Δθ`, with
///   `sx`, `sy` half the workspace's extents (an angle as its sine and
///   cosine has no jump at ±π);
/// - 4–5: the goal's position in {B}, over `sx`, `sy` (the action acts in
///   {B}, so the network need not learn the rotation from the goal frame);
/// - 6–7: the pusher's centre in {B} over [`PUSHER_SCALE`] (where it is
///   against the object);
/// - 8–11: the object's position in the workspace (from its centre, over
///   `sx`, `sy`) and `sin θ`, `cos θ`: where the table's edges are, which
///   an episode must not push the object over;
/// - 12–16, the contact: the gap between the pusher's disk and the
///   object over [`PUSHER_SCALE`] (0 touching, negative never in the
///   simulator), the unit normal into the object at the outline's point
///   closest to the pusher, in {B}, and that point in {B} over
///   [`PUSHER_SCALE`]. Entries 6–7 say the same in principle, but a small
///   network must learn an outline's faces from them: with only 0–11, 9
///   of the 75 episodes the greedy actor of 2 400 epochs on L ran out of
///   steps in never moved the object, the pusher stepping back and forth
///   beside it (BENCHMARKS.md, "DDPG-HER"). The entries cost little and
///   did no harm; n-step returns did more (`DdpgConfig::n_step`).
///
/// Only 0–5 depend on the goal, which HER relabels.
pub fn observe(pose: &Pose, pusher: Point2<f64>, goal: &Pose, scene: &Scene) -> [f32; OBS] {
    let ws = &scene.workspace;
    let sx = ((ws.max[0] - ws.min[0]) / 2.0).max(1e-3);
    let sy = ((ws.max[1] - ws.min[1]) / 2.0).max(1e-3);
    let (cx, cy) = ((ws.max[0] + ws.min[0]) / 2.0, (ws.max[1] + ws.min[1]) / 2.0);
    let e = error_in_goal_frame(pose, goal);
    let g = pose.to_body(Point2::new(goal.x, goal.y));
    let q = pose.to_body(pusher);
    let (s, c) = e[2].sin_cos();
    let (st, ct) = pose.theta.sin_cos();
    let (closest, inside) = scene.polygon.project_and_contains(q);
    let gap = if inside { -closest.distance } else { closest.distance } - scene.pusher_radius;
    let normal = if inside || closest.distance < 1e-12 {
        scene.polygon.inward_normal(closest.edge)
    } else {
        (closest.point - q) / closest.distance
    };
    [
        e[0] / sx,
        e[1] / sy,
        s,
        c,
        g.x / sx,
        g.y / sy,
        q.x / PUSHER_SCALE,
        q.y / PUSHER_SCALE,
        (pose.x - cx) / sx,
        (pose.y - cy) / sy,
        st,
        ct,
        gap / PUSHER_SCALE,
        normal.x,
        normal.y,
        closest.point.x / PUSHER_SCALE,
        closest.point.y / PUSHER_SCALE,
    ]
    .map(|v| {
        if v.is_finite() {
            v.clamp(-10.0, 10.0) as f32
        } else {
            0.0
        }
    })
}

/// The pusher displacement in {W} an action asks for: `action` (each
/// component clamped to [−1, 1]) times `max_step` along the axes of {B}
/// (the measured pose's), shortened so the pusher's centre stays inside
/// the workspace (the [`Plant`] contract).
pub fn displacement(
    pose: &Pose,
    pusher: Point2<f64>,
    action: [f32; ACTIONS],
    max_step: f64,
    ws: &Workspace,
) -> Vector2<f64> {
    let a = action.map(|v| {
        if v.is_finite() {
            (v as f64).clamp(-1.0, 1.0)
        } else {
            0.0
        }
    });
    let d = pose.vec_to_world(Vector2::new(a[0], a[1]) * max_step);
    let target = Point2::new(
        (pusher.x + d.x).clamp(ws.min[0], ws.max[0]),
        (pusher.y + d.y).clamp(ws.min[1], ws.max[1]),
    );
    target - pusher
}

/// HER's sparse reward: 0 when `achieved` meets the success thresholds
/// of `goal`, −1 otherwise.
pub fn reward(exec: &Executor, achieved: &Pose, goal: &Pose) -> f32 {
    if exec.at_goal(achieved, goal) { 0.0 } else { -1.0 }
}

/// The push point an episode with simulator seed `seed` starts touching:
/// the pusher begins at a point drawn uniformly from the object's (the
/// switching methods' first relocation is free too: their pusher starts
/// lifted above their first choice).
pub fn start_point(exec: &Executor, seed: u64) -> u32 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(21);
    let points = exec.object().push_points();
    // An object without push points has no start: 0 is no point's id, and
    // `start_approach` then says so.
    if points.is_empty() {
        return 0;
    }
    points[rng.random_range(0..points.len())].id
}

/// The approach to push point `id` (touching it), as the executor's first
/// round makes it: no planned path, in the executor's relocation mode (a
/// planar cell plans its own way around the object; §9 of
/// docs/cell-protocol.md).
pub fn start_approach(exec: &Executor, id: u32, radius: f64) -> Result<Approach, LearnError> {
    let pp = exec
        .object()
        .push_point(id)
        .ok_or_else(|| LearnError::Network(format!("push point {id}: not on {}", exec.object().name())))?;
    Ok(Approach {
        target_body: pp.pusher_centre(radius),
        outward_body: -pp.normal,
        path_world: Vec::new(),
        mode: exec.config().relocation,
        clearance: exec.config().approach_clearance,
    })
}

/// A state an episode acted from (or ended in, with no action): what HER
/// stores.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HerStep {
    /// The measured pose of {B}.
    pub pose: Pose,
    /// The pusher's centre in {W}.
    pub pusher: Point2<f64>,
    /// The action taken from it; `None` for the final state.
    pub action: Option<[f32; ACTIONS]>,
}

/// What a policy is asked for at each control step.
pub trait Actor {
    fn act(&mut self, obs: &[f32; OBS]) -> [f32; ACTIONS];
}

impl<F: FnMut(&[f32; OBS]) -> [f32; ACTIONS]> Actor for F {
    fn act(&mut self, obs: &[f32; OBS]) -> [f32; ACTIONS] {
        self(obs)
    }
}

/// One DDPG-HER episode on `plant` (object placed, pusher anywhere clear):
/// the pusher is brought to push point `first` and the actor then moves
/// it by one bounded displacement per control step until the settled
/// estimate meets the goal, the object leaves the workspace, the plant
/// aborts, or `config.episode_steps` steps. Success is judged exactly as
/// the executor judges it: a measurement within the thresholds halts the
/// pusher, which retreats by the approach clearance, and the settled
/// estimate must meet them by twice its standard error; if it does not,
/// the episode goes on. `Episode::decisions` and `control_steps` both
/// count control steps (every step is a decision of the actor);
/// `rounds` is empty.
pub fn run_episode<P: Plant>(
    exec: &Executor,
    config: &DdpgConfig,
    actor: &mut dyn Actor,
    plant: P,
    goal: Pose,
    first: u32,
    record: bool,
) -> Result<(Episode, P), LearnError> {
    run_episode_observed(exec, config, actor, plant, goal, first, record, &mut |_| {})
}

/// [`run_episode`], telling `observe_step` every state acted from and the
/// final one.
#[allow(clippy::too_many_arguments)]
pub fn run_episode_observed<P: Plant>(
    exec: &Executor,
    config: &DdpgConfig,
    actor: &mut dyn Actor,
    mut plant: P,
    goal: Pose,
    first: u32,
    record: bool,
    observe_step: &mut dyn FnMut(HerStep),
) -> Result<(Episode, P), LearnError> {
    let wall = Instant::now();
    let ws = plant.workspace();
    let scene = Scene::of(exec, ws, plant.pusher_radius());
    let speed = exec.config().pusher_speed;
    let mut abort_reason = None;
    let note = |e: PlantError, during: &str| -> Result<String, LearnError> {
        match e {
            PlantError::Aborted(r) | PlantError::Unreachable(r) => Ok(r),
            PlantError::Sim(e) => Err(LearnError::Exec(e.into())),
        }
        .map(|r| format!("{during}: {r}"))
    };
    let approach = start_approach(exec, first, plant.pusher_radius())?;
    if let Err(e) = plant.relocate(&approach) {
        abort_reason = Some(note(e, "bringing the pusher to its first point")?);
    }
    let mut measured = match plant.measure() {
        Ok(p) => p,
        Err(e) => {
            abort_reason.get_or_insert(note(e, "measuring")?);
            plant.truth()
        }
    };
    let (mut steps, mut travel, mut sim_time, mut path, mut angle) = (0usize, 0.0, 0.0, 0.0, 0.0);
    let mut settled = None;
    let mut trajectory = Vec::new();
    let mut last = plant.truth();
    let mut end = None;
    // With no rounds, a trajectory point's `round` counts blocks of
    // [`DRAWING_BLOCK`] control steps, so a drawing shows the object along
    // the way.
    let point = |t: f64, steps: usize, plant: &P| TrajectoryPoint {
        t,
        pose: plant.truth().as_array(),
        pusher: [plant.pusher().x, plant.pusher().y],
        round: steps / DRAWING_BLOCK,
    };
    if record {
        trajectory.push(point(0.0, 0, &plant));
    }
    while end.is_none() {
        if abort_reason.is_some() {
            end = Some(EpisodeEnd::Aborted);
            break;
        }
        if exec.at_goal(&measured, &goal) {
            let away = plant.pusher() - Point2::new(measured.x, measured.y);
            let retreat = if away.norm() > 1e-9 {
                away.normalize() * exec.config().approach_clearance
            } else {
                Vector2::zeros()
            };
            match plant.settle(retreat, exec.config().settle_samples) {
                Ok(s) => {
                    travel += retreat.norm();
                    sim_time += retreat.norm() / speed;
                    measured = s.pose;
                    settled = Some(s);
                    if exec.settled_at_goal(&s, &goal) {
                        end = Some(EpisodeEnd::Success);
                        break;
                    }
                }
                Err(e) => {
                    abort_reason = Some(note(e, "settling")?);
                    continue;
                }
            }
        }
        if plant.out_of_workspace() {
            end = Some(EpisodeEnd::OutOfWorkspace);
            break;
        }
        if steps >= config.episode_steps {
            end = Some(EpisodeEnd::DecisionLimit);
            break;
        }
        let obs = observe(&measured, plant.pusher(), &goal, &scene);
        let a = actor.act(&obs);
        observe_step(HerStep {
            pose: measured,
            pusher: plant.pusher(),
            action: Some(a),
        });
        let d = displacement(&measured, plant.pusher(), a, config.max_step, &ws);
        steps += 1;
        if d.norm() > 0.0 {
            if let Err(e) = plant.push(d, speed) {
                abort_reason = Some(note(e, "pushing")?);
                continue;
            }
            travel += d.norm();
            sim_time += d.norm() / speed;
        }
        let now = plant.truth();
        path += (now.x - last.x).hypot(now.y - last.y);
        angle += wrap_angle(now.theta - last.theta).abs();
        last = now;
        if record {
            trajectory.push(point(sim_time, steps, &plant));
        }
        match plant.measure() {
            Ok(p) => {
                measured = p;
                settled = None;
            }
            Err(e) => abort_reason = Some(note(e, "measuring")?),
        }
    }
    observe_step(HerStep {
        pose: measured,
        pusher: plant.pusher(),
        action: None,
    });
    let end = end.unwrap_or(EpisodeEnd::DecisionLimit);
    let final_error = [
        (measured.x - goal.x).hypot(measured.y - goal.y),
        wrap_angle(measured.theta - goal.theta).abs(),
    ];
    let episode = Episode {
        success: end == EpisodeEnd::Success,
        end,
        decisions: steps,
        control_steps: steps,
        switches: 0,
        path_length: path,
        angle_path: angle,
        pusher_travel: travel,
        sim_time_s: sim_time,
        wall_time_s: wall.elapsed().as_secs_f64(),
        mpc_solve_us: SolveStats::default(),
        final_pose: plant.truth().as_array(),
        final_estimate: measured.as_array(),
        final_error,
        settled: settled.is_some_and(|s| s.settled),
        goal: goal.as_array(),
        rounds: Vec::new(),
        trajectory,
        abort_reason,
        estimate: None,
    };
    Ok((episode, plant))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_action_moves_the_pusher_along_the_objects_axes_and_stays_on_the_table() {
        let ws = Workspace::default();
        let pose = Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        // +x of {B} is +y of {W} at θ = π/2.
        let d = displacement(&pose, Point2::new(0.0, 0.0), [1.0, 0.0], 0.01, &ws);
        assert!(d.x.abs() < 1e-12 && (d.y - 0.01).abs() < 1e-12, "{d:?}");
        // Clamped to the bound, and to the table's edge.
        let d = displacement(&pose, Point2::new(0.0, 0.245), [5.0, f32::NAN], 0.01, &ws);
        assert!((d.y - 0.005).abs() < 1e-12 && d.x.abs() < 1e-12, "{d:?}");
    }

    #[test]
    fn the_observation_sees_the_goal_from_the_object() {
        let exec = Executor::new(
            crate::object::Object::builtin("T").unwrap(),
            crate::executor::ExecConfig::default(),
        )
        .unwrap();
        let scene = Scene::of(&exec, Workspace::default(), 0.01);
        let pose = Pose::new(0.1, 0.0, std::f64::consts::FRAC_PI_2);
        let goal = Pose::default();
        let o = observe(&pose, Point2::new(0.1, 0.05), &goal, &scene);
        // Goal-frame error: (0.1, 0) over 0.25; Δθ = π/2.
        assert!((o[0] - 0.4).abs() < 1e-6 && o[1].abs() < 1e-6);
        assert!((o[2] - 1.0).abs() < 1e-6 && o[3].abs() < 1e-6);
        // The goal, 0.1 m along −x of {W}, is along +y of {B}.
        assert!(o[4].abs() < 1e-6 && (o[5] - 0.4).abs() < 1e-6, "{o:?}");
        // The pusher, 0.05 m along +y of {W}, is along +x of {B}.
        assert!((o[6] - 0.5).abs() < 1e-6 && o[7].abs() < 1e-6, "{o:?}");
        // The T's stem's right side (x = 0.023 in {B}) is the closest: a
        // gap of 0.027 m less the radius, the normal along −x of {B}.
        assert!((o[12] - 0.17).abs() < 1e-6, "{o:?}");
        assert!((o[13] + 1.0).abs() < 1e-6 && o[14].abs() < 1e-6, "{o:?}");
        assert!((o[15] - 0.23).abs() < 1e-6 && o[16].abs() < 1e-6, "{o:?}");
        // Touching the crossbar from below, 0.01 m under its bottom edge.
        let q = pose.to_world(Point2::new(0.0, -0.088));
        let o = observe(&pose, q, &goal, &scene);
        assert!(
            o[12].abs() < 1e-6 && o[13].abs() < 1e-6 && (o[14] - 1.0).abs() < 1e-6,
            "{o:?}"
        );
    }
}
