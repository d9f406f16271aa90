//! A stand-alone worker holding only the worker token, on both stores:
//!
//! - `worker_token_alone_runs_custom_object_tasks_and_episodes_keep_trajectories`:
//!   it trains and evaluates a custom object; its episodes come back (SDK
//!   and REST) with their trajectories; the worker is listed; the worker
//!   token is refused by the client API.

use crate::{Service, StoreKind, WORKER, collect, rest_get, spawn_worker, step, train_spec};
use serde_json::{Value, json};
use std::time::Duration;
use switchpush_sdk::proto::{self as pb, task_event::Event};
use switchpush_sdk::{Client, SdkError};

on_both_stores!(worker_token_alone_runs_custom_object_tasks_and_episodes_keep_trajectories);

async fn worker_token_alone_runs_custom_object_tasks_and_episodes_keep_trajectories(store: StoreKind) {
    let svc = Service::start("worker-token", store).await;
    let c = svc.client().await;
    // A custom object the worker can only read through the worker API.
    let (hx, hy) = (0.04, 0.04);
    step(
        "register",
        10,
        c.register_object(pb::RegisterObjectRequest {
            name: "tile".into(),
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
    let config = svc.worker("w-alone", 10);
    assert_eq!(config.token.as_deref(), Some(WORKER));
    let worker = spawn_worker(config);

    // A model for it, trained by that worker (1 epoch, no final evaluation).
    // The legacy JSON form of the configuration.
    let mut spec = train_spec("tile", 1, 1);
    spec.config = None;
    spec.config_json = json!({
        "episodes_per_epoch": 1,
        "optimizer": {"kind": "adam", "learning_rate": 1e-3},
        "net": {"hidden": [16, 16]},
        "warmup": 8,
        "batch_size": 8,
        "updates_per_step": 1,
        "eval_episodes": 0,
    })
    .to_string();
    let train = step("submit train", 10, c.submit_train(spec)).await.unwrap();
    let trained = step("train", 60, c.wait_for_task(&train.id, Duration::from_secs(60)))
        .await
        .unwrap();
    assert_eq!(trained.state(), pb::TaskState::Succeeded, "{}", trained.error);
    assert_eq!(trained.worker_id, "w-alone");

    // Evaluate the model: the worker reads the object and downloads the model.
    let eval = step(
        "submit evaluate",
        10,
        c.submit_evaluate(pb::EvaluateSpec {
            object: "tile".into(),
            model: trained.model_version.clone(),
            episodes: 3,
            seed: 2,
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let done = step("evaluate", 60, c.wait_for_task(&eval.id, Duration::from_secs(60)))
        .await
        .unwrap();
    assert_eq!(done.state(), pb::TaskState::Succeeded, "{}", done.error);
    let summary: Value = serde_json::from_str(&done.result_json).unwrap();
    assert_eq!(summary["object"], "tile");
    assert_eq!(summary["episodes"], 3);

    // The episodes, by pages of two, match the task's episode events.
    let events = collect(&c, &eval.id, 10).await;
    let results: Vec<&pb::EpisodeResult> = events
        .iter()
        .filter_map(|e| match &e.event {
            Some(Event::Episode(r)) => Some(r),
            _ => None,
        })
        .collect();
    let p1 = step("episodes page 1", 10, c.list_episodes(&eval.id, 2, ""))
        .await
        .unwrap();
    assert_eq!(p1.episodes.len(), 2);
    let p2 = step("episodes page 2", 10, c.list_episodes(&eval.id, 2, &p1.next_page_token))
        .await
        .unwrap();
    assert!(p2.next_page_token.is_empty());
    let listed: Vec<pb::Episode> = p1.episodes.into_iter().chain(p2.episodes).collect();
    assert_eq!(
        listed,
        step("all episodes", 10, c.all_episodes(&eval.id)).await.unwrap()
    );
    assert_eq!(
        listed.iter().map(|e| e.id.as_str()).collect::<Vec<_>>(),
        results.iter().map(|r| r.episode_id.as_str()).collect::<Vec<_>>()
    );
    for (e, r) in listed.iter().zip(&results) {
        assert_eq!(e.success, r.success);
        assert!(!e.live && e.cell_id.is_empty() && e.abort_reason.is_empty());
        assert_eq!((e.object.as_str(), e.object_version), ("tile", 1));
        assert!(e.trajectory_points > 0, "{e:?}");
        assert!(e.trajectory.is_empty());
        let m: Value = serde_json::from_str(&e.metrics_json).unwrap();
        assert_eq!(m["decisions"].as_u64(), Some(u64::from(r.decisions)));
    }

    // One of them in full: a trajectory in time order, over its rounds,
    // ending where the episode's path ended.
    let full = step("get episode", 10, c.get_episode(&listed[0].id)).await.unwrap();
    assert_eq!(full.trajectory.len() as u32, full.trajectory_points);
    assert_eq!(full.trajectory.len() as u32, listed[0].trajectory_points);
    assert!(full.trajectory.windows(2).all(|w| w[0].t <= w[1].t));
    let rounds: Vec<Value> = serde_json::from_str(&full.rounds_json).unwrap();
    assert!(!rounds.is_empty());
    assert!(full.trajectory.iter().all(|p| (p.round as usize) < rounds.len()));
    let path: f64 = full
        .trajectory
        .windows(2)
        .map(|w| {
            let (a, b) = (w[0].pose.unwrap(), w[1].pose.unwrap());
            (b.x - a.x).hypot(b.y - a.y)
        })
        .sum();
    // (Each point is rounded to 1e-6.)
    let tol = 2e-6 * full.trajectory.len() as f64 + 1e-9;
    assert!(
        (path - results[0].path_length).abs() < tol,
        "{path} vs {}",
        results[0].path_length
    );
    let m: Value = serde_json::from_str(&full.metrics_json).unwrap();
    let start = full.trajectory[0].pose.unwrap();
    assert!((start.x - m["start"][0].as_f64().unwrap()).abs() < 1e-5, "{m}");

    // REST has the same.
    let (status, rest) = rest_get(svc.http, &format!("/api/v1/episodes/{}", full.id)).await;
    assert_eq!(status, 200, "{rest}");
    assert_eq!(rest["trajectory"].as_array().unwrap().len(), full.trajectory.len());
    assert_eq!(rest["rounds_json"], full.rounds_json.as_str());
    let (status, page) = rest_get(svc.http, &format!("/api/v1/tasks/{}/episodes", eval.id)).await;
    assert_eq!(status, 200, "{page}");
    assert_eq!(page["episodes"].as_array().unwrap().len(), 3);

    // The worker is listed.
    let workers = step("workers", 10, c.list_workers()).await.unwrap();
    assert!(workers.iter().any(|w| w.id == "w-alone"), "{workers:?}");
    let (status, rest) = rest_get(svc.http, "/api/v1/workers").await;
    assert_eq!(status, 200, "{rest}");
    assert!(rest["workers"].as_array().unwrap().iter().any(|w| w["id"] == "w-alone"));

    // The worker token is still refused by the client API.
    let as_worker = step(
        "connect as worker",
        10,
        Client::connect(&svc.url(), Some(WORKER.into())),
    )
    .await
    .unwrap();
    let mut raw = as_worker.tasks();
    let e = step(
        "worker submits",
        10,
        raw.submit_task(pb::SubmitTaskRequest {
            spec: Some(pb::submit_task_request::Spec::Evaluate(pb::EvaluateSpec {
                object: "tile".into(),
                ..Default::default()
            })),
            idempotency_key: String::new(),
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), switchpush_sdk::Code::PermissionDenied, "{e:?}");
    let e = step("worker lists episodes", 10, as_worker.list_episodes(&eval.id, 0, ""))
        .await
        .unwrap_err();
    assert!(matches!(e, SdkError::Unauthenticated { .. }), "{e:?}");

    worker.stop().await;
    svc.stop().await;
}
