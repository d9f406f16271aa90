//! DQN checkpoints: everything a resumed run needs to continue bit for
//! bit (the online network and its optimizer state, the target network,
//! the replay buffer, the RNG, the counters, the metrics and the best
//! network so far). A checkpoint file's first line is
//! `switchpush-dqn-checkpoint <sha256 of the rest>`, the rest one JSON
//! document ([`CheckpointBody`]).

use super::model::{ObjectMeta, RngState, checked_checkpoint, checkpoint_bytes, write_atomic};
use super::net::Mlp;
use super::replay::ReplayBuffer;
use super::train::make_optimizer;
use super::{EpochMetrics, LearnError, Progress, TrainConfig, Trainer};
use crate::executor::ExecConfig;
use crate::object::Object;
use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The first word of a checkpoint file.
pub const CHECKPOINT_FORMAT: &str = "switchpush-dqn-checkpoint";
/// The checkpoint version this build writes and reads.
/// Version 2 added the next-state feasibility mask to replay records;
/// version 1 checkpoints are read with every point feasible.
pub const CHECKPOINT_VERSION: u32 = 2;

fn net_err(what: &str, e: impl std::fmt::Debug) -> LearnError {
    LearnError::Network(format!("{what}: {e:?}"))
}

#[derive(Serialize, Deserialize)]
struct CheckpointBody {
    format: String,
    version: u32,
    object: ObjectMeta,
    exec: ExecConfig,
    config: TrainConfig,
    seed: u64,
    epoch: usize,
    updates: u64,
    env_steps: u64,
    episodes: u64,
    rng: RngState,
    layer_sizes: Vec<usize>,
    /// burnpack bytes (hex) of the online network, parameter ids included.
    online: String,
    /// burnpack bytes (hex) of the optimizer state.
    optimizer: String,
    /// Little-endian f32 weights (hex) of the target network.
    target: String,
    replay_capacity: usize,
    replay_next: usize,
    replay: String,
    metrics: Vec<EpochMetrics>,
    progress: Progress,
    /// Little-endian f32 weights (hex) of the best network so far, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    best: Option<String>,
}

impl Trainer {
    /// Writes everything a resumed run needs to `path` (atomically): the
    /// first line is `switchpush-dqn-checkpoint <sha256 of the rest>`, the
    /// rest one JSON document.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), LearnError> {
        let online = self
            .online()
            .clone()
            .into_record()
            .into_bytes()
            .map_err(|e| net_err("saving the online network", e))?;
        let optimizer = self
            .optim
            .into_bytes()
            .map_err(|e| net_err("saving the optimizer", e))?;
        let body = CheckpointBody {
            format: CHECKPOINT_FORMAT.into(),
            version: CHECKPOINT_VERSION,
            object: ObjectMeta::of(self.exec.object()),
            exec: *self.exec.config(),
            config: self.config.clone(),
            seed: self.seed,
            epoch: self.epoch,
            updates: self.updates,
            env_steps: self.env_steps,
            episodes: self.episodes,
            rng: RngState::of(&self.rng),
            layer_sizes: self.target.sizes(),
            online: hex::encode(&online[..]),
            optimizer: hex::encode(&optimizer[..]),
            target: hex::encode(self.target.to_bytes()),
            replay_capacity: self.replay.capacity(),
            replay_next: self.replay.next_slot(),
            replay: hex::encode(self.replay.to_bytes()),
            metrics: self.metrics.clone(),
            progress: self.progress,
            best: self.best.as_ref().map(|b| hex::encode(b.to_bytes())),
        };
        let json = serde_json::to_string(&body).map_err(|e| net_err("serialising the checkpoint", e))?;
        write_atomic(path, &checkpoint_bytes(CHECKPOINT_FORMAT, json.as_bytes()))
    }

    /// Continues a run from a checkpoint written by [`save_checkpoint`](Self::save_checkpoint)
    /// for `object` (another object or push-point set is an error).
    pub fn resume(path: &Path, object: Object) -> Result<Trainer, LearnError> {
        let origin = path.display().to_string();
        let fmt = |message: String| LearnError::Format {
            path: origin.clone(),
            what: "checkpoint",
            message,
        };
        let data = std::fs::read(path).map_err(|e| LearnError::Io {
            path: origin.clone(),
            message: e.to_string(),
        })?;
        let json = checked_checkpoint(&data, CHECKPOINT_FORMAT, &origin, "checkpoint")?;
        let b: CheckpointBody = serde_json::from_slice(json).map_err(|e| fmt(e.to_string()))?;
        if b.format != CHECKPOINT_FORMAT {
            return Err(fmt(format!("format is {:?}", b.format)));
        }
        if !(1..=CHECKPOINT_VERSION).contains(&b.version) {
            return Err(LearnError::Version {
                path: origin,
                what: "checkpoint",
                found: b.version,
                supported: CHECKPOINT_VERSION,
            });
        }
        b.object.check(&object)?;
        let mut t = Trainer::new(object, b.exec, b.config, b.seed)?;
        let unhex = |field: &str, s: &str| hex::decode(s).map_err(|e| fmt(format!("{field}: {e}")));
        if b.layer_sizes != t.target.sizes() {
            return Err(fmt(format!(
                "layer sizes {:?} do not match the configuration's {:?}",
                b.layer_sizes,
                t.target.sizes()
            )));
        }
        let skeleton = t.online.take().expect("fresh network");
        let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(unhex("online", &b.online)?))
            .map_err(|e| fmt(format!("online: {e}")))?;
        t.online = Some(
            skeleton
                .try_load_record(record)
                .map_err(|e| fmt(format!("online: {e}")))?,
        );
        t.optim = make_optimizer(&t.config.optimizer)
            .from_bytes(Bytes::from_bytes_vec(unhex("optimizer", &b.optimizer)?))
            .map_err(|e| fmt(format!("optimizer: {e}")))?;
        t.target = Mlp::from_bytes(&b.layer_sizes, &unhex("target", &b.target)?)?;
        t.best = match &b.best {
            Some(h) => Some(Mlp::from_bytes(&b.layer_sizes, &unhex("best", h)?)?),
            None => None,
        };
        t.acting = Mlp::from_burn(t.online())?;
        t.acting_fresh = true;
        let actions = t.exec.object().push_points().len();
        // Version 1 replay records have no next-state masks.
        let with_masks = b.version >= 2;
        t.replay = ReplayBuffer::from_bytes(
            b.replay_capacity,
            b.replay_next,
            &unhex("replay", &b.replay)?,
            actions,
            with_masks,
        )?;
        t.rng = b.rng.restore().map_err(fmt)?;
        t.epoch = b.epoch;
        t.updates = b.updates;
        t.env_steps = b.env_steps;
        t.episodes = b.episodes;
        if b.metrics.len() != b.epoch {
            return Err(fmt(format!("{} epoch metrics for {} epochs", b.metrics.len(), b.epoch)));
        }
        t.metrics = b.metrics;
        t.progress = b.progress;
        Ok(t)
    }
}
