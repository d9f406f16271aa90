//! Training through the service, each on both stores:
//!
//! - `train_watch_download_evaluate_plan_and_rest_agree`: register a box,
//!   train it (2 epochs), watch the task to the end, fetch, download and
//!   evaluate the model version, plan with it, and read the task and the
//!   model version over REST.
//! - `training_to_the_targets_stops_at_the_cap_saying_why`.
//! - `a_ddpg_her_model_trains_evaluates_and_refuses_to_plan`.

use crate::{Service, StoreKind, collect, describe, rest_get, spawn_worker, step, train_spec};
use serde_json::{Value, json};
use std::time::Duration;
use switchpush_sdk::SdkError;
use switchpush_sdk::proto::{self as pb, task_event::Event};

on_both_stores!(
    train_watch_download_evaluate_plan_and_rest_agree,
    training_to_the_targets_stops_at_the_cap_saying_why,
    a_ddpg_her_model_trains_evaluates_and_refuses_to_plan,
);

async fn train_watch_download_evaluate_plan_and_rest_agree(store: StoreKind) {
    let svc = Service::start("main", store).await;
    let c = svc.client().await;
    let worker = spawn_worker(svc.worker("w-main", 10));

    // A custom object: a 10 cm × 6 cm box.
    let (hx, hy) = (0.05, 0.03);
    let boxed = step(
        "register",
        10,
        c.register_object(pb::RegisterObjectRequest {
            name: "box".into(),
            polygon: [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
                .iter()
                .map(|&(x, y)| pb::Vec2 { x, y })
                .collect(),
            generate_push_points: 4,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    assert_eq!((boxed.name.as_str(), boxed.version), ("box", 1));
    assert_eq!(boxed.push_points.len(), 4);
    let listed = step("list objects", 10, c.list_objects()).await.unwrap();
    assert!(listed.iter().any(|o| o.name == "box") && listed.iter().any(|o| o.name == "T"));

    // Train, watching from the start.
    let task = step("submit train", 10, c.submit_train(train_spec("box", 2, 1)))
        .await
        .unwrap();
    let events = collect(&c, &task.id, 40).await;
    let kinds: Vec<String> = events.iter().map(describe).collect();
    let seqs: Vec<u64> = events.iter().map(|e| e.seq).collect();
    assert_eq!(seqs, (1..=events.len() as u64).collect::<Vec<_>>());
    let epochs: Vec<&String> = kinds.iter().filter(|k| k.starts_with("epoch:")).collect();
    assert_eq!(epochs, ["epoch:1", "epoch:2"], "{kinds:?}");
    assert_eq!(kinds.last().unwrap(), "state:TASK_STATE_SUCCEEDED", "{kinds:?}");
    let done = step("get task", 10, c.get_task(&task.id)).await.unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    assert_eq!(done.worker_id, "w-main");
    let result: Value = serde_json::from_str(&done.result_json).unwrap();
    assert_eq!(result["epochs"], 2);
    assert_eq!(result["final_eval"]["episodes"], 2);
    assert_eq!(result["outcome"], "trained the 2 epochs asked for", "{result}");

    // The model version, its metrics, its bytes.
    let models = step("list models", 10, c.list_models(Some("box"))).await.unwrap();
    assert_eq!(models.len(), 1);
    let model = step("get model", 10, c.get_model(&done.model_version)).await.unwrap();
    assert_eq!(model, models[0]);
    assert_eq!((model.object.as_str(), model.object_version, model.seed), ("box", 1, 3));
    assert_eq!(model.task_id, task.id);
    let metrics: Value = serde_json::from_str(&model.metrics_json).unwrap();
    assert_eq!(metrics["epochs"], 2, "{metrics}");
    let bytes = step("download", 10, c.download_model(&model.id)).await.unwrap();
    assert_eq!(bytes.len() as u64, model.size_bytes);
    let file = switchpush_core::learn::ModelFile::parse(std::str::from_utf8(&bytes).unwrap(), "download").unwrap();
    assert_eq!(file.object.name, "box");
    assert_eq!(file.config.episodes_per_epoch, 1);
    let aliased = step("alias", 10, c.set_alias(&model.id, "production")).await.unwrap();
    assert_eq!(aliased.aliases, ["production"]);
    let e = step("unknown model", 10, c.download_model("nope")).await.unwrap_err();
    assert!(
        matches!(e, SdkError::NotFound { .. } | SdkError::InvalidArgument { .. }),
        "{e:?}"
    );

    // Evaluate it.
    let eval = step(
        "submit evaluate",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "box".into(),
            model: model.id.clone(),
            episodes: 2,
            seed: 5,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let done_eval = step("wait evaluate", 40, c.wait_for_task(&eval.id, Duration::from_secs(40)))
        .await
        .unwrap();
    assert_eq!(done_eval.state(), pb::TaskState::Succeeded, "{}", done_eval.error);
    let summary: Value = serde_json::from_str(&done_eval.result_json).unwrap();
    assert_eq!(summary["episodes"], 2, "{summary}");
    assert_eq!(summary["object"], "box");
    let rate = summary["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate));
    let eval_events = collect(&c, &eval.id, 10).await;
    let episodes: Vec<&pb::EpisodeResult> = eval_events
        .iter()
        .filter_map(|e| match &e.event {
            Some(Event::Episode(r)) => Some(r),
            _ => None,
        })
        .collect();
    assert_eq!(episodes.len(), 2);
    assert!(episodes.iter().all(|r| !r.episode_id.is_empty()));
    let successes = episodes.iter().filter(|r| r.success).count() as f64;
    assert!((successes / 2.0 - rate).abs() < 1e-9);

    // Plan with it, by alias.
    let plan = step(
        "plan",
        10,
        c.plan(pb::PlanRequest {
            object: "box".into(),
            pose: Some(pb::Pose {
                x: 0.1,
                y: -0.05,
                theta: 0.5,
            }),
            goal: Some(pb::Pose::default()),
            model: "production".into(),
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    assert!(boxed.push_points.iter().any(|p| p.id == plan.push_point), "{plan:?}");
    assert_eq!(plan.q_values.len(), 4);
    assert!(!plan.inputs.is_empty());

    // REST: the same task and model version.
    let (status, t) = rest_get(svc.http, &format!("/api/v1/tasks/{}", task.id)).await;
    assert_eq!(status, 200, "{t}");
    assert_eq!(t["id"], task.id.as_str());
    assert_eq!(t["state"], "TASK_STATE_SUCCEEDED");
    assert_eq!(t["model_version"], done.model_version.as_str());
    assert_eq!(t["result_json"], done.result_json.as_str());
    assert_eq!(t["attempts"], done.attempts);
    let (status, m) = rest_get(svc.http, &format!("/api/v1/models/{}", model.id)).await;
    assert_eq!(status, 200, "{m}");
    assert_eq!(m["sha256"], model.sha256.as_str());
    assert_eq!(m["metrics_json"], model.metrics_json.as_str());
    assert_eq!(m["size_bytes"], model.size_bytes);
    assert_eq!(m["aliases"], json!(["production"]));

    worker.stop().await;
    svc.stop().await;
}

/// Issue 13: trained to the targets (no epoch count), a task that does not
/// meet them within its cap ends there and says so.
async fn training_to_the_targets_stops_at_the_cap_saying_why(store: StoreKind) {
    let svc = Service::start("cap", store).await;
    let c = svc.client().await;
    let worker = spawn_worker(svc.worker("w-cap", 10));
    let mut spec = train_spec("T", 0, 1);
    spec.config = None;
    spec.config_json = serde_json::json!({
        "episodes_per_epoch": 1, "eval_episodes": 0,
        "targets": {"max_epochs": 2, "train_success": 1.0, "screen_episodes": 1, "eval_episodes": 1}
    })
    .to_string();
    let task = step("submit train", 10, c.submit_train(spec)).await.unwrap();
    let done = step("train", 120, c.wait_for_task(&task.id, Duration::from_secs(110)))
        .await
        .unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    let result: Value = serde_json::from_str(&done.result_json).unwrap();
    assert_eq!(
        (result["epochs"].as_u64(), result["targets_met"].as_bool()),
        (Some(2), Some(false)),
        "{result}"
    );
    let outcome = result["outcome"].as_str().unwrap();
    assert!(
        outcome.starts_with("stopped at the cap of 2 epochs without meeting the targets"),
        "{outcome}"
    );
    worker.stop().await;
    svc.stop().await;
}

/// Issue 13: the DDPG-HER baseline through the service: a train task
/// stores a model version of method `ddpg_her`; an evaluation runs it; it
/// cannot plan a push point; its configuration is checked at submit.
async fn a_ddpg_her_model_trains_evaluates_and_refuses_to_plan(store: StoreKind) {
    let svc = Service::start("ddpg", store).await;
    let c = svc.client().await;
    let worker = spawn_worker(svc.worker("w-ddpg", 10));
    let config = serde_json::json!({
        "hidden": [16, 16], "batch_size": 32, "episode_steps": 20, "cycles_per_epoch": 2,
        "updates_per_cycle": 3, "test_episodes": 1, "eval_episodes": 2
    });
    // Refused at submit, naming the field: a typed (DQN) config, a bad key.
    let mut bad = train_spec("T", 2, 1);
    bad.method = pb::Method::DdpgHer as i32;
    let e = step("typed config", 10, c.submit_train(bad.clone())).await.unwrap_err();
    assert!(
        matches!(&e, SdkError::InvalidArgument { field: Some(f), .. } if f == "train.config"),
        "{e:?}"
    );
    bad.config = None;
    bad.config_json = r#"{"tau": 2}"#.into();
    let e = step("bad key", 10, c.submit_train(bad.clone())).await.unwrap_err();
    assert!(
        matches!(&e, SdkError::InvalidArgument { field: Some(f), .. } if f == "train.config_json.tau"),
        "{e:?}"
    );
    bad.config_json = config.to_string();
    let task = step("submit train", 10, c.submit_train(bad)).await.unwrap();
    let done = step("train", 120, c.wait_for_task(&task.id, Duration::from_secs(110)))
        .await
        .unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    let result: Value = serde_json::from_str(&done.result_json).unwrap();
    assert_eq!(
        (
            result["method"].as_str(),
            result["epochs"].as_u64(),
            result["final_eval"]["episodes"].as_u64()
        ),
        (Some("ddpg-her"), Some(2), Some(2)),
        "{result}"
    );
    assert_eq!(result["outcome"], "trained the 2 epochs asked for");
    let model = step("get model", 10, c.get_model(&done.model_version)).await.unwrap();
    assert_eq!(model.method(), pb::Method::DdpgHer);
    let bytes = step("download", 10, c.download_model(&model.id)).await.unwrap();
    let file = switchpush_core::learn::ddpg::DdpgModelFile::parse(std::str::from_utf8(&bytes).unwrap(), "d").unwrap();
    assert_eq!((file.config.hidden.clone(), file.metrics.epochs), (vec![16, 16], 2));
    let (status, m) = rest_get(svc.http, &format!("/api/v1/models/{}", model.id)).await;
    assert_eq!((status, m["method"].as_str()), (200, Some("METHOD_DDPG_HER")), "{m}");

    // Evaluated by the worker as a DDPG-HER policy; without a model the
    // method is refused.
    let eval = step(
        "submit evaluate",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "T".into(),
            model: model.id.clone(),
            episodes: 2,
            seed: 5,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let done_eval = step("wait evaluate", 60, c.wait_for_task(&eval.id, Duration::from_secs(60)))
        .await
        .unwrap();
    assert_eq!(done_eval.state(), pb::TaskState::Succeeded, "{}", done_eval.error);
    let r: Value = serde_json::from_str(&done_eval.result_json).unwrap();
    assert_eq!(
        (r["method"].as_str(), r["episodes"].as_u64()),
        (Some("ddpg-her"), Some(2)),
        "{r}"
    );
    let e = step(
        "evaluate without a model",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "T".into(),
            method: pb::Method::DdpgHer as i32,
            ..Default::default()
        }),
    )
    .await
    .unwrap_err();
    assert!(
        matches!(&e, SdkError::InvalidArgument { field: Some(f), .. } if f == "evaluate.model"),
        "{e:?}"
    );
    // It chooses no push point, so it cannot plan one.
    let e = step(
        "plan",
        10,
        c.plan(pb::PlanRequest {
            object: "T".into(),
            pose: Some(pb::Pose {
                x: 0.1,
                y: 0.0,
                theta: 0.0,
            }),
            goal: Some(pb::Pose::default()),
            model: model.id.clone(),
            ..Default::default()
        }),
    )
    .await
    .unwrap_err();
    assert!(e.to_string().contains("DDPG-HER"), "{e}");
    worker.stop().await;
    svc.stop().await;
}
