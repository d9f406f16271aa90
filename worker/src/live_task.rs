//! `LIVE_EPISODE` tasks: one episode on a lab cell over zenoh, run by the
//! live executor ([`crate::live`]) on a dedicated OS thread at the
//! process's priority (never lowered like training), on a live slot that
//! training never takes ([`crate::lease`]).

use crate::jobs::{
    episode_metrics, episode_result, fetch_model_version, fetch_object, model_policy, tolerance_json, trajectory_json,
    with_tolerances,
};
use crate::supervise::{Finish, JobFn, Msg, Outcome, supervise};
use crate::threads::JobPriority;
use crate::{Ctx, live, reasons};
use serde_json::json;
use std::sync::Arc;
use switchpush_core::eval::EvalEpisode;
use switchpush_core::executor::{ExecConfig, GreedySelector, Selector};
use switchpush_proto::v1 as pb;
use tokio::sync::watch;

/// Runs a `LIVE_EPISODE` task (leased only on a live slot) on its cell
/// over zenoh: fetches the object and model, opens the cell
/// ([`live::CellLink`]), runs one episode from wherever the object is to
/// the goal, with the task's goal tolerances, on a dedicated thread under
/// [`supervise`] (heartbeats; a cancel from the API halts the pusher), and
/// uploads the episode with its trajectory, marked live with its cell, its
/// `end`, its `reason` and, when aborted, its (never empty) abort reason.
///
/// The task succeeds when the episode ran to an end (its `success` says
/// whether the object reached the goal); it fails when the episode was
/// aborted (stale mocap, a lost cell, a refused command), with the reason;
/// it is cancelled on a cancel.
pub(crate) async fn run_live_task(
    ctx: &Arc<Ctx>,
    task: &pb::Task,
    spec: &pb::LiveEpisodeSpec,
    lease_id: &str,
    stop: watch::Receiver<bool>,
) -> Outcome {
    match prepare_live(ctx, task, spec).await {
        Ok(job) => supervise(ctx, lease_id, stop, JobPriority::Live, job).await,
        Err(e) => Outcome::Failed(e),
    }
}

async fn prepare_live(ctx: &Arc<Ctx>, task: &pb::Task, spec: &pb::LiveEpisodeSpec) -> Result<JobFn, String> {
    switchpush_cell::keys::validate_cell_id(&spec.cell_id).map_err(|e| format!("live_episode.{e}"))?;
    let Some(goal) = spec.goal.as_ref() else {
        return Err("live_episode.goal: is missing".into());
    };
    let goal = switchpush_core::Pose::new(goal.x, goal.y, goal.theta);
    // Checked before any network call, as the cell id and goal.
    with_tolerances(
        ExecConfig::default(),
        "live_episode",
        spec.goal_position_tolerance,
        spec.goal_angle_tolerance,
    )?;
    let object = fetch_object(ctx, &spec.object, spec.object_version).await?;
    let (exec, policy, ddpg) = if spec.model.is_empty() {
        (ExecConfig::default(), None, None)
    } else {
        let data = fetch_model_version(ctx, &spec.model, Some(&spec.object))
            .await
            .map_err(|e| format!("live_episode.model: downloading {}: {e}", spec.model))?;
        match crate::ddpg_jobs::ddpg_policy(&data, &object, "live_episode.model")? {
            Some((exec, policy)) => (exec, None, Some(policy)),
            None => {
                let (exec, policy) = model_policy(&data, &object, "live_episode.model")?;
                (exec, Some(policy), None)
            }
        }
    };
    let exec = with_tolerances(
        exec,
        "live_episode",
        spec.goal_position_tolerance,
        spec.goal_angle_tolerance,
    )?;
    let session = ctx
        .config
        .zenoh
        .open()
        .await
        .map_err(|e| format!("opening zenoh: {e}"))?;
    let live_config = ctx.config.live.clone();
    let cell_id = spec.cell_id.clone();
    let model = spec.model.clone();
    let task_id = task.id.clone();
    tracing::info!(task = %task.id, cell = %cell_id, "live episode");
    Ok(Box::new(move |job| {
        let mut link = live::CellLink::open(&session, &cell_id, live_config).map_err(|e| e.to_string())?;
        link.set_cancel_flag(job.cancel.clone());
        let start = link.latest_pose();
        let r = match &ddpg {
            Some(p) => live::run_live_ddpg_episode(&mut link, &object, goal, p, exec),
            None => {
                let mut selector: Box<dyn Selector> = match policy {
                    Some(p) => Box::new(p),
                    None => Box::new(GreedySelector),
                };
                live::run_live_episode(&mut link, &object, goal, selector.as_mut(), exec)
            }
        }
        .map_err(|e| e.to_string())?;
        let e = &r.episode;
        reasons::log_end(&format!("task {task_id}: live episode on cell {cell_id}"), e);
        let abort_reason = reasons::abort_reason(e);
        let ep = EvalEpisode::of(start, 0, e);
        let mut v = serde_json::to_value(&ep).map_err(|e| e.to_string())?;
        episode_metrics(&mut v, e);
        v["tolerance"] = tolerance_json(&exec);
        v["rounds"] = serde_json::to_value(&e.rounds).unwrap_or(json!([]));
        v["trajectory"] = trajectory_json(&e.trajectory);
        v["latency_us"] = json!(r.latency);
        reasons::annotate(&mut v, e);
        job.send(Msg::Episode {
            upload: pb::UploadEpisodeRequest {
                episode_json: v.to_string(),
                live: true,
                cell_id: cell_id.clone(),
                abort_reason: abort_reason.clone().unwrap_or_default(),
                // A live task's one episode.
                index: Some(0),
                ..Default::default()
            },
            result: episode_result(&ep, true),
        })?;
        if let Some(reason) = abort_reason {
            return Err(format!("the live episode was aborted: {reason}"));
        }
        let mut result = json!({
            "success": e.success,
            "cell": cell_id,
            "model": model,
            "decisions": e.decisions,
            "path_length": e.path_length,
            "final_pose": e.final_pose,
            "wall_time_s": e.wall_time_s,
            "latency_us": r.latency,
            "tolerance": tolerance_json(&exec),
        });
        reasons::annotate(&mut result, e);
        Ok(Finish {
            result_json: result.to_string(),
            model: None,
        })
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;
    use switchpush_proto::v1::worker_service_client::WorkerServiceClient;
    use switchpush_sdk::Bearer;
    use tonic::service::interceptor::InterceptedService;

    /// A live task with a bad spec fails naming the field, before any
    /// network call (the server here does not exist).
    #[tokio::test]
    async fn a_bad_live_task_fails_naming_the_field() {
        let config = crate::WorkerConfig::new("http://127.0.0.1:1");
        let channel = switchpush_sdk::lazy_channel(&config.server).unwrap();
        let worker = WorkerServiceClient::new(InterceptedService::new(channel, Bearer::new(None).unwrap()));
        let ctx = Arc::new(Ctx { config, worker });
        let goal = Some(pb::Pose {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        });
        for (spec, want) in [
            (
                pb::LiveEpisodeSpec {
                    cell_id: "cell-1".into(),
                    object: "T".into(),
                    ..Default::default()
                },
                "live_episode.goal: is missing",
            ),
            (
                pb::LiveEpisodeSpec {
                    cell_id: "a/b".into(),
                    object: "T".into(),
                    goal,
                    ..Default::default()
                },
                "live_episode.cell_id:",
            ),
            (
                pb::LiveEpisodeSpec {
                    cell_id: "cell-1".into(),
                    object: "T".into(),
                    goal,
                    goal_angle_tolerance: f64::NAN,
                    ..Default::default()
                },
                "live_episode.goal_angle_tolerance:",
            ),
        ] {
            let task = pb::Task {
                id: "t1".into(),
                spec: Some(pb::task::Spec::LiveEpisode(spec.clone())),
                ..Default::default()
            };
            let (_tx, rx) = watch::channel(false);
            let out = tokio::time::timeout(Duration::from_secs(10), run_live_task(&ctx, &task, &spec, "lease", rx))
                .await
                .expect("in time");
            match out {
                Outcome::Failed(e) => assert!(e.starts_with(want), "{e}"),
                _ => panic!("expected a failure"),
            }
        }
    }
}
