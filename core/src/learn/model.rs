//! Model files and the greedy learned selector.
//!
//! A model file is one JSON document ([`ModelFile`]): the format name and
//! version, the object it was trained for (name, `h`, push-point ids and
//! positions in {B}), the method and executor settings, every
//! hyperparameter, the seed, the training metrics, the network's layer
//! sizes and input scale, and the weights as hex of little-endian f32 bytes
//! (per layer `W` `[inputs][outputs]` row-major, then `b`) with their
//! sha256.

use super::metrics::TrainingMetrics;
use super::net::masked_argmax;
use super::net::{Mlp, argmax};
use super::{LearnError, TrainConfig, state_features};
use crate::executor::{DecisionState, ExecConfig, ExecError, Executor, Method, Selector};
use crate::geometry::Pose;
use crate::object::Object;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::Path;

/// The `format` field of a model file.
pub const MODEL_FORMAT: &str = "switchpush-dqn-model";
/// The version this build writes and reads.
pub const MODEL_VERSION: u32 = 1;

/// Positions must agree to this (m), `h` to this relative tolerance.
const POSITION_TOLERANCE: f64 = 1e-9;

/// A push point as a model file records it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PushPointMeta {
    pub id: u32,
    /// Position in {B} (m).
    pub position: [f64; 2],
}

/// The object a model is for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectMeta {
    pub name: String,
    /// Limit-surface `h` (m).
    pub h: f64,
    pub push_points: Vec<PushPointMeta>,
}

impl ObjectMeta {
    pub fn of(object: &Object) -> ObjectMeta {
        ObjectMeta {
            name: object.name().to_string(),
            h: object.limit_surface().h,
            push_points: object
                .push_points()
                .iter()
                .map(|p| PushPointMeta {
                    id: p.id,
                    position: [p.position.x, p.position.y],
                })
                .collect(),
        }
    }

    /// Whether `object` is the one recorded, naming the first difference.
    pub fn check(&self, object: &Object) -> Result<(), LearnError> {
        let other = ObjectMeta::of(object);
        if self.name != other.name {
            return Err(LearnError::Mismatch {
                field: "object",
                expected: format!("object {:?}", self.name),
                found: format!("{:?}", other.name),
            });
        }
        if (self.h - other.h).abs() > 1e-9 * self.h.abs().max(1e-3) {
            return Err(LearnError::Mismatch {
                field: "object.h",
                expected: format!("h = {} m", self.h),
                found: format!("{} m", other.h),
            });
        }
        let describe = |p: &[PushPointMeta]| {
            p.iter()
                .map(|q| format!("#{} ({:.4}, {:.4})", q.id, q.position[0], q.position[1]))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let same = self.push_points.len() == other.push_points.len()
            && self.push_points.iter().zip(&other.push_points).all(|(a, b)| {
                a.id == b.id
                    && (a.position[0] - b.position[0]).abs() <= POSITION_TOLERANCE
                    && (a.position[1] - b.position[1]).abs() <= POSITION_TOLERANCE
            });
        if !same {
            return Err(LearnError::Mismatch {
                field: "object.push_points",
                expected: format!("push points [{}]", describe(&self.push_points)),
                found: format!("[{}]", describe(&other.push_points)),
            });
        }
        Ok(())
    }
}

/// The network as a model file records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NetworkMeta {
    /// Input, hidden..., output sizes.
    pub layer_sizes: Vec<usize>,
    /// Always "relu" (hidden layers; the output is linear).
    pub activation: String,
    /// The input is the goal-frame pose error (Δx, Δy, Δθ) divided by this.
    pub state_scale: [f64; 3],
}

/// A model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    pub format: String,
    pub version: u32,
    pub object: ObjectMeta,
    pub method: Method,
    pub exec: ExecConfig,
    pub config: TrainConfig,
    pub seed: u64,
    pub metrics: TrainingMetrics,
    pub network: NetworkMeta,
    /// Hex of the little-endian f32 weight bytes.
    pub weights: String,
    /// sha256 (hex) of those bytes.
    pub weights_sha256: String,
}

pub(crate) fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

fn io(path: &Path, e: impl std::fmt::Display) -> LearnError {
    LearnError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// A ChaCha8 RNG's exact state as a checkpoint keeps it (hex seed, stream,
/// word position), so a resumed run draws what the uninterrupted one would.
#[derive(Serialize, Deserialize)]
pub(crate) struct RngState {
    seed: String,
    stream: u64,
    word_pos: String,
}

impl RngState {
    pub(crate) fn of(rng: &rand_chacha::ChaCha8Rng) -> RngState {
        RngState {
            seed: hex::encode(rng.get_seed()),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    /// The RNG again; an error names the field that is wrong.
    pub(crate) fn restore(&self) -> Result<rand_chacha::ChaCha8Rng, String> {
        use rand::SeedableRng;
        let seed: [u8; 32] = hex::decode(&self.seed)
            .map_err(|e| format!("rng.seed: {e}"))?
            .try_into()
            .map_err(|_| "rng.seed: expected 32 bytes".to_string())?;
        let mut rng = rand_chacha::ChaCha8Rng::from_seed(seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(
            self.word_pos
                .parse::<u128>()
                .map_err(|e| format!("rng.word_pos: {e}"))?,
        );
        Ok(rng)
    }
}

/// A checkpoint file's bytes: the line `<format> <sha256 of the rest>`,
/// then `rest`.
pub(crate) fn checkpoint_bytes(format: &str, rest: &[u8]) -> Vec<u8> {
    let mut out = format!("{format} {}\n", sha256_hex(rest)).into_bytes();
    out.extend(rest);
    out
}

/// What follows the header line of a checkpoint file
/// ([`checkpoint_bytes`]), once the header names `format` and the sha256
/// matches; `origin` and `what` name the file in errors.
pub(crate) fn checked_checkpoint<'a>(
    data: &'a [u8],
    format: &str,
    origin: &str,
    what: &'static str,
) -> Result<&'a [u8], LearnError> {
    let fmt = |message: String| LearnError::Format {
        path: origin.to_string(),
        what,
        message,
    };
    let head_end = data
        .iter()
        .position(|&c| c == b'\n')
        .ok_or_else(|| fmt("no header line".into()))?;
    let head = std::str::from_utf8(&data[..head_end]).map_err(|_| fmt("the header line is not text".into()))?;
    let expected = head
        .strip_prefix(format)
        .map(str::trim)
        .ok_or_else(|| fmt(format!("does not start with {format:?}")))?;
    let rest = &data[head_end + 1..];
    let actual = sha256_hex(rest);
    if !actual.eq_ignore_ascii_case(expected) {
        return Err(LearnError::Corrupt {
            path: origin.to_string(),
            what,
            expected: expected.to_string(),
            actual,
        });
    }
    Ok(rest)
}

/// Writes `bytes` to `path` through a temporary file and a rename, so a
/// crash leaves either the old file or the new one.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnError> {
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, e))
}

/// Checks that `text` is a JSON document of `format` at `version` (its
/// `format` and `version` fields), naming `what` and `origin` in the error.
pub(crate) fn check_header(
    text: &str,
    origin: &str,
    what: &'static str,
    format_name: &str,
    version: u32,
) -> Result<(), LearnError> {
    #[derive(Deserialize)]
    struct Header {
        format: Option<String>,
        version: Option<u32>,
    }
    let format = |message: String| LearnError::Format {
        path: origin.to_string(),
        what,
        message,
    };
    let h: Header = serde_json::from_str(text).map_err(|e| format(e.to_string()))?;
    if h.format.as_deref() != Some(format_name) {
        return Err(format(format!(
            "format is {:?}, expected {format_name:?}",
            h.format.unwrap_or_default()
        )));
    }
    let found = h.version.unwrap_or(0);
    if found != version {
        return Err(LearnError::Version {
            path: origin.to_string(),
            what,
            found,
            supported: version,
        });
    }
    Ok(())
}

/// A model file's weight bytes from their hex, checked against the
/// recorded sha256; `what` names the file's kind in a format error.
pub(crate) fn checked_weights(
    hex_text: &str,
    sha256: &str,
    origin: &str,
    what: &'static str,
) -> Result<Vec<u8>, LearnError> {
    let bytes = hex::decode(hex_text).map_err(|e| LearnError::Format {
        path: origin.to_string(),
        what,
        message: format!("weights: {e}"),
    })?;
    let actual = sha256_hex(&bytes);
    if !actual.eq_ignore_ascii_case(sha256) {
        return Err(LearnError::Corrupt {
            path: origin.to_string(),
            what: "model weights",
            expected: sha256.to_string(),
            actual,
        });
    }
    Ok(bytes)
}

impl ModelFile {
    pub(crate) fn new(
        object: &Object,
        exec: &ExecConfig,
        config: &TrainConfig,
        seed: u64,
        metrics: TrainingMetrics,
        net: &Mlp,
        state_scale: [f64; 3],
    ) -> ModelFile {
        let bytes = net.to_bytes();
        ModelFile {
            format: MODEL_FORMAT.into(),
            version: MODEL_VERSION,
            object: ObjectMeta::of(object),
            method: exec.method,
            exec: *exec,
            config: config.clone(),
            seed,
            metrics,
            network: NetworkMeta {
                layer_sizes: net.sizes(),
                activation: "relu".into(),
                state_scale,
            },
            weights: hex::encode(&bytes),
            weights_sha256: sha256_hex(&bytes),
        }
    }

    pub fn save(&self, path: &Path) -> Result<(), LearnError> {
        let text = serde_json::to_string_pretty(self).map_err(|e| io(path, e))?;
        write_atomic(path, text.as_bytes())
    }

    /// Reads a model file and checks its format, version and weights' sha256
    /// (not the object: see [`QPolicy::load`]).
    pub fn load(path: &Path) -> Result<ModelFile, LearnError> {
        let text = std::fs::read_to_string(path).map_err(|e| io(path, e))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// [`load`](Self::load) from text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<ModelFile, LearnError> {
        let format = |message: String| LearnError::Format {
            path: origin.to_string(),
            what: "model file",
            message,
        };
        // The header first, so a file of another kind or version gets the
        // right error rather than a missing-field one.
        check_header(text, origin, "model file", MODEL_FORMAT, MODEL_VERSION)?;
        let m: ModelFile = serde_json::from_str(text).map_err(|e| format(e.to_string()))?;
        m.weight_bytes(origin)?;
        Ok(m)
    }

    /// The weight bytes, checked against the recorded sha256.
    fn weight_bytes(&self, origin: &str) -> Result<Vec<u8>, LearnError> {
        checked_weights(&self.weights, &self.weights_sha256, origin, "model file")
    }

    /// The network (weights checked).
    pub fn network(&self) -> Result<Mlp, LearnError> {
        let bytes = self.weight_bytes("model")?;
        let mlp = Mlp::from_bytes(&self.network.layer_sizes, &bytes)?;
        if mlp.inputs() != 3 {
            return Err(LearnError::Network(format!("{} inputs, expected 3", mlp.inputs())));
        }
        if mlp.outputs() != self.object.push_points.len() {
            return Err(LearnError::Network(format!(
                "{} outputs for {} push points",
                mlp.outputs(),
                self.object.push_points.len()
            )));
        }
        if self.network.state_scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(LearnError::Network("state_scale must be positive".into()));
        }
        Ok(mlp)
    }
}

/// The learned selector: `c* = argmax_c Q(s, c)` (the paper's eq. 15),
/// one plain-Rust forward pass per decision.
#[derive(Debug, Clone)]
pub struct QPolicy {
    net: Mlp,
    ids: Vec<u32>,
    scale: [f64; 3],
    model: Option<Box<ModelFile>>,
}

impl QPolicy {
    /// Loads a model file for `object`: a model of another object or
    /// push-point set, a corrupted file or one of another format is an error.
    pub fn load(path: &Path, object: &Object) -> Result<QPolicy, LearnError> {
        let m = ModelFile::load(path)?;
        QPolicy::from_model(m, object)
    }

    /// The policy of a model (checked against `object`).
    pub fn from_model(model: ModelFile, object: &Object) -> Result<QPolicy, LearnError> {
        model.object.check(object)?;
        let net = model.network()?;
        Ok(QPolicy {
            net,
            ids: model.object.push_points.iter().map(|p| p.id).collect(),
            scale: model.network.state_scale,
            model: Some(Box::new(model)),
        })
    }

    pub(crate) fn from_parts(net: Mlp, ids: Vec<u32>, scale: [f64; 3]) -> QPolicy {
        QPolicy {
            net,
            ids,
            scale,
            model: None,
        }
    }

    /// The model file it came from (`None` for a trainer's snapshot).
    pub fn model(&self) -> Option<&ModelFile> {
        self.model.as_deref()
    }

    /// The method it was trained with, if known.
    pub fn method(&self) -> Option<Method> {
        self.model.as_ref().map(|m| m.method)
    }

    pub fn network(&self) -> &Mlp {
        &self.net
    }

    /// Push-point ids in output order.
    pub fn point_ids(&self) -> &[u32] {
        &self.ids
    }

    /// Q(s, c) for every push point, in `point_ids` order.
    pub fn q_values(&self, state: &DecisionState<'_>) -> Vec<f32> {
        self.q_values_at(&state.pose, &state.goal)
    }

    /// Q for a measured pose and a goal.
    pub fn q_values_at(&self, pose: &Pose, goal: &Pose) -> Vec<f32> {
        self.net.forward(&state_features(pose, goal, &self.scale))
    }

    /// The greedy push point id for a pose and goal.
    pub fn choose(&self, pose: &Pose, goal: &Pose) -> u32 {
        self.ids[argmax(&self.q_values_at(pose, goal)).min(self.ids.len() - 1)]
    }
}

impl Selector for QPolicy {
    fn name(&self) -> String {
        "dqn".into()
    }

    /// The argmax of Q over the feasible points only (the mask the
    /// policy was trained with).
    fn select(&mut self, state: &DecisionState<'_>, _exec: &Executor) -> Result<u32, ExecError> {
        if self.ids.is_empty() {
            return Err(ExecError::Selector("the model has no push points".into()));
        }
        let q = self.q_values(state);
        let mask: Vec<bool> = self.ids.iter().map(|&id| state.is_feasible(id)).collect();
        match masked_argmax(&q, &mask) {
            Some(i) => Ok(self.ids[i]),
            None => Err(ExecError::Selector(format!(
                "no feasible push point: {}",
                state.feasibility.map_or_else(String::new, |f| f.describe())
            ))),
        }
    }
}
