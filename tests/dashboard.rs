//! The dashboard in a real browser: headless Chromium (Debian's `chromium`
//! and `chromium-driver`, which `.ci/run` installs) driven over WebDriver
//! (fantoccini), against the server and a worker on ephemeral loopback
//! ports with a temporary database.
//!
//! - `pages_work_in_a_browser`: the overview loads with no script error;
//!   an evaluate task submitted from the form reaches `succeeded` on its
//!   page without a reload; its episode page draws the run; a training
//!   task's curve gains points while it trains; its model is set
//!   `production` from the model page; an invalid object upload shows the
//!   field's error and a valid one previews its drawing; a form posted
//!   from another site is refused and changes nothing.
//! - `with_tokens_a_page_asks_for_one_and_keeps_it_in_a_cookie`.
//! - `a_cell_is_drawn_live_and_halted_from_the_page`: a simulated cell
//!   seen by a live worker is drawn where it is; an operator's HALT from
//!   the page halts it.
//!
//! `SWITCHPUSH_SCREENSHOTS=DIR` writes the main pages' screenshots there
//! (docs/dashboard/ holds the committed ones); every screenshot is checked
//! to be a PNG of the window's size either way. Every step has a deadline.

mod common;

use common::step;
use fantoccini::{Client as Browser, ClientBuilder, Locator};
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use switchpush_server::{ServerConfig, serve};
use switchpush_worker::WorkerConfig;
use tokio::sync::oneshot;

/// The server and an in-process worker.
struct Service {
    http: SocketAddr,
    grpc: SocketAddr,
    dir: tempfile::TempDir,
    stop: Option<oneshot::Sender<()>>,
    handle: tokio::task::JoinHandle<Result<(), switchpush_server::ServerError>>,
    workers: Vec<RunningWorker>,
}

/// An in-process worker: its stop signal and its task.
type RunningWorker = (
    oneshot::Sender<()>,
    tokio::task::JoinHandle<Result<(), switchpush_worker::WorkerError>>,
);

impl Service {
    async fn start(client_tokens: &[&str], operator_tokens: &[&str]) -> Service {
        let dir = tempfile::tempdir().unwrap();
        let mut config = ServerConfig::new(dir.path().join("dashboard.db"));
        config.client_tokens = client_tokens.iter().map(|s| s.to_string()).collect();
        config.operator_tokens = operator_tokens.iter().map(|s| s.to_string()).collect();
        config.reaper_interval = Duration::from_millis(200);
        let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let http = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let (ga, ha) = (grpc.local_addr().unwrap(), http.local_addr().unwrap());
        let (tx, rx) = oneshot::channel::<()>();
        let handle = tokio::spawn(serve(config, grpc, http, async move {
            let _ = rx.await;
        }));
        Service {
            http: ha,
            grpc: ga,
            dir,
            stop: Some(tx),
            handle,
            workers: Vec::new(),
        }
    }

    fn worker_config(&self, id: &str) -> WorkerConfig {
        let mut w = WorkerConfig::new(format!("http://{}", self.grpc));
        w.worker_id = id.into();
        w.lease_seconds = 60;
        w.heartbeat = Duration::from_millis(300);
        w.poll_interval = Duration::from_millis(100);
        w.work_dir = self.dir.path().join(id);
        w.eval_episodes = 4;
        w
    }

    fn spawn_worker(&mut self, config: WorkerConfig) {
        let (tx, rx) = oneshot::channel::<()>();
        let handle = tokio::spawn(switchpush_worker::run(config, async move {
            let _ = rx.await;
        }));
        self.workers.push((tx, handle));
    }

    fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.http)
    }

    async fn stop(mut self) {
        for (tx, h) in self.workers.drain(..) {
            let _ = tx.send(());
            let _ = step("worker shutdown", 20, h).await;
        }
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        step("server shutdown", 20, self.handle).await.unwrap().unwrap();
    }
}

/// chromedriver and its headless Chromium, killed on drop.
struct Driver {
    child: Child,
    _profile: tempfile::TempDir,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn program(env: &str, default: &str) -> String {
    let p = std::env::var(env).unwrap_or_else(|_| default.to_string());
    assert!(
        std::path::Path::new(&p).exists(),
        "{p} is missing: install Debian's chromium and chromium-driver (`.ci/run` does), or set {env}"
    );
    p
}

/// Starts chromedriver on a free loopback port and a headless Chromium
/// session with the flags this machine needs (DESIGN.md).
async fn browser() -> (Browser, Driver) {
    let chromium = program("SWITCHPUSH_CHROMIUM", "/usr/bin/chromium");
    let driver = program("SWITCHPUSH_CHROMEDRIVER", "/usr/bin/chromedriver");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let child = Command::new(driver)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let profile = tempfile::tempdir().unwrap();
    let d = Driver {
        child,
        _profile: profile,
    };
    step("chromedriver listening", 30, async {
        while tokio::net::TcpStream::connect(("127.0.0.1", port)).await.is_err() {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    })
    .await;
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({
            "binary": chromium,
            "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", "--hide-scrollbars", "--window-size=1280,900",
                format!("--user-data-dir={}", d._profile.path().display()),
            ],
        }),
    );
    let client = step(
        "a browser session",
        60,
        ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
            .capabilities(caps)
            .connect(&format!("http://127.0.0.1:{port}")),
    )
    .await
    .unwrap();
    (client, d)
}

/// Runs `script` (a function body that returns a value).
async fn js(b: &Browser, script: &str) -> Value {
    step("a script", 20, b.execute(script, vec![])).await.unwrap()
}

/// Polls `script` until it returns something other than null / false /
/// "" (its value), failing after `secs`.
async fn until(b: &Browser, what: &str, secs: u64, script: &str) -> Value {
    let end = Instant::now() + Duration::from_secs(secs);
    loop {
        let v = js(b, script).await;
        let done = !matches!(&v, Value::Null | Value::Bool(false)) && v != json!("");
        if done {
            return v;
        }
        assert!(Instant::now() < end, "{what}: not within {secs} s (last {v})");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn goto(b: &Browser, url: &str) {
    step(&format!("load {url}"), 30, b.goto(url)).await.unwrap();
}

/// The page loaded without a script error or a failed load.
async fn no_errors(b: &Browser, page: &str) {
    let errors = js(b, "return window.__errors || ['no error hook: not a dashboard page'];").await;
    assert_eq!(errors, json!([]), "{page}: script errors");
}

async fn click(b: &Browser, css: &str) {
    let e = step(css, 20, b.find(Locator::Css(css))).await.unwrap();
    step(css, 20, e.click()).await.unwrap();
}

async fn type_in(b: &Browser, css: &str, text: &str) {
    let e = step(css, 20, b.find(Locator::Css(css))).await.unwrap();
    step(css, 20, e.clear()).await.unwrap();
    step(css, 20, e.send_keys(text)).await.unwrap();
}

async fn set_value(b: &Browser, css: &str, text: &str) {
    let script = format!(
        "document.querySelector({}).value = arguments[0]; return true;",
        json!(css)
    );
    step(css, 20, b.execute(&script, vec![json!(text)])).await.unwrap();
}

/// A screenshot of the window, checked to be a PNG of its size; written
/// to `$SWITCHPUSH_SCREENSHOTS/NAME.png` when that is set.
async fn screenshot(b: &Browser, name: &str) {
    let png = step("screenshot", 30, b.screenshot()).await.unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{name}: not a PNG");
    let width = u32::from_be_bytes(png[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(png[20..24].try_into().unwrap());
    assert!(width >= 800 && height >= 600, "{name}: {width}×{height}");
    if let Ok(dir) = std::env::var("SWITCHPUSH_SCREENSHOTS") {
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(std::path::Path::new(&dir).join(format!("{name}.png")), png).unwrap();
    }
}

async fn task_count(s: &Service) -> usize {
    let body = step("list tasks", 20, http_get(&s.url("/api/v1/tasks?page_size=1000"))).await;
    let v: Value = serde_json::from_str(&body).unwrap();
    v["tasks"].as_array().map_or(0, Vec::len)
}

/// A plain HTTP/1.0 GET on loopback (no browser), the body as text.
async fn http_get(url: &str) -> String {
    let url = url.strip_prefix("http://").unwrap().to_string();
    tokio::task::spawn_blocking(move || {
        use std::io::{Read, Write};
        let (host, path) = url.split_once('/').unwrap();
        let mut s = std::net::TcpStream::connect(host).unwrap();
        write!(s, "GET /{path} HTTP/1.0\r\nHost: {host}\r\n\r\n").unwrap();
        let mut out = String::new();
        s.read_to_string(&mut out).unwrap();
        out.split_once("\r\n\r\n")
            .map(|(_, b)| b.to_string())
            .unwrap_or_default()
    })
    .await
    .unwrap()
}

/// A page on another origin whose form, posted on load, tries to submit a
/// task to the dashboard: a plain HTTP server on its own loopback port.
fn cross_site_page(target: &str, csrf: &str) -> (SocketAddr, std::thread::JoinHandle<()>) {
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let body = format!(
        "<!doctype html><form id=f method=post action=\"{target}\">\
         <input name=csrf value=\"{csrf}\"><input name=\"evaluate.object\" value=T>\
         <input name=\"evaluate.episodes\" value=2></form><script>document.getElementById('f').submit()</script>"
    );
    let h = std::thread::spawn(move || {
        // Answers a few requests (the page, a favicon) and stops.
        listener.set_nonblocking(false).unwrap();
        for stream in listener.incoming().take(2) {
            let Ok(mut s) = stream else { continue };
            let mut buf = [0u8; 4096];
            let _ = s.read(&mut buf);
            let _ = write!(
                s,
                "HTTP/1.1 200 OK\r\nContent-Type: text/html\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
                body.len()
            );
        }
    });
    (addr, h)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pages_work_in_a_browser() {
    let mut s = Service::start(&[], &[]).await;
    let w = s.worker_config("browser-worker");
    s.spawn_worker(w);
    let (b, _driver) = browser().await;

    // The overview.
    goto(&b, &s.url("/")).await;
    until(
        &b,
        "the overview",
        10,
        "return document.querySelector('h1')?.textContent === 'Overview';",
    )
    .await;
    no_errors(&b, "overview").await;
    assert_eq!(
        js(&b, "return document.querySelectorAll('#queue tbody tr').length;").await,
        json!(6)
    );

    // An evaluate task from the form, followed live on its page.
    goto(&b, &s.url("/tasks/new?kind=evaluate")).await;
    no_errors(&b, "submit form").await;
    let object = step("object select", 10, b.find(Locator::Css("#f-evaluate-object")))
        .await
        .unwrap();
    step("choose T", 10, object.select_by_value("T")).await.unwrap();
    type_in(&b, "#f-evaluate-episodes", "3").await;
    click(&b, "#submit-form button[type=submit]").await;
    let task_url = until(
        &b,
        "the task page",
        20,
        "return /\\/tasks\\/[0-9a-f-]+$/.test(location.pathname) && location.pathname;",
    )
    .await;
    js(&b, "window.__stay = 42; return true;").await;
    until(
        &b,
        "succeeded without a reload",
        120,
        "return document.querySelector('#task-state')?.dataset.state === 'succeeded';",
    )
    .await;
    assert_eq!(js(&b, "return window.__stay;").await, json!(42), "the page reloaded");
    until(
        &b,
        "three episodes listed",
        20,
        "return document.querySelectorAll('#episodes tr[data-episode]').length === 3;",
    )
    .await;
    assert!(
        js(&b, "return window.__sse.some(e => e.kind === 'state');").await == json!(true),
        "no DOM update came from the event stream"
    );
    no_errors(&b, "task page").await;
    screenshot(&b, "task-evaluate").await;

    // Its first episode, drawn.
    click(&b, "#episodes tr[data-episode] a").await;
    until(
        &b,
        "the episode page",
        20,
        "return !!document.querySelector('#trajectory');",
    )
    .await;
    no_errors(&b, "episode page").await;
    let drawn = js(
        &b,
        "const t = document.querySelector('#trajectory');
         const dd = [...document.querySelectorAll('#metrics dt')].find(d => d.textContent === 'Decisions');
         return { rounds: t.querySelectorAll('g.round').length,
                  chosen: t.querySelectorAll('.point.chosen').length,
                  object_path: (t.querySelector('polyline.path.object')?.getAttribute('points') || '').trim().split(/\\s+/).length,
                  pushes: t.querySelectorAll('polyline.path.push').length,
                  start: t.querySelectorAll('.footprint.start').length,
                  goal: t.querySelectorAll('.footprint.goal').length,
                  decisions: Number(dd?.nextElementSibling?.textContent) };",
    )
    .await;
    let decisions = drawn["decisions"].as_u64().unwrap();
    assert!(decisions >= 1, "{drawn}");
    assert_eq!(drawn["rounds"].as_u64(), Some(decisions), "{drawn}");
    assert_eq!(drawn["chosen"].as_u64(), Some(decisions), "{drawn}");
    assert!(drawn["object_path"].as_u64().unwrap() > 10, "{drawn}");
    assert_eq!(
        (drawn["start"].clone(), drawn["goal"].clone()),
        (json!(1), json!(1)),
        "{drawn}"
    );
    screenshot(&b, "episode").await;

    // A training task's curve gains points while it trains.
    goto(&b, &s.url("/tasks/new?kind=train")).await;
    let object = step("object select", 10, b.find(Locator::Css("#f-train-object")))
        .await
        .unwrap();
    step("choose T", 10, object.select_by_value("T")).await.unwrap();
    type_in(&b, "#f-train-epochs", "12").await;
    set_value(
        &b,
        "#f-train-config_json",
        r#"{"episodes_per_epoch": 6, "eval_episodes": 2, "net": {"hidden": [16, 16]}}"#,
    )
    .await;
    click(&b, "#submit-form button[type=submit]").await;
    until(
        &b,
        "the training task's page",
        20,
        "return !!document.querySelector('#curves');",
    )
    .await;
    js(&b, "window.__stay = 7; return true;").await;
    let mut counts = Vec::new();
    let end = Instant::now() + Duration::from_secs(240);
    loop {
        let v = js(
            &b,
            "return { n: Number(document.querySelector('[data-series=\"training success\"]')?.dataset.count || 0),
                      state: document.querySelector('#task-state')?.dataset.state };",
        )
        .await;
        let n = v["n"].as_u64().unwrap_or(0);
        if counts.last() != Some(&n) {
            counts.push(n);
        }
        if v["state"] == "succeeded" {
            break;
        }
        assert!(
            v["state"] != "failed" && v["state"] != "cancelled",
            "training ended {v}"
        );
        assert!(Instant::now() < end, "training did not finish: {counts:?}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(js(&b, "return window.__stay;").await, json!(7), "the page reloaded");
    assert!(
        counts.iter().filter(|&&n| n > 0 && n < 12).count() >= 1 && counts.last() == Some(&12),
        "the curve did not grow while training ran: {counts:?}"
    );
    no_errors(&b, "training page").await;
    js(&b, "document.querySelector('#curves').scrollIntoView(); return true;").await;
    screenshot(&b, "task-train").await;

    // Its model, made production from the model page.
    click(&b, "#summary a[href^='/models/']").await;
    until(
        &b,
        "the model page",
        20,
        "return !!document.querySelector('#alias-form');",
    )
    .await;
    type_in(&b, "#alias", "production").await;
    click(&b, "#alias-form button").await;
    until(
        &b,
        "the alias shown",
        20,
        "return !!document.querySelector('#aliases [data-alias=production]');",
    )
    .await;
    no_errors(&b, "model page").await;
    screenshot(&b, "model").await;
    goto(&b, &s.url("/")).await;
    assert_eq!(
        js(&b, "return [...document.querySelectorAll('#production tr')].some(r => r.textContent.startsWith('T') && r.querySelector('a[href^=\"/models/\"]'));").await,
        json!(true)
    );
    screenshot(&b, "overview").await;

    // Objects: an invalid upload names its field; a valid one previews.
    goto(&b, &s.url("/objects/new")).await;
    set_value(
        &b,
        "#object-json",
        r#"{"name": "sliver", "polygon": [{"x": 0, "y": 0}, {"x": 0.1, "y": 0}]}"#,
    )
    .await;
    click(&b, "#object-form button[value=preview]").await;
    let error = until(
        &b,
        "the field's error",
        20,
        "const e = document.querySelector('#object-error'); return e && [e.dataset.field, e.textContent];",
    )
    .await;
    assert!(error[0].as_str().unwrap().starts_with("polygon"), "{error}");
    no_errors(&b, "object upload").await;
    set_value(
        &b,
        "#object-json",
        r#"{"name": "wedge", "polygon": [{"x": -0.05, "y": -0.04}, {"x": 0.06, "y": -0.04}, {"x": -0.05, "y": 0.05}]}"#,
    )
    .await;
    click(&b, "#object-form button[value=preview]").await;
    until(
        &b,
        "the preview drawn",
        20,
        "return document.querySelectorAll('#object-preview .push-point').length === 6;",
    )
    .await;
    screenshot(&b, "object-preview").await;
    click(&b, "#object-form button[value=save]").await;
    until(
        &b,
        "the object saved",
        20,
        "return location.pathname === '/objects/wedge';",
    )
    .await;
    goto(&b, &s.url("/objects")).await;
    screenshot(&b, "objects").await;

    // A form posted from another site is refused, and nothing is queued.
    let csrf = js(&b, "return document.querySelector('meta[name=csrf-token]').content;").await;
    let before = task_count(&s).await;
    let (other, page) = cross_site_page(&s.url("/tasks/new?kind=evaluate"), csrf.as_str().unwrap());
    goto(&b, &format!("http://{other}/")).await;
    let refused = until(
        &b,
        "the refusal",
        20,
        "return document.querySelector('[data-code]')?.textContent;",
    )
    .await;
    assert!(refused.as_str().unwrap().contains("cross-site"), "{refused}");
    assert_eq!(task_count(&s).await, before, "a cross-site form queued a task");
    drop(page);
    let _ = task_url;

    let _ = step("close the browser", 20, b.close()).await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_tokens_a_page_asks_for_one_and_keeps_it_in_a_cookie() {
    let s = Service::start(&["client-secret"], &[]).await;
    let (b, _driver) = browser().await;
    goto(&b, &s.url("/tasks?state=queued")).await;
    until(
        &b,
        "the token form",
        10,
        "return location.pathname === '/login' && !!document.querySelector('#token');",
    )
    .await;
    assert_eq!(
        js(&b, "return new URLSearchParams(location.search).get('next');").await,
        json!("/tasks?state=queued")
    );
    no_errors(&b, "login").await;
    type_in(&b, "#token", "wrong").await;
    click(&b, "form button[type=submit]").await;
    let e = until(
        &b,
        "a wrong token refused",
        10,
        "return document.querySelector('#token-error')?.textContent;",
    )
    .await;
    assert!(e.as_str().unwrap().contains("not a client token"), "{e}");
    type_in(&b, "#token", "client-secret").await;
    click(&b, "form button[type=submit]").await;
    until(
        &b,
        "back where it was going",
        10,
        "return location.pathname === '/tasks' && location.search === '?state=queued';",
    )
    .await;
    // HttpOnly: the page's scripts cannot read the token.
    assert_eq!(js(&b, "return document.cookie;").await, json!(""));
    goto(&b, &s.url("/models")).await;
    until(
        &b,
        "signed in",
        10,
        "return document.querySelector('h1')?.textContent === 'Models';",
    )
    .await;
    // Signing out forgets it.
    click(&b, "form.signout button").await;
    until(&b, "signed out", 10, "return location.pathname === '/login';").await;
    goto(&b, &s.url("/")).await;
    until(&b, "asked again", 10, "return location.pathname === '/login';").await;
    let _ = step("close the browser", 20, b.close()).await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cell_is_drawn_live_and_halted_from_the_page() {
    use switchpush_cell::ZenohOptions;
    use switchpush_gateway_sim::{SimCell, SimCellConfig, free_loopback_endpoint};
    let mut s = Service::start(&[], &["operator-secret"]).await;
    let endpoint = free_loopback_endpoint().unwrap();
    let object = switchpush_core::Object::builtin("T").unwrap();
    let cell_config = SimCellConfig::new("dash1", object, [0.1, -0.05, 0.5]);
    let cell = {
        let ep = endpoint.clone();
        tokio::task::spawn_blocking(move || {
            SimCell::start_with(
                cell_config,
                &ZenohOptions {
                    listen: vec![ep],
                    ..Default::default()
                },
            )
            .unwrap()
        })
        .await
        .unwrap()
    };
    let mut w = s.worker_config("cells-worker");
    w.live_episodes = true;
    w.zenoh = ZenohOptions {
        connect: vec![endpoint],
        ..Default::default()
    };
    s.spawn_worker(w);
    let (b, _driver) = browser().await;
    goto(&b, &s.url("/cells")).await;
    until(
        &b,
        "the cell listed",
        30,
        "return !!document.querySelector('article.cell[data-cell=dash1]');",
    )
    .await;
    no_errors(&b, "cells").await;
    // Drawn where the cell's mocap says the object is: (0.1, -0.05).
    let placed = until(
        &b,
        "the object placed",
        20,
        "const g = document.querySelector('g.live[data-cell=dash1]'); const t = g && g.querySelector('.live-object').getAttribute('transform');
         const m = t && /translate\\(([-0-9.]+) ([-0-9.]+)\\)/.exec(t);
         return m && Number(m[1]) > -500 && [ (Number(m[1]) - Number(g.dataset.ox)) / Number(g.dataset.scale),
                                              (Number(g.dataset.oy) - Number(m[2])) / Number(g.dataset.scale), window.__cellFrames ];",
    )
    .await;
    let (x, y) = (placed[0].as_f64().unwrap(), placed[1].as_f64().unwrap());
    assert!((x - 0.1).abs() < 0.01 && (y + 0.05).abs() < 0.01, "drawn at ({x}, {y})");
    // The drawing keeps following the stream.
    let frames = placed[2].as_u64().unwrap();
    until(
        &b,
        "more frames",
        10,
        &format!("return window.__cellFrames >= {};", frames + 5),
    )
    .await;
    // Its description (at 1 Hz) redraws the card with the object it holds.
    until(
        &b,
        "the description shown",
        20,
        "return document.querySelector('[data-cell-object=dash1]')?.textContent === 'T'
             && !!document.querySelector('g.live[data-cell=dash1] .live-object polygon');",
    )
    .await;
    screenshot(&b, "cells").await;
    // HALT from the page, with the operator's token.
    set_value(
        &b,
        "article.cell[data-cell=dash1] input[name=operator_token]",
        "operator-secret",
    )
    .await;
    click(&b, "article.cell[data-cell=dash1] form.halt button").await;
    until(
        &b,
        "the cell halted",
        20,
        "return document.querySelector('[data-cell-status=dash1]')?.textContent === 'HALTED';",
    )
    .await;
    // The page says what became of it: handed on until the cell said HALTED.
    until(
        &b,
        "the HALT's outcome",
        20,
        "return (document.querySelector('[data-halt-note=dash1]')?.textContent || '').startsWith('halted');",
    )
    .await;
    no_errors(&b, "cells after HALT").await;
    // Without the operator's token a HALT is refused.
    goto(&b, &s.url("/cells")).await;
    until(
        &b,
        "the cell listed",
        30,
        "return !!document.querySelector('article.cell[data-cell=dash1] form.halt');",
    )
    .await;
    set_value(&b, "article.cell[data-cell=dash1] input[name=operator_token]", "guess").await;
    click(&b, "article.cell[data-cell=dash1] form.halt button").await;
    let refused = until(
        &b,
        "refused",
        20,
        "return document.querySelector('[data-field=operator_token]')?.textContent;",
    )
    .await;
    assert!(refused.as_str().unwrap().contains("operator token"), "{refused}");
    let _ = step("close the browser", 20, b.close()).await;
    drop(cell);
    s.stop().await;
}
