//! The dashboard's figures (BENCHMARKS.md, issue 12), in headless Chromium
//! over WebDriver against the server and a worker on loopback, with a
//! temporary database:
//!
//! - time to first byte and full load (the browser's Navigation Timing:
//!   `responseStart - requestStart` and `loadEventEnd`) of the overview and
//!   of an episode page holding a 70-decision trajectory, each loaded
//!   `--loads` times (the longest of `--episodes` random-selector episodes
//!   of `BENCH_OBJECT` held to 2 mm / 0.5°: with L and 300, one at the
//!   70-decision limit);
//! - the cells page's drawing rate of a simulated cell seen by a live
//!   worker;
//! - the latency from a worker's progress report (the event's server time)
//!   to the DOM update it causes on a task's page, over a training task's
//!   epochs and an evaluation's episodes.
//!
//! ```sh
//! BENCH_OBJECT=L cargo run --example dashboard_bench -- --loads 30 --epochs 150 --episodes 300
//! ```
//!
//! Needs Debian's `chromium` and `chromium-driver` (as the browser tests).

use anyhow::{Context, Result};
use fantoccini::{ClientBuilder, Locator};
use serde_json::{Value, json};
use std::time::Duration;
use switchpush_sdk::Client;
use switchpush_sdk::proto as pb;

fn arg(name: &str, default: u64) -> u64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    v[i]
}

struct Stats {
    median: f64,
    p99: f64,
    n: usize,
}

fn stats(mut v: Vec<f64>) -> Stats {
    Stats {
        median: quantile(&mut v, 0.5),
        p99: quantile(&mut v, 0.99),
        n: v.len(),
    }
}

/// Loads `url` `n` times; (TTFB ms, full load ms) of each.
async fn loads(b: &fantoccini::Client, url: &str, n: u64) -> Result<(Vec<f64>, Vec<f64>)> {
    let (mut ttfb, mut full) = (Vec::new(), Vec::new());
    for _ in 0..n {
        b.goto(url).await?;
        let v = loop {
            let v = b
                .execute(
                    "const n = performance.getEntriesByType('navigation')[0];
                     return n && n.loadEventEnd > 0 ? [n.responseStart - n.requestStart, n.loadEventEnd - n.startTime] : null;",
                    vec![],
                )
                .await?;
            if !v.is_null() {
                break v;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        };
        ttfb.push(v[0].as_f64().unwrap_or(f64::NAN));
        full.push(v[1].as_f64().unwrap_or(f64::NAN));
    }
    Ok((ttfb, full))
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> Result<()> {
    let n_loads = arg("--loads", 30);
    let epochs = arg("--epochs", 150);
    let dir = tempfile::tempdir()?;
    let grpc = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let http = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let (ga, ha) = (grpc.local_addr()?, http.local_addr()?);
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(switchpush_server::serve(
        switchpush_server::ServerConfig::new(dir.path().join("bench.db")),
        grpc,
        http,
        async move {
            let _ = stop_rx.await;
        },
    ));
    let mut w = switchpush_worker::WorkerConfig::new(format!("http://{ga}"));
    w.worker_id = "bench-worker".into();
    w.poll_interval = Duration::from_millis(50);
    w.work_dir = dir.path().join("work");
    w.eval_episodes = 2;
    let (wstop_tx, wstop_rx) = tokio::sync::oneshot::channel::<()>();
    let worker = tokio::spawn(switchpush_worker::run(w, async move {
        let _ = wstop_rx.await;
    }));
    let c = loop {
        if let Ok(c) = Client::connect(&format!("http://{ga}"), None).await {
            break c;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };

    // An episode of 70 decisions: a random selector held to the tightest
    // tolerances (2 mm, 0.5°) runs into the decision limit (70, the
    // paper's) from some starts.
    let eval = c
        .submit_evaluate(pb::EvaluateSpec {
            object: std::env::var("BENCH_OBJECT").unwrap_or_else(|_| "T".into()),
            selector: "random".into(),
            episodes: arg("--episodes", 16) as u32,
            seed: 3,
            goal_position_tolerance: 0.002,
            goal_angle_tolerance: 0.5f64.to_radians(),
            ..Default::default()
        })
        .await?;
    c.wait_for_task(&eval.id, Duration::from_secs(600)).await?;
    let listed = c.all_episodes(&eval.id).await?;
    let mut best: Option<(u64, String)> = None;
    for e in &listed {
        let m: Value = serde_json::from_str(&e.metrics_json).unwrap_or(Value::Null);
        let d = m["decisions"].as_u64().unwrap_or(0);
        if best.as_ref().is_none_or(|(bd, _)| d > *bd) {
            best = Some((d, e.id.clone()));
        }
    }
    let (decisions, episode) = best.context("no episode stored")?;

    // The browser.
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let mut driver = std::process::Command::new("/usr/bin/chromedriver")
        .arg(format!("--port={port}"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .context("chromedriver (apt-get install chromium-driver)")?;
    while tokio::net::TcpStream::connect(("127.0.0.1", port)).await.is_err() {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let profile = tempfile::tempdir()?;
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        json!({"binary": "/usr/bin/chromium", "args": [
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--disable-dev-shm-usage", "--window-size=1280,900",
            format!("--user-data-dir={}", profile.path().display())]}),
    );
    let b = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&format!("http://127.0.0.1:{port}"))
        .await?;

    let base = format!("http://{ha}");
    // One warm-up load of each, then the measured ones.
    let _ = loads(&b, &format!("{base}/"), 1).await?;
    let (ov_ttfb, ov_full) = loads(&b, &format!("{base}/"), n_loads).await?;
    let _ = loads(&b, &format!("{base}/episodes/{episode}"), 1).await?;
    let (ep_ttfb, ep_full) = loads(&b, &format!("{base}/episodes/{episode}"), n_loads).await?;
    let ep_bytes = b
        .execute("return document.documentElement.outerHTML.length;", vec![])
        .await?
        .as_u64()
        .unwrap_or(0);

    // Event → DOM: a training task's epochs on its page.
    let train = c
        .submit_train(pb::TrainSpec {
            object: "T".into(),
            epochs: epochs as u32,
            config_json: json!({"episodes_per_epoch": 2, "eval_episodes": 0}).to_string(),
            ..Default::default()
        })
        .await?;
    b.goto(&format!("{base}/tasks/{}", train.id)).await?;
    c.wait_for_task(&train.id, Duration::from_secs(1800)).await?;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let sse = b.execute("return window.__sse;", vec![]).await?;
    let lat: Vec<f64> = sse
        .as_array()
        .into_iter()
        .flatten()
        .filter(|e| e["kind"] == "epoch")
        .filter_map(|e| Some(e["dom_ms"].as_f64()? - e["event_ms"].as_f64()?))
        .collect();
    let dom_updates = lat.len();
    let _ = b.find(Locator::Css("#curves")).await?;

    // The cells page: frames drawn per second from the cells stream, with a
    // simulated cell seen by a live worker.
    let endpoint = switchpush_gateway_sim::free_loopback_endpoint()?;
    let cell_config =
        switchpush_gateway_sim::SimCellConfig::new("bench1", switchpush_core::Object::builtin("T")?, [0.1, 0.0, 0.0]);
    let ep = endpoint.clone();
    let cell = tokio::task::spawn_blocking(move || {
        switchpush_gateway_sim::SimCell::start_with(
            cell_config,
            &switchpush_cell::ZenohOptions {
                listen: vec![ep],
                ..Default::default()
            },
        )
    })
    .await??;
    let mut lw = switchpush_worker::WorkerConfig::new(format!("http://{ga}"));
    lw.worker_id = "bench-live".into();
    lw.live_episodes = true;
    lw.work_dir = dir.path().join("live");
    lw.zenoh = switchpush_cell::ZenohOptions {
        connect: vec![endpoint],
        ..Default::default()
    };
    let (lstop_tx, lstop_rx) = tokio::sync::oneshot::channel::<()>();
    let live_worker = tokio::spawn(switchpush_worker::run(lw, async move {
        let _ = lstop_rx.await;
    }));
    b.goto(&format!("{base}/cells")).await?;
    let seconds = 10.0;
    loop {
        let v = b
            .execute(
                "return !!document.querySelector('article.cell[data-cell=bench1][data-described=true]');",
                vec![],
            )
            .await?;
        if v == json!(true) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let f0 = b
        .execute("return window.__cellFrames;", vec![])
        .await?
        .as_f64()
        .unwrap_or(0.0);
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    let f1 = b
        .execute("return window.__cellFrames;", vec![])
        .await?
        .as_f64()
        .unwrap_or(0.0);
    let cell_hz = (f1 - f0) / seconds;

    let (o1, o2, e1, e2, l) = (
        stats(ov_ttfb),
        stats(ov_full),
        stats(ep_ttfb),
        stats(ep_full),
        stats(lat),
    );
    println!("dashboard, {} loads each (ms: median / p99):", n_loads);
    println!(
        "  overview      TTFB {:.2} / {:.2}   full load {:.1} / {:.1}",
        o1.median, o1.p99, o2.median, o2.p99
    );
    println!(
        "  episode page  TTFB {:.2} / {:.2}   full load {:.1} / {:.1}   ({decisions} decisions, {} kB of HTML)",
        e1.median,
        e1.p99,
        e2.median,
        e2.p99,
        ep_bytes / 1000
    );
    println!(
        "  progress report → DOM update: median {:.1} ms, p99 {:.1} ms over {} epoch events ({} epochs; events that arrive while a fragment loads are folded into the next load)",
        l.median, l.p99, l.n, epochs
    );
    println!("  cells page: {cell_hz:.1} drawings/s of a cell over {seconds} s (the worker reports every 50 ms)");
    let _ = (e1.n, dom_updates);
    let _ = lstop_tx.send(());
    let _ = live_worker.await;
    drop(cell);

    let _ = b.close().await;
    let _ = driver.kill();
    let _ = driver.wait();
    let _ = wstop_tx.send(());
    let _ = worker.await;
    let _ = stop_tx.send(());
    let _ = server.await;
    Ok(())
}
