//! The SQLite store: objects and their versions, tasks and their leases and
//! events, model versions with their weights and aliases, episodes, workers
//! and checkpoints.
//!
//! One file in WAL mode with foreign keys on and a busy timeout; the schema
//! is `migrations/`, applied by [`Store::open`], which also inserts the four
//! paper objects as version 1 the first time. Writes are serialised by one
//! async mutex (so a transaction never has to upgrade a read lock and
//! SQLite never answers `SQLITE_BUSY` to ourselves); reads run concurrently
//! on the pool.
//!
//! Leases: [`Store::lease`] takes the oldest queued task of the asked kinds
//! and marks it leased with a new lease id and an expiry;
//! [`Store::heartbeat`] extends the lease and reports a cancel request;
//! [`Store::requeue_expired`] returns lapsed leases to the queue (or fails the
//! task after `max_attempts` leases); [`Store::complete`] records the outcome
//! exactly once — a retry with the same lease gets the recorded task back,
//! a lease that has since been replaced is rejected as stale.

use crate::error::echo;
use crate::types::*;
use sha2::{Digest, Sha256};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteRow, SqliteSynchronous};
use sqlx::{Row, Sqlite, SqlitePool, Transaction};
use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use switchpush_core::{Object, ObjectSpec};
use thiserror::Error;
use tokio::sync::{Mutex, broadcast};

/// Errors of the store. Messages name the field or the thing at fault.
#[derive(Debug, Error)]
pub enum StoreError {
    /// Something asked for does not exist; `what` names it (e.g. `task "…"`).
    #[error("{field}: {what} not found")]
    NotFound { field: &'static str, what: String },
    /// A bad value of a field.
    #[error("{field}: {message}")]
    Invalid { field: &'static str, message: String },
    /// The request conflicts with the stored state (e.g. an idempotency key
    /// used for another request).
    #[error("{field}: {message}")]
    Conflict { field: &'static str, message: String },
    /// The operation is not possible in the current state.
    #[error("{field}: {message}")]
    FailedPrecondition { field: &'static str, message: String },
    /// A lease that no longer holds its task (it lapsed and was re-queued
    /// or re-leased).
    #[error("lease_id: lease {lease_id:?} no longer holds task {task_id:?} (it lapsed; the task was re-queued)")]
    StaleLease { lease_id: String, task_id: String },
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    #[error("database migrations: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// A stored JSON document that does not parse (a corrupted row).
    #[error("stored {what}: {message}")]
    Corrupt { what: &'static str, message: String },
}

pub type Result<T, E = StoreError> = std::result::Result<T, E>;

/// Settings of the store.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoreOptions {
    /// A task whose lease lapses this many times fails.
    pub max_attempts: u32,
    /// How long a writer waits on a locked database.
    pub busy_timeout: Duration,
    /// Connections in the pool.
    pub max_connections: u32,
}

impl Default for StoreOptions {
    fn default() -> Self {
        StoreOptions {
            max_attempts: 3,
            busy_timeout: Duration::from_secs(5),
            max_connections: 4,
        }
    }
}

/// A stored object version: its spec and bookkeeping.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredObject {
    pub name: String,
    pub version: u32,
    pub spec: ObjectSpec,
    pub builtin: bool,
    pub created_unix_ms: i64,
}

/// A task's lease as a heartbeat sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeartbeatInfo {
    pub cancel_requested: bool,
    pub expires_unix_ms: i64,
}

/// Most bytes of a weights or checkpoint blob.
pub const MAX_BLOB_BYTES: usize = 64 << 20;

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

fn new_id() -> String {
    uuid::Uuid::now_v7().to_string()
}

fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

/// Whether `s` is 1 to 64 characters of letters, digits, '-', '_' or '.'.
pub fn valid_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

fn corrupt(what: &'static str, e: impl std::fmt::Display) -> StoreError {
    StoreError::Corrupt {
        what,
        message: e.to_string(),
    }
}

/// The store. Cheap to clone (a pool and shared handles).
#[derive(Clone)]
pub struct Store {
    pool: SqlitePool,
    write: std::sync::Arc<Mutex<()>>,
    events: broadcast::Sender<String>,
    options: StoreOptions,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}

const TASK_COLUMNS: &str = "id, kind, state, spec_json, attempts, worker_id, error, cancel_requested, model_version, \
                            result_json, created_ms, updated_ms";

fn task_from_row(row: &SqliteRow) -> Result<Task> {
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
    };
    task.set_spec(spec);
    Ok(task)
}

fn event_from_row(row: &SqliteRow) -> Result<TaskEvent> {
    let payload: String = row.try_get("payload_json")?;
    Ok(TaskEvent {
        task_id: row.try_get("task_id")?,
        seq: row.try_get::<i64, _>("seq")? as u64,
        unix_ms: row.try_get("unix_ms")?,
        event: serde_json::from_str(&payload).map_err(|e| corrupt("task event", e))?,
    })
}

const MODEL_COLUMNS: &str = "id, object, object_version, method, seed, hyperparameters_json, metrics_json, parent_id, \
                             sha256, size_bytes, task_id, created_ms";

fn model_from_row(row: &SqliteRow) -> Result<ModelVersion> {
    Ok(ModelVersion {
        id: row.try_get("id")?,
        object: row.try_get("object")?,
        object_version: row.try_get::<i64, _>("object_version")? as u32,
        method: Method::from_db(&row.try_get::<String, _>("method")?),
        seed: row.try_get::<i64, _>("seed")? as u64,
        hyperparameters_json: row.try_get("hyperparameters_json")?,
        metrics_json: row.try_get("metrics_json")?,
        parent_id: row.try_get::<Option<String>, _>("parent_id")?.unwrap_or_default(),
        sha256: row.try_get("sha256")?,
        size_bytes: row.try_get::<i64, _>("size_bytes")? as u64,
        aliases: Vec::new(),
        task_id: row.try_get::<Option<String>, _>("task_id")?.unwrap_or_default(),
        created_unix_ms: row.try_get("created_ms")?,
    })
}

fn object_from_row(row: &SqliteRow) -> Result<StoredObject> {
    let spec_json: String = row.try_get("spec_json")?;
    Ok(StoredObject {
        name: row.try_get("name")?,
        version: row.try_get::<i64, _>("version")? as u32,
        spec: serde_json::from_str(&spec_json).map_err(|e| corrupt("object spec", e))?,
        builtin: row.try_get::<i64, _>("builtin")? != 0,
        created_unix_ms: row.try_get("created_ms")?,
    })
}

/// A page token: the last task's creation time and id.
fn encode_token(created_ms: i64, id: &str) -> String {
    format!("{created_ms}_{id}")
}

fn decode_token(token: &str) -> Result<(i64, String)> {
    let bad = || StoreError::Invalid {
        field: "page_token",
        message: format!("{} is not a token this server issued", echo(token)),
    };
    let (ms, id) = token.split_once('_').ok_or_else(bad)?;
    let ms: i64 = ms.parse().map_err(|_| bad())?;
    if id.is_empty() {
        return Err(bad());
    }
    Ok((ms, id.to_string()))
}

const EPISODE_COLUMNS: &str = "id, task_id, object, object_version, live, cell_id, success, abort_reason, \
                               metrics_json, trajectory_points, created_ms";

/// An episode row; `with_trajectory`: the row also has `trajectory_json`.
fn episode_from_row(r: &SqliteRow, with_trajectory: bool) -> Result<EpisodeRecord> {
    Ok(EpisodeRecord {
        id: r.try_get("id")?,
        task_id: r.try_get("task_id")?,
        object: r.try_get("object")?,
        object_version: r.try_get::<i64, _>("object_version")? as u32,
        live: r.try_get::<i64, _>("live")? != 0,
        cell_id: r.try_get("cell_id")?,
        success: r.try_get::<i64, _>("success")? != 0,
        abort_reason: r.try_get("abort_reason")?,
        metrics_json: r.try_get("metrics_json")?,
        trajectory_json: if with_trajectory {
            r.try_get("trajectory_json")?
        } else {
            String::new()
        },
        trajectory_points: r.try_get::<i64, _>("trajectory_points")?.max(0) as u32,
        created_unix_ms: r.try_get("created_ms")?,
    })
}

/// A listing's page size: 1..=1000, 50 when 0.
fn page_size_or_default(page_size: u32) -> Result<u32> {
    match page_size {
        0 => Ok(50),
        1..=1000 => Ok(page_size),
        _ => Err(StoreError::Invalid {
            field: "page_size",
            message: format!("must be 1 to 1000 (or 0 for 50), got {page_size}"),
        }),
    }
}

type Tx<'a> = Transaction<'a, Sqlite>;

impl Store {
    /// Opens (creating when missing) the database at `path`, applies the
    /// migrations and inserts the built-in objects when they are absent.
    pub async fn open(path: &Path, options: StoreOptions) -> Result<Store> {
        if options.max_attempts == 0 {
            return Err(StoreError::Invalid {
                field: "max_attempts",
                message: "must be at least 1".into(),
            });
        }
        let connect = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(options.busy_timeout);
        let pool = SqlitePoolOptions::new()
            .max_connections(options.max_connections.max(1))
            .connect_with(connect)
            .await?;
        sqlx::migrate!("../migrations").run(&pool).await?;
        let (events, _) = broadcast::channel(1024);
        let store = Store {
            pool,
            write: std::sync::Arc::new(Mutex::new(())),
            events,
            options,
        };
        store.insert_builtins().await?;
        Ok(store)
    }

    /// The connection pool (for tests and tools; the schema is the
    /// migrations').
    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    pub fn options(&self) -> &StoreOptions {
        &self.options
    }

    /// Task ids, sent after every committed event of that task.
    pub fn subscribe(&self) -> broadcast::Receiver<String> {
        self.events.subscribe()
    }

    /// Closes the pool.
    pub async fn close(&self) {
        self.pool.close().await;
    }

    async fn begin(&self) -> Result<(tokio::sync::MutexGuard<'_, ()>, Tx<'static>)> {
        let guard = self.write.lock().await;
        let tx = self.pool.begin().await?;
        Ok((guard, tx))
    }

    fn notify(&self, task_id: &str) {
        // No receivers is fine.
        let _ = self.events.send(task_id.to_string());
    }

    async fn insert_builtins(&self) -> Result<()> {
        let (_g, mut tx) = self.begin().await?;
        let now = now_ms();
        for object in Object::builtins() {
            let spec = serde_json::to_string(&object.to_spec()).map_err(|e| corrupt("object spec", e))?;
            let inserted = sqlx::query(
                "INSERT OR IGNORE INTO objects (name, builtin, latest_version, created_ms) VALUES (?, 1, 1, ?)",
            )
            .bind(object.name())
            .bind(now)
            .execute(&mut *tx)
            .await?;
            if inserted.rows_affected() == 1 {
                sqlx::query("INSERT INTO object_versions (name, version, spec_json, created_ms) VALUES (?, 1, ?, ?)")
                    .bind(object.name())
                    .bind(spec)
                    .bind(now)
                    .execute(&mut *tx)
                    .await?;
            }
        }
        tx.commit().await?;
        Ok(())
    }

    // ----- objects -----

    /// Stores `spec` (already validated) as the next version of its name;
    /// when it equals the latest version, returns that version instead.
    pub async fn register_object(&self, spec: &ObjectSpec) -> Result<StoredObject> {
        if !valid_name(&spec.name) {
            return Err(StoreError::Invalid {
                field: "name",
                message: format!(
                    "must be 1 to 64 characters of letters, digits, '-', '_' or '.', got {}",
                    echo(&spec.name)
                ),
            });
        }
        let spec_json = serde_json::to_string(spec).map_err(|e| corrupt("object spec", e))?;
        let (_g, mut tx) = self.begin().await?;
        let latest = sqlx::query(
            "SELECT o.name, v.version, v.spec_json, o.builtin, v.created_ms FROM objects o \
             JOIN object_versions v ON v.name = o.name AND v.version = o.latest_version WHERE o.name = ?",
        )
        .bind(&spec.name)
        .fetch_optional(&mut *tx)
        .await?;
        let now = now_ms();
        let version = match latest {
            Some(row) => {
                let current = object_from_row(&row)?;
                if current.builtin {
                    return Err(StoreError::Invalid {
                        field: "name",
                        message: format!("{} is a built-in object and cannot be re-registered", echo(&spec.name)),
                    });
                }
                if &current.spec == spec {
                    return Ok(current);
                }
                let v = current.version + 1;
                sqlx::query("UPDATE objects SET latest_version = ? WHERE name = ?")
                    .bind(v as i64)
                    .bind(&spec.name)
                    .execute(&mut *tx)
                    .await?;
                v
            }
            None => {
                sqlx::query("INSERT INTO objects (name, builtin, latest_version, created_ms) VALUES (?, 0, 1, ?)")
                    .bind(&spec.name)
                    .bind(now)
                    .execute(&mut *tx)
                    .await?;
                1
            }
        };
        sqlx::query("INSERT INTO object_versions (name, version, spec_json, created_ms) VALUES (?, ?, ?, ?)")
            .bind(&spec.name)
            .bind(version as i64)
            .bind(&spec_json)
            .bind(now)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(StoredObject {
            name: spec.name.clone(),
            version,
            spec: spec.clone(),
            builtin: false,
            created_unix_ms: now,
        })
    }

    /// One version of an object; the latest when `version` is 0.
    pub async fn object(&self, name: &str, version: u32) -> Result<StoredObject> {
        let row = if version == 0 {
            sqlx::query(
                "SELECT o.name, v.version, v.spec_json, o.builtin, v.created_ms FROM objects o \
                 JOIN object_versions v ON v.name = o.name AND v.version = o.latest_version WHERE o.name = ?",
            )
            .bind(name)
            .fetch_optional(&self.pool)
            .await?
        } else {
            sqlx::query(
                "SELECT o.name, v.version, v.spec_json, o.builtin, v.created_ms FROM objects o \
                 JOIN object_versions v ON v.name = o.name WHERE o.name = ? AND v.version = ?",
            )
            .bind(name)
            .bind(version as i64)
            .fetch_optional(&self.pool)
            .await?
        };
        match row {
            Some(r) => object_from_row(&r),
            None if version == 0 => Err(StoreError::NotFound {
                field: "name",
                what: format!("object {}", echo(name)),
            }),
            None => Err(StoreError::NotFound {
                field: "version",
                what: format!("object {} version {version}", echo(name)),
            }),
        }
    }

    /// The latest version of every object, by name.
    pub async fn list_objects(&self) -> Result<Vec<StoredObject>> {
        let rows = sqlx::query(
            "SELECT o.name, v.version, v.spec_json, o.builtin, v.created_ms FROM objects o \
             JOIN object_versions v ON v.name = o.name AND v.version = o.latest_version ORDER BY o.name",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(object_from_row).collect()
    }

    // ----- tasks -----

    async fn append_event(&self, tx: &mut Tx<'_>, task_id: &str, now: i64, body: &EventBody) -> Result<u64> {
        let seq: i64 = sqlx::query_scalar("SELECT COALESCE(MAX(seq), 0) + 1 FROM task_events WHERE task_id = ?")
            .bind(task_id)
            .fetch_one(&mut **tx)
            .await?;
        let payload = serde_json::to_string(body).map_err(|e| corrupt("task event", e))?;
        sqlx::query("INSERT INTO task_events (task_id, seq, unix_ms, payload_json) VALUES (?, ?, ?, ?)")
            .bind(task_id)
            .bind(seq)
            .bind(now)
            .bind(payload)
            .execute(&mut **tx)
            .await?;
        Ok(seq as u64)
    }

    async fn task_in(tx: &mut Tx<'_>, id: &str) -> Result<Option<Task>> {
        let row = sqlx::query(&format!("SELECT {TASK_COLUMNS} FROM tasks WHERE id = ?"))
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
        if let Some(key) = idempotency_key {
            let row = sqlx::query(&format!("SELECT {TASK_COLUMNS} FROM tasks WHERE idempotency_key = ?"))
                .bind(key)
                .fetch_optional(&mut *tx)
                .await?;
            if let Some(row) = row {
                let task = task_from_row(&row)?;
                if task.spec().as_ref() != Some(spec) {
                    return Err(StoreError::Conflict {
                        field: "idempotency_key",
                        message: format!("{key:?} was already used for task {} with a different spec", task.id),
                    });
                }
                return Ok((task, false));
            }
        }
        let exists: Option<i64> = sqlx::query_scalar("SELECT 1 FROM object_versions WHERE name = ? AND version = ?")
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
        sqlx::query(
            "INSERT INTO tasks (id, kind, state, spec_json, object, object_version, idempotency_key, created_ms, \
             updated_ms) VALUES (?, ?, 'queued', ?, ?, ?, ?, ?, ?)",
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

    /// A task by id.
    pub async fn task(&self, id: &str) -> Result<Task> {
        let row = sqlx::query(&format!("SELECT {TASK_COLUMNS} FROM tasks WHERE id = ?"))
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
        if state != TaskState::Unspecified {
            sql.push_str(" AND state = ?");
        }
        if kind != TaskKind::Unspecified {
            sql.push_str(" AND kind = ?");
        }
        if after.is_some() {
            sql.push_str(" AND (created_ms < ? OR (created_ms = ? AND id < ?))");
        }
        sql.push_str(" ORDER BY created_ms DESC, id DESC LIMIT ?");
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
                sqlx::query("UPDATE tasks SET state = 'cancelled', cancel_requested = 1, updated_ms = ? WHERE id = ?")
                    .bind(now)
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
                self.append_event(&mut tx, id, now, &EventBody::State(TaskState::Cancelled))
                    .await?;
            }
            TaskState::Leased | TaskState::Running if !task.cancel_requested => {
                sqlx::query("UPDATE tasks SET cancel_requested = 1, updated_ms = ? WHERE id = ?")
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

    async fn touch_worker(tx: &mut Tx<'_>, worker: &str, now: i64) -> Result<()> {
        sqlx::query(
            "INSERT INTO workers (id, first_seen_ms, last_seen_ms) VALUES (?, ?, ?) \
             ON CONFLICT (id) DO UPDATE SET last_seen_ms = excluded.last_seen_ms",
        )
        .bind(worker)
        .bind(now)
        .bind(now)
        .execute(&mut **tx)
        .await?;
        Ok(())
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
        let placeholders = vec!["?"; kinds.len()].join(", ");
        let sql = format!(
            "UPDATE tasks SET state = 'leased', lease_id = ?, lease_expires_ms = ?, worker_id = ?, \
             attempts = attempts + 1, updated_ms = ? WHERE id = (SELECT id FROM tasks WHERE state = 'queued' \
             AND kind IN ({placeholders}) ORDER BY created_ms, id LIMIT 1) RETURNING {TASK_COLUMNS}"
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
        sqlx::query("INSERT INTO leases (id, task_id, worker_id, lease_seconds, created_ms) VALUES (?, ?, ?, ?, ?)")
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

    /// The task a lease currently holds, or why it holds none.
    async fn leased_task(tx: &mut Tx<'_>, lease_id: &str) -> Result<(Task, i64)> {
        if lease_id.is_empty() {
            return Err(StoreError::Invalid {
                field: "lease_id",
                message: "required".into(),
            });
        }
        let row = sqlx::query(&format!("SELECT {TASK_COLUMNS} FROM tasks WHERE lease_id = ?"))
            .bind(lease_id)
            .fetch_optional(&mut **tx)
            .await?;
        if let Some(row) = row {
            let task = task_from_row(&row)?;
            let secs: i64 = sqlx::query_scalar("SELECT lease_seconds FROM leases WHERE id = ?")
                .bind(lease_id)
                .fetch_optional(&mut **tx)
                .await?
                .unwrap_or(30);
            return Ok((task, secs));
        }
        let task_id: Option<String> = sqlx::query_scalar("SELECT task_id FROM leases WHERE id = ?")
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

    /// A lease's task, which must still be in progress.
    async fn active_lease(tx: &mut Tx<'_>, lease_id: &str) -> Result<(Task, i64)> {
        let (task, secs) = Self::leased_task(tx, lease_id).await?;
        if task.state.is_final() {
            return Err(StoreError::FailedPrecondition {
                field: "lease_id",
                message: format!("task {} is already {:?}", task.id, task.state),
            });
        }
        Ok((task, secs))
    }

    /// Extends a lease by its length; reports whether the task was cancelled.
    pub async fn heartbeat(&self, lease_id: &str) -> Result<HeartbeatInfo> {
        let (_g, mut tx) = self.begin().await?;
        let (task, secs) = Self::active_lease(&mut tx, lease_id).await?;
        let now = now_ms();
        let expires = now + secs * 1000;
        sqlx::query("UPDATE tasks SET lease_expires_ms = ? WHERE id = ?")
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
                sqlx::query("UPDATE tasks SET state = 'running', updated_ms = ? WHERE id = ? AND state = 'leased'")
                    .bind(now)
                    .bind(&task.id)
                    .execute(&mut *tx)
                    .await?;
            }
            seqs.push(self.append_event(&mut tx, &task.id, now, e).await?);
        }
        tx.commit().await?;
        self.notify(&task.id);
        Ok(seqs)
    }

    /// Records a task's outcome, exactly once: a retry with the same lease
    /// returns the recorded task; a stale lease is rejected.
    pub async fn complete(&self, lease_id: &str, outcome: &Outcome) -> Result<Task> {
        let (_g, mut tx) = self.begin().await?;
        let (task, _) = Self::leased_task(&mut tx, lease_id).await?;
        if task.state.is_final() {
            return Ok(task);
        }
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
            let owner: Option<Option<String>> = sqlx::query_scalar("SELECT task_id FROM model_versions WHERE id = ?")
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
        let error = if state == TaskState::Failed && outcome.error.is_empty() {
            "the worker reported failure without a message".to_string()
        } else {
            outcome.error.clone()
        };
        let now = now_ms();
        sqlx::query(
            "UPDATE tasks SET state = ?, error = ?, result_json = ?, model_version = ?, lease_expires_ms = NULL, \
             updated_ms = ? WHERE id = ?",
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
    /// forever. Returns the affected task ids.
    pub async fn requeue_expired(&self, now: i64) -> Result<Vec<String>> {
        let (_g, mut tx) = self.begin().await?;
        let rows = sqlx::query(
            "SELECT id, attempts, cancel_requested, worker_id FROM tasks WHERE lease_id IS NOT NULL \
             AND state IN ('leased', 'running') AND lease_expires_ms < ?",
        )
        .bind(now)
        .fetch_all(&mut *tx)
        .await?;
        let mut ids = Vec::new();
        for row in rows {
            let id: String = row.try_get("id")?;
            let attempts: i64 = row.try_get("attempts")?;
            let cancel: i64 = row.try_get("cancel_requested")?;
            let worker: Option<String> = row.try_get("worker_id")?;
            let (state, error) = if cancel != 0 {
                (TaskState::Cancelled, String::new())
            } else if attempts >= self.options.max_attempts as i64 {
                (
                    TaskState::Failed,
                    format!(
                        "quarantined after {attempts} attempts that ended without a result (max_attempts = {}): \
                         each time the worker died, was stopped or lost its lease before completing the task \
                         (the last attempt ran on worker {:?}); the task is not retried again",
                        self.options.max_attempts,
                        worker.unwrap_or_default()
                    ),
                )
            } else {
                (TaskState::Queued, String::new())
            };
            if state == TaskState::Failed {
                tracing::warn!(task = %id, attempts, "{error}");
            }
            sqlx::query(
                "UPDATE tasks SET state = ?, error = ?, lease_id = NULL, lease_expires_ms = NULL, updated_ms = ? \
                 WHERE id = ?",
            )
            .bind(state.as_db())
            .bind(&error)
            .bind(now)
            .bind(&id)
            .execute(&mut *tx)
            .await?;
            self.append_event(&mut tx, &id, now, &EventBody::State(state)).await?;
            ids.push(id);
        }
        tx.commit().await?;
        for id in &ids {
            self.notify(id);
        }
        Ok(ids)
    }

    /// A task's events with `seq > after_seq`, in order, at most `limit`.
    pub async fn events_after(&self, task_id: &str, after_seq: u64, limit: u32) -> Result<Vec<TaskEvent>> {
        let rows = sqlx::query(
            "SELECT task_id, seq, unix_ms, payload_json FROM task_events WHERE task_id = ? AND seq > ? \
             ORDER BY seq LIMIT ?",
        )
        .bind(task_id)
        .bind(after_seq.min(i64::MAX as u64) as i64)
        .bind(limit as i64)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(event_from_row).collect()
    }

    // ----- checkpoints -----

    /// Stores a training checkpoint of the lease's task (replacing any).
    pub async fn put_checkpoint(&self, lease_id: &str, epoch: u32, data: &[u8]) -> Result<()> {
        if data.len() > MAX_BLOB_BYTES {
            return Err(StoreError::Invalid {
                field: "data",
                message: format!("{} bytes is more than the {MAX_BLOB_BYTES} allowed", data.len()),
            });
        }
        let (_g, mut tx) = self.begin().await?;
        let (task, _) = Self::active_lease(&mut tx, lease_id).await?;
        sqlx::query(
            "INSERT INTO checkpoints (task_id, epoch, data, updated_ms) VALUES (?, ?, ?, ?) ON CONFLICT (task_id) \
             DO UPDATE SET epoch = excluded.epoch, data = excluded.data, updated_ms = excluded.updated_ms",
        )
        .bind(&task.id)
        .bind(epoch as i64)
        .bind(data)
        .bind(now_ms())
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    /// The last checkpoint of the lease's task.
    pub async fn checkpoint(&self, lease_id: &str) -> Result<Option<Checkpoint>> {
        let task = self.lease_task(lease_id).await?;
        let row = sqlx::query("SELECT epoch, data FROM checkpoints WHERE task_id = ?")
            .bind(&task.id)
            .fetch_optional(&self.pool)
            .await?;
        row.map(|r| {
            Ok(Checkpoint {
                epoch: r.try_get::<i64, _>("epoch")? as u32,
                data: r.try_get("data")?,
            })
        })
        .transpose()
    }

    // ----- models -----

    async fn with_aliases(&self, mut m: ModelVersion) -> Result<ModelVersion> {
        m.aliases = sqlx::query_scalar("SELECT alias FROM model_aliases WHERE model_version = ? ORDER BY alias")
            .bind(&m.id)
            .fetch_all(&self.pool)
            .await?;
        Ok(m)
    }

    /// Stores a model version; computes the weights' sha256 (checked against
    /// `expected_sha256` when given). Uploading the same weights again for
    /// the same task returns the first version.
    pub async fn insert_model_version(&self, new: &NewModelVersion) -> Result<ModelVersion> {
        if new.weights.len() > MAX_BLOB_BYTES {
            return Err(StoreError::Invalid {
                field: "data",
                message: format!("{} bytes is more than the {MAX_BLOB_BYTES} allowed", new.weights.len()),
            });
        }
        let sha = sha256_hex(&new.weights);
        if let Some(expected) = &new.expected_sha256
            && !expected.eq_ignore_ascii_case(&sha)
        {
            return Err(StoreError::Invalid {
                field: "sha256",
                message: format!("the weights hash to {sha}, not the given {expected}"),
            });
        }
        for (field, json) in [
            ("hyperparameters_json", &new.hyperparameters_json),
            ("metrics_json", &new.metrics_json),
        ] {
            if serde_json::from_str::<serde_json::Value>(json).is_err() {
                return Err(StoreError::Invalid {
                    field,
                    message: "not valid JSON".into(),
                });
            }
        }
        let (_g, mut tx) = self.begin().await?;
        if let Some(task_id) = &new.task_id {
            let row = sqlx::query(&format!(
                "SELECT {MODEL_COLUMNS} FROM model_versions WHERE task_id = ? AND sha256 = ?"
            ))
            .bind(task_id)
            .bind(&sha)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some(row) = row {
                let m = model_from_row(&row)?;
                drop(tx);
                return self.with_aliases(m).await;
            }
        }
        let object_exists: Option<i64> =
            sqlx::query_scalar("SELECT 1 FROM object_versions WHERE name = ? AND version = ?")
                .bind(&new.object)
                .bind(new.object_version as i64)
                .fetch_optional(&mut *tx)
                .await?;
        if object_exists.is_none() {
            return Err(StoreError::NotFound {
                field: "object",
                what: format!("object {:?} version {}", new.object, new.object_version),
            });
        }
        if let Some(parent) = &new.parent_id {
            let parent_object: Option<String> = sqlx::query_scalar("SELECT object FROM model_versions WHERE id = ?")
                .bind(parent)
                .fetch_optional(&mut *tx)
                .await?;
            match parent_object {
                None => {
                    return Err(StoreError::NotFound {
                        field: "parent_id",
                        what: format!("model version {}", echo(parent)),
                    });
                }
                Some(o) if o != new.object => {
                    return Err(StoreError::Invalid {
                        field: "parent_id",
                        message: format!(
                            "model version {} is for object {o:?}, not {:?}",
                            echo(parent),
                            new.object
                        ),
                    });
                }
                Some(_) => {}
            }
        }
        if let Some(task_id) = &new.task_id {
            let exists: Option<i64> = sqlx::query_scalar("SELECT 1 FROM tasks WHERE id = ?")
                .bind(task_id)
                .fetch_optional(&mut *tx)
                .await?;
            if exists.is_none() {
                return Err(StoreError::NotFound {
                    field: "task_id",
                    what: format!("task {}", echo(task_id)),
                });
            }
        }
        let now = now_ms();
        let model_id: Option<String> = sqlx::query_scalar("SELECT id FROM models WHERE object = ? AND method = ?")
            .bind(&new.object)
            .bind(new.method.as_db())
            .fetch_optional(&mut *tx)
            .await?;
        let model_id = match model_id {
            Some(id) => id,
            None => {
                let id = new_id();
                sqlx::query("INSERT INTO models (id, object, method, created_ms) VALUES (?, ?, ?, ?)")
                    .bind(&id)
                    .bind(&new.object)
                    .bind(new.method.as_db())
                    .bind(now)
                    .execute(&mut *tx)
                    .await?;
                id
            }
        };
        let id = new_id();
        sqlx::query(
            "INSERT INTO model_versions (id, model_id, object, object_version, method, seed, hyperparameters_json, \
             metrics_json, parent_id, weights, sha256, size_bytes, task_id, created_ms) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(&id)
        .bind(&model_id)
        .bind(&new.object)
        .bind(new.object_version as i64)
        .bind(new.method.as_db())
        .bind(new.seed as i64)
        .bind(&new.hyperparameters_json)
        .bind(&new.metrics_json)
        .bind(&new.parent_id)
        .bind(&new.weights)
        .bind(&sha)
        .bind(new.weights.len() as i64)
        .bind(&new.task_id)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        self.model_version(&id).await
    }

    /// A model version by id.
    pub async fn model_version(&self, id: &str) -> Result<ModelVersion> {
        let row = sqlx::query(&format!("SELECT {MODEL_COLUMNS} FROM model_versions WHERE id = ?"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        match row {
            Some(r) => self.with_aliases(model_from_row(&r)?).await,
            None => Err(StoreError::NotFound {
                field: "id",
                what: format!("model version {}", echo(id)),
            }),
        }
    }

    /// The model version an object's alias points at.
    pub async fn model_by_alias(&self, object: &str, alias: &str) -> Result<ModelVersion> {
        let id: Option<String> =
            sqlx::query_scalar("SELECT model_version FROM model_aliases WHERE object = ? AND alias = ?")
                .bind(object)
                .bind(alias)
                .fetch_optional(&self.pool)
                .await?;
        match id {
            Some(id) => self.model_version(&id).await,
            None => Err(StoreError::NotFound {
                field: "alias",
                what: format!("alias {} of object {}", echo(alias), echo(object)),
            }),
        }
    }

    /// Model versions newest first, optionally of one object.
    pub async fn list_models(&self, object: Option<&str>) -> Result<Vec<ModelVersion>> {
        let rows = match object {
            Some(o) => {
                sqlx::query(&format!(
                    "SELECT {MODEL_COLUMNS} FROM model_versions WHERE object = ? ORDER BY created_ms DESC, id DESC"
                ))
                .bind(o)
                .fetch_all(&self.pool)
                .await?
            }
            None => {
                sqlx::query(&format!(
                    "SELECT {MODEL_COLUMNS} FROM model_versions ORDER BY created_ms DESC, id DESC"
                ))
                .fetch_all(&self.pool)
                .await?
            }
        };
        let mut out = Vec::with_capacity(rows.len());
        for r in &rows {
            out.push(self.with_aliases(model_from_row(r)?).await?);
        }
        Ok(out)
    }

    /// The weights (model file bytes) of a model version, checked against
    /// the stored sha256.
    pub async fn model_weights(&self, id: &str) -> Result<Vec<u8>> {
        let row = sqlx::query("SELECT weights, sha256 FROM model_versions WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        let Some(row) = row else {
            return Err(StoreError::NotFound {
                field: "id",
                what: format!("model version {}", echo(id)),
            });
        };
        let weights: Vec<u8> = row.try_get("weights")?;
        let sha: String = row.try_get("sha256")?;
        let actual = sha256_hex(&weights);
        if actual != sha {
            return Err(StoreError::Corrupt {
                what: "model weights",
                message: format!("model version {id}: sha256 {actual} does not match the recorded {sha}"),
            });
        }
        Ok(weights)
    }

    /// Points the alias of the model version's object at it.
    pub async fn set_alias(&self, id: &str, alias: &str) -> Result<ModelVersion> {
        if !valid_name(alias) {
            return Err(StoreError::Invalid {
                field: "alias",
                message: format!(
                    "must be 1 to 64 characters of letters, digits, '-', '_' or '.', got {}",
                    echo(alias)
                ),
            });
        }
        let (_g, mut tx) = self.begin().await?;
        let object: Option<String> = sqlx::query_scalar("SELECT object FROM model_versions WHERE id = ?")
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
        let Some(object) = object else {
            return Err(StoreError::NotFound {
                field: "id",
                what: format!("model version {}", echo(id)),
            });
        };
        sqlx::query(
            "INSERT INTO model_aliases (object, alias, model_version, updated_ms) VALUES (?, ?, ?, ?) \
             ON CONFLICT (object, alias) DO UPDATE SET model_version = excluded.model_version, \
             updated_ms = excluded.updated_ms",
        )
        .bind(&object)
        .bind(alias)
        .bind(id)
        .bind(now_ms())
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        self.model_version(id).await
    }

    // ----- episodes -----

    /// Stores an episode of a task.
    pub async fn insert_episode(&self, new: &NewEpisode) -> Result<EpisodeRecord> {
        for (field, json) in [
            ("metrics_json", &new.metrics_json),
            ("trajectory_json", &new.trajectory_json),
        ] {
            if serde_json::from_str::<serde_json::Value>(json).is_err() {
                return Err(StoreError::Invalid {
                    field,
                    message: "not valid JSON".into(),
                });
            }
        }
        let (_g, mut tx) = self.begin().await?;
        let task = Self::task_in(&mut tx, &new.task_id)
            .await?
            .ok_or_else(|| StoreError::NotFound {
                field: "task_id",
                what: format!("task {:?}", new.task_id),
            })?;
        let (object, object_version) = task
            .spec()
            .map(|s| (s.object().0.to_string(), s.object().1))
            .unwrap_or_default();
        let id = new_id();
        let now = now_ms();
        sqlx::query(
            "INSERT INTO episodes (id, task_id, object, object_version, live, cell_id, success, abort_reason, \
             metrics_json, trajectory_json, trajectory_points, created_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(&id)
        .bind(&new.task_id)
        .bind(&object)
        .bind(object_version as i64)
        .bind(new.live as i64)
        .bind(&new.cell_id)
        .bind(new.success as i64)
        .bind(&new.abort_reason)
        .bind(&new.metrics_json)
        .bind(&new.trajectory_json)
        .bind(new.trajectory_points as i64)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(EpisodeRecord {
            id,
            task_id: new.task_id.clone(),
            object,
            object_version,
            live: new.live,
            cell_id: new.cell_id.clone(),
            success: new.success,
            abort_reason: new.abort_reason.clone(),
            metrics_json: new.metrics_json.clone(),
            trajectory_json: new.trajectory_json.clone(),
            trajectory_points: new.trajectory_points,
            created_unix_ms: now,
        })
    }

    /// A task's episodes, oldest first, with their trajectories.
    pub async fn episodes(&self, task_id: &str) -> Result<Vec<EpisodeRecord>> {
        let rows = sqlx::query(&format!(
            "SELECT {EPISODE_COLUMNS}, trajectory_json FROM episodes WHERE task_id = ? ORDER BY created_ms, id"
        ))
        .bind(task_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(|r| episode_from_row(r, true)).collect()
    }

    /// One episode with its trajectory.
    pub async fn episode(&self, id: &str) -> Result<EpisodeRecord> {
        let row = sqlx::query(&format!(
            "SELECT {EPISODE_COLUMNS}, trajectory_json FROM episodes WHERE id = ?"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        match row {
            Some(r) => episode_from_row(&r, true),
            None => Err(StoreError::NotFound {
                field: "id",
                what: format!("episode {}", echo(id)),
            }),
        }
    }

    /// One page of a task's episodes, oldest first, without their
    /// trajectories (`trajectory_json` empty); `page_size` 1..=1000 (50
    /// when 0), continuing after `page_token`. Returns the page and the next
    /// page's token (empty on the last page). An unknown task is not found.
    pub async fn list_episodes(
        &self,
        task_id: &str,
        page_size: u32,
        page_token: &str,
    ) -> Result<(Vec<EpisodeRecord>, String)> {
        let size = page_size_or_default(page_size)?;
        let after = if page_token.is_empty() {
            None
        } else {
            Some(decode_token(page_token)?)
        };
        let exists: Option<i64> = sqlx::query_scalar("SELECT 1 FROM tasks WHERE id = ?")
            .bind(task_id)
            .fetch_optional(&self.pool)
            .await?;
        if exists.is_none() {
            return Err(StoreError::NotFound {
                field: "task_id",
                what: format!("task {}", echo(task_id)),
            });
        }
        let mut sql = format!("SELECT {EPISODE_COLUMNS} FROM episodes WHERE task_id = ?");
        if after.is_some() {
            sql.push_str(" AND (created_ms > ? OR (created_ms = ? AND id > ?))");
        }
        sql.push_str(" ORDER BY created_ms, id LIMIT ?");
        let mut q = sqlx::query(&sql).bind(task_id);
        if let Some((ms, id)) = &after {
            q = q.bind(*ms).bind(*ms).bind(id.clone());
        }
        let rows = q.bind(size as i64 + 1).fetch_all(&self.pool).await?;
        let mut episodes = rows
            .iter()
            .map(|r| episode_from_row(r, false))
            .collect::<Result<Vec<_>>>()?;
        let next = if episodes.len() > size as usize {
            episodes.truncate(size as usize);
            episodes
                .last()
                .map(|e| encode_token(e.created_unix_ms, &e.id))
                .unwrap_or_default()
        } else {
            String::new()
        };
        Ok((episodes, next))
    }

    /// Every known worker by id, with the tasks it holds a lease on now.
    pub async fn list_workers(&self) -> Result<Vec<WorkerInfo>> {
        let rows = sqlx::query("SELECT id, first_seen_ms, last_seen_ms FROM workers ORDER BY id")
            .fetch_all(&self.pool)
            .await?;
        let active = sqlx::query(
            "SELECT worker_id, id FROM tasks WHERE state IN ('leased', 'running') AND worker_id IS NOT NULL \
             ORDER BY created_ms, id",
        )
        .fetch_all(&self.pool)
        .await?;
        let mut by_worker: std::collections::HashMap<String, Vec<String>> = Default::default();
        for r in &active {
            by_worker
                .entry(r.try_get("worker_id")?)
                .or_default()
                .push(r.try_get("id")?);
        }
        rows.iter()
            .map(|r| {
                let id: String = r.try_get("id")?;
                Ok(WorkerInfo {
                    active_tasks: by_worker.remove(&id).unwrap_or_default(),
                    id,
                    first_seen_unix_ms: r.try_get("first_seen_ms")?,
                    last_seen_unix_ms: r.try_get("last_seen_ms")?,
                })
            })
            .collect()
    }

    /// Known workers and when each was last seen (Unix ms), by id.
    pub async fn workers(&self) -> Result<Vec<(String, i64)>> {
        let rows = sqlx::query("SELECT id, last_seen_ms FROM workers ORDER BY id")
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| Ok((r.try_get("id")?, r.try_get("last_seen_ms")?)))
            .collect()
    }
}
