//! A training task's typed configuration ([`TrainConfig`], the proto's
//! `TrainConfig` message) mapped onto switchpush-core's: written as the
//! configuration JSON `TrainSpec.config_json` has always taken, then
//! parsed and checked by the same [`core::TrainConfig::from_task_json`],
//! so the typed and the legacy forms accept exactly the same
//! configurations, with core's bounds.
//!
//! [`core::TrainConfig::from_task_json`]: switchpush_core::learn::TrainConfig::from_task_json

use crate::error::ApiError;
use crate::types::{Optimizer, Pose, TrainConfig};
use serde_json::{Map, Value};
use switchpush_core::learn::TrainConfig as CoreConfig;
use tonic::Code;

/// Sets `key` to `v` when given.
fn put(m: &mut Map<String, Value>, key: &str, v: Option<impl Into<Value>>) {
    if let Some(v) = v {
        m.insert(key.to_string(), v.into());
    }
}

/// Sets `key` to a finite `v` when given; a non-finite one is an error of
/// `{prefix}.{key}` (JSON has no NaN).
fn put_f64(m: &mut Map<String, Value>, prefix: &str, key: &str, v: Option<f64>) -> Result<(), ApiError> {
    if let Some(v) = v {
        if !v.is_finite() {
            return Err(ApiError::invalid(
                format!("{prefix}.{key}"),
                format!("must be finite, got {v}"),
            ));
        }
        m.insert(key.to_string(), v.into());
    }
    Ok(())
}

/// A pose as core's `[x, y, theta]`, each finite.
fn put_pose(m: &mut Map<String, Value>, prefix: &str, key: &str, v: Option<Pose>) -> Result<(), ApiError> {
    if let Some(p) = v {
        for (k, x) in [("x", p.x), ("y", p.y), ("theta", p.theta)] {
            if !x.is_finite() {
                return Err(ApiError::invalid(
                    format!("{prefix}.{key}.{k}"),
                    format!("must be finite, got {x}"),
                ));
            }
        }
        m.insert(
            key.to_string(),
            Value::Array(vec![p.x.into(), p.y.into(), p.theta.into()]),
        );
    }
    Ok(())
}

impl TrainConfig {
    /// The configuration JSON this stands for (`TrainSpec.config_json`'s
    /// keys; only the fields given), errors naming `{prefix}.{field}`.
    pub fn to_task_json(&self, prefix: &str) -> Result<Value, ApiError> {
        let mut m = Map::new();
        if let Some(n) = &self.net {
            m.insert("net".into(), serde_json::json!({ "hidden": n.hidden }));
        }
        if let Some(o) = &self.optimizer {
            let p = format!("{prefix}.optimizer");
            let mut om = Map::new();
            match o.kind {
                Optimizer::Unspecified => {}
                Optimizer::Sgd => put(&mut om, "kind", Some("sgd")),
                Optimizer::Adam => put(&mut om, "kind", Some("adam")),
            }
            for (k, v) in [
                ("learning_rate", o.learning_rate),
                ("momentum", o.momentum),
                ("dampening", o.dampening),
                ("weight_decay", o.weight_decay),
                ("adam_beta1", o.adam_beta1),
                ("adam_beta2", o.adam_beta2),
                ("adam_epsilon", o.adam_epsilon),
            ] {
                put_f64(&mut om, &p, k, v)?;
            }
            m.insert("optimizer".into(), Value::Object(om));
        }
        for (k, v) in [
            ("gamma", self.gamma),
            ("alpha", self.alpha),
            ("epsilon_start", self.epsilon_start),
            ("epsilon_end", self.epsilon_end),
            ("huber_delta", self.huber_delta),
            ("start_margin", self.start_margin),
        ] {
            put_f64(&mut m, prefix, k, v)?;
        }
        for (k, v) in [
            ("epsilon_decay_epochs", self.epsilon_decay_epochs),
            ("episodes_per_epoch", self.episodes_per_epoch),
            ("replay_capacity", self.replay_capacity),
            ("batch_size", self.batch_size),
            ("warmup", self.warmup),
            ("updates_per_step", self.updates_per_step),
            ("target_update", self.target_update),
            ("eval_episodes", self.eval_episodes),
        ] {
            put(&mut m, k, v);
        }
        put(&mut m, "double_q", self.double_q);
        put(&mut m, "preset", self.preset.clone());
        put(&mut m, "eval_seed", self.eval_seed);
        put_pose(&mut m, prefix, "goal", self.goal)?;
        put_pose(&mut m, prefix, "state_scale", self.state_scale)?;
        if let Some(t) = &self.targets {
            let p = format!("{prefix}.targets");
            let mut tm = Map::new();
            for (k, v) in [
                ("train_success", t.train_success),
                ("eval_success", t.eval_success),
                ("stop_success", t.stop_success),
            ] {
                put_f64(&mut tm, &p, k, v)?;
            }
            for (k, v) in [
                ("screen_episodes", t.screen_episodes),
                ("eval_episodes", t.eval_episodes),
                ("max_epochs", t.max_epochs),
                ("confirm_episodes", t.confirm_episodes),
            ] {
                put(&mut tm, k, v);
            }
            put(&mut tm, "eval_seed_offset", t.eval_seed_offset);
            m.insert("targets".into(), Value::Object(tm));
        }
        Ok(Value::Object(m))
    }
}

/// A training task's configuration, checked whole by the parser the worker
/// runs ([`CoreConfig::from_task_json`]: keys, types, every bound), given
/// as `config` (typed, errors naming `{prefix}.config.<field>`) or
/// `config_json` (legacy, `{prefix}.config_json.<key>`), not both. Returns
/// the configuration JSON that runs (what the stored spec's `config_json`
/// says).
pub fn checked_config_json(prefix: &str, config: Option<&TrainConfig>, config_json: &str) -> Result<String, ApiError> {
    let (text, field) = match config {
        Some(_) if !config_json.trim().is_empty() => {
            return Err(ApiError::invalid(
                format!("{prefix}.config"),
                "give config or config_json, not both",
            ));
        }
        Some(c) => {
            let field = format!("{prefix}.config");
            (c.to_task_json(&field)?.to_string(), field)
        }
        None => (config_json.to_string(), format!("{prefix}.config_json")),
    };
    CoreConfig::from_task_json(&text, &field).map_err(|e| ApiError::from_prefixed(Code::InvalidArgument, "", &e))?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{NetConfig, OptimizerConfig, TrainTargets};
    use switchpush_core::learn::OptimizerKind;

    /// Every typed field, set to a value other than its default.
    fn every_field() -> TrainConfig {
        TrainConfig {
            net: Some(NetConfig { hidden: vec![16, 8, 4] }),
            optimizer: Some(OptimizerConfig {
                kind: Optimizer::Adam,
                learning_rate: Some(2e-3),
                momentum: Some(0.5),
                dampening: Some(0.25),
                weight_decay: Some(1e-4),
                adam_beta1: Some(0.8),
                adam_beta2: Some(0.99),
                adam_epsilon: Some(1e-6),
            }),
            gamma: Some(0.8),
            alpha: Some(0.7),
            epsilon_start: Some(0.6),
            epsilon_end: Some(0.05),
            epsilon_decay_epochs: Some(12),
            episodes_per_epoch: Some(3),
            replay_capacity: Some(5000),
            batch_size: Some(16),
            warmup: Some(20),
            updates_per_step: Some(2),
            target_update: Some(50),
            double_q: Some(false),
            huber_delta: Some(0.5),
            goal: Some(Pose {
                x: 0.05,
                y: -0.1,
                theta: 1.0,
            }),
            start_margin: Some(0.02),
            state_scale: Some(Pose {
                x: 0.2,
                y: 0.3,
                theta: 2.0,
            }),
            targets: Some(TrainTargets {
                train_success: Some(0.6),
                eval_success: Some(0.9),
                stop_success: Some(0.92),
                screen_episodes: Some(10),
                eval_episodes: Some(40),
                max_epochs: Some(77),
                eval_seed_offset: Some(99),
                confirm_episodes: Some(60),
            }),
            eval_episodes: Some(5),
            eval_seed: Some(11),
            preset: Some("paper".into()),
        }
    }

    /// Issue 13: the typed configuration names a preset; what it leaves
    /// out takes the preset's values.
    #[test]
    fn a_typed_preset_reaches_cores_config() {
        let typed = TrainConfig {
            preset: Some("paper".into()),
            episodes_per_epoch: Some(4),
            ..TrainConfig::default()
        };
        let text = typed.to_task_json("train.config").unwrap().to_string();
        let (c, _, _) = CoreConfig::from_task_json(&text, "train.config").unwrap();
        assert_eq!(
            c,
            CoreConfig {
                episodes_per_epoch: 4,
                ..CoreConfig::paper()
            }
        );
        let (d, _, _) = CoreConfig::from_task_json("{}", "train.config").unwrap();
        assert_eq!(d, CoreConfig::default());
    }

    /// Issue 11, finding 6: every field of the typed configuration reaches
    /// core's `TrainConfig` (through the same parser as `config_json`).
    #[test]
    fn every_typed_field_reaches_cores_config() {
        let text = every_field().to_task_json("train.config").unwrap().to_string();
        let (c, eval_episodes, eval_seed) = CoreConfig::from_task_json(&text, "train.config").unwrap();
        assert_eq!(c.net.hidden, vec![16, 8, 4]);
        let o = c.optimizer;
        assert_eq!(o.kind, OptimizerKind::Adam);
        assert_eq!(
            [
                o.learning_rate,
                o.momentum,
                o.dampening,
                o.weight_decay,
                o.adam_beta1,
                o.adam_beta2,
                o.adam_epsilon
            ],
            [2e-3, 0.5, 0.25, 1e-4, 0.8, 0.99, 1e-6]
        );
        assert_eq!(
            [c.gamma, c.alpha, c.epsilon_start, c.epsilon_end],
            [0.8, 0.7, 0.6, 0.05]
        );
        assert_eq!(
            [
                c.epsilon_decay_epochs,
                c.episodes_per_epoch,
                c.replay_capacity,
                c.batch_size,
                c.warmup,
                c.updates_per_step,
                c.target_update
            ],
            [12, 3, 5000, 16, 20, 2, 50]
        );
        assert!(!c.double_q);
        assert_eq!((c.huber_delta, c.start_margin), (0.5, 0.02));
        assert_eq!(c.goal, [0.05, -0.1, 1.0]);
        assert_eq!(c.state_scale, Some([0.2, 0.3, 2.0]));
        let t = c.targets;
        assert_eq!([t.train_success, t.eval_success, t.stop_success], [0.6, 0.9, 0.92]);
        assert_eq!((t.screen_episodes, t.eval_episodes, t.max_epochs), (10, 40, 77));
        assert_eq!((t.eval_seed_offset, t.confirm_episodes), (99, 60));
        assert_eq!((eval_episodes, eval_seed), (Some(5), Some(11)));
        // Nothing given: every default, as an empty config_json.
        let empty = TrainConfig::default().to_task_json("train.config").unwrap().to_string();
        assert_eq!(
            CoreConfig::from_task_json(&empty, "f").unwrap(),
            CoreConfig::from_task_json("", "f").unwrap()
        );
        assert_eq!(
            checked_config_json("train", Some(&every_field()), "").unwrap(),
            text,
            "the stored config_json is the typed config's"
        );
    }

    /// Core's bounds apply to the typed form, naming `train.config.<field>`;
    /// giving both forms is refused.
    #[test]
    fn typed_configs_are_bounded_by_core_and_errors_name_the_field() {
        let field = |c: TrainConfig| checked_config_json("train", Some(&c), "").unwrap_err().field;
        fn with(f: impl FnOnce(&mut TrainConfig)) -> TrainConfig {
            let mut c = TrainConfig::default();
            f(&mut c);
            c
        }
        assert_eq!(field(with(|c| c.batch_size = Some(5000))), "train.config.batch_size");
        assert_eq!(
            field(with(|c| c.eval_episodes = Some(20_000))),
            "train.config.eval_episodes"
        );
        assert_eq!(field(with(|c| c.gamma = Some(f64::NAN))), "train.config.gamma");
        assert_eq!(
            field(with(|c| c.start_margin = Some(0.25))),
            "train.config.start_margin"
        );
        let far = Pose {
            x: 0.3,
            y: 0.0,
            theta: 0.0,
        };
        assert_eq!(field(with(|c| c.goal = Some(far))), "train.config.goal");
        let inf = Pose {
            x: 0.0,
            y: f64::INFINITY,
            theta: 0.0,
        };
        assert_eq!(field(with(|c| c.state_scale = Some(inf))), "train.config.state_scale.y");
        assert_eq!(
            field(with(|c| { c.net = Some(NetConfig { hidden: vec![300] }) })),
            "train.config.net.hidden"
        );
        assert_eq!(
            field(with(|c| {
                c.targets = Some(TrainTargets {
                    max_epochs: Some(0),
                    ..Default::default()
                })
            })),
            "train.config.targets.max_epochs"
        );
        assert_eq!(
            field(with(|c| {
                c.targets = Some(TrainTargets {
                    confirm_episodes: Some(10_001),
                    ..Default::default()
                })
            })),
            "train.config.targets.confirm_episodes"
        );
        assert_eq!(
            field(with(|c| {
                c.optimizer = Some(OptimizerConfig {
                    learning_rate: Some(20.0),
                    ..Default::default()
                })
            })),
            "train.config.optimizer.learning_rate"
        );
        let both = checked_config_json("train", Some(&TrainConfig::default()), "{}").unwrap_err();
        assert_eq!(both.field, "train.config");
        // The legacy form keeps its field names and its text.
        let e = checked_config_json("train", None, r#"{"batch_size": 5000}"#).unwrap_err();
        assert_eq!(e.field, "train.config_json.batch_size");
        assert_eq!(
            checked_config_json("train", None, r#"{"warmup": 3}"#).unwrap(),
            r#"{"warmup": 3}"#
        );
    }
}
