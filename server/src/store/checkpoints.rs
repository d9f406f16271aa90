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
        // The file of the checkpoint this replaces (only with a blob directory).
        let old: Option<String> = match self.blobs {
            Some(_) => {
                sqlx::query_scalar("SELECT sha256 FROM checkpoints WHERE task_id = $1")
                    .bind(&task.id)
                    .fetch_optional(&mut *tx)
                    .await?
            }
            None => None,
        };
        let external = self.put_blob(data).await?;
        let (stored, sha): (&[u8], String) = match &external {
            Some(sha) => (&[], sha.clone()),
            None => (data, String::new()),
        };
        sqlx::query(
            "INSERT INTO checkpoints (task_id, epoch, data, updated_ms, sha256, size_bytes) \
             VALUES ($1, $2, $3, $4, $5, $6) ON CONFLICT (task_id) DO UPDATE SET epoch = excluded.epoch, \
             data = excluded.data, updated_ms = excluded.updated_ms, sha256 = excluded.sha256, \
             size_bytes = excluded.size_bytes",
        )
        .bind(&task.id)
        .bind(epoch as i64)
        .bind(stored)
        .bind(now_ms())
        .bind(&sha)
        .bind(data.len() as i64)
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
        // The checkpoint this one replaced, if it was a file no row names now.
        if let Some(old) = old.filter(|o| !o.is_empty() && *o != sha) {
            self.drop_blob_if_unused(&old).await?;
        }
        Ok(())
    }

    /// The last checkpoint of the lease's task.
    pub async fn checkpoint(&self, lease_id: &str) -> Result<Option<Checkpoint>> {
        let task = self.lease_task(lease_id).await?;
        let row = sqlx::query("SELECT epoch, data, sha256, size_bytes FROM checkpoints WHERE task_id = $1")
            .bind(&task.id)
            .fetch_optional(&self.pool)
            .await?;
        let Some(r) = row else { return Ok(None) };
        let epoch = r.try_get::<i64, _>("epoch")? as u32;
        let data: Vec<u8> = r.try_get("data")?;
        let sha: String = r.try_get("sha256")?;
        let data = if data.is_empty() && !sha.is_empty() {
            let size = r.try_get::<i64, _>("size_bytes")?.max(0) as u64;
            self.get_blob(&format!("task {}'s checkpoint", task.id), &sha, size)
                .await?
        } else {
            data
        };
        Ok(Some(Checkpoint { epoch, data }))
    }
}
