//! The overview: workers (what each runs, when last seen), the queue by
//! state and kind, recent tasks, the production model of each object and
//! the cells the workers see.

use super::layout::{self, kind_name, state_badge};
use super::tasks::task_table;
use super::{Dashboard, Viewer};
use crate::store::now_ms;
use crate::types::*;
use axum::extract::State;
use axum::response::Response;
use maud::html;

pub async fn overview(State(d): State<Dashboard>, viewer: Viewer) -> Response {
    let now = now_ms();
    let loaded = async {
        let workers = d.api.list_workers().await?.workers;
        let counts = d
            .api
            .store()
            .task_counts()
            .await
            .map_err(crate::error::ApiError::from)?;
        let recent = d
            .api
            .list_tasks(&ListTasks {
                state: TaskState::Unspecified,
                kind: TaskKind::Unspecified,
                page_size: 10,
                page_token: String::new(),
            })
            .await?
            .tasks;
        let models = d.api.list_models("").await?.models;
        let objects = d.api.list_objects().await?.objects;
        Ok::<_, crate::error::ApiError>((workers, counts, recent, models, objects))
    };
    let (workers, counts, recent, models, objects) = match loaded.await {
        Ok(x) => x,
        Err(e) => return viewer.error_page("/", &e),
    };
    let cells = d.api.cells().list(now);
    let count = |s: TaskState, k: TaskKind| {
        counts
            .iter()
            .filter(|(cs, ck, _)| *cs == s && *ck == k)
            .map(|c| c.2)
            .sum::<u64>()
    };
    // Active workers first; a worker not seen for 10 minutes is dimmed.
    let mut workers = workers;
    workers.sort_by_key(|w| (w.active_tasks.is_empty(), -w.last_seen_unix_ms));
    let body = html! {
        h1 { "Overview" }
        div.grid {
            section #queue {
                h2 { "Queue" }
                table.queue {
                    thead { tr { th { "State" } @for k in TaskKind::ALL { th { (kind_name(k)) } } } }
                    tbody {
                        @for s in TaskState::ALL {
                            tr data-state=(s.as_db()) {
                                th { a href={"/tasks?state=" (s.as_db())} { (state_badge(s)) } }
                                @for k in TaskKind::ALL {
                                    td.num data-kind=(kind_name(k)) { (count(s, k)) }
                                }
                            }
                        }
                    }
                }
            }
            section #workers {
                h2 { "Workers" }
                table {
                    thead { tr { th { "Worker" } th { "Last seen" } th { "Running" } } }
                    tbody {
                        @for w in workers.iter().take(50) {
                            tr class=[(now - w.last_seen_unix_ms > 600_000).then_some("stale")] {
                                td { code { (w.id) } }
                                td { (layout::ago(w.last_seen_unix_ms, now)) }
                                td { @for t in &w.active_tasks { a href={"/tasks/" (t)} { code { (t) } } " " } @if w.active_tasks.is_empty() { "idle" } }
                            }
                        }
                        @if workers.is_empty() { tr { td colspan="3" { "No worker has leased yet." } } }
                    }
                }
            }
            section #production {
                h2 { "Production models" }
                table {
                    thead { tr { th { "Object" } th { "Model" } } }
                    tbody {
                        @for o in &objects {
                            @let prod = models.iter().find(|m| m.object == o.name && m.aliases.iter().any(|a| a == "production"));
                            tr {
                                td { a href={"/objects/" (o.name)} { (o.name) } }
                                td { @if let Some(m) = prod { a href={"/models/" (m.id)} { code { (m.id) } } } @else { span.muted { "none" } } }
                            }
                        }
                    }
                }
            }
            section #cells-seen {
                h2 { "Cells" }
                @if cells.is_empty() { p.muted { "No worker reports a cell." } }
                ul { @for c in &cells { li { a href="/cells" { (c.cell_id) } " " (c.status) } } }
            }
        }
        section #recent {
            h2 { "Recent tasks" }
            (task_table(&recent))
            p { a href="/tasks" { "All tasks" } " · " a.button href="/tasks/new" { "Submit a task" } }
        }
    };
    viewer.page("Overview", "/", body)
}
