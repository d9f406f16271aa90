//! A schema change SQLite cannot make in a migration: sqlx runs every
//! SQLite migration inside a transaction, where `PRAGMA foreign_keys` is a
//! no-op, and changing a CHECK constraint means rebuilding the table with
//! foreign keys off (SQLite's documented procedure, "Making Other Kinds Of
//! Table Schema Changes"). So it runs here, after the migrations, on a
//! connection of its own with foreign keys off, in one transaction checked
//! by `PRAGMA foreign_key_check` before it commits; it is idempotent (it
//! looks at the stored schema first), so a crash at any point leaves the
//! old tables or the new ones and the next open finishes it.
//!
//! The change: `models.method` and `model_versions.method` also allow
//! `ddpg_her`, the DDPG-HER baseline's models (issue 13).

use super::Result;
use sqlx::sqlite::SqliteConnectOptions;
use sqlx::{ConnectOptions, Connection, Executor};

/// The rebuild of `models` and `model_versions` (columns, indexes and the
/// one-model-per-task trigger as the migrations left them, the CHECKs
/// widened).
const REBUILD: &str = r#"
CREATE TABLE models_new (
    id TEXT PRIMARY KEY NOT NULL,
    object TEXT NOT NULL REFERENCES objects (name),
    method TEXT NOT NULL CHECK (method IN ('sp_mpc', 'sp_pp', 'ddpg_her')),
    created_ms INTEGER NOT NULL,
    UNIQUE (object, method)
);
INSERT INTO models_new (id, object, method, created_ms)
    SELECT id, object, method, created_ms FROM models;
DROP TABLE models;
ALTER TABLE models_new RENAME TO models;

CREATE TABLE model_versions_new (
    id TEXT PRIMARY KEY NOT NULL,
    model_id TEXT NOT NULL REFERENCES models (id),
    object TEXT NOT NULL,
    object_version INTEGER NOT NULL,
    method TEXT NOT NULL CHECK (method IN ('sp_mpc', 'sp_pp', 'ddpg_her')),
    -- u64 stored bit for bit as i64.
    seed INTEGER NOT NULL,
    hyperparameters_json TEXT NOT NULL,
    metrics_json TEXT NOT NULL,
    parent_id TEXT REFERENCES model_versions (id),
    weights BLOB NOT NULL,
    sha256 TEXT NOT NULL CHECK (length(sha256) = 64),
    size_bytes INTEGER NOT NULL CHECK (size_bytes >= 0),
    task_id TEXT REFERENCES tasks (id),
    created_ms INTEGER NOT NULL,
    FOREIGN KEY (object, object_version) REFERENCES object_versions (name, version)
);
INSERT INTO model_versions_new (
    id, model_id, object, object_version, method, seed, hyperparameters_json, metrics_json,
    parent_id, weights, sha256, size_bytes, task_id, created_ms
)
    SELECT id, model_id, object, object_version, method, seed, hyperparameters_json, metrics_json,
           parent_id, weights, sha256, size_bytes, task_id, created_ms
    FROM model_versions;
DROP TABLE model_versions;
ALTER TABLE model_versions_new RENAME TO model_versions;
CREATE INDEX model_versions_object ON model_versions (object, created_ms DESC);
CREATE INDEX model_versions_task ON model_versions (task_id);
CREATE TRIGGER model_versions_one_per_task BEFORE INSERT ON model_versions
WHEN NEW.task_id IS NOT NULL AND EXISTS (SELECT 1 FROM model_versions WHERE task_id = NEW.task_id)
BEGIN
    SELECT RAISE(ABORT, 'model_versions: the task already has a model version');
END;
"#;

/// Widens the method CHECKs to `ddpg_her` unless they already allow it.
pub(super) async fn allow_ddpg_her(connect: &SqliteConnectOptions) -> Result<()> {
    let mut conn = connect.clone().foreign_keys(false).connect().await?;
    let sql: Option<String> =
        sqlx::query_scalar("SELECT sql FROM sqlite_master WHERE type = 'table' AND name = 'models'")
            .fetch_optional(&mut conn)
            .await?;
    if sql.is_none_or(|s| s.contains("'ddpg_her'")) {
        conn.close().await?;
        return Ok(());
    }
    let mut tx = conn.begin().await?;
    tx.execute(REBUILD).await?;
    let broken: Vec<(String,)> = sqlx::query_as("SELECT \"table\" FROM pragma_foreign_key_check")
        .fetch_all(&mut *tx)
        .await?;
    if let Some((table,)) = broken.first() {
        tx.rollback().await?;
        return Err(super::StoreError::Invalid {
            field: "schema",
            message: format!(
                "rebuilding models for the ddpg_her method would break a foreign key of table {table}; \
                 the database is unchanged"
            ),
        });
    }
    tx.commit().await?;
    conn.close().await?;
    Ok(())
}
