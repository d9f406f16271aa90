//! The tonic services of `switchpush.v1`: thin adapters that convert the
//! prost messages, call the shared [`Api`] and convert back.

use crate::api::Api;
use crate::convert;
use crate::error::ApiError;
use crate::types as t;
use std::pin::Pin;
use switchpush_proto::v1 as pb;
use switchpush_proto::v1::model_service_server::ModelService;
use switchpush_proto::v1::object_service_server::ObjectService;
use switchpush_proto::v1::plan_service_server::PlanService;
use switchpush_proto::v1::task_service_server::TaskService;
use switchpush_proto::v1::worker_service_server::WorkerService;
use tokio::sync::watch;
use tokio_stream::Stream;
use tonic::{Request, Response, Status};

/// Bytes per `ModelChunk`.
pub const CHUNK_BYTES: usize = 64 * 1024;

type Reply<T> = Result<Response<T>, Status>;
type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

fn ok<T>(r: Result<T, ApiError>) -> Reply<T> {
    r.map(Response::new).map_err(Status::from)
}

/// A model file as a stream of `ModelChunk`s (one empty chunk for an empty
/// file).
async fn download(api: &Api, r: &pb::GetModelRequest) -> Reply<BoxStream<pb::ModelChunk>> {
    let (_, bytes) = api.model_weights(&r.id, &r.object, &r.alias).await?;
    let total = bytes.len() as u64;
    let chunks: Vec<Result<pb::ModelChunk, Status>> = if bytes.is_empty() {
        vec![Ok(pb::ModelChunk {
            data: Vec::new(),
            offset: 0,
            total_bytes: 0,
        })]
    } else {
        bytes
            .chunks(CHUNK_BYTES)
            .enumerate()
            .map(|(i, c)| {
                Ok(pb::ModelChunk {
                    data: c.to_vec(),
                    offset: (i * CHUNK_BYTES) as u64,
                    total_bytes: total,
                })
            })
            .collect()
    };
    Ok(Response::new(Box::pin(tokio_stream::iter(chunks))))
}

/// All five services over one [`Api`].
#[derive(Clone)]
pub struct Grpc {
    pub api: Api,
    pub shutdown: watch::Receiver<bool>,
}

#[tonic::async_trait]
impl ObjectService for Grpc {
    async fn register_object(&self, req: Request<pb::RegisterObjectRequest>) -> Reply<pb::ObjectVersion> {
        let r = convert::register_in(req.get_ref());
        ok(self.api.register_object(&r).await.map(|o| convert::object_out(&o)))
    }

    async fn get_object(&self, req: Request<pb::GetObjectRequest>) -> Reply<pb::ObjectVersion> {
        let r = req.get_ref();
        ok(self
            .api
            .get_object(&r.name, r.version)
            .await
            .map(|o| convert::object_out(&o)))
    }

    async fn list_objects(&self, _req: Request<pb::ListObjectsRequest>) -> Reply<pb::ListObjectsResponse> {
        ok(self.api.list_objects().await.map(|l| pb::ListObjectsResponse {
            objects: l.objects.iter().map(convert::object_out).collect(),
        }))
    }
}

#[tonic::async_trait]
impl TaskService for Grpc {
    async fn submit_task(&self, req: Request<pb::SubmitTaskRequest>) -> Reply<pb::Task> {
        let r = convert::submit_in(req.get_ref())?;
        ok(self.api.submit_task(&r).await.map(|t| convert::task(&t)))
    }

    async fn get_task(&self, req: Request<pb::GetTaskRequest>) -> Reply<pb::Task> {
        ok(self.api.get_task(&req.get_ref().id).await.map(|t| convert::task(&t)))
    }

    async fn list_tasks(&self, req: Request<pb::ListTasksRequest>) -> Reply<pb::ListTasksResponse> {
        let r = req.get_ref();
        let q = t::ListTasks {
            state: convert::state_in("state", r.state)?,
            kind: convert::kind_in("kind", r.kind)?,
            page_size: r.page_size,
            page_token: r.page_token.clone(),
        };
        ok(self.api.list_tasks(&q).await.map(|p| pb::ListTasksResponse {
            tasks: p.tasks.iter().map(convert::task).collect(),
            next_page_token: p.next_page_token,
        }))
    }

    async fn cancel_task(&self, req: Request<pb::CancelTaskRequest>) -> Reply<pb::Task> {
        ok(self.api.cancel_task(&req.get_ref().id).await.map(|t| convert::task(&t)))
    }

    type WatchTaskStream = BoxStream<pb::TaskEvent>;

    async fn watch_task(&self, req: Request<pb::WatchTaskRequest>) -> Reply<Self::WatchTaskStream> {
        let r = req.get_ref();
        let rx = self.api.watch_task(&r.id, r.after_seq, self.shutdown.clone()).await?;
        let stream = tokio_stream::StreamExt::map(tokio_stream::wrappers::ReceiverStream::new(rx), |e| {
            e.map(|e| convert::event(&e)).map_err(Status::from)
        });
        Ok(Response::new(Box::pin(stream)))
    }

    async fn list_episodes(&self, req: Request<pb::ListEpisodesRequest>) -> Reply<pb::ListEpisodesResponse> {
        let r = req.get_ref();
        let q = t::ListEpisodes {
            task_id: r.task_id.clone(),
            page_size: r.page_size,
            page_token: r.page_token.clone(),
        };
        ok(self.api.list_episodes(&q).await.map(|p| pb::ListEpisodesResponse {
            episodes: p.episodes.iter().map(convert::episode_record).collect(),
            next_page_token: p.next_page_token,
        }))
    }

    async fn get_episode(&self, req: Request<pb::GetEpisodeRequest>) -> Reply<pb::Episode> {
        ok(self
            .api
            .get_episode(&req.get_ref().id)
            .await
            .map(|e| convert::episode_record(&e)))
    }

    async fn list_workers(&self, _req: Request<pb::ListWorkersRequest>) -> Reply<pb::ListWorkersResponse> {
        ok(self.api.list_workers().await.map(|l| pb::ListWorkersResponse {
            workers: l.workers.iter().map(convert::worker_info).collect(),
        }))
    }
}

#[tonic::async_trait]
impl ModelService for Grpc {
    async fn list_models(&self, req: Request<pb::ListModelsRequest>) -> Reply<pb::ListModelsResponse> {
        ok(self
            .api
            .list_models(&req.get_ref().object)
            .await
            .map(|l| pb::ListModelsResponse {
                models: l.models.iter().map(convert::model).collect(),
            }))
    }

    async fn get_model(&self, req: Request<pb::GetModelRequest>) -> Reply<pb::ModelVersion> {
        let r = req.get_ref();
        ok(self
            .api
            .get_model(&r.id, &r.object, &r.alias)
            .await
            .map(|m| convert::model(&m)))
    }

    type DownloadModelStream = BoxStream<pb::ModelChunk>;

    async fn download_model(&self, req: Request<pb::GetModelRequest>) -> Reply<Self::DownloadModelStream> {
        download(&self.api, req.get_ref()).await
    }

    async fn set_alias(&self, req: Request<pb::SetAliasRequest>) -> Reply<pb::ModelVersion> {
        let r = req.get_ref();
        ok(self.api.set_alias(&r.id, &r.alias).await.map(|m| convert::model(&m)))
    }
}

#[tonic::async_trait]
impl PlanService for Grpc {
    async fn plan(&self, req: Request<pb::PlanRequest>) -> Reply<pb::PlanResponse> {
        let r = convert::plan_in(req.get_ref());
        ok(self.api.plan(&r).await.map(|p| convert::plan(&p)))
    }
}

#[tonic::async_trait]
impl WorkerService for Grpc {
    async fn lease_task(&self, req: Request<pb::LeaseTaskRequest>) -> Reply<pb::LeaseTaskResponse> {
        let r = req.get_ref();
        let kinds = r
            .kinds
            .iter()
            .enumerate()
            .map(|(i, k)| convert::kind_in(&format!("kinds[{i}]"), *k))
            .collect::<Result<Vec<_>, _>>()?;
        ok(self
            .api
            .lease(&r.worker_id, &kinds, r.lease_seconds)
            .await
            .map(|l| match l {
                Some(l) => pb::LeaseTaskResponse {
                    task: Some(convert::task(&l.task)),
                    lease_id: l.lease_id,
                    expires_unix_ms: l.expires_unix_ms,
                },
                None => pb::LeaseTaskResponse::default(),
            }))
    }

    async fn heartbeat(&self, req: Request<pb::HeartbeatRequest>) -> Reply<pb::HeartbeatResponse> {
        ok(self
            .api
            .heartbeat(&req.get_ref().lease_id)
            .await
            .map(|h| pb::HeartbeatResponse {
                cancel_requested: h.cancel_requested,
                expires_unix_ms: h.expires_unix_ms,
            }))
    }

    async fn report_progress(&self, req: Request<pb::ReportProgressRequest>) -> Reply<pb::ReportProgressResponse> {
        let r = req.get_ref();
        let events = r
            .events
            .iter()
            .enumerate()
            .map(|(i, e)| convert::event_body_in(i, e))
            .collect::<Result<Vec<_>, _>>()?;
        ok(self
            .api
            .report_progress(&r.lease_id, &events)
            .await
            .map(|()| pb::ReportProgressResponse {}))
    }

    async fn upload_checkpoint(
        &self,
        req: Request<pb::UploadCheckpointRequest>,
    ) -> Reply<pb::UploadCheckpointResponse> {
        let r = req.get_ref();
        ok(self
            .api
            .upload_checkpoint(
                &r.lease_id,
                r.epoch,
                &r.data,
                r.metrics.as_ref().map(convert::epoch_in).as_ref(),
            )
            .await
            .map(|()| pb::UploadCheckpointResponse {}))
    }

    async fn get_checkpoint(&self, req: Request<pb::GetCheckpointRequest>) -> Reply<pb::GetCheckpointResponse> {
        ok(self.api.checkpoint(&req.get_ref().lease_id).await.map(|c| match c {
            Some(c) => pb::GetCheckpointResponse {
                found: true,
                epoch: c.epoch,
                data: c.data,
            },
            None => pb::GetCheckpointResponse::default(),
        }))
    }

    async fn upload_model(&self, req: Request<pb::UploadModelRequest>) -> Reply<pb::ModelVersion> {
        let r = req.get_ref();
        ok(self
            .api
            .upload_model(&r.lease_id, &r.data, &r.parent_id)
            .await
            .map(|m| convert::model(&m)))
    }

    async fn upload_episode(&self, req: Request<pb::UploadEpisodeRequest>) -> Reply<pb::UploadEpisodeResponse> {
        let r = req.get_ref();
        let up = t::UploadEpisode {
            episode_json: r.episode_json.clone(),
            live: r.live,
            cell_id: r.cell_id.clone(),
            abort_reason: r.abort_reason.clone(),
            index: r.index,
        };
        ok(self
            .api
            .upload_episode(&r.lease_id, &up)
            .await
            .map(|e| pb::UploadEpisodeResponse { episode_id: e.id }))
    }

    async fn complete_task(&self, req: Request<pb::CompleteTaskRequest>) -> Reply<pb::Task> {
        let r = req.get_ref();
        let outcome = t::Outcome {
            success: r.success,
            error: r.error.clone(),
            result_json: r.result_json.clone(),
            model_version: r.model_version.clone(),
            cancelled: r.cancelled,
        };
        ok(self
            .api
            .complete(&r.lease_id, &outcome)
            .await
            .map(|t| convert::task(&t)))
    }

    async fn release_worker(&self, req: Request<pb::ReleaseWorkerRequest>) -> Reply<pb::ReleaseWorkerResponse> {
        let r = req.get_ref();
        ok(self
            .api
            .release_worker(&r.worker_id, &r.reason)
            .await
            .map(|task_ids| pb::ReleaseWorkerResponse { task_ids }))
    }

    async fn report_cells(&self, req: Request<pb::ReportCellsRequest>) -> Reply<pb::ReportCellsResponse> {
        let r = req.into_inner();
        let now = crate::store::now_ms();
        let cells = r
            .cells
            .into_iter()
            .map(|c| crate::cells::CellSeen {
                worker_id: r.worker_id.clone(),
                reported_unix_ms: now,
                object: c.object.map(|p| [p.x, p.y, p.theta]),
                pusher: c.pusher.map(|p| [p.x, p.y]),
                pusher_lifted: c.pusher_lifted,
                cell_id: c.cell_id,
                description_json: c.description_json,
                status: c.status,
                reason: c.reason,
                heard_ms_ago: c.heard_ms_ago,
                claimed_by: c.claimed_by,
            })
            .collect();
        ok(self
            .api
            .report_cells(&r.worker_id, cells)
            .await
            .map(|halt_cells| pb::ReportCellsResponse { halt_cells }))
    }

    // The reads a task needs, with worker credentials.

    async fn get_object(&self, req: Request<pb::GetObjectRequest>) -> Reply<pb::ObjectVersion> {
        let r = req.get_ref();
        ok(self
            .api
            .get_object(&r.name, r.version)
            .await
            .map(|o| convert::object_out(&o)))
    }

    async fn get_model(&self, req: Request<pb::GetModelRequest>) -> Reply<pb::ModelVersion> {
        let r = req.get_ref();
        ok(self
            .api
            .get_model(&r.id, &r.object, &r.alias)
            .await
            .map(|m| convert::model(&m)))
    }

    type DownloadModelStream = BoxStream<pb::ModelChunk>;

    async fn download_model(&self, req: Request<pb::GetModelRequest>) -> Reply<Self::DownloadModelStream> {
        download(&self.api, req.get_ref()).await
    }
}
