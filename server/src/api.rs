//! The service layer: every call of the API, validated, over the
//! [`Store`]. The gRPC services ([`crate::grpc`]) and the REST handlers
//! ([`crate::rest`]) both call these methods, so the same read returns the
//! same data through either.

use crate::convert;
use crate::error::{ApiError, echo};
use crate::plan;
use crate::store::{Store, StoreError, StoredObject, valid_name};
use crate::types::*;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use switchpush_core::Object;
use switchpush_core::learn::ddpg::DdpgModelFile;
use switchpush_core::learn::{ModelFile, QPolicy, TrainConfig};
use tokio::sync::{mpsc, watch};
use tonic::Code;

/// Lease lengths accepted from workers.
pub const MAX_LEASE_SECONDS: u32 = 600;
/// Most episodes an evaluation may ask for (as a training task's final
/// evaluation: [`TrainConfig::MAX_EVAL_EPISODES`]).
pub const MAX_EPISODES: u32 = TrainConfig::MAX_EVAL_EPISODES as u32;
/// Most epochs a training task may ask for.
pub const MAX_EPOCHS: u32 = TrainConfig::MAX_EPOCHS as u32;

/// Built objects by (name, version): versions are immutable.
type ObjectCache = Arc<Mutex<HashMap<(String, u32), Arc<(StoredObject, Object)>>>>;

/// The shared service layer. Cheap to clone.
#[derive(Clone)]
pub struct Api {
    store: Store,
    default_lease_seconds: u32,
    objects: ObjectCache,
    policies: Arc<Mutex<HashMap<String, Arc<QPolicy>>>>,
    cells: crate::cells::Cells,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A spec's goal tolerances, checked ([`crate::tolerance::resolve`]) and
/// with 0 replaced by the default, so the stored spec says what was used.
fn tolerances(prefix: &str, position: f64, angle: f64) -> Result<(f64, f64), ApiError> {
    crate::tolerance::resolve(prefix, position, angle).map_err(|e| ApiError::invalid(e.field, e.message))
}

/// Resolves once the shutdown flag is true (or its sender is gone).
pub(crate) async fn stopped(rx: &mut watch::Receiver<bool>) {
    let _ = rx.wait_for(|s| *s).await;
}

impl Api {
    pub fn new(store: Store, default_lease_seconds: u32) -> Api {
        Api {
            store,
            default_lease_seconds,
            objects: Default::default(),
            policies: Default::default(),
            cells: Default::default(),
        }
    }

    pub fn store(&self) -> &Store {
        &self.store
    }

    /// The lab cells the workers report.
    pub fn cells(&self) -> &crate::cells::Cells {
        &self.cells
    }

    // ----- objects -----

    /// An object version and its core object (cached: versions are immutable).
    async fn object_at(&self, name: &str, version: u32) -> Result<Arc<(StoredObject, Object)>, StoreError> {
        if version != 0
            && let Some(hit) = lock(&self.objects).get(&(name.to_string(), version))
        {
            return Ok(hit.clone());
        }
        let stored = self.store.object(name, version).await?;
        let key = (stored.name.clone(), stored.version);
        if let Some(hit) = lock(&self.objects).get(&key) {
            return Ok(hit.clone());
        }
        let object = Object::from_spec(&stored.spec).map_err(|e| StoreError::Corrupt {
            what: "object spec",
            message: e.to_string(),
        })?;
        let entry = Arc::new((stored, object));
        lock(&self.objects).insert(key, entry.clone());
        Ok(entry)
    }

    /// Resolves an object named in a spec: unknown names and versions are
    /// invalid arguments of `prefix.object` / `prefix.object_version`.
    async fn spec_object(
        &self,
        prefix: &str,
        name: &str,
        version: u32,
    ) -> Result<Arc<(StoredObject, Object)>, ApiError> {
        if name.is_empty() {
            return Err(ApiError::invalid(format!("{prefix}.object"), "required"));
        }
        match self.object_at(name, version).await {
            Ok(o) => Ok(o),
            Err(StoreError::NotFound { field: "name", .. }) => Err(ApiError::invalid(
                format!("{prefix}.object"),
                format!("unknown object {}", echo(name)),
            )),
            Err(StoreError::NotFound { .. }) => Err(ApiError::invalid(
                format!("{prefix}.object_version"),
                format!("object {} has no version {version}", echo(name)),
            )),
            Err(e) => Err(e.into()),
        }
    }

    /// The object a registration would build, checked as
    /// [`Api::register_object`] checks it, without storing anything: the
    /// dashboard's preview. Its version is 0.
    pub fn preview_object(&self, req: &RegisterObject) -> Result<ObjectVersion, ApiError> {
        if !crate::store::valid_name(&req.name) {
            return Err(ApiError::invalid(
                "name",
                format!(
                    "must be 1 to 64 letters, digits, '-', '_' or '.', got {}",
                    echo(&req.name)
                ),
            ));
        }
        let object = checked_object(req)?;
        let spec = object.to_spec();
        let stored = crate::store::StoredObject {
            name: req.name.clone(),
            version: 0,
            spec,
            builtin: false,
            created_unix_ms: 0,
        };
        Ok(convert::object_version(&stored, &object))
    }

    pub async fn register_object(&self, req: &RegisterObject) -> Result<ObjectVersion, ApiError> {
        let object = checked_object(req)?;
        // Store the normalised spec (CoM, push points resolved), so a version
        // is rebuilt identically whatever the generator does later.
        let stored = self.store.register_object(&object.to_spec()).await?;
        // Answer with the object rebuilt from what was stored, as every later
        // read is (given push points are re-projected onto the boundary, which
        // can move them by rounding).
        let o = self.object_at(&stored.name, stored.version).await?;
        Ok(convert::object_version(&o.0, &o.1))
    }

    pub async fn get_object(&self, name: &str, version: u32) -> Result<ObjectVersion, ApiError> {
        if name.is_empty() {
            return Err(ApiError::invalid("name", "required"));
        }
        let o = self.object_at(name, version).await?;
        Ok(convert::object_version(&o.0, &o.1))
    }

    pub async fn list_objects(&self) -> Result<ObjectList, ApiError> {
        let mut objects = Vec::new();
        for s in self.store.list_objects().await? {
            let o = self.object_at(&s.name, s.version).await?;
            objects.push(convert::object_version(&o.0, &o.1));
        }
        Ok(ObjectList { objects })
    }

    // ----- models -----

    /// A model given by id or by an alias of `object`.
    async fn resolve_model(&self, field: &str, object: &str, model: &str) -> Result<ModelVersion, ApiError> {
        match self.store.model_version(model).await {
            Ok(m) if m.object == object => return Ok(m),
            Ok(m) => {
                return Err(ApiError::invalid(
                    field,
                    format!(
                        "model version {} is for object {}, not {}",
                        echo(model),
                        echo(&m.object),
                        echo(object)
                    ),
                ));
            }
            Err(StoreError::NotFound { .. }) => {}
            Err(e) => return Err(e.into()),
        }
        match self.store.model_by_alias(object, model).await {
            Ok(m) => Ok(m),
            Err(StoreError::NotFound { .. }) => Err(ApiError::not_found(
                field,
                format!("no model version or alias {} of object {}", echo(model), echo(object)),
            )),
            Err(e) => Err(e.into()),
        }
    }

    pub async fn list_models(&self, object: &str) -> Result<ModelList, ApiError> {
        let object = if object.is_empty() { None } else { Some(object) };
        Ok(ModelList {
            models: self.store.list_models(object).await?,
        })
    }

    /// By id, or (id empty) by object and alias.
    pub async fn get_model(&self, id: &str, object: &str, alias: &str) -> Result<ModelVersion, ApiError> {
        if !id.is_empty() {
            return Ok(self.store.model_version(id).await?);
        }
        if object.is_empty() {
            return Err(ApiError::invalid("id", "required (or give object and alias)"));
        }
        if alias.is_empty() {
            return Err(ApiError::invalid("alias", "required with object when id is empty"));
        }
        Ok(self.store.model_by_alias(object, alias).await?)
    }

    /// The model file bytes and its version.
    pub async fn model_weights(
        &self,
        id: &str,
        object: &str,
        alias: &str,
    ) -> Result<(ModelVersion, Vec<u8>), ApiError> {
        let m = self.get_model(id, object, alias).await?;
        let bytes = self.store.model_weights(&m.id).await?;
        Ok((m, bytes))
    }

    pub async fn set_alias(&self, id: &str, alias: &str) -> Result<ModelVersion, ApiError> {
        if id.is_empty() {
            return Err(ApiError::invalid("id", "required"));
        }
        Ok(self.store.set_alias(id, alias).await?)
    }

    async fn policy(&self, model: &ModelVersion, object: &Object) -> Result<Arc<QPolicy>, ApiError> {
        if let Some(p) = lock(&self.policies).get(&model.id) {
            return Ok(p.clone());
        }
        let bytes = self.store.model_weights(&model.id).await?;
        let text = std::str::from_utf8(&bytes).map_err(|_| {
            ApiError::failed_precondition("model", format!("model version {} is not a model file", model.id))
        })?;
        if DdpgModelFile::is_one(text) {
            return Err(ApiError::failed_precondition(
                "model",
                format!(
                    "model version {} is a DDPG-HER model: it moves the pusher directly and chooses no push \
                     point, so it cannot plan one; give an SP-MPC or SP-PP model",
                    model.id
                ),
            ));
        }
        let file = ModelFile::parse(text, "model")
            .map_err(|e| ApiError::failed_precondition("model", format!("model version {}: {e}", model.id)))?;
        let policy = QPolicy::from_model(file, object)
            .map_err(|e| ApiError::failed_precondition("model", format!("model version {}: {e}", model.id)))?;
        let policy = Arc::new(policy);
        lock(&self.policies).insert(model.id.clone(), policy.clone());
        Ok(policy)
    }

    // ----- plan -----

    pub async fn plan(&self, req: &PlanRequest) -> Result<PlanResponse, ApiError> {
        if req.object.is_empty() {
            return Err(ApiError::invalid("object", "required"));
        }
        let entry = match self.object_at(&req.object, req.object_version).await {
            Ok(o) => o,
            Err(StoreError::NotFound { field: "name", .. }) => {
                return Err(ApiError::not_found(
                    "object",
                    format!("unknown object {}", echo(&req.object)),
                ));
            }
            Err(StoreError::NotFound { .. }) => {
                return Err(ApiError::not_found(
                    "object_version",
                    format!("object {} has no version {}", echo(&req.object), req.object_version),
                ));
            }
            Err(e) => return Err(e.into()),
        };
        let policy = if req.model.is_empty() || req.push_point != 0 {
            None
        } else {
            let m = self.resolve_model("model", &req.object, &req.model).await?;
            Some(self.policy(&m, &entry.1).await?)
        };
        let (pose, goal, pp) = (req.pose, req.goal, req.push_point);
        tokio::task::spawn_blocking(move || plan::plan(&entry.1, pose, goal, pp, policy.as_deref()))
            .await
            .map_err(|e| ApiError::internal(format!("plan: {e}")))?
    }

    // ----- tasks -----

    async fn spec_model(&self, field: &str, object: &str, model: &str) -> Result<String, ApiError> {
        let m = self.resolve_model(field, object, model).await.map_err(|e| ApiError {
            code: Code::InvalidArgument,
            ..e
        })?;
        Ok(m.id)
    }

    /// Checks a submission and resolves its object version (and model
    /// aliases, to the version they point at now).
    async fn normalise(&self, req: &SubmitTask) -> Result<TaskSpec, ApiError> {
        let set = req.train.is_some() as u8 + req.evaluate.is_some() as u8 + req.live_episode.is_some() as u8;
        if set != 1 {
            return Err(ApiError::invalid(
                "spec",
                "set exactly one of train, evaluate or live_episode",
            ));
        }
        if let Some(s) = &req.train {
            let mut s = s.clone();
            let o = self.spec_object("train", &s.object, s.object_version).await?;
            s.object_version = o.0.version;
            if s.method == Method::Unspecified {
                s.method = Method::SpMpc;
            }
            if s.epochs > MAX_EPOCHS {
                return Err(ApiError::invalid(
                    "train.epochs",
                    format!(
                        "must be at most {MAX_EPOCHS} (or 0 to train to the targets), got {}",
                        s.epochs
                    ),
                ));
            }
            if s.method == Method::DdpgHer {
                // The baseline has its own configuration (DdpgConfig's keys,
                // as JSON only) and no continuation from a parent.
                if s.config.is_some() {
                    return Err(ApiError::invalid(
                        "train.config",
                        "the typed TrainConfig configures the DQN of SP-MPC and SP-PP; give a DDPG-HER \
                         configuration as config_json (DdpgConfig's keys)",
                    ));
                }
                if !s.parent_model.is_empty() {
                    return Err(ApiError::invalid(
                        "train.parent_model",
                        "a DDPG-HER run starts from fresh weights; leave parent_model empty",
                    ));
                }
                switchpush_core::learn::ddpg::DdpgConfig::from_task_json(&s.config_json, "train.config_json")
                    .map_err(|e| ApiError::from_prefixed(Code::InvalidArgument, "", &e))?;
                return Ok(TaskSpec::Train(s));
            }
            // Checked whole by the parser the worker runs, so what is queued
            // is what trains; a typed config is stored as its JSON too.
            s.config_json = crate::train_config::checked_config_json("train", s.config.as_deref(), &s.config_json)?;
            if !s.parent_model.is_empty() {
                s.parent_model = self
                    .spec_model("train.parent_model", &s.object, &s.parent_model)
                    .await?;
            }
            return Ok(TaskSpec::Train(s));
        }
        if let Some(s) = &req.evaluate {
            let mut s = s.clone();
            let o = self.spec_object("evaluate", &s.object, s.object_version).await?;
            s.object_version = o.0.version;
            if s.method == Method::Unspecified {
                s.method = Method::SpMpc;
            }
            if s.model.is_empty() && s.method == Method::DdpgHer {
                return Err(ApiError::invalid(
                    "evaluate.model",
                    "METHOD_DDPG_HER evaluates a DDPG-HER model: give its version id or alias",
                ));
            }
            if s.model.is_empty() {
                if s.selector.is_empty() {
                    s.selector = "greedy".into();
                }
                if !matches!(s.selector.as_str(), "greedy" | "random") {
                    return Err(ApiError::invalid(
                        "evaluate.selector",
                        format!("must be \"greedy\" or \"random\", got {}", echo(&s.selector)),
                    ));
                }
            } else {
                if !s.selector.is_empty() {
                    return Err(ApiError::invalid(
                        "evaluate.selector",
                        "give either a model or a selector, not both",
                    ));
                }
                s.model = self.spec_model("evaluate.model", &s.object, &s.model).await?;
            }
            if s.episodes == 0 {
                s.episodes = 120;
            }
            if s.episodes > MAX_EPISODES {
                return Err(ApiError::invalid(
                    "evaluate.episodes",
                    format!("must be at most {MAX_EPISODES}, got {}", s.episodes),
                ));
            }
            (s.goal_position_tolerance, s.goal_angle_tolerance) =
                tolerances("evaluate.", s.goal_position_tolerance, s.goal_angle_tolerance)?;
            return Ok(TaskSpec::Evaluate(s));
        }
        let Some(s) = &req.live_episode else {
            return Err(ApiError::invalid(
                "spec",
                "set exactly one of train, evaluate or live_episode",
            ));
        };
        let mut s = s.clone();
        if !valid_name(&s.cell_id) {
            return Err(ApiError::invalid(
                "live_episode.cell_id",
                format!(
                    "must be 1 to 64 characters of letters, digits, '-', '_' or '.', got {}",
                    echo(&s.cell_id)
                ),
            ));
        }
        let o = self.spec_object("live_episode", &s.object, s.object_version).await?;
        s.object_version = o.0.version;
        let goal = s
            .goal
            .ok_or_else(|| ApiError::invalid("live_episode.goal", "required"))?;
        if ![goal.x, goal.y, goal.theta].iter().all(|v| v.is_finite()) {
            return Err(ApiError::invalid("live_episode.goal", "must be finite"));
        }
        (s.goal_position_tolerance, s.goal_angle_tolerance) =
            tolerances("live_episode.", s.goal_position_tolerance, s.goal_angle_tolerance)?;
        if !s.model.is_empty() {
            s.model = self.spec_model("live_episode.model", &s.object, &s.model).await?;
        }
        Ok(TaskSpec::LiveEpisode(s))
    }

    pub async fn submit_task(&self, req: &SubmitTask) -> Result<Task, ApiError> {
        if req.idempotency_key.len() > 128 {
            return Err(ApiError::invalid("idempotency_key", "must be at most 128 characters"));
        }
        let spec = self.normalise(req).await?;
        let key = if req.idempotency_key.is_empty() {
            None
        } else {
            Some(req.idempotency_key.as_str())
        };
        let (task, created) = self.store.submit(&spec, key).await?;
        if created {
            tracing::info!(task = %task.id, kind = ?task.kind, "task submitted");
        }
        Ok(task)
    }

    pub async fn get_task(&self, id: &str) -> Result<Task, ApiError> {
        if id.is_empty() {
            return Err(ApiError::invalid("id", "required"));
        }
        Ok(self.store.task(id).await?)
    }

    pub async fn list_tasks(&self, req: &ListTasks) -> Result<TaskPage, ApiError> {
        Ok(self
            .store
            .list_tasks(req.state, req.kind, req.page_size, &req.page_token)
            .await?)
    }

    pub async fn cancel_task(&self, id: &str) -> Result<Task, ApiError> {
        if id.is_empty() {
            return Err(ApiError::invalid("id", "required"));
        }
        Ok(self.store.cancel(id).await?)
    }

    /// Stored events of a task after `after_seq` (at most 10 000).
    pub async fn task_events(&self, id: &str, after_seq: u64) -> Result<TaskEventList, ApiError> {
        self.get_task(id).await?;
        Ok(TaskEventList {
            events: self.store.events_after(id, after_seq, 10_000).await?,
        })
    }

    /// Streams a task's events after `after_seq`, then live ones, until the
    /// task is final (or `shutdown` turns true, or the receiver is dropped).
    pub async fn watch_task(
        &self,
        id: &str,
        after_seq: u64,
        mut shutdown: watch::Receiver<bool>,
    ) -> Result<mpsc::Receiver<Result<TaskEvent, ApiError>>, ApiError> {
        self.get_task(id).await?;
        let (tx, rx) = mpsc::channel(64);
        let store = self.store.clone();
        let id = id.to_string();
        tokio::spawn(async move {
            let mut last = after_seq;
            let mut sub = store.subscribe();
            loop {
                // Read the state first: a final state's event is committed
                // with it, so reading the events afterwards includes it.
                let state = match store.task(&id).await {
                    Ok(t) => t.state,
                    Err(e) => {
                        let _ = tx.send(Err(e.into())).await;
                        return;
                    }
                };
                loop {
                    match store.events_after(&id, last, 500).await {
                        Ok(events) if events.is_empty() => break,
                        Ok(events) => {
                            for e in events {
                                last = e.seq;
                                if tx.send(Ok(e)).await.is_err() {
                                    return;
                                }
                            }
                        }
                        Err(e) => {
                            let _ = tx.send(Err(e.into())).await;
                            return;
                        }
                    }
                }
                if state.is_final() {
                    return;
                }
                // Wait for an event of this task (or poll after a second, in
                // case the broadcast lagged).
                let wait = async {
                    loop {
                        match sub.recv().await {
                            Ok(t) if t == id => return,
                            Ok(_) => continue,
                            Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => return,
                            Err(tokio::sync::broadcast::error::RecvError::Closed) => std::future::pending::<()>().await,
                        }
                    }
                };
                tokio::select! {
                    _ = wait => {}
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                    _ = tx.closed() => return,
                    _ = stopped(&mut shutdown) => {
                        let _ = tx.send(Err(ApiError::new(Code::Unavailable, "", "the server is shutting down"))).await;
                        return;
                    }
                }
            }
        });
        Ok(rx)
    }

    // ----- workers -----

    pub async fn lease(&self, worker: &str, kinds: &[TaskKind], lease_seconds: u32) -> Result<Option<Lease>, ApiError> {
        let secs = match lease_seconds {
            0 => self.default_lease_seconds,
            1..=MAX_LEASE_SECONDS => lease_seconds,
            _ => {
                return Err(ApiError::invalid(
                    "lease_seconds",
                    format!("must be 1 to {MAX_LEASE_SECONDS} (or 0 for the default), got {lease_seconds}"),
                ));
            }
        };
        let lease = self.store.lease(worker, kinds, secs).await?;
        if let Some(l) = &lease {
            tracing::info!(task = %l.task.id, worker, attempt = l.task.attempts, "task leased");
        }
        Ok(lease)
    }

    pub async fn heartbeat(&self, lease_id: &str) -> Result<crate::store::HeartbeatInfo, ApiError> {
        Ok(self.store.heartbeat(lease_id).await?)
    }

    pub async fn report_progress(&self, lease_id: &str, events: &[EventBody]) -> Result<(), ApiError> {
        self.store.report_progress(lease_id, events).await?;
        Ok(())
    }

    /// Stores a checkpoint and (given) its epoch's metrics event, in one
    /// transaction.
    pub async fn upload_checkpoint(
        &self,
        lease_id: &str,
        epoch: u32,
        data: &[u8],
        metrics: Option<&EpochMetrics>,
    ) -> Result<(), ApiError> {
        Ok(self.store.put_checkpoint(lease_id, epoch, data, metrics).await?)
    }

    pub async fn checkpoint(&self, lease_id: &str) -> Result<Option<Checkpoint>, ApiError> {
        Ok(self.store.checkpoint(lease_id).await?)
    }

    /// Stores a model file uploaded by a training task's worker.
    pub async fn upload_model(&self, lease_id: &str, data: &[u8], parent_id: &str) -> Result<ModelVersion, ApiError> {
        let task = self.store.lease_task(lease_id).await?;
        let Some(train) = &task.train else {
            return Err(ApiError::failed_precondition(
                "lease_id",
                format!(
                    "task {} is not a training task; only training tasks upload models",
                    task.id
                ),
            ));
        };
        let text = std::str::from_utf8(data).map_err(|_| {
            ApiError::invalid(
                "data",
                "not UTF-8 text; expected a model file as `switchpush train` writes it",
            )
        })?;
        let entry = self.object_at(&train.object, train.object_version).await?;
        let check_object = |meta: &switchpush_core::learn::ObjectMeta| {
            meta.check(&entry.1)
                .map_err(|e| ApiError::from_prefixed(Code::InvalidArgument, "data.", &e.to_string()))
        };
        let (method, seed, hyperparameters, metrics) = if DdpgModelFile::is_one(text) {
            let file = DdpgModelFile::parse(text, "data")
                .map_err(|e| ApiError::from_prefixed(Code::InvalidArgument, "", &e.to_string()))?;
            check_object(&file.object)?;
            let hyperparameters = serde_json::json!({
                "config": file.config,
                "exec": file.exec,
                "actor": file.actor,
            });
            let metrics = serde_json::to_string(&file.metrics).map_err(ApiError::internal)?;
            (Method::DdpgHer, file.seed, hyperparameters, metrics)
        } else {
            let file = ModelFile::parse(text, "data")
                .map_err(|e| ApiError::from_prefixed(Code::InvalidArgument, "", &e.to_string()))?;
            check_object(&file.object)?;
            let method = match file.method {
                switchpush_core::executor::Method::SpMpc => Method::SpMpc,
                switchpush_core::executor::Method::SpPp => Method::SpPp,
            };
            let hyperparameters = serde_json::json!({
                "config": file.config,
                "exec": file.exec,
                "network": file.network,
            });
            let metrics = serde_json::to_string(&file.metrics).map_err(ApiError::internal)?;
            (method, file.seed, hyperparameters, metrics)
        };
        if (method == Method::DdpgHer) != (train.method == Method::DdpgHer) {
            return Err(ApiError::invalid(
                "data",
                format!(
                    "a {} model file for a {} training task",
                    method.as_db(),
                    train.method.as_db()
                ),
            ));
        }
        let parent = if !parent_id.is_empty() {
            Some(parent_id.to_string())
        } else if !train.parent_model.is_empty() {
            Some(train.parent_model.clone())
        } else {
            None
        };
        let new = NewModelVersion {
            object: train.object.clone(),
            object_version: train.object_version,
            method,
            seed,
            hyperparameters_json: hyperparameters.to_string(),
            metrics_json: metrics,
            parent_id: parent,
            weights: data.to_vec(),
            expected_sha256: None,
            task_id: Some(task.id.clone()),
            lease_id: Some(lease_id.to_string()),
        };
        let m = self.store.insert_model_version(&new).await?;
        tracing::info!(task = %task.id, model = %m.id, "model version stored");
        Ok(m)
    }

    /// Stores an episode (`switchpush episode --json` output) of the lease's
    /// task at its index ([`crate::episodes::new_episode`] checks it; the
    /// store checks the lease again in the transaction that stores it).
    pub async fn upload_episode(&self, lease_id: &str, up: &UploadEpisode) -> Result<EpisodeRecord, ApiError> {
        let task = self.store.lease_task(lease_id).await?;
        let new = crate::episodes::new_episode(&task, up)?;
        Ok(self.store.insert_episode(lease_id, &new).await?)
    }

    // ----- episodes and workers (client role) -----

    /// One page of a task's episodes, without trajectories and rounds.
    pub async fn list_episodes(&self, req: &ListEpisodes) -> Result<EpisodePage, ApiError> {
        if req.task_id.is_empty() {
            return Err(ApiError::invalid("task_id", "required"));
        }
        let (records, next_page_token) = self
            .store
            .list_episodes(&req.task_id, req.page_size, &req.page_token)
            .await?;
        let episodes = records
            .iter()
            .map(crate::episodes::episode_out)
            .collect::<Result<Vec<_>, _>>()?;
        Ok(EpisodePage {
            episodes,
            next_page_token,
        })
    }

    /// One episode with its rounds and trajectory.
    pub async fn get_episode(&self, id: &str) -> Result<Episode, ApiError> {
        if id.is_empty() {
            return Err(ApiError::invalid("id", "required"));
        }
        crate::episodes::episode_out(&self.store.episode(id).await?)
    }

    pub async fn list_workers(&self) -> Result<WorkerList, ApiError> {
        Ok(WorkerList {
            workers: self.store.list_workers().await?,
        })
    }

    /// Records the cells a worker sees and returns those to HALT now. At
    /// most [`crate::cells::MAX_CELLS_PER_REPORT`] cells; a cell whose id is
    /// not a cell id, whose texts are too long or whose poses are not
    /// finite is left out (logged, naming the field), so one bad cell
    /// never hides the others or their HALTs.
    pub async fn report_cells(
        &self,
        worker: &str,
        cells: Vec<crate::cells::CellSeen>,
    ) -> Result<Vec<String>, ApiError> {
        if worker.is_empty() || worker.len() > 128 {
            return Err(ApiError::invalid(
                "worker_id",
                format!("must be 1 to 128 characters, got {} characters", worker.len()),
            ));
        }
        if cells.len() > crate::cells::MAX_CELLS_PER_REPORT {
            return Err(ApiError::invalid(
                "cells",
                format!("{} cells; at most {}", cells.len(), crate::cells::MAX_CELLS_PER_REPORT),
            ));
        }
        let kept = cells
            .into_iter()
            .enumerate()
            .filter_map(|(i, c)| match check_cell(&c) {
                Ok(()) => Some(c),
                Err((field, why)) => {
                    tracing::warn!(worker = %echo(worker), "a reported cell left out: cells[{i}].{field}: {why}");
                    None
                }
            })
            .collect();
        Ok(self.cells.report(worker, kept, crate::store::now_ms()))
    }

    /// A worker process died: its tasks end their attempts now
    /// ([`crate::Store::release_worker`]).
    pub async fn release_worker(&self, worker: &str, reason: &str) -> Result<Vec<String>, ApiError> {
        let ids = self.store.release_worker(worker, reason).await?;
        tracing::warn!(worker, tasks = ?ids, "worker released by its supervisor: {reason}");
        Ok(ids)
    }

    pub async fn complete(&self, lease_id: &str, outcome: &Outcome) -> Result<Task, ApiError> {
        let t = self.store.complete(lease_id, outcome).await?;
        tracing::info!(task = %t.id, state = ?t.state, "task completed");
        Ok(t)
    }
}

/// A registration's object, checked: not a built-in's name, push points
/// given or generated (not both), and a footprint, CoM, h and points that
/// core accepts.
fn checked_object(req: &RegisterObject) -> Result<Object, ApiError> {
    if switchpush_core::object::builtin_names()
        .iter()
        .any(|b| b.eq_ignore_ascii_case(&req.name))
    {
        return Err(ApiError::invalid(
            "name",
            format!("{} is a built-in object and cannot be re-registered", echo(&req.name)),
        ));
    }
    if !req.push_points.is_empty() && req.generate_push_points != 0 {
        return Err(ApiError::invalid(
            "generate_push_points",
            "give either push_points or generate_push_points, not both",
        ));
    }
    let spec = convert::register_spec(req);
    Object::from_spec(&spec).map_err(|e| ApiError::from_prefixed(Code::InvalidArgument, "", &e.to_string()))
}

/// What is wrong with a reported cell, if anything: (field, why).
fn check_cell(c: &crate::cells::CellSeen) -> Result<(), (&'static str, String)> {
    let id_ok = !c.cell_id.is_empty()
        && c.cell_id.len() <= 64
        && c.cell_id
            .chars()
            .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-');
    if !id_ok {
        return Err((
            "cell_id",
            format!("not a cell id ([A-Za-z0-9_-], 1 to 64): {}", echo(&c.cell_id)),
        ));
    }
    for (field, v, max) in [
        ("description_json", &c.description_json, 16_384),
        ("status", &c.status, 32),
        ("reason", &c.reason, 1024),
        ("claimed_by", &c.claimed_by, 256),
    ] {
        if v.len() > max {
            return Err((field, format!("is {} bytes; at most {max}", v.len())));
        }
    }
    if !c.object.iter().flatten().all(|v| v.is_finite()) {
        return Err(("object", "must be finite".into()));
    }
    if !c.pusher.iter().flatten().all(|v| v.is_finite()) {
        return Err(("pusher", "must be finite".into()));
    }
    Ok(())
}
