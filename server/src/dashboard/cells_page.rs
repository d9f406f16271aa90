//! The cells page: the lab cells the workers report (description,
//! heartbeat status with its reason, claim), each drawn live (object and
//! pusher, from a server-sent event stream at up to 20 Hz), and a HALT
//! button for an operator. The server has no zenoh link: a cell appears
//! here only while a worker with live episodes sees it.

use super::layout;
use super::svg::Scene;
use super::{Dashboard, Viewer, form};
use crate::auth::Role;
use crate::cells::{CellSeen, SEEN_FOR_MS};
use crate::store::now_ms;
use crate::types::*;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Redirect, Response};
use maud::{Markup, html};
use serde_json::{Value, json};
use std::time::Duration;

/// The workspace of a cell's description (x_min, x_max, y_min, y_max).
fn workspace(c: &CellSeen) -> (f64, f64, f64, f64) {
    let d: Value = serde_json::from_str(&c.description_json).unwrap_or(Value::Null);
    let w = &d["workspace"];
    let g = |k: &str, def: f64| w[k].as_f64().filter(|v| v.is_finite()).unwrap_or(def);
    (g("x_min", -0.3), g("x_max", 0.3), g("y_min", -0.3), g("y_max", 0.3))
}

fn description(c: &CellSeen) -> Value {
    serde_json::from_str(&c.description_json).unwrap_or(Value::Null)
}

/// One cell's live drawing: the workspace, the object's footprint (its
/// registered polygon when the cell names a registered object) and the
/// pusher, placed by the page's script from the event stream.
fn live_drawing(c: &CellSeen, polygon: &[Vec2], pusher_radius: f64) -> Markup {
    let (x0, x1, y0, y1) = workspace(c);
    let scene = Scene::around([(x0, y0), (x1, y1)], 0.01);
    let (u0, v0) = scene.at(x0, y1);
    let (u1, v1) = scene.at(x1, y0);
    let s = scene.len(1.0);
    let body_pts: String = polygon
        .iter()
        .map(|p| format!("{:.1},{:.1}", p.x * s, -p.y * s))
        .collect::<Vec<_>>()
        .join(" ");
    let (ou, ov) = scene.at(0.0, 0.0);
    scene.svg(
        &format!("cell-{}", c.cell_id),
        &format!("cell {} live", c.cell_id),
        html! {
            rect.workspace x=(format!("{u0:.1}")) y=(format!("{v0:.1}")) width=(format!("{:.1}", u1 - u0)) height=(format!("{:.1}", v1 - v0)) {}
            g.live data-cell=(c.cell_id) data-ox=(format!("{ou:.3}")) data-oy=(format!("{ov:.3}")) data-scale=(format!("{s:.3}")) {
                g.live-object transform="translate(-1000 -1000)" {
                    @if polygon.is_empty() { circle r=(format!("{:.1}", 0.03 * s)) {} } @else { polygon points=(body_pts) {} }
                    line x1="0" y1="0" x2=(format!("{:.1}", 0.03 * s)) y2="0" {}
                }
                circle.live-pusher r=(format!("{:.1}", (pusher_radius * s).max(2.0))) cx="-1000" cy="-1000" {}
            }
        },
    )
}

fn status_class(status: &str) -> &'static str {
    match status {
        "READY" => "state-succeeded",
        "MOVING" => "state-running",
        "HALTED" => "state-cancelled",
        "FAULT" => "state-failed",
        _ => "state-queued",
    }
}

async fn cell_cards(d: &Dashboard, viewer: &Viewer) -> Markup {
    let now = now_ms();
    let cells = d.api.cells().list(now);
    let operator_needed = !d.auth.is_open(Role::Operator);
    let mut cards = Vec::new();
    for c in &cells {
        let desc = description(c);
        let object = desc["object"].as_str().unwrap_or("");
        let (polygon, radius) = match d.api.get_object(object, 0).await {
            Ok(o) if !object.is_empty() => (o.polygon, desc["pusher_radius"].as_f64().unwrap_or(o.pusher_radius)),
            Ok(_) => (Vec::new(), desc["pusher_radius"].as_f64().unwrap_or(0.01)),
            Err(_) => (Vec::new(), desc["pusher_radius"].as_f64().unwrap_or(0.01)),
        };
        let note = d.api.cells().halt_note(&c.cell_id, now);
        cards.push(html! {
            article.card.cell data-cell=(c.cell_id) data-described=(!c.description_json.is_empty()) {
                h2 { (c.cell_id) " " span class={"badge " (status_class(&c.status))} data-cell-status=(c.cell_id) { (c.status) } }
                p.reason data-cell-reason=(c.cell_id) { (c.reason) }
                (live_drawing(c, &polygon, radius))
                dl.facts {
                    dt { "Object" } dd data-cell-object=(c.cell_id) { (object) }
                    dt { "Simulated" } dd { @match desc["simulated"].as_bool() { Some(b) => (b), None => "not described yet" } }
                    dt { "Mocap" } dd { (layout::num(desc["mocap_rate_hz"].as_f64().unwrap_or(f64::NAN), 0)) " Hz" }
                    dt { "Max speed" } dd { (layout::num(desc["max_speed"].as_f64().unwrap_or(f64::NAN), 2)) " m/s" }
                    dt { "Claimed by" } dd data-cell-claim=(c.cell_id) { @if c.claimed_by.is_empty() { "nobody" } @else { (c.claimed_by) } }
                    dt { "Seen by" } dd { code { (c.worker_id) } ", heard " (c.heard_ms_ago) " ms before its report" }
                }
                form.inline.halt method="post" action={"/cells/" (c.cell_id) "/halt"} {
                    (layout::csrf_field(&viewer.csrf))
                    @if operator_needed {
                        label { "Operator token " input type="password" name="operator_token" required autocomplete="off"; }
                    }
                    button.danger type="submit" { "HALT" }
                }
                p.muted { small { "Sent through a worker, within about 0.05 s, and re-sent until the cell reports HALTED. Not an emergency stop: use the cell's own." } }
                p.notice data-halt-note=(c.cell_id) hidden[note.is_none()] { (note.unwrap_or_default()) }
            }
        });
    }
    html! {
        @if cells.is_empty() {
            p.notice #no-cells {
                "No cell seen. Cells appear here while a worker that runs live episodes (" code { "switchpush worker --live" }
                " or " code { "serve --live" } ") hears them on zenoh; a cell no worker has reported for "
                (SEEN_FOR_MS / 1000) " s drops off. The server has no zenoh link of its own."
            }
        }
        div.cards { @for c in cards { (c) } }
    }
}

pub async fn list(State(d): State<Dashboard>, viewer: Viewer) -> Response {
    let cards = cell_cards(&d, &viewer).await;
    viewer.page(
        "Cells",
        "/cells",
        html! {
            h1 { "Cells" }
            section #cells data-src="/cells/part" data-live-cells="/cells/events" { (cards) }
        },
    )
}

/// The cards alone, for the page's script to refresh when the set of cells
/// changes.
pub async fn part(State(d): State<Dashboard>, viewer: Viewer) -> Response {
    Html(cell_cards(&d, &viewer).await.into_string()).into_response()
}

/// Every cell's live state as JSON, the `cells` event.
fn snapshot(d: &Dashboard) -> String {
    let now = now_ms();
    let cells: Vec<Value> = d
        .api
        .cells()
        .list(now)
        .iter()
        .map(|c| {
            json!({
                "halt_note": d.api.cells().halt_note(&c.cell_id, now), "heard_ms_ago": c.heard_ms_ago,
                "cell_id": c.cell_id, "described": !c.description_json.is_empty(), "status": c.status, "reason": c.reason, "claimed_by": c.claimed_by,
                "object": c.object, "pusher": c.pusher, "lifted": c.pusher_lifted, "reported_unix_ms": c.reported_unix_ms,
            })
        })
        .collect();
    json!({ "cells": cells, "unix_ms": now_ms() }).to_string()
}

/// Server-sent `cells` events: a snapshot on every report (at most every
/// 40 ms) and at least every second, until the server stops.
pub async fn events(State(d): State<Dashboard>) -> Response {
    let mut sub = d.api.cells().subscribe();
    let mut shutdown = d.shutdown.clone();
    let stream = async_stream(move |tx| async move {
        loop {
            if tx
                .send(Ok(Event::default().event("cells").data(snapshot(&d))))
                .await
                .is_err()
            {
                return;
            }
            tokio::time::sleep(Duration::from_millis(40)).await;
            tokio::select! {
                r = sub.recv() => if matches!(r, Err(tokio::sync::broadcast::error::RecvError::Closed)) { return },
                _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                _ = crate::api::stopped(&mut shutdown) => return,
            }
        }
    });
    Sse::new(stream).keep_alive(KeepAlive::default()).into_response()
}

/// A stream fed by a task through a channel.
fn async_stream<F, Fut>(f: F) -> tokio_stream::wrappers::ReceiverStream<Result<Event, std::convert::Infallible>>
where
    F: FnOnce(tokio::sync::mpsc::Sender<Result<Event, std::convert::Infallible>>) -> Fut,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tokio::spawn(f(tx));
    tokio_stream::wrappers::ReceiverStream::new(rx)
}

pub async fn halt(State(d): State<Dashboard>, viewer: Viewer, Path(id): Path<String>, body: Bytes) -> Response {
    let f = match form(&viewer, &body) {
        Ok(f) => f,
        Err(r) => return r,
    };
    if !d.auth.is_open(Role::Operator) && !d.auth.is_token(Role::Operator, f.get("operator_token").unwrap_or("")) {
        return viewer.error_page(
            "/cells",
            &crate::error::ApiError::new(
                tonic::Code::PermissionDenied,
                "operator_token",
                "a HALT from the dashboard needs an operator token of this server",
            ),
        );
    }
    match d.api.cells().request_halt(&id, now_ms()) {
        Ok(()) => {
            tracing::warn!(cell = %id, "HALT asked from the dashboard");
            Redirect::to("/cells").into_response()
        }
        Err(why) => viewer.error_page("/cells", &crate::error::ApiError::failed_precondition("cell_id", why)),
    }
}
