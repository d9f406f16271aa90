//! Task calls: checking and normalising a submission, reading, listing and
//! cancelling tasks, and a task's events, stored and streamed.

use super::{Api, MAX_EPISODES, MAX_EPOCHS, stopped};
use crate::error::{ApiError, echo};
use crate::store::valid_name;
use crate::types::{ListTasks, Method, SubmitTask, Task, TaskEvent, TaskEventList, TaskPage, TaskSpec};
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use tonic::Code;

/// A spec's goal tolerances, checked ([`crate::tolerance::resolve`]) and
/// with 0 replaced by the default, so the stored spec says what was used.
fn tolerances(prefix: &str, position: f64, angle: f64) -> Result<(f64, f64), ApiError> {
    crate::tolerance::resolve(prefix, position, angle).map_err(|e| ApiError::invalid(e.field, e.message))
}

impl Api {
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
}
