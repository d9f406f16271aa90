//! The DDPG-HER trainer: cycles of parallel exploratory rollouts, HER
//! minibatch updates of the critic and the actor (burn, Flex CPU backend
//! with autodiff), soft target updates, a greedy test after every epoch,
//! and the same stopping rule and final evaluation as the DQN's. Which
//! actor it keeps is `select.rs`'s, what it records `metrics.rs`'.

use super::super::held_out::held_out_checks;
use super::super::model::ObjectMeta;
use super::super::net::{Mlp, QNet, to_vec};
use super::super::{EvalRecord, LearnError, Targets, bad};
use super::env::{self, ACTIONS, Actor, HerStep, OBS};
use super::her::{HerBuffer, HerEpisode};
use super::model::{DdpgModelFile, DdpgPolicy};
use super::select::Finalist;
use super::{DdpgConfig, DdpgEpochMetrics, DdpgMetrics, DdpgProgress, NoiseKind, TARGET_NOISE_CLIP, parallel_map};
use crate::eval;
use crate::executor::{Episode, ExecConfig, Executor};
use crate::geometry::Pose;
use crate::object::Object;
use crate::sim::Simulator;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use nalgebra::Point2;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

pub(super) fn adam() -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(1e-8).init()
}

/// The actor as a policy: `tanh(actor(obs))`, plus exploration when
/// training (Gaussian or OU noise, clipped, and uniformly random actions
/// with probability `random_eps`), from the episode's own RNG.
struct Explorer<'a> {
    actor: &'a Mlp,
    config: &'a DdpgConfig,
    rng: ChaCha8Rng,
    ou: [f64; ACTIONS],
    explore: bool,
}

impl Actor for Explorer<'_> {
    fn act(&mut self, obs: &[f32; OBS]) -> [f32; ACTIONS] {
        let mut a = act(self.actor, obs);
        if !self.explore {
            return a;
        }
        if self.rng.random::<f64>() < self.config.random_eps {
            return [0; ACTIONS].map(|_| self.rng.random_range(-1.0f32..=1.0));
        }
        for (i, v) in a.iter_mut().enumerate() {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            let n = match self.config.noise {
                NoiseKind::Gaussian { sigma } => sigma * z,
                NoiseKind::OrnsteinUhlenbeck { theta, sigma } => {
                    self.ou[i] += -theta * self.ou[i] + sigma * z;
                    self.ou[i]
                }
            };
            *v = (*v + n as f32).clamp(-1.0, 1.0);
        }
        a
    }
}

/// The deterministic action: `tanh` of the actor's output.
pub(crate) fn act(actor: &Mlp, obs: &[f32; OBS]) -> [f32; ACTIONS] {
    let out = actor.forward(obs);
    [0, 1].map(|i| out.get(i).copied().unwrap_or(0.0).tanh())
}

/// One simulated episode from `start` (simulator seed `seed`), as
/// [`env::run_episode`] runs it, with the steps HER stores.
pub(crate) fn simulate(
    exec: &Executor,
    config: &DdpgConfig,
    actor: &Mlp,
    start: Pose,
    goal: Pose,
    seed: u64,
    explore: bool,
) -> Result<(Episode, HerEpisode), LearnError> {
    let mut sim = Simulator::new(exec.object(), exec.config().sim, seed).map_err(|e| LearnError::Exec(e.into()))?;
    sim.reset(start, Point2::new(1e3, 1e3))
        .map_err(|e| LearnError::Exec(e.into()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(22);
    let mut explorer = Explorer {
        actor,
        config,
        rng,
        ou: [0.0; ACTIONS],
        explore,
    };
    let mut her = HerEpisode {
        goal,
        poses: Vec::new(),
        pushers: Vec::new(),
        actions: Vec::new(),
        out_of_workspace: false,
    };
    let mut steps: Vec<HerStep> = Vec::new();
    let (episode, _) = env::run_episode_observed(
        exec,
        config,
        &mut explorer,
        sim,
        goal,
        env::start_point(exec, seed),
        false,
        &mut |s| steps.push(s),
    )?;
    for s in &steps {
        her.poses.push(s.pose);
        her.pushers.push(s.pusher);
        if let Some(a) = s.action {
            her.actions.push(a);
        }
    }
    // One state per action and the final one (`run_episode_observed`).
    her.out_of_workspace = episode.end == crate::executor::EpisodeEnd::OutOfWorkspace;
    Ok((episode, her))
}

/// TD3's second critic ([`DdpgConfig::twin_critics`]): its online
/// network, its Adam state and its target network.
pub(super) struct Twin {
    pub(super) net: Option<QNet>,
    pub(super) opt: ModuleOptimizer,
    pub(super) target: Mlp,
    pub(super) target_net: QNet,
}

/// The critic's regression target of one sampled transition: its
/// discounted return `reward` plus `discount` times the target critics'
/// value of the bootstrap state (the smaller of the two with twin
/// critics), or of failing for ever (`floor` = `−1 / (1 − γ)`) when the
/// transition left the table; clipped to `[floor, 0]`, the values a
/// −1/0 reward can have.
pub(super) fn td_target(reward: f32, discount: f32, terminal: bool, q: f32, twin_q: Option<f32>, floor: f32) -> f32 {
    let after = if terminal {
        floor
    } else {
        twin_q.map_or(q, |q2| q.min(q2))
    };
    (reward + discount * after).clamp(floor, 0.0)
}

/// One Adam step of a critic towards the targets `y` (mean squared
/// error of its value of `sa`); the stepped critic and the loss.
fn regress(critic: QNet, opt: &mut ModuleOptimizer, lr: f64, sa: Tensor<2>, y: Tensor<2>) -> (QNet, f32) {
    let loss = (critic.forward(sa) - y).square().mean();
    let value = loss.clone().detach().into_scalar::<f32>();
    let grads = GradientsParams::from_grads(loss.backward(), &critic);
    (opt.step(lr, critic, grads), value)
}

/// Trains a DDPG-HER actor and critic for one object.
pub struct DdpgTrainer {
    pub(super) exec: Executor,
    pub(super) config: DdpgConfig,
    pub(super) targets: Targets,
    pub(super) seed: u64,
    pub(super) device: Device,
    pub(super) plain: Device,
    pub(super) actor: Option<QNet>,
    pub(super) critic: Option<QNet>,
    pub(super) actor_opt: ModuleOptimizer,
    pub(super) critic_opt: ModuleOptimizer,
    /// The online actor's weights for acting (refreshed after each cycle).
    pub(super) acting: Mlp,
    pub(super) actor_target: Mlp,
    pub(super) critic_target: Mlp,
    pub(super) actor_target_net: QNet,
    pub(super) critic_target_net: QNet,
    /// The second critic, with `twin_critics`.
    pub(super) twin: Option<Twin>,
    pub(super) best: Option<Mlp>,
    /// The [`FINALISTS`](super::FINALISTS) best held-out actors so far, best first (ties:
    /// the later epoch first).
    pub(super) finalists: Vec<Finalist>,
    pub(super) buffer: HerBuffer,
    pub(super) rng: ChaCha8Rng,
    pub(super) epoch: usize,
    pub(super) updates: u64,
    pub(super) env_steps: u64,
    pub(super) episodes: u64,
    pub(super) metrics: Vec<DdpgEpochMetrics>,
    pub(super) progress: DdpgProgress,
    pub(super) cancel: Option<Arc<AtomicBool>>,
}

impl DdpgTrainer {
    /// The default targets of DDPG-HER training: the 0.9 on the
    /// 30-start screen, then 0.95 on the 120-start evaluation and again
    /// on a 120-start confirmation on other starts, and a cap of 1 200
    /// epochs (the DQN's: 200). The margin and the confirmation because
    /// an actor is in part chosen by its luck on the starts that stop the
    /// run, and DDPG-HER's actors differ widely from one epoch to the
    /// next: with 0.9 and no confirmation, 3 × 256 stopped at epoch 471
    /// on T and on L and measured 0.865 and 0.898 on 480 fresh starts;
    /// with 0.925 twice, at epochs 535 (T) and 517 (L), 0.873 and 0.913;
    /// with these targets, at epochs 612 (T) and 620 (L), 0.925 and 0.927
    /// (BENCHMARKS.md, "DDPG-HER: the stopping rule"). An epoch takes
    /// about 3.5–5 s, so a train task with no epoch count ends within
    /// about 90 minutes, met or capped.
    pub fn default_targets() -> Targets {
        Targets {
            eval_success: 0.9,
            stop_success: 0.95,
            confirm_episodes: 120,
            max_epochs: 1200,
            ..Targets::default()
        }
    }

    /// A fresh run: weights from `seed`.
    pub fn new(
        object: Object,
        exec: ExecConfig,
        config: DdpgConfig,
        targets: Targets,
        seed: u64,
    ) -> Result<DdpgTrainer, LearnError> {
        config.validate()?;
        if object.push_points().is_empty() {
            return Err(bad("object.push_points", "the object has no push points"));
        }
        let exec = Executor::new(object, exec)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sizes = |inputs: usize, outputs: usize| {
            let mut s = vec![inputs];
            s.extend(&config.hidden);
            s.push(outputs);
            s
        };
        let actor = Mlp::init(&sizes(OBS, ACTIONS), &mut rng);
        let critic = Mlp::init(&sizes(OBS + ACTIONS, 1), &mut rng);
        let device = Device::flex().autodiff();
        let plain = Device::flex();
        // Drawn after the first two, so a run without it is unchanged.
        let twin = config.twin_critics.then(|| {
            let c = Mlp::init(&sizes(OBS + ACTIONS, 1), &mut rng);
            Twin {
                net: Some(c.to_burn(&device)),
                opt: adam(),
                target_net: c.to_burn(&plain),
                target: c,
            }
        });
        Ok(DdpgTrainer {
            actor: Some(actor.to_burn(&device)),
            critic: Some(critic.to_burn(&device)),
            actor_target_net: actor.to_burn(&plain),
            critic_target_net: critic.to_burn(&plain),
            actor_opt: adam(),
            critic_opt: adam(),
            acting: actor.clone(),
            actor_target: actor,
            critic_target: critic,
            twin,
            best: None,
            finalists: Vec::new(),
            buffer: HerBuffer::new(config.replay_capacity),
            exec,
            config,
            targets,
            seed,
            device,
            plain,
            rng,
            epoch: 0,
            updates: 0,
            env_steps: 0,
            episodes: 0,
            metrics: Vec::new(),
            progress: DdpgProgress::default(),
            cancel: None,
        })
    }

    pub fn executor(&self) -> &Executor {
        &self.exec
    }

    pub fn config(&self) -> &DdpgConfig {
        &self.config
    }

    pub fn targets(&self) -> &Targets {
        &self.targets
    }

    /// The run's seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    pub fn epoch(&self) -> usize {
        self.epoch
    }

    pub fn metrics(&self) -> &[DdpgEpochMetrics] {
        &self.metrics
    }

    pub fn progress(&self) -> &DdpgProgress {
        &self.progress
    }

    /// Whether the stopping rule's targets have been met.
    pub fn targets_met(&self) -> bool {
        self.progress.targets_met_epoch.is_some()
    }

    /// Stops the run at its next episode when the flag is raised.
    pub fn set_cancel(&mut self, flag: Arc<AtomicBool>) {
        self.cancel = Some(flag);
    }

    pub(super) fn check_cancel(&self) -> Result<(), LearnError> {
        match &self.cancel {
            Some(f) if f.load(Ordering::SeqCst) => Err(LearnError::Cancelled),
            _ => Ok(()),
        }
    }

    pub(super) fn goal(&self) -> Pose {
        Pose::default()
    }

    /// The current actor as a policy.
    pub fn policy(&self) -> DdpgPolicy {
        DdpgPolicy::from_parts(self.acting.clone(), self.config.clone())
    }

    /// One gradient update of the critic (both, with twin critics), then
    /// of the actor; returns the critic loss (the mean of the two), the
    /// actor loss and the mean Q(s, π(s)).
    fn update(&mut self) -> Result<(f32, f32, f32), LearnError> {
        let n = self.config.batch_size;
        let scene = env::Scene::simulated(&self.exec);
        let b = self.buffer.sample(
            n,
            self.config.her_k,
            self.config.n_step,
            self.config.gamma,
            &self.exec,
            &scene,
            &mut self.rng,
        );
        if b.rewards.len() != n {
            return Err(LearnError::Network("sampled an empty replay buffer".into()));
        }
        let gamma = self.config.gamma as f32;
        let floor = -1.0 / (1.0 - gamma);
        // y = r + γ Q⁻(s′, π⁻(s′)) (with n-step returns, the discounted
        // sum of the rewards and γ^m; `td_target`).
        let next = Tensor::<2>::from_data(TensorData::new(b.next_obs, [n, OBS]), &self.plain);
        let mut a_next = self.actor_target_net.forward(next.clone()).tanh();
        if self.config.target_noise > 0.0 {
            // TD3's smoothing: the target critics value a neighbourhood
            // of the target action, not a sharp peak of their own.
            let sigma = self.config.target_noise;
            let noisy: Vec<f32> = to_vec(a_next.into_data())?
                .into_iter()
                .map(|a| {
                    let z: f64 = StandardNormal.sample(&mut self.rng);
                    (a as f64 + (sigma * z).clamp(-TARGET_NOISE_CLIP, TARGET_NOISE_CLIP)).clamp(-1.0, 1.0) as f32
                })
                .collect();
            a_next = Tensor::<2>::from_data(TensorData::new(noisy, [n, ACTIONS]), &self.plain);
        }
        let next_sa = Tensor::cat(vec![next, a_next], 1);
        let q_next = to_vec(self.critic_target_net.forward(next_sa.clone()).into_data())?;
        let twin_next = match &self.twin {
            Some(t) => Some(to_vec(t.target_net.forward(next_sa).into_data())?),
            None => None,
        };
        let y: Vec<f32> = (0..n)
            .map(|i| {
                let twin_q = twin_next.as_ref().map(|q| q[i]);
                td_target(b.rewards[i], b.discounts[i], b.terminal[i], q_next[i], twin_q, floor)
            })
            .collect();
        let obs = Tensor::<2>::from_data(TensorData::new(b.obs, [n, OBS]), &self.device);
        let actions = Tensor::<2>::from_data(TensorData::new(b.actions, [n, ACTIONS]), &self.device);
        let y = Tensor::<2>::from_data(TensorData::new(y, [n, 1]), &self.device);
        let sa = Tensor::cat(vec![obs.clone(), actions], 1);
        let lr = self.config.critic_lr;
        let critic = self.critic.take().expect("critic present");
        let (critic, mut critic_value) = regress(critic, &mut self.critic_opt, lr, sa.clone(), y.clone());
        if let Some(t) = self.twin.as_mut() {
            let twin = t.net.take().expect("twin critic present");
            let (twin, loss) = regress(twin, &mut t.opt, lr, sa, y);
            t.net = Some(twin);
            critic_value = (critic_value + loss) / 2.0;
        }
        // The actor ascends Q(s, π(s)) with an L2 penalty on its actions;
        // only its own parameters step.
        let actor = self.actor.take().expect("actor present");
        let pi = actor.forward(obs.clone()).tanh();
        let q_pi = critic.forward(Tensor::cat(vec![obs, pi.clone()], 1)).mean();
        let mean_q = q_pi.clone().detach().into_scalar::<f32>();
        let actor_loss = q_pi.neg() + pi.square().mean().mul_scalar(self.config.action_l2);
        let actor_value = actor_loss.clone().detach().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(actor_loss.backward(), &actor);
        let actor = self.actor_opt.step(self.config.actor_lr, actor, grads);
        self.critic = Some(critic);
        self.actor = Some(actor);
        self.updates += 1;
        if !(critic_value.is_finite() && actor_value.is_finite()) {
            return Err(LearnError::Network(format!(
                "the losses diverged (critic {critic_value}, actor {actor_value}) at update {}: lower the learning rates",
                self.updates
            )));
        }
        Ok((critic_value, actor_value, mean_q))
    }

    /// The soft target update, and fresh acting weights.
    fn sync(&mut self) -> Result<(), LearnError> {
        let actor = Mlp::from_burn(self.actor.as_ref().expect("actor present"))?;
        let critic = Mlp::from_burn(self.critic.as_ref().expect("critic present"))?;
        let tau = self.config.tau as f32;
        self.actor_target.blend(&actor, tau)?;
        self.critic_target.blend(&critic, tau)?;
        self.actor_target_net = self.actor_target.to_burn(&self.plain);
        self.critic_target_net = self.critic_target.to_burn(&self.plain);
        if let Some(t) = self.twin.as_mut() {
            let twin = Mlp::from_burn(t.net.as_ref().expect("twin critic present"))?;
            t.target.blend(&twin, tau)?;
            t.target_net = t.target.to_burn(&self.plain);
        }
        self.acting = actor;
        Ok(())
    }

    /// `n` episodes of the current actor from fresh starts drawn from the
    /// trainer's RNG, in parallel.
    fn rollouts(&mut self, n: usize, explore: bool) -> Result<Vec<(Episode, HerEpisode)>, LearnError> {
        let goal = self.goal();
        let mut jobs = Vec::with_capacity(n);
        for _ in 0..n {
            let start = eval::draw_start(&self.exec, self.config.start_margin, &mut self.rng)?;
            jobs.push((start, self.rng.random::<u64>()));
        }
        let (exec, config, actor) = (&self.exec, &self.config, &self.acting);
        parallel_map(&jobs, self.config.rollout_threads, |&(start, seed)| {
            simulate(exec, config, actor, start, goal, seed, explore)
        })
        .into_iter()
        .collect()
    }

    /// Runs one epoch: `cycles_per_epoch` cycles of rollouts, updates and a
    /// soft target update; then the greedy test; then, once the test
    /// success has reached `targets.train_success` and `check_targets` is
    /// set, the held-out evaluations of the stopping rule.
    pub fn train_epoch(&mut self, check_targets: bool) -> Result<DdpgEpochMetrics, LearnError> {
        let wall = Instant::now();
        let (mut rollout_s, mut update_s) = (0.0, 0.0);
        let (mut episodes, mut successes, mut oow, mut steps) = (0usize, 0usize, 0usize, 0usize);
        let (mut closs, mut aloss, mut qsum, mut nloss) = (0.0f64, 0.0f64, 0.0f64, 0usize);
        for _ in 0..self.config.cycles_per_epoch {
            self.check_cancel()?;
            let t0 = Instant::now();
            for (e, her) in self.rollouts(self.config.rollouts_per_cycle, true)? {
                episodes += 1;
                successes += e.success as usize;
                oow += (e.end == crate::executor::EpisodeEnd::OutOfWorkspace) as usize;
                steps += her.len();
                self.env_steps += her.len() as u64;
                self.buffer.push(her);
            }
            self.episodes += self.config.rollouts_per_cycle as u64;
            rollout_s += t0.elapsed().as_secs_f64();
            let t1 = Instant::now();
            if self.buffer.len() >= self.config.batch_size.min(1000) {
                for _ in 0..self.config.updates_per_cycle {
                    // A cycle of many large updates is long: a cancel is
                    // seen between any two.
                    self.check_cancel()?;
                    let (c, a, q) = self.update()?;
                    closs += c as f64;
                    aloss += a as f64;
                    qsum += q as f64;
                    nloss += 1;
                }
            }
            self.sync()?;
            update_s += t1.elapsed().as_secs_f64();
        }
        self.epoch += 1;
        let t2 = Instant::now();
        let test_success = if self.config.test_episodes > 0 {
            let n = self.config.test_episodes;
            let ok = self.rollouts(n, false)?.iter().filter(|(e, _)| e.success).count();
            Some(ok as f64 / n as f64)
        } else {
            None
        };
        let test_s = t2.elapsed().as_secs_f64();
        if self.progress.test_target_epoch.is_none() && test_success.is_some_and(|s| s >= self.targets.train_success) {
            self.progress.test_target_epoch = Some(self.epoch);
        }
        let t3 = Instant::now();
        let (mut screen, mut full, mut confirm) = (None, None, None);
        if check_targets && self.progress.test_target_epoch.is_some() && !self.targets_met() {
            let t = self.targets;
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
                    self.note_best(&e, is_full);
                }
            }
            if met {
                self.progress.targets_met_epoch = Some(self.epoch);
            }
        } else if check_targets
            && self.progress.test_target_epoch.is_none()
            && self.config.screen_every > 0
            && self.epoch.is_multiple_of(self.config.screen_every)
            && self.targets.screen_episodes > 0
        {
            // Before the trigger, a whole screen (no early stop) now and
            // then, so that a run the cap stops keeps its best actor even
            // when the greedy test never reached the trigger.
            let t = self.targets;
            let e = self.evaluate_policy(t.screen_episodes, self.seed.wrapping_add(t.eval_seed_offset), None)?;
            screen = Some(e);
            self.progress.last_screen = Some(e);
            self.note_best(&e, false);
        }
        let eval_s = t3.elapsed().as_secs_f64();
        let wall_s = wall.elapsed().as_secs_f64();
        let mean = |s: f64| (nloss > 0).then(|| s / nloss as f64);
        let m = DdpgEpochMetrics {
            epoch: self.epoch,
            episodes,
            successes,
            train_success: successes as f64 / episodes.max(1) as f64,
            out_of_workspace: oow,
            mean_steps: steps as f64 / episodes.max(1) as f64,
            test_episodes: self.config.test_episodes,
            test_success,
            critic_loss: mean(closs),
            actor_loss: mean(aloss),
            mean_q: mean(qsum),
            env_steps: self.env_steps,
            updates: self.updates,
            replay: self.buffer.len(),
            screen,
            eval: full,
            confirm,
            wall_s,
            rollout_s,
            update_s,
            test_s,
            eval_s,
            total_wall_s: self.metrics.last().map_or(0.0, |m| m.total_wall_s) + wall_s,
        };
        self.metrics.push(m.clone());
        Ok(m)
    }

    /// The training metrics so far.
    pub fn training_metrics(&self, final_eval: Option<EvalRecord>) -> DdpgMetrics {
        DdpgMetrics {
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

    /// The model file of the actor this run keeps.
    pub fn model_file(&self, final_eval: Option<EvalRecord>) -> DdpgModelFile {
        let (actor, _) = self.kept();
        DdpgModelFile::new(
            ObjectMeta::of(self.exec.object()),
            *self.exec.config(),
            self.config.clone(),
            self.seed,
            self.training_metrics(final_eval),
            &actor,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::td_target;

    #[test]
    fn the_target_takes_the_smaller_critic_bootstraps_unless_terminal_and_is_clipped() {
        let floor = -50.0;
        // One critic: r + γ^m Q⁻.
        assert_eq!(td_target(-1.0, 0.5, false, -4.0, None, floor), -3.0);
        // Twin critics: the smaller (more pessimistic) value, whichever
        // network holds it.
        assert_eq!(td_target(-1.0, 0.5, false, -4.0, Some(-10.0), floor), -6.0);
        assert_eq!(td_target(-1.0, 0.5, false, -10.0, Some(-4.0), floor), -6.0);
        // Off the table: failing for ever, whatever the critics say.
        assert_eq!(td_target(-1.0, 0.5, true, 0.0, Some(0.0), floor), -26.0);
        // Clipped to [floor, 0]: an optimistic critic cannot promise more
        // than 0, a diverged one not less than the floor.
        assert_eq!(td_target(0.0, 0.9, false, 3.0, None, floor), 0.0);
        assert_eq!(td_target(-1.0, 0.9, false, -500.0, Some(-400.0), floor), floor);
    }
}
