//! Objects: a name (built-in or custom) and its immutable versions, each
//! a normalised `ObjectSpec` as JSON; the four paper objects inserted at
//! first open.

use super::{Result, Store, StoreError, corrupt, now_ms, valid_name};
use crate::error::echo;
use sqlx::Row;
use sqlx::any::AnyRow;
use switchpush_core::{Object, ObjectSpec};

/// A stored object version: its spec and bookkeeping.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredObject {
    pub name: String,
    pub version: u32,
    pub spec: ObjectSpec,
    pub builtin: bool,
    pub created_unix_ms: i64,
}

fn object_from_row(row: &AnyRow) -> Result<StoredObject> {
    let spec_json: String = row.try_get("spec_json")?;
    Ok(StoredObject {
        name: row.try_get("name")?,
        version: row.try_get::<i64, _>("version")? as u32,
        spec: serde_json::from_str(&spec_json).map_err(|e| corrupt("object spec", e))?,
        builtin: row.try_get::<i64, _>("builtin")? != 0,
        created_unix_ms: row.try_get("created_ms")?,
    })
}

impl Store {
    pub(super) async fn insert_builtins(&self) -> Result<()> {
        let (_g, mut tx) = self.begin().await?;
        let now = now_ms();
        for object in Object::builtins() {
            let spec = serde_json::to_string(&object.to_spec()).map_err(|e| corrupt("object spec", e))?;
            let inserted = sqlx::query(
                "INSERT INTO objects (name, builtin, latest_version, created_ms) VALUES ($1, 1, 1, $2) \
                 ON CONFLICT (name) DO NOTHING",
            )
            .bind(object.name())
            .bind(now)
            .execute(&mut *tx)
            .await?;
            if inserted.rows_affected() == 1 {
                sqlx::query(
                    "INSERT INTO object_versions (name, version, spec_json, created_ms) VALUES ($1, 1, $2, $3)",
                )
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
        // The name's row stays locked until this version is stored, so two
        // servers registering the name at once make two versions in turn.
        let latest = sqlx::query(&format!(
            "SELECT o.name, v.version, v.spec_json, o.builtin, v.created_ms FROM objects o \
             JOIN object_versions v ON v.name = o.name AND v.version = o.latest_version WHERE o.name = $1{}",
            self.backend.for_update()
        ))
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
                sqlx::query("UPDATE objects SET latest_version = $1 WHERE name = $2")
                    .bind(v as i64)
                    .bind(&spec.name)
                    .execute(&mut *tx)
                    .await?;
                v
            }
            None => {
                let inserted = sqlx::query(
                    "INSERT INTO objects (name, builtin, latest_version, created_ms) VALUES ($1, 0, 1, $2) \
                     ON CONFLICT (name) DO NOTHING",
                )
                .bind(&spec.name)
                .bind(now)
                .execute(&mut *tx)
                .await?;
                if inserted.rows_affected() == 0 {
                    return Err(StoreError::Conflict {
                        field: "name",
                        message: format!(
                            "{} was registered by another request at the same moment; register it again \
                             (an identical spec returns the stored version)",
                            echo(&spec.name)
                        ),
                    });
                }
                1
            }
        };
        sqlx::query("INSERT INTO object_versions (name, version, spec_json, created_ms) VALUES ($1, $2, $3, $4)")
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
                 JOIN object_versions v ON v.name = o.name AND v.version = o.latest_version WHERE o.name = $1",
            )
            .bind(name)
            .fetch_optional(&self.pool)
            .await?
        } else {
            sqlx::query(
                "SELECT o.name, v.version, v.spec_json, o.builtin, v.created_ms FROM objects o \
                 JOIN object_versions v ON v.name = o.name WHERE o.name = $1 AND v.version = $2",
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
}
