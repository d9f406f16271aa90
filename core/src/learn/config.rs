//! Training configuration, with the paper's values as defaults.

use super::{LearnError, bad};
use serde::{Deserialize, Serialize};

/// The Q-network's shape: `3 → hidden[0] → … → |C|`, ReLU after every
/// hidden layer, a linear output.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetConfig {
    /// Hidden layer widths (Table 2: two layers of 10).
    pub hidden: Vec<usize>,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig { hidden: vec![10, 10] }
    }
}

/// Which optimizer updates the online network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerKind {
    /// SGD with momentum (the paper's).
    #[default]
    Sgd,
    Adam,
}

/// Optimizer settings (Sec. 4.3: SGD, lr 1e-4, momentum 0.9, weight decay
/// 1e-5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimConfig {
    pub kind: OptimizerKind,
    pub learning_rate: f64,
    /// SGD momentum.
    pub momentum: f64,
    /// SGD dampening: 0 as in PyTorch (burn's own default is 0.1).
    pub dampening: f64,
    /// L2 weight decay (added to the gradient), both optimizers.
    pub weight_decay: f64,
    pub adam_beta1: f64,
    pub adam_beta2: f64,
    /// Adam's ε: PyTorch's 1e-8 (burn's own default is 1e-5).
    pub adam_epsilon: f64,
}

impl Default for OptimConfig {
    fn default() -> Self {
        OptimConfig {
            kind: OptimizerKind::Sgd,
            learning_rate: 1e-4,
            momentum: 0.9,
            dampening: 0.0,
            weight_decay: 1e-5,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_epsilon: 1e-8,
        }
    }
}

/// When training without a fixed epoch count stops (the targets).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Targets {
    /// Training success (per epoch, exploration included) to reach first.
    pub train_success: f64,
    /// Then greedy evaluation success on held-out starts: the screen must
    /// reach this ...
    pub eval_success: f64,
    /// ... and the full evaluation this, a margin over `eval_success`
    /// (stopping at the first evaluation over a noisy threshold
    /// over-estimates the policy; fresh starts then fall short).
    pub stop_success: f64,
    /// A cheap screening evaluation runs first (at most
    /// `⌊(1 − eval_success) · screen_episodes⌋` failures allowed, stopping at
    /// the first failure over that) ...
    pub screen_episodes: usize,
    /// ... and, if it passes, the full evaluation (120, "Testing Details").
    pub eval_episodes: usize,
    /// Hard cap on epochs.
    pub max_epochs: usize,
    /// The screening starts use `eval::starts` with seed `seed + eval_seed_offset`,
    /// the full evaluation `seed + 2 · eval_seed_offset`.
    pub eval_seed_offset: u64,
}

impl Default for Targets {
    fn default() -> Self {
        Targets {
            train_success: 0.75,
            eval_success: 0.95,
            stop_success: 0.975,
            screen_episodes: 30,
            eval_episodes: 120,
            max_epochs: 200,
            eval_seed_offset: 1_000_000,
        }
    }
}

/// All training hyperparameters. Defaults: the paper's where it gives one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub net: NetConfig,
    pub optimizer: OptimConfig,
    /// Discount γ (Table 3: 0.9).
    pub gamma: f64,
    /// Potential coefficient α of eq. 12 (Table 3: 0.9).
    pub alpha: f64,
    /// ε-greedy: from `epsilon_start` (0.5) ...
    pub epsilon_start: f64,
    /// ... linearly down to `epsilon_end` (0.1) ...
    pub epsilon_end: f64,
    /// ... over this many epochs.
    pub epsilon_decay_epochs: usize,
    /// Training episodes per epoch.
    pub episodes_per_epoch: usize,
    /// Replay buffer capacity (transitions; oldest overwritten).
    pub replay_capacity: usize,
    pub batch_size: usize,
    /// Transitions in the buffer before the first gradient update.
    pub warmup: usize,
    /// Gradient updates after each MDP step.
    pub updates_per_step: usize,
    /// Gradient updates between hard copies of the online net to the target.
    pub target_update: usize,
    /// Double DQN target (argmax by the online net, value by the target).
    pub double_q: bool,
    /// Huber δ (eq. 14: 1).
    pub huber_delta: f64,
    /// The goal pose of every training episode (x, y, θ).
    pub goal: [f64; 3],
    /// Training start centres keep this far inside the workspace (m), on
    /// top of the reachability every start has (`eval::draw_start`).
    pub start_margin: f64,
    /// Input scale (Δx, Δy, Δθ); `None`: half the workspace extents and π.
    pub state_scale: Option<[f64; 3]>,
    pub targets: Targets,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            net: NetConfig::default(),
            optimizer: OptimConfig::default(),
            gamma: 0.9,
            alpha: 0.9,
            epsilon_start: 0.5,
            epsilon_end: 0.1,
            epsilon_decay_epochs: 30,
            episodes_per_epoch: 10,
            replay_capacity: 20_000,
            batch_size: 32,
            warmup: 64,
            updates_per_step: 4,
            target_update: 100,
            double_q: true,
            huber_delta: 1.0,
            goal: [0.0; 3],
            start_margin: 0.0,
            state_scale: None,
            targets: Targets::default(),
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

fn unit(field: &'static str, v: f64, closed_low: bool) -> Result<(), LearnError> {
    finite(field, v)?;
    let ok = if closed_low {
        (0.0..=1.0).contains(&v)
    } else {
        v > 0.0 && v <= 1.0
    };
    if ok {
        Ok(())
    } else {
        Err(bad(field, format!("must be in [0, 1], got {v}")))
    }
}

fn range(field: &'static str, v: usize, lo: usize, hi: usize) -> Result<(), LearnError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(bad(field, format!("must be {lo}..={hi}, got {v}")))
    }
}

impl TrainConfig {
    /// Checks every field, naming the first one that is wrong.
    pub fn validate(&self) -> Result<(), LearnError> {
        if self.net.hidden.len() > 8 {
            return Err(bad("net.hidden", "at most 8 hidden layers"));
        }
        for &w in &self.net.hidden {
            range("net.hidden", w, 1, 1024)?;
        }
        let o = &self.optimizer;
        if !(finite("optimizer.learning_rate", o.learning_rate)? > 0.0 && o.learning_rate <= 10.0) {
            return Err(bad("optimizer.learning_rate", "must be in (0, 10]"));
        }
        unit("optimizer.momentum", o.momentum, true)?;
        unit("optimizer.dampening", o.dampening, true)?;
        if finite("optimizer.weight_decay", o.weight_decay)? < 0.0 {
            return Err(bad("optimizer.weight_decay", "must not be negative"));
        }
        for (f, v) in [
            ("optimizer.adam_beta1", o.adam_beta1),
            ("optimizer.adam_beta2", o.adam_beta2),
        ] {
            finite(f, v)?;
            if !(0.0..1.0).contains(&v) {
                return Err(bad(f, format!("must be in [0, 1), got {v}")));
            }
        }
        if finite("optimizer.adam_epsilon", o.adam_epsilon)? <= 0.0 {
            return Err(bad("optimizer.adam_epsilon", "must be positive"));
        }
        unit("gamma", self.gamma, true)?;
        unit("alpha", self.alpha, true)?;
        unit("epsilon_start", self.epsilon_start, true)?;
        unit("epsilon_end", self.epsilon_end, true)?;
        range("episodes_per_epoch", self.episodes_per_epoch, 1, 100_000)?;
        range("replay_capacity", self.replay_capacity, 1, 10_000_000)?;
        range("batch_size", self.batch_size, 1, 65_536)?;
        range("warmup", self.warmup, 0, self.replay_capacity)?;
        range("updates_per_step", self.updates_per_step, 0, 1000)?;
        range("target_update", self.target_update, 1, 100_000_000)?;
        if finite("huber_delta", self.huber_delta)? <= 0.0 {
            return Err(bad("huber_delta", "must be positive"));
        }
        for v in self.goal {
            finite("goal", v)?;
        }
        if finite("start_margin", self.start_margin)? < 0.0 {
            return Err(bad("start_margin", "must not be negative"));
        }
        if let Some(s) = self.state_scale {
            for v in s {
                if finite("state_scale", v)? <= 0.0 {
                    return Err(bad("state_scale", "every entry must be positive"));
                }
            }
        }
        let t = &self.targets;
        unit("targets.train_success", t.train_success, true)?;
        unit("targets.eval_success", t.eval_success, true)?;
        unit("targets.stop_success", t.stop_success, true)?;
        range("targets.screen_episodes", t.screen_episodes, 0, 100_000)?;
        range("targets.eval_episodes", t.eval_episodes, 1, 100_000)?;
        range("targets.max_epochs", t.max_epochs, 1, 1_000_000)?;
        Ok(())
    }

    /// ε for a 0-based epoch index.
    pub fn epsilon(&self, epoch: usize) -> f64 {
        if self.epsilon_decay_epochs == 0 || epoch >= self.epsilon_decay_epochs {
            return self.epsilon_end;
        }
        let f = epoch as f64 / self.epsilon_decay_epochs as f64;
        self.epsilon_start + (self.epsilon_end - self.epsilon_start) * f
    }
}
