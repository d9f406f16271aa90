//! Goal tolerances per task (checked at submit naming the field, stored as
//! used, the same through REST) and abort reasons of stored episodes
//! (never empty when the episode says it was aborted; the `reason` of a
//! decision-limit episode kept in its metrics).

mod common;

use common::*;
use serde_json::{Value, json};
use switchpush_proto::v1 as pb;
use switchpush_proto::v1::task_service_client::TaskServiceClient;
use switchpush_proto::v1::worker_service_client::WorkerServiceClient;
use tonic::Code;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

type C = InterceptedService<Channel, Bearer>;

const T: Option<&str> = Some(CLIENT_TOKEN);

async fn clients(s: &TestServer) -> (TaskServiceClient<C>, WorkerServiceClient<C>) {
    let ch = s.channel().await;
    (
        TaskServiceClient::with_interceptor(ch.clone(), bearer(CLIENT_TOKEN)),
        WorkerServiceClient::with_interceptor(ch, bearer(WORKER_TOKEN)),
    )
}

fn live(position: f64, angle: f64) -> pb::SubmitTaskRequest {
    pb::SubmitTaskRequest {
        spec: Some(pb::submit_task_request::Spec::LiveEpisode(pb::LiveEpisodeSpec {
            cell_id: "cell-1".into(),
            object: "T".into(),
            goal: Some(pb::Pose::default()),
            goal_position_tolerance: position,
            goal_angle_tolerance: angle,
            ..Default::default()
        })),
        idempotency_key: String::new(),
    }
}

fn evaluate(position: f64, angle: f64) -> pb::SubmitTaskRequest {
    pb::SubmitTaskRequest {
        spec: Some(pb::submit_task_request::Spec::Evaluate(pb::EvaluateSpec {
            object: "T".into(),
            episodes: 2,
            goal_position_tolerance: position,
            goal_angle_tolerance: angle,
            ..Default::default()
        })),
        idempotency_key: String::new(),
    }
}

#[tokio::test]
async fn tolerances_are_checked_at_submit_naming_the_field_and_stored_as_used() {
    let s = TestServer::start(true).await;
    let (mut tasks, _) = clients(&s).await;
    for (req, field) in [
        (live(0.001, 0.0), "live_episode.goal_position_tolerance"),
        (live(0.2, 0.0), "live_episode.goal_position_tolerance"),
        (live(0.0, 0.008), "live_episode.goal_angle_tolerance"),
        (live(0.0, 0.6), "live_episode.goal_angle_tolerance"),
        (live(f64::NAN, 0.0), "live_episode.goal_position_tolerance"),
        (evaluate(0.01, f64::INFINITY), "evaluate.goal_angle_tolerance"),
        (evaluate(-0.01, 0.01), "evaluate.goal_position_tolerance"),
    ] {
        let e = step("submit", tasks.submit_task(req)).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{}", e.message());
        assert!(e.message().starts_with(&format!("{field}: ")), "{}", e.message());
    }
    // The tightest tolerances (2 mm, 0.5° in radians) are accepted and
    // stored; 0 is stored as the paper's.
    let tight = step("submit", tasks.submit_task(live(0.002, 0.5_f64.to_radians())))
        .await
        .unwrap()
        .into_inner();
    let Some(pb::task::Spec::LiveEpisode(spec)) = tight.spec else {
        panic!("a live task")
    };
    assert_eq!(
        (spec.goal_position_tolerance, spec.goal_angle_tolerance),
        (0.002, 0.5_f64.to_radians())
    );
    let default = step("submit", tasks.submit_task(evaluate(0.0, 0.0)))
        .await
        .unwrap()
        .into_inner();
    let got = step("get", tasks.get_task(pb::GetTaskRequest { id: default.id.clone() }))
        .await
        .unwrap()
        .into_inner();
    let Some(pb::task::Spec::Evaluate(spec)) = got.spec else {
        panic!("an evaluate task")
    };
    assert_eq!(
        (spec.goal_position_tolerance, spec.goal_angle_tolerance),
        (0.015, 0.0436)
    );

    // REST: the same check, the same field, and the stored values back.
    let body = json!({"live_episode": {"cell_id": "c2", "object": "T", "goal": {"x": 0.0, "y": 0.0, "theta": 0.0},
                                       "goal_angle_tolerance": 0.7}});
    let (status, err) = json(s.http, "POST", "/api/v1/tasks", T, Some(body)).await;
    assert_eq!(status, 400, "{err}");
    assert_eq!(err["error"]["field"], "live_episode.goal_angle_tolerance");
    let body = json!({"evaluate": {"object": "T", "episodes": 1, "goal_position_tolerance": 0.003}});
    let (status, task) = json(s.http, "POST", "/api/v1/tasks", T, Some(body)).await;
    assert_eq!(status, 200, "{task}");
    assert_eq!(task["evaluate"]["goal_position_tolerance"], 0.003);
    assert_eq!(task["evaluate"]["goal_angle_tolerance"], 0.0436);
    let (_, doc) = json(s.http, "GET", "/api/v1/openapi.json", None, None).await;
    for schema in ["LiveEpisodeSpec", "EvaluateSpec"] {
        let props = &doc["components"]["schemas"][schema]["properties"];
        assert!(
            props.get("goal_position_tolerance").is_some() && props.get("goal_angle_tolerance").is_some(),
            "{schema}: {props}"
        );
    }
    s.stop().await;
}

#[tokio::test]
async fn a_stored_aborted_episode_always_has_its_reason() {
    let s = TestServer::start(true).await;
    let (mut tasks, mut worker) = clients(&s).await;
    let base = json!({"success": false, "decisions": 3, "final_pose": [0.1, 0.0, 0.0], "goal": [0.0, 0.0, 0.0],
                      "tolerance": {"position": 0.015, "angle": 0.0436}});
    let with = |extra: Value| {
        let mut v = base.clone();
        v.as_object_mut().unwrap().extend(extra.as_object().unwrap().clone());
        v
    };
    // A live task has one episode: each upload is a live task of its own
    // (submitted and leased here), returning the stored episode and the
    // lease.
    let mut upload = async |episode: Value, abort_reason: &str| {
        let task = step("submit", tasks.submit_task(live(0.0, 0.0)))
            .await
            .unwrap()
            .into_inner();
        let l = lease_one(&mut worker, "w", pb::TaskKind::LiveEpisode).await;
        assert_eq!(l.task.map(|t| t.id), Some(task.id.clone()));
        let r = step(
            "upload",
            worker.upload_episode(pb::UploadEpisodeRequest {
                lease_id: l.lease_id.clone(),
                episode_json: episode.to_string(),
                live: true,
                cell_id: String::new(),
                abort_reason: abort_reason.into(),
                index: None,
            }),
        )
        .await
        .unwrap()
        .into_inner();
        let e = step("get", tasks.get_episode(pb::GetEpisodeRequest { id: r.episode_id }))
            .await
            .unwrap()
            .into_inner();
        (e, l.lease_id)
    };
    // The reason given with the upload.
    let (a, _) = upload(with(json!({"end": "aborted"})), "cell lost: no heartbeat for 160 ms").await;
    assert_eq!(a.abort_reason, "cell lost: no heartbeat for 160 ms");
    // A live task's one episode is index 0 when the upload gives none.
    assert_eq!(a.index, Some(0));
    // Only in the episode's JSON (as `switchpush live --json` prints it).
    let (b, _) = upload(
        with(json!({"end": "aborted", "abort_reason": "stale mocap: no sample for 120 ms"})),
        "",
    )
    .await;
    assert_eq!(b.abort_reason, "stale mocap: no sample for 120 ms");
    // Aborted with no reason anywhere: stored saying so, never empty.
    let (c, _) = upload(with(json!({"end": "aborted"})), "").await;
    assert_eq!(c.abort_reason, "aborted; the worker gave no reason");
    // A decision-limit episode is not aborted; its reason and tolerances
    // stay in its metrics.
    let (d, lease_id) = upload(
        with(json!({"end": "decision_limit", "reason": "decision limit: 70 decisions without reaching the goal"})),
        "",
    )
    .await;
    assert_eq!(d.abort_reason, "");
    let m: Value = serde_json::from_str(&d.metrics_json).unwrap();
    assert_eq!(m["reason"], "decision limit: 70 decisions without reaching the goal");
    assert_eq!(m["tolerance"]["position"], 0.015);
    // REST shows the same reasons.
    let mut reasons = Vec::new();
    for e in [&a, &b, &c, &d] {
        let (status, got) = json(s.http, "GET", &format!("/api/v1/episodes/{}", e.id), T, None).await;
        assert_eq!(status, 200, "{got}");
        reasons.push(got["abort_reason"].as_str().unwrap().to_string());
    }
    assert_eq!(
        reasons,
        [
            "cell lost: no heartbeat for 160 ms",
            "stale mocap: no sample for 120 ms",
            "aborted; the worker gave no reason",
            ""
        ]
    );
    // A reason that is not a string is refused, naming the field.
    let e = step(
        "upload",
        worker.upload_episode(pb::UploadEpisodeRequest {
            lease_id,
            episode_json: with(json!({"end": "aborted", "abort_reason": 7})).to_string(),
            live: true,
            ..Default::default()
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(
        e.message().starts_with("episode_json.abort_reason: "),
        "{}",
        e.message()
    );
    s.stop().await;
}
