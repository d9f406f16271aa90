//! The service layer: every call of the API, validated, over the
//! [`Store`]. The gRPC services ([`crate::grpc`]) and the REST handlers
//! ([`crate::rest`]) both call these methods, so the same read returns the
//! same data through either.
//!
//! One file per resource, each with its own `impl Api`: `objects`,
//! `models`, `plan`, `tasks`, `episodes` and `workers` (the worker role's
//! calls and the cells it reports).

use crate::store::{Store, StoredObject};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use switchpush_core::Object;
use switchpush_core::learn::{QPolicy, TrainConfig};
use tokio::sync::watch;

mod episodes;
mod models;
mod objects;
mod plan;
mod tasks;
mod workers;

/// Lease lengths accepted from workers.
pub const MAX_LEASE_SECONDS: u32 = 600;
/// Most episodes an evaluation may ask for (as a training task's final
/// evaluation: [`TrainConfig::MAX_EVAL_EPISODES`]).
pub const MAX_EPISODES: u32 = TrainConfig::MAX_EVAL_EPISODES as u32;
/// Most epochs a training task may ask for.
pub const MAX_EPOCHS: u32 = TrainConfig::MAX_EPOCHS as u32;

/// Built objects by (name, version): versions are immutable.
type ObjectCache = Arc<Mutex<HashMap<(String, u32), Arc<(StoredObject, Object)>>>>;

/// The shared service layer. Cheap to clone.
#[derive(Clone)]
pub struct Api {
    store: Store,
    default_lease_seconds: u32,
    objects: ObjectCache,
    policies: Arc<Mutex<HashMap<String, Arc<QPolicy>>>>,
    cells: crate::cells::Cells,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Resolves once the shutdown flag is true (or its sender is gone).
pub(crate) async fn stopped(rx: &mut watch::Receiver<bool>) {
    let _ = rx.wait_for(|s| *s).await;
}

impl Api {
    pub fn new(store: Store, default_lease_seconds: u32) -> Api {
        Api {
            store,
            default_lease_seconds,
            objects: Default::default(),
            policies: Default::default(),
            cells: Default::default(),
        }
    }

    pub fn store(&self) -> &Store {
        &self.store
    }

    /// The lab cells the workers report.
    pub fn cells(&self) -> &crate::cells::Cells {
        &self.cells
    }
}
