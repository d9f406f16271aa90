//! The task queue: submit (idempotent with a key), read and list, cancel,
//! lease, heartbeat, progress, complete (exactly once) and the reaper that
//! returns lapsed leases to the queue or quarantines a task.

use super::{
    Backend, Params, Result, Store, StoreError, Tx, corrupt, decode_token, encode_token, new_id, now_ms,
    page_size_or_default,
};
use crate::error::echo;
use crate::types::*;
use sqlx::Row;
use sqlx::any::AnyRow;

/// A task's lease as a heartbeat sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeartbeatInfo {
    pub cancel_requested: bool,
    pub expires_unix_ms: i64,
}

const TASK_COLUMNS: &str = "id, kind, state, spec_json, attempts, worker_id, error, cancel_requested, model_version, \
                            result_json, created_ms, updated_ms, last_failure";

/// The most of a worker's failure reason kept (bytes).
pub const MAX_FAILURE_BYTES: usize = 2000;

fn task_from_row(row: &AnyRow) -> Result<Task> {
    let spec_json: String = row.try_get("spec_json")?;
    let spec: TaskSpec = serde_json::from_str(&spec_json).map_err(|e| corrupt("task spec", e))?;
    let mut task = Task {
        id: row.try_get("id")?,
        kind: TaskKind::from_db(&row.try_get::<String, _>("kind")?),
        state: TaskState::from_db(&row.try_get::<String, _>("state")?),
        train: None,
        evaluate: None,
        live_episode: None,
        attempts: row.try_get::<i64, _>("attempts")? as u32,
        worker_id: row.try_get::<Option<String>, _>("worker_id")?.unwrap_or_default(),
        error: row.try_get("error")?,
        cancel_requested: row.try_get::<i64, _>("cancel_requested")? != 0,
        model_version: row.try_get::<Option<String>, _>("model_version")?.unwrap_or_default(),
        result_json: row.try_get("result_json")?,
        created_unix_ms: row.try_get("created_ms")?,
        updated_unix_ms: row.try_get("updated_ms")?,
        last_failure: row.try_get("last_failure")?,
    };
    task.set_spec(spec);
    Ok(task)
}

impl Store {
    /// A task read in a write transaction, its row locked until the
    /// transaction ends (on PostgreSQL; [`Backend::for_update`]).
    pub(super) async fn task_in(tx: &mut Tx<'_>, id: &str) -> Result<Option<Task>> {
        let lock = Backend::of(tx).for_update();
        let row = sqlx::query(&format!("SELECT {TASK_COLUMNS} FROM tasks WHERE id = $1{lock}"))
            .bind(id)
            .fetch_optional(&mut **tx)
            .await?;
        row.as_ref().map(task_from_row).transpose()
    }

    /// Queues a task with a normalised spec (object version resolved). With
    /// an idempotency key already used for the same spec, returns that task
    /// (and `false`); for another spec, a conflict.
    pub async fn submit(&self, spec: &TaskSpec, idempotency_key: Option<&str>) -> Result<(Task, bool)> {
        let (object, object_version) = spec.object();
        if object_version == 0 {
            return Err(StoreError::Invalid {
                field: "object_version",
                message: "must be resolved before submission".into(),
            });
        }
        let spec_json = serde_json::to_string(spec).map_err(|e| corrupt("task spec", e))?;
        let (_g, mut tx) = self.begin().await?;
        if let Some(key) = idempotency_key
            && let Some(task) = Self::keyed_task(&mut tx, key, spec).await?
        {
            return Ok((task, false));
        }
        let exists: Option<i64> = sqlx::query_scalar("SELECT 1 FROM object_versions WHERE name = $1 AND version = $2")
            .bind(object)
            .bind(object_version as i64)
            .fetch_optional(&mut *tx)
            .await?;
        if exists.is_none() {
            return Err(StoreError::NotFound {
                field: "object",
                what: format!("object {} version {object_version}", echo(object)),
            });
        }
        let id = new_id();
        let now = now_ms();
        // Two submissions with one key at once (a client retrying through
        // another server): the second waits for the first and inserts
        // nothing, then returns the first's task.
        let inserted = sqlx::query(
            "INSERT INTO tasks (id, kind, state, spec_json, object, object_version, idempotency_key, created_ms, \
             updated_ms) VALUES ($1, $2, 'queued', $3, $4, $5, $6, $7, $8) ON CONFLICT (idempotency_key) DO NOTHING",
        )
        .bind(&id)
        .bind(spec.kind().as_db())
        .bind(&spec_json)
        .bind(object)
        .bind(object_version as i64)
        .bind(idempotency_key)
        .bind(now)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        if inserted.rows_affected() == 0
            && let Some(key) = idempotency_key
        {
            let task = Self::keyed_task(&mut tx, key, spec)
                .await?
                .ok_or_else(|| StoreError::NotFound {
                    field: "idempotency_key",
                    what: format!("the task of key {}", echo(key)),
                })?;
            return Ok((task, false));
        }
        self.append_event(&mut tx, &id, now, &EventBody::State(TaskState::Queued))
            .await?;
        let task = Self::task_in(&mut tx, &id).await?.ok_or_else(|| StoreError::NotFound {
            field: "id",
            what: format!("task {id:?}"),
        })?;
        tx.commit().await?;
        self.notify(&id);
        Ok((task, true))
    }

    /// The task submitted with idempotency key `key`, if any; a conflict
    /// when its spec is not `spec`.
    async fn keyed_task(tx: &mut Tx<'_>, key: &str, spec: &TaskSpec) -> Result<Option<Task>> {
        let row = sqlx::query(&format!("SELECT {TASK_COLUMNS} FROM tasks WHERE idempotency_key = $1"))
            .bind(key)
            .fetch_optional(&mut **tx)
            .await?;
        let Some(row) = row else { return Ok(None) };
        let task = task_from_row(&row)?;
        if task.spec().as_ref() != Some(spec) {
            return Err(StoreError::Conflict {
                field: "idempotency_key",
                message: format!("{key:?} was already used for task {} with a different spec", task.id),
            });
        }
        Ok(Some(task))
    }

    /// A task by id.
    pub async fn task(&self, id: &str) -> Result<Task> {
        let row = sqlx::query(&format!("SELECT {TASK_COLUMNS} FROM tasks WHERE id = $1"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        match row {
            Some(r) => task_from_row(&r),
            None => Err(StoreError::NotFound {
                field: "id",
                what: format!("task {}", echo(id)),
            }),
        }
    }

    /// Tasks newest first, filtered by state and kind (`Unspecified`: any),
    /// `page_size` 1..=1000 (50 when 0), continuing after `page_token`.
    pub async fn list_tasks(
        &self,
        state: TaskState,
        kind: TaskKind,
        page_size: u32,
        page_token: &str,
    ) -> Result<TaskPage> {
        let size = page_size_or_default(page_size)?;
        let after = if page_token.is_empty() {
            None
        } else {
            Some(decode_token(page_token)?)
        };
        let mut sql = format!("SELECT {TASK_COLUMNS} FROM tasks WHERE 1 = 1");
        let mut p = Params::default();
        if state != TaskState::Unspecified {
            sql.push_str(&format!(" AND state = {}", p.next()));
        }
        if kind != TaskKind::Unspecified {
            sql.push_str(&format!(" AND kind = {}", p.next()));
        }
        if after.is_some() {
            let (a, b, c) = (p.next(), p.next(), p.next());
            sql.push_str(&format!(" AND (created_ms < {a} OR (created_ms = {b} AND id < {c}))"));
        }
        sql.push_str(&format!(" ORDER BY created_ms DESC, id DESC LIMIT {}", p.next()));
        let mut q = sqlx::query(&sql);
        if state != TaskState::Unspecified {
            q = q.bind(state.as_db());
        }
        if kind != TaskKind::Unspecified {
            q = q.bind(kind.as_db());
        }
        if let Some((ms, id)) = &after {
            q = q.bind(*ms).bind(*ms).bind(id.clone());
        }
        let rows = q.bind(size as i64 + 1).fetch_all(&self.pool).await?;
        let mut tasks = rows.iter().map(task_from_row).collect::<Result<Vec<_>>>()?;
        let next_page_token = if tasks.len() > size as usize {
            tasks.truncate(size as usize);
            tasks
                .last()
                .map(|t| encode_token(t.created_unix_ms, &t.id))
                .unwrap_or_default()
        } else {
            String::new()
        };
        Ok(TaskPage { tasks, next_page_token })
    }

    /// How many tasks there are of each (state, kind) that has any.
    pub async fn task_counts(&self) -> Result<Vec<(TaskState, TaskKind, u64)>> {
        let rows = sqlx::query("SELECT state, kind, COUNT(*) AS n FROM tasks GROUP BY state, kind")
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| {
                let state: String = r.try_get("state")?;
                let kind: String = r.try_get("kind")?;
                let n: i64 = r.try_get("n")?;
                Ok((TaskState::from_db(&state), TaskKind::from_db(&kind), n.max(0) as u64))
            })
            .collect()
    }

    /// Cancels a task: a queued one at once; a leased or running one gets
    /// `cancel_requested`, seen by its worker on the next heartbeat. A
    /// finished task is returned unchanged.
    pub async fn cancel(&self, id: &str) -> Result<Task> {
        let (_g, mut tx) = self.begin().await?;
        let task = Self::task_in(&mut tx, id).await?.ok_or_else(|| StoreError::NotFound {
            field: "id",
            what: format!("task {}", echo(id)),
        })?;
        let now = now_ms();
        match task.state {
            TaskState::Queued => {
                sqlx::query(
                    "UPDATE tasks SET state = 'cancelled', cancel_requested = 1, updated_ms = $1 WHERE id = $2",
                )
                .bind(now)
                .bind(id)
                .execute(&mut *tx)
                .await?;
                self.append_event(&mut tx, id, now, &EventBody::State(TaskState::Cancelled))
                    .await?;
            }
            TaskState::Leased | TaskState::Running if !task.cancel_requested => {
                sqlx::query("UPDATE tasks SET cancel_requested = 1, updated_ms = $1 WHERE id = $2")
                    .bind(now)
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
                let body = EventBody::ProgressJson(r#"{"cancel_requested":true}"#.into());
                self.append_event(&mut tx, id, now, &body).await?;
            }
            _ => return Ok(task),
        }
        let task = Self::task_in(&mut tx, id).await?.ok_or_else(|| StoreError::NotFound {
            field: "id",
            what: format!("task {}", echo(id)),
        })?;
        tx.commit().await?;
        self.notify(id);
        Ok(task)
    }

    /// Leases the oldest queued task of `kinds` (any kind when empty) to
    /// `worker` for `lease_seconds`; `None` when nothing is queued.
    pub async fn lease(&self, worker: &str, kinds: &[TaskKind], lease_seconds: u32) -> Result<Option<Lease>> {
        if worker.is_empty() || worker.len() > 128 {
            return Err(StoreError::Invalid {
                field: "worker_id",
                message: format!("must be 1 to 128 characters, got {} characters", worker.len()),
            });
        }
        if lease_seconds == 0 || lease_seconds > 3600 {
            return Err(StoreError::Invalid {
                field: "lease_seconds",
                message: format!("must be 1 to 3600, got {lease_seconds}"),
            });
        }
        let kinds: Vec<TaskKind> = if kinds.iter().all(|k| *k == TaskKind::Unspecified) {
            TaskKind::ALL.to_vec()
        } else {
            kinds.iter().copied().filter(|k| *k != TaskKind::Unspecified).collect()
        };
        let (_g, mut tx) = self.begin().await?;
        let now = now_ms();
        Self::touch_worker(&mut tx, worker, now).await?;
        let lease_id = new_id();
        let expires = now + lease_seconds as i64 * 1000;
        let placeholders = (0..kinds.len())
            .map(|i| format!("${}", i + 5))
            .collect::<Vec<_>>()
            .join(", ");
        // Two servers never take the same task: each skips the row the other
        // has locked and takes the next.
        let skip_locked = self.backend.for_update_skip_locked();
        let sql = format!(
            "UPDATE tasks SET state = 'leased', lease_id = $1, lease_expires_ms = $2, worker_id = $3, \
             attempts = attempts + 1, updated_ms = $4 WHERE id = (SELECT id FROM tasks WHERE state = 'queued' \
             AND kind IN ({placeholders}) ORDER BY created_ms, id LIMIT 1{skip_locked}) RETURNING {TASK_COLUMNS}"
        );
        let mut q = sqlx::query(&sql).bind(&lease_id).bind(expires).bind(worker).bind(now);
        for k in &kinds {
            q = q.bind(k.as_db());
        }
        let Some(row) = q.fetch_optional(&mut *tx).await? else {
            tx.commit().await?;
            return Ok(None);
        };
        let task = task_from_row(&row)?;
        sqlx::query(
            "INSERT INTO leases (id, task_id, worker_id, lease_seconds, created_ms) VALUES ($1, $2, $3, $4, $5)",
        )
        .bind(&lease_id)
        .bind(&task.id)
        .bind(worker)
        .bind(lease_seconds as i64)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        self.append_event(&mut tx, &task.id, now, &EventBody::State(TaskState::Leased))
            .await?;
        tx.commit().await?;
        self.notify(&task.id);
        Ok(Some(Lease {
            task,
            lease_id,
            expires_unix_ms: expires,
        }))
    }

    /// The task a lease currently holds with the lease's length (s) and
    /// expiry (Unix ms; none once the task is final), or why it holds none.
    pub(super) async fn leased_task(tx: &mut Tx<'_>, lease_id: &str) -> Result<(Task, i64, Option<i64>)> {
        if lease_id.is_empty() {
            return Err(StoreError::Invalid {
                field: "lease_id",
                message: "required".into(),
            });
        }
        let lock = Backend::of(tx).for_update();
        let row = sqlx::query(&format!(
            "SELECT {TASK_COLUMNS}, lease_expires_ms FROM tasks WHERE lease_id = $1{lock}"
        ))
        .bind(lease_id)
        .fetch_optional(&mut **tx)
        .await?;
        if let Some(row) = row {
            let task = task_from_row(&row)?;
            let expires: Option<i64> = row.try_get("lease_expires_ms")?;
            let secs: i64 = sqlx::query_scalar("SELECT lease_seconds FROM leases WHERE id = $1")
                .bind(lease_id)
                .fetch_optional(&mut **tx)
                .await?
                .unwrap_or(30);
            return Ok((task, secs, expires));
        }
        let task_id: Option<String> = sqlx::query_scalar("SELECT task_id FROM leases WHERE id = $1")
            .bind(lease_id)
            .fetch_optional(&mut **tx)
            .await?;
        match task_id {
            Some(task_id) => Err(StoreError::StaleLease {
                lease_id: lease_id.to_string(),
                task_id,
            }),
            None => Err(StoreError::NotFound {
                field: "lease_id",
                what: format!("lease {}", echo(lease_id)),
            }),
        }
    }

    /// A lease's task, which must still be in progress, and the lease's
    /// length (s). A lease past its expiry holds nothing, whether or not the
    /// reaper has re-queued its task yet: two attempts of a task never
    /// write at the same time.
    pub(super) async fn active_lease(tx: &mut Tx<'_>, lease_id: &str) -> Result<(Task, i64)> {
        let (task, secs, expires) = Self::leased_task(tx, lease_id).await?;
        if task.state.is_final() {
            return Err(StoreError::FailedPrecondition {
                field: "lease_id",
                message: format!("task {} is already {:?}", task.id, task.state),
            });
        }
        unexpired(lease_id, &task, expires, now_ms())?;
        Ok((task, secs))
    }

    /// Extends a lease by its length; reports whether the task was cancelled.
    pub async fn heartbeat(&self, lease_id: &str) -> Result<HeartbeatInfo> {
        let (_g, mut tx) = self.begin().await?;
        let (task, secs) = Self::active_lease(&mut tx, lease_id).await?;
        let now = now_ms();
        let expires = now + secs * 1000;
        sqlx::query("UPDATE tasks SET lease_expires_ms = $1 WHERE id = $2")
            .bind(expires)
            .bind(&task.id)
            .execute(&mut *tx)
            .await?;
        if !task.worker_id.is_empty() {
            Self::touch_worker(&mut tx, &task.worker_id, now).await?;
        }
        tx.commit().await?;
        Ok(HeartbeatInfo {
            cancel_requested: task.cancel_requested,
            expires_unix_ms: expires,
        })
    }

    /// The task a lease holds (still in progress).
    pub async fn lease_task(&self, lease_id: &str) -> Result<Task> {
        let mut tx = self.pool.begin().await?;
        let (task, _) = Self::active_lease(&mut tx, lease_id).await?;
        tx.commit().await?;
        Ok(task)
    }

    /// Appends a worker's events. A `State(Running)` event moves a leased
    /// task to RUNNING; other states are refused (use [`Store::complete`]).
    ///
    /// What a re-leased task repeats is not appended again, and an episode
    /// event must name an episode of this attempt ([`Store::worker_event`]).
    /// Returns the appended events' numbers.
    pub async fn report_progress(&self, lease_id: &str, events: &[EventBody]) -> Result<Vec<u64>> {
        for (i, e) in events.iter().enumerate() {
            if let EventBody::State(s) = e
                && *s != TaskState::Running
            {
                return Err(StoreError::Invalid {
                    field: "events.state",
                    message: format!(
                        "events[{i}]: a worker may only report TASK_STATE_RUNNING, got {s:?}; complete the task instead"
                    ),
                });
            }
            if let EventBody::ProgressJson(j) = e
                && serde_json::from_str::<serde_json::Value>(j).is_err()
            {
                return Err(StoreError::Invalid {
                    field: "events.progress_json",
                    message: format!("events[{i}]: not valid JSON"),
                });
            }
        }
        let (_g, mut tx) = self.begin().await?;
        let (task, _) = Self::active_lease(&mut tx, lease_id).await?;
        let now = now_ms();
        let mut seqs = Vec::with_capacity(events.len());
        for e in events {
            if let EventBody::State(TaskState::Running) = e {
                if task.state == TaskState::Running {
                    continue;
                }
                sqlx::query("UPDATE tasks SET state = 'running', updated_ms = $1 WHERE id = $2 AND state = 'leased'")
                    .bind(now)
                    .bind(&task.id)
                    .execute(&mut *tx)
                    .await?;
            }
            let field = match e {
                EventBody::Episode(_) => "events.episode",
                _ => "events",
            };
            let Some(e) = Self::worker_event(&mut tx, &task, field, e).await? else {
                continue;
            };
            seqs.push(self.append_event(&mut tx, &task.id, now, &e).await?);
        }
        tx.commit().await?;
        self.notify(&task.id);
        Ok(seqs)
    }

    /// Records a task's outcome, exactly once: a retry with the same lease
    /// returns the recorded task; a stale or lapsed lease is rejected. A
    /// success of an evaluation or a live episode without every episode
    /// index stored is recorded as a failure saying which are missing
    /// ([`Store::missing_episodes`]).
    pub async fn complete(&self, lease_id: &str, outcome: &Outcome) -> Result<Task> {
        let (_g, mut tx) = self.begin().await?;
        let (task, _, expires) = Self::leased_task(&mut tx, lease_id).await?;
        if task.state.is_final() {
            return Ok(task);
        }
        unexpired(lease_id, &task, expires, now_ms())?;
        let incomplete = if outcome.success && !outcome.cancelled {
            Self::missing_episodes(&mut tx, &task).await?
        } else {
            None
        };
        let state = if outcome.cancelled {
            TaskState::Cancelled
        } else if outcome.success {
            TaskState::Succeeded
        } else {
            TaskState::Failed
        };
        if !outcome.result_json.is_empty() && serde_json::from_str::<serde_json::Value>(&outcome.result_json).is_err() {
            return Err(StoreError::Invalid {
                field: "result_json",
                message: "not valid JSON".into(),
            });
        }
        let model = if outcome.model_version.is_empty() {
            None
        } else {
            let owner: Option<Option<String>> = sqlx::query_scalar("SELECT task_id FROM model_versions WHERE id = $1")
                .bind(&outcome.model_version)
                .fetch_optional(&mut *tx)
                .await?;
            match owner {
                None => {
                    return Err(StoreError::NotFound {
                        field: "model_version",
                        what: format!("model version {}", echo(&outcome.model_version)),
                    });
                }
                Some(owner) if owner.as_deref() != Some(task.id.as_str()) => {
                    return Err(StoreError::Invalid {
                        field: "model_version",
                        message: format!(
                            "model version {} was not uploaded by task {}",
                            echo(&outcome.model_version),
                            task.id
                        ),
                    });
                }
                Some(_) => Some(outcome.model_version.clone()),
            }
        };
        let (state, error) = match incomplete {
            Some(why) => {
                tracing::warn!(task = %task.id, attempt = task.attempts, "{why}");
                (TaskState::Failed, why)
            }
            None if state == TaskState::Failed && outcome.error.is_empty() => {
                (state, "the worker reported failure without a message".to_string())
            }
            None => (state, outcome.error.clone()),
        };
        let now = now_ms();
        sqlx::query(
            "UPDATE tasks SET state = $1, error = $2, result_json = $3, model_version = $4, lease_expires_ms = NULL, \
             updated_ms = $5 WHERE id = $6",
        )
        .bind(state.as_db())
        .bind(&error)
        .bind(&outcome.result_json)
        .bind(model)
        .bind(now)
        .bind(&task.id)
        .execute(&mut *tx)
        .await?;
        self.append_event(&mut tx, &task.id, now, &EventBody::State(state))
            .await?;
        let task = Self::task_in(&mut tx, &task.id)
            .await?
            .ok_or_else(|| StoreError::NotFound {
                field: "id",
                what: format!("task {:?}", task.id),
            })?;
        tx.commit().await?;
        self.notify(&task.id);
        Ok(task)
    }

    /// Returns every lease that expired before `now` (Unix ms) to the queue,
    /// cancels those whose cancellation was requested, and quarantines
    /// (fails, for good, saying why) a task whose `max_attempts` leases all
    /// ended without a result — a task whose job kills its worker (or the
    /// server with an embedded worker) every time it runs is not retried
    /// forever. Each task's `last_failure` says its lease lapsed. Returns the
    /// affected task ids.
    pub async fn requeue_expired(&self, now: i64) -> Result<Vec<String>> {
        let (_g, mut tx) = self.begin().await?;
        // Each lapsed lease is ended by exactly one reaper: another server's
        // reaper skips the rows this one holds (and, once this commits, no
        // longer finds them lapsed).
        let rows = sqlx::query(&format!(
            "SELECT id, attempts, cancel_requested, worker_id, lease_expires_ms FROM tasks \
             WHERE lease_id IS NOT NULL AND state IN ('leased', 'running') AND lease_expires_ms < $1 \
             ORDER BY id{}",
            self.backend.for_update_skip_locked()
        ))
        .bind(now)
        .fetch_all(&mut *tx)
        .await?;
        let ids = self
            .end_attempts(&mut tx, rows, now, |worker, expired| {
                format!(
                    "the lease lapsed {:.1} s ago with no heartbeat from worker {worker:?} \
                     (it died, was stopped, or lost the server)",
                    (now - expired) as f64 / 1e3
                )
            })
            .await?;
        tx.commit().await?;
        for id in &ids {
            self.notify(id);
        }
        Ok(ids)
    }

    /// A worker process died (its supervisor says so, with `reason`): every
    /// task it holds ends its attempt now, as when the lease lapses
    /// ([`Store::requeue_expired`]), with `reason` (at most
    /// [`MAX_FAILURE_BYTES`]) as the task's `last_failure`. Returns the
    /// tasks it held.
    pub async fn release_worker(&self, worker: &str, reason: &str) -> Result<Vec<String>> {
        if worker.is_empty() || worker.len() > 128 {
            return Err(StoreError::Invalid {
                field: "worker_id",
                message: format!("must be 1 to 128 bytes, got {}", worker.len()),
            });
        }
        let reason = if reason.trim().is_empty() {
            "its supervisor reported that the worker process died (no reason given)".to_string()
        } else {
            reason.to_string()
        };
        let (_g, mut tx) = self.begin().await?;
        let now = now_ms();
        let rows = sqlx::query(&format!(
            "SELECT id, attempts, cancel_requested, worker_id, lease_expires_ms FROM tasks \
             WHERE lease_id IS NOT NULL AND state IN ('leased', 'running') AND worker_id = $1 ORDER BY id{}",
            self.backend.for_update()
        ))
        .bind(worker)
        .fetch_all(&mut *tx)
        .await?;
        let ids = self
            .end_attempts(&mut tx, rows, now, |worker, _| {
                crate::error::truncate(format!("worker {worker:?} died: {reason}"), MAX_FAILURE_BYTES)
            })
            .await?;
        tx.commit().await?;
        for id in &ids {
            self.notify(id);
        }
        Ok(ids)
    }

    /// Ends the leased attempt of each row (id, attempts, cancel_requested,
    /// worker_id, lease_expires_ms): CANCELLED when a cancel was pending,
    /// FAILED (quarantined, quoting why) when it was the last attempt, else
    /// QUEUED again; `why(worker, lease_expires_ms)` is stored as the task's
    /// `last_failure`.
    async fn end_attempts(
        &self,
        tx: &mut Tx<'_>,
        rows: Vec<AnyRow>,
        now: i64,
        why: impl Fn(&str, i64) -> String,
    ) -> Result<Vec<String>> {
        let mut ids = Vec::new();
        for row in rows {
            let id: String = row.try_get("id")?;
            let attempts: i64 = row.try_get("attempts")?;
            let cancel: i64 = row.try_get("cancel_requested")?;
            let worker: String = row.try_get::<Option<String>, _>("worker_id")?.unwrap_or_default();
            let expired: i64 = row.try_get::<Option<i64>, _>("lease_expires_ms")?.unwrap_or(now);
            let failure = why(&worker, expired);
            let (state, error) = if cancel != 0 {
                (TaskState::Cancelled, String::new())
            } else if attempts >= self.options.max_attempts as i64 {
                (
                    TaskState::Failed,
                    format!(
                        "quarantined after {attempts} attempts that ended without a result (max_attempts = {}); \
                         the last: {failure}; the task is not retried again",
                        self.options.max_attempts,
                    ),
                )
            } else {
                (TaskState::Queued, String::new())
            };
            if state == TaskState::Failed {
                tracing::warn!(task = %id, attempts, "{error}");
            } else {
                tracing::warn!(task = %id, attempt = attempts, next = ?state, "attempt ended without a result: {failure}");
            }
            sqlx::query(
                "UPDATE tasks SET state = $1, error = $2, last_failure = $3, lease_id = NULL, lease_expires_ms = NULL, \
                 updated_ms = $4 WHERE id = $5",
            )
            .bind(state.as_db())
            .bind(&error)
            .bind(&failure)
            .bind(now)
            .bind(&id)
            .execute(&mut **tx)
            .await?;
            self.append_event(tx, &id, now, &EventBody::State(state)).await?;
            ids.push(id);
        }
        Ok(ids)
    }
}

/// `Ok` while a lease held at `now` (Unix ms) has not passed its expiry
/// (`None`: no expiry, a final task's).
fn unexpired(lease_id: &str, task: &Task, expires: Option<i64>, now: i64) -> Result<()> {
    match expires {
        Some(e) if e < now => Err(StoreError::LapsedLease {
            lease_id: lease_id.to_string(),
            task_id: task.id.clone(),
            ago_ms: now - e,
        }),
        _ => Ok(()),
    }
}
