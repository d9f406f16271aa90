//! Training configuration: defaults that meet the training targets (Adam at
//! 1e-3 and a 64-64 network, BENCHMARKS.md "Training to the targets"), the
//! paper's own settings as the named preset [`TrainConfig::paper`] (SGD at
//! 1e-4 and a 10-10 network: Table 2, Sec. 4.3), its bounds
//! ([`TrainConfig::validate`]), and the parser of a training task's
//! configuration JSON ([`TrainConfig::from_task_json`]) that the server
//! runs at submit and the worker again before training.
//!
//! Every count and size has an upper bound, so no configuration can make a
//! worker allocate without limit: the bounds are associated constants of
//! [`TrainConfig`] and named in each field's documentation.

use super::{LearnError, bad};
use crate::sim::Workspace;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

/// The Q-network's shape: `3 → hidden[0] → … → |C|`, ReLU after every
/// hidden layer, a linear output.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetConfig {
    /// Hidden layer widths (default 64, 64; Table 2: two layers of 10, the
    /// `paper` preset): at most
    /// [`TrainConfig::MAX_HIDDEN_LAYERS`] (8) layers, each 1 to
    /// [`TrainConfig::MAX_HIDDEN_WIDTH`] (256) wide (so the weights,
    /// optimizer state and target net of a checkpoint stay far below the
    /// server's 64 MiB message limit).
    pub hidden: Vec<usize>,
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig { hidden: vec![64, 64] }
    }
}

/// Which optimizer updates the online network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerKind {
    /// SGD with momentum (the paper's, Sec. 4.3).
    Sgd,
    /// Adam, the default.
    #[default]
    Adam,
}

/// Optimizer settings: by default Adam at lr 1e-3 (which meets the
/// targets); the paper's (Sec. 4.3: SGD, lr 1e-4, momentum 0.9, weight decay
/// 1e-5) are [`TrainConfig::paper`]'s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimConfig {
    /// `"adam"` (default) or `"sgd"`.
    pub kind: OptimizerKind,
    /// In (0, 10] (default 1e-3; the paper's 1e-4).
    pub learning_rate: f64,
    /// SGD momentum, in [0, 1] (default 0.9).
    pub momentum: f64,
    /// SGD dampening, in [0, 1]: 0 as in PyTorch (burn's own default is 0.1).
    pub dampening: f64,
    /// L2 weight decay (added to the gradient), both optimizers; finite,
    /// not negative (default 1e-5).
    pub weight_decay: f64,
    /// In [0, 1) (default 0.9).
    pub adam_beta1: f64,
    /// In [0, 1) (default 0.999).
    pub adam_beta2: f64,
    /// Adam's ε, positive: PyTorch's 1e-8 (burn's own default is 1e-5).
    pub adam_epsilon: f64,
}

impl Default for OptimConfig {
    fn default() -> Self {
        OptimConfig {
            kind: OptimizerKind::Adam,
            learning_rate: 1e-3,
            momentum: 0.9,
            dampening: 0.0,
            weight_decay: 1e-5,
            adam_beta1: 0.9,
            adam_beta2: 0.999,
            adam_epsilon: 1e-8,
        }
    }
}

/// When training without a fixed epoch count stops (the issue's targets).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Targets {
    /// Training success (per epoch, exploration included) to reach first,
    /// in [0, 1] (default 0.75).
    pub train_success: f64,
    /// Then greedy evaluation success on held-out starts, in [0, 1]
    /// (default 0.95): the screen must reach this ...
    pub eval_success: f64,
    /// ... and the full evaluation this, a margin over `eval_success`
    /// (stopping at the first evaluation over a noisy threshold
    /// over-estimates the policy; fresh starts then fall short); in [0, 1]
    /// (default 0.975).
    pub stop_success: f64,
    /// A cheap screening evaluation runs first (at most
    /// `⌊(1 − eval_success) · screen_episodes⌋` failures allowed, stopping at
    /// the first failure over that); 0 to
    /// [`TrainConfig::MAX_EVAL_EPISODES`] (10 000) episodes (default 30) ...
    pub screen_episodes: usize,
    /// ... and, if it passes, the full evaluation (120, "Testing
    /// Details"); 1 to [`TrainConfig::MAX_EVAL_EPISODES`] (10 000).
    pub eval_episodes: usize,
    /// Hard cap on epochs, 1 to [`TrainConfig::MAX_EPOCHS`] (10 000;
    /// default 200).
    pub max_epochs: usize,
    /// The screening starts use `eval::starts` with seed `seed + eval_seed_offset`,
    /// the full evaluation `seed + 2 · eval_seed_offset`, the confirmation
    /// `seed + 4 · eval_seed_offset` (`3 ·` is DDPG-HER's choice among
    /// finalists).
    pub eval_seed_offset: u64,
    /// When the full evaluation has reached `stop_success`, a confirmation
    /// on this many other held-out starts must reach it too before
    /// training stops (at most `⌊(1 − stop_success) · n⌋` failures,
    /// stopping at the first over); 0 to
    /// [`TrainConfig::MAX_EVAL_EPISODES`] (10 000), 0 for none (default
    /// 0; DDPG-HER's: 120). Why: the full evaluation's starts are the
    /// same after every epoch, so the first actor to pass them is in part
    /// chosen for luck on them; starts that chose nothing measure it
    /// without that bias (BENCHMARKS.md, "DDPG-HER: the stopping rule").
    pub confirm_episodes: usize,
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
            confirm_episodes: 0,
        }
    }
}

/// All training hyperparameters. Defaults: the paper's where it gives one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub net: NetConfig,
    pub optimizer: OptimConfig,
    /// Discount γ, in [0, 1] (Table 3: 0.9).
    pub gamma: f64,
    /// Potential coefficient α of eq. 12, in [0, 1] (Table 3: 0.9).
    pub alpha: f64,
    /// ε-greedy: from `epsilon_start` (0.5), in [0, 1] ...
    pub epsilon_start: f64,
    /// ... linearly down to `epsilon_end` (0.1), in [0, 1] ...
    pub epsilon_end: f64,
    /// ... over this many epochs: 0 to [`TrainConfig::MAX_EPOCHS`]
    /// (10 000; default 30; 0 starts at `epsilon_end`).
    pub epsilon_decay_epochs: usize,
    /// Training episodes per epoch, 1 to
    /// [`TrainConfig::MAX_EPISODES_PER_EPOCH`] (1 000; default 10).
    pub episodes_per_epoch: usize,
    /// Replay buffer capacity (transitions; oldest overwritten), 1 to
    /// [`TrainConfig::MAX_REPLAY_CAPACITY`] (200 000; default 20 000): the
    /// buffer travels in every checkpoint, which must stay below the
    /// server's 64 MiB message limit.
    pub replay_capacity: usize,
    /// Transitions per gradient update, 1 to [`TrainConfig::MAX_BATCH_SIZE`]
    /// (4 096; default 32).
    pub batch_size: usize,
    /// Transitions in the buffer before the first gradient update, 0 to
    /// `replay_capacity` (default 64).
    pub warmup: usize,
    /// Gradient updates after each MDP step, 0 to
    /// [`TrainConfig::MAX_UPDATES_PER_STEP`] (100; default 4).
    pub updates_per_step: usize,
    /// Gradient updates between hard copies of the online net to the
    /// target, 1 to [`TrainConfig::MAX_TARGET_UPDATE`] (1 000 000; default
    /// 100).
    pub target_update: usize,
    /// Double DQN target (argmax by the online net, value by the target).
    pub double_q: bool,
    /// Huber δ, positive (eq. 14: 1).
    pub huber_delta: f64,
    /// The goal pose of every training episode (x, y in m, θ in rad):
    /// finite, (x, y) inside the training workspace (the paper's 0.5 × 0.5 m
    /// square, ±0.25 m) and θ in [−π, π]. Default the origin.
    pub goal: [f64; 3],
    /// Training start centres keep this far inside the workspace (m):
    /// not negative and less than half the workspace's shorter side (0.25
    /// m), on top of the reachability every start has
    /// (`eval::draw_start`). Default 0.
    pub start_margin: f64,
    /// Input scale (Δx, Δy, Δθ), each finite and positive; `None`: half the
    /// workspace extents and π.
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

/// The names [`TrainConfig::preset`] knows.
pub const PRESETS: [&str; 2] = ["default", "paper"];

impl TrainConfig {
    /// The paper's settings: the defaults with its network and optimizer,
    /// two hidden layers of 10 (Table 2) and SGD at lr 1e-4 with momentum
    /// 0.9 and weight decay 1e-5 (Sec. 4.3). BENCHMARKS.md shows they do not
    /// reach the training targets within 100 epochs on T; `switchpush repro`
    /// uses them where it reproduces the paper's own setting.
    pub fn paper() -> TrainConfig {
        TrainConfig {
            net: NetConfig { hidden: vec![10, 10] },
            optimizer: OptimConfig {
                kind: OptimizerKind::Sgd,
                learning_rate: 1e-4,
                ..OptimConfig::default()
            },
            ..TrainConfig::default()
        }
    }

    /// A named preset: `default` or `paper` ([`PRESETS`]).
    pub fn preset(name: &str) -> Option<TrainConfig> {
        match name {
            "default" => Some(TrainConfig::default()),
            "paper" => Some(TrainConfig::paper()),
            _ => None,
        }
    }
}

/// `over` laid on `base`: objects merged key by key, anything else replaced.
fn overlay(base: &mut Value, over: Value) {
    match (base, over) {
        (Value::Object(b), Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) if slot.is_object() && v.is_object() => overlay(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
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

/// A training task's own keys in its configuration JSON, beside
/// [`TrainConfig`]'s.
const TASK_KEYS: [&str; 2] = ["eval_episodes", "eval_seed"];

/// At most 200 bytes of `s` (on a character boundary), "…" after a cut: an
/// echoed key or value stays short whatever the input.
fn clip(s: &str) -> String {
    const MAX: usize = 200;
    if s.len() <= MAX {
        return s.to_string();
    }
    let mut end = MAX;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    format!("{}… ({} bytes)", &s[..end], s.len())
}

/// Rejects the first key of `given` that `known` (the defaults, as JSON)
/// does not have, at any depth, naming it with its path.
fn check_keys(path: &str, given: &Map<String, Value>, known: &Map<String, Value>) -> Result<(), String> {
    for (k, v) in given {
        match known.get(k) {
            None => {
                let keys: Vec<&str> = known.keys().map(String::as_str).collect();
                return Err(format!(
                    "{path}.{}: unknown key; the keys here are {}",
                    clip(k),
                    keys.join(", ")
                ));
            }
            Some(Value::Object(inner)) => {
                if let Value::Object(g) = v {
                    check_keys(&format!("{path}.{k}"), g, inner)?;
                }
            }
            Some(_) => {}
        }
    }
    Ok(())
}

/// The key whose value does not deserialise (tried one at a time, one
/// level into the nested objects), with serde's reason.
fn locate(field: &str, map: &Map<String, Value>, whole: &serde_json::Error) -> String {
    let alone = |k: &str, v: Value| {
        let mut m = Map::new();
        m.insert(k.to_string(), v);
        serde_json::from_value::<TrainConfig>(Value::Object(m))
    };
    for (k, v) in map {
        let Err(e) = alone(k, v.clone()) else { continue };
        if let Value::Object(inner) = v {
            for (k2, v2) in inner {
                let mut m = Map::new();
                m.insert(k2.clone(), v2.clone());
                if let Err(e2) = alone(k, Value::Object(m)) {
                    return format!("{field}.{k}.{k2}: {}", clip(&e2.to_string()));
                }
            }
        }
        return format!("{field}.{k}: {}", clip(&e.to_string()));
    }
    format!(
        "{field}: not a valid training configuration: {}",
        clip(&whole.to_string())
    )
}

fn range(field: &'static str, v: usize, lo: usize, hi: usize) -> Result<(), LearnError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(bad(field, format!("must be {lo}..={hi}, got {v}")))
    }
}

impl TrainConfig {
    /// Most hidden layers ([`NetConfig::hidden`]).
    pub const MAX_HIDDEN_LAYERS: usize = 8;
    /// Widest hidden layer ([`NetConfig::hidden`]).
    pub const MAX_HIDDEN_WIDTH: usize = 256;
    /// Most epochs: [`Targets::max_epochs`], `epsilon_decay_epochs`, and a
    /// training task's fixed epoch count.
    pub const MAX_EPOCHS: usize = 10_000;
    /// Most training episodes per epoch.
    pub const MAX_EPISODES_PER_EPOCH: usize = 1_000;
    /// Largest replay buffer (transitions).
    pub const MAX_REPLAY_CAPACITY: usize = 200_000;
    /// Largest batch.
    pub const MAX_BATCH_SIZE: usize = 4_096;
    /// Most gradient updates per MDP step.
    pub const MAX_UPDATES_PER_STEP: usize = 100;
    /// Most gradient updates between target-network copies.
    pub const MAX_TARGET_UPDATE: usize = 1_000_000;
    /// Most episodes of any evaluation during or after training (the
    /// screen, the full evaluation, a task's final evaluation), as an
    /// evaluation task's.
    pub const MAX_EVAL_EPISODES: usize = 10_000;
    /// Longest training task configuration JSON (bytes).
    pub const MAX_TASK_JSON_BYTES: usize = 64 * 1024;

    /// Checks every field, naming the first one that is wrong; the goal
    /// and the start margin against the training workspace (the default
    /// one, which training tasks and `switchpush train` use).
    pub fn validate(&self) -> Result<(), LearnError> {
        self.validate_in(&Workspace::default())
    }

    /// [`Self::validate`] with the goal and the start margin checked against
    /// `workspace`.
    pub fn validate_in(&self, workspace: &Workspace) -> Result<(), LearnError> {
        if self.net.hidden.len() > Self::MAX_HIDDEN_LAYERS {
            return Err(bad(
                "net.hidden",
                format!(
                    "at most {} hidden layers, got {}",
                    Self::MAX_HIDDEN_LAYERS,
                    self.net.hidden.len()
                ),
            ));
        }
        for &w in &self.net.hidden {
            range("net.hidden", w, 1, Self::MAX_HIDDEN_WIDTH)?;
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
        range("epsilon_decay_epochs", self.epsilon_decay_epochs, 0, Self::MAX_EPOCHS)?;
        range(
            "episodes_per_epoch",
            self.episodes_per_epoch,
            1,
            Self::MAX_EPISODES_PER_EPOCH,
        )?;
        range("replay_capacity", self.replay_capacity, 1, Self::MAX_REPLAY_CAPACITY)?;
        range("batch_size", self.batch_size, 1, Self::MAX_BATCH_SIZE)?;
        range("warmup", self.warmup, 0, self.replay_capacity)?;
        range("updates_per_step", self.updates_per_step, 0, Self::MAX_UPDATES_PER_STEP)?;
        range("target_update", self.target_update, 1, Self::MAX_TARGET_UPDATE)?;
        if finite("huber_delta", self.huber_delta)? <= 0.0 {
            return Err(bad("huber_delta", "must be positive"));
        }
        for v in self.goal {
            finite("goal", v)?;
        }
        let [x, y, theta] = self.goal;
        if !workspace.contains(x, y) {
            return Err(bad(
                "goal",
                format!(
                    "(x, y) must be inside the workspace [{}, {}] x [{}, {}] (m), got ({x}, {y})",
                    workspace.min[0], workspace.max[0], workspace.min[1], workspace.max[1]
                ),
            ));
        }
        if theta.abs() > std::f64::consts::PI {
            return Err(bad("goal", format!("θ must be in [-π, π] (rad), got {theta}")));
        }
        let half_side = (workspace.max[0] - workspace.min[0]).min(workspace.max[1] - workspace.min[1]) / 2.0;
        let margin = finite("start_margin", self.start_margin)?;
        if margin < 0.0 {
            return Err(bad("start_margin", "must not be negative"));
        }
        if margin >= half_side {
            return Err(bad(
                "start_margin",
                format!(
                    "must be less than half the workspace's shorter side, {half_side} m, or no start has room; got \
                     {margin}"
                ),
            ));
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
        range("targets.screen_episodes", t.screen_episodes, 0, Self::MAX_EVAL_EPISODES)?;
        range("targets.eval_episodes", t.eval_episodes, 1, Self::MAX_EVAL_EPISODES)?;
        range("targets.max_epochs", t.max_epochs, 1, Self::MAX_EPOCHS)?;
        range(
            "targets.confirm_episodes",
            t.confirm_episodes,
            0,
            Self::MAX_EVAL_EPISODES,
        )?;
        Ok(())
    }

    /// A training task's configuration (`TrainSpec.config_json`), parsed and
    /// checked whole: the server runs this at submit, the worker again
    /// before training, so what is accepted is what runs.
    ///
    /// `text` is empty (every default) or a JSON object of at most
    /// [`Self::MAX_TASK_JSON_BYTES`] (64 KiB) with [`TrainConfig`]'s keys
    /// (missing ones take their defaults; nested objects `net`,
    /// `optimizer`, `targets` likewise) plus two of the task's own:
    /// `eval_episodes`, the final evaluation's episodes (0 to
    /// [`Self::MAX_EVAL_EPISODES`]; 0: none; absent: the worker's default)
    /// and `eval_seed` (a u64; absent: 7). Returns the configuration,
    /// `eval_episodes` and `eval_seed`.
    ///
    /// Every error starts with `field` and the key at fault:
    /// `"{field}.targets.nope: unknown key; …"`, `"{field}.batch_size:
    /// invalid type: …"`, `"{field}.eval_episodes: must be 0..=10000, got …"`.
    pub fn from_task_json(text: &str, field: &str) -> Result<(TrainConfig, Option<usize>, Option<u64>), String> {
        if text.len() > Self::MAX_TASK_JSON_BYTES {
            return Err(format!(
                "{field}: at most {} bytes, got {}",
                Self::MAX_TASK_JSON_BYTES,
                text.len()
            ));
        }
        if text.trim().is_empty() {
            return Ok((TrainConfig::default(), None, None));
        }
        let v: Value = serde_json::from_str(text).map_err(|e| format!("{field}: not valid JSON: {e}"))?;
        let Value::Object(mut map) = v else {
            return Err(format!("{field}: must be a JSON object"));
        };
        let mut take_u64 = |k: &str| -> Result<Option<u64>, String> {
            match map.remove(k) {
                None => Ok(None),
                Some(x) => x.as_u64().map(Some).ok_or_else(|| {
                    format!(
                        "{field}.{k}: must be a non-negative integer, got {}",
                        clip(&x.to_string())
                    )
                }),
            }
        };
        let episodes = take_u64("eval_episodes")?;
        let seed = take_u64("eval_seed")?;
        let base = match map.remove("preset") {
            None => TrainConfig::default(),
            Some(Value::String(name)) => TrainConfig::preset(&name).ok_or_else(|| {
                format!(
                    "{field}.preset: unknown preset {}; one of {}",
                    clip(&format!("{name:?}")),
                    PRESETS.join(", ")
                )
            })?,
            Some(other) => {
                return Err(format!(
                    "{field}.preset: must be a string ({}), got {}",
                    PRESETS.join(", "),
                    clip(&other.to_string())
                ));
            }
        };
        if let Some(n) = episodes
            && n > Self::MAX_EVAL_EPISODES as u64
        {
            return Err(format!(
                "{field}.eval_episodes: must be 0..={}, got {n}",
                Self::MAX_EVAL_EPISODES
            ));
        }
        let mut known = match serde_json::to_value(TrainConfig::default()) {
            Ok(Value::Object(m)) => m,
            _ => Map::new(),
        };
        for k in TASK_KEYS {
            known.insert(k.to_string(), Value::Null);
        }
        check_keys(field, &map, &known)?;
        // The preset's values under the given ones.
        let mut merged = serde_json::to_value(&base).map_err(|e| format!("{field}: {e}"))?;
        overlay(&mut merged, Value::Object(map.clone()));
        let config: TrainConfig = match serde_json::from_value(merged) {
            Ok(c) => c,
            Err(e) => return Err(locate(field, &map, &e)),
        };
        config.validate().map_err(|e| format!("{field}.{e}"))?;
        Ok((config, episodes.map(|n| n as usize), seed))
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

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        TrainConfig::from_task_json(text, "train.config_json").unwrap_err()
    }

    #[test]
    fn a_task_config_takes_the_task_keys_and_defaults() {
        let (c, n, s) =
            TrainConfig::from_task_json(r#"{"episodes_per_epoch": 3, "eval_episodes": 5, "eval_seed": 9}"#, "f")
                .unwrap();
        assert_eq!(c.episodes_per_epoch, 3);
        assert_eq!((n, s), (Some(5), Some(9)));
        assert_eq!(
            TrainConfig::from_task_json(" ", "f").unwrap(),
            (TrainConfig::default(), None, None)
        );
        let (c, _, _) =
            TrainConfig::from_task_json(r#"{"targets": {"max_epochs": 5}, "net": {"hidden": [4]}}"#, "f").unwrap();
        assert_eq!((c.targets.max_epochs, c.targets.eval_episodes), (5, 120));
        assert_eq!(c.net.hidden, vec![4]);
    }

    /// Issue 13: the defaults are what meets the targets; the paper's
    /// settings are the `paper` preset, which the given keys refine.
    #[test]
    fn the_paper_is_a_preset_and_the_defaults_learn() {
        let d = TrainConfig::default();
        assert_eq!(
            (d.optimizer.kind, d.optimizer.learning_rate),
            (OptimizerKind::Adam, 1e-3)
        );
        assert_eq!(d.net.hidden, vec![64, 64]);
        let (p, _, _) = TrainConfig::from_task_json(r#"{"preset": "paper"}"#, "f").unwrap();
        assert_eq!(p, TrainConfig::paper());
        assert_eq!(
            (p.optimizer.kind, p.optimizer.learning_rate),
            (OptimizerKind::Sgd, 1e-4)
        );
        assert_eq!(p.net.hidden, vec![10, 10]);
        // A key refines the preset, nested ones too.
        let (p, _, _) =
            TrainConfig::from_task_json(r#"{"preset": "paper", "optimizer": {"learning_rate": 0.01}}"#, "f").unwrap();
        assert_eq!(
            (p.optimizer.kind, p.optimizer.learning_rate),
            (OptimizerKind::Sgd, 0.01)
        );
        assert_eq!(p.optimizer.momentum, 0.9);
        assert!(err(r#"{"preset": "fast"}"#).starts_with("train.config_json.preset: unknown preset"));
        assert!(err(r#"{"preset": 1}"#).starts_with("train.config_json.preset: must be a string"));
    }

    /// Issue 11: every count is bounded and every error names its key.
    #[test]
    fn a_task_config_is_checked_whole_and_errors_name_the_key() {
        let cases = [
            (
                r#"{"eval_episodes": 1000000000, "episodes_per_epoch": 1}"#,
                "train.config_json.eval_episodes: ",
            ),
            (r#"{"eval_episodes": -1}"#, "train.config_json.eval_episodes: "),
            (r#"{"eval_seed": "x"}"#, "train.config_json.eval_seed: "),
            (r#"{"nope": 1}"#, "train.config_json.nope: unknown key"),
            (
                r#"{"targets": {"nope": 1}}"#,
                "train.config_json.targets.nope: unknown key",
            ),
            (r#"{"goal": [1e308, 0, 0]}"#, "train.config_json.goal: "),
            (r#"{"goal": [0.3, 0, 0]}"#, "train.config_json.goal: "),
            (r#"{"goal": [0, 0, 4]}"#, "train.config_json.goal: "),
            (r#"{"goal": [0, 0]}"#, "train.config_json.goal: "),
            (r#"{"start_margin": 1}"#, "train.config_json.start_margin: "),
            (r#"{"start_margin": 0.25}"#, "train.config_json.start_margin: "),
            (
                r#"{"episodes_per_epoch": 1001}"#,
                "train.config_json.episodes_per_epoch: ",
            ),
            (r#"{"replay_capacity": 200001}"#, "train.config_json.replay_capacity: "),
            (r#"{"batch_size": 4097}"#, "train.config_json.batch_size: "),
            (r#"{"batch_size": "many"}"#, "train.config_json.batch_size: "),
            (r#"{"warmup": 30000}"#, "train.config_json.warmup: "),
            (r#"{"updates_per_step": 101}"#, "train.config_json.updates_per_step: "),
            (r#"{"target_update": 1000001}"#, "train.config_json.target_update: "),
            (
                r#"{"epsilon_decay_epochs": 10001}"#,
                "train.config_json.epsilon_decay_epochs: ",
            ),
            (r#"{"net": {"hidden": [257]}}"#, "train.config_json.net.hidden: "),
            (
                r#"{"net": {"hidden": [1,1,1,1,1,1,1,1,1]}}"#,
                "train.config_json.net.hidden: ",
            ),
            (
                r#"{"targets": {"max_epochs": 10001}}"#,
                "train.config_json.targets.max_epochs: ",
            ),
            (
                r#"{"targets": {"eval_episodes": 10001}}"#,
                "train.config_json.targets.eval_episodes: ",
            ),
            (
                r#"{"targets": {"screen_episodes": 10001}}"#,
                "train.config_json.targets.screen_episodes: ",
            ),
            (
                r#"{"targets": {"screen_episodes": 1.5}}"#,
                "train.config_json.targets.screen_episodes: ",
            ),
            (
                r#"{"optimizer": {"kind": "rmsprop"}}"#,
                "train.config_json.optimizer.kind: ",
            ),
            ("[1]", "train.config_json: must be a JSON object"),
            ("{", "train.config_json: not valid JSON"),
        ];
        for (text, want) in cases {
            let e = err(text);
            assert!(e.starts_with(want), "{text}: {e}");
        }
        let big = format!("{{\"x\": \"{}\"}}", "a".repeat(TrainConfig::MAX_TASK_JSON_BYTES));
        assert!(err(&big).starts_with("train.config_json: at most 65536 bytes"));
        // A long unknown key is echoed clipped.
        let e = err(&format!("{{\"{}\": 1}}", "k".repeat(10_000)));
        assert!(e.len() < 1_000, "{}", e.len());
        // The bounds themselves are accepted.
        let ok = r#"{"eval_episodes": 10000, "episodes_per_epoch": 1000, "replay_capacity": 200000,
            "batch_size": 4096, "net": {"hidden": [256, 256, 256, 256, 256, 256, 256, 256]},
            "goal": [0.25, -0.25, 3.14159], "start_margin": 0.2, "targets": {"max_epochs": 10000}}"#;
        TrainConfig::from_task_json(ok, "f").unwrap();
    }
}
