//! TaskService: submit, get, list with filters and pages, cancel; and
//! training configurations (JSON or typed) checked whole at submit.

use crate::common::*;
use crate::{clients, evaluate, train};
use switchpush_proto::v1 as pb;
use tonic::Code;

#[tokio::test]
async fn tasks_submit_get_list_filter_cancel() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let a = step("submit", c.tasks.submit_task(train("T")))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(a.state, pb::TaskState::Queued as i32);
    assert_eq!(a.kind, pb::TaskKind::Train as i32);
    let Some(pb::task::Spec::Train(spec)) = &a.spec else {
        panic!("train spec expected")
    };
    assert_eq!(spec.object_version, 1, "the latest version is resolved at submission");
    assert_eq!(spec.method, pb::Method::SpMpc as i32);
    let b = step("submit", c.tasks.submit_task(evaluate("L")))
        .await
        .unwrap()
        .into_inner();
    let got = step("get", c.tasks.get_task(pb::GetTaskRequest { id: a.id.clone() }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(got, a);

    let e = step("submit", c.tasks.submit_task(train("hexagon"))).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(e.message(), "train.object: unknown object \"hexagon\"");
    let e = step(
        "submit",
        c.tasks.submit_task(pb::SubmitTaskRequest {
            spec: None,
            idempotency_key: String::new(),
        }),
    )
    .await
    .unwrap_err();
    assert!(e.message().starts_with("spec:"), "{}", e.message());
    let mut bad = evaluate("T");
    if let Some(pb::submit_task_request::Spec::Evaluate(s)) = &mut bad.spec {
        s.selector = "clairvoyant".into();
    }
    let e = step("submit", c.tasks.submit_task(bad)).await.unwrap_err();
    assert!(e.message().starts_with("evaluate.selector:"), "{}", e.message());

    let mut keyed = evaluate("T");
    keyed.idempotency_key = "abc".into();
    let k1 = step("submit", c.tasks.submit_task(keyed.clone()))
        .await
        .unwrap()
        .into_inner();
    let k2 = step("submit", c.tasks.submit_task(keyed)).await.unwrap().into_inner();
    assert_eq!(k1.id, k2.id);

    let all = step("list", c.tasks.list_tasks(pb::ListTasksRequest::default()))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        all.tasks.iter().map(|t| t.id.as_str()).collect::<Vec<_>>(),
        vec![&k1.id, &b.id, &a.id]
    );
    let trains = step(
        "list",
        c.tasks.list_tasks(pb::ListTasksRequest {
            kind: pb::TaskKind::Train as i32,
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(trains.tasks.len(), 1);
    let page = step(
        "list",
        c.tasks.list_tasks(pb::ListTasksRequest {
            page_size: 2,
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(page.tasks.len(), 2);
    let rest = step(
        "list",
        c.tasks.list_tasks(pb::ListTasksRequest {
            page_size: 2,
            page_token: page.next_page_token.clone(),
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(rest.tasks.len(), 1);
    assert!(rest.next_page_token.is_empty());

    let cancelled = step(
        "cancel",
        c.tasks.cancel_task(pb::CancelTaskRequest { id: b.id.clone() }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(cancelled.state, pb::TaskState::Cancelled as i32);
    let queued = step(
        "list",
        c.tasks.list_tasks(pb::ListTasksRequest {
            state: pb::TaskState::Queued as i32,
            ..Default::default()
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(queued.tasks.len(), 2);
    let e = step(
        "cancel",
        c.tasks.cancel_task(pb::CancelTaskRequest { id: "nope".into() }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    s.stop().await;
}

/// Issue 11: a training configuration is checked whole at submit, by the
/// parser the worker runs: unknown keys, unbounded counts, a goal outside
/// the workspace and a margin that leaves no room are refused, naming the
/// key; nothing is queued.
#[tokio::test]
async fn train_configs_are_checked_whole_at_submit() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let with_config = |config: &str| {
        let mut r = train("T");
        if let Some(pb::submit_task_request::Spec::Train(t)) = &mut r.spec {
            t.config_json = config.into();
        }
        r
    };
    let cases = [
        (
            r#"{"eval_episodes": 1000000000, "episodes_per_epoch": 1}"#,
            "train.config_json.eval_episodes",
        ),
        (r#"{"pusher_raduis": 0.01}"#, "train.config_json.pusher_raduis"),
        (
            r#"{"targets": {"eval_episode": 5}}"#,
            "train.config_json.targets.eval_episode",
        ),
        (r#"{"goal": [1e308, 0, 0]}"#, "train.config_json.goal"),
        (r#"{"goal": [0.4, 0.0, 0.0]}"#, "train.config_json.goal"),
        (r#"{"start_margin": 1}"#, "train.config_json.start_margin"),
        (
            r#"{"episodes_per_epoch": 100000}"#,
            "train.config_json.episodes_per_epoch",
        ),
        (r#"{"replay_capacity": 10000000}"#, "train.config_json.replay_capacity"),
        (r#"{"batch_size": 65536}"#, "train.config_json.batch_size"),
        (r#"{"warmup": 1000000}"#, "train.config_json.warmup"),
        (r#"{"updates_per_step": 1000}"#, "train.config_json.updates_per_step"),
        (r#"{"target_update": 100000000}"#, "train.config_json.target_update"),
        (
            r#"{"epsilon_decay_epochs": 1000000000}"#,
            "train.config_json.epsilon_decay_epochs",
        ),
        (r#"{"net": {"hidden": [1024, 1024]}}"#, "train.config_json.net.hidden"),
        (
            r#"{"targets": {"eval_episodes": 1000000}}"#,
            "train.config_json.targets.eval_episodes",
        ),
        (
            r#"{"targets": {"screen_episodes": 1000000}}"#,
            "train.config_json.targets.screen_episodes",
        ),
        (
            r#"{"targets": {"max_epochs": 1000000}}"#,
            "train.config_json.targets.max_epochs",
        ),
        (r#"{"batch_size": "lots"}"#, "train.config_json.batch_size"),
        ("[]", "train.config_json"),
    ];
    for (config, field) in cases {
        let e = step("submit", c.tasks.submit_task(with_config(config)))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{config}: {}", e.message());
        assert!(
            e.message().starts_with(&format!("{field}: ")),
            "{config}: {}",
            e.message()
        );
    }
    let mut long = train("T");
    if let Some(pb::submit_task_request::Spec::Train(t)) = &mut long.spec {
        t.epochs = 10_001;
    }
    let e = step("submit", c.tasks.submit_task(long)).await.unwrap_err();
    assert!(e.message().starts_with("train.epochs: "), "{}", e.message());
    let mut many = evaluate("T");
    if let Some(pb::submit_task_request::Spec::Evaluate(t)) = &mut many.spec {
        t.episodes = 10_001;
    }
    let e = step("submit", c.tasks.submit_task(many)).await.unwrap_err();
    assert!(e.message().starts_with("evaluate.episodes: "), "{}", e.message());
    let none = step("list", c.tasks.list_tasks(pb::ListTasksRequest::default()))
        .await
        .unwrap()
        .into_inner();
    assert!(none.tasks.is_empty(), "{:?}", none.tasks);

    // The bounds themselves, and the worker's own keys, are accepted.
    let ok = r#"{"eval_episodes": 10000, "eval_seed": 3, "episodes_per_epoch": 1000,
        "net": {"hidden": [256, 256]}, "goal": [0.1, -0.1, 1.0], "start_margin": 0.05,
        "targets": {"max_epochs": 10000}}"#;
    let t = step("submit", c.tasks.submit_task(with_config(ok)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(t.state, pb::TaskState::Queued as i32);
    s.stop().await;
}

/// Issue 11, finding 6: a typed training configuration is accepted beside
/// the legacy JSON (one of them), checked by the same rules naming
/// `train.config.<field>`, and stored with the JSON that runs.
#[tokio::test]
async fn typed_train_configs_are_checked_and_stored_with_their_json() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let with = |config: pb::TrainConfig, json: &str| {
        let mut r = train("T");
        if let Some(pb::submit_task_request::Spec::Train(t)) = &mut r.spec {
            t.config = Some(config);
            t.config_json = json.into();
        }
        r
    };
    let typed = pb::TrainConfig {
        episodes_per_epoch: Some(3),
        net: Some(pb::NetConfig { hidden: vec![16, 16] }),
        optimizer: Some(pb::OptimizerConfig {
            kind: pb::Optimizer::Adam as i32,
            learning_rate: Some(1e-3),
            ..Default::default()
        }),
        goal: Some(pb::Pose {
            x: 0.05,
            y: 0.0,
            theta: 0.5,
        }),
        eval_episodes: Some(4),
        ..Default::default()
    };
    let task = step("submit", c.tasks.submit_task(with(typed.clone(), "")))
        .await
        .unwrap()
        .into_inner();
    let Some(pb::task::Spec::Train(spec)) = task.spec else {
        panic!("a train spec")
    };
    assert_eq!(spec.config.as_ref(), Some(&typed));
    let stored: serde_json::Value = serde_json::from_str(&spec.config_json).unwrap();
    assert_eq!(
        stored,
        serde_json::json!({"episodes_per_epoch": 3, "net": {"hidden": [16, 16]},
                           "optimizer": {"kind": "adam", "learning_rate": 1e-3},
                           "goal": [0.05, 0.0, 0.5], "eval_episodes": 4})
    );
    // What the worker parses is the configuration given.
    let (config, eval_episodes, _) = parse_as_the_worker_does(&spec.config_json);
    assert_eq!((config.episodes_per_epoch, eval_episodes), (3, Some(4)));
    assert_eq!(config.net.hidden, vec![16, 16]);
    let both = step("both", c.tasks.submit_task(with(typed, r#"{"warmup": 3}"#)))
        .await
        .unwrap_err();
    assert_eq!(both.code(), Code::InvalidArgument);
    assert!(both.message().starts_with("train.config: "), "{}", both.message());
    for (config, field) in [
        (
            pb::TrainConfig {
                batch_size: Some(65536),
                ..Default::default()
            },
            "train.config.batch_size",
        ),
        (
            pb::TrainConfig {
                gamma: Some(f64::NAN),
                ..Default::default()
            },
            "train.config.gamma",
        ),
        (
            pb::TrainConfig {
                optimizer: Some(pb::OptimizerConfig {
                    kind: 9,
                    ..Default::default()
                }),
                ..Default::default()
            },
            "train.config.optimizer.kind",
        ),
        (
            pb::TrainConfig {
                targets: Some(pb::TrainTargets {
                    eval_episodes: Some(1_000_000),
                    ..Default::default()
                }),
                ..Default::default()
            },
            "train.config.targets.eval_episodes",
        ),
    ] {
        let e = step("submit", c.tasks.submit_task(with(config, ""))).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{field}: {}", e.message());
        assert!(e.message().starts_with(&format!("{field}: ")), "{}", e.message());
    }
    s.stop().await;
}

/// The worker's parse of a stored `config_json` (core's parser).
fn parse_as_the_worker_does(text: &str) -> (switchpush_core::learn::TrainConfig, Option<usize>, Option<u64>) {
    switchpush_core::learn::TrainConfig::from_task_json(text, "train.config_json").expect("a valid config")
}
