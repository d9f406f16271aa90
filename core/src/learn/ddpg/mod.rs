//! The paper's data-driven baseline (Sec. 4.2, "DDPG-HER"): goal-conditioned
//! DDPG (Lillicrap et al. 2016) with hindsight experience replay
//! (Andrychowicz et al. 2017), acting on the pusher directly: no push
//! points, no MCR, no MPC.
//!
//! # The MDP
//!
//! - **Step**: one control step. The action `a ∈ [−1, 1]²` moves the
//!   pusher by `a · max_step` along the axes of {B} (the measured pose's;
//!   `max_step` is Table 3's MPC input bound `u_max` = 0.01 m, so both
//!   methods move the pusher at most as far per control step), clipped so
//!   the pusher's centre stays in the workspace ([`env::displacement`]).
//!   Acting in {B} makes the policy the same wherever the object lies.
//! - **Observation** ([`env::observe`], 17 numbers): the pose error in the
//!   goal frame (the DQN's state, the angle as sine and cosine), the goal in
//!   {B}, the pusher in {B}, the object's pose on the table (where
//!   its edges are), and the contact: the gap between the pusher and the
//!   object, and the normal and position of the outline's point closest
//!   to the pusher. (Model files of the first version's 12-number
//!   observation, without the contact, still load and act.)
//! - **Reward**: sparse, as HER expects: 0 when the pose meets the success
//!   thresholds of the goal (0.015 m, 2.5°, "Testing Details"), −1
//!   otherwise. Pushing the object off the table is terminal, with the
//!   value of failing for ever (`−1 / (1 − γ)`), so it is never a way out
//!   of the −1s; otherwise targets bootstrap and are clipped to
//!   `[−1 / (1 − γ), 0]`, as baselines does.
//! - **Start**: the switching methods' start poses (`eval::draw_start`,
//!   the same for the same seed), the pusher touching a push point drawn
//!   from the episode's seed (their first relocation is free as well).
//! - **End**: as an executor episode ([`env::run_episode`]): success on a
//!   settled estimate, the object off the table, or the episode's budget.
//!
//! # The episode budget
//!
//! The switching methods' budget is 70 decisions ("Testing Details"); a
//! decision is a round, and rounds differ in length, so 70 decisions do
//! not translate into control steps by themselves. They are compared in
//! simulated time, which both methods spend at the same pusher speed
//! (0.05 m/s): an SP-MPC round is at most `round_steps` (40) control steps
//! of at most 0.01 m, 8 s. Measured (BENCHMARKS.md, "DDPG-HER"; `eval
//! --object T --episodes 60`, SP-MPC with the greedy selector), SP-MPC's
//! episodes take a median of 3 rounds and 12 s of simulated time, the
//! slowest tenth 18 s or more, the slowest 25 s. DDPG-HER gets
//! [`DdpgConfig::episode_steps`] = 150 control steps of at most 0.2 s
//! each: 30 s, more than SP-MPC's slowest episode needed. Giving it all of
//! 70 × 8 s = 560 s would make its episodes twenty times longer than the
//! switching methods ever use, and HER learns worse with long episodes,
//! not better.
//!
//! # Training
//!
//! An **epoch** is [`DdpgConfig::cycles_per_epoch`] cycles; a cycle runs
//! [`DdpgConfig::rollouts_per_cycle`] exploratory episodes in parallel on
//! [`DdpgConfig::rollout_threads`] threads (the paper trained its
//! baseline distributed, on 12 processes), stores them whole in the HER
//! buffer, then makes [`DdpgConfig::updates_per_cycle`] minibatch updates
//! of the critic (mean squared TD error) and the actor (`−Q(s, π(s))` plus
//! an L2 penalty on its actions), and soft-updates the target networks.
//! Two of TD3's changes to the critic (Fujimoto et al. 2018) can be
//! switched on: twin critics whose smaller target value is the target
//! ([`DdpgConfig::twin_critics`]) and noise on the target action
//! ([`DdpgConfig::target_noise`]).
//! After each epoch a greedy test on fresh starts measures success. Every
//! episode's randomness comes from a seed drawn, in order, from the
//! trainer's RNG before the episodes run, so a run is the same for a seed
//! whatever the number of threads.
//!
//! The **stopping rule** is the DQN's ([`crate::learn::Targets`]) with the
//! greedy test in place of the ε-greedy training success (DDPG-HER's
//! exploration is far noisier): once a test has reached
//! `targets.train_success`, a 30-episode held-out screen and a
//! 120-episode evaluation follow each epoch, and training stops when the
//! evaluation reaches `targets.stop_success` and a 120-episode
//! confirmation on other starts reaches it too (0.9 on the screen, 0.95
//! on the other two by default, [`DdpgTrainer::default_targets`]: the
//! actor that first passes the same 120 starts is in part chosen by its
//! luck on them). Before the trigger, a screen runs
//! every [`DdpgConfig::screen_every`] epochs. A run stopped by its cap
//! compares its [`FINALISTS`] best held-out actors on fresh starts and
//! keeps the best of them ([`DdpgTrainer::choose_among_finalists`]).
//!
//! **Checkpoints** ([`DdpgTrainer::save_checkpoint`],
//! [`DdpgTrainer::resume`]) hold the whole state, the HER buffer included,
//! so a resumed run ends as an uninterrupted one would; `switchpush train
//! --method ddpg-her` writes one every [`CHECKPOINT_EVERY`] epochs and at
//! the end. A train task through the service keeps none (its buffer, up to
//! 50 MB, is too large to upload every few epochs): a task whose worker
//! dies starts again from its seed, and `switchpush repro` resumes at
//! whole runs.
//!
//! **Not kept from baselines**: its running mean/std normaliser of
//! observations (the observation is scaled by fixed, documented scales
//! instead: deterministic and the same in training and in a model file).

mod checkpoint;
mod config;
pub mod env;
mod her;
mod metrics;
mod model;
mod parallel;
mod select;
mod train;

pub use checkpoint::{DDPG_CHECKPOINT_FORMAT, DDPG_CHECKPOINT_VERSION};
pub use config::{DdpgConfig, NoiseKind, TARGET_NOISE_CLIP};
pub use her::{Batch, HerBuffer, HerEpisode};
pub use metrics::{ChosenActor, DdpgEpochMetrics, DdpgMetrics, DdpgProgress};
pub use model::{ActorMeta, DDPG_MODEL_FORMAT, DDPG_MODEL_VERSION, DdpgModelFile, DdpgPolicy, OBSERVATION};
pub use parallel::parallel_map;
pub use select::FINALISTS;
pub use train::DdpgTrainer;

use super::{EvalRecord, LearnError, LoopPlan};
use crate::executor::{Episode, Executor};
use crate::geometry::Pose;
use crate::sim::Simulator;
use nalgebra::Point2;

/// Epochs between the checkpoints `switchpush train --method ddpg-her`
/// writes: each holds the HER buffer (about 50 MB when full), so writing
/// one per epoch (about a second of training) would cost more than it
/// saves.
pub const CHECKPOINT_EVERY: usize = 25;

/// One simulated episode of a policy from `start` (simulator seed
/// `seed`: its noise, its randomised friction, its first push point).
pub fn simulate_episode(
    exec: &Executor,
    policy: &DdpgPolicy,
    start: Pose,
    goal: Pose,
    seed: u64,
    record: bool,
) -> Result<Episode, LearnError> {
    let mut sim = Simulator::new(exec.object(), exec.config().sim, seed).map_err(|e| LearnError::Exec(e.into()))?;
    sim.reset(start, Point2::new(1e3, 1e3))
        .map_err(|e| LearnError::Exec(e.into()))?;
    let mut actor = policy.clone();
    let (e, _) = env::run_episode(
        exec,
        policy.config(),
        &mut actor,
        sim,
        goal,
        env::start_point(exec, seed),
        record,
    )?;
    Ok(e)
}

/// A finished DDPG-HER run.
#[derive(Debug, Clone, PartialEq)]
pub struct DdpgOutcome {
    pub final_eval: Option<EvalRecord>,
    pub model: DdpgModelFile,
    pub targets_met: bool,
    /// How it ended, in words: the targets met at an epoch, or the cap
    /// reached, and which epoch's actor the model is.
    pub outcome: String,
}

/// Trains to `plan` (a fixed epoch count, or to the targets within the
/// cap), calling `on_epoch` after every epoch; then the final evaluation
/// and the model file. `Ok(None)`: cancelled (the trainer's cancel flag).
pub fn train_ddpg<E: From<LearnError>>(
    trainer: &mut DdpgTrainer,
    plan: &LoopPlan,
    on_epoch: &mut dyn FnMut(&DdpgTrainer, &DdpgEpochMetrics) -> Result<(), E>,
) -> Result<Option<DdpgOutcome>, E> {
    let fixed = plan.epochs.is_some();
    let cap = plan
        .epochs
        .unwrap_or_else(|| plan.max_epochs.unwrap_or(trainer.targets().max_epochs));
    while trainer.epoch() < cap && (fixed || !trainer.targets_met()) {
        let m = match trainer.train_epoch(!fixed) {
            Err(LearnError::Cancelled) => return Ok(None),
            m => m?,
        };
        on_epoch(trainer, &m)?;
    }
    if !fixed {
        match trainer.choose_among_finalists(trainer.targets().eval_episodes) {
            Err(LearnError::Cancelled) => return Ok(None),
            r => r?,
        }
    }
    let final_eval = if plan.eval_episodes > 0 {
        match trainer.final_evaluation(plan.eval_episodes, plan.eval_seed) {
            Err(LearnError::Cancelled) => return Ok(None),
            e => Some(e?),
        }
    } else {
        None
    };
    let targets_met = !fixed && trainer.targets_met();
    let kept = trainer.kept_epoch();
    let outcome = if fixed {
        format!("trained the {cap} epochs asked for")
    } else if let Some(epoch) = trainer.progress().targets_met_epoch {
        format!("met the targets at epoch {epoch}")
    } else {
        let best = match (trainer.progress().chosen, trainer.progress().best_success) {
            (Some(c), _) => format!(
                "; the model is the actor of epoch {kept}, the best of the {} best-screened actors on {} fresh starts \
                 ({:.3}; its screen {:.3})",
                c.finalists, c.episodes, c.success, c.screen
            ),
            (None, Some(s)) => format!("; the model is the actor of epoch {kept}, the best on a held-out evaluation ({s:.3})"),
            (None, None) => "; no held-out evaluation ran (the greedy test never reached the trigger), so the model is the last actor"
                .to_string(),
        };
        format!(
            "stopped at the cap of {cap} epochs without meeting the targets (held-out success {} < {}){best}",
            trainer
                .progress()
                .last_eval
                .or(trainer.progress().last_screen)
                .map_or("not measured".to_string(), |e| format!("{:.3}", e.success_rate)),
            trainer.targets().stop_success
        )
    };
    Ok(Some(DdpgOutcome {
        final_eval,
        model: trainer.model_file(final_eval),
        targets_met,
        outcome,
    }))
}

/// `eval::evaluate` for a DDPG-HER policy: the same starts and simulator
/// seeds for the same `config`, the episodes run on `threads` threads (the
/// results do not depend on how many).
pub fn evaluate(
    exec: &Executor,
    policy: &DdpgPolicy,
    config: &crate::eval::EvalConfig,
    threads: usize,
) -> Result<(crate::eval::EvalSummary, Vec<crate::eval::EvalEpisode>), LearnError> {
    let starts = crate::eval::starts(exec, config)?;
    let done = parallel_map(&starts, threads, |&(start, seed)| {
        simulate_episode(exec, policy, start, config.goal, seed, false)
    });
    let mut out = Vec::with_capacity(starts.len());
    for (r, &(start, seed)) in done.into_iter().zip(&starts) {
        out.push(crate::eval::EvalEpisode::of(start, seed, &r?));
    }
    Ok((crate::eval::summarise(&out), out))
}
