//! Model pages: versions per object with their metrics, one version's
//! hyperparameters, lineage (parent → children) and aliases (set from the
//! page), its download, and two versions side by side (metrics and
//! training curves).

use super::layout;
use super::svg::{Series, chart};
use super::{Dashboard, PageQuery, Viewer, form};
use crate::api::Api;
use crate::error::ApiError;
use crate::types::*;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::response::{IntoResponse, Redirect, Response};
use maud::{Markup, html};
use serde_json::Value;

/// The top-level scalars of a JSON object, as (key, shown value).
fn scalars(json: &str) -> Vec<(String, String)> {
    let v: Value = serde_json::from_str(json).unwrap_or(Value::Null);
    v.as_object()
        .into_iter()
        .flatten()
        .filter_map(|(k, v)| {
            let shown = match v {
                Value::Number(n) => n.as_f64().map(|f| {
                    if f.fract() == 0.0 {
                        format!("{f}")
                    } else {
                        format!("{f:.4}")
                    }
                })?,
                Value::String(s) => s.clone(),
                Value::Bool(b) => b.to_string(),
                Value::Array(a) if a.len() <= 8 && a.iter().all(Value::is_number) => v.to_string(),
                _ => return None,
            };
            Some((k.clone(), shown))
        })
        .collect()
}

fn model_table(models: &[ModelVersion]) -> Markup {
    html! {
        form method="get" action="/models/compare" {
            table.models {
                thead { tr { th { "A" } th { "B" } th { "Model" } th { "Object" } th { "Method" } th { "Aliases" } th { "Success" } th { "Created" } } }
                tbody {
                    @for m in models {
                        @let metrics: Value = serde_json::from_str(&m.metrics_json).unwrap_or(Value::Null);
                        tr data-model=(m.id) {
                            td { input type="radio" name="a" value=(m.id) aria-label="compare as A"; }
                            td { input type="radio" name="b" value=(m.id) aria-label="compare as B"; }
                            td { a href={"/models/" (m.id)} { code { (m.id) } } }
                            td { (m.object) " v" (m.object_version) }
                            td { (m.method.as_db()) }
                            td { @for a in &m.aliases { span.badge.alias { (a) } " " } }
                            td.num { (layout::num(metrics["success_rate"].as_f64().unwrap_or(f64::NAN), 3)) }
                            td { (layout::time(m.created_unix_ms)) }
                        }
                    }
                    @if models.is_empty() { tr { td colspan="8" { "No models yet: train one from " a href="/tasks/new?kind=train" { "Submit a task" } "." } } }
                }
            }
            @if models.len() >= 2 { button type="submit" { "Compare A and B" } }
        }
    }
}

pub async fn list(State(d): State<Dashboard>, viewer: Viewer, axum::extract::Query(q): PageQuery) -> Response {
    let object = q.get("object").map(String::as_str).unwrap_or("");
    let models = match d.api.list_models(object).await {
        Ok(l) => l.models,
        Err(e) => return viewer.error_page("/models", &e),
    };
    let objects = d.api.list_objects().await.map(|l| l.objects).unwrap_or_default();
    viewer.page(
        "Models",
        "/models",
        html! {
            h1 { "Models" }
            form.filters method="get" action="/models" {
                label { "Object " select name="object" {
                    option value="" { "any" }
                    @for o in &objects { option value=(o.name) selected[o.name == object] { (o.name) } }
                } }
                button type="submit" { "Filter" }
            }
            (model_table(&models))
        },
    )
}

/// The training curve (success per epoch) of the task that made a model.
async fn training_curve(api: &Api, m: &ModelVersion) -> Vec<(f64, f64)> {
    if m.task_id.is_empty() {
        return Vec::new();
    }
    api.task_events(&m.task_id, 0)
        .await
        .map(|l| {
            l.events
                .iter()
                .filter_map(|e| match &e.event {
                    EventBody::Epoch(x) => Some((f64::from(x.epoch), x.success_rate)),
                    _ => None,
                })
                .collect()
        })
        .unwrap_or_default()
}

pub async fn show(State(d): State<Dashboard>, viewer: Viewer, Path(id): Path<String>) -> Response {
    let m = match d.api.get_model(&id, "", "").await {
        Ok(m) => m,
        Err(e) => return viewer.error_page("/models", &e),
    };
    render(&d, &viewer, &m, None).await
}

async fn render(d: &Dashboard, viewer: &Viewer, m: &ModelVersion, error: Option<&ApiError>) -> Response {
    // Lineage: the parents up to the first (at most 32), and the children.
    let mut parents = Vec::new();
    let mut at = m.parent_id.clone();
    while !at.is_empty() && parents.len() < 32 {
        match d.api.get_model(&at, "", "").await {
            Ok(p) => {
                at = p.parent_id.clone();
                parents.push(p);
            }
            Err(_) => break,
        }
    }
    parents.reverse();
    let children: Vec<ModelVersion> = d
        .api
        .list_models(&m.object)
        .await
        .map(|l| l.models.into_iter().filter(|c| c.parent_id == m.id).collect())
        .unwrap_or_default();
    let curve = training_curve(&d.api, m).await;
    let hyper = serde_json::from_str::<Value>(&m.hyperparameters_json)
        .ok()
        .and_then(|v| serde_json::to_string_pretty(&v).ok())
        .unwrap_or_else(|| m.hyperparameters_json.clone());
    let body = html! {
        h1 { "Model " code { (m.id) } }
        p { (m.object) " v" (m.object_version) " · " (m.method.as_db()) " · seed " (m.seed) " · "
            (m.size_bytes) " bytes · sha256 " code { (m.sha256.get(..16).unwrap_or(&m.sha256)) "…" } }
        p { a.button href={"/models/" (m.id) "/download"} download { "Download the model file" }
            @if !m.task_id.is_empty() { " Trained by task " a href={"/tasks/" (m.task_id)} { code { (m.task_id) } } } }
        h2 { "Aliases" }
        p #aliases { @for a in &m.aliases { span.badge.alias data-alias=(a) { (a) } " " } @if m.aliases.is_empty() { "none" } }
        form.inline #alias-form method="post" action={"/models/" (m.id) "/alias"} {
            (layout::csrf_field(&viewer.csrf))
            label for="alias" { "Alias" }
            input #alias name="alias" placeholder="production" required;
            button type="submit" { "Set" }
            @if let Some(e) = error { p.field-error data-field=(e.field) role="alert" { (e.message) } }
        }
        h2 { "Metrics" }
        dl.facts { @for (k, v) in scalars(&m.metrics_json) { dt { (k) } dd { (v) } } }
        @if !curve.is_empty() {
            (chart("model-curve", "epoch", &[Series { name: "training success", class: "success", points: curve, y_range: Some((0.0, 1.0)) }]))
        }
        h2 { "Lineage" }
        ol.lineage #lineage {
            @for p in &parents { li { a href={"/models/" (p.id)} { code { (p.id) } } } }
            li.current { code { (m.id) } " (this one)" }
            @for c in &children { li.child { "→ " a href={"/models/" (c.id)} { code { (c.id) } } } }
        }
        h2 { "Hyperparameters" }
        pre { (hyper) }
    };
    let mut r = viewer.page(&format!("Model {}", m.id), "/models", body);
    if let Some(e) = error {
        *r.status_mut() =
            axum::http::StatusCode::from_u16(e.http_status()).unwrap_or(axum::http::StatusCode::BAD_REQUEST);
    }
    r
}

pub async fn set_alias(State(d): State<Dashboard>, viewer: Viewer, Path(id): Path<String>, body: Bytes) -> Response {
    let f = match form(&viewer, &body) {
        Ok(f) => f,
        Err(r) => return r,
    };
    match d.api.set_alias(&id, f.get("alias").unwrap_or("").trim()).await {
        Ok(m) => Redirect::to(&format!("/models/{}", m.id)).into_response(),
        Err(e) => match d.api.get_model(&id, "", "").await {
            Ok(m) => render(&d, &viewer, &m, Some(&e)).await,
            Err(_) => viewer.error_page("/models", &e),
        },
    }
}

pub async fn download(State(d): State<Dashboard>, viewer: Viewer, Path(id): Path<String>) -> Response {
    match d.api.model_weights(&id, "", "").await {
        Ok((m, bytes)) => crate::rest::model_file_response(&m, bytes, "application/json"),
        Err(e) => viewer.error_page("/models", &e),
    }
}

pub async fn compare(State(d): State<Dashboard>, viewer: Viewer, axum::extract::Query(q): PageQuery) -> Response {
    let mut pair = Vec::new();
    for key in ["a", "b"] {
        let id = q.get(key).map(String::as_str).unwrap_or("");
        if id.is_empty() {
            return viewer.error_page(
                "/models",
                &ApiError::invalid(key, "required: choose two models to compare"),
            );
        }
        match d.api.get_model(id, "", "").await {
            Ok(m) => pair.push(m),
            Err(e) => return viewer.error_page("/models", &e.prefixed(key)),
        }
    }
    let (a, b) = (&pair[0], &pair[1]);
    let (ma, mb) = (scalars(&a.metrics_json), scalars(&b.metrics_json));
    let mut keys: Vec<&String> = ma.iter().map(|(k, _)| k).collect();
    for (k, _) in &mb {
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    let get = |m: &[(String, String)], k: &str| {
        m.iter()
            .find(|(x, _)| x == k)
            .map(|(_, v)| v.clone())
            .unwrap_or_default()
    };
    let (ca, cb) = (training_curve(&d.api, a).await, training_curve(&d.api, b).await);
    let body = html! {
        h1 { "Models side by side" }
        table.compare #compare {
            thead { tr { th {} th { "A: " a href={"/models/" (a.id)} { code { (a.id) } } } th { "B: " a href={"/models/" (b.id)} { code { (b.id) } } } } }
            tbody {
                tr { th { "object" } td { (a.object) " v" (a.object_version) } td { (b.object) " v" (b.object_version) } }
                tr { th { "method" } td { (a.method.as_db()) } td { (b.method.as_db()) } }
                tr { th { "aliases" } td { (a.aliases.join(", ")) } td { (b.aliases.join(", ")) } }
                @for k in &keys { tr { th { (k) } td.num { (get(&ma, k)) } td.num { (get(&mb, k)) } } }
            }
        }
        h2 { "Training success" }
        (chart("compare-curves", "epoch", &[
            Series { name: "A", class: "success", points: ca, y_range: Some((0.0, 1.0)) },
            Series { name: "B", class: "other", points: cb, y_range: Some((0.0, 1.0)) },
        ]))
    };
    viewer.page("Compare models", "/models", body)
}
