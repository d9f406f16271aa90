//! Stored episodes of a task (simulated or live), with their metrics and
//! trajectory, read one by one or a page at a time.
//!
//! Exactly one episode per index of a task: every episode is stored through
//! a lease that holds its task ([`Store::insert_episode`]) at an index below
//! the task's episode count ([`episode_count`]), with the attempt that
//! produced it; an index stored by an earlier attempt is replaced in the same
//! transaction (the database has a unique index on `(task_id,
//! episode_index)`), so a re-leased evaluation never has more than its N
//! episodes, and it completes only with all N ([`Store::missing_episodes`]).

use super::{Result, Store, StoreError, Tx, decode_token, encode_token, new_id, now_ms, page_size_or_default};
use crate::error::echo;
use crate::types::*;
use sqlx::Row;
use sqlx::any::AnyRow;

const EPISODE_COLUMNS: &str = "id, task_id, object, object_version, live, cell_id, success, abort_reason, \
                               metrics_json, trajectory_points, created_ms, attempt, episode_index";

/// The episode indices a task has (`0..count`), and whether a success needs
/// every one stored: an evaluation's episodes (120 when 0), a live
/// episode's one, and up to [`TrainConfig::MAX_EVAL_EPISODES`] for a
/// training task (which uploads none itself; not required).
///
/// [`TrainConfig::MAX_EVAL_EPISODES`]: switchpush_core::learn::TrainConfig::MAX_EVAL_EPISODES
pub fn episode_count(task: &Task) -> (u32, bool) {
    if let Some(e) = &task.evaluate {
        (if e.episodes == 0 { 120 } else { e.episodes }, true)
    } else if task.live_episode.is_some() {
        (1, true)
    } else {
        (switchpush_core::learn::TrainConfig::MAX_EVAL_EPISODES as u32, false)
    }
}

/// An episode row; `with_trajectory`: the row also has `trajectory_json`.
fn episode_from_row(r: &AnyRow, with_trajectory: bool) -> Result<EpisodeRecord> {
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
        attempt: r.try_get::<i64, _>("attempt")?.max(0) as u32,
        index: r.try_get::<Option<i64>, _>("episode_index")?.map(|i| i.max(0) as u32),
    })
}

impl Store {
    /// Stores an episode of the task `lease_id` holds (checked in the same
    /// transaction: a lapsed or replaced lease stores nothing) at
    /// `new.index`, recording the attempt. At an index an earlier attempt
    /// stored, the new episode replaces that one (a new id; logged); the
    /// same attempt storing the same episode again gets the stored one back
    /// (a retry), a different one is a conflict.
    pub async fn insert_episode(&self, lease_id: &str, new: &NewEpisode) -> Result<EpisodeRecord> {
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
        let (task, _) = Self::active_lease(&mut tx, lease_id).await?;
        let (count, _) = episode_count(&task);
        if new.index >= count {
            return Err(StoreError::Invalid {
                field: "index",
                message: format!(
                    "must be below the task's {count} episode{} (0 to {}), got {}",
                    if count == 1 { "" } else { "s" },
                    count - 1,
                    new.index
                ),
            });
        }
        let (object, object_version) = task
            .spec()
            .map(|s| (s.object().0.to_string(), s.object().1))
            .unwrap_or_default();
        let stored = sqlx::query(&format!(
            "SELECT {EPISODE_COLUMNS}, trajectory_json FROM episodes WHERE task_id = $1 AND episode_index = $2"
        ))
        .bind(&task.id)
        .bind(new.index as i64)
        .fetch_optional(&mut *tx)
        .await?
        .map(|r| episode_from_row(&r, true))
        .transpose()?;
        if let Some(old) = &stored {
            if old.attempt == task.attempts {
                let same = old.live == new.live
                    && old.cell_id == new.cell_id
                    && old.success == new.success
                    && old.abort_reason == new.abort_reason
                    && old.metrics_json == new.metrics_json
                    && old.trajectory_json == new.trajectory_json;
                if same {
                    return Ok(old.clone());
                }
                return Err(StoreError::Conflict {
                    field: "index",
                    message: format!(
                        "episode {} of task {} was already stored by this attempt ({}) as episode {}, with other \
                         content",
                        new.index, task.id, task.attempts, old.id
                    ),
                });
            }
            sqlx::query("DELETE FROM episodes WHERE id = $1")
                .bind(&old.id)
                .execute(&mut *tx)
                .await?;
        }
        let id = new_id();
        let now = now_ms();
        sqlx::query(
            "INSERT INTO episodes (id, task_id, object, object_version, live, cell_id, success, abort_reason, \
             metrics_json, trajectory_json, trajectory_points, created_ms, episode_index, attempt) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14)",
        )
        .bind(&id)
        .bind(&task.id)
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
        .bind(new.index as i64)
        .bind(task.attempts as i64)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        if let Some(old) = &stored {
            tracing::info!(
                task = %task.id,
                index = new.index,
                replaced = %old.id,
                replaced_attempt = old.attempt,
                episode = %id,
                attempt = task.attempts,
                "episode replaced: a later attempt of the task stored its index again"
            );
        }
        Ok(EpisodeRecord {
            id,
            task_id: task.id.clone(),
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
            attempt: task.attempts,
            index: Some(new.index),
        })
    }

    /// Why `task` may not succeed now, or `None`: an evaluation (or a live
    /// episode) succeeds only with every one of its episode indices stored.
    pub(super) async fn missing_episodes(tx: &mut Tx<'_>, task: &Task) -> Result<Option<String>> {
        let (count, required) = episode_count(task);
        if !required {
            return Ok(None);
        }
        let stored: Vec<i64> = sqlx::query_scalar(
            "SELECT episode_index FROM episodes WHERE task_id = $1 AND episode_index IS NOT NULL \
             AND episode_index < $2 ORDER BY episode_index",
        )
        .bind(&task.id)
        .bind(count as i64)
        .fetch_all(&mut **tx)
        .await?;
        if stored.len() == count as usize {
            return Ok(None);
        }
        let mut have = stored.into_iter().peekable();
        let mut missing = Vec::new();
        let mut n_missing = 0usize;
        for i in 0..i64::from(count) {
            if have.peek() == Some(&i) {
                have.next();
            } else {
                n_missing += 1;
                if missing.len() < 10 {
                    missing.push(i.to_string());
                }
            }
        }
        let more = if n_missing > missing.len() { ", ..." } else { "" };
        Ok(Some(format!(
            "the worker reported success, but only {} of the task's {count} episodes are stored (missing \
             {n_missing}: index {}{more}); a task with episodes succeeds only with every one stored",
            count as usize - n_missing,
            missing.join(", ")
        )))
    }

    /// A task's episodes, oldest first, with their trajectories.
    pub async fn episodes(&self, task_id: &str) -> Result<Vec<EpisodeRecord>> {
        let rows = sqlx::query(&format!(
            "SELECT {EPISODE_COLUMNS}, trajectory_json FROM episodes WHERE task_id = $1 ORDER BY created_ms, id"
        ))
        .bind(task_id)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(|r| episode_from_row(r, true)).collect()
    }

    /// One episode with its trajectory.
    pub async fn episode(&self, id: &str) -> Result<EpisodeRecord> {
        let row = sqlx::query(&format!(
            "SELECT {EPISODE_COLUMNS}, trajectory_json FROM episodes WHERE id = $1"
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
        let exists: Option<i64> = sqlx::query_scalar("SELECT 1 FROM tasks WHERE id = $1")
            .bind(task_id)
            .fetch_optional(&self.pool)
            .await?;
        if exists.is_none() {
            return Err(StoreError::NotFound {
                field: "task_id",
                what: format!("task {}", echo(task_id)),
            });
        }
        let mut sql = format!("SELECT {EPISODE_COLUMNS} FROM episodes WHERE task_id = $1");
        let limit = if after.is_some() {
            sql.push_str(" AND (created_ms > $2 OR (created_ms = $3 AND id > $4))");
            "$5"
        } else {
            "$2"
        };
        sql.push_str(&format!(" ORDER BY created_ms, id LIMIT {limit}"));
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
}
