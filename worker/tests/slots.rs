//! A worker's live slot is leased while all its training slots are busy.
//!
//! A scripted `WorkerService` on loopback hands each training slot a
//! training task whose checkpoint never arrives (so the slot stays busy for
//! as long as the test runs), and offers its one live-episode task only
//! once every training slot is stuck like that. The worker must still lease
//! and run the live task, on its live slot, and no training slot may ever
//! ask for live tasks.

use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use switchpush_proto::v1 as pb;
use switchpush_proto::v1::worker_service_server::{WorkerService, WorkerServiceServer};
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

const TRAINING_SLOTS: usize = 2;

#[derive(Default)]
struct State {
    /// (worker id, kinds asked for, task handed out).
    leases: Vec<(String, Vec<i32>, Option<String>)>,
    /// Training tasks waiting for a checkpoint that never comes.
    stuck: usize,
    /// (lease id, success, error) of every completion.
    completions: Vec<(String, bool, String)>,
    live_given: bool,
}

#[derive(Clone, Default)]
struct Mock(Arc<Mutex<State>>);

fn task(id: &str, spec: pb::task::Spec, kind: pb::TaskKind) -> pb::Task {
    pb::Task {
        id: id.into(),
        kind: kind as i32,
        state: pb::TaskState::Leased as i32,
        spec: Some(spec),
        attempts: 1,
        ..Default::default()
    }
}

type Chunks = Pin<Box<dyn Stream<Item = Result<pb::ModelChunk, Status>> + Send + 'static>>;

#[tonic::async_trait]
impl WorkerService for Mock {
    async fn lease_task(&self, req: Request<pb::LeaseTaskRequest>) -> Result<Response<pb::LeaseTaskResponse>, Status> {
        let r = req.into_inner();
        let mut s = self.0.lock().unwrap();
        let trains = s
            .leases
            .iter()
            .filter(|l| l.2.as_deref().is_some_and(|t| t.starts_with("train")))
            .count();
        let live_kind = pb::TaskKind::LiveEpisode as i32;
        let out = if r.kinds.contains(&(pb::TaskKind::Train as i32)) && trains < TRAINING_SLOTS {
            let id = format!("train-{trains}");
            let spec = pb::task::Spec::Train(pb::TrainSpec {
                object: "T".into(),
                epochs: 1,
                ..Default::default()
            });
            Some((task(&id, spec, pb::TaskKind::Train), format!("lease-{id}")))
        } else if r.kinds.contains(&live_kind) && s.stuck == TRAINING_SLOTS && !s.live_given {
            s.live_given = true;
            let spec = pb::task::Spec::LiveEpisode(pb::LiveEpisodeSpec {
                cell_id: "cell-1".into(),
                object: "L".into(),
                goal: Some(pb::Pose::default()),
                goal_position_tolerance: 0.002,
                goal_angle_tolerance: 0.01,
                ..Default::default()
            });
            Some((
                task("live-0", spec, pb::TaskKind::LiveEpisode),
                "lease-live-0".to_string(),
            ))
        } else {
            None
        };
        s.leases
            .push((r.worker_id, r.kinds, out.as_ref().map(|(t, _)| t.id.clone())));
        let (task, lease_id) = match out {
            Some((t, l)) => (Some(t), l),
            None => (None, String::new()),
        };
        Ok(Response::new(pb::LeaseTaskResponse {
            task,
            lease_id,
            expires_unix_ms: 0,
        }))
    }

    async fn heartbeat(&self, _: Request<pb::HeartbeatRequest>) -> Result<Response<pb::HeartbeatResponse>, Status> {
        Ok(Response::new(pb::HeartbeatResponse::default()))
    }

    async fn report_progress(
        &self,
        _: Request<pb::ReportProgressRequest>,
    ) -> Result<Response<pb::ReportProgressResponse>, Status> {
        Ok(Response::new(pb::ReportProgressResponse::default()))
    }

    async fn upload_checkpoint(
        &self,
        _: Request<pb::UploadCheckpointRequest>,
    ) -> Result<Response<pb::UploadCheckpointResponse>, Status> {
        Err(Status::unimplemented("not in this test"))
    }

    /// Never answers: the training slot that asks stays busy.
    async fn get_checkpoint(
        &self,
        _: Request<pb::GetCheckpointRequest>,
    ) -> Result<Response<pb::GetCheckpointResponse>, Status> {
        self.0.lock().unwrap().stuck += 1;
        std::future::pending().await
    }

    async fn upload_model(&self, _: Request<pb::UploadModelRequest>) -> Result<Response<pb::ModelVersion>, Status> {
        Err(Status::unimplemented("not in this test"))
    }

    async fn upload_episode(
        &self,
        _: Request<pb::UploadEpisodeRequest>,
    ) -> Result<Response<pb::UploadEpisodeResponse>, Status> {
        Err(Status::unimplemented("not in this test"))
    }

    async fn complete_task(&self, req: Request<pb::CompleteTaskRequest>) -> Result<Response<pb::Task>, Status> {
        let r = req.into_inner();
        self.0
            .lock()
            .unwrap()
            .completions
            .push((r.lease_id, r.success, r.error));
        Ok(Response::new(pb::Task::default()))
    }

    async fn release_worker(
        &self,
        _: Request<pb::ReleaseWorkerRequest>,
    ) -> Result<Response<pb::ReleaseWorkerResponse>, Status> {
        Err(Status::unimplemented("not in this test"))
    }

    async fn report_cells(
        &self,
        _: Request<pb::ReportCellsRequest>,
    ) -> Result<Response<pb::ReportCellsResponse>, Status> {
        Ok(Response::new(pb::ReportCellsResponse::default()))
    }

    /// The built-in T for training; no object L (the live task then fails
    /// at once, after it was leased and started).
    async fn get_object(&self, req: Request<pb::GetObjectRequest>) -> Result<Response<pb::ObjectVersion>, Status> {
        match req.get_ref().name.as_str() {
            "T" => Ok(Response::new(pb::ObjectVersion {
                name: "T".into(),
                version: 1,
                builtin: true,
                ..Default::default()
            })),
            other => Err(Status::not_found(format!("no object {other} in this test"))),
        }
    }

    async fn get_model(&self, _: Request<pb::GetModelRequest>) -> Result<Response<pb::ModelVersion>, Status> {
        Err(Status::unimplemented("not in this test"))
    }

    type DownloadModelStream = Chunks;

    async fn download_model(&self, _: Request<pb::GetModelRequest>) -> Result<Response<Chunks>, Status> {
        Err(Status::unimplemented("not in this test"))
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_slot_is_leased_while_every_training_slot_is_busy() {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let mock = Mock::default();
    let server = tokio::spawn(
        tonic::transport::Server::builder()
            .add_service(WorkerServiceServer::new(mock.clone()))
            .serve_with_incoming(tonic::transport::server::TcpIncoming::from(listener)),
    );

    let mut config = switchpush_worker::WorkerConfig::new(format!("http://{addr}"));
    config.worker_id = "w".into();
    config.slots = TRAINING_SLOTS;
    config.live_episodes = true;
    config.live_slots = 1;
    config.poll_interval = Duration::from_millis(20);
    config.work_dir = std::env::temp_dir().join(format!("switchpush-slots-test-{}", std::process::id()));
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let worker = tokio::spawn(switchpush_worker::run(config.clone(), async move {
        let _ = stop_rx.await;
    }));

    // The live task is offered only once both training slots are stuck; it
    // must then be leased and completed (failed: the mock has no object L).
    let done = tokio::time::timeout(Duration::from_secs(30), async {
        loop {
            if let Some(c) = mock.0.lock().unwrap().completions.first().cloned() {
                return c;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await
    .expect("the live task was never leased and completed while training ran");
    assert_eq!(done.0, "lease-live-0");
    assert!(!done.1);
    assert!(done.2.contains("no object L"), "{}", done.2);

    {
        let s = mock.0.lock().unwrap();
        assert_eq!(s.stuck, TRAINING_SLOTS, "both training slots are still busy");
        assert_eq!(s.completions.len(), 1, "no training task completed");
        let live = pb::TaskKind::LiveEpisode as i32;
        let live_lease = s.leases.iter().find(|l| l.2.as_deref() == Some("live-0")).unwrap();
        assert_eq!(live_lease.0, "w/live");
        assert_eq!(live_lease.1, vec![live]);
        for (id, kinds, _) in &s.leases {
            if id != "w/live" {
                assert!(!kinds.contains(&live), "training slot {id} asked for live tasks");
            }
        }
        let trained_on: Vec<&str> = s
            .leases
            .iter()
            .filter(|l| l.2.as_deref().is_some_and(|t| t.starts_with("train")))
            .map(|l| l.0.as_str())
            .collect();
        assert_eq!(trained_on.len(), TRAINING_SLOTS);
        assert!(
            trained_on.contains(&"w") && trained_on.contains(&"w/1"),
            "{trained_on:?}"
        );
    }

    let _ = stop_tx.send(());
    tokio::time::timeout(Duration::from_secs(10), worker)
        .await
        .expect("the worker stops in time")
        .unwrap()
        .unwrap();
    server.abort();
    let _ = std::fs::remove_dir_all(&config.work_dir);
}
