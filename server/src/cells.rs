//! The lab cells the workers see: what each worker last reported of each
//! cell (`WorkerService.ReportCells`), kept in memory (a cell's state is
//! live, not history), and the HALTs operators asked for on the dashboard.
//! A HALT is handed to every report of the cell until a report shows the
//! cell HALTED (a lost answer or a failed publish is made good by the next
//! report) or [`HALT_EXPIRES_MS`] pass. The server itself has no zenoh
//! link.

use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};
use tokio::sync::broadcast;

/// Most cells one report may carry.
pub const MAX_CELLS_PER_REPORT: usize = 256;
/// A cell no worker has reported for this long is shown as not seen.
pub const SEEN_FOR_MS: i64 = 5_000;
/// A HALT that has not halted its cell within this long is dropped (and
/// says so): an old HALT never fires in a later episode.
pub const HALT_EXPIRES_MS: i64 = 10_000;
/// Most workers whose reports are kept.
pub const MAX_WORKERS: usize = 1024;

/// One cell as a worker last reported it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CellSeen {
    pub cell_id: String,
    /// The worker that reported it.
    pub worker_id: String,
    /// When the server received the report (Unix ms).
    pub reported_unix_ms: i64,
    pub description_json: String,
    /// READY, MOVING, HALTED, FAULT or UNKNOWN.
    pub status: String,
    pub reason: String,
    /// How long before the report the worker last heard the cell (ms).
    pub heard_ms_ago: u32,
    pub claimed_by: String,
    /// The object's pose (x, y, θ) and the pusher's position, when known.
    pub object: Option<[f64; 3]>,
    pub pusher: Option<[f64; 2]>,
    pub pusher_lifted: bool,
}

/// A HALT asked for on the dashboard and not yet handed to a worker.
#[derive(Debug, Clone)]
struct PendingHalt {
    asked_unix_ms: i64,
    /// A worker has been handed it (and publishes it on every report until
    /// the cell shows HALTED).
    handed: bool,
}

#[derive(Debug, Default)]
struct Inner {
    /// By cell, then by worker: several workers may see one cell.
    seen: BTreeMap<String, BTreeMap<String, CellSeen>>,
    halts: HashMap<String, PendingHalt>,
    /// The last outcome of a HALT per cell, for the page: (Unix ms, text).
    halt_notes: HashMap<String, (i64, String)>,
}

/// The registry (cheap to clone; shared by the gRPC service and the
/// dashboard). Every change is announced on [`Cells::subscribe`].
#[derive(Debug, Clone)]
pub struct Cells {
    inner: Arc<Mutex<Inner>>,
    changed: broadcast::Sender<()>,
}

impl Default for Cells {
    fn default() -> Self {
        Cells {
            inner: Arc::default(),
            changed: broadcast::channel(16).0,
        }
    }
}

impl Cells {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Records a worker's report at `now` (its cells replace what it
    /// reported before) and returns the cells of it to HALT now.
    pub fn report(&self, worker_id: &str, cells: Vec<CellSeen>, now: i64) -> Vec<String> {
        let mut halt = Vec::new();
        {
            let mut g = self.lock();
            for per_worker in g.seen.values_mut() {
                per_worker.remove(worker_id);
                per_worker.retain(|_, c| now - c.reported_unix_ms <= SEEN_FOR_MS);
            }
            g.seen.retain(|_, w| !w.is_empty());
            let workers: std::collections::BTreeSet<&String> = g.seen.values().flat_map(|w| w.keys()).collect();
            if workers.len() >= MAX_WORKERS {
                return halt;
            }
            expire_halts(&mut g, now);
            for c in cells {
                let id = c.cell_id.clone();
                if let Some(h) = g.halts.get_mut(&id) {
                    if h.handed && c.status == "HALTED" {
                        g.halts.remove(&id);
                        g.halt_notes.insert(
                            id.clone(),
                            (now, format!("halted: worker {worker_id} reports it HALTED")),
                        );
                    } else {
                        h.handed = true;
                        g.halt_notes.insert(
                            id.clone(),
                            (
                                now,
                                format!("HALT sent by worker {worker_id}; waiting for the cell to report HALTED"),
                            ),
                        );
                        halt.push(id.clone());
                    }
                }
                g.seen.entry(id).or_default().insert(worker_id.to_string(), c);
            }
        }
        let _ = self.changed.send(());
        halt
    }

    /// Every cell some worker reported within [`SEEN_FOR_MS`] of `now`:
    /// the freshest report of each.
    pub fn list(&self, now: i64) -> Vec<CellSeen> {
        let g = self.lock();
        g.seen
            .values()
            .filter_map(|w| w.values().max_by_key(|c| c.reported_unix_ms))
            .filter(|c| now - c.reported_unix_ms <= SEEN_FOR_MS)
            .cloned()
            .collect()
    }

    /// Asks for a HALT of `cell_id`: handed to the next worker that reports
    /// it. Fails when no worker has reported the cell lately.
    pub fn request_halt(&self, cell_id: &str, now: i64) -> Result<(), String> {
        {
            let mut g = self.lock();
            let seen = g
                .seen
                .get(cell_id)
                .and_then(|w| w.values().map(|c| c.reported_unix_ms).max())
                .is_some_and(|t| now - t <= SEEN_FOR_MS);
            if !seen {
                return Err(format!(
                    "no worker has reported cell {cell_id} in the last {} s, so none can send it a HALT; \
                     halt it at the cell",
                    SEEN_FOR_MS / 1000
                ));
            }
            g.halts.insert(
                cell_id.to_string(),
                PendingHalt {
                    asked_unix_ms: now,
                    handed: false,
                },
            );
            g.halt_notes
                .insert(cell_id.to_string(), (now, "HALT asked; waiting for a worker".into()));
        }
        let _ = self.changed.send(());
        Ok(())
    }

    /// What became of the last HALT asked for `cell_id`.
    pub fn halt_note(&self, cell_id: &str, now: i64) -> Option<String> {
        let mut g = self.lock();
        expire_halts(&mut g, now);
        g.halt_notes.get(cell_id).map(|(_, s)| s.clone())
    }

    /// Announces every change (a report, a HALT asked).
    pub fn subscribe(&self) -> broadcast::Receiver<()> {
        self.changed.subscribe()
    }
}

/// Drops the HALTs older than [`HALT_EXPIRES_MS`], noting why.
fn expire_halts(g: &mut Inner, now: i64) {
    let expired: Vec<String> = g
        .halts
        .iter()
        .filter(|(_, h)| now - h.asked_unix_ms > HALT_EXPIRES_MS)
        .map(|(id, _)| id.clone())
        .collect();
    for id in expired {
        let handed = g.halts.remove(&id).is_some_and(|h| h.handed);
        let why = if handed {
            "HALT sent, but the cell did not report HALTED within 10 s: check the cell"
        } else {
            "HALT not delivered: no worker reported the cell within 10 s"
        };
        g.halt_notes.insert(id, (now, why.into()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seen(id: &str, worker: &str, at: i64) -> CellSeen {
        CellSeen {
            cell_id: id.into(),
            worker_id: worker.into(),
            reported_unix_ms: at,
            description_json: String::new(),
            status: "READY".into(),
            reason: String::new(),
            heard_ms_ago: 0,
            claimed_by: String::new(),
            object: None,
            pusher: None,
            pusher_lifted: false,
        }
    }

    #[test]
    fn a_halt_is_handed_on_until_the_cell_reports_halted() {
        let cells = Cells::default();
        assert!(cells.request_halt("c1", 0).is_err(), "nobody sees c1");
        cells.report("w1", vec![seen("c1", "w1", 1_000)], 1_000);
        cells.request_halt("c1", 1_100).unwrap();
        assert_eq!(
            cells.report("w2", vec![seen("c2", "w2", 1_200)], 1_200),
            Vec::<String>::new()
        );
        assert_eq!(cells.report("w1", vec![seen("c1", "w1", 1_300)], 1_300), vec!["c1"]);
        // Not halted yet (a lost answer, a failed publish): handed again.
        assert_eq!(cells.report("w1", vec![seen("c1", "w1", 1_400)], 1_400), vec!["c1"]);
        assert!(cells.halt_note("c1", 1_400).unwrap().contains("waiting"));
        let mut halted = seen("c1", "w1", 1_500);
        halted.status = "HALTED".into();
        assert!(cells.report("w1", vec![halted.clone()], 1_500).is_empty());
        assert!(cells.halt_note("c1", 1_500).unwrap().starts_with("halted"));
        assert!(cells.report("w1", vec![halted], 1_600).is_empty());
    }

    #[test]
    fn a_report_replaces_the_workers_last_and_stale_cells_drop_out() {
        let cells = Cells::default();
        cells.report("w1", vec![seen("c1", "w1", 0), seen("c2", "w1", 0)], 0);
        cells.report("w1", vec![seen("c2", "w1", 100)], 100);
        let ids: Vec<String> = cells.list(100).into_iter().map(|c| c.cell_id).collect();
        assert_eq!(ids, ["c2"]);
        assert!(cells.list(100 + SEEN_FOR_MS + 1).is_empty());
    }

    #[test]
    fn an_old_halt_never_fires_later() {
        let cells = Cells::default();
        cells.report("w1", vec![seen("c1", "w1", 0)], 0);
        cells.request_halt("c1", 10).unwrap();
        // Nobody renders the page; the worker comes back long after.
        assert!(cells.report("w1", vec![seen("c1", "w1", 20_000)], 20_000).is_empty());
        let note = cells.halt_note("c1", 20_000).unwrap();
        assert!(note.contains("not delivered"), "{note}");
    }

    #[test]
    fn reports_of_too_many_workers_are_not_kept() {
        let cells = Cells::default();
        for w in 0..MAX_WORKERS {
            cells.report(&format!("w{w}"), vec![seen(&format!("c{w}"), "x", 0)], 0);
        }
        cells.report("one-more", vec![seen("extra", "one-more", 0)], 0);
        assert_eq!(cells.list(0).len(), MAX_WORKERS);
        // Once the others have gone quiet, a new worker is kept again.
        cells.report(
            "one-more",
            vec![seen("extra", "one-more", SEEN_FOR_MS + 1)],
            SEEN_FOR_MS + 1,
        );
        assert_eq!(cells.list(SEEN_FOR_MS + 1).len(), 1);
    }
}
