//! DDPG-HER model files and the policy they hold.
//!
//! A model file is one JSON document ([`DdpgModelFile`]), like the DQN's
//! but of its own format (`switchpush-ddpg-her-model`): the object it was
//! trained for, the executor settings (simulator, thresholds, pusher
//! speed), every hyperparameter, the seed, the training metrics, the
//! actor's layer sizes and the observation it reads, and the actor's
//! weights as hex of little-endian f32 bytes with their sha256. The critic
//! is not kept: acting needs only the actor.

use super::super::LearnError;
use super::super::model::{ObjectMeta, check_header, checked_weights, sha256_hex, write_atomic};
use super::super::net::Mlp;
use super::DdpgConfig;
use super::env::{ACTIONS, Actor, OBS};
use super::train::{DdpgMetrics, act};
use crate::executor::ExecConfig;
use crate::object::Object;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The `format` field of a DDPG-HER model file.
pub const DDPG_MODEL_FORMAT: &str = "switchpush-ddpg-her-model";
/// The version this build writes and reads.
pub const DDPG_MODEL_VERSION: u32 = 1;

/// The actor as a model file records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorMeta {
    /// Input (12), hidden..., output (2).
    pub layer_sizes: Vec<usize>,
    /// "relu" on the hidden layers; the output goes through `tanh`.
    pub activation: String,
    pub output: String,
    /// `env::observe`'s inputs, in order.
    pub observation: Vec<String>,
    /// The action is a displacement of the pusher along {B}'s axes of at
    /// most this (m) each.
    pub max_step: f64,
}

/// Names of the observation's entries (`env::observe`).
pub const OBSERVATION: [&str; OBS] = [
    "goal_frame_dx/sx",
    "goal_frame_dy/sy",
    "sin(dtheta)",
    "cos(dtheta)",
    "goal_in_body_x/sx",
    "goal_in_body_y/sy",
    "pusher_in_body_x/0.1",
    "pusher_in_body_y/0.1",
    "object_x/sx",
    "object_y/sy",
    "sin(theta)",
    "cos(theta)",
];

/// A DDPG-HER model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DdpgModelFile {
    pub format: String,
    pub version: u32,
    /// Always "ddpg-her".
    pub method: String,
    pub object: ObjectMeta,
    pub exec: ExecConfig,
    pub config: DdpgConfig,
    pub seed: u64,
    pub metrics: DdpgMetrics,
    pub actor: ActorMeta,
    /// Hex of the little-endian f32 weight bytes of the actor.
    pub weights: String,
    pub weights_sha256: String,
}

fn io(path: &Path, e: impl std::fmt::Display) -> LearnError {
    LearnError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

impl DdpgModelFile {
    pub(crate) fn new(
        object: ObjectMeta,
        exec: ExecConfig,
        config: DdpgConfig,
        seed: u64,
        metrics: DdpgMetrics,
        actor: &Mlp,
    ) -> DdpgModelFile {
        let bytes = actor.to_bytes();
        DdpgModelFile {
            format: DDPG_MODEL_FORMAT.into(),
            version: DDPG_MODEL_VERSION,
            method: "ddpg-her".into(),
            object,
            exec,
            actor: ActorMeta {
                layer_sizes: actor.sizes(),
                activation: "relu".into(),
                output: "tanh".into(),
                observation: OBSERVATION.iter().map(|s| s.to_string()).collect(),
                max_step: config.max_step,
            },
            config,
            seed,
            metrics,
            weights: hex::encode(&bytes),
            weights_sha256: sha256_hex(&bytes),
        }
    }

    pub fn save(&self, path: &Path) -> Result<(), LearnError> {
        let text = serde_json::to_string_pretty(self).map_err(|e| io(path, e))?;
        write_atomic(path, text.as_bytes())
    }

    pub fn load(path: &Path) -> Result<DdpgModelFile, LearnError> {
        let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Whether `text` is a DDPG-HER model file (by its `format`), without
    /// checking the rest.
    pub fn is_one(text: &str) -> bool {
        #[derive(Deserialize)]
        struct Header {
            format: Option<String>,
        }
        serde_json::from_str::<Header>(text).is_ok_and(|h| h.format.as_deref() == Some(DDPG_MODEL_FORMAT))
    }

    /// Reads a model file from text, checking its format, version, weights
    /// and network shape; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<DdpgModelFile, LearnError> {
        let format = |message: String| LearnError::Format {
            path: origin.to_string(),
            what: "DDPG-HER model file",
            message,
        };
        check_header(
            text,
            origin,
            "DDPG-HER model file",
            DDPG_MODEL_FORMAT,
            DDPG_MODEL_VERSION,
        )?;
        let m: DdpgModelFile = serde_json::from_str(text).map_err(|e| format(e.to_string()))?;
        m.config.validate()?;
        m.exec.validate()?;
        m.network(origin)?;
        Ok(m)
    }

    /// The actor (weights checked against their sha256 and the shape).
    pub fn network(&self, origin: &str) -> Result<Mlp, LearnError> {
        let bytes = checked_weights(&self.weights, &self.weights_sha256, origin, "DDPG-HER model file")?;
        let mlp = Mlp::from_bytes(&self.actor.layer_sizes, &bytes)?;
        if mlp.inputs() != OBS || mlp.outputs() != ACTIONS {
            return Err(LearnError::Network(format!(
                "the actor maps {} inputs to {} outputs; this build's observation has {OBS} and its action {ACTIONS}",
                mlp.inputs(),
                mlp.outputs()
            )));
        }
        Ok(mlp)
    }
}

/// The deterministic DDPG-HER policy: `a = tanh(actor(observation))`.
#[derive(Debug, Clone)]
pub struct DdpgPolicy {
    actor: Mlp,
    config: DdpgConfig,
    model: Option<Box<DdpgModelFile>>,
}

impl DdpgPolicy {
    /// Loads a model file for `object` (a model of another object is an
    /// error naming the difference).
    pub fn load(path: &Path, object: &Object) -> Result<DdpgPolicy, LearnError> {
        let m = DdpgModelFile::load(path)?;
        DdpgPolicy::from_model(m, object)
    }

    pub fn from_model(model: DdpgModelFile, object: &Object) -> Result<DdpgPolicy, LearnError> {
        model.object.check(object)?;
        let actor = model.network("model")?;
        Ok(DdpgPolicy {
            actor,
            config: model.config.clone(),
            model: Some(Box::new(model)),
        })
    }

    pub(crate) fn from_parts(actor: Mlp, config: DdpgConfig) -> DdpgPolicy {
        DdpgPolicy {
            actor,
            config,
            model: None,
        }
    }

    /// The settings it was trained with (its episode length and step bound
    /// are the ones it runs with).
    pub fn config(&self) -> &DdpgConfig {
        &self.config
    }

    pub fn model(&self) -> Option<&DdpgModelFile> {
        self.model.as_deref()
    }

    pub fn network(&self) -> &Mlp {
        &self.actor
    }

    /// The action for an observation.
    pub fn action(&self, obs: &[f32; OBS]) -> [f32; ACTIONS] {
        act(&self.actor, obs)
    }
}

impl Actor for DdpgPolicy {
    fn act(&mut self, obs: &[f32; OBS]) -> [f32; ACTIONS] {
        self.action(obs)
    }
}
