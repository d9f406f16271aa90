//! The DQN trainer: epochs of ε-greedy episodes in the executor, replay,
//! Double-DQN targets, Huber loss, burn's optimizer. Its checkpoints are
//! in `checkpoint.rs`, what it records in `metrics.rs` and `held_out.rs`.

use super::held_out::held_out_checks;
use super::model::{ModelFile, QPolicy};
use super::net::{Mlp, QNet, argmax, masked_argmax, to_vec};
use super::replay::{self, ReplayBuffer, Transition};
use super::reward::{self, StepOutcome};
use super::{
    EpochMetrics, EvalRecord, LearnError, OptimConfig, OptimizerKind, PolicyEval, Progress, TrainConfig,
    TrainingMetrics, bad, state_features,
};
use crate::eval::{self, EvalConfig};
use crate::executor::{EpisodeEnd, ExecConfig, Executor};
use crate::geometry::Pose;
use crate::object::Object;
use burn::nn::loss::{HuberLoss, HuberLossConfig, Reduction};
use burn::optim::decay::WeightDecayConfig;
use burn::optim::momentum::MomentumConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, SgdConfig};
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Double-DQN (or DQN) targets for a batch: `y_i = r_i` for terminal
/// transitions, else `r_i + γ Q_target(s′_i, a*_i)` with `a*_i = argmax_c
/// Q_online(s′_i, c)` (`double_q`) or `argmax_c Q_target(s′_i, c)`, the
/// argmax over the points feasible in s′ (`next_masks`, bit c; the policy
/// can choose no other there). A next state with no feasible point ends
/// the episode (aborted), so it does not bootstrap either.
/// `next_online`, `next_target`: row-major `[batch][actions]`.
#[allow(clippy::too_many_arguments)]
pub fn q_targets(
    rewards: &[f32],
    terminal: &[bool],
    next_masks: &[u64],
    next_online: &[f32],
    next_target: &[f32],
    actions: usize,
    gamma: f32,
    double_q: bool,
) -> Vec<f32> {
    rewards
        .iter()
        .enumerate()
        .map(|(i, &r)| {
            if terminal.get(i).copied().unwrap_or(true) || actions == 0 {
                return r;
            }
            let row = |v: &[f32]| -> Vec<f32> { v.get(i * actions..(i + 1) * actions).unwrap_or(&[]).to_vec() };
            let t = row(next_target);
            let bits = next_masks.get(i).copied().unwrap_or(replay::ALL_FEASIBLE);
            let mask: Vec<bool> = (0..t.len()).map(|c| c < 64 && bits >> c & 1 == 1).collect();
            let a = if double_q {
                masked_argmax(&row(next_online), &mask)
            } else {
                masked_argmax(&t, &mask)
            };
            match a {
                Some(a) => r + gamma * t.get(a).copied().unwrap_or(0.0),
                None => r,
            }
        })
        .collect()
}

pub(super) fn make_optimizer(o: &OptimConfig) -> ModuleOptimizer {
    let wd = (o.weight_decay > 0.0).then(|| WeightDecayConfig::new(o.weight_decay as f32));
    match o.kind {
        OptimizerKind::Sgd => SgdConfig::new()
            .with_momentum((o.momentum > 0.0).then(|| {
                MomentumConfig::new()
                    .with_momentum(o.momentum)
                    .with_dampening(o.dampening)
                    .with_nesterov(false)
            }))
            .with_weight_decay(wd)
            .init(),
        OptimizerKind::Adam => AdamConfig::new()
            .with_beta_1(o.adam_beta1 as f32)
            .with_beta_2(o.adam_beta2 as f32)
            .with_epsilon(o.adam_epsilon as f32)
            .with_weight_decay(wd)
            .init(),
    }
}

/// Trains a Q-network for one object and executor configuration.
pub struct Trainer {
    pub(super) exec: Executor,
    pub(super) config: TrainConfig,
    pub(super) seed: u64,
    scale: [f64; 3],
    device: Device,
    /// Always `Some` between calls (taken while the optimizer steps).
    pub(super) online: Option<QNet>,
    pub(super) optim: ModuleOptimizer,
    huber: HuberLoss,
    /// The online weights for acting, refreshed lazily after updates.
    pub(super) acting: Mlp,
    pub(super) acting_fresh: bool,
    pub(super) target: Mlp,
    pub(super) replay: ReplayBuffer,
    pub(super) rng: ChaCha8Rng,
    pub(super) epoch: usize,
    pub(super) updates: u64,
    pub(super) env_steps: u64,
    pub(super) episodes: u64,
    pub(super) metrics: Vec<EpochMetrics>,
    pub(super) progress: Progress,
    /// The weights of `progress.best_epoch`.
    pub(super) best: Option<Mlp>,
    /// Raised from elsewhere (a worker's cancel) to stop at the next
    /// episode of any phase: training, the held-out checks, the final
    /// evaluation.
    cancel: Option<Arc<AtomicBool>>,
}

impl Trainer {
    /// A fresh run: weights initialised from `seed`.
    pub fn new(object: Object, exec: ExecConfig, config: TrainConfig, seed: u64) -> Result<Trainer, LearnError> {
        config.validate()?;
        let actions = object.push_points().len();
        if actions == 0 {
            return Err(bad("object.push_points", "the object has no push points"));
        }
        let exec = Executor::new(object, exec)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut sizes = vec![3];
        sizes.extend(&config.net.hidden);
        sizes.push(actions);
        let net = Mlp::init(&sizes, &mut rng);
        let device = Device::flex().autodiff();
        let online = net.to_burn(&device);
        let scale = Self::scale_for(&exec, &config);
        Ok(Trainer {
            optim: make_optimizer(&config.optimizer),
            huber: HuberLossConfig::new(config.huber_delta as f32).init(),
            replay: ReplayBuffer::new(config.replay_capacity),
            exec,
            config,
            seed,
            scale,
            device,
            online: Some(online),
            acting: net.clone(),
            acting_fresh: true,
            target: net,
            rng,
            epoch: 0,
            updates: 0,
            env_steps: 0,
            episodes: 0,
            metrics: Vec::new(),
            progress: Progress::default(),
            best: None,
            cancel: None,
        })
    }

    fn scale_for(exec: &Executor, config: &TrainConfig) -> [f64; 3] {
        config.state_scale.unwrap_or_else(|| {
            let ws = exec.config().sim.workspace;
            [
                ((ws.max[0] - ws.min[0]) / 2.0).max(1e-3),
                ((ws.max[1] - ws.min[1]) / 2.0).max(1e-3),
                std::f64::consts::PI,
            ]
        })
    }

    pub fn executor(&self) -> &Executor {
        &self.exec
    }

    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Completed epochs.
    pub fn epoch(&self) -> usize {
        self.epoch
    }

    pub fn metrics(&self) -> &[EpochMetrics] {
        &self.metrics
    }

    pub fn progress(&self) -> &Progress {
        &self.progress
    }

    pub fn updates(&self) -> u64 {
        self.updates
    }

    pub fn replay(&self) -> &ReplayBuffer {
        &self.replay
    }

    /// The input scale (Δx, Δy, Δθ divisors).
    pub fn state_scale(&self) -> [f64; 3] {
        self.scale
    }

    fn goal(&self) -> Pose {
        Pose::new(self.config.goal[0], self.config.goal[1], self.config.goal[2])
    }

    pub(super) fn online(&self) -> &QNet {
        self.online
            .as_ref()
            .expect("the online network is present between calls")
    }

    /// The online network's weights.
    pub fn online_weights(&self) -> Result<Mlp, LearnError> {
        Mlp::from_burn(self.online())
    }

    /// The target network's weights.
    pub fn target_weights(&self) -> &Mlp {
        &self.target
    }

    /// The greedy policy of the current online network.
    pub fn policy(&self) -> Result<QPolicy, LearnError> {
        let ids = self.exec.object().push_points().iter().map(|p| p.id).collect();
        Ok(QPolicy::from_parts(self.online_weights()?, ids, self.scale))
    }

    /// The current online network's Q-values for a batch of network inputs,
    /// through burn (for checks against [`Mlp::forward`]).
    pub fn burn_q_values(&self, inputs: &[[f32; 3]]) -> Result<Vec<Vec<f32>>, LearnError> {
        let n = inputs.len();
        if n == 0 {
            return Ok(Vec::new());
        }
        let flat: Vec<f32> = inputs.iter().flatten().copied().collect();
        let x = Tensor::<2>::from_data(TensorData::new(flat, [n, 3]), &self.device);
        let out = to_vec(self.online().forward(x).detach().into_data())?;
        let a = out.len() / n;
        Ok(out.chunks(a.max(1)).map(|c| c.to_vec()).collect())
    }

    fn refresh_acting(&mut self) -> Result<(), LearnError> {
        if !self.acting_fresh {
            self.acting = Mlp::from_burn(self.online())?;
            self.acting_fresh = true;
        }
        Ok(())
    }

    /// Stops every phase at its next episode with [`LearnError::Cancelled`]
    /// once `flag` is raised.
    pub fn set_cancel(&mut self, flag: Arc<AtomicBool>) {
        self.cancel = Some(flag);
    }

    fn check_cancel(&self) -> Result<(), LearnError> {
        match &self.cancel {
            Some(f) if f.load(Ordering::SeqCst) => Err(LearnError::Cancelled),
            _ => Ok(()),
        }
    }

    /// A random start pose (`eval::draw_start`: reachable, on the table)
    /// and simulator seed from the trainer's RNG.
    fn draw_start(&mut self) -> Result<(Pose, u64), LearnError> {
        let pose = eval::draw_start(&self.exec, self.config.start_margin, &mut self.rng)?;
        Ok((pose, self.rng.random::<u64>()))
    }

    /// One gradient update on a sampled batch; returns the loss.
    fn update(&mut self) -> Result<f32, LearnError> {
        let b = self.config.batch_size;
        let n = self.exec.object().push_points().len();
        let idx = self.replay.sample(b, &mut self.rng);
        let batch: Vec<Transition> = idx.iter().filter_map(|&i| self.replay.get(i).copied()).collect();
        if batch.len() != b {
            return Err(LearnError::Network("sampled an empty replay buffer".into()));
        }
        let mut xs = Vec::with_capacity(2 * b * 3);
        xs.extend(batch.iter().flat_map(|t| t.state));
        xs.extend(batch.iter().flat_map(|t| t.next));
        let input = Tensor::<2>::from_data(TensorData::new(xs, [2 * b, 3]), &self.device);
        let net = self.online.take().expect("online network present");
        let out = net.forward(input);
        let q = out.clone().slice([0..b, 0..n]);
        let next_online = match to_vec(out.slice([b..2 * b, 0..n]).detach().into_data()) {
            Ok(v) => v,
            Err(e) => {
                self.online = Some(net);
                return Err(e);
            }
        };
        let next_target: Vec<f32> = batch.iter().flat_map(|t| self.target.forward(&t.next)).collect();
        let rewards: Vec<f32> = batch.iter().map(|t| t.reward).collect();
        let terminal: Vec<bool> = batch.iter().map(|t| t.terminal).collect();
        let masks: Vec<u64> = batch.iter().map(|t| t.next_mask).collect();
        let y = q_targets(
            &rewards,
            &terminal,
            &masks,
            &next_online,
            &next_target,
            n,
            self.config.gamma as f32,
            self.config.double_q,
        );
        let actions: Vec<i64> = batch.iter().map(|t| t.action as i64).collect();
        let a = Tensor::<2, Int>::from_data(TensorData::new(actions, [b, 1]), &self.device);
        let y = Tensor::<2>::from_data(TensorData::new(y, [b, 1]), &self.device);
        let q_sa = q.gather(1, a);
        let loss = self.huber.forward(q_sa, y, Reduction::Mean);
        let loss_value = loss.clone().detach().into_scalar::<f32>();
        let grads = loss.backward();
        let grads = GradientsParams::from_grads(grads, &net);
        let net = self.optim.step(self.config.optimizer.learning_rate, net, grads);
        self.online = Some(net);
        self.updates += 1;
        self.acting_fresh = false;
        if self.updates.is_multiple_of(self.config.target_update as u64) {
            self.target = Mlp::from_burn(self.online())?;
        }
        Ok(loss_value)
    }

    /// Runs one epoch (see the module docs); with `check_targets`, also the
    /// held-out evaluations of the stopping rule once training success has
    /// reached its target.
    pub fn train_epoch(&mut self, check_targets: bool) -> Result<EpochMetrics, LearnError> {
        let wall = Instant::now();
        let (mut env_s, mut net_s) = (0.0, 0.0);
        let eps = self.config.epsilon(self.epoch);
        let goal = self.goal();
        let n = self.exec.object().push_points().len();
        let ids: Vec<u32> = self.exec.object().push_points().iter().map(|p| p.id).collect();
        let length = self.exec.length();
        let (mut successes, mut oow, mut decisions, mut ret) = (0usize, 0usize, 0usize, 0.0f64);
        let (mut loss_sum, mut loss_n) = (0.0f64, 0usize);
        let (mut q_sum, mut q_n) = (0.0f64, 0usize);
        let episodes = self.config.episodes_per_epoch;
        for _ in 0..episodes {
            self.check_cancel()?;
            let (start, sim_seed) = self.draw_start()?;
            let t0 = Instant::now();
            let mut run = self.exec.start(start, goal, sim_seed, false)?;
            env_s += t0.elapsed().as_secs_f64();
            let norm = reward::weighted_error(&run.measured(), &goal, length).max(reward::MIN_NORM);
            while run.end().is_none() {
                let pose = run.measured();
                let s = state_features(&pose, &goal, &self.scale);
                let t1 = Instant::now();
                self.refresh_acting()?;
                let q = self.acting.forward(&s);
                net_s += t1.elapsed().as_secs_f64();
                q_sum += q.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
                q_n += 1;
                // Exploration and the greedy choice both see the executor's
                // feasibility mask, as the policy does when it is used.
                let mask = run.feasibility().mask();
                let feasible: Vec<usize> = (0..n).filter(|&i| mask.get(i).copied().unwrap_or(false)).collect();
                let explore = self.rng.random::<f64>() < eps;
                let a = if feasible.is_empty() {
                    argmax(&q)
                } else if explore {
                    feasible[self.rng.random_range(0..feasible.len())]
                } else {
                    masked_argmax(&q, &mask).unwrap_or(feasible[0])
                };
                let t2 = Instant::now();
                self.exec.step(&mut run, ids[a])?;
                env_s += t2.elapsed().as_secs_f64();
                let next = run.measured();
                let r = reward::reward(
                    &StepOutcome {
                        error_before: reward::weighted_error(&pose, &goal, length),
                        error_after: reward::weighted_error(&next, &goal, length),
                        norm,
                        out_of_workspace: run.sim().out_of_workspace(),
                        at_goal: self.exec.at_goal(&next, &goal),
                    },
                    self.config.alpha,
                );
                ret += r.total;
                self.replay.push(Transition {
                    state: s,
                    action: a as u32,
                    reward: r.total as f32,
                    next: state_features(&next, &goal, &self.scale),
                    terminal: r.terminal,
                    next_mask: replay::mask_bits(&run.feasibility().mask()),
                });
                self.env_steps += 1;
                if self.replay.len() >= self.config.warmup.max(1) {
                    let t3 = Instant::now();
                    for _ in 0..self.config.updates_per_step {
                        loss_sum += self.update()? as f64;
                        loss_n += 1;
                    }
                    net_s += t3.elapsed().as_secs_f64();
                }
            }
            decisions += run.rounds().len();
            match run.end() {
                Some(EpisodeEnd::Success) => successes += 1,
                Some(EpisodeEnd::OutOfWorkspace) => oow += 1,
                _ => {}
            }
            self.episodes += 1;
        }
        self.epoch += 1;
        let train_success = successes as f64 / episodes as f64;
        let before_eval = wall.elapsed().as_secs_f64();
        let total_before = self.metrics.last().map_or(0.0, |m| m.total_wall_s);
        if self.progress.train_target_epoch.is_none() && train_success >= self.config.targets.train_success {
            self.progress.train_target_epoch = Some(self.epoch);
            self.progress.train_target_wall_s = Some(total_before + before_eval);
        }
        let (mut screen, mut full, mut confirm) = (None, None, None);
        let t4 = Instant::now();
        if check_targets && self.progress.train_target_epoch.is_some() && self.progress.targets_met_epoch.is_none() {
            let t = self.config.targets;
            let c = held_out_checks(&t, self.seed, |n, seed, max| self.evaluate_policy(n, seed, max))?;
            let (s, f, met) = (c.screen, c.full, c.met);
            (screen, full, confirm) = (s, f, c.confirm);
            for (e, is_full) in [(s, false), (f, true)] {
                if let Some(e) = e {
                    if is_full {
                        self.progress.last_eval = Some(e);
                    } else {
                        self.progress.last_screen = Some(e);
                    }
                    self.note_best(&e, is_full)?;
                }
            }
            if met {
                self.progress.targets_met_epoch = Some(self.epoch);
            }
        }
        let eval_s = t4.elapsed().as_secs_f64();
        let wall_s = wall.elapsed().as_secs_f64();
        let m = EpochMetrics {
            epoch: self.epoch,
            epsilon: eps,
            episodes,
            successes,
            train_success,
            out_of_workspace: oow,
            mean_decisions: decisions as f64 / episodes as f64,
            mean_return: ret / episodes as f64,
            mean_loss: (loss_n > 0).then(|| loss_sum / loss_n as f64),
            mean_max_q: if q_n > 0 { q_sum / q_n as f64 } else { 0.0 },
            env_steps: self.env_steps,
            updates: self.updates,
            replay: self.replay.len(),
            screen,
            eval: full,
            confirm,
            wall_s,
            env_s,
            net_s,
            eval_s,
            total_wall_s: total_before + wall_s,
        };
        self.metrics.push(m.clone());
        Ok(m)
    }

    /// Whether the stopping rule's targets have been met.
    pub fn targets_met(&self) -> bool {
        self.progress.targets_met_epoch.is_some()
    }

    /// Keeps the current network as the best when a held-out evaluation
    /// beats the best so far (a full evaluation ties a screen of the same
    /// rate: it saw more starts).
    fn note_best(&mut self, e: &PolicyEval, full: bool) -> Result<(), LearnError> {
        let better = match self.progress.best_success {
            None => true,
            Some(b) => e.success_rate > b || (full && e.success_rate >= b),
        };
        if better {
            self.progress.best_success = Some(e.success_rate);
            self.progress.best_epoch = Some(self.epoch);
            self.best = Some(self.online_weights()?);
        }
        Ok(())
    }

    /// At the end of a run that did not meet its targets: makes the network
    /// of the best held-out evaluation (if any, and if it is not the
    /// current one) the one evaluated and written, and returns its epoch.
    /// Nothing trains after this; a checkpoint written before it resumes
    /// the run as it was.
    pub fn keep_best(&mut self) -> Option<usize> {
        let (Some(best), Some(epoch)) = (&self.best, self.progress.best_epoch) else {
            return None;
        };
        if epoch == self.epoch {
            return None;
        }
        self.online = Some(best.to_burn(&self.device));
        self.acting = best.clone();
        self.acting_fresh = true;
        Some(epoch)
    }

    /// Greedy evaluation of the current policy over `episodes` starts of
    /// `eval::starts` with `seed`, stopping once failures exceed
    /// `max_failures`.
    pub fn evaluate_policy(
        &self,
        episodes: usize,
        seed: u64,
        max_failures: Option<usize>,
    ) -> Result<PolicyEval, LearnError> {
        let mut policy = self.policy()?;
        let config = EvalConfig {
            episodes,
            seed,
            goal: self.goal(),
            start_margin: self.config.start_margin,
        };
        let (mut run_n, mut ok, mut failures, mut decisions, mut aborted) = (0, 0, 0, 0, false);
        for (start, s) in eval::starts(&self.exec, &config)? {
            self.check_cancel()?;
            let run = self.exec.start(start, config.goal, s, false)?;
            let e = self.exec.run_to_end(run, &mut policy)?;
            run_n += 1;
            decisions += e.decisions;
            if e.success {
                ok += 1;
            } else {
                failures += 1;
                if max_failures.is_some_and(|m| failures > m) {
                    aborted = true;
                    break;
                }
            }
        }
        Ok(PolicyEval {
            seed,
            planned: episodes,
            episodes: run_n,
            successes: ok,
            success_rate: ok as f64 / episodes.max(1) as f64,
            aborted,
            mean_decisions: decisions as f64 / run_n.max(1) as f64,
        })
    }

    /// The full evaluation of the current greedy policy (`eval::evaluate`).
    pub fn final_evaluation(&self, episodes: usize, seed: u64) -> Result<EvalRecord, LearnError> {
        let policy = self.policy()?;
        let config = EvalConfig {
            episodes,
            seed,
            goal: self.goal(),
            start_margin: self.config.start_margin,
        };
        // `eval::evaluate`, one episode at a time so a cancel reaches it.
        let mut episodes = Vec::with_capacity(config.episodes);
        for (start, seed) in eval::starts(&self.exec, &config)? {
            self.check_cancel()?;
            let mut selector = policy.clone();
            let run = self.exec.start(start, config.goal, seed, false)?;
            let e = self.exec.run_to_end(run, &mut selector)?;
            episodes.push(eval::EvalEpisode::of(start, seed, &e));
        }
        Ok(EvalRecord::of(seed, &eval::summarise(&episodes)))
    }

    /// The training metrics so far.
    pub fn training_metrics(&self, final_eval: Option<EvalRecord>) -> TrainingMetrics {
        TrainingMetrics {
            epochs: self.epoch,
            episodes: self.episodes,
            env_steps: self.env_steps,
            updates: self.updates,
            progress: self.progress,
            wall_s: self.metrics.last().map_or(0.0, |m| m.total_wall_s),
            final_eval,
            per_epoch: self.metrics.clone(),
        }
    }

    /// The model file of the current online network.
    pub fn model_file(&self, final_eval: Option<EvalRecord>) -> Result<ModelFile, LearnError> {
        Ok(ModelFile::new(
            self.exec.object(),
            self.exec.config(),
            &self.config,
            self.seed,
            self.training_metrics(final_eval),
            &self.online_weights()?,
            self.scale,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epsilon_schedule() {
        let c = TrainConfig::default();
        assert_eq!(c.epsilon(0), 0.5);
        assert!((c.epsilon(15) - 0.3).abs() < 1e-12);
        assert_eq!(c.epsilon(30), 0.1);
        assert_eq!(c.epsilon(1000), 0.1);
    }
}
