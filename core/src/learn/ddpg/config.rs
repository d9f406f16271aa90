//! The DDPG-HER baseline's settings ([`DdpgConfig`]): the defaults this
//! project tuned on its simulator (BENCHMARKS.md, "DDPG-HER"), the bounds
//! every field is checked against, and the JSON a train task carries.
//!
//! The starting point is the OpenAI baselines HER implementation the
//! paper used (Sec. 4.2, "DDPG-HER"): actor and critic MLPs, Adam at
//! 1e-3, γ = 0.98, polyak 0.95, batch 256, `future` relabelling with
//! k = 4, Gaussian action noise 0.2 plus 30 % uniform random actions,
//! target values clipped to `[−1/(1−γ), 0]`, three hidden layers of 256.
//! Where the defaults depart from it (the learning rates and τ, n-step
//! returns, the action penalty, the rollouts per cycle), the field says so
//! and why; [`DdpgConfig::paper`] keeps baselines' own.

use super::super::{LearnError, bad};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The clip of [`DdpgConfig::target_noise`]'s draws, in units of the
/// action bound (TD3's `c` = 0.5).
pub const TARGET_NOISE_CLIP: f64 = 0.5;

/// Exploration noise added to the actor's action while training.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum NoiseKind {
    /// Independent Gaussian noise of this standard deviation (per action
    /// component, in units of the action bound), the baselines default.
    Gaussian { sigma: f64 },
    /// An Ornstein–Uhlenbeck process `n ← n − θ n + σ ξ` per episode
    /// (the original DDPG paper's), in units of the action bound.
    OrnsteinUhlenbeck { theta: f64, sigma: f64 },
}

/// DDPG with hindsight experience replay, acting on the pusher directly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DdpgConfig {
    /// Hidden widths of the actor and of the critic, 1 to 4 layers of 1
    /// to 512 (default 3 × 256, as baselines and the `paper` preset). The
    /// network's size was what held DDPG-HER back here: on L, seed 1, the
    /// greedy test success of epochs 451–600 was 0.092 at 64-64, 0.343 at
    /// 128-128 and 0.635 at 256-256 (BENCHMARKS.md, "DDPG-HER: the
    /// network's size"), and 256-256 levelled off at about 0.88 on fresh
    /// starts however long it trained (out to 1 500 epochs). 3 × 256
    /// learns faster per epoch (greedy test success of epochs 301–450:
    /// 0.73 against 0.53 on T) and goes on past 0.9: 0.960 (T) and 0.935
    /// (L) on 480 fresh starts at epoch 700. An epoch costs about 2.7
    /// times one of 256-256 (BENCHMARKS.md, "DDPG-HER with the
    /// baselines' 3 × 256 network").
    pub hidden: Vec<usize>,
    /// Adam learning rates of the actor and the critic, in (0, 1]
    /// (default 3e-4 each; baselines: 1e-3). At 1e-3 with τ = 0.05 a run
    /// on L learned faster at first and then collapsed, its greedy test
    /// success falling from 0.14 to 0.03 between epochs 1 050 and 1 500;
    /// at 3e-4 with τ = 0.01 it rose for 1 200 epochs and then held
    /// (BENCHMARKS.md, "DDPG-HER").
    pub actor_lr: f64,
    pub critic_lr: f64,
    /// Discount γ in (0, 1) (default 0.98, as baselines).
    pub gamma: f64,
    /// Soft target update `w⁻ ← τ w + (1 − τ) w⁻` after every cycle, τ in
    /// (0, 1] (default 0.01, with the learning rates above; baselines:
    /// 0.05, polyak 0.95).
    pub tau: f64,
    /// Minibatch size, 1 to 4096 (default 256).
    pub batch_size: usize,
    /// Replay capacity in transitions, 1 000 to 2 × 10⁶ (default 10⁶;
    /// about 50 bytes each). Whole episodes are kept and the oldest
    /// dropped.
    pub replay_capacity: usize,
    /// HER's `k`: relabelled goals per real one, so a fraction
    /// `k / (k + 1)` of sampled transitions get a `future` goal; 0 to 16
    /// (default 4).
    pub her_k: usize,
    /// Rewards summed before the target bootstraps, 1 to 16 (default 3;
    /// baselines: 1, one-step TD). See `her`'s module docs. On L, seed
    /// 1, more steps learned faster at first and less in the end: the
    /// greedy test success of epochs 451–600 was 0.017 with one step,
    /// 0.092 with 3, 0.115 with 5 and 0.056 with 8, but by epochs
    /// 1 051–1 200 it was 0.207 with 3, 0.088 with 5 and 0.122 with 8
    /// (one step, before the contact entries of the observation: 0.145):
    /// 5 and 8 had stalled, 3 was still rising (BENCHMARKS.md,
    /// "DDPG-HER").
    pub n_step: usize,
    /// TD3's clipped double Q (Fujimoto et al. 2018, "Addressing function
    /// approximation error in actor-critic methods"): two critics, each
    /// trained towards the smaller of their two target networks' values,
    /// the actor ascending the first (default false, as baselines'
    /// DDPG). The usual cure for a critic that overestimates: both the
    /// 2 400-epoch runs on T and L peaked and then fell off slowly
    /// (BENCHMARKS.md, "DDPG-HER"). An update costs about 1.4 times as
    /// much.
    pub twin_critics: bool,
    /// TD3's target policy smoothing: Gaussian noise of this standard
    /// deviation (in units of the action bound, clipped to
    /// ±[`TARGET_NOISE_CLIP`]) added to the target actor's action before
    /// the target critics value it, in [0, 1] (default 0: none, as DDPG;
    /// TD3: 0.2). Its draws come from the trainer's RNG.
    pub target_noise: f64,
    /// Exploration noise (default Gaussian, σ = 0.2).
    pub noise: NoiseKind,
    /// Probability of a uniformly random action while training, in [0, 1]
    /// (default 0.3).
    pub random_eps: f64,
    /// Weight of the mean squared action (in units of the bound) in the
    /// actor's loss, ≥ 0 (default 0; baselines: 1.0). With 1.0 the actor
    /// learned to keep the pusher still (its mean step fell below 1 mm):
    /// goals relabelled to where the object already is reward standing
    /// still, and the penalty outweighed the critic's small gradients
    /// (BENCHMARKS.md, "DDPG-HER").
    pub action_l2: f64,
    /// Largest pusher displacement per control step along each axis of
    /// {B} (m): Table 3's MPC input bound `u_max` (0.01 m), so both
    /// methods move the pusher at most this far per control step. In
    /// (0, 0.05].
    pub max_step: f64,
    /// Control steps per episode, 1 to 10 000 (default 150: see the
    /// module docs, "The episode budget").
    pub episode_steps: usize,
    /// Episodes collected per cycle, in parallel, 1 to 64 (default 2: one
    /// per rollout thread, 300 control steps per 40 updates).
    pub rollouts_per_cycle: usize,
    /// Threads the rollouts run on, 1 to 64 (default 2: the two cores of
    /// the project's machine). Results do not depend on it: every
    /// episode's randomness comes from its own seed.
    pub rollout_threads: usize,
    /// Gradient updates per cycle, 0 to 10 000 (default 40, as baselines).
    pub updates_per_cycle: usize,
    /// Cycles per epoch, 1 to 10 000 (default 10; baselines: 50 with 2
    /// rollouts on each of its workers).
    pub cycles_per_epoch: usize,
    /// Greedy test episodes after each epoch (fresh starts), 0 to 1 000
    /// (default 10, as baselines).
    pub test_episodes: usize,
    /// Until the greedy test reaches the stopping rule's trigger, a
    /// 30-episode held-out screen runs every this many epochs, and the
    /// best actor it sees is the one a run stopped at its cap keeps;
    /// 0 to 10 000, 0 never (default 25: about 0.1 s per 25 s of
    /// training). Without it, the 2 400-epoch runs on T and L, which
    /// never reached the trigger, kept their last actors (0.117 and
    /// 0.200) though their greedy test success had been well above
    /// those (BENCHMARKS.md, "DDPG-HER"). Training itself is unchanged:
    /// a screen draws nothing from the trainer's RNG.
    pub screen_every: usize,
    /// Start-pose margin from the workspace edge (m), as the DQN's.
    pub start_margin: f64,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        DdpgConfig {
            hidden: vec![256, 256, 256],
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            gamma: 0.98,
            tau: 0.01,
            batch_size: 256,
            replay_capacity: 1_000_000,
            her_k: 4,
            n_step: 3,
            twin_critics: false,
            target_noise: 0.0,
            noise: NoiseKind::Gaussian { sigma: 0.2 },
            random_eps: 0.3,
            action_l2: 0.0,
            max_step: 0.01,
            episode_steps: 150,
            rollouts_per_cycle: 2,
            rollout_threads: 2,
            updates_per_cycle: 40,
            cycles_per_epoch: 10,
            test_episodes: 10,
            screen_every: 25,
            start_margin: 0.0,
        }
    }
}

impl DdpgConfig {
    /// The settings of the OpenAI baselines HER the paper trained its
    /// baseline with (Sec. 4.2, 4.3): three hidden layers of 256, and per
    /// epoch 50 cycles of 2 rollouts on each of the paper's 12 processes
    /// (Sec. 4.3: "12 processes"), 40 updates per cycle. The preset
    /// `paper` of `train --method ddpg-her`.
    pub fn paper() -> DdpgConfig {
        DdpgConfig {
            hidden: vec![256, 256, 256],
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            tau: 0.05,
            n_step: 1,
            action_l2: 1.0,
            rollouts_per_cycle: 24,
            cycles_per_epoch: 50,
            ..DdpgConfig::default()
        }
    }

    /// A preset by name: `default` or `paper`.
    pub fn preset(name: &str) -> Option<DdpgConfig> {
        match name {
            "default" => Some(DdpgConfig::default()),
            "paper" => Some(DdpgConfig::paper()),
            _ => None,
        }
    }
}

fn finite(field: &'static str, v: f64) -> Result<f64, LearnError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(bad(field, format!("must be finite, got {v}")))
    }
}

fn count(field: &'static str, v: usize, lo: usize, hi: usize) -> Result<(), LearnError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(bad(field, format!("must be {lo} to {hi}, got {v}")))
    }
}

impl DdpgConfig {
    /// Checks every field, naming the first one that is wrong.
    pub fn validate(&self) -> Result<(), LearnError> {
        count("hidden", self.hidden.len(), 1, 4)?;
        for &w in &self.hidden {
            count("hidden", w, 1, 512)?;
        }
        for (f, v) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr)] {
            if !(finite(f, v)? > 0.0 && v <= 1.0) {
                return Err(bad(f, format!("must be in (0, 1], got {v}")));
            }
        }
        if !(finite("gamma", self.gamma)? > 0.0 && self.gamma < 1.0) {
            return Err(bad("gamma", format!("must be in (0, 1), got {}", self.gamma)));
        }
        if !(finite("tau", self.tau)? > 0.0 && self.tau <= 1.0) {
            return Err(bad("tau", format!("must be in (0, 1], got {}", self.tau)));
        }
        count("batch_size", self.batch_size, 1, 4096)?;
        count("replay_capacity", self.replay_capacity, 1_000, 2_000_000)?;
        count("her_k", self.her_k, 0, 16)?;
        count("n_step", self.n_step, 1, 16)?;
        if !(0.0..=1.0).contains(&finite("target_noise", self.target_noise)?) {
            return Err(bad(
                "target_noise",
                format!("must be in [0, 1], got {}", self.target_noise),
            ));
        }
        match self.noise {
            NoiseKind::Gaussian { sigma } => {
                if !(finite("noise.sigma", sigma)? >= 0.0 && sigma <= 2.0) {
                    return Err(bad("noise.sigma", format!("must be in [0, 2], got {sigma}")));
                }
            }
            NoiseKind::OrnsteinUhlenbeck { theta, sigma } => {
                if !(finite("noise.theta", theta)? > 0.0 && theta <= 1.0) {
                    return Err(bad("noise.theta", format!("must be in (0, 1], got {theta}")));
                }
                if !(finite("noise.sigma", sigma)? >= 0.0 && sigma <= 2.0) {
                    return Err(bad("noise.sigma", format!("must be in [0, 2], got {sigma}")));
                }
            }
        }
        if !(0.0..=1.0).contains(&finite("random_eps", self.random_eps)?) {
            return Err(bad("random_eps", format!("must be in [0, 1], got {}", self.random_eps)));
        }
        if finite("action_l2", self.action_l2)? < 0.0 {
            return Err(bad("action_l2", "must not be negative"));
        }
        if !(finite("max_step", self.max_step)? > 0.0 && self.max_step <= 0.05) {
            return Err(bad(
                "max_step",
                format!("must be in (0, 0.05] m, got {}", self.max_step),
            ));
        }
        count("episode_steps", self.episode_steps, 1, 10_000)?;
        count("rollouts_per_cycle", self.rollouts_per_cycle, 1, 64)?;
        count("rollout_threads", self.rollout_threads, 1, 64)?;
        count("updates_per_cycle", self.updates_per_cycle, 0, 10_000)?;
        count("cycles_per_epoch", self.cycles_per_epoch, 1, 10_000)?;
        count("test_episodes", self.test_episodes, 0, 1_000)?;
        count("screen_every", self.screen_every, 0, 10_000)?;
        if !(finite("start_margin", self.start_margin)? >= 0.0 && self.start_margin <= 0.2) {
            return Err(bad("start_margin", "must be in [0, 0.2] m"));
        }
        Ok(())
    }

    /// Environment steps one epoch collects.
    pub fn steps_per_epoch_max(&self) -> usize {
        self.cycles_per_epoch * self.rollouts_per_cycle * self.episode_steps
    }

    /// The configuration in a train task's JSON (DdpgConfig's keys, missing
    /// ones default, unknown ones refused, `"preset": "paper"` for the
    /// baselines settings), with `field` naming the JSON in errors (e.g.
    /// `config_json.actor_lr: ...`). Empty text is the defaults.
    pub fn from_json(text: &str, field: &str) -> Result<DdpgConfig, String> {
        Self::from_task_json(text, field).map(|(c, _, _)| c)
    }

    /// [`from_json`](Self::from_json) for a train task's `config_json`,
    /// which may also hold the worker's `eval_episodes` and `eval_seed`
    /// (returned beside the configuration, as `TrainConfig::from_task_json`
    /// does).
    pub fn from_task_json(text: &str, field: &str) -> Result<(DdpgConfig, Option<usize>, Option<u64>), String> {
        if text.trim().is_empty() {
            return Ok((DdpgConfig::default(), None, None));
        }
        if text.len() > 64 * 1024 {
            return Err(format!("{field}: at most 65536 bytes, got {}", text.len()));
        }
        let v: Value = serde_json::from_str(text).map_err(|e| format!("{field}: not valid JSON: {e}"))?;
        let Value::Object(mut map) = v else {
            return Err(format!("{field}: must be a JSON object"));
        };
        let mut take = |k: &str| -> Result<Option<u64>, String> {
            match map.remove(k) {
                None => Ok(None),
                Some(x) => x
                    .as_u64()
                    .map(Some)
                    .ok_or_else(|| format!("{field}.{k}: must be a non-negative integer, got {x}")),
            }
        };
        let episodes = take("eval_episodes")?;
        let seed = take("eval_seed")?;
        if episodes.is_some_and(|e| e > 10_000) {
            return Err(format!("{field}.eval_episodes: must be at most 10000"));
        }
        let base = match map.remove("preset") {
            None => DdpgConfig::default(),
            Some(Value::String(name)) => DdpgConfig::preset(&name)
                .ok_or_else(|| format!("{field}.preset: unknown preset {name:?}; use \"default\" or \"paper\""))?,
            Some(other) => return Err(format!("{field}.preset: must be a string, got {other}")),
        };
        let mut merged = serde_json::to_value(&base).map_err(|e| format!("{field}: {e}"))?;
        if let Some(m) = merged.as_object_mut() {
            m.extend(map);
        }
        let config: DdpgConfig = serde_path_to_error::deserialize(merged).map_err(|e| {
            let path = e.path().to_string();
            let at = if path == "." { String::new() } else { format!(".{path}") };
            format!("{field}{at}: {}", e.into_inner())
        })?;
        config.validate().map_err(|e| match e {
            LearnError::BadConfig { field: f, message } => format!("{field}.{f}: {message}"),
            other => format!("{field}: {other}"),
        })?;
        Ok((config, episodes.map(|e| e as usize), seed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_bad_fields_are_named() {
        DdpgConfig::default().validate().unwrap();
        let e = DdpgConfig::from_json(r#"{"gamma": 1.5}"#, "config_json").unwrap_err();
        assert!(e.starts_with("config_json.gamma:"), "{e}");
        let e = DdpgConfig::from_json(r#"{"noise": {"kind": "gaussian", "sigma": -1}}"#, "c").unwrap_err();
        assert!(e.starts_with("c.noise.sigma:"), "{e}");
        let e = DdpgConfig::from_json(r#"{"gama": 0.9}"#, "c").unwrap_err();
        assert!(e.contains("gama"), "{e}");
        let c = DdpgConfig::from_json(r#"{"her_k": 0, "hidden": [32]}"#, "c").unwrap();
        assert_eq!((c.her_k, c.hidden.clone(), c.batch_size), (0, vec![32], 256));
    }
}
