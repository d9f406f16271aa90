//! The dashboard: the service's web pages at `/`, server-rendered (maud)
//! over the same [`Api`] as the REST and gRPC front ends, so a page can do
//! nothing the API forbids and shows the API's own field-named errors.
//! Live parts (a running task, the cells) follow server-sent events and
//! refresh server-rendered fragments; drawings are inline SVG
//! ([`svg`]). docs/dashboard.md describes the pages.
//!
//! **Auth.** With no client tokens configured (loopback only, as the API)
//! the pages are open. With tokens, a page asks once for a client token
//! ([`login`]) and keeps it in an `HttpOnly; SameSite=Strict` cookie.
//! **Cross-site requests.** Every state-changing form carries a CSRF token
//! derived from a per-process secret and the viewer's token, and a POST is
//! refused unless its token matches and the browser's `Sec-Fetch-Site` /
//! `Origin` say the request came from this site. A HALT needs an
//! operator's token when operator tokens are configured.

mod cells_page;
mod episodes;
mod layout;
mod models;
mod objects;
mod overview;
pub mod svg;
mod tasks;

use crate::api::Api;
use crate::auth::{Auth, Role};
use crate::error::ApiError;
use axum::Router;
use axum::body::Bytes;
use axum::extract::{FromRef, FromRequestParts, Query, Request, State};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header, request::Parts};
use axum::response::{Html, IntoResponse, Redirect, Response};
use axum::routing::{get, post};
use layout::Shell;
use maud::{Markup, html};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::sync::Arc;
use tokio::sync::watch;

/// The cookie that keeps a viewer's session: a keyed digest of the client
/// token they signed in with.
pub const TOKEN_COOKIE: &str = "switchpush_token";

/// What every dashboard handler reaches.
#[derive(Clone)]
pub struct Dashboard {
    api: Api,
    auth: Auth,
    secret: Arc<[u8; 32]>,
    shutdown: watch::Receiver<bool>,
}

impl FromRef<Dashboard> for Api {
    fn from_ref(d: &Dashboard) -> Api {
        d.api.clone()
    }
}

/// Who is looking: whether they signed in with a token, and the CSRF token
/// their forms carry. Set by [`guard`] on every page behind it.
#[derive(Debug, Clone)]
pub struct Viewer {
    pub csrf: String,
    pub signed_in: bool,
}

impl<S: Send + Sync> FromRequestParts<S> for Viewer {
    type Rejection = Response;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Viewer, Response> {
        parts
            .extensions
            .get::<Viewer>()
            .cloned()
            .ok_or_else(|| StatusCode::INTERNAL_SERVER_ERROR.into_response())
    }
}

impl Viewer {
    fn shell<'a>(&'a self, title: &'a str, nav: &'a str) -> Shell<'a> {
        Shell {
            title,
            nav,
            csrf: &self.csrf,
            signed_in: self.signed_in,
        }
    }

    /// A whole page.
    pub fn page(&self, title: &str, nav: &str, body: Markup) -> Response {
        html_response(StatusCode::OK, layout::page(&self.shell(title, nav), body))
    }

    /// A page saying why a request failed, with the API's status.
    pub fn error_page(&self, nav: &str, e: &ApiError) -> Response {
        let e = e.clone().capped();
        let status = StatusCode::from_u16(e.http_status()).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let body = html! {
            h1 { (status.as_u16()) " " (status.canonical_reason().unwrap_or("")) }
            p.notice.error role="alert" data-code=(e.code_name()) data-field=(e.field) { (e.message) }
        };
        html_response(status, layout::page(&self.shell("Error", nav), body))
    }
}

fn html_response(status: StatusCode, m: Markup) -> Response {
    (status, Html(m.into_string())).into_response()
}

/// A submitted form's fields, in order (`application/x-www-form-urlencoded`).
pub struct Fields(Vec<(String, String)>);

impl Fields {
    /// The first value of `name`, if given.
    pub fn get(&self, name: &str) -> Option<&str> {
        self.0.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str())
    }

    /// Every field but the CSRF token.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &str)> {
        self.0
            .iter()
            .filter(|(k, _)| k != "csrf")
            .map(|(k, v)| (k.as_str(), v.as_str()))
    }
}

/// Largest form body a page accepts (an object file pasted or loaded).
const MAX_FORM_BYTES: usize = 1 << 20;

/// Parses a form body and checks its CSRF token against the viewer's: a
/// page's own form always carries it; a forged cross-site one cannot know
/// it.
pub fn form(viewer: &Viewer, body: &Bytes) -> Result<Fields, Response> {
    if body.len() > MAX_FORM_BYTES {
        return Err(viewer.error_page(
            "",
            &ApiError::invalid("body", format!("is {} bytes; at most {MAX_FORM_BYTES}", body.len())),
        ));
    }
    let fields = Fields(
        form_urlencoded::parse(body)
            .map(|(k, v)| (k.into_owned(), v.into_owned()))
            .collect(),
    );
    match fields.get("csrf") {
        Some(t) if crate::auth::same_token(t, &viewer.csrf) => Ok(fields),
        _ => Err(forbidden(
            "the form's CSRF token is missing or stale: reload the page and submit it again",
        )),
    }
}

fn forbidden(why: &str) -> Response {
    let body = html! {
        h1 { "403 Forbidden" }
        p.notice.error role="alert" data-code="PERMISSION_DENIED" { (why) }
    };
    html_response(
        StatusCode::FORBIDDEN,
        layout::page(
            &Shell {
                title: "Forbidden",
                nav: "",
                csrf: "",
                signed_in: false,
            },
            body,
        ),
    )
}

impl Dashboard {
    fn csrf_for(&self, who: &str) -> String {
        let mut h = Sha256::new();
        h.update(self.secret.as_slice());
        h.update(b"csrf\0");
        h.update(who.as_bytes());
        hex::encode(&h.finalize()[..16])
    }

    /// The session cookie of a client token: a keyed digest of it (the
    /// token itself never leaves the form it is typed in), valid until the
    /// server restarts.
    fn session_for(&self, token: &str) -> String {
        let mut h = Sha256::new();
        h.update(self.secret.as_slice());
        h.update(b"session\0");
        h.update(token.as_bytes());
        hex::encode(&h.finalize()[..20])
    }

    /// The viewer of a request: open (no tokens configured), signed in
    /// with a session cookie of a client token, or `None`.
    fn viewer(&self, headers: &HeaderMap) -> Option<Viewer> {
        if self.auth.is_open(Role::Client) {
            return Some(Viewer {
                csrf: self.csrf_for(""),
                signed_in: false,
            });
        }
        let session = cookie(headers, TOKEN_COOKIE)?;
        let token = self
            .auth
            .tokens_for(Role::Client)
            .iter()
            .find(|t| crate::auth::same_token(&self.session_for(t), session))?;
        Some(Viewer {
            csrf: self.csrf_for(token),
            signed_in: true,
        })
    }
}

/// A cookie's value from the request's `Cookie` headers.
fn cookie<'a>(headers: &'a HeaderMap, name: &str) -> Option<&'a str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|kv| kv.trim().split_once('='))
        .find(|(k, _)| *k == name)
        .map(|(_, v)| v)
}

/// Whether a state-changing request comes from this site, by what the
/// browser says: `Sec-Fetch-Site` (every current browser sends it) must be
/// `same-origin` (or `none`: typed by the user), and an `Origin` must name
/// the `Host` the request was sent to. A client that sends neither (a
/// script) still needs the form's CSRF token.
fn same_site(headers: &HeaderMap) -> Result<(), &'static str> {
    if let Some(site) = headers.get("sec-fetch-site").and_then(|v| v.to_str().ok())
        && !matches!(site, "same-origin" | "none")
    {
        return Err("a cross-site request cannot change anything here (Sec-Fetch-Site)");
    }
    if let Some(origin) = headers.get(header::ORIGIN).and_then(|v| v.to_str().ok()) {
        let host = headers.get(header::HOST).and_then(|v| v.to_str().ok()).unwrap_or("");
        let origin_host = origin.split_once("://").map(|(_, h)| h).unwrap_or("");
        if origin == "null" || origin_host != host {
            return Err("a cross-site request cannot change anything here (Origin)");
        }
    }
    Ok(())
}

/// Every page behind it: finds the [`Viewer`] (or sends an unknown one to
/// the token form), refuses cross-site state changes, and adds the
/// headers that keep the pages out of frames and caches.
async fn guard(State(d): State<Dashboard>, mut req: Request, next: axum::middleware::Next) -> Response {
    let safe = matches!(*req.method(), Method::GET | Method::HEAD);
    if d.auth.is_open(Role::Client) && !crate::auth::loopback_host(req.headers()) {
        return forbidden(
            "this server has no client tokens, so its dashboard answers only on a loopback host \
             (127.0.0.1, localhost, [::1]); configure client tokens to serve other names",
        );
    }
    if !safe && let Err(why) = same_site(req.headers()) {
        return forbidden(why);
    }
    let Some(viewer) = d.viewer(req.headers()) else {
        if safe {
            let next = req.uri().path_and_query().map(|p| p.as_str()).unwrap_or("/");
            let to = format!(
                "/login?next={}",
                form_urlencoded::byte_serialize(next.as_bytes()).collect::<String>()
            );
            return Redirect::to(&to).into_response();
        }
        return login::needed();
    };
    req.extensions_mut().insert(viewer);
    let mut res = next.run(req).await;
    secure_headers(res.headers_mut());
    res
}

fn secure_headers(h: &mut HeaderMap) {
    h.insert("x-frame-options", HeaderValue::from_static("DENY"));
    h.insert(
        "content-security-policy",
        HeaderValue::from_static("frame-ancestors 'none'; form-action 'self'; base-uri 'none'"),
    );
    h.insert("x-content-type-options", HeaderValue::from_static("nosniff"));
    h.insert("referrer-policy", HeaderValue::from_static("same-origin"));
    h.entry(header::CACHE_CONTROL)
        .or_insert(HeaderValue::from_static("no-store"));
}

/// The stylesheet and the script, from the binary (no build step).
async fn asset(axum::extract::Path(name): axum::extract::Path<String>) -> Response {
    let (body, kind) = match name.as_str() {
        "dashboard.css" => (include_str!("../../assets/dashboard.css"), "text/css; charset=utf-8"),
        "dashboard.js" => (
            include_str!("../../assets/dashboard.js"),
            "text/javascript; charset=utf-8",
        ),
        _ => return (StatusCode::NOT_FOUND, "no such asset").into_response(),
    };
    (
        [
            (header::CONTENT_TYPE, kind),
            (header::CACHE_CONTROL, "public, max-age=3600"),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
        ],
        body,
    )
        .into_response()
}

/// The query of a page, as a map (a page ignores what it does not read).
type PageQuery = Query<HashMap<String, String>>;

/// The dashboard's router (its own auth; merged beside the REST API).
pub fn router(api: Api, auth: Auth, shutdown: watch::Receiver<bool>) -> Router {
    let mut secret = [0u8; 32];
    // Two v7 UUIDs: 148 random bits, fresh per process.
    secret[..16].copy_from_slice(uuid::Uuid::now_v7().as_bytes());
    secret[16..].copy_from_slice(uuid::Uuid::now_v7().as_bytes());
    let d = Dashboard {
        api,
        auth,
        secret: Arc::new(secret),
        shutdown,
    };
    let pages = Router::new()
        .route("/", get(overview::overview))
        .route("/tasks", get(tasks::list))
        .route("/tasks/new", get(tasks::new_form).post(tasks::submit))
        .route("/tasks/{id}", get(tasks::show))
        .route("/tasks/{id}/part/{part}", get(tasks::part))
        .route("/tasks/{id}/cancel", post(tasks::cancel))
        .route("/tasks/{id}/events", get(tasks::events))
        .route("/episodes/{id}", get(episodes::show))
        .route("/models", get(models::list))
        .route("/models/compare", get(models::compare))
        .route("/models/{id}", get(models::show))
        .route("/models/{id}/alias", post(models::set_alias))
        .route("/models/{id}/download", get(models::download))
        .route("/objects", get(objects::list))
        .route("/objects/new", get(objects::new_form).post(objects::upload))
        .route("/objects/{name}", get(objects::show))
        .route("/cells", get(cells_page::list))
        .route("/cells/part", get(cells_page::part))
        .route("/cells/events", get(cells_page::events))
        .route("/cells/{id}/halt", post(cells_page::halt))
        .route("/logout", post(login::logout))
        .route_layer(axum::middleware::from_fn_with_state(d.clone(), guard));
    Router::new()
        .route("/login", get(login::form).post(login::submit))
        .route("/assets/{name}", get(asset))
        .merge(pages)
        .with_state(d)
}

mod login {
    //! The token form: asks for a client token once and keeps it in the
    //! cookie; signing out clears it.

    use super::*;

    /// A POST without a valid cookie.
    pub fn needed() -> Response {
        let mut r = forbidden("sign in with a client token first (open /login)");
        *r.status_mut() = StatusCode::UNAUTHORIZED;
        r
    }

    /// Only a path of this site: `/tasks?state=running`, never
    /// `//elsewhere` or `https://…`.
    /// (Browsers drop tabs and newlines from a URL, so `/\t/evil` would
    /// become `//evil`: any control character or space is refused too.)
    pub(super) fn local(next: Option<&str>) -> String {
        match next {
            Some(n)
                if n.starts_with('/')
                    && !matches!(n.as_bytes().get(1), Some(b'/' | b'\\'))
                    && !n.chars().any(|c| c.is_control() || c.is_whitespace())
                    && n.len() <= 2048 =>
            {
                n.to_string()
            }
            _ => "/".into(),
        }
    }

    fn page(d: &Dashboard, next: &str, error: Option<&str>) -> Response {
        let body = html! {
            h1 { "Sign in" }
            @if d.auth.is_open(Role::Client) {
                p { "This server has no client tokens configured: every page is open. " a href="/" { "Go to the overview" } }
            } @else {
                p { "This server needs a client token (the one the API takes as " code { "Authorization: Bearer …" } "). It is kept in a cookie of this site only." }
                form.stack method="post" action="/login" {
                    (layout::csrf_field(&d.csrf_for("login")))
                    input type="hidden" name="next" value=(next);
                    label for="token" { "Client token" }
                    input id="token" name="token" type="password" autocomplete="current-password" required autofocus;
                    @if let Some(e) = error { p.field-error id="token-error" data-field="token" { (e) } }
                    button type="submit" { "Sign in" }
                }
            }
        };
        let shell = Shell {
            title: "Sign in",
            nav: "",
            csrf: "",
            signed_in: false,
        };
        let status = if error.is_some() {
            StatusCode::UNAUTHORIZED
        } else {
            StatusCode::OK
        };
        let mut r = html_response(status, layout::page(&shell, body));
        secure_headers(r.headers_mut());
        r
    }

    pub async fn form(State(d): State<Dashboard>, Query(q): PageQuery) -> Response {
        page(&d, &local(q.get("next").map(String::as_str)), None)
    }

    pub async fn submit(State(d): State<Dashboard>, headers: HeaderMap, body: Bytes) -> Response {
        if let Err(why) = same_site(&headers) {
            return forbidden(why);
        }
        let login = Viewer {
            csrf: d.csrf_for("login"),
            signed_in: false,
        };
        let f = match super::form(&login, &body) {
            Ok(f) => f,
            Err(r) => return r,
        };
        let next = local(f.get("next"));
        let token = f.get("token").unwrap_or("").trim();
        if !d.auth.is_token(Role::Client, token) {
            let why = if token.is_empty() {
                "token: required"
            } else {
                "token: not a client token of this server"
            };
            return page(&d, &next, Some(why));
        }
        let mut r = Redirect::to(&next).into_response();
        let cookie = format!(
            "{TOKEN_COOKIE}={}; Path=/; HttpOnly; SameSite=Strict",
            d.session_for(token)
        );
        if let Ok(v) = HeaderValue::from_str(&cookie) {
            r.headers_mut().insert(header::SET_COOKIE, v);
        }
        r
    }

    pub async fn logout(viewer: Viewer, body: Bytes) -> Response {
        if let Err(r) = super::form(&viewer, &body) {
            return r;
        }
        let mut r = Redirect::to("/login").into_response();
        r.headers_mut().insert(
            header::SET_COOKIE,
            HeaderValue::from_static("switchpush_token=; Path=/; HttpOnly; SameSite=Strict; Max-Age=0"),
        );
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.append(*k, HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn only_same_origin_requests_change_state() {
        assert!(same_site(&headers(&[])).is_ok(), "a script with the CSRF token");
        assert!(same_site(&headers(&[("sec-fetch-site", "same-origin")])).is_ok());
        assert!(same_site(&headers(&[("sec-fetch-site", "cross-site")])).is_err());
        assert!(same_site(&headers(&[("sec-fetch-site", "same-site")])).is_err());
        assert!(
            same_site(&headers(&[
                ("host", "127.0.0.1:8080"),
                ("origin", "http://127.0.0.1:8080")
            ]))
            .is_ok()
        );
        assert!(
            same_site(&headers(&[
                ("host", "127.0.0.1:8080"),
                ("origin", "http://evil.example")
            ]))
            .is_err()
        );
        assert!(same_site(&headers(&[("host", "127.0.0.1:8080"), ("origin", "null")])).is_err());
    }

    #[test]
    fn cookies_are_found_among_others() {
        let h = headers(&[("cookie", "a=1; switchpush_token=6162; b=2")]);
        assert_eq!(cookie(&h, TOKEN_COOKIE), Some("6162"));
        assert_eq!(cookie(&h, "c"), None);
    }

    #[test]
    fn next_is_kept_on_this_site() {
        assert_eq!(login::local(Some("/tasks?x=1")), "/tasks?x=1");
        assert_eq!(login::local(Some("//evil.example/")), "/");
        assert_eq!(login::local(Some("https://evil.example/")), "/");
        assert_eq!(login::local(None), "/");
        assert_eq!(login::local(Some("/\t/evil.example/")), "/");
        assert_eq!(login::local(Some("/\\evil.example/")), "/");
        assert_eq!(login::local(Some("/a\nb")), "/");
    }

    #[test]
    fn an_open_dashboard_answers_only_loopback_hosts() {
        for ok in [
            "127.0.0.1:8080",
            "localhost:8080",
            "[::1]:8080",
            "LOCALHOST",
            "127.0.0.2:1",
        ] {
            assert!(crate::auth::loopback_host(&headers(&[("host", ok)])), "{ok}");
        }
        for bad in [
            "evil.example:8080",
            "10.0.0.5:8080",
            "[2001:db8::1]:80",
            "localhost.evil.example",
        ] {
            assert!(!crate::auth::loopback_host(&headers(&[("host", bad)])), "{bad}");
        }
        assert!(crate::auth::loopback_host(&headers(&[])), "HTTP/1.0 without Host");
    }
}
