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
use super::DdpgMetrics;
use super::env::{ACTIONS, Actor, OBS, OBS_POSE_ONLY};
use super::train::act;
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
    /// Input (17; 12 in files of the first observation), hidden...,
    /// output (2).
    pub layer_sizes: Vec<usize>,
    /// "relu" on the hidden layers; the output goes through `tanh`.
    pub activation: String,
    pub output: String,
    /// `env::observe`'s inputs the actor reads, in order (the first 12
    /// of them in files of the first observation).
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
    "gap/0.1",
    "contact_normal_in_body_x",
    "contact_normal_in_body_y",
    "closest_point_in_body_x/0.1",
    "closest_point_in_body_y/0.1",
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
        // An actor of the first observation reads its first 12 entries
        // (`Mlp::forward` ignores the rest), so it acts as it was trained.
        if !(mlp.inputs() == OBS || mlp.inputs() == OBS_POSE_ONLY) || mlp.outputs() != ACTIONS {
            return Err(LearnError::Network(format!(
                "the actor maps {} inputs to {} outputs; this build's observation has {OBS} (or the first \
                 version's {OBS_POSE_ONLY}) and its action {ACTIONS}",
                mlp.inputs(),
                mlp.outputs()
            )));
        }
        let names: Vec<&str> = self.actor.observation.iter().map(String::as_str).collect();
        if names != OBSERVATION[..mlp.inputs()] {
            return Err(LearnError::Network(format!(
                "the actor reads the observation {names:?}; this build's first {} entries are {:?}",
                mlp.inputs(),
                &OBSERVATION[..mlp.inputs()]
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

#[cfg(test)]
mod tests {
    use super::super::DdpgMetrics;
    use super::*;
    use rand::SeedableRng;

    fn file(inputs: usize, names: usize) -> DdpgModelFile {
        let object = Object::builtin("L").unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let actor = Mlp::init(&[inputs, 8, ACTIONS], &mut rng);
        let metrics = DdpgMetrics {
            epochs: 0,
            episodes: 0,
            env_steps: 0,
            updates: 0,
            progress: Default::default(),
            wall_s: 0.0,
            final_eval: None,
            per_epoch: Vec::new(),
        };
        let mut m = DdpgModelFile::new(
            super::super::super::model::ObjectMeta::of(&object),
            ExecConfig::default(),
            DdpgConfig::default(),
            1,
            metrics,
            &actor,
        );
        m.actor.observation.truncate(names);
        m
    }

    #[test]
    fn an_actor_of_the_first_observation_loads_and_reads_only_its_twelve_entries() {
        let text = serde_json::to_string(&file(OBS_POSE_ONLY, OBS_POSE_ONLY)).unwrap();
        let m = DdpgModelFile::parse(&text, "old.json").unwrap();
        let p = DdpgPolicy::from_model(m, &Object::builtin("L").unwrap()).unwrap();
        let mut obs = [0.3f32; OBS];
        let a = p.action(&obs);
        // The contact entries are not its inputs ...
        obs[OBS_POSE_ONLY..].fill(-0.7);
        assert_eq!(p.action(&obs), a);
        // ... the pose error is.
        obs[0] = -0.3;
        assert_ne!(p.action(&obs), a);
        // This build's actors read all 17.
        let text = serde_json::to_string(&file(OBS, OBS)).unwrap();
        DdpgModelFile::parse(&text, "new.json").unwrap();
    }

    #[test]
    fn an_actor_whose_observation_names_disagree_is_refused_saying_so() {
        let text = serde_json::to_string(&file(OBS, OBS_POSE_ONLY)).unwrap();
        let e = DdpgModelFile::parse(&text, "x.json").unwrap_err().to_string();
        assert!(e.contains("reads the observation") && e.contains("gap/0.1"), "{e}");
        let text = serde_json::to_string(&file(9, 9)).unwrap();
        let e = DdpgModelFile::parse(&text, "x.json").unwrap_err().to_string();
        assert!(e.contains("maps 9 inputs"), "{e}");
    }
}
