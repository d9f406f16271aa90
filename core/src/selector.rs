//! Push-point selection policies π(s) (the paper's Sec. 3.3): what a
//! selector sees when it decides, and the fixed, random and greedy
//! selectors. The learned one is [`crate::learn::QPolicy`].
//!
//! Every selector chooses only among the points the executor reports
//! feasible for the state ([`crate::feasibility`]): an approach inside the
//! workspace, a relocation path, and not a repeat of a round that did not
//! move the object from (nearly) this state.

use crate::executor::{ExecError, Executor};
use crate::feasibility::Feasibility;
use crate::geometry::Pose;
use crate::object::Object;
use nalgebra::Point2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a selector sees when it decides.
#[derive(Debug, Clone, Copy)]
pub struct DecisionState<'a> {
    pub object: &'a Object,
    /// Measured pose of {B}.
    pub pose: Pose,
    pub goal: Pose,
    /// 0-based decision index in the episode.
    pub decision: usize,
    /// The previous round's point.
    pub previous: Option<u32>,
    /// The pusher's disk centre in {W}; `None` while it is parked outside
    /// the workspace (lifted above the first point: the first relocation
    /// is free).
    pub pusher: Option<Point2<f64>>,
    /// Which points may be chosen now; `None`: all of them (a one-off
    /// decision with no episode around it).
    pub feasibility: Option<&'a Feasibility>,
    /// The model the episode has estimated from its pushes so far, once
    /// trusted (`None`: the nominal one).
    pub model: Option<ModelParams>,
}

/// The model parameters that matter for a round: the limit-surface ratio
/// h (m) and the contact friction μ_c.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ModelParams {
    pub h: f64,
    pub mu_c: f64,
}

impl<'a> DecisionState<'a> {
    /// A one-off decision with no episode around it: every point allowed,
    /// the nominal model, the pusher parked.
    pub fn one_off(object: &'a Object, pose: Pose, goal: Pose) -> DecisionState<'a> {
        DecisionState {
            object,
            pose,
            goal,
            decision: 0,
            previous: None,
            pusher: None,
            feasibility: None,
            model: None,
        }
    }
}

impl DecisionState<'_> {
    /// Whether point `id` may be chosen now.
    pub fn is_feasible(&self, id: u32) -> bool {
        self.feasibility.is_none_or(|f| f.is_feasible(id))
    }

    /// The ids of the points that may be chosen now, in the object's order.
    pub fn feasible_ids(&self) -> Vec<u32> {
        self.object
            .push_points()
            .iter()
            .map(|p| p.id)
            .filter(|&id| self.is_feasible(id))
            .collect()
    }

    fn none_feasible(&self) -> ExecError {
        ExecError::Selector(match self.feasibility {
            Some(f) => format!("no feasible push point: {}", f.describe()),
            None => "the object has no push points".into(),
        })
    }
}

/// A push-point selection policy π(s) (Sec. 3.3).
pub trait Selector {
    fn name(&self) -> String;
    /// Picks a feasible push point id of `state.object`.
    fn select(&mut self, state: &DecisionState<'_>, exec: &Executor) -> Result<u32, ExecError>;
}

/// Always the same point (for tests and ablations; it does not look at
/// feasibility, so the executor refuses it when the point is infeasible).
pub struct FixedSelector(pub u32);

impl Selector for FixedSelector {
    fn name(&self) -> String {
        format!("fixed:{}", self.0)
    }
    fn select(&mut self, _: &DecisionState<'_>, _: &Executor) -> Result<u32, ExecError> {
        Ok(self.0)
    }
}

/// A uniformly random feasible point, seeded.
pub struct RandomSelector(ChaCha8Rng);

impl RandomSelector {
    pub fn new(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(7);
        RandomSelector(rng)
    }
}

impl Selector for RandomSelector {
    fn name(&self) -> String {
        "random".into()
    }
    fn select(&mut self, state: &DecisionState<'_>, _: &Executor) -> Result<u32, ExecError> {
        let ids = state.feasible_ids();
        if ids.is_empty() {
            return Err(state.none_feasible());
        }
        Ok(ids[self.0.random_range(0..ids.len())])
    }
}

/// The model-based oracle: simulates one round from every feasible point
/// with the executor's model (no noise, its current μ_c and h, the measured
/// pose) and takes the point whose round ends closest to the goal.
///
/// The look-aheads are independent, so [`Selector::select`] runs them in
/// parallel on rayon's pool; [`GreedySelector::choose`] can run them in
/// order instead (a server already busy with other calls gains nothing
/// from splitting one). The choice does not depend on which: the lowest
/// cost wins, ties to the object's earlier point, as in a loop.
pub struct GreedySelector;

impl GreedySelector {
    /// The greedy choice, with the look-aheads in parallel or in order.
    pub fn choose(state: &DecisionState<'_>, exec: &Executor, parallel: bool) -> Result<u32, ExecError> {
        use rayon::prelude::*;
        let ids: Vec<u32> = state
            .feasible_ids()
            .into_iter()
            .filter(|&id| exec.reachable(state, id))
            .collect();
        let look = |&id: &u32| -> Result<f64, ExecError> {
            let end = exec.lookahead_with(state.pose, state.goal, id, state.model)?;
            Ok(exec.error(&end, &state.goal))
        };
        let costs: Vec<Result<f64, ExecError>> = if parallel {
            ids.par_iter().map(look).collect()
        } else {
            ids.iter().map(look).collect()
        };
        let mut best: Option<(f64, u32)> = None;
        for (&id, cost) in ids.iter().zip(costs) {
            let cost = cost?;
            if best.is_none_or(|(c, _)| cost < c) {
                best = Some((cost, id));
            }
        }
        best.map(|(_, id)| id).ok_or_else(|| state.none_feasible())
    }
}

impl Selector for GreedySelector {
    fn name(&self) -> String {
        "greedy".into()
    }
    fn select(&mut self, state: &DecisionState<'_>, exec: &Executor) -> Result<u32, ExecError> {
        GreedySelector::choose(state, exec, true)
    }
}
