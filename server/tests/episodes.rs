//! Worker-role reads (objects, model versions, model files), stored
//! episodes with their trajectories (upload checks, ListEpisodes pages,
//! GetEpisode, the REST mirrors) and ListWorkers, through a fake worker.

mod common;

use common::*;
use serde_json::{Value, json};
use switchpush_proto::v1 as pb;
use switchpush_proto::v1::model_service_client::ModelServiceClient;
use switchpush_proto::v1::object_service_client::ObjectServiceClient;
use switchpush_proto::v1::task_service_client::TaskServiceClient;
use switchpush_proto::v1::worker_service_client::WorkerServiceClient;
use tonic::Code;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

type C = InterceptedService<Channel, Bearer>;

const T: Option<&str> = Some(CLIENT_TOKEN);

struct Clients {
    objects: ObjectServiceClient<C>,
    tasks: TaskServiceClient<C>,
    models: ModelServiceClient<C>,
    worker: WorkerServiceClient<C>,
}

async fn clients(s: &TestServer) -> Clients {
    let ch = s.channel().await;
    let c = bearer(CLIENT_TOKEN);
    Clients {
        objects: ObjectServiceClient::with_interceptor(ch.clone(), c.clone()),
        tasks: TaskServiceClient::with_interceptor(ch.clone(), c.clone()).max_decoding_message_size(64 << 20),
        models: ModelServiceClient::with_interceptor(ch.clone(), c).max_decoding_message_size(64 << 20),
        worker: WorkerServiceClient::with_interceptor(ch, bearer(WORKER_TOKEN))
            .max_decoding_message_size(64 << 20)
            .max_encoding_message_size(64 << 20),
    }
}

fn submit(spec: pb::submit_task_request::Spec) -> pb::SubmitTaskRequest {
    pb::SubmitTaskRequest {
        spec: Some(spec),
        idempotency_key: String::new(),
    }
}

fn evaluate(object: &str) -> pb::SubmitTaskRequest {
    submit(pb::submit_task_request::Spec::Evaluate(pb::EvaluateSpec {
        object: object.into(),
        episodes: 3,
        ..Default::default()
    }))
}

fn live_on(cell: &str) -> pb::SubmitTaskRequest {
    submit(pb::submit_task_request::Spec::LiveEpisode(pb::LiveEpisodeSpec {
        cell_id: cell.into(),
        object: "T".into(),
        goal: Some(pb::Pose::default()),
        ..Default::default()
    }))
}

async fn lease(c: &mut Clients, worker: &str, kind: pb::TaskKind) -> pb::LeaseTaskResponse {
    let l = step(
        "lease",
        c.worker.lease_task(pb::LeaseTaskRequest {
            worker_id: worker.into(),
            kinds: vec![kind as i32],
            lease_seconds: 30,
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert!(l.task.is_some(), "nothing to lease");
    l
}

/// An episode as the worker uploads it: `n` trajectory points over two
/// rounds, and the metrics.
fn episode_json(success: bool, n: usize, seed: u64) -> Value {
    let trajectory: Vec<Value> = (0..n)
        .map(|i| {
            let f = i as f64;
            json!({"t": 0.05 * f, "pose": [0.1 - 0.01 * f, 0.02 * f, -0.5 + 0.1 * f],
                   "pusher": [0.12 - 0.01 * f, 0.03], "round": (2 * i / n.max(1)) as u32})
        })
        .collect();
    json!({
        "start": [0.1, 0.0, -0.5], "seed": seed, "success": success, "out_of_workspace": false,
        "decisions": 2, "switches": 1, "path_length": 0.12, "angle_path": 0.5, "sim_time_s": 1.5,
        "wall_time_s": 0.01,
        "rounds": [{"point": 1, "steps": 10}, {"point": 3, "steps": 7}],
        "trajectory": trajectory,
    })
}

/// Uploads an episode at `index` (none: a live task's one).
#[allow(clippy::too_many_arguments)]
async fn upload(
    c: &mut Clients,
    lease_id: &str,
    index: Option<u32>,
    episode: &Value,
    live: bool,
    cell_id: &str,
    abort_reason: &str,
) -> Result<String, tonic::Status> {
    step(
        "upload episode",
        c.worker.upload_episode(pb::UploadEpisodeRequest {
            lease_id: lease_id.into(),
            episode_json: episode.to_string(),
            live,
            cell_id: cell_id.into(),
            abort_reason: abort_reason.into(),
            index,
        }),
    )
    .await
    .map(|r| r.into_inner().episode_id)
}

#[tokio::test]
async fn worker_token_reads_objects_and_models_and_a_client_token_cannot() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let h = 0.04;
    let reg = pb::RegisterObjectRequest {
        name: "tile".into(),
        polygon: [(-h, -h), (h, -h), (h, h), (-h, h)]
            .iter()
            .map(|&(x, y)| pb::Vec2 { x, y })
            .collect(),
        generate_push_points: 4,
        ..Default::default()
    };
    let registered = step("register", c.objects.register_object(reg))
        .await
        .unwrap()
        .into_inner();

    // The worker token reads the custom object as the client API does.
    let got = step(
        "worker get object",
        c.worker.get_object(pb::GetObjectRequest {
            name: "tile".into(),
            version: 0,
        }),
    )
    .await
    .unwrap()
    .into_inner();
    assert_eq!(got, registered);
    let e = step(
        "unknown object",
        c.worker.get_object(pb::GetObjectRequest {
            name: "hexagon".into(),
            version: 0,
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");

    // A model version of a training task, then read back with the worker token.
    step(
        "submit train",
        c.tasks
            .submit_task(submit(pb::submit_task_request::Spec::Train(pb::TrainSpec {
                object: "T".into(),
                epochs: 1,
                ..Default::default()
            }))),
    )
    .await
    .unwrap();
    let l = lease(&mut c, "fake-worker", pb::TaskKind::Train).await;
    let bytes = model_file("T", 11);
    let model = step(
        "upload model",
        c.worker.upload_model(pb::UploadModelRequest {
            lease_id: l.lease_id.clone(),
            data: bytes.clone(),
            parent_id: String::new(),
        }),
    )
    .await
    .unwrap()
    .into_inner();
    let by_id = pb::GetModelRequest {
        id: model.id.clone(),
        ..Default::default()
    };
    let version = step("worker get model", c.worker.get_model(by_id.clone()))
        .await
        .unwrap()
        .into_inner();
    let client_version = step("client get model", c.models.get_model(by_id.clone()))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(version, client_version);
    let mut stream = step("worker download", c.worker.download_model(by_id.clone()))
        .await
        .unwrap()
        .into_inner();
    let mut data = Vec::new();
    while let Some(chunk) = step("chunk", stream.message()).await.unwrap() {
        assert_eq!(chunk.offset, data.len() as u64);
        assert_eq!(chunk.total_bytes, bytes.len() as u64);
        data.extend_from_slice(&chunk.data);
    }
    assert_eq!(data, bytes);
    // It matches the version's size and sha256, as a worker checks.
    assert_eq!(matches_version(&version, &data), Ok(()));

    // The roles stay apart: a client token cannot call the worker reads, and
    // a worker token still cannot call the client API.
    let ch = s.channel().await;
    let mut as_client = WorkerServiceClient::with_interceptor(ch.clone(), bearer(CLIENT_TOKEN));
    let e = step(
        "client on worker reads",
        as_client.get_object(pb::GetObjectRequest {
            name: "tile".into(),
            version: 0,
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);
    let e = step("client on worker download", as_client.download_model(by_id.clone()))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);
    let mut no_token = WorkerServiceClient::with_interceptor(ch.clone(), Bearer(None));
    let e = step("no token", no_token.get_model(by_id)).await.unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    let mut worker_on_tasks = TaskServiceClient::with_interceptor(ch, bearer(WORKER_TOKEN));
    let e = step("worker submits", worker_on_tasks.submit_task(evaluate("T")))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);
    s.stop().await;
}

/// The size and sha256 check a downloading worker applies.
fn matches_version(version: &pb::ModelVersion, data: &[u8]) -> Result<(), String> {
    use sha2::{Digest, Sha256};
    if data.len() as u64 != version.size_bytes {
        return Err("size".into());
    }
    if hex::encode(Sha256::digest(data)) != version.sha256 {
        return Err("sha256".into());
    }
    Ok(())
}

#[tokio::test]
async fn episodes_are_checked_paged_and_read_back_with_their_trajectories() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let task = step("submit", c.tasks.submit_task(evaluate("T")))
        .await
        .unwrap()
        .into_inner();
    let l = lease(&mut c, "fake-eval", pb::TaskKind::Evaluate).await;

    // Refused uploads name the field.
    let mut bad = episode_json(true, 4, 1);
    bad["trajectory"][1]["pose"] = json!([0.1, 0.2]);
    let e = upload(&mut c, &l.lease_id, Some(0), &bad, false, "", "")
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(
        e.message().starts_with("episode_json.trajectory[1]:"),
        "{}",
        e.message()
    );
    let mut bad = episode_json(true, 4, 1);
    bad["trajectory"] = json!({"t": 1});
    let e = upload(&mut c, &l.lease_id, Some(0), &bad, false, "", "")
        .await
        .unwrap_err();
    assert!(e.message().starts_with("episode_json.trajectory:"), "{}", e.message());
    for (cell, reason, field) in [("cell-1", "", "cell_id:"), ("", "estop", "abort_reason:")] {
        let e = upload(
            &mut c,
            &l.lease_id,
            Some(0),
            &episode_json(true, 4, 1),
            false,
            cell,
            reason,
        )
        .await
        .unwrap_err();
        assert!(e.message().starts_with(field), "{}", e.message());
    }

    // Three episodes.
    let uploaded = [
        episode_json(true, 5, 1),
        episode_json(false, 3, 2),
        episode_json(true, 8, 3),
    ];
    let mut ids = Vec::new();
    for (i, ep) in uploaded.iter().enumerate() {
        ids.push(
            upload(&mut c, &l.lease_id, Some(i as u32), ep, false, "", "")
                .await
                .unwrap(),
        );
    }

    // Pages of two, oldest first, without trajectories.
    let page = |token: &str| pb::ListEpisodesRequest {
        task_id: task.id.clone(),
        page_size: 2,
        page_token: token.into(),
    };
    let first = step("page 1", c.tasks.list_episodes(page("")))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(first.episodes.len(), 2);
    assert!(!first.next_page_token.is_empty());
    let second = step("page 2", c.tasks.list_episodes(page(&first.next_page_token)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(second.episodes.len(), 1);
    assert!(second.next_page_token.is_empty());
    let listed: Vec<&pb::Episode> = first.episodes.iter().chain(&second.episodes).collect();
    assert_eq!(listed.iter().map(|e| e.id.clone()).collect::<Vec<_>>(), ids);
    for (e, up) in listed.iter().zip(&uploaded) {
        assert_eq!(e.task_id, task.id);
        assert_eq!((e.object.as_str(), e.object_version), ("T", 1));
        assert_eq!(e.success, up["success"].as_bool().unwrap());
        assert_eq!(e.trajectory_points as usize, up["trajectory"].as_array().unwrap().len());
        assert!(e.trajectory.is_empty() && e.rounds_json.is_empty());
        assert!(!e.live && e.cell_id.is_empty() && e.abort_reason.is_empty());
        assert_eq!(e.attempt, 1);
        let m: Value = serde_json::from_str(&e.metrics_json).unwrap();
        assert_eq!(m["seed"], up["seed"]);
        assert!(m.get("trajectory").is_none() && m.get("rounds").is_none(), "{m}");
    }

    // One episode with its trajectory and rounds.
    let full = step(
        "get episode",
        c.tasks.get_episode(pb::GetEpisodeRequest { id: ids[2].clone() }),
    )
    .await
    .unwrap()
    .into_inner();
    let want = uploaded[2]["trajectory"].as_array().unwrap();
    assert_eq!(full.trajectory.len(), want.len());
    assert_eq!(full.trajectory_points as usize, want.len());
    for (p, w) in full.trajectory.iter().zip(want) {
        let (pose, pusher) = (p.pose.unwrap(), p.pusher.unwrap());
        assert_eq!(p.t, w["t"].as_f64().unwrap());
        assert_eq!(
            [pose.x, pose.y, pose.theta],
            [0, 1, 2].map(|i| w["pose"][i].as_f64().unwrap())
        );
        assert_eq!([pusher.x, pusher.y], [0, 1].map(|i| w["pusher"][i].as_f64().unwrap()));
        assert_eq!(p.round as u64, w["round"].as_u64().unwrap());
    }
    let rounds: Value = serde_json::from_str(&full.rounds_json).unwrap();
    assert_eq!(rounds, uploaded[2]["rounds"]);

    // Unknowns are not found; a bad page token and size are invalid.
    let e = step(
        "unknown episode",
        c.tasks.get_episode(pb::GetEpisodeRequest { id: "nope".into() }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let e = step(
        "unknown task",
        c.tasks.list_episodes(pb::ListEpisodesRequest {
            task_id: "nope".into(),
            ..Default::default()
        }),
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert!(e.message().starts_with("task_id:"), "{}", e.message());
    let e = step("bad token", c.tasks.list_episodes(page("garbage")))
        .await
        .unwrap_err();
    assert!(e.message().starts_with("page_token:"), "{}", e.message());

    // REST mirrors.
    let (status, p1) = json(
        s.http,
        "GET",
        &format!("/api/v1/tasks/{}/episodes?page_size=2", task.id),
        T,
        None,
    )
    .await;
    assert_eq!(status, 200, "{p1}");
    assert_eq!(p1["episodes"].as_array().unwrap().len(), 2);
    assert_eq!(p1["next_page_token"], first.next_page_token.as_str());
    assert_eq!(p1["episodes"][0]["id"], ids[0].as_str());
    let (_, p2) = json(
        s.http,
        "GET",
        &format!(
            "/api/v1/tasks/{}/episodes?page_size=2&page_token={}",
            task.id, first.next_page_token
        ),
        T,
        None,
    )
    .await;
    assert_eq!(p2["episodes"][0]["id"], ids[2].as_str());
    assert_eq!(p2["next_page_token"], "");
    let (status, one) = json(s.http, "GET", &format!("/api/v1/episodes/{}", ids[2]), T, None).await;
    assert_eq!(status, 200, "{one}");
    assert_eq!(one["trajectory_points"], want.len());
    assert_eq!(one["trajectory"].as_array().unwrap().len(), want.len());
    assert_eq!(
        one["trajectory"][3]["pose"]["theta"].as_f64(),
        want[3]["pose"][2].as_f64()
    );
    assert_eq!(
        one["trajectory"][3]["pusher"]["x"].as_f64(),
        want[3]["pusher"][0].as_f64()
    );
    assert_eq!(one["metrics_json"], full.metrics_json.as_str());
    let (status, missing) = json(s.http, "GET", "/api/v1/episodes/nope", T, None).await;
    assert_eq!(status, 404, "{missing}");
    let (status, _) = json(s.http, "GET", &format!("/api/v1/episodes/{}", ids[0]), None, None).await;
    assert_eq!(status, 401);
    s.stop().await;
}

#[tokio::test]
async fn live_episode_records_take_the_tasks_cell_and_keep_an_abort_reason() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let task = step("submit live", c.tasks.submit_task(live_on("cell-7")))
        .await
        .unwrap()
        .into_inner();
    let l = lease(&mut c, "fake-cell-runner", pb::TaskKind::LiveEpisode).await;
    let e = upload(
        &mut c,
        &l.lease_id,
        None,
        &episode_json(false, 2, 1),
        true,
        "cell-8",
        "",
    )
    .await
    .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("cell-7"), "{}", e.message());
    let done = upload(&mut c, &l.lease_id, None, &episode_json(true, 3, 1), true, "", "")
        .await
        .unwrap();
    // A live task has one episode: a second one is refused.
    let e = upload(&mut c, &l.lease_id, Some(1), &episode_json(true, 3, 1), true, "", "")
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("index:"), "{}", e.message());
    // Another live task on the same cell, aborted.
    let second = step("submit live", c.tasks.submit_task(live_on("cell-7")))
        .await
        .unwrap()
        .into_inner();
    let l2 = lease(&mut c, "fake-cell-runner", pb::TaskKind::LiveEpisode).await;
    assert_eq!(l2.task.as_ref().map(|t| t.id.as_str()), Some(second.id.as_str()));
    let aborted = upload(
        &mut c,
        &l2.lease_id,
        None,
        &episode_json(false, 2, 2),
        true,
        "cell-7",
        "estop pressed",
    )
    .await
    .unwrap();
    let get = |id: &str| pb::GetEpisodeRequest { id: id.into() };
    let a = step("get", c.tasks.get_episode(get(&done))).await.unwrap().into_inner();
    assert!(a.live && a.success);
    assert_eq!((a.cell_id.as_str(), a.abort_reason.as_str()), ("cell-7", ""));
    let b = step("get", c.tasks.get_episode(get(&aborted)))
        .await
        .unwrap()
        .into_inner();
    assert!(b.live && !b.success);
    assert_eq!(
        (b.cell_id.as_str(), b.abort_reason.as_str()),
        ("cell-7", "estop pressed")
    );
    let (_, page) = json(s.http, "GET", &format!("/api/v1/tasks/{}/episodes", task.id), T, None).await;
    assert_eq!(page["episodes"].as_array().map(Vec::len), Some(1), "{page}");
    assert_eq!(page["episodes"][0]["index"], 0);
    assert_eq!(page["episodes"][0]["attempt"], 1);
    let (_, page) = json(s.http, "GET", &format!("/api/v1/tasks/{}/episodes", second.id), T, None).await;
    assert_eq!(page["episodes"][0]["abort_reason"], "estop pressed");
    assert_eq!(page["episodes"][0]["cell_id"], "cell-7");
    assert_eq!(page["episodes"][0]["live"], true);
    s.stop().await;
}

#[tokio::test]
async fn workers_are_listed_with_the_tasks_they_hold() {
    let s = TestServer::start(true).await;
    let mut c = clients(&s).await;
    let none = step("no workers", c.tasks.list_workers(pb::ListWorkersRequest {}))
        .await
        .unwrap()
        .into_inner();
    assert!(none.workers.is_empty());
    let task = step("submit", c.tasks.submit_task(evaluate("L")))
        .await
        .unwrap()
        .into_inner();
    let l = lease(&mut c, "w-busy", pb::TaskKind::Evaluate).await;
    // A worker that found nothing to do is seen too.
    step(
        "idle lease",
        c.worker.lease_task(pb::LeaseTaskRequest {
            worker_id: "w-idle".into(),
            kinds: vec![pb::TaskKind::Train as i32],
            lease_seconds: 30,
        }),
    )
    .await
    .unwrap();
    let list = step("workers", c.tasks.list_workers(pb::ListWorkersRequest {}))
        .await
        .unwrap()
        .into_inner();
    let ids: Vec<&str> = list.workers.iter().map(|w| w.id.as_str()).collect();
    assert_eq!(ids, ["w-busy", "w-idle"]);
    assert_eq!(list.workers[0].active_tasks, std::slice::from_ref(&task.id));
    assert!(list.workers[1].active_tasks.is_empty());
    assert!(list.workers.iter().all(|w| w.last_seen_unix_ms >= w.first_seen_unix_ms));
    let (status, rest) = json(s.http, "GET", "/api/v1/workers", T, None).await;
    assert_eq!(status, 200, "{rest}");
    assert_eq!(rest["workers"][0]["id"], "w-busy");
    assert_eq!(rest["workers"][0]["active_tasks"], json!([task.id]));
    assert_eq!(
        rest["workers"][0]["last_seen_unix_ms"].as_i64(),
        Some(list.workers[0].last_seen_unix_ms)
    );
    // Once the task is done, the worker holds nothing.
    step(
        "complete",
        c.worker.complete_task(pb::CompleteTaskRequest {
            lease_id: l.lease_id,
            success: true,
            result_json: "{}".into(),
            ..Default::default()
        }),
    )
    .await
    .unwrap();
    let list = step("workers", c.tasks.list_workers(pb::ListWorkersRequest {}))
        .await
        .unwrap()
        .into_inner();
    assert!(list.workers.iter().all(|w| w.active_tasks.is_empty()));
    s.stop().await;
}
