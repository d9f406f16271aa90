//! What `--db` names ([`Database`]: an SQLite file or a PostgreSQL URL),
//! connecting a pool to it with its dialect's settings and migrations, and
//! the SQL where the two dialects differ ([`Backend`]).

use super::{Result, StoreError, StoreOptions, rebuild};
use sqlx::AnyPool;
use sqlx::any::{AnyConnectOptions, AnyPoolOptions};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode};
use sqlx::{ConnectOptions, Connection, Executor};
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;
use tokio::sync::broadcast;

/// The channel a task's new events are announced on (payload: the task id).
pub(super) const EVENTS_CHANNEL: &str = "switchpush_task_events";

/// A database the store opens.
#[derive(Clone, PartialEq, Eq)]
pub enum Database {
    /// An SQLite file, created when missing.
    Sqlite(PathBuf),
    /// A PostgreSQL database, by its `postgres://` (or `postgresql://`) URL.
    Postgres(String),
}

impl Database {
    /// Reads what `--db` says: `postgres://…` or `postgresql://…`, an
    /// `sqlite://PATH` (or `sqlite:PATH`) URL, or else a file path.
    pub fn parse(s: &str) -> Result<Database> {
        let s = s.trim();
        if s.is_empty() {
            return Err(StoreError::Location(
                "empty: give a file path, sqlite://PATH or postgres://USER@HOST/DATABASE".into(),
            ));
        }
        if s.starts_with("postgres://") || s.starts_with("postgresql://") {
            // Checked here, so a bad URL is refused before anything connects.
            sqlx::postgres::PgConnectOptions::from_str(s)
                .map_err(|e| StoreError::Location(format!("{}: {e}", redact(s))))?;
            return Ok(Database::Postgres(s.to_string()));
        }
        if s.starts_with("sqlite:") {
            let o = SqliteConnectOptions::from_str(s).map_err(|e| StoreError::Location(format!("{s}: {e}")))?;
            let path = o.get_filename();
            let memory = s.contains(":memory:")
                || s.contains("mode=memory")
                || path.to_string_lossy().starts_with("file:sqlx-in-memory");
            if path.as_os_str().is_empty() || memory {
                return Err(StoreError::Location(format!(
                    "{s}: names no file (an in-memory database would lose everything at exit)"
                )));
            }
            return Ok(Database::Sqlite(path.to_path_buf()));
        }
        if let Some((scheme, _)) = s.split_once("://") {
            return Err(StoreError::Location(format!(
                "{scheme}:// is not a database the store can use: give a file path, sqlite://PATH or \
                 postgres://USER@HOST/DATABASE"
            )));
        }
        Ok(Database::Sqlite(PathBuf::from(s)))
    }

    /// The backend this database is on.
    pub fn backend(&self) -> Backend {
        match self {
            Database::Sqlite(_) => Backend::Sqlite,
            Database::Postgres(_) => Backend::Postgres,
        }
    }
}

/// The URL with its password replaced, for logs and errors (also when the
/// URL does not parse: everything between the user's `:` and the last `@`
/// before the query goes).
fn redact(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let before_query = rest.split('?').next().unwrap_or(rest);
    let Some(at) = before_query.rfind('@') else {
        return url.to_string();
    };
    match rest[..at].split_once(':') {
        Some((user, _)) => format!("{scheme}://{user}:***{}", &rest[at..]),
        None => url.to_string(),
    }
}

impl std::fmt::Display for Database {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Database::Sqlite(p) => write!(f, "{}", p.display()),
            Database::Postgres(u) => f.write_str(&redact(u)),
        }
    }
}

impl std::fmt::Debug for Database {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Database::Sqlite(p) => f.debug_tuple("Sqlite").field(p).finish(),
            Database::Postgres(u) => f.debug_tuple("Postgres").field(&redact(u)).finish(),
        }
    }
}

impl From<&Path> for Database {
    fn from(p: &Path) -> Self {
        Database::Sqlite(p.to_path_buf())
    }
}

impl From<PathBuf> for Database {
    fn from(p: PathBuf) -> Self {
        Database::Sqlite(p)
    }
}

impl From<&PathBuf> for Database {
    fn from(p: &PathBuf) -> Self {
        Database::Sqlite(p.clone())
    }
}

impl From<&Database> for Database {
    fn from(d: &Database) -> Self {
        d.clone()
    }
}

impl FromStr for Database {
    type Err = StoreError;
    fn from_str(s: &str) -> Result<Self> {
        Database::parse(s)
    }
}

/// The dialect of the store's database, and the SQL where it matters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

impl Backend {
    /// The backend of a connection (`Any` names its driver).
    pub(super) fn of(conn: &sqlx::AnyConnection) -> Backend {
        if conn.backend_name() == <sqlx::Postgres as sqlx::Database>::NAME {
            Backend::Postgres
        } else {
            Backend::Sqlite
        }
    }

    /// Appended to a `SELECT` in a write transaction that changes the rows
    /// it reads: PostgreSQL locks them until the transaction ends (another
    /// server's transaction on them waits, then sees the committed rows);
    /// SQLite has one writer at a time already.
    pub(super) fn for_update(self) -> &'static str {
        match self {
            Backend::Sqlite => "",
            Backend::Postgres => " FOR UPDATE",
        }
    }

    /// As [`Backend::for_update`], skipping rows another transaction has
    /// locked (a queue: two servers never take the same task).
    pub(super) fn for_update_skip_locked(self) -> &'static str {
        match self {
            Backend::Sqlite => "",
            Backend::Postgres => " FOR UPDATE SKIP LOCKED",
        }
    }
}

/// A pool on `db` with its dialect's settings, migrated.
pub(super) async fn connect(db: &Database, options: &StoreOptions) -> Result<(AnyPool, Backend)> {
    sqlx::any::install_default_drivers();
    match db {
        Database::Sqlite(path) => {
            let sqlite = SqliteConnectOptions::new()
                .filename(path)
                .create_if_missing(true)
                .journal_mode(SqliteJournalMode::Wal)
                .foreign_keys(true)
                .busy_timeout(options.busy_timeout);
            // WAL is a property of the file: set once here (the pool's
            // connections, opened through `Any` by URL, keep it).
            sqlite.connect().await?.close().await?;
            let url = sqlite.to_url_lossy();
            let any = AnyConnectOptions::from_str(url.as_str())?;
            let busy_ms = options.busy_timeout.as_millis().min(i32::MAX as u128);
            let pool = AnyPoolOptions::new()
                .max_connections(options.max_connections.max(1))
                .after_connect(move |conn, _| {
                    Box::pin(async move {
                        conn.execute(
                            format!(
                                "PRAGMA foreign_keys = ON; PRAGMA synchronous = NORMAL; PRAGMA busy_timeout = {busy_ms};"
                            )
                            .as_str(),
                        )
                        .await?;
                        Ok(())
                    })
                })
                .connect_with(any)
                .await?;
            sqlx::migrate!("../migrations/sqlite").run(&pool).await?;
            rebuild::allow_ddpg_her(&sqlite).await?;
            Ok((pool, Backend::Sqlite))
        }
        Database::Postgres(url) => {
            let any = AnyConnectOptions::from_str(url)?;
            let pool = AnyPoolOptions::new()
                .max_connections(options.max_connections.max(1) * 4)
                .acquire_timeout(Duration::from_secs(30))
                .connect_with(any)
                .await
                .map_err(|e| StoreError::Location(format!("{}: {e}", redact(url))))?;
            // sqlx's migrator takes an advisory lock: two servers starting
            // at once apply each migration once.
            sqlx::migrate!("../migrations/postgres").run(&pool).await?;
            Ok((pool, Backend::Postgres))
        }
    }
}

/// Forwards the task ids announced on [`EVENTS_CHANNEL`] (by any server on
/// this database) to `events`, until `events` has no sender left but this.
/// A lost connection is re-opened; what it missed is caught by the
/// watchers' poll (a second at most, `Api::watch_task`).
pub(super) async fn forward_notifications(db: &Database, events: broadcast::Sender<String>) -> Result<()> {
    let Database::Postgres(url) = db else {
        return Ok(());
    };
    let mut listener = sqlx::postgres::PgListener::connect(url)
        .await
        .map_err(|e| StoreError::Location(format!("{} (LISTEN): {e}", redact(url))))?;
    listener.listen(EVENTS_CHANNEL).await?;
    let weak = events.downgrade();
    drop(events);
    tokio::spawn(async move {
        loop {
            match listener.try_recv().await {
                Ok(Some(n)) => {
                    let Some(events) = weak.upgrade() else { return };
                    let _ = events.send(n.payload().to_string());
                }
                Ok(None) => {
                    // The connection was lost; try_recv reconnects next time.
                    tracing::warn!("the LISTEN connection to PostgreSQL was lost; reconnecting");
                    if weak.upgrade().is_none() {
                        return;
                    }
                }
                Err(e) => {
                    if weak.upgrade().is_none() {
                        return;
                    }
                    tracing::warn!(error = %e, "LISTEN on PostgreSQL failed; retrying in 1 s");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                }
            }
        }
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn db_names_a_file_an_sqlite_url_or_a_postgres_url() {
        assert_eq!(Database::parse("x.db").unwrap(), Database::Sqlite("x.db".into()));
        assert_eq!(
            Database::parse("/tmp/a b/x.db").unwrap(),
            Database::Sqlite("/tmp/a b/x.db".into())
        );
        assert_eq!(
            Database::parse("sqlite:///tmp/x.db").unwrap(),
            Database::Sqlite("/tmp/x.db".into())
        );
        assert_eq!(
            Database::parse("postgres://u:secret@127.0.0.1:5432/sp").unwrap(),
            Database::Postgres("postgres://u:secret@127.0.0.1:5432/sp".into())
        );
        assert_eq!(
            Database::parse("postgresql://u@localhost/sp").unwrap().backend(),
            Backend::Postgres
        );
        for bad in [
            "",
            "  ",
            "mysql://u@h/db",
            "sqlite::memory:",
            "sqlite://x.db?mode=memory",
            "postgres://u@h:notaport/db",
        ] {
            let e = Database::parse(bad).unwrap_err().to_string();
            assert!(e.starts_with("db: "), "{bad:?}: {e}");
        }
    }

    #[test]
    fn a_password_never_reaches_a_log() {
        let d = Database::parse("postgres://u:secret@127.0.0.1/sp").unwrap();
        assert!(!d.to_string().contains("secret"), "{d}");
        assert!(!format!("{d:?}").contains("secret"), "{d:?}");
        let e = Database::parse("postgres://u:secret@h:notaport/db")
            .unwrap_err()
            .to_string();
        assert!(
            !e.contains("secret") && e.contains("postgres://u:***@h:notaport/db"),
            "{e}"
        );
        assert_eq!(redact("postgres://u:s@cr/et@h/db?x=@"), "postgres://u:***@h/db?x=@");
        assert_eq!(redact("postgres://u@h/db"), "postgres://u@h/db");
    }
}
