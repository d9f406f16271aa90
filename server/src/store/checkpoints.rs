//! Training checkpoints: the last one of a task, replaced on each upload,
//! written and read only through a lease that holds the task, with the
//! epoch's metrics event appended in the same transaction.

use super::{MAX_BLOB_BYTES, Result, Store, StoreError, now_ms};
use crate::types::*;
use sqlx::Row;

impl Store {
    /// Stores a training checkpoint of the lease's task (replacing any) and,
    /// given the epoch's `metrics` (whose epoch must be `epoch`), appends
    /// them as the task's epoch event in the same transaction, unless the
    /// task already reported that epoch or a later one (a re-leased task
    /// repeating it; [`Store::worker_event`]).
    pub async fn put_checkpoint(
        &self,
        lease_id: &str,
        epoch: u32,
        data: &[u8],
        metrics: Option<&EpochMetrics>,
    ) -> Result<()> {
        if let Some(m) = metrics
            && m.epoch != epoch
        {
            return Err(StoreError::Invalid {
                field: "metrics.epoch",
                message: format!("must be the checkpoint's epoch {epoch}, got {}", m.epoch),
            });
        }
        if data.len() > MAX_BLOB_BYTES {
            return Err(StoreError::Invalid {
                field: "data",
                message: format!("{} bytes is more than the {MAX_BLOB_BYTES} allowed", data.len()),
            });
        }
        let (_g, mut tx) = self.begin().await?;
        let (task, _) = Self::active_lease(&mut tx, lease_id).await?;
        sqlx::query(
            "INSERT INTO checkpoints (task_id, epoch, data, updated_ms) VALUES (?, ?, ?, ?) ON CONFLICT (task_id) \
             DO UPDATE SET epoch = excluded.epoch, data = excluded.data, updated_ms = excluded.updated_ms",
        )
        .bind(&task.id)
        .bind(epoch as i64)
        .bind(data)
        .bind(now_ms())
        .execute(&mut *tx)
        .await?;
        let mut appended = false;
        if let Some(m) = metrics
            && let Some(body) = Self::worker_event(&mut tx, &task, "metrics", &EventBody::Epoch(*m)).await?
        {
            self.append_event(&mut tx, &task.id, now_ms(), &body).await?;
            appended = true;
        }
        tx.commit().await?;
        if appended {
            self.notify(&task.id);
        }
        Ok(())
    }

    /// The last checkpoint of the lease's task.
    pub async fn checkpoint(&self, lease_id: &str) -> Result<Option<Checkpoint>> {
        let task = self.lease_task(lease_id).await?;
        let row = sqlx::query("SELECT epoch, data FROM checkpoints WHERE task_id = ?")
            .bind(&task.id)
            .fetch_optional(&self.pool)
            .await?;
        row.map(|r| {
            Ok(Checkpoint {
                epoch: r.try_get::<i64, _>("epoch")? as u32,
                data: r.try_get("data")?,
            })
        })
        .transpose()
    }
}
