//! The store: objects and their versions, tasks and their leases and
//! events, model versions with their weights and aliases, episodes, workers
//! and checkpoints — in SQLite (one file, the default) or PostgreSQL
//! ([`Database`], chosen by the `--db` URL).
//!
//! Every query is written once, against sqlx's `Any` driver, in the SQL both
//! dialects share (`$1` parameters, `ON CONFLICT`, `RETURNING`); where they
//! differ, [`Backend`] says how (row locks, notifications). Each dialect has
//! its schema in `migrations/sqlite` or `migrations/postgres`, the same in
//! meaning, applied by [`Store::open`], which also inserts the four paper
//! objects as version 1 the first time.
//!
//! SQLite: one file in WAL mode with foreign keys on and a busy timeout.
//! Writes are serialised by one async mutex (so a transaction never has to
//! upgrade a read lock and SQLite never answers `SQLITE_BUSY` to
//! ourselves); reads run concurrently on the pool.
//!
//! PostgreSQL: several server processes may share one database, so nothing
//! relies on a lock in this process. A write transaction locks the rows it
//! reads to change (`FOR UPDATE`): a task's row for everything done to the
//! task, an object's row for a new version; [`Store::lease`] and
//! [`Store::requeue_expired`] take theirs with `SKIP LOCKED`, so no task is
//! leased twice and a lapsed lease is reclaimed by exactly one reaper. A
//! task's events are announced with `pg_notify` in the transaction that
//! appends them, and every server listens, so a watch stream follows events
//! whichever server committed them.
//!
//! Leases: [`Store::lease`] takes the oldest queued task of the asked kinds
//! and marks it leased with a new lease id and an expiry;
//! [`Store::heartbeat`] extends the lease and reports a cancel request;
//! [`Store::requeue_expired`] returns lapsed leases to the queue (or fails the
//! task after `max_attempts` leases); [`Store::complete`] records the outcome
//! exactly once — a retry with the same lease gets the recorded task back,
//! a lease that has since been replaced is rejected as stale.
//!
//! This file has the store itself (pool, migrations, the write lock, the
//! event broadcast), its errors and the helpers every table shares (ids,
//! names, page tokens); each concern has a module of its own:
//!
//! - [`objects`]: object names and their immutable versions, the built-ins.
//! - [`tasks`]: submit, lease, heartbeat, progress, complete, reap.
//! - [`events`]: a task's numbered events.
//! - [`checkpoints`]: a training task's last checkpoint.
//! - [`models`]: model versions, their weights and aliases.
//! - [`episodes`]: stored episodes and their pages.
//! - [`workers`]: the workers seen and the tasks they hold.
//! - [`database`]: what `--db` names, and connecting to it.

mod blobs;
mod checkpoints;
mod database;
mod episodes;
mod events;
mod models;
mod objects;
mod rebuild;
mod tasks;
mod workers;

pub use blobs::BlobDir;
pub use database::{Backend, Database};
pub use objects::StoredObject;
pub use tasks::HeartbeatInfo;

use crate::error::echo;
use sha2::{Digest, Sha256};
use sqlx::AnyPool;
use sqlx::{Any, Transaction};
use std::time::{Duration, SystemTime, UNIX_EPOCH};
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
    /// A lease past its expiry (not renewed in time): it holds its task no
    /// more, even before the reaper has re-queued it.
    #[error(
        "lease_id: lease {lease_id:?} of task {task_id:?} lapsed {ago_ms} ms ago (it was not renewed in time); \
         the task goes back to the queue"
    )]
    LapsedLease {
        lease_id: String,
        task_id: String,
        ago_ms: i64,
    },
    #[error("database: {0}")]
    Db(#[from] sqlx::Error),
    /// The object-store directory could not be written or read.
    #[error("blob store: {0}")]
    Blob(String),
    #[error("database migrations: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// The database named by `--db` is not one the store can open.
    #[error("db: {0}")]
    Location(String),
    /// A stored JSON document that does not parse (a corrupted row).
    #[error("stored {what}: {message}")]
    Corrupt { what: &'static str, message: String },
}

pub type Result<T, E = StoreError> = std::result::Result<T, E>;

/// Settings of the store.
#[derive(Debug, Clone, PartialEq)]
pub struct StoreOptions {
    /// A task whose lease lapses this many times fails.
    pub max_attempts: u32,
    /// How long a writer waits on a locked database.
    pub busy_timeout: Duration,
    /// Connections in the pool (PostgreSQL: four times as many, since its
    /// writers do not queue on one lock).
    pub max_connections: u32,
    /// An object-store directory for large artefacts (model weights and
    /// checkpoints above `blob_inline_max` bytes), shared by every server
    /// on the database; `None` (the default): everything in the database.
    pub blob_dir: Option<std::path::PathBuf>,
    /// The largest artefact kept in the database when `blob_dir` is set
    /// (bytes; default 1 MiB).
    pub blob_inline_max: usize,
}

impl Default for StoreOptions {
    fn default() -> Self {
        StoreOptions {
            max_attempts: 3,
            busy_timeout: Duration::from_secs(5),
            max_connections: 4,
            blob_dir: None,
            blob_inline_max: 1 << 20,
        }
    }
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
    pool: AnyPool,
    backend: Backend,
    blobs: Option<BlobDir>,
    write: std::sync::Arc<Mutex<()>>,
    events: broadcast::Sender<String>,
    options: StoreOptions,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("backend", &self.backend)
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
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

type Tx<'a> = Transaction<'a, Any>;

/// Numbers the parameters of SQL built piece by piece: `$1`, `$2`, … (the
/// placeholders both dialects take).
#[derive(Default)]
struct Params(usize);

impl Params {
    fn next(&mut self) -> String {
        self.0 += 1;
        format!("${}", self.0)
    }
}

impl Store {
    /// Opens the database `db` (an SQLite file, created when missing, or a
    /// PostgreSQL database), applies the migrations and inserts the
    /// built-in objects when they are absent.
    pub async fn open(db: impl Into<Database>, options: StoreOptions) -> Result<Store> {
        if options.max_attempts == 0 {
            return Err(StoreError::Invalid {
                field: "max_attempts",
                message: "must be at least 1".into(),
            });
        }
        let db = db.into();
        let blobs = options.blob_dir.as_deref().map(BlobDir::open).transpose()?;
        let (pool, backend) = database::connect(&db, &options).await?;
        let (events, _) = broadcast::channel(1024);
        if backend == Backend::Postgres {
            database::forward_notifications(&db, events.clone()).await?;
        }
        let store = Store {
            pool,
            backend,
            blobs,
            write: std::sync::Arc::new(Mutex::new(())),
            events,
            options,
        };
        store.insert_builtins().await?;
        Ok(store)
    }

    /// The connection pool (for tests and tools; the schema is the
    /// migrations').
    pub fn pool(&self) -> &AnyPool {
        &self.pool
    }

    /// Which database this store is on.
    pub fn backend(&self) -> Backend {
        self.backend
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

    /// A write transaction; on SQLite, with this process's write lock held
    /// until it ends (PostgreSQL's transactions lock the rows they change).
    async fn begin(&self) -> Result<(Option<tokio::sync::MutexGuard<'_, ()>>, Tx<'static>)> {
        let guard = match self.backend {
            Backend::Sqlite => Some(self.write.lock().await),
            Backend::Postgres => None,
        };
        let tx = self.pool.begin().await?;
        Ok((guard, tx))
    }

    /// Tells this server's watchers that `task_id` has new events, after the
    /// transaction that appended them committed. On PostgreSQL the
    /// transaction's own `pg_notify` does it, for every server
    /// ([`Store::append_event`]), so nothing is sent here.
    /// Where an artefact of `bytes` goes: `Some(sha256)` once written to the
    /// object-store directory (it is larger than `blob_inline_max`), `None`
    /// to keep it in its row.
    async fn put_blob(&self, bytes: &[u8]) -> Result<Option<String>> {
        match &self.blobs {
            Some(b) if bytes.len() > self.options.blob_inline_max => {
                let (b, bytes) = (b.clone(), bytes.to_vec());
                tokio::task::spawn_blocking(move || b.put(&bytes))
                    .await
                    .map_err(|e| StoreError::Blob(format!("writing an artefact: {e}")))?
                    .map(Some)
            }
            _ => Ok(None),
        }
    }

    /// An artefact kept in the object-store directory (its row holds no
    /// bytes), checked against the row's sha256 and size.
    async fn get_blob(&self, what: &str, sha: &str, size: u64) -> Result<Vec<u8>> {
        let Some(b) = self.blobs.clone() else {
            return Err(StoreError::Blob(format!(
                "{what} is kept in the object-store directory (sha256 {sha}), but this server has none: \
                 start it with --blob-dir naming the directory the other servers use"
            )));
        };
        let sha = sha.to_string();
        tokio::task::spawn_blocking(move || b.read_checked(&sha, size))
            .await
            .map_err(|e| StoreError::Blob(format!("reading an artefact: {e}")))?
    }

    /// Removes the object-store file of `sha` when no row names it any more.
    async fn drop_blob_if_unused(&self, sha: &str) -> Result<()> {
        let Some(b) = &self.blobs else { return Ok(()) };
        let used: Option<i64> = sqlx::query_scalar(
            "SELECT 1 FROM model_versions WHERE sha256 = $1 UNION ALL SELECT 1 FROM checkpoints WHERE sha256 = $2 LIMIT 1",
        )
        .bind(sha)
        .bind(sha)
        .fetch_optional(&self.pool)
        .await?;
        if used.is_none() {
            b.remove(sha);
        }
        Ok(())
    }

    fn notify(&self, task_id: &str) {
        if self.backend == Backend::Sqlite {
            // No receivers is fine.
            let _ = self.events.send(task_id.to_string());
        }
    }
}
