//! Workers: each slot that leases or heartbeats is recorded with when it
//! was first and last seen, and listed with the tasks it holds.

use super::{Result, Store, Tx};
use crate::types::*;
use sqlx::Row;

impl Store {
    pub(super) async fn touch_worker(tx: &mut Tx<'_>, worker: &str, now: i64) -> Result<()> {
        sqlx::query(
            "INSERT INTO workers (id, first_seen_ms, last_seen_ms) VALUES ($1, $2, $3) \
             ON CONFLICT (id) DO UPDATE SET last_seen_ms = excluded.last_seen_ms",
        )
        .bind(worker)
        .bind(now)
        .bind(now)
        .execute(&mut **tx)
        .await?;
        Ok(())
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
