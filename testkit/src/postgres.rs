//! PostgreSQL databases for the tests that run the store and the service
//! against PostgreSQL as well as SQLite.
//!
//! The server is named by `SWITCHPUSH_TEST_POSTGRES_URL`: the throw-away
//! cluster that `scripts/with-postgres` starts on loopback (the README's
//! test command runs every test through it), or a server of your own, as a
//! role allowed to `CREATE DATABASE`. [`fresh_database`] makes a new, empty
//! database on it for one test and returns its URL, so tests running at the
//! same time never share tables. A test that needs PostgreSQL and finds no
//! server fails saying how to give it one; it is never skipped.
//!
//! The databases are made from `template0` with encoding UTF8 and the `C`
//! collation, so that text orders byte by byte, as in SQLite, whatever the
//! server's default locale. They are not dropped: the throw-away cluster
//! goes with all of them; on a server of your own, drop the `sp_…`
//! databases when you like.

use sqlx::Connection;
use sqlx::postgres::PgConnection;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

/// The variable that names the server.
pub const URL_VAR: &str = "SWITCHPUSH_TEST_POSTGRES_URL";

/// The longest part of a database name taken from a test's label.
const LABEL_MAX: usize = 30;

/// Whether [`URL_VAR`] names a server (set and not empty).
pub fn configured() -> bool {
    server_url().is_some()
}

fn server_url() -> Option<String> {
    std::env::var(URL_VAR)
        .ok()
        .map(|v| v.trim().to_owned())
        .filter(|v| !v.is_empty())
}

/// Creates a new, empty database on the server [`URL_VAR`] names and
/// returns its URL: the same scheme, user, password, host, port and query
/// as [`URL_VAR`], with the database replaced. Its name is
/// `sp_{label}_{pid}_{n}_{suffix}`: `label` in lower case with every
/// character but `[a-z0-9_]` made `_`, cut to 30 characters; the process
/// id; a counter of this process; a suffix from the clock. Call it inside a
/// Tokio runtime.
///
/// # Panics
///
/// When [`URL_VAR`] is unset (saying how to set it), is not a URL, or the
/// server refuses the connection or the `CREATE DATABASE`.
pub async fn fresh_database(label: &str) -> String {
    let Some(server) = server_url() else {
        panic!(
            "{URL_VAR} is not set: the PostgreSQL variant of this test needs a server: run the tests \
             through `scripts/with-postgres` (README: `scripts/with-postgres cargo test --workspace \
             --locked`), which starts a throw-away cluster on loopback, or set {URL_VAR} to a server of \
             your own (a role allowed to CREATE DATABASE, e.g. postgres://user:pass@127.0.0.1:5432/postgres)"
        );
    };
    let name = database_name(label);
    let url = with_database(&server, &name).unwrap_or_else(|e| panic!("{URL_VAR}: {e}"));
    let shown = redacted(&server);
    let mut conn = PgConnection::connect(&server)
        .await
        .unwrap_or_else(|e| panic!("{URL_VAR}: cannot connect to {shown} to create the test database {name}: {e}"));
    // The name is made of [a-z0-9_] only (database_name), so quoting it is enough.
    let create = format!("CREATE DATABASE \"{name}\" TEMPLATE template0 ENCODING 'UTF8' LC_COLLATE 'C' LC_CTYPE 'C'");
    sqlx::raw_sql(&create).execute(&mut conn).await.unwrap_or_else(|e| {
        panic!("{URL_VAR}: {shown} did not create the test database {name} (the role needs CREATEDB): {e}")
    });
    // The database exists whatever closing says.
    let _ = conn.close().await;
    url
}

/// `sp_{label}_{pid}_{n}_{suffix}`, at most 63 bytes (PostgreSQL's limit).
fn database_name(label: &str) -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let now = SystemTime::now().duration_since(UNIX_EPOCH).unwrap_or_default();
    // Nanoseconds mixed with seconds: another process that reuses this pid
    // later (or a clock that goes back) still gets another name.
    let suffix = (u64::from(now.subsec_nanos()) ^ now.as_secs().rotate_left(32)) as u32;
    format!("sp_{}_{}_{n}_{suffix:08x}", sanitize(label), std::process::id())
}

/// `label` in lower case, every character but `[a-z0-9_]` made `_`, at
/// most [`LABEL_MAX`] characters.
fn sanitize(label: &str) -> String {
    label
        .chars()
        .map(|c| c.to_ascii_lowercase())
        .map(|c| {
            if c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' {
                c
            } else {
                '_'
            }
        })
        .take(LABEL_MAX)
        .collect()
}

/// `server` with its database (the URL's path) replaced by `database`.
fn with_database(server: &str, database: &str) -> Result<String, String> {
    let mut url = url::Url::parse(server).map_err(|e| format!("{} is not a URL: {e}", redacted(server)))?;
    if !matches!(url.scheme(), "postgres" | "postgresql") {
        return Err(format!(
            "{} is not a postgres:// or postgresql:// URL",
            redacted(server)
        ));
    }
    url.set_path(&format!("/{database}"));
    Ok(url.into())
}

/// `url` with its password, if any, replaced by `***` (for messages).
fn redacted(url: &str) -> String {
    match url::Url::parse(url) {
        Ok(mut u) => {
            if u.password().is_some() {
                let _ = u.set_password(Some("***"));
            }
            u.into()
        }
        Err(_) => "(a URL that does not parse)".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_become_short_lower_case_identifiers() {
        assert_eq!(sanitize("store::tasks lease-Twice"), "store__tasks_lease_twice");
        assert_eq!(sanitize("é"), "_");
        assert_eq!(sanitize(&"x".repeat(100)).len(), LABEL_MAX);
        let name = database_name(&"Ω".repeat(100));
        assert!(name.len() <= 63, "{name}");
        assert!(
            name.bytes()
                .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_'),
            "{name}"
        );
        assert_ne!(database_name("a"), database_name("a"));
    }

    #[test]
    fn the_database_is_replaced_and_the_rest_kept() {
        assert_eq!(
            with_database("postgres://switchpush@127.0.0.1:5432/postgres", "sp_x").unwrap(),
            "postgres://switchpush@127.0.0.1:5432/sp_x"
        );
        assert_eq!(
            with_database(
                "postgresql://u:p%40w@db.example:6543/app?sslmode=require&application_name=t",
                "sp_x"
            )
            .unwrap(),
            "postgresql://u:p%40w@db.example:6543/sp_x?sslmode=require&application_name=t"
        );
        assert_eq!(with_database("postgres://u@h", "sp_x").unwrap(), "postgres://u@h/sp_x");
        assert!(
            with_database("mysql://u@h/x", "sp_x")
                .unwrap_err()
                .contains("not a postgres://")
        );
        assert!(with_database("nonsense", "sp_x").is_err());
        assert_eq!(redacted("postgres://u:secret@h/x"), "postgres://u:***@h/x");
    }
}
