//! One episode's page: the run drawn (the object's footprint at each
//! round's start and end and its path, the pusher's pushes and, apart,
//! its relocations, each round's chosen push point and MCR, start and
//! goal) beside its metrics and its rounds.

use super::layout;
use super::svg::Scene;
use super::{Dashboard, Viewer};
use crate::types::*;
use axum::extract::{Path, State};
use axum::response::Response;
use maud::{Markup, html};
use serde_json::Value;

fn pose_of(v: &Value) -> Option<Pose> {
    let a = v.as_array()?;
    Some(Pose {
        x: a.first()?.as_f64()?,
        y: a.get(1)?.as_f64()?,
        theta: a.get(2)?.as_f64()?,
    })
}

fn xy_of(v: &Value) -> Option<(f64, f64)> {
    let a = v.as_array()?;
    Some((a.first()?.as_f64()?, a.get(1)?.as_f64()?))
}

/// Where a point of {B} is in {W} at `pose`.
fn place(p: &Vec2, pose: &Pose) -> (f64, f64) {
    let (s, c) = pose.theta.sin_cos();
    (pose.x + c * p.x - s * p.y, pose.y + s * p.x + c * p.y)
}

/// Where the pusher was at the end of the round before `round`.
fn pusher_end(traj: &[TrajectoryPoint], round: usize) -> Option<(f64, f64)> {
    let prev = round.checked_sub(1)?;
    traj.iter()
        .rev()
        .find(|p| p.round as usize == prev)
        .map(|p| (p.pusher.x, p.pusher.y))
}

/// The drawing of a run: `rounds` as the episode recorded them.
pub fn drawing(object: &ObjectVersion, e: &Episode, rounds: &[Value], goal: Option<Pose>) -> Markup {
    let traj = &e.trajectory;
    let start = traj.first().map(|p| p.pose);
    let mut extent: Vec<(f64, f64)> = traj
        .iter()
        .flat_map(|p| [(p.pose.x, p.pose.y), (p.pusher.x, p.pusher.y)])
        .collect();
    extent.extend(goal.iter().map(|g| (g.x, g.y)));
    for r in rounds {
        extent.extend(r["relocation_path"].as_array().into_iter().flatten().filter_map(xy_of));
    }
    let reach = object.polygon.iter().map(|p| p.x.hypot(p.y)).fold(0.0f64, f64::max);
    let scene = Scene::around(extent, 0.6 * reach + 0.01);
    let body = html! {
        @if let Some(g) = goal { (scene.footprint(&object.polygon, &g, "goal")) (scene.pose_marker(&g, "goal")) }
        @for (i, r) in rounds.iter().enumerate() {
            @let rs = pose_of(&r["start"]);
            @let rf = pose_of(&r["finish"]);
            g.round data-round=(i) data-point=(r["point"].as_u64().unwrap_or(0)) data-end=(r["end"].as_str().unwrap_or("")) {
                @if let Some(m) = r.get("mcr").filter(|m| m.is_object()) {
                    @if let (Some(c), Some(ax)) = (xy_of(&m["center"]), xy_of(&m["axis"])) {
                        (scene.ellipse(c, ax, m["a"].as_f64().unwrap_or(0.0), m["b"].as_f64().unwrap_or(0.0), "mcr"))
                    }
                }
                @if let Some(p) = rs { (scene.footprint(&object.polygon, &p, "round-start")) }
                @if let Some(p) = rf { (scene.footprint(&object.polygon, &p, "round-end")) }
                @if let Some(reloc) = r["relocation_path"].as_array().filter(|a| a.len() >= 2) {
                    (scene.path(reloc.iter().filter_map(xy_of), "relocation"))
                } @else if let (Some(from), Some(to)) = (pusher_end(traj, i), traj.iter().find(|p| p.round as usize == i)) {
                    // A lifted pusher's relocation (no path recorded): from
                    // where the last round left it to where this one starts.
                    (scene.path([from, (to.pusher.x, to.pusher.y)], "relocation"))
                }
                (scene.path(traj.iter().filter(|p| p.round as usize == i).map(|p| (p.pusher.x, p.pusher.y)), "push"))
                @if let (Some(p), Some(pp)) = (rs, object.push_points.iter().find(|pp| u64::from(pp.id) == r["point"].as_u64().unwrap_or(0))) {
                    @let (x, y) = place(&pp.position, &p);
                    (scene.disk(x, y, 0.004, "point chosen"))
                    (scene.label(x, y, &format!("{} · {}", i + 1, pp.id), "round-label"))
                }
            }
        }
        (scene.path(traj.iter().map(|p| (p.pose.x, p.pose.y)), "object"))
        @if let Some(s) = start { (scene.footprint(&object.polygon, &s, "start")) (scene.pose_marker(&s, "start")) }
        @if let Some(last) = traj.last() {
            (scene.footprint(&object.polygon, &last.pose, "final"))
            (scene.disk(last.pusher.x, last.pusher.y, object.pusher_radius, "pusher"))
        }
    };
    scene.svg(
        "trajectory",
        &format!(
            "episode {}: {} rounds, {} trajectory points",
            e.id,
            rounds.len(),
            traj.len()
        ),
        body,
    )
}

fn row(label: &str, value: String) -> Markup {
    html! { dt { (label) } dd { (value) } }
}

pub async fn show(State(d): State<Dashboard>, viewer: Viewer, Path(id): Path<String>) -> Response {
    let e = match d.api.get_episode(&id).await {
        Ok(e) => e,
        Err(e) => return viewer.error_page("/tasks", &e),
    };
    let object = match d.api.get_object(&e.object, e.object_version).await {
        Ok(o) => o,
        Err(err) => return viewer.error_page("/tasks", &err),
    };
    let m: Value = serde_json::from_str(&e.metrics_json).unwrap_or(Value::Null);
    let rounds: Vec<Value> = serde_json::from_str(&e.rounds_json).unwrap_or_default();
    // Episodes stored before goals were recorded have none: none is drawn.
    let goal = pose_of(&m["goal"]);
    let f = |k: &str, digits: usize| layout::num(m[k].as_f64().unwrap_or(f64::NAN), digits);
    let solve = &m["mpc_solve_us"];
    let body = html! {
        h1 { "Episode " code { (e.id) } }
        p { "Task " a href={"/tasks/" (e.task_id)} { code { (e.task_id) } } " · " (e.object) " v" (e.object_version)
            @if e.live { " · live on cell " code { (e.cell_id) } } }
        div.split {
            div.drawing {
                (drawing(&object, &e, &rounds, goal))
                p.legend {
                    span.key.start { "start" } span.key.goal { "goal" } span.key.object { "object path" }
                    span.key.push { "pushes" } span.key.relocation { "relocations" } span.key.chosen { "chosen point" } span.key.mcr { "MCR" }
                }
            }
            dl.facts #metrics {
                dt { "Success" } dd #episode-success data-success=(e.success) { @if e.success { "yes" } @else { "no" } }
                (row("End", m["end"].as_str().unwrap_or("").to_string()))
                @if let Some(r) = m["reason"].as_str() { (row("Why", r.to_string())) }
                @if !e.abort_reason.is_empty() { (row("Abort reason", e.abort_reason.clone())) }
                (row("Decisions", f("decisions", 0)))
                (row("Switches", f("switches", 0)))
                (row("Path length (m)", f("path_length", 3)))
                (row("Angle path (rad)", f("angle_path", 3)))
                (row("Pusher travel (m)", f("pusher_travel", 3)))
                (row("Sim time (s)", f("sim_time_s", 2)))
                (row("Wall time (s)", f("wall_time_s", 3)))
                (row("Control steps", f("control_steps", 0)))
                (row("MPC solve (µs)", format!("median {}, max {}, {} solves",
                    layout::num(solve["median"].as_f64().unwrap_or(f64::NAN), 0),
                    layout::num(solve["max"].as_f64().unwrap_or(f64::NAN), 0),
                    solve["count"].as_u64().unwrap_or(0))))
                @if let Some(err) = m["final_error"].as_array() {
                    (row("Final error", format!("{} mm, {}°",
                        layout::num(err.first().and_then(Value::as_f64).unwrap_or(f64::NAN) * 1e3, 1),
                        layout::num(err.get(1).and_then(Value::as_f64).unwrap_or(f64::NAN).to_degrees(), 2))))
                }
                (row("Attempt", e.attempt.to_string()))
            }
        }
        h2 { "Rounds" }
        table.rounds {
            thead { tr { th { "#" } th { "Point" } th { "Steps" } th { "End" } th { "Relocation (m)" } th { "Push (m)" } } }
            tbody {
                @for (i, r) in rounds.iter().enumerate() {
                    tr {
                        td.num { (i + 1) }
                        td.num { (r["point"].as_u64().unwrap_or(0)) }
                        td.num { (r["steps"].as_u64().unwrap_or(0)) }
                        td { (r["end"].as_str().unwrap_or("")) }
                        td.num { (layout::num(r["relocation_distance"].as_f64().unwrap_or(f64::NAN), 3)) }
                        td.num { (layout::num(r["push_distance"].as_f64().unwrap_or(f64::NAN), 3)) }
                    }
                }
            }
        }
    };
    viewer.page(&format!("Episode {}", e.id), "/tasks", body)
}
