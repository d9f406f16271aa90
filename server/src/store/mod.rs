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

mod checkpoints;
mod episodes;
mod events;
mod models;
mod objects;
mod rebuild;
mod tasks;
mod workers;

pub use objects::StoredObject;
pub use tasks::HeartbeatInfo;

use crate::error::echo;
use sha2::{Digest, Sha256};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Sqlite, SqlitePool, Transaction};
use std::path::Path;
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
            .connect_with(connect.clone())
            .await?;
        sqlx::migrate!("../migrations").run(&pool).await?;
        rebuild::allow_ddpg_her(&connect).await?;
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
}
