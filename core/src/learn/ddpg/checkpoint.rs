//! DDPG-HER checkpoints: everything a run needs to go on exactly where it
//! stopped (the actor, the critic, their Adam states, the target networks,
//! TD3's second critic when there is one, the best actor so far and the
//! finalists, the HER buffer, the RNG, the counts and the
//! metrics), so that a resumed run ends as an uninterrupted one would.
//!
//! A checkpoint file is three parts: a first line
//! `switchpush-ddpg-her-checkpoint <sha256 of the rest>`, one line of JSON
//! ([`Body`]), and the HER buffer's bytes (`HerBuffer::to_bytes`, up to
//! about 50 MB at the default capacity: too large for hex in the JSON, as
//! the DQN's far smaller replay is kept).

use super::super::model::{ObjectMeta, RngState, checked_checkpoint, checkpoint_bytes, write_atomic};
use super::super::net::Mlp;
use super::super::{LearnError, Targets};
use super::DdpgConfig;
use super::her::HerBuffer;
use super::select::{FINALISTS, Finalist};
use super::train::{DdpgTrainer, adam};
use super::{DdpgEpochMetrics, DdpgProgress};
use crate::executor::ExecConfig;
use crate::object::Object;
use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The first word of a DDPG-HER checkpoint file.
pub const DDPG_CHECKPOINT_FORMAT: &str = "switchpush-ddpg-her-checkpoint";
/// The checkpoint version this build writes and reads.
pub const DDPG_CHECKPOINT_VERSION: u32 = 1;

/// The JSON line of a checkpoint.
#[derive(Serialize, Deserialize)]
struct Body {
    format: String,
    version: u32,
    object: ObjectMeta,
    exec: ExecConfig,
    config: DdpgConfig,
    targets: Targets,
    seed: u64,
    epoch: usize,
    updates: u64,
    env_steps: u64,
    episodes: u64,
    rng: RngState,
    /// burnpack bytes (hex) of the online actor and critic, parameter ids
    /// included (their optimizer states are keyed by them).
    actor: String,
    critic: String,
    /// burnpack bytes (hex) of the two Adam states.
    actor_opt: String,
    critic_opt: String,
    /// Little-endian f32 weights (hex) of the target networks.
    actor_target: String,
    critic_target: String,
    /// With `twin_critics`: the second critic (burnpack, hex), its Adam
    /// state and its target's weights. Absent otherwise, and in the
    /// checkpoints of builds before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    twin: Option<TwinBody>,
    /// The actor of the best held-out evaluation so far, if any.
    best: Option<String>,
    /// The finalists a run stopped at its cap chooses among, best first
    /// (none in the checkpoints of builds before them).
    #[serde(default)]
    finalists: Vec<FinalistBody>,
    metrics: Vec<DdpgEpochMetrics>,
    progress: DdpgProgress,
    /// Bytes of the HER buffer after the JSON line, and their sha256.
    replay_bytes: usize,
}

/// A checkpoint's finalist: its epoch, its held-out success, its weights
/// (hex of little-endian f32).
#[derive(Serialize, Deserialize)]
struct FinalistBody {
    epoch: usize,
    screen: f64,
    actor: String,
}

/// A checkpoint's second critic.
#[derive(Serialize, Deserialize)]
struct TwinBody {
    critic: String,
    opt: String,
    target: String,
}

fn net_err(what: &str, e: impl std::fmt::Display) -> LearnError {
    LearnError::Network(format!("{what}: {e}"))
}

impl DdpgTrainer {
    /// Writes the run's state to `path` (atomically: a crash while writing
    /// leaves the previous checkpoint). Call it between epochs.
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), LearnError> {
        let record = |net: &Option<super::super::net::QNet>, what: &str| -> Result<String, LearnError> {
            let net = net
                .as_ref()
                .ok_or_else(|| LearnError::Network(format!("the {what} is missing")))?;
            let bytes = net
                .clone()
                .into_record()
                .into_bytes()
                .map_err(|e| net_err(&format!("saving the {what}"), e))?;
            Ok(hex::encode(&bytes[..]))
        };
        let optimizer = |o: &burn::optim::ModuleOptimizer, what: &str| -> Result<String, LearnError> {
            let bytes = o.into_bytes().map_err(|e| net_err(&format!("saving the {what}"), e))?;
            Ok(hex::encode(&bytes[..]))
        };
        let twin = match &self.twin {
            Some(t) => Some(TwinBody {
                critic: record(&t.net, "second critic")?,
                opt: optimizer(&t.opt, "second critic's optimizer")?,
                target: hex::encode(t.target.to_bytes()),
            }),
            None => None,
        };
        let replay = self.buffer.to_bytes();
        let body = Body {
            format: DDPG_CHECKPOINT_FORMAT.into(),
            version: DDPG_CHECKPOINT_VERSION,
            object: ObjectMeta::of(self.exec.object()),
            exec: *self.exec.config(),
            config: self.config.clone(),
            targets: self.targets,
            seed: self.seed,
            epoch: self.epoch,
            updates: self.updates,
            env_steps: self.env_steps,
            episodes: self.episodes,
            rng: RngState::of(&self.rng),
            actor: record(&self.actor, "actor")?,
            critic: record(&self.critic, "critic")?,
            actor_opt: optimizer(&self.actor_opt, "actor's optimizer")?,
            critic_opt: optimizer(&self.critic_opt, "critic's optimizer")?,
            actor_target: hex::encode(self.actor_target.to_bytes()),
            critic_target: hex::encode(self.critic_target.to_bytes()),
            twin,
            best: self.best.as_ref().map(|b| hex::encode(b.to_bytes())),
            finalists: self
                .finalists
                .iter()
                .map(|f| FinalistBody {
                    epoch: f.epoch,
                    screen: f.screen,
                    actor: hex::encode(f.actor.to_bytes()),
                })
                .collect(),
            metrics: self.metrics.clone(),
            progress: self.progress,
            replay_bytes: replay.len(),
        };
        let json = serde_json::to_string(&body).map_err(|e| net_err("serialising the checkpoint", e))?;
        let mut rest = Vec::with_capacity(json.len() + 1 + replay.len());
        rest.extend(json.as_bytes());
        rest.push(b'\n');
        rest.extend(&replay);
        write_atomic(path, &checkpoint_bytes(DDPG_CHECKPOINT_FORMAT, &rest))
    }

    /// Continues a run from a checkpoint [`save_checkpoint`](Self::save_checkpoint)
    /// wrote, for `object` (another object or push-point set is an error),
    /// with `targets` (a resumed run may change its cap, nothing else).
    pub fn resume(path: &Path, object: Object, targets: Option<Targets>) -> Result<DdpgTrainer, LearnError> {
        let origin = path.display().to_string();
        let fmt = |message: String| LearnError::Format {
            path: origin.clone(),
            what: "DDPG-HER checkpoint",
            message,
        };
        let data = std::fs::read(path).map_err(|e| LearnError::Io {
            path: origin.clone(),
            message: e.to_string(),
        })?;
        let rest = checked_checkpoint(&data, DDPG_CHECKPOINT_FORMAT, &origin, "DDPG-HER checkpoint")?;
        let json_end = rest
            .iter()
            .position(|&c| c == b'\n')
            .ok_or_else(|| fmt("no JSON line".into()))?;
        let b: Body = serde_json::from_slice(&rest[..json_end]).map_err(|e| fmt(e.to_string()))?;
        if b.format != DDPG_CHECKPOINT_FORMAT {
            return Err(fmt(format!("format is {:?}", b.format)));
        }
        if b.version != DDPG_CHECKPOINT_VERSION {
            return Err(LearnError::Version {
                path: origin,
                what: "DDPG-HER checkpoint",
                found: b.version,
                supported: DDPG_CHECKPOINT_VERSION,
            });
        }
        let replay = &rest[json_end + 1..];
        if replay.len() != b.replay_bytes {
            return Err(fmt(format!(
                "{} bytes of replay, the JSON says {}",
                replay.len(),
                b.replay_bytes
            )));
        }
        b.object.check(&object)?;
        // Only the cap may change.
        let targets = Targets {
            max_epochs: targets.map_or(b.targets.max_epochs, |t| t.max_epochs),
            ..b.targets
        };
        let mut t = DdpgTrainer::new(object, b.exec, b.config, targets, b.seed)?;
        let unhex = |field: &str, s: &str| hex::decode(s).map_err(|e| fmt(format!("{field}: {e}")));
        let load = |skeleton: Option<super::super::net::QNet>, field: &str, hexed: &str| {
            let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(unhex(field, hexed)?))
                .map_err(|e| fmt(format!("{field}: {e}")))?;
            skeleton
                .ok_or_else(|| fmt(format!("{field}: no network to load into")))?
                .try_load_record(record)
                .map_err(|e| fmt(format!("{field}: {e}")))
        };
        t.actor = Some(load(t.actor.take(), "actor", &b.actor)?);
        t.critic = Some(load(t.critic.take(), "critic", &b.critic)?);
        t.actor_opt = adam()
            .from_bytes(Bytes::from_bytes_vec(unhex("actor_opt", &b.actor_opt)?))
            .map_err(|e| fmt(format!("actor_opt: {e}")))?;
        t.critic_opt = adam()
            .from_bytes(Bytes::from_bytes_vec(unhex("critic_opt", &b.critic_opt)?))
            .map_err(|e| fmt(format!("critic_opt: {e}")))?;
        let (actor_sizes, critic_sizes) = (t.actor_target.sizes(), t.critic_target.sizes());
        t.actor_target = Mlp::from_bytes(&actor_sizes, &unhex("actor_target", &b.actor_target)?)?;
        t.critic_target = Mlp::from_bytes(&critic_sizes, &unhex("critic_target", &b.critic_target)?)?;
        t.actor_target_net = t.actor_target.to_burn(&t.plain);
        t.critic_target_net = t.critic_target.to_burn(&t.plain);
        match (t.twin.as_mut(), &b.twin) {
            (Some(twin), Some(tb)) => {
                twin.net = Some(load(twin.net.take(), "twin.critic", &tb.critic)?);
                twin.opt = adam()
                    .from_bytes(Bytes::from_bytes_vec(unhex("twin.opt", &tb.opt)?))
                    .map_err(|e| fmt(format!("twin.opt: {e}")))?;
                twin.target = Mlp::from_bytes(&critic_sizes, &unhex("twin.target", &tb.target)?)?;
                twin.target_net = twin.target.to_burn(&t.plain);
            }
            (None, None) => {}
            (Some(_), None) => return Err(fmt("twin_critics is set but the second critic is missing".into())),
            (None, Some(_)) => return Err(fmt("a second critic, but twin_critics is not set".into())),
        }
        t.best = match &b.best {
            Some(h) => Some(Mlp::from_bytes(&actor_sizes, &unhex("best", h)?)?),
            None => None,
        };
        t.finalists = b
            .finalists
            .iter()
            .map(|f| {
                Ok(Finalist {
                    epoch: f.epoch,
                    screen: f.screen,
                    actor: Mlp::from_bytes(&actor_sizes, &unhex("finalists", &f.actor)?)?,
                })
            })
            .collect::<Result<Vec<_>, LearnError>>()?;
        if t.finalists.len() > FINALISTS {
            return Err(fmt(format!("{} finalists, at most {FINALISTS}", t.finalists.len())));
        }
        let actor = t.actor.as_ref().ok_or_else(|| fmt("actor: missing".into()))?;
        t.acting = Mlp::from_burn(actor)?;
        let critic = t.critic.as_ref().ok_or_else(|| fmt("critic: missing".into()))?;
        if t.acting.sizes() != actor_sizes || Mlp::from_burn(critic)?.sizes() != critic_sizes {
            return Err(fmt("the networks' sizes do not match the configuration's".into()));
        }
        t.buffer = HerBuffer::from_bytes(t.config.replay_capacity, replay).map_err(|e| fmt(format!("replay: {e}")))?;
        t.rng = b.rng.restore().map_err(fmt)?;
        if b.metrics.len() != b.epoch {
            return Err(fmt(format!("{} epoch metrics for {} epochs", b.metrics.len(), b.epoch)));
        }
        t.epoch = b.epoch;
        t.updates = b.updates;
        t.env_steps = b.env_steps;
        t.episodes = b.episodes;
        t.metrics = b.metrics;
        t.progress = b.progress;
        Ok(t)
    }
}
