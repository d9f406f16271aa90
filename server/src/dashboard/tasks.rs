//! Task pages: the list (filtered by state and kind, paginated), the
//! submit form (train / evaluate / live episode, the CLI's options, the
//! API's field-named errors beside the field), a task's page (its
//! summary, training curves and episodes, refreshed live from its event
//! stream) and cancel.

use super::layout::{self, kind_name, state_badge, state_name};
use super::svg::{Series, chart};
use super::{Dashboard, PageQuery, Viewer, form};
use crate::api::Api;
use crate::error::ApiError;
use crate::types::*;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::HeaderMap;
use axum::response::{Html, IntoResponse, Redirect, Response};
use maud::{Markup, html};
use serde_json::{Map, Value};

/// The object a task works on.
pub fn task_object(t: &Task) -> String {
    if let Some(s) = &t.train {
        s.object.clone()
    } else if let Some(s) = &t.evaluate {
        s.object.clone()
    } else if let Some(s) = &t.live_episode {
        format!("{} on {}", s.object, s.cell_id)
    } else {
        String::new()
    }
}

/// A table of tasks (the list and the overview's recent ones).
pub fn task_table(tasks: &[Task]) -> Markup {
    html! {
        table.tasks {
            thead { tr { th { "Task" } th { "Kind" } th { "State" } th { "Object" } th { "Attempts" } th { "Worker" } th { "Updated" } } }
            tbody {
                @for t in tasks {
                    tr data-task=(t.id) {
                        td { a href={"/tasks/" (t.id)} { code { (t.id) } } }
                        td { (kind_name(t.kind)) }
                        td { (state_badge(t.state)) }
                        td { (task_object(t)) }
                        td.num { (t.attempts) }
                        td { code { (t.worker_id) } }
                        td { (layout::time(t.updated_unix_ms)) }
                    }
                }
                @if tasks.is_empty() { tr { td colspan="7" { "No tasks." } } }
            }
        }
    }
}

pub async fn list(State(d): State<Dashboard>, viewer: Viewer, axum::extract::Query(q): PageQuery) -> Response {
    let get = |k: &str| q.get(k).map(String::as_str).unwrap_or("");
    let req = ListTasks {
        state: match TaskState::parse(get("state")) {
            Some(s) => s,
            None => return viewer.error_page("/tasks", &ApiError::invalid("state", "unknown task state")),
        },
        kind: match TaskKind::parse(get("kind")) {
            Some(k) => k,
            None => return viewer.error_page("/tasks", &ApiError::invalid("kind", "unknown task kind")),
        },
        page_size: 25,
        page_token: get("page_token").to_string(),
    };
    let page = match d.api.list_tasks(&req).await {
        Ok(p) => p,
        Err(e) => return viewer.error_page("/tasks", &e),
    };
    let next = (!page.next_page_token.is_empty()).then(|| {
        let mut s = form_urlencoded::Serializer::new(String::new());
        if req.state != TaskState::Unspecified {
            s.append_pair("state", state_name(req.state));
        }
        if req.kind != TaskKind::Unspecified {
            s.append_pair("kind", kind_name(req.kind));
        }
        s.append_pair("page_token", &page.next_page_token);
        format!("/tasks?{}", s.finish())
    });
    viewer.page(
        "Tasks",
        "/tasks",
        html! {
            h1 { "Tasks" }
            p { a.button href="/tasks/new" { "Submit a task" } }
            form.filters method="get" action="/tasks" {
                label { "State " select name="state" {
                    option value="" { "any" }
                    @for s in TaskState::ALL { option value=(state_name(s)) selected[req.state == s] { (state_name(s)) } }
                } }
                label { "Kind " select name="kind" {
                    option value="" { "any" }
                    @for k in TaskKind::ALL { option value=(kind_name(k)) selected[req.kind == k] { (kind_name(k)) } }
                } }
                button type="submit" { "Filter" }
            }
            (task_table(&page.tasks))
            @if let Some(n) = next { p { a href=(n) rel="next" { "Older tasks →" } } }
        },
    )
}

// ----- the submit form -----

/// How a form field becomes JSON.
#[derive(Clone, Copy)]
enum Kind {
    Text,
    /// A non-negative integer.
    Int,
    /// A number.
    Num,
    /// One of (value, label).
    Choice(&'static [(&'static str, &'static str)]),
    /// A multi-line text (a JSON document kept as a string).
    Area,
    /// An object name, from the registered objects.
    Object,
}

/// A form field: its JSON path in the SubmitTask body (`train.epochs`),
/// label, kind and a hint.
struct Field {
    path: &'static str,
    label: &'static str,
    kind: Kind,
    hint: &'static str,
}

const METHODS: &[(&str, &str)] = &[
    ("", "default (SP-MPC)"),
    ("sp_mpc", "SP-MPC"),
    ("sp_pp", "SP-PP"),
    ("ddpg_her", "DDPG-HER (baseline)"),
];
const SELECTORS: &[(&str, &str)] = &[("", "greedy"), ("greedy", "greedy"), ("random", "random")];

const fn f(path: &'static str, label: &'static str, kind: Kind, hint: &'static str) -> Field {
    Field {
        path,
        label,
        kind,
        hint,
    }
}

/// The fields of each kind: `switchpush tasks submit`'s options.
fn fields(kind: TaskKind) -> &'static [Field] {
    const TRAIN: &[Field] = &[
        f("train.object", "Object", Kind::Object, ""),
        f(
            "train.object_version",
            "Object version",
            Kind::Int,
            "0 or empty: the latest",
        ),
        f("train.method", "Method", Kind::Choice(METHODS), ""),
        f("train.seed", "Seed", Kind::Int, "0 when empty"),
        f(
            "train.epochs",
            "Epochs",
            Kind::Int,
            "empty or 0: until the targets are met (capped)",
        ),
        f(
            "train.parent_model",
            "Continue from model",
            Kind::Text,
            "a model id or alias (optional)",
        ),
        f(
            "train.config_json",
            "Configuration (JSON)",
            Kind::Area,
            "TrainConfig's keys (DDPG-HER: DdpgConfig's), as --config; empty: the defaults (Adam 1e-3, 64-64); {\"preset\": \"paper\"}: the paper's",
        ),
    ];
    const EVALUATE: &[Field] = &[
        f("evaluate.object", "Object", Kind::Object, ""),
        f(
            "evaluate.object_version",
            "Object version",
            Kind::Int,
            "0 or empty: the latest",
        ),
        f(
            "evaluate.model",
            "Model",
            Kind::Text,
            "a model id or alias; empty: a selector",
        ),
        f(
            "evaluate.selector",
            "Selector (without a model)",
            Kind::Choice(SELECTORS),
            "",
        ),
        f("evaluate.method", "Method", Kind::Choice(METHODS), ""),
        f("evaluate.episodes", "Episodes", Kind::Int, "empty: 120, the paper's"),
        f("evaluate.seed", "Seed", Kind::Int, "0 when empty"),
        f(
            "evaluate.goal_position_tolerance",
            "Position tolerance (m)",
            Kind::Num,
            "empty: 0.015",
        ),
        f(
            "evaluate.goal_angle_tolerance",
            "Angle tolerance (rad)",
            Kind::Num,
            "empty: 0.0436 (2.5°)",
        ),
    ];
    const LIVE: &[Field] = &[
        f("live_episode.cell_id", "Cell", Kind::Text, "a cell id (see Cells)"),
        f("live_episode.object", "Object", Kind::Object, ""),
        f(
            "live_episode.object_version",
            "Object version",
            Kind::Int,
            "0 or empty: the latest",
        ),
        f("live_episode.goal.x", "Goal x (m)", Kind::Num, ""),
        f("live_episode.goal.y", "Goal y (m)", Kind::Num, ""),
        f("live_episode.goal.theta", "Goal θ (rad)", Kind::Num, ""),
        f(
            "live_episode.model",
            "Model",
            Kind::Text,
            "a model id or alias; empty: greedy",
        ),
        f(
            "live_episode.goal_position_tolerance",
            "Position tolerance (m)",
            Kind::Num,
            "empty: 0.015",
        ),
        f(
            "live_episode.goal_angle_tolerance",
            "Angle tolerance (rad)",
            Kind::Num,
            "empty: 0.0436 (2.5°)",
        ),
    ];
    match kind {
        TaskKind::Evaluate => EVALUATE,
        TaskKind::LiveEpisode => LIVE,
        _ => TRAIN,
    }
}

fn path_id(path: &str) -> String {
    format!("f-{}", path.replace('.', "-"))
}

/// The SubmitTask body a form's fields make: each non-empty field at its
/// path; numbers as JSON numbers (a value that is not one is kept as text,
/// so the API's parser names the field and says what it expected).
fn body_of(kind: TaskKind, values: &super::Fields) -> Value {
    let mut root = Map::new();
    root.insert(kind_name(kind).into(), Value::Object(Map::new()));
    for field in fields(kind) {
        let Some(v) = values.get(field.path).map(str::trim).filter(|v| !v.is_empty()) else {
            continue;
        };
        let value = match field.kind {
            Kind::Int => v
                .parse::<u64>()
                .map(Value::from)
                .unwrap_or_else(|_| Value::String(v.into())),
            Kind::Num => v
                .parse::<f64>()
                .ok()
                .and_then(serde_json::Number::from_f64)
                .map(Value::Number)
                .unwrap_or_else(|| Value::String(v.into())),
            _ => Value::String(v.into()),
        };
        let mut at = &mut root;
        let mut parts = field.path.split('.').peekable();
        while let Some(p) = parts.next() {
            if parts.peek().is_none() {
                at.insert(p.into(), value);
                break;
            }
            let next = at.entry(p).or_insert_with(|| Value::Object(Map::new()));
            match next {
                Value::Object(m) => at = m,
                _ => break,
            }
        }
    }
    Value::Object(root)
}

/// The form field an error belongs to: the field whose path is the
/// longest prefix of the error's (`train.config_json.gamma` →
/// `train.config_json`; `live_episode.goal` → the goal's x).
fn field_of_error(kind: TaskKind, error_field: &str) -> Option<&'static str> {
    let fs = fields(kind);
    fs.iter()
        .filter(|f| {
            error_field == f.path
                || error_field.starts_with(&format!("{}.", f.path))
                || error_field.starts_with(&format!("{}[", f.path))
        })
        .max_by_key(|f| f.path.len())
        .or_else(|| fs.iter().find(|f| f.path.starts_with(&format!("{error_field}."))))
        .map(|f| f.path)
}

async fn form_page(
    d: &Dashboard,
    viewer: &Viewer,
    kind: TaskKind,
    values: Option<&super::Fields>,
    error: Option<&ApiError>,
) -> Response {
    let objects = d.api.list_objects().await.map(|l| l.objects).unwrap_or_default();
    let models = d.api.list_models("").await.map(|l| l.models).unwrap_or_default();
    let at = error.and_then(|e| field_of_error(kind, &e.field));
    let body = html! {
        h1 { "Submit a task" }
        nav.tabs {
            @for k in TaskKind::ALL {
                a href={"/tasks/new?kind=" (kind_name(k))} class=[(k == kind).then_some("current")] { (kind_name(k)) }
            }
        }
        @if let Some(e) = error {
            @if at.is_none() { (layout::error_notice(&e.message)) }
        }
        form.stack #submit-form method="post" action={"/tasks/new?kind=" (kind_name(kind))} novalidate {
            (layout::csrf_field(&viewer.csrf))
            @for field in fields(kind) {
                @let id = path_id(field.path);
                @let value = values.and_then(|v| v.get(field.path)).unwrap_or("");
                @let bad = at == Some(field.path);
                div.field class=[bad.then_some("invalid")] {
                    label for=(id) { (field.label) }
                    @match field.kind {
                        Kind::Choice(options) => {
                            select id=(id) name=(field.path) {
                                @for (v, l) in options { option value=(v) selected[*v == value] { (l) } }
                            }
                        }
                        Kind::Object => {
                            select id=(id) name=(field.path) {
                                @for o in &objects { option value=(o.name) selected[o.name == value] { (o.name) } }
                            }
                        }
                        Kind::Area => { textarea id=(id) name=(field.path) rows="6" spellcheck="false" { (value) } }
                        _ => {
                            input id=(id) name=(field.path) value=(value) inputmode=[matches!(field.kind, Kind::Int | Kind::Num).then_some("decimal")]
                                list=[field.path.ends_with(".model").then_some("models")] aria-invalid=[bad.then_some("true")];
                        }
                    }
                    @if !field.hint.is_empty() { small { (field.hint) } }
                    @if bad { @if let Some(e) = error { p.field-error data-field=(e.field) role="alert" { (e.message) } } }
                }
            }
            datalist id="models" {
                @for m in &models {
                    option value=(m.id) { (m.object) " " (m.aliases.join(", ")) }
                    @for a in &m.aliases { option value=(a) { (m.object) " " (a) } }
                }
            }
            button type="submit" { "Submit " (kind_name(kind)) }
        }
    };
    let mut r = viewer.page("Submit a task", "/tasks", body);
    if let Some(e) = error {
        *r.status_mut() =
            axum::http::StatusCode::from_u16(e.http_status()).unwrap_or(axum::http::StatusCode::BAD_REQUEST);
    }
    r
}

fn form_kind(q: &std::collections::HashMap<String, String>) -> TaskKind {
    q.get("kind")
        .and_then(|k| TaskKind::parse(k))
        .filter(|k| *k != TaskKind::Unspecified)
        .unwrap_or(TaskKind::Evaluate)
}

pub async fn new_form(State(d): State<Dashboard>, viewer: Viewer, axum::extract::Query(q): PageQuery) -> Response {
    form_page(&d, &viewer, form_kind(&q), None, None).await
}

pub async fn submit(
    State(d): State<Dashboard>,
    viewer: Viewer,
    axum::extract::Query(q): PageQuery,
    body: Bytes,
) -> Response {
    let values = match form(&viewer, &body) {
        Ok(v) => v,
        Err(r) => return r,
    };
    let kind = form_kind(&q);
    let json = body_of(kind, &values).to_string();
    let result = match crate::rest::parse_body::<SubmitTask>(json.as_bytes()) {
        Ok(req) => d.api.submit_task(&req).await,
        Err(e) => Err(e),
    };
    match result {
        Ok(t) => Redirect::to(&format!("/tasks/{}", t.id)).into_response(),
        Err(e) => form_page(&d, &viewer, kind, Some(&values), Some(&e)).await,
    }
}

// ----- one task -----

fn summary(t: &Task) -> Markup {
    html! {
        dl.facts {
            dt { "State" } dd #task-state data-state=(state_name(t.state)) { (state_badge(t.state))
                @if t.cancel_requested && !t.state.is_final() { " (cancel requested)" } }
            dt { "Kind" } dd { (kind_name(t.kind)) }
            dt { "Object" } dd { (task_object(t)) }
            dt { "Attempts" } dd { (t.attempts) }
            dt { "Worker" } dd { code { (t.worker_id) } }
            dt { "Created" } dd { (layout::time(t.created_unix_ms)) }
            dt { "Updated" } dd { (layout::time(t.updated_unix_ms)) }
            @if !t.model_version.is_empty() {
                dt { "Model" } dd { a href={"/models/" (t.model_version)} { code { (t.model_version) } } }
            }
        }
        @if !t.error.is_empty() { p.notice.error role="alert" #task-error { (t.error) } }
        @if !t.last_failure.is_empty() { p.notice { "Last failed attempt: " (t.last_failure) } }
    }
}

/// The task's specification and result, as JSON.
fn details(t: &Task) -> Markup {
    let spec = t
        .train
        .as_ref()
        .map(serde_json::to_string_pretty)
        .or_else(|| t.evaluate.as_ref().map(serde_json::to_string_pretty))
        .or_else(|| t.live_episode.as_ref().map(serde_json::to_string_pretty))
        .and_then(Result::ok)
        .unwrap_or_default();
    let result = serde_json::from_str::<Value>(&t.result_json)
        .ok()
        .and_then(|v| serde_json::to_string_pretty(&v).ok())
        .unwrap_or_else(|| t.result_json.clone());
    html! {
        details { summary { "Specification" } pre { (spec) } }
        @if !t.result_json.is_empty() { details { summary { "Result" } pre #task-result { (result) } } }
    }
}

fn curves(events: &[TaskEvent]) -> Markup {
    let epochs: Vec<&EpochMetrics> = events
        .iter()
        .filter_map(|e| match &e.event {
            EventBody::Epoch(m) => Some(m),
            _ => None,
        })
        .collect();
    if epochs.is_empty() {
        return html! { p.muted { "No epochs yet." } };
    }
    let series = |f: fn(&EpochMetrics) -> f64| epochs.iter().map(|m| (f64::from(m.epoch), f(m))).collect();
    let last = epochs[epochs.len() - 1];
    // A DDPG-HER task's epochs carry no ε (tasks.proto, METHOD_DDPG_HER):
    // their success is the greedy test's and their loss the critic's.
    if epochs.iter().all(|m| m.epsilon.is_nan()) {
        return html! {
            p { "Epoch " (last.epoch) ": greedy test success " (layout::num(last.success_rate, 2)) ", critic loss " (layout::num(last.loss, 4)) " (DDPG-HER)" }
            (chart("curves-chart", "epoch", &[
                Series { name: "greedy test success", class: "success", points: series(|m| m.success_rate), y_range: Some((0.0, 1.0)) },
                Series { name: "critic loss", class: "loss", points: series(|m| m.loss), y_range: None },
            ]))
        };
    }
    html! {
        p { "Epoch " (last.epoch) ": training success " (layout::num(last.success_rate, 2)) ", loss " (layout::num(last.loss, 4)) ", ε " (layout::num(last.epsilon, 2)) }
        (chart("curves-chart", "epoch", &[
            Series { name: "training success", class: "success", points: series(|m| m.success_rate), y_range: Some((0.0, 1.0)) },
            Series { name: "loss", class: "loss", points: series(|m| m.loss), y_range: None },
            Series { name: "ε", class: "epsilon", points: series(|m| m.epsilon), y_range: Some((0.0, 1.0)) },
        ]))
    }
}

fn metric(m: &Value, key: &str) -> f64 {
    m.get(key).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

/// A table of episodes (a task's, or a model's evaluation).
pub fn episode_table(episodes: &[Episode]) -> Markup {
    let wins = episodes.iter().filter(|e| e.success).count();
    html! {
        p { (episodes.len()) " episodes, " (wins) " succeeded" }
        table.episodes {
            thead { tr { th { "#" } th { "Success" } th { "Decisions" } th { "Path (m)" } th { "Angle path (rad)" } th { "Sim time (s)" } th { "Attempt" } } }
            tbody {
                @for e in episodes {
                    @let m: Value = serde_json::from_str(&e.metrics_json).unwrap_or(Value::Null);
                    tr data-episode=(e.id) {
                        td { a href={"/episodes/" (e.id)} { (e.index.map(|i| i.to_string()).unwrap_or_else(|| "–".into())) } }
                        td { @if e.success { span.badge.state-succeeded { "yes" } } @else { span.badge.state-failed { "no" } } }
                        td.num { (layout::num(metric(&m, "decisions"), 0)) }
                        td.num { (layout::num(metric(&m, "path_length"), 3)) }
                        td.num { (layout::num(metric(&m, "angle_path"), 2)) }
                        td.num { (layout::num(metric(&m, "sim_time_s"), 1)) }
                        td.num { (e.attempt) }
                    }
                }
            }
        }
    }
}

async fn all_episodes(api: &Api, task: &str) -> Result<Vec<Episode>, ApiError> {
    let mut out = Vec::new();
    let mut token = String::new();
    loop {
        let page = api
            .list_episodes(&ListEpisodes {
                task_id: task.into(),
                page_size: 1000,
                page_token: token,
            })
            .await?;
        out.extend(page.episodes);
        if page.next_page_token.is_empty() || out.len() >= 10_000 {
            return Ok(out);
        }
        token = page.next_page_token;
    }
}

async fn render_part(api: &Api, id: &str, part: &str) -> Result<Markup, ApiError> {
    match part {
        "summary" => Ok(summary(&api.get_task(id).await?)),
        "details" => Ok(details(&api.get_task(id).await?)),
        "curves" => Ok(curves(&api.task_events(id, 0).await?.events)),
        "episodes" => Ok(episode_table(&all_episodes(api, id).await?)),
        other => Err(ApiError::not_found(
            "part",
            format!("no part {}", crate::error::echo(other)),
        )),
    }
}

/// A fragment of a task's page (`summary`, `curves`, `episodes`), as the
/// page's script fetches it when an event arrives.
pub async fn part(State(d): State<Dashboard>, viewer: Viewer, Path((id, part)): Path<(String, String)>) -> Response {
    match render_part(&d.api, &id, &part).await {
        Ok(m) => Html(m.into_string()).into_response(),
        Err(e) => viewer.error_page("/tasks", &e),
    }
}

pub async fn show(State(d): State<Dashboard>, viewer: Viewer, Path(id): Path<String>) -> Response {
    let t = match d.api.get_task(&id).await {
        Ok(t) => t,
        Err(e) => return viewer.error_page("/tasks", &e),
    };
    let parts = async {
        Ok::<_, ApiError>((
            render_part(&d.api, &id, "curves").await?,
            render_part(&d.api, &id, "episodes").await?,
        ))
    };
    let (curves, episodes) = match parts.await {
        Ok(p) => p,
        Err(e) => return viewer.error_page("/tasks", &e),
    };
    // The page follows the events after those it was drawn with.
    let since = d.api.store().last_event_seq(&t.id).await.unwrap_or(0);
    let base = format!("/tasks/{}", t.id);
    viewer.page(
        &format!("Task {}", t.id),
        "/tasks",
        html! {
            article #task data-live-task=(t.id) data-final=(t.state.is_final()) data-events={(base) "/events?since=" (since)} {
                h1 { (kind_name(t.kind)) " task " code { (t.id) } }
                @if !t.state.is_final() {
                    form.inline #cancel-form method="post" action={(base) "/cancel"} {
                        (layout::csrf_field(&viewer.csrf))
                        button.danger type="submit" { "Cancel" }
                    }
                }
                section #summary data-src={(base) "/part/summary"} { (summary(&t)) }
                @if t.kind == TaskKind::Train {
                    h2 { "Training" }
                    section #curves data-src={(base) "/part/curves"} { (curves) }
                }
                h2 { "Episodes" }
                section #episodes data-src={(base) "/part/episodes"} { (episodes) }
                section #details data-src={(base) "/part/details"} { (details(&t)) }
            }
        },
    )
}

pub async fn cancel(State(d): State<Dashboard>, viewer: Viewer, Path(id): Path<String>, body: Bytes) -> Response {
    if let Err(r) = form(&viewer, &body) {
        return r;
    }
    match d.api.cancel_task(&id).await {
        Ok(t) => Redirect::to(&format!("/tasks/{}", t.id)).into_response(),
        Err(e) => viewer.error_page("/tasks", &e),
    }
}

/// The task's events as server-sent events (the REST stream's, behind the
/// dashboard's cookie).
/// Starts where the REST stream would: after `Last-Event-ID` (a
/// reconnect), else after `since`.
pub async fn events(
    State(d): State<Dashboard>,
    viewer: Viewer,
    Path(id): Path<String>,
    headers: HeaderMap,
    axum::extract::Query(q): PageQuery,
) -> Response {
    let after = match crate::rest::events_after(&q, &headers) {
        Ok(a) => a,
        Err(e) => return viewer.error_page("/tasks", &e),
    };
    match d.api.watch_task(&id, after, d.shutdown.clone()).await {
        Ok(rx) => crate::rest::event_stream(rx),
        Err(e) => viewer.error_page("/tasks", &e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields_of(pairs: &[(&str, &str)]) -> super::super::Fields {
        super::super::Fields(pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect())
    }

    #[test]
    fn a_form_becomes_the_api_body_with_numbers_and_nesting() {
        let v = body_of(
            TaskKind::LiveEpisode,
            &fields_of(&[
                ("live_episode.cell_id", "cell-1"),
                ("live_episode.goal.x", "0.1"),
                ("live_episode.goal.theta", "-1.5"),
                ("live_episode.object_version", ""),
                ("live_episode.model", "  "),
            ]),
        );
        assert_eq!(
            v,
            serde_json::json!({"live_episode": {"cell_id": "cell-1", "goal": {"x": 0.1, "theta": -1.5}}})
        );
        // Not a number: kept as text, so the API's parser names the field.
        let v = body_of(TaskKind::Evaluate, &fields_of(&[("evaluate.episodes", "many")]));
        let e = crate::rest::parse_body::<SubmitTask>(v.to_string().as_bytes()).unwrap_err();
        assert_eq!(e.field, "evaluate.episodes");
    }

    #[test]
    fn a_ddpg_her_tasks_curves_name_its_test_success_and_show_no_epsilon() {
        let epoch = |e: u32, epsilon: f64| TaskEvent {
            task_id: "t".into(),
            seq: u64::from(e),
            unix_ms: 0,
            attempt: 1,
            event: EventBody::Epoch(EpochMetrics {
                epoch: e,
                success_rate: 0.5,
                epsilon,
                loss: 0.25,
                wall_time_s: 1.0,
            }),
        };
        let ddpg = curves(&[epoch(1, f64::NAN), epoch(2, f64::NAN)]).into_string();
        assert!(
            ddpg.contains("greedy test success") && ddpg.contains("DDPG-HER"),
            "{ddpg}"
        );
        assert!(!ddpg.contains("ε"), "{ddpg}");
        let dqn = curves(&[epoch(1, 0.5), epoch(2, 0.4)]).into_string();
        assert!(dqn.contains("training success") && dqn.contains("ε"), "{dqn}");
    }

    #[test]
    fn an_error_is_shown_beside_its_field() {
        assert_eq!(
            field_of_error(TaskKind::Train, "train.config_json.gamma"),
            Some("train.config_json")
        );
        assert_eq!(
            field_of_error(TaskKind::Evaluate, "evaluate.episodes"),
            Some("evaluate.episodes")
        );
        assert_eq!(
            field_of_error(TaskKind::LiveEpisode, "live_episode.goal"),
            Some("live_episode.goal.x")
        );
        assert_eq!(field_of_error(TaskKind::Evaluate, "body"), None);
    }
}
