//! Object pages: every object drawn with its CoM, push points and their
//! normals; one object's details; registering a new one from its JSON
//! (pasted, or loaded from a file by the page's script), previewed drawn
//! and checked by the API's own rules before it is saved, with the error
//! naming the field shown beside the document.

use super::layout;
use super::svg::Scene;
use super::{Dashboard, Viewer, form};
use crate::error::ApiError;
use crate::types::*;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::response::{IntoResponse, Redirect, Response};
use maud::{Markup, html};

/// An object drawn in {B}: footprint, CoM, push points with their normals
/// and numbers.
pub fn drawing(o: &ObjectVersion, id: &str) -> Markup {
    let reach = o.polygon.iter().map(|p| p.x.hypot(p.y)).fold(0.0f64, f64::max);
    let scene = Scene::around(o.polygon.iter().map(|p| (p.x, p.y)), 0.02 + 0.2 * reach);
    let origin = Pose::default();
    let normal_len = 0.25 * reach.max(0.02);
    scene.svg(
        id,
        &format!("object {} v{}: {} push points", o.name, o.version, o.push_points.len()),
        html! {
            (scene.footprint(&o.polygon, &origin, "object"))
            (scene.disk(o.com.x, o.com.y, 0.003, "com"))
            (scene.label(o.com.x, o.com.y, "CoM", "com-label"))
            @for p in &o.push_points {
                g.push-point data-point=(p.id) {
                    (scene.segment((p.position.x, p.position.y),
                        (p.position.x + normal_len * p.normal.x, p.position.y + normal_len * p.normal.y), "normal"))
                    (scene.disk(p.position.x, p.position.y, 0.003, "point"))
                    (scene.label(p.position.x, p.position.y, &p.id.to_string(), "point-label"))
                }
            }
        },
    )
}

fn facts(o: &ObjectVersion) -> Markup {
    html! {
        dl.facts {
            dt { "Version" } dd { (o.version) @if o.builtin { " (built in)" } }
            dt { "Area" } dd { (layout::num(o.area * 1e4, 1)) " cm²" }
            dt { "CoM" } dd { "(" (layout::num(o.com.x * 1e3, 1)) ", " (layout::num(o.com.y * 1e3, 1)) ") mm" }
            dt { "h" } dd { (layout::num(o.h * 1e3, 2)) " mm" @if o.h_derived { " (derived)" } }
            dt { "Pusher radius" } dd { (layout::num(o.pusher_radius * 1e3, 1)) " mm" }
            dt { "Push points" } dd { (o.push_points.len()) }
            @if o.created_unix_ms > 0 { dt { "Registered" } dd { (layout::time(o.created_unix_ms)) } }
        }
    }
}

pub async fn list(State(d): State<Dashboard>, viewer: Viewer) -> Response {
    let objects = match d.api.list_objects().await {
        Ok(l) => l.objects,
        Err(e) => return viewer.error_page("/objects", &e),
    };
    viewer.page(
        "Objects",
        "/objects",
        html! {
            h1 { "Objects" }
            p { a.button href="/objects/new" { "Register an object" } }
            div.cards {
                @for o in &objects {
                    article.card data-object=(o.name) {
                        h2 { a href={"/objects/" (o.name)} { (o.name) } " " small { "v" (o.version) } }
                        (drawing(o, &format!("object-{}", o.name)))
                    }
                }
            }
        },
    )
}

pub async fn show(State(d): State<Dashboard>, viewer: Viewer, Path(name): Path<String>) -> Response {
    let o = match d.api.get_object(&name, 0).await {
        Ok(o) => o,
        Err(e) => return viewer.error_page("/objects", &e),
    };
    viewer.page(
        &format!("Object {}", o.name),
        "/objects",
        html! {
            h1 { "Object " (o.name) }
            div.split {
                div.drawing { (drawing(&o, "object")) }
                (facts(&o))
            }
            p { a href={"/models?object=" (o.name)} { "Models of " (o.name) } }
        },
    )
}

const EXAMPLE: &str = r#"{
  "name": "wedge",
  "polygon": [{"x": -0.05, "y": -0.04}, {"x": 0.06, "y": -0.04}, {"x": -0.05, "y": 0.05}],
  "generate_push_points": 6
}"#;

fn form_page(viewer: &Viewer, json: &str, preview: Option<&ObjectVersion>, error: Option<&ApiError>) -> Response {
    let body = html! {
        h1 { "Register an object" }
        p { "The document is the REST API's " code { "POST /api/v1/objects" } " body: "
            code { "name" } ", " code { "polygon" } " (m, in {B}), and optionally " code { "com" } ", "
            code { "h" } ", " code { "pusher_radius" } ", " code { "push_points" } " or " code { "generate_push_points" } "." }
        form.stack #object-form method="post" action="/objects/new" {
            (layout::csrf_field(&viewer.csrf))
            label for="object-file" { "Load a JSON file" }
            input #object-file type="file" accept=".json,application/json" data-fills="object-json";
            label for="object-json" { "Object (JSON)" }
            textarea #object-json name="json" rows="12" spellcheck="false" aria-invalid=[error.is_some().then_some("true")] { (json) }
            @if let Some(e) = error {
                p.field-error #object-error data-field=(e.field) role="alert" { (e.message) }
            }
            div.buttons {
                button type="submit" name="action" value="preview" { "Preview" }
                @if preview.is_some() { button type="submit" name="action" value="save" { "Save" } }
            }
        }
        @if let Some(o) = preview {
            section #preview {
                h2 { "Preview: " (o.name) }
                div.split { div.drawing { (drawing(o, "object-preview")) } (facts(o)) }
            }
        }
    };
    let mut r = viewer.page("Register an object", "/objects", body);
    if let Some(e) = error {
        *r.status_mut() =
            axum::http::StatusCode::from_u16(e.http_status()).unwrap_or(axum::http::StatusCode::BAD_REQUEST);
    }
    r
}

pub async fn new_form(viewer: Viewer) -> Response {
    form_page(&viewer, EXAMPLE, None, None)
}

pub async fn upload(State(d): State<Dashboard>, viewer: Viewer, body: Bytes) -> Response {
    let f = match form(&viewer, &body) {
        Ok(f) => f,
        Err(r) => return r,
    };
    let json = f.get("json").unwrap_or("");
    let req = match crate::rest::parse_body::<RegisterObject>(json.as_bytes()) {
        Ok(r) => r,
        Err(e) => return form_page(&viewer, json, None, Some(&e)),
    };
    if f.get("action") == Some("save") {
        match d.api.register_object(&req).await {
            Ok(o) => Redirect::to(&format!("/objects/{}", o.name)).into_response(),
            Err(e) => form_page(&viewer, json, None, Some(&e)),
        }
    } else {
        match d.api.preview_object(&req) {
            Ok(o) => form_page(&viewer, json, Some(&o), None),
            Err(e) => form_page(&viewer, json, None, Some(&e)),
        }
    }
}
