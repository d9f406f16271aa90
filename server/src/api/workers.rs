//! Worker calls: leases, heartbeats, progress, checkpoints, completion and
//! release of a worker's tasks, the cells it reports, and the workers seen.

use super::{Api, MAX_LEASE_SECONDS};
use crate::error::{ApiError, echo};
use crate::types::{Checkpoint, EpochMetrics, EventBody, Lease, Outcome, Task, TaskKind, WorkerList};

impl Api {
    pub async fn lease(&self, worker: &str, kinds: &[TaskKind], lease_seconds: u32) -> Result<Option<Lease>, ApiError> {
        let secs = match lease_seconds {
            0 => self.default_lease_seconds,
            1..=MAX_LEASE_SECONDS => lease_seconds,
            _ => {
                return Err(ApiError::invalid(
                    "lease_seconds",
                    format!("must be 1 to {MAX_LEASE_SECONDS} (or 0 for the default), got {lease_seconds}"),
                ));
            }
        };
        let lease = self.store.lease(worker, kinds, secs).await?;
        if let Some(l) = &lease {
            tracing::info!(task = %l.task.id, worker, attempt = l.task.attempts, "task leased");
        }
        Ok(lease)
    }

    pub async fn heartbeat(&self, lease_id: &str) -> Result<crate::store::HeartbeatInfo, ApiError> {
        Ok(self.store.heartbeat(lease_id).await?)
    }

    pub async fn report_progress(&self, lease_id: &str, events: &[EventBody]) -> Result<(), ApiError> {
        self.store.report_progress(lease_id, events).await?;
        Ok(())
    }

    /// Stores a checkpoint and (given) its epoch's metrics event, in one
    /// transaction.
    pub async fn upload_checkpoint(
        &self,
        lease_id: &str,
        epoch: u32,
        data: &[u8],
        metrics: Option<&EpochMetrics>,
    ) -> Result<(), ApiError> {
        Ok(self.store.put_checkpoint(lease_id, epoch, data, metrics).await?)
    }

    pub async fn checkpoint(&self, lease_id: &str) -> Result<Option<Checkpoint>, ApiError> {
        Ok(self.store.checkpoint(lease_id).await?)
    }

    pub async fn list_workers(&self) -> Result<WorkerList, ApiError> {
        Ok(WorkerList {
            workers: self.store.list_workers().await?,
        })
    }

    /// Records the cells a worker sees and returns those to HALT now. At
    /// most [`crate::cells::MAX_CELLS_PER_REPORT`] cells; a cell whose id is
    /// not a cell id, whose texts are too long or whose poses are not
    /// finite is left out (logged, naming the field), so one bad cell
    /// never hides the others or their HALTs.
    pub async fn report_cells(
        &self,
        worker: &str,
        cells: Vec<crate::cells::CellSeen>,
    ) -> Result<Vec<String>, ApiError> {
        if worker.is_empty() || worker.len() > 128 {
            return Err(ApiError::invalid(
                "worker_id",
                format!("must be 1 to 128 characters, got {} characters", worker.len()),
            ));
        }
        if cells.len() > crate::cells::MAX_CELLS_PER_REPORT {
            return Err(ApiError::invalid(
                "cells",
                format!("{} cells; at most {}", cells.len(), crate::cells::MAX_CELLS_PER_REPORT),
            ));
        }
        let kept = cells
            .into_iter()
            .enumerate()
            .filter_map(|(i, c)| match check_cell(&c) {
                Ok(()) => Some(c),
                Err((field, why)) => {
                    tracing::warn!(worker = %echo(worker), "a reported cell left out: cells[{i}].{field}: {why}");
                    None
                }
            })
            .collect();
        Ok(self.cells.report(worker, kept, crate::store::now_ms()))
    }

    /// A worker process died: its tasks end their attempts now
    /// ([`crate::Store::release_worker`]).
    pub async fn release_worker(&self, worker: &str, reason: &str) -> Result<Vec<String>, ApiError> {
        let ids = self.store.release_worker(worker, reason).await?;
        tracing::warn!(worker, tasks = ?ids, "worker released by its supervisor: {reason}");
        Ok(ids)
    }

    pub async fn complete(&self, lease_id: &str, outcome: &Outcome) -> Result<Task, ApiError> {
        let t = self.store.complete(lease_id, outcome).await?;
        tracing::info!(task = %t.id, state = ?t.state, "task completed");
        Ok(t)
    }
}

/// What is wrong with a reported cell, if anything: (field, why).
fn check_cell(c: &crate::cells::CellSeen) -> Result<(), (&'static str, String)> {
    let id_ok = !c.cell_id.is_empty()
        && c.cell_id.len() <= 64
        && c.cell_id
            .chars()
            .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-');
    if !id_ok {
        return Err((
            "cell_id",
            format!("not a cell id ([A-Za-z0-9_-], 1 to 64): {}", echo(&c.cell_id)),
        ));
    }
    for (field, v, max) in [
        ("description_json", &c.description_json, 16_384),
        ("status", &c.status, 32),
        ("reason", &c.reason, 1024),
        ("claimed_by", &c.claimed_by, 256),
    ] {
        if v.len() > max {
            return Err((field, format!("is {} bytes; at most {max}", v.len())));
        }
    }
    if !c.object.iter().flatten().all(|v| v.is_finite()) {
        return Err(("object", "must be finite".into()));
    }
    if !c.pusher.iter().flatten().all(|v| v.is_finite()) {
        return Err(("pusher", "must be finite".into()));
    }
    Ok(())
}
