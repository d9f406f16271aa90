//! A task's events: numbered 1, 2, ... per task in the transaction that
//! changes the task, each labelled with the task's attempt, and read back in
//! order (WatchTask, the REST events and their stream).
//!
//! The log is append-only, so an event a re-leased task repeats must never
//! be appended twice: [`Store::worker_event`] drops an epoch at or below
//! one already reported and a second event of the same episode, and
//! refuses an episode event that names no episode of the reporting attempt.

use super::database::EVENTS_CHANNEL;
use super::{Backend, Result, Store, StoreError, Tx, corrupt};
use crate::error::echo;
use crate::types::*;
use sqlx::Row;
use sqlx::any::AnyRow;

fn event_from_row(row: &AnyRow) -> Result<TaskEvent> {
    let payload: String = row.try_get("payload_json")?;
    Ok(TaskEvent {
        task_id: row.try_get("task_id")?,
        seq: row.try_get::<i64, _>("seq")? as u64,
        unix_ms: row.try_get("unix_ms")?,
        attempt: row.try_get::<i64, _>("attempt")?.max(0) as u32,
        event: serde_json::from_str(&payload).map_err(|e| corrupt("task event", e))?,
    })
}

impl Store {
    /// Appends an event to a task, labelled with the task's attempt now.
    pub(super) async fn append_event(&self, tx: &mut Tx<'_>, task_id: &str, now: i64, body: &EventBody) -> Result<u64> {
        let seq: i64 = sqlx::query_scalar("SELECT COALESCE(MAX(seq), 0) + 1 FROM task_events WHERE task_id = $1")
            .bind(task_id)
            .fetch_one(&mut **tx)
            .await?;
        let payload = serde_json::to_string(body).map_err(|e| corrupt("task event", e))?;
        sqlx::query(
            "INSERT INTO task_events (task_id, seq, unix_ms, payload_json, attempt) \
             VALUES ($1, $2, $3, $4, (SELECT attempts FROM tasks WHERE id = $5))",
        )
        .bind(task_id)
        .bind(seq)
        .bind(now)
        .bind(payload)
        .bind(task_id)
        .execute(&mut **tx)
        .await?;
        if Backend::of(tx) == Backend::Postgres {
            // Delivered to every server's listener when this commits
            // (super::database::forward_notifications).
            // (Counted, so that the one column is a number `Any` reads, not void.)
            sqlx::query("SELECT COUNT(*) FROM (SELECT pg_notify($1, $2)) AS n")
                .bind(EVENTS_CHANNEL)
                .bind(task_id)
                .execute(&mut **tx)
                .await?;
        }
        Ok(seq as u64)
    }

    /// What of a worker's event `body` (`field` names it in errors) is
    /// appended to `task`, leased now at its attempt `task.attempts`, in the
    /// transaction `tx` that appends it: `None` for an epoch at or below the
    /// task's last reported one (`tasks.last_epoch`), or a second event of
    /// an episode (`episodes.reported`), both logged; an episode event must
    /// name an episode this attempt stored, and takes its index, success
    /// and live from it.
    pub(super) async fn worker_event(
        tx: &mut Tx<'_>,
        task: &Task,
        field: &'static str,
        body: &EventBody,
    ) -> Result<Option<EventBody>> {
        match body {
            EventBody::Epoch(m) => {
                let last: Option<i64> = sqlx::query_scalar("SELECT last_epoch FROM tasks WHERE id = $1")
                    .bind(&task.id)
                    .fetch_one(&mut **tx)
                    .await?;
                if let Some(last) = last
                    && i64::from(m.epoch) <= last
                {
                    tracing::info!(task = %task.id, attempt = task.attempts, epoch = m.epoch, last,
                        "an epoch at or below the last one reported is not appended again");
                    return Ok(None);
                }
                sqlx::query("UPDATE tasks SET last_epoch = $1 WHERE id = $2")
                    .bind(i64::from(m.epoch))
                    .bind(&task.id)
                    .execute(&mut **tx)
                    .await?;
                Ok(Some(body.clone()))
            }
            EventBody::Episode(r) => {
                if r.episode_id.is_empty() {
                    return Err(StoreError::Invalid {
                        field,
                        message: "episode_id: required, the id UploadEpisode returned".into(),
                    });
                }
                let row = sqlx::query(
                    "SELECT episode_index, attempt, success, live, reported FROM episodes WHERE id = $1 AND task_id = $2",
                )
                .bind(&r.episode_id)
                .bind(&task.id)
                .fetch_optional(&mut **tx)
                .await?;
                let Some(row) = row else {
                    return Err(StoreError::Invalid {
                        field,
                        message: format!(
                            "episode_id: {} is no stored episode of task {}",
                            echo(&r.episode_id),
                            task.id
                        ),
                    });
                };
                let attempt: i64 = row.try_get("attempt")?;
                if attempt != i64::from(task.attempts) {
                    return Err(StoreError::Invalid {
                        field,
                        message: format!(
                            "episode_id: episode {} was stored by attempt {attempt} of task {}, not by this \
                             attempt ({})",
                            echo(&r.episode_id),
                            task.id,
                            task.attempts
                        ),
                    });
                }
                if row.try_get::<i64, _>("reported")? != 0 {
                    tracing::info!(task = %task.id, episode = %r.episode_id,
                        "a second event of the same episode is not appended");
                    return Ok(None);
                }
                sqlx::query("UPDATE episodes SET reported = 1 WHERE id = $1")
                    .bind(&r.episode_id)
                    .execute(&mut **tx)
                    .await?;
                let mut r = r.clone();
                r.index = row.try_get::<Option<i64>, _>("episode_index")?.map(|i| i as u32);
                r.success = row.try_get::<i64, _>("success")? != 0;
                r.live = row.try_get::<i64, _>("live")? != 0;
                Ok(Some(EventBody::Episode(r)))
            }
            _ => Ok(Some(body.clone())),
        }
    }

    /// A task's events with `seq > after_seq`, in order, at most `limit`.
    pub async fn events_after(&self, task_id: &str, after_seq: u64, limit: u32) -> Result<Vec<TaskEvent>> {
        let rows = sqlx::query(
            "SELECT task_id, seq, unix_ms, payload_json, attempt FROM task_events WHERE task_id = $1 AND seq > $2 \
             ORDER BY seq LIMIT $3",
        )
        .bind(task_id)
        .bind(after_seq.min(i64::MAX as u64) as i64)
        .bind(limit as i64)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(event_from_row).collect()
    }

    /// The seq of a task's last event (0 when it has none).
    pub async fn last_event_seq(&self, task_id: &str) -> Result<u64> {
        let seq: Option<i64> = sqlx::query_scalar("SELECT MAX(seq) FROM task_events WHERE task_id = $1")
            .bind(task_id)
            .fetch_one(&self.pool)
            .await?;
        Ok(seq.unwrap_or(0).max(0) as u64)
    }
}
