//! Training and evaluation jobs, and what every job fetches through
//! `WorkerService` (objects, model files) and reports (episode results,
//! trajectories, goal tolerances).

use crate::Ctx;
use crate::reasons;
use crate::supervise::{Finish, Job, JobFn, Msg};
use serde_json::json;
use std::path::Path;
use std::sync::Arc;
use switchpush_core::Object;
use switchpush_core::eval::{self, EvalConfig, EvalEpisode};
use switchpush_core::executor::{ExecConfig, Executor, GreedySelector, Method, RandomSelector, Selector};
use switchpush_core::learn::{
    EpochMetrics, LearnError, LoopEnd, LoopHooks, LoopPlan, ModelFile, QPolicy, TrainConfig, Trainer, train_loop,
};
use switchpush_proto::v1 as pb;
use switchpush_sdk::SdkError;

/// `exec` with a task's goal tolerances (`{spec}.goal_position_tolerance`
/// in m, `{spec}.goal_angle_tolerance` in rad; 0 for the paper's 0.015 m
/// and 0.0436 rad). The server checked the bounds at submit; here only
/// that they are usable (finite, not negative), naming the field.
pub(crate) fn with_tolerances(
    mut exec: ExecConfig,
    spec: &str,
    position: f64,
    angle: f64,
) -> Result<ExecConfig, String> {
    let paper = ExecConfig::default();
    for (name, v) in [("goal_position_tolerance", position), ("goal_angle_tolerance", angle)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(format!("{spec}.{name}: must be a finite number, not negative, got {v}"));
        }
    }
    exec.goal_position = if position > 0.0 { position } else { paper.goal_position };
    exec.goal_angle = if angle > 0.0 { angle } else { paper.goal_angle };
    Ok(exec)
}

/// The goal tolerances an episode ran with, as the stored records say
/// them: `{"position": m, "angle": rad}`.
pub(crate) fn tolerance_json(exec: &ExecConfig) -> serde_json::Value {
    json!({"position": exec.goal_position, "angle": exec.goal_angle})
}

/// Fetches what a task needs (object, checkpoint, model) and returns the
/// blocking job that runs it.
pub(crate) async fn prepare(ctx: &Arc<Ctx>, task: &pb::Task, lease_id: &str) -> Result<JobFn, String> {
    match &task.spec {
        Some(pb::task::Spec::Train(spec)) if spec.method == pb::Method::DdpgHer as i32 => {
            let object = fetch_object(ctx, &spec.object, spec.object_version).await?;
            let spec = spec.clone();
            let eval_default = ctx.config.eval_episodes;
            let attempt = task.attempts;
            Ok(Box::new(move |job| {
                crate::ddpg_jobs::train_job(&job, object, &spec, eval_default, attempt)
            }))
        }
        Some(pb::task::Spec::Train(spec)) => {
            let object = fetch_object(ctx, &spec.object, spec.object_version).await?;
            let cp = ctx
                .worker
                .clone()
                .get_checkpoint(pb::GetCheckpointRequest {
                    lease_id: lease_id.to_string(),
                })
                .await
                .map_err(|e| format!("fetching the checkpoint: {}", SdkError::from(e)))?
                .into_inner();
            let dir = ctx.config.work_dir.join(&task.id);
            std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            let spec = spec.clone();
            let checkpoint = cp.found.then_some(cp.data);
            let eval_default = ctx.config.eval_episodes;
            let attempt = task.attempts;
            Ok(Box::new(move |job| {
                let r = train_job(&job, object, &spec, checkpoint, &dir, eval_default, attempt);
                let _ = std::fs::remove_dir_all(&dir);
                r
            }))
        }
        Some(pb::task::Spec::Evaluate(spec)) => {
            let object = fetch_object(ctx, &spec.object, spec.object_version).await?;
            let model = if spec.model.is_empty() {
                None
            } else {
                let data = fetch_model(ctx, &spec.model)
                    .await
                    .map_err(|e| format!("evaluate.model: downloading {}: {e}", spec.model))?;
                Some(data)
            };
            let spec = spec.clone();
            Ok(Box::new(move |job| evaluate_job(&job, object, &spec, model)))
        }
        Some(pb::task::Spec::LiveEpisode(_)) => Err("live episodes run in run_live_task".into()),
        None => Err("the task has no spec".into()),
    }
}

/// The core object of a stored object version.
pub fn object_from_proto(o: &pb::ObjectVersion) -> Result<Object, String> {
    if o.builtin {
        return Object::builtin(&o.name).map_err(|e| e.to_string());
    }
    let spec = switchpush_core::ObjectSpec {
        name: o.name.clone(),
        polygon: o.polygon.iter().map(|p| [p.x, p.y]).collect(),
        com: o.com.as_ref().map(|c| [c.x, c.y]),
        h: (!o.h_derived).then_some(o.h),
        pusher_radius: Some(o.pusher_radius),
        push_points: Some(switchpush_core::object::PushPointsSpec::Given(
            o.push_points
                .iter()
                .map(|p| p.position.as_ref().map_or([0.0, 0.0], |v| [v.x, v.y]))
                .collect(),
        )),
    };
    Object::from_spec(&spec).map_err(|e| format!("object {} v{}: {e}", o.name, o.version))
}

/// An object version, read through `WorkerService` (with the worker
/// token).
pub(crate) async fn fetch_object(ctx: &Ctx, name: &str, version: u32) -> Result<Object, String> {
    let req = pb::GetObjectRequest {
        name: name.to_string(),
        version,
    };
    match ctx.worker.clone().get_object(req).await {
        Ok(o) => object_from_proto(&o.into_inner()),
        // A server without the call still has the built-in objects.
        Err(e) if e.code() == tonic::Code::Unimplemented => {
            Object::builtin(name).map_err(|_| format!("fetching object {name} v{version}: {}", SdkError::from(e)))
        }
        Err(e) => Err(format!("fetching object {name} v{version}: {}", SdkError::from(e))),
    }
}

/// A model file by version id, downloaded through `WorkerService` and
/// checked against the version's size and sha256.
async fn fetch_model(ctx: &Ctx, id: &str) -> Result<Vec<u8>, SdkError> {
    fetch_model_version(ctx, id, None).await
}

/// Downloads a model version by id or, failing that and given the object,
/// by the object's alias (e.g. `production`).
pub(crate) async fn fetch_model_version(ctx: &Ctx, id: &str, object: Option<&str>) -> Result<Vec<u8>, SdkError> {
    let mut w = ctx.worker.clone();
    let req = pb::GetModelRequest {
        id: id.to_string(),
        ..Default::default()
    };
    let version = match (w.get_model(req).await, object) {
        (Ok(v), _) => v.into_inner(),
        (Err(e), Some(object)) if e.code() == tonic::Code::NotFound || e.code() == tonic::Code::InvalidArgument => {
            let req = pb::GetModelRequest {
                object: object.to_string(),
                alias: id.to_string(),
                ..Default::default()
            };
            w.get_model(req).await?.into_inner()
        }
        (Err(e), _) => return Err(e.into()),
    };
    let req = pb::GetModelRequest {
        id: version.id.clone(),
        ..Default::default()
    };
    let mut stream = w.download_model(req).await?.into_inner();
    switchpush_sdk::collect_model(&version, &mut stream).await
}

/// A downloaded model file's executor settings and policy for `object`;
/// errors name `field`.
pub(crate) fn model_policy(data: &[u8], object: &Object, field: &str) -> Result<(ExecConfig, QPolicy), String> {
    let text = std::str::from_utf8(data).map_err(|_| format!("{field}: not UTF-8"))?;
    let file = ModelFile::parse(text, field).map_err(|e| e.to_string())?;
    let exec = file.exec;
    let policy = QPolicy::from_model(file, object).map_err(|e| format!("{field}: {e}"))?;
    Ok((exec, policy))
}

/// The progress event of an episode (its id is filled in from the upload).
pub(crate) fn episode_result(ep: &EvalEpisode, live: bool) -> pb::EpisodeResult {
    pb::EpisodeResult {
        episode_id: String::new(),
        success: ep.success,
        decisions: ep.decisions as u32,
        path_length: ep.path_length,
        angle_path: ep.angle_path,
        sim_time_s: ep.sim_time_s,
        live,
        // Set from the upload (the server sets it from the stored episode).
        index: None,
    }
}

fn core_method(m: i32) -> Option<Method> {
    match pb::Method::try_from(m).unwrap_or_default() {
        pb::Method::Unspecified => None,
        pb::Method::SpMpc => Some(Method::SpMpc),
        pb::Method::SpPp => Some(Method::SpPp),
        // Its model says how it runs.
        pb::Method::DdpgHer => None,
    }
}

/// A train spec's `config_json`: the `TrainConfig` and the worker's
/// `eval_episodes` and `eval_seed`, parsed and bounded by
/// [`TrainConfig::from_task_json`] (as the server did at submit).
pub fn parse_train_config(text: &str) -> Result<(TrainConfig, Option<usize>, Option<u64>), String> {
    TrainConfig::from_task_json(text, "train.config_json")
}

fn train_job(
    job: &Job,
    object: Object,
    spec: &pb::TrainSpec,
    checkpoint: Option<Vec<u8>>,
    dir: &Path,
    eval_default: usize,
    attempt: u32,
) -> Result<Finish, String> {
    let (config, eval_episodes, eval_seed) = parse_train_config(&spec.config_json)?;
    let eval_episodes = eval_episodes.unwrap_or(eval_default);
    let eval_seed = eval_seed.unwrap_or(7);
    let ckpt = dir.join("train.ckpt");
    let resumed = checkpoint.is_some();
    let mut trainer = match checkpoint {
        Some(data) => {
            std::fs::write(&ckpt, data).map_err(|e| format!("{}: {e}", ckpt.display()))?;
            Trainer::resume(&ckpt, object).map_err(|e| format!("resuming from the checkpoint: {e}"))?
        }
        None => {
            let exec = ExecConfig {
                method: core_method(spec.method).unwrap_or_default(),
                ..ExecConfig::default()
            };
            Trainer::new(object, exec, config, spec.seed).map_err(|e| e.to_string())?
        }
    };
    job.send(Msg::Progress(json!({
        "attempt": attempt,
        "resumed": resumed,
        "start_epoch": trainer.epoch(),
    })))?;
    // As `switchpush train`: a fixed number of epochs, or to the targets
    // within the hard cap.
    let plan = LoopPlan {
        epochs: (spec.epochs > 0).then_some(spec.epochs as usize),
        max_epochs: None,
        eval_episodes,
        eval_seed,
    };
    // A cancel reaches every phase (training episodes, the held-out
    // checks, the final evaluation) at its next episode.
    trainer.set_cancel(job.cancel.clone());
    let mut hooks = TrainHooks { job, ckpt: &ckpt };
    let out = match train_loop(&mut trainer, &plan, &mut hooks).map_err(|JobError(e)| e)? {
        LoopEnd::Finished(out) => out,
        LoopEnd::Cancelled => return Err("cancelled".into()),
    };
    let model = out.model;
    let bytes = serde_json::to_vec_pretty(&model).map_err(|e| e.to_string())?;
    let p = trainer.progress();
    let t = &trainer.config().targets;
    // What became of it, in words (issue 13: a task trained to the targets
    // ends in bounded time and says how).
    let outcome = match (plan.epochs, p.targets_met_epoch) {
        (Some(n), _) => format!("trained the {n} epochs asked for"),
        (None, Some(e)) => format!(
            "met the targets at epoch {e} (training success ≥ {} first at epoch {}; greedy evaluation ≥ {})",
            t.train_success,
            p.train_target_epoch.map_or("–".to_string(), |e| e.to_string()),
            t.stop_success
        ),
        (None, None) => format!(
            "stopped at the cap of {} epochs without meeting the targets: {}; {}",
            trainer.epoch(),
            match (p.train_target_epoch, &p.last_eval) {
                (None, _) => format!("training success never reached {}", t.train_success),
                (Some(e), Some(ev)) => format!(
                    "training success reached {} at epoch {e}, the last full evaluation scored {:.3} (target {})",
                    t.train_success, ev.success_rate, t.stop_success
                ),
                (Some(e), None) => format!(
                    "training success reached {} at epoch {e}, but no greedy screening reached {}",
                    t.train_success, t.eval_success
                ),
            },
            match (out.kept_epoch, p.best_success) {
                (Some(e), Some(s)) => format!(
                    "the model is epoch {e}'s network, the best on a held-out evaluation ({s:.3}), not the last epoch's"
                ),
                _ if p.best_epoch.is_some() =>
                    "the model is the last epoch's, the best on a held-out evaluation".to_string(),
                _ => "no held-out evaluation ran, so the model is the last epoch's".to_string(),
            }
        ),
    };
    let result = json!({
        "outcome": outcome,
        "object": trainer.executor().object().name(),
        "method": trainer.executor().config().method,
        "seed": trainer.seed(),
        "epochs": trainer.epoch(),
        "resumed": resumed,
        "targets_met": out.targets_met,
        "train_target_epoch": p.train_target_epoch,
        "targets_met_epoch": p.targets_met_epoch,
        "kept_epoch": out.kept_epoch.unwrap_or(trainer.epoch()),
        "updates": trainer.updates(),
        "wall_s": model.metrics.wall_s,
        "final_eval": out.final_eval,
    });
    Ok(Finish {
        result_json: result.to_string(),
        model: Some(bytes),
    })
}

/// A training job's error: a message.
struct JobError(String);

impl From<LearnError> for JobError {
    fn from(e: LearnError) -> JobError {
        JobError(e.to_string())
    }
}

/// The worker's side of the training loop: after every epoch a checkpoint
/// then the epoch's metrics go to the server; a cancel request stops it.
struct TrainHooks<'a> {
    job: &'a Job,
    ckpt: &'a Path,
}

impl LoopHooks for TrainHooks<'_> {
    type Error = JobError;

    fn epoch_done(&mut self, trainer: &Trainer, m: &EpochMetrics) -> Result<(), JobError> {
        trainer.save_checkpoint(self.ckpt)?;
        let data = std::fs::read(self.ckpt).map_err(|e| JobError(format!("{}: {e}", self.ckpt.display())))?;
        self.job
            .send(Msg::Epoch {
                checkpoint: data,
                metrics: pb::EpochMetrics {
                    epoch: m.epoch as u32,
                    success_rate: m.train_success,
                    epsilon: m.epsilon,
                    loss: m.mean_loss.unwrap_or(f64::NAN),
                    wall_time_s: m.wall_s,
                },
            })
            .map_err(JobError)
    }

    fn cancelled(&mut self) -> bool {
        self.job.cancelled()
    }
}

/// Rounds to 1e-6 (µm, µrad, µs): an uploaded trajectory's precision.
fn micro(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

/// The metrics of an episode beyond `EvalEpisode`'s that its stored
/// record shows (the dashboard's episode page): the goal, final pose and
/// error, pusher travel, control steps and MPC solve times.
pub fn episode_metrics(v: &mut serde_json::Value, e: &switchpush_core::executor::Episode) {
    let Some(map) = v.as_object_mut() else {
        return;
    };
    map.insert("goal".into(), json!(e.goal));
    map.insert("final_pose".into(), json!(e.final_pose));
    map.insert("final_error".into(), json!(e.final_error));
    map.insert("settled".into(), json!(e.settled));
    map.insert("pusher_travel".into(), json!(e.pusher_travel));
    map.insert("control_steps".into(), json!(e.control_steps));
    map.insert("mpc_solve_us".into(), json!(e.mpc_solve_us));
}

/// An episode's trajectory as `episode_json`'s `trajectory`.
pub fn trajectory_json(points: &[switchpush_core::executor::TrajectoryPoint]) -> serde_json::Value {
    points
        .iter()
        .map(|p| {
            json!({
                "t": micro(p.t),
                "pose": [micro(p.pose[0]), micro(p.pose[1]), micro(p.pose[2])],
                "pusher": [micro(p.pusher[0]), micro(p.pusher[1])],
                "round": p.round,
            })
        })
        .collect()
}

fn evaluate_job(job: &Job, object: Object, spec: &pb::EvaluateSpec, model: Option<Vec<u8>>) -> Result<Finish, String> {
    let ddpg = match &model {
        Some(data) => crate::ddpg_jobs::ddpg_policy(data, &object, "evaluate.model")?,
        None => None,
    };
    if spec.method == pb::Method::DdpgHer as i32 && ddpg.is_none() {
        return Err("evaluate.model: METHOD_DDPG_HER needs a DDPG-HER model".into());
    }
    let (exec_config, policy) = match model {
        _ if ddpg.is_some() => (ddpg.as_ref().map(|d| d.0).unwrap_or_default(), None),
        Some(data) => {
            let (mut exec, policy) = model_policy(&data, &object, "evaluate.model")?;
            if let Some(m) = core_method(spec.method) {
                exec.method = m;
            }
            (exec, Some(policy))
        }
        None => (
            ExecConfig {
                method: core_method(spec.method).unwrap_or_default(),
                ..ExecConfig::default()
            },
            None,
        ),
    };
    let exec_config = with_tolerances(
        exec_config,
        "evaluate",
        spec.goal_position_tolerance,
        spec.goal_angle_tolerance,
    )?;
    let selector_name = if ddpg.is_some() {
        format!("DDPG-HER model {}", spec.model)
    } else if policy.is_some() {
        format!("model {}", spec.model)
    } else if spec.selector.is_empty() {
        "greedy".to_string()
    } else {
        spec.selector.clone()
    };
    let random = match selector_name.as_str() {
        "greedy" => false,
        "random" => true,
        _ if policy.is_some() || ddpg.is_some() => false,
        other => return Err(format!("evaluate.selector: unknown selector {other:?}")),
    };
    // The server bounds this at submit; a worker checks again before
    // sizing anything by it.
    if spec.episodes as usize > TrainConfig::MAX_EVAL_EPISODES {
        return Err(format!(
            "evaluate.episodes: must be at most {}, got {}",
            TrainConfig::MAX_EVAL_EPISODES,
            spec.episodes
        ));
    }
    let exec = Executor::new(object, exec_config).map_err(|e| e.to_string())?;
    let config = EvalConfig {
        episodes: if spec.episodes == 0 {
            120
        } else {
            spec.episodes as usize
        },
        seed: spec.seed,
        ..EvalConfig::default()
    };
    // `eval::evaluate`, one episode at a time so each is reported.
    let mut episodes = Vec::with_capacity(config.episodes);
    for (index, (start, seed)) in eval::starts(&exec, &config)
        .map_err(|e| format!("{e}"))?
        .into_iter()
        .enumerate()
    {
        if job.cancelled() {
            return Err("cancelled".into());
        }
        // Recorded, for the trajectory: recording changes nothing else.
        let e = match &ddpg {
            Some((_, p)) => switchpush_core::learn::ddpg::simulate_episode(&exec, p, start, config.goal, seed, true)
                .map_err(|e| e.to_string())?,
            None => {
                let mut selector: Box<dyn Selector> = match &policy {
                    Some(p) => Box::new(p.clone()),
                    None if random => Box::new(RandomSelector::new(seed)),
                    None => Box::new(GreedySelector),
                };
                let run = exec.start(start, config.goal, seed, true).map_err(|e| e.to_string())?;
                exec.run_to_end(run, selector.as_mut()).map_err(|e| e.to_string())?
            }
        };
        let ep = EvalEpisode::of(start, seed, &e);
        let mut v = serde_json::to_value(&ep).map_err(|e| e.to_string())?;
        v["rounds"] = serde_json::to_value(&e.rounds).unwrap_or(json!([]));
        v["trajectory"] = trajectory_json(&e.trajectory);
        v["tolerance"] = tolerance_json(exec.config());
        episode_metrics(&mut v, &e);
        reasons::annotate(&mut v, &e);
        job.send(Msg::Episode {
            // Its index: a re-leased evaluation's episodes replace the
            // earlier attempt's, one per index.
            upload: pb::UploadEpisodeRequest {
                episode_json: v.to_string(),
                index: Some(index as u32),
                ..Default::default()
            },
            result: episode_result(&ep, false),
        })?;
        episodes.push(ep);
    }
    let summary = eval::summarise(&episodes);
    let mut v = json!(summary);
    v["object"] = json!(exec.object().name());
    v["selector"] = json!(selector_name);
    v["method"] = if ddpg.is_some() {
        json!("ddpg-her")
    } else {
        json!(exec.config().method)
    };
    v["seed"] = json!(spec.seed);
    v["tolerance"] = tolerance_json(exec.config());
    Ok(Finish {
        result_json: v.to_string(),
        model: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::sync::mpsc;

    #[test]
    fn train_config_json_takes_worker_keys_and_defaults() {
        let (c, n, s) = parse_train_config(r#"{"episodes_per_epoch": 3, "eval_episodes": 5}"#).unwrap();
        assert_eq!(c.episodes_per_epoch, 3);
        assert_eq!((n, s), (Some(5), None));
        assert_eq!(parse_train_config("").unwrap().0, TrainConfig::default());
        assert!(
            parse_train_config(r#"{"nope": 1}"#)
                .unwrap_err()
                .starts_with("train.config_json")
        );
        assert!(parse_train_config("[1]").is_err());
        // Issue 11: the 88 GB allocation is refused, naming the key.
        let e = parse_train_config(r#"{"eval_episodes": 1000000000, "episodes_per_epoch": 1}"#).unwrap_err();
        assert!(e.starts_with("train.config_json.eval_episodes:"), "{e}");
    }

    #[test]
    fn builtin_objects_round_trip_through_the_proto() {
        let o = pb::ObjectVersion {
            name: "T".into(),
            builtin: true,
            ..Default::default()
        };
        assert_eq!(object_from_proto(&o).unwrap().name(), "T");
    }

    #[test]
    fn trajectories_upload_in_the_servers_format_rounded_to_micro_units() {
        let p = switchpush_core::executor::TrajectoryPoint {
            t: 0.123_456_789,
            pose: [0.1, -0.000_000_4, 1.234_567_89],
            pusher: [1.000_000_6, 2.0],
            round: 3,
        };
        let v = trajectory_json(&[p]);
        assert_eq!(
            v,
            json!([{"t": 0.123457, "pose": [0.1, -0.0, 1.234568], "pusher": [1.000001, 2.0], "round": 3}])
        );
    }

    #[test]
    fn tolerances_reach_the_exec_config_and_zero_means_the_papers() {
        let e = with_tolerances(ExecConfig::default(), "evaluate", 0.002, 0.5_f64.to_radians()).unwrap();
        assert_eq!((e.goal_position, e.goal_angle), (0.002, 0.5_f64.to_radians()));
        let trained = ExecConfig {
            goal_position: 0.05,
            ..ExecConfig::default()
        };
        let e = with_tolerances(trained, "evaluate", 0.0, 0.0).unwrap();
        assert_eq!((e.goal_position, e.goal_angle), (0.015, 0.0436));
        let err = with_tolerances(ExecConfig::default(), "evaluate", -1.0, 0.0).unwrap_err();
        assert!(err.starts_with("evaluate.goal_position_tolerance:"), "{err}");
    }

    /// An evaluation's executor takes the task's tolerances (0: the
    /// paper's), and every uploaded episode and the result say which were
    /// used (read back from the executor that ran the episodes).
    #[test]
    fn an_evaluation_uses_and_records_the_tasks_tolerances() {
        let run = |position: f64| {
            let (tx, mut rx) = mpsc::channel(1024);
            let job = Job::for_test(tx);
            let spec = pb::EvaluateSpec {
                object: "T".into(),
                episodes: 1,
                seed: 3,
                goal_position_tolerance: position,
                goal_angle_tolerance: 0.5,
                ..Default::default()
            };
            let object = Object::builtin("T").unwrap();
            let finish = evaluate_job(&job, object, &spec, None).unwrap();
            drop(job);
            let mut uploads = Vec::new();
            while let Some(m) = rx.blocking_recv() {
                if let Msg::Episode { upload, .. } = m {
                    let mut v = serde_json::from_str::<serde_json::Value>(&upload.episode_json).unwrap();
                    v["upload_index"] = json!(upload.index);
                    uploads.push(v);
                }
            }
            let result: serde_json::Value = serde_json::from_str(&finish.result_json).unwrap();
            (uploads, result)
        };
        let (uploads, result) = run(0.1);
        assert_eq!(uploads.len(), 1);
        assert_eq!(uploads[0]["upload_index"], json!(0));
        assert_eq!(uploads[0]["tolerance"], json!({"position": 0.1, "angle": 0.5}));
        assert_eq!(result["tolerance"], json!({"position": 0.1, "angle": 0.5}));
        assert!(uploads[0]["end"].is_string());
        let (uploads, _) = run(0.0);
        assert_eq!(uploads[0]["tolerance"], json!({"position": 0.015, "angle": 0.5}));
    }
}
