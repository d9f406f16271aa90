//! # switchpush-sdk
//!
//! An async client of the switchpush service over gRPC (tonic): register
//! objects, submit tasks and watch them as a stream, read a task's episodes
//! (with their trajectories) and the workers, fetch and download model
//! versions, set aliases and plan.
//!
//! ```no_run
//! # async fn run() -> Result<(), switchpush_sdk::SdkError> {
//! let client = switchpush_sdk::Client::connect("http://127.0.0.1:50051", None).await?;
//! for o in client.list_objects().await? {
//!     println!("{} v{}", o.name, o.version);
//! }
//! # Ok(())
//! # }
//! ```
//!
//! Every call returns an [`SdkError`] mapped from the gRPC status; the
//! protocol types are re-exported as [`proto`].

use sha2::{Digest, Sha256};
use std::time::Duration;
use switchpush_proto::v1 as pb;
use tokio_stream::StreamExt;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};

/// The `switchpush.v1` protocol types (requests, responses, enums).
pub use switchpush_proto::v1 as proto;
pub use tokio_stream::Stream;
/// The gRPC status and code of the raw clients' errors.
pub use tonic::{Code, Status};

/// Largest message the client accepts (model files).
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

/// What can go wrong in a call.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SdkError {
    /// The named thing does not exist (`NOT_FOUND`).
    #[error("not found: {what}")]
    NotFound {
        /// The server's message, naming what is missing.
        what: String,
    },
    /// A request field is wrong (`INVALID_ARGUMENT`, `FAILED_PRECONDITION`,
    /// `ALREADY_EXISTS`, `OUT_OF_RANGE`).
    #[error("{}{message}", field.as_ref().map(|f| format!("{f}: ")).unwrap_or_default())]
    InvalidArgument {
        /// The offending field, when the server named one.
        field: Option<String>,
        /// What is wrong with it.
        message: String,
    },
    /// No token, an unknown token, or a token of the wrong role
    /// (`UNAUTHENTICATED`, `PERMISSION_DENIED`).
    #[error("unauthenticated: {message}")]
    Unauthenticated {
        /// The server's message.
        message: String,
    },
    /// The server cannot be reached or is shutting down (`UNAVAILABLE`, a
    /// transport error, or a deadline).
    #[error("unavailable: {message}")]
    Unavailable {
        /// What failed.
        message: String,
    },
    /// Downloaded data does not match its recorded size or sha256.
    #[error("integrity: {message}")]
    Integrity {
        /// What does not match.
        message: String,
    },
    /// A wait ran out of time.
    #[error("timed out: {what}")]
    Timeout {
        /// What was being waited for.
        what: String,
    },
    /// Any other status.
    #[error("{code:?}: {message}")]
    Other {
        /// The gRPC status code.
        code: tonic::Code,
        /// The server's message.
        message: String,
    },
}

/// The field a server message names: `field: message`, where the field is
/// a dotted path without spaces.
fn split_field(message: &str) -> (Option<String>, String) {
    if let Some((f, rest)) = message.split_once(": ")
        && !f.is_empty()
        && f.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '[' | ']' | '-'))
    {
        return (Some(f.to_string()), rest.to_string());
    }
    (None, message.to_string())
}

impl From<tonic::Status> for SdkError {
    fn from(s: tonic::Status) -> SdkError {
        use tonic::Code;
        let message = s.message().to_string();
        match s.code() {
            Code::NotFound => SdkError::NotFound { what: message },
            Code::InvalidArgument | Code::FailedPrecondition | Code::AlreadyExists | Code::OutOfRange => {
                let (field, message) = split_field(&message);
                SdkError::InvalidArgument { field, message }
            }
            Code::Unauthenticated | Code::PermissionDenied => SdkError::Unauthenticated { message },
            Code::Unavailable | Code::DeadlineExceeded => SdkError::Unavailable { message },
            code => SdkError::Other { code, message },
        }
    }
}

impl From<tonic::transport::Error> for SdkError {
    fn from(e: tonic::transport::Error) -> SdkError {
        let mut message = e.to_string();
        let mut src = std::error::Error::source(&e);
        while let Some(s) = src {
            message.push_str(": ");
            message.push_str(&s.to_string());
            src = s.source();
        }
        SdkError::Unavailable { message }
    }
}

/// A tonic interceptor adding `authorization: Bearer <token>`.
#[derive(Debug, Clone, Default)]
pub struct Bearer(Option<tonic::metadata::MetadataValue<tonic::metadata::Ascii>>);

impl Bearer {
    /// An interceptor for `token` (none: no header). Fails on a token that
    /// is not a valid header value.
    pub fn new(token: Option<&str>) -> Result<Bearer, SdkError> {
        match token {
            None => Ok(Bearer(None)),
            Some(t) => format!("Bearer {t}")
                .parse()
                .map(|v| Bearer(Some(v)))
                .map_err(|_| SdkError::InvalidArgument {
                    field: Some("token".into()),
                    message: "not a valid header value".into(),
                }),
        }
    }
}

impl tonic::service::Interceptor for Bearer {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

/// A channel with the bearer interceptor.
pub type AuthChannel = InterceptedService<Channel, Bearer>;

/// Opens a lazy channel to `url` (`http://host:port`): nothing is
/// connected until the first call, so a worker may start before its server.
pub fn lazy_channel(url: &str) -> Result<Channel, SdkError> {
    Ok(endpoint(url)?.connect_lazy())
}

fn endpoint(url: &str) -> Result<Endpoint, SdkError> {
    Endpoint::from_shared(url.to_string())
        .map_err(|e| SdkError::InvalidArgument {
            field: Some("url".into()),
            message: format!("{url:?}: {e}"),
        })
        .map(|e| {
            e.connect_timeout(Duration::from_secs(5))
                .tcp_nodelay(true)
                .http2_keep_alive_interval(Duration::from_secs(30))
        })
}

/// Whether a task state is final (succeeded, failed or cancelled).
pub fn is_final(state: pb::TaskState) -> bool {
    matches!(
        state,
        pb::TaskState::Succeeded | pb::TaskState::Failed | pb::TaskState::Cancelled
    )
}

/// A stream of one task's events, in `seq` order; it ends after the task's
/// final state event.
pub type TaskEventStream = tokio_stream::wrappers::ReceiverStream<Result<pb::TaskEvent, SdkError>>;

/// Reassembles a model file from its `DownloadModel` chunks and checks it
/// against the version's size and sha256 ([`SdkError::Integrity`] when they
/// differ). Used by [`Client::download_model`] and by workers, which
/// download through `WorkerService`.
pub async fn collect_model(
    version: &pb::ModelVersion,
    stream: &mut tonic::Streaming<pb::ModelChunk>,
) -> Result<Vec<u8>, SdkError> {
    let mut data = Vec::with_capacity(version.size_bytes.min(MAX_MESSAGE_BYTES as u64) as usize);
    while let Some(chunk) = stream.message().await? {
        if chunk.offset != data.len() as u64 {
            return Err(SdkError::Integrity {
                message: format!("chunk at offset {} after {} bytes", chunk.offset, data.len()),
            });
        }
        if chunk.total_bytes != version.size_bytes {
            return Err(SdkError::Integrity {
                message: format!(
                    "chunk says {} bytes in total, the version {}",
                    chunk.total_bytes, version.size_bytes
                ),
            });
        }
        data.extend_from_slice(&chunk.data);
    }
    check_model(version, &data)?;
    Ok(data)
}

/// Checks model file bytes against the version's size and sha256.
pub fn check_model(version: &pb::ModelVersion, data: &[u8]) -> Result<(), SdkError> {
    if data.len() as u64 != version.size_bytes {
        return Err(SdkError::Integrity {
            message: format!("received {} bytes, expected {}", data.len(), version.size_bytes),
        });
    }
    let sha = hex::encode(Sha256::digest(data));
    if !sha.eq_ignore_ascii_case(&version.sha256) {
        return Err(SdkError::Integrity {
            message: format!("sha256 {sha} does not match the recorded {}", version.sha256),
        });
    }
    Ok(())
}

/// A connection to a switchpush server. Cheap to clone; clones share the
/// HTTP/2 connection.
#[derive(Debug, Clone)]
pub struct Client {
    channel: AuthChannel,
}

impl Client {
    /// Connects to `url` (e.g. `http://127.0.0.1:50051`) with an optional
    /// client bearer token.
    pub async fn connect(url: &str, token: Option<String>) -> Result<Client, SdkError> {
        let bearer = Bearer::new(token.as_deref())?;
        let channel = endpoint(url)?.connect().await?;
        Ok(Client {
            channel: InterceptedService::new(channel, bearer),
        })
    }

    /// A client over an existing channel (e.g. a [`lazy_channel`]).
    pub fn from_channel(channel: Channel, token: Option<String>) -> Result<Client, SdkError> {
        Ok(Client {
            channel: InterceptedService::new(channel, Bearer::new(token.as_deref())?),
        })
    }

    /// The raw `ObjectService` client.
    pub fn objects(&self) -> pb::object_service_client::ObjectServiceClient<AuthChannel> {
        pb::object_service_client::ObjectServiceClient::new(self.channel.clone())
            .max_encoding_message_size(MAX_MESSAGE_BYTES)
    }

    /// The raw `TaskService` client.
    pub fn tasks(&self) -> pb::task_service_client::TaskServiceClient<AuthChannel> {
        pb::task_service_client::TaskServiceClient::new(self.channel.clone())
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
    }

    /// The raw `ModelService` client.
    pub fn models(&self) -> pb::model_service_client::ModelServiceClient<AuthChannel> {
        pb::model_service_client::ModelServiceClient::new(self.channel.clone())
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
    }

    /// The raw `PlanService` client.
    pub fn planner(&self) -> pb::plan_service_client::PlanServiceClient<AuthChannel> {
        pb::plan_service_client::PlanServiceClient::new(self.channel.clone())
    }

    // ----- objects -----

    /// Registers a custom object (a new version when the name exists).
    pub async fn register_object(&self, req: pb::RegisterObjectRequest) -> Result<pb::ObjectVersion, SdkError> {
        Ok(self.objects().register_object(req).await?.into_inner())
    }

    /// One object version (`version` 0: the latest).
    pub async fn get_object(&self, name: &str, version: u32) -> Result<pb::ObjectVersion, SdkError> {
        let req = pb::GetObjectRequest {
            name: name.to_string(),
            version,
        };
        Ok(self.objects().get_object(req).await?.into_inner())
    }

    /// Every object (the latest version of each).
    pub async fn list_objects(&self) -> Result<Vec<pb::ObjectVersion>, SdkError> {
        Ok(self
            .objects()
            .list_objects(pb::ListObjectsRequest {})
            .await?
            .into_inner()
            .objects)
    }

    // ----- tasks -----

    /// Submits a task of any kind; a non-empty `idempotency_key` makes a
    /// retried submission return the first task.
    pub async fn submit(
        &self,
        spec: pb::submit_task_request::Spec,
        idempotency_key: Option<&str>,
    ) -> Result<pb::Task, SdkError> {
        let req = pb::SubmitTaskRequest {
            spec: Some(spec),
            idempotency_key: idempotency_key.unwrap_or_default().to_string(),
        };
        Ok(self.tasks().submit_task(req).await?.into_inner())
    }

    /// Submits a training task.
    pub async fn submit_train(&self, spec: pb::TrainSpec) -> Result<pb::Task, SdkError> {
        self.submit(pb::submit_task_request::Spec::Train(spec), None).await
    }

    /// Submits an evaluation task. `spec.goal_position_tolerance` (m,
    /// 0.002 to 0.1) and `spec.goal_angle_tolerance` (rad, 0.5° to 0.5) set
    /// the episodes' success test; 0 keeps the paper's 0.015 m / 0.0436 rad.
    /// The server refuses others, naming the field, and stores the values
    /// used.
    pub async fn submit_evaluate(&self, spec: pb::EvaluateSpec) -> Result<pb::Task, SdkError> {
        self.submit(pb::submit_task_request::Spec::Evaluate(spec), None).await
    }

    /// Submits a live-episode task (run by a cell executor), with goal
    /// tolerances as [`Client::submit_evaluate`]'s.
    pub async fn submit_live_episode(&self, spec: pb::LiveEpisodeSpec) -> Result<pb::Task, SdkError> {
        self.submit(pb::submit_task_request::Spec::LiveEpisode(spec), None)
            .await
    }

    /// One task.
    pub async fn get_task(&self, id: &str) -> Result<pb::Task, SdkError> {
        let req = pb::GetTaskRequest { id: id.to_string() };
        Ok(self.tasks().get_task(req).await?.into_inner())
    }

    /// One page of tasks, optionally filtered by state and kind (`page_size`
    /// 0: the server's default; `page_token` from the previous page).
    pub async fn list_tasks(
        &self,
        state: Option<pb::TaskState>,
        kind: Option<pb::TaskKind>,
        page_size: u32,
        page_token: &str,
    ) -> Result<pb::ListTasksResponse, SdkError> {
        let req = pb::ListTasksRequest {
            state: state.map_or(0, |s| s as i32),
            kind: kind.map_or(0, |k| k as i32),
            page_size,
            page_token: page_token.to_string(),
        };
        Ok(self.tasks().list_tasks(req).await?.into_inner())
    }

    /// Requests cancellation: a queued task is cancelled at once, a running
    /// one when its worker next heartbeats.
    pub async fn cancel_task(&self, id: &str) -> Result<pb::Task, SdkError> {
        let req = pb::CancelTaskRequest { id: id.to_string() };
        Ok(self.tasks().cancel_task(req).await?.into_inner())
    }

    /// Watches a task: every event after `after_seq` (0: from the start),
    /// then new ones as they happen, ending after the final state. Errors
    /// (also of opening the watch) arrive as stream items.
    pub fn watch_task(&self, id: &str, after_seq: u64) -> TaskEventStream {
        let (tx, rx) = tokio::sync::mpsc::channel(64);
        let mut tasks = self.tasks();
        let req = pb::WatchTaskRequest {
            id: id.to_string(),
            after_seq,
        };
        tokio::spawn(async move {
            let mut stream = match tasks.watch_task(req).await {
                Ok(s) => s.into_inner(),
                Err(e) => {
                    let _ = tx.send(Err(e.into())).await;
                    return;
                }
            };
            loop {
                tokio::select! {
                    item = stream.next() => match item {
                        Some(item) => {
                            let failed = item.is_err();
                            if tx.send(item.map_err(SdkError::from)).await.is_err() || failed {
                                return;
                            }
                        }
                        None => return,
                    },
                    _ = tx.closed() => return,
                }
            }
        });
        tokio_stream::wrappers::ReceiverStream::new(rx)
    }

    /// Waits until the task reaches a final state (watching its events) and
    /// returns it; [`SdkError::Timeout`] after `timeout`.
    pub async fn wait_for_task(&self, id: &str, timeout: Duration) -> Result<pb::Task, SdkError> {
        let wait = async {
            loop {
                let mut events = self.watch_task(id, 0);
                while let Some(e) = events.next().await {
                    e?;
                }
                let task = self.get_task(id).await?;
                if is_final(task.state()) {
                    return Ok(task);
                }
                // The stream ended early (server restart): watch again.
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        };
        tokio::time::timeout(timeout, wait)
            .await
            .map_err(|_| SdkError::Timeout {
                what: format!("task {id} to finish within {timeout:?}"),
            })?
    }

    // ----- episodes and workers -----

    /// One page of a task's stored episodes, oldest first, without their
    /// trajectories and rounds (`page_size` 0: the server's default;
    /// `page_token` from the previous page).
    pub async fn list_episodes(
        &self,
        task_id: &str,
        page_size: u32,
        page_token: &str,
    ) -> Result<pb::ListEpisodesResponse, SdkError> {
        let req = pb::ListEpisodesRequest {
            task_id: task_id.to_string(),
            page_size,
            page_token: page_token.to_string(),
        };
        Ok(self.tasks().list_episodes(req).await?.into_inner())
    }

    /// Every stored episode of a task, oldest first (all pages), without
    /// their trajectories and rounds.
    pub async fn all_episodes(&self, task_id: &str) -> Result<Vec<pb::Episode>, SdkError> {
        let mut out = Vec::new();
        let mut token = String::new();
        loop {
            let page = self.list_episodes(task_id, 1000, &token).await?;
            out.extend(page.episodes);
            if page.next_page_token.is_empty() {
                return Ok(out);
            }
            token = page.next_page_token;
        }
    }

    /// One episode with its rounds and trajectory.
    pub async fn get_episode(&self, id: &str) -> Result<pb::Episode, SdkError> {
        let req = pb::GetEpisodeRequest { id: id.to_string() };
        Ok(self.tasks().get_episode(req).await?.into_inner())
    }

    /// The workers the server has seen, by id, with the tasks each holds.
    pub async fn list_workers(&self) -> Result<Vec<pb::WorkerInfo>, SdkError> {
        Ok(self
            .tasks()
            .list_workers(pb::ListWorkersRequest {})
            .await?
            .into_inner()
            .workers)
    }

    // ----- models -----

    /// Model versions, of one object or (`None`) all.
    pub async fn list_models(&self, object: Option<&str>) -> Result<Vec<pb::ModelVersion>, SdkError> {
        let req = pb::ListModelsRequest {
            object: object.unwrap_or_default().to_string(),
        };
        Ok(self.models().list_models(req).await?.into_inner().models)
    }

    /// One model version by id.
    pub async fn get_model(&self, id: &str) -> Result<pb::ModelVersion, SdkError> {
        self.get_model_by(pb::GetModelRequest {
            id: id.to_string(),
            ..Default::default()
        })
        .await
    }

    /// The model version an object's alias (e.g. `production`) points at.
    pub async fn get_model_by_alias(&self, object: &str, alias: &str) -> Result<pb::ModelVersion, SdkError> {
        self.get_model_by(pb::GetModelRequest {
            object: object.to_string(),
            alias: alias.to_string(),
            ..Default::default()
        })
        .await
    }

    async fn get_model_by(&self, req: pb::GetModelRequest) -> Result<pb::ModelVersion, SdkError> {
        Ok(self.models().get_model(req).await?.into_inner())
    }

    /// Downloads a model version's file (the `switchpush train` model JSON),
    /// reassembled from its chunks and checked against the version's size
    /// and sha256 ([`SdkError::Integrity`] when they differ).
    pub async fn download_model(&self, id: &str) -> Result<Vec<u8>, SdkError> {
        let version = self.get_model(id).await?;
        let req = pb::GetModelRequest {
            id: version.id.clone(),
            ..Default::default()
        };
        let mut stream = self.models().download_model(req).await?.into_inner();
        collect_model(&version, &mut stream).await
    }

    /// Points `alias` of the version's object at model version `id`.
    pub async fn set_alias(&self, id: &str, alias: &str) -> Result<pb::ModelVersion, SdkError> {
        let req = pb::SetAliasRequest {
            id: id.to_string(),
            alias: alias.to_string(),
        };
        Ok(self.models().set_alias(req).await?.into_inner())
    }

    // ----- plan -----

    /// One planning step: the push point and the MPC's planned inputs.
    pub async fn plan(&self, req: pb::PlanRequest) -> Result<pb::PlanResponse, SdkError> {
        Ok(self.planner().plan(req).await?.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuses_map_to_typed_errors() {
        let e: SdkError = tonic::Status::invalid_argument("train.epochs: must be at most 1000").into();
        assert_eq!(
            e,
            SdkError::InvalidArgument {
                field: Some("train.epochs".into()),
                message: "must be at most 1000".into()
            }
        );
        let e: SdkError = tonic::Status::invalid_argument("bad things happened: here").into();
        assert!(matches!(e, SdkError::InvalidArgument { field: None, .. }));
        let e: SdkError = tonic::Status::not_found("task x").into();
        assert_eq!(e.to_string(), "not found: task x");
        let e: SdkError = tonic::Status::permission_denied("no").into();
        assert!(matches!(e, SdkError::Unauthenticated { .. }));
        let e: SdkError = tonic::Status::unavailable("down").into();
        assert!(matches!(e, SdkError::Unavailable { .. }));
        let e: SdkError = tonic::Status::internal("boom").into();
        assert!(matches!(
            e,
            SdkError::Other {
                code: tonic::Code::Internal,
                ..
            }
        ));
    }

    #[test]
    fn check_model_accepts_only_the_recorded_size_and_sha256() {
        let data = b"{\"format\": \"switchpush-model\"}";
        let good = pb::ModelVersion {
            size_bytes: data.len() as u64,
            sha256: hex::encode(Sha256::digest(data)).to_uppercase(),
            ..Default::default()
        };
        assert_eq!(check_model(&good, data), Ok(()));
        let short = pb::ModelVersion {
            size_bytes: data.len() as u64 + 1,
            ..good.clone()
        };
        assert!(matches!(check_model(&short, data), Err(SdkError::Integrity { .. })));
        let mut other = data.to_vec();
        other[0] = b'[';
        let e = check_model(&good, &other).unwrap_err();
        assert!(e.to_string().contains("does not match"), "{e}");
    }
}
