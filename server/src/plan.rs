//! The Plan call: which push point, and the MPC's planned inputs over its
//! horizon, for one measured pose — one decision and one MPC solve of the
//! executor's round (`switchpush_core::executor`), for users who run their
//! own control loop.
//!
//! The point is the one given, the learned policy's argmax (`QPolicy`), or
//! the greedy selector's choice (a nominal-model lookahead from every point).
//! The MPC is set up as `Executor::mpc_round` does: contact `c` = push point
//! − CoM, its normal, the object's limit surface, μ_c of the simulator's
//! defaults, and the round's MCR from the current CoM to the goal's CoM.

use crate::error::ApiError;
use crate::types::{PlanResponse, Pose, Vec2};
use nalgebra::Point2;
use std::sync::atomic::{AtomicUsize, Ordering};
use switchpush_core::executor::{DecisionState, ExecConfig, Executor, GreedySelector};
use switchpush_core::learn::QPolicy;
use switchpush_core::mcr::Mcr;
use switchpush_core::mpc::MpcController;
use switchpush_core::{Object, geometry};

fn finite_pose(field: &str, p: Option<Pose>) -> Result<geometry::Pose, ApiError> {
    let p = p.ok_or_else(|| ApiError::invalid(field, "required"))?;
    for (name, v) in [("x", p.x), ("y", p.y), ("theta", p.theta)] {
        if !v.is_finite() {
            return Err(ApiError::invalid(
                format!("{field}.{name}"),
                format!("must be finite, got {v}"),
            ));
        }
    }
    if p.x.abs() > 100.0 || p.y.abs() > 100.0 {
        return Err(ApiError::invalid(field, "position must be within 100 m of the origin"));
    }
    Ok(geometry::Pose::new(p.x, p.y, p.theta))
}

/// Plans one decision for `object`. `push_point` 0 lets the policy (or the
/// greedy selector when `policy` is `None`) choose.
pub fn plan(
    object: &Object,
    pose: Option<Pose>,
    goal: Option<Pose>,
    push_point: u32,
    policy: Option<&QPolicy>,
) -> Result<PlanResponse, ApiError> {
    let pose = finite_pose("pose", pose)?;
    let goal = finite_pose("goal", goal)?;
    let exec = Executor::new(object.clone(), ExecConfig::default()).map_err(ApiError::internal)?;
    let mut q_values = Vec::new();
    let id = if push_point != 0 {
        if object.push_point(push_point).is_none() {
            let ids: Vec<String> = object.push_points().iter().map(|p| p.id.to_string()).collect();
            return Err(ApiError::invalid(
                "push_point",
                format!(
                    "object {:?} has no push point {push_point}; its ids are {}",
                    object.name(),
                    ids.join(", ")
                ),
            ));
        }
        push_point
    } else if let Some(policy) = policy {
        q_values = policy.q_values_at(&pose, &goal).into_iter().map(f64::from).collect();
        if policy.point_ids().is_empty() {
            return Err(ApiError::failed_precondition("model", "the model has no push points"));
        }
        policy.choose(&pose, &goal)
    } else {
        let state = DecisionState::one_off(object, pose, goal);
        // Split one call's look-aheads over the cores only while fewer
        // greedy calls than cores are running: under load the calls
        // themselves fill the cores, and splitting each would only make
        // them wait on one another (the choice is the same either way).
        let _running = GREEDY_IN_FLIGHT.enter();
        let parallel = GREEDY_IN_FLIGHT.count() <= cores();
        GreedySelector::choose(&state, &exec, parallel).map_err(|e| ApiError::failed_precondition("object", e))?
    };
    let pp = object
        .push_point(id)
        .ok_or_else(|| ApiError::internal(format!("push point {id} vanished")))?;
    let radius = exec.config().sim.pusher_radius.unwrap_or(object.pusher_radius());
    let pusher = pose.to_world(pp.pusher_centre(radius));
    let com = exec.com_state(&pose);
    let mut out = PlanResponse {
        push_point: id,
        q_values,
        inputs: Vec::new(),
        predicted: vec![Pose {
            x: com[0],
            y: com[1],
            theta: com[2],
        }],
        at_goal: exec.at_goal(&pose, &goal),
        solve_us: 0.0,
        pusher_start: Vec2 {
            x: pusher.x,
            y: pusher.y,
        },
    };
    if out.at_goal {
        return Ok(out);
    }
    let mut cfg = exec.config().mpc;
    cfg.mu_c = exec.config().sim.mu_c;
    let c = pp.position - object.com();
    // Building a controller (clarabel's set-up and symbolic factorisation)
    // costs several solves, so controllers are pooled per contact and reset
    // (they keep no plan between calls).
    let key = ControllerKey::new(object, id, c, pp.normal, cfg);
    let mut mpc = match take_controller(&key) {
        Some(m) => m,
        None => MpcController::new(cfg, c, pp.normal, object.limit_surface())
            .map_err(|e| ApiError::failed_precondition("push_point", format!("cannot set up the MPC: {e}")))?,
    };
    mpc.reset();
    let target = exec.com_state(&goal);
    let mcr = Mcr::for_round(
        Point2::new(com[0], com[1]),
        Point2::new(target[0], target[1]),
        &exec.config().mcr,
    );
    let sol = mpc.solve(com, target, &mcr);
    give_back_controller(key, mpc);
    let sol = sol.map_err(|e| ApiError::failed_precondition("pose", format!("the MPC found no plan: {e}")))?;
    out.inputs = sol.u.iter().map(|u| Vec2 { x: u.x, y: u.y }).collect();
    out.predicted = sol
        .predicted
        .iter()
        .map(|s| Pose {
            x: s[0],
            y: s[1],
            theta: s[2],
        })
        .collect();
    out.solve_us = sol.solve_time.as_secs_f64() * 1e6;
    Ok(out)
}

/// Identifies a contact's controller: the object, the point, its geometry
/// and the MPC settings (bit patterns, so a changed object never reuses a
/// stale controller).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct ControllerKey {
    object: String,
    point: u32,
    bits: [u64; 5],
    config: String,
}

impl ControllerKey {
    fn new(
        object: &Object,
        point: u32,
        c: nalgebra::Vector2<f64>,
        n: nalgebra::Vector2<f64>,
        cfg: switchpush_core::mpc::MpcConfig,
    ) -> ControllerKey {
        ControllerKey {
            object: object.name().to_string(),
            point,
            bits: [
                c.x.to_bits(),
                c.y.to_bits(),
                n.x.to_bits(),
                n.y.to_bits(),
                object.limit_surface().h.to_bits(),
            ],
            config: format!("{cfg:?}"),
        }
    }
}

/// Idle controllers per contact, at most this many each.
const POOL_PER_CONTACT: usize = 64;

type Pool = std::sync::Mutex<std::collections::HashMap<ControllerKey, Vec<MpcController>>>;

fn pool() -> &'static Pool {
    static POOL: std::sync::OnceLock<Pool> = std::sync::OnceLock::new();
    POOL.get_or_init(Default::default)
}

fn take_controller(key: &ControllerKey) -> Option<MpcController> {
    let mut p = pool().lock().unwrap_or_else(|e| e.into_inner());
    p.get_mut(key).and_then(Vec::pop)
}

fn give_back_controller(key: ControllerKey, mpc: MpcController) {
    let mut p = pool().lock().unwrap_or_else(|e| e.into_inner());
    let idle = p.entry(key).or_default();
    if idle.len() < POOL_PER_CONTACT {
        idle.push(mpc);
    }
}

/// Greedy Plan calls running now.
static GREEDY_IN_FLIGHT: InFlight = InFlight(AtomicUsize::new(0));

struct InFlight(AtomicUsize);

/// Counts a call as running until dropped.
struct Running<'a>(&'a AtomicUsize);

impl InFlight {
    fn enter(&self) -> Running<'_> {
        self.0.fetch_add(1, Ordering::SeqCst);
        Running(&self.0)
    }
    fn count(&self) -> usize {
        self.0.load(Ordering::SeqCst)
    }
}

impl Drop for Running<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
