//! Model versions: the model file as a blob with its sha256, its lineage
//! (object version, parent, task), and per-object aliases.

use super::{MAX_BLOB_BYTES, Result, Store, StoreError, new_id, now_ms, sha256_hex, valid_name};
use crate::error::echo;
use crate::types::*;
use sqlx::Row;
use sqlx::any::AnyRow;

const MODEL_COLUMNS: &str = "id, object, object_version, method, seed, hyperparameters_json, metrics_json, parent_id, \
                             sha256, size_bytes, task_id, created_ms";

fn model_from_row(row: &AnyRow) -> Result<ModelVersion> {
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

impl Store {
    async fn with_aliases(&self, mut m: ModelVersion) -> Result<ModelVersion> {
        m.aliases = sqlx::query_scalar("SELECT alias FROM model_aliases WHERE model_version = $1 ORDER BY alias")
            .bind(&m.id)
            .fetch_all(&self.pool)
            .await?;
        Ok(m)
    }

    /// Stores a model version; computes the weights' sha256 (checked against
    /// `expected_sha256` when given). With `lease_id`, the lease must hold
    /// its task (checked in the same transaction) and the version is that
    /// task's. A task stores at most one model version: an upload for a
    /// task that has one (a retry, or a re-leased task's later attempt)
    /// returns the stored version and stores nothing (logged when the
    /// weights differ); the database's trigger
    /// `model_versions_one_per_task` refuses a second row.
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
        let (task_id, attempt) = match &new.lease_id {
            Some(lease_id) => {
                let (task, _) = Self::active_lease(&mut tx, lease_id).await?;
                if new.task_id.as_ref().is_some_and(|t| *t != task.id) {
                    return Err(StoreError::Invalid {
                        field: "task_id",
                        message: format!("lease {} holds task {}, not {:?}", echo(lease_id), task.id, new.task_id),
                    });
                }
                (Some(task.id), task.attempts)
            }
            None => (new.task_id.clone(), 0),
        };
        if let Some(task_id) = &task_id {
            let row = sqlx::query(&format!(
                "SELECT {MODEL_COLUMNS} FROM model_versions WHERE task_id = $1 ORDER BY created_ms, id LIMIT 1"
            ))
            .bind(task_id)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some(row) = row {
                let m = model_from_row(&row)?;
                drop(tx);
                if m.sha256 != sha {
                    tracing::info!(task = %task_id, attempt, model = %m.id,
                        "the task already stored a model version; this upload (other weights) is not stored");
                }
                return self.with_aliases(m).await;
            }
        }
        let object_exists: Option<i64> =
            sqlx::query_scalar("SELECT 1 FROM object_versions WHERE name = $1 AND version = $2")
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
            let parent_object: Option<String> = sqlx::query_scalar("SELECT object FROM model_versions WHERE id = $1")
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
        if let Some(task_id) = &task_id {
            let exists: Option<i64> = sqlx::query_scalar("SELECT 1 FROM tasks WHERE id = $1")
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
        // The (object, method) model, made by whichever request comes first
        // (another server's insert of it makes this one do nothing).
        sqlx::query(
            "INSERT INTO models (id, object, method, created_ms) VALUES ($1, $2, $3, $4) \
             ON CONFLICT (object, method) DO NOTHING",
        )
        .bind(new_id())
        .bind(&new.object)
        .bind(new.method.as_db())
        .bind(now)
        .execute(&mut *tx)
        .await?;
        let model_id: String = sqlx::query_scalar("SELECT id FROM models WHERE object = $1 AND method = $2")
            .bind(&new.object)
            .bind(new.method.as_db())
            .fetch_one(&mut *tx)
            .await?;
        // A large file goes to the object-store directory first (when there
        // is one), so the row never names an artefact that is not there.
        let external = self.put_blob(&new.weights).await?;
        let stored: &[u8] = if external.is_some() { &[] } else { &new.weights };
        let id = new_id();
        sqlx::query(
            "INSERT INTO model_versions (id, model_id, object, object_version, method, seed, hyperparameters_json, \
             metrics_json, parent_id, weights, sha256, size_bytes, task_id, created_ms) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14)",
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
        .bind(stored)
        .bind(&sha)
        .bind(new.weights.len() as i64)
        .bind(&task_id)
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        self.model_version(&id).await
    }

    /// A model version by id.
    pub async fn model_version(&self, id: &str) -> Result<ModelVersion> {
        let row = sqlx::query(&format!("SELECT {MODEL_COLUMNS} FROM model_versions WHERE id = $1"))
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
            sqlx::query_scalar("SELECT model_version FROM model_aliases WHERE object = $1 AND alias = $2")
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
                    "SELECT {MODEL_COLUMNS} FROM model_versions WHERE object = $1 ORDER BY created_ms DESC, id DESC"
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
        let row = sqlx::query("SELECT weights, sha256, size_bytes FROM model_versions WHERE id = $1")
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
        let size: i64 = row.try_get("size_bytes")?;
        let weights = if weights.is_empty() && size > 0 {
            self.get_blob(&format!("model version {id}'s weights"), &sha, size as u64)
                .await?
        } else {
            weights
        };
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
        let object: Option<String> = sqlx::query_scalar("SELECT object FROM model_versions WHERE id = $1")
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
            "INSERT INTO model_aliases (object, alias, model_version, updated_ms) VALUES ($1, $2, $3, $4) \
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
}
