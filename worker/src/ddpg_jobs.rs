//! The DDPG-HER baseline's training job (a train task with
//! `METHOD_DDPG_HER`), and the model check its evaluations and live
//! episodes share.
//!
//! A DDPG-HER run keeps no checkpoint: each epoch's metrics go to the
//! server as any training task's do (with an empty checkpoint), and a
//! re-leased run starts again from its seed, which gives the same run
//! (training is deterministic for a seed).

use crate::supervise::{Finish, Job, Msg};
use serde_json::json;
use switchpush_core::Object;
use switchpush_core::executor::ExecConfig;
use switchpush_core::learn::ddpg::{DdpgConfig, DdpgEpochMetrics, DdpgModelFile, DdpgPolicy, DdpgTrainer, train_ddpg};
use switchpush_core::learn::{LearnError, LoopPlan};
use switchpush_proto::v1 as pb;

/// A downloaded model file as a DDPG-HER policy for `object`, if it is one
/// (`Ok(None)`: another kind of model file).
pub(crate) fn ddpg_policy(
    data: &[u8],
    object: &Object,
    field: &str,
) -> Result<Option<(ExecConfig, DdpgPolicy)>, String> {
    let text = std::str::from_utf8(data).map_err(|_| format!("{field}: not UTF-8"))?;
    if !DdpgModelFile::is_one(text) {
        return Ok(None);
    }
    let file = DdpgModelFile::parse(text, field).map_err(|e| e.to_string())?;
    let exec = file.exec;
    let policy = DdpgPolicy::from_model(file, object).map_err(|e| format!("{field}: {e}"))?;
    Ok(Some((exec, policy)))
}

struct Stop(String);

impl From<LearnError> for Stop {
    fn from(e: LearnError) -> Stop {
        Stop(e.to_string())
    }
}

/// Trains a DDPG-HER model for a train task.
pub(crate) fn train_job(
    job: &Job,
    object: Object,
    spec: &pb::TrainSpec,
    eval_default: usize,
    attempt: u32,
) -> Result<Finish, String> {
    let (config, eval_episodes, eval_seed) = DdpgConfig::from_task_json(&spec.config_json, "train.config_json")?;
    let eval_episodes = eval_episodes.unwrap_or(eval_default);
    let eval_seed = eval_seed.unwrap_or(7);
    let mut trainer = DdpgTrainer::new(
        object,
        ExecConfig::default(),
        config,
        DdpgTrainer::default_targets(),
        spec.seed,
    )
    .map_err(|e| e.to_string())?;
    trainer.set_cancel(job.cancel.clone());
    job.send(Msg::Progress(json!({
        "attempt": attempt,
        "resumed": false,
        "start_epoch": 0,
        "method": "ddpg-her",
    })))?;
    let plan = LoopPlan {
        epochs: (spec.epochs > 0).then_some(spec.epochs as usize),
        max_epochs: None,
        eval_episodes,
        eval_seed,
    };
    let out = train_ddpg(&mut trainer, &plan, &mut |_,
                                                    m: &DdpgEpochMetrics|
     -> Result<(), Stop> {
        if job.cancelled() {
            return Err(Stop("cancelled".into()));
        }
        job.send(Msg::Epoch {
            checkpoint: Vec::new(),
            metrics: pb::EpochMetrics {
                epoch: m.epoch as u32,
                success_rate: m.test_success.unwrap_or(m.train_success),
                // No ε: DDPG-HER explores with action noise.
                epsilon: f64::NAN,
                loss: m.critic_loss.unwrap_or(f64::NAN),
                wall_time_s: m.wall_s,
            },
        })
        .map_err(Stop)
    })
    .map_err(|Stop(e)| e)?;
    let Some(out) = out else {
        return Err("cancelled".into());
    };
    let bytes = serde_json::to_vec_pretty(&out.model).map_err(|e| e.to_string())?;
    let p = trainer.progress();
    let result = json!({
        "outcome": out.outcome,
        "object": trainer.executor().object().name(),
        "method": "ddpg-her",
        "seed": spec.seed,
        "epochs": trainer.epoch(),
        "resumed": false,
        "targets_met": out.targets_met,
        "test_target_epoch": p.test_target_epoch,
        "targets_met_epoch": p.targets_met_epoch,
        "kept_epoch": trainer.kept_epoch(),
        "env_steps": out.model.metrics.env_steps,
        "updates": out.model.metrics.updates,
        "wall_s": out.model.metrics.wall_s,
        "final_eval": out.final_eval,
    });
    Ok(Finish {
        result_json: result.to_string(),
        model: Some(bytes),
    })
}
