//! `switchpush serve`: the server (gRPC and REST over one SQLite file) with
//! one embedded worker by default, until Ctrl-C.

use anyhow::{Context, Result, bail};
use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Args)]
pub struct ServeArgs {
    /// gRPC listen address.
    #[arg(long = "grpc-addr", default_value = "127.0.0.1:50051")]
    grpc_addr: SocketAddr,
    /// REST listen address.
    #[arg(long = "http-addr", default_value = "127.0.0.1:8080")]
    http_addr: SocketAddr,
    /// The SQLite file (created when missing).
    #[arg(long, default_value = "switchpush.db")]
    db: PathBuf,
    /// A client bearer token (repeatable; also SWITCHPUSH_CLIENT_TOKENS,
    /// comma-separated). None: the client API is open (loopback only).
    #[arg(long = "client-token", value_name = "T")]
    client_tokens: Vec<String>,
    /// A worker bearer token (repeatable; also SWITCHPUSH_WORKER_TOKENS).
    #[arg(long = "worker-token", value_name = "T")]
    worker_tokens: Vec<String>,
    /// Do not start the embedded worker.
    #[arg(long = "no-worker")]
    no_worker: bool,
    /// Concurrent tasks of the embedded worker.
    #[arg(long = "worker-slots", default_value_t = 1)]
    worker_slots: usize,
}

/// Tokens from flags plus a comma-separated environment variable.
fn tokens(flags: &[String], var: &str) -> Vec<String> {
    let mut out: Vec<String> = flags.to_vec();
    if let Ok(v) = std::env::var(var) {
        out.extend(v.split(',').map(str::trim).filter(|t| !t.is_empty()).map(String::from));
    }
    out.dedup();
    out
}

/// The address a local client dials for a listen address (an unspecified
/// IP becomes loopback).
pub fn dial_addr(a: SocketAddr) -> SocketAddr {
    if a.ip().is_unspecified() {
        let ip: std::net::IpAddr = if a.is_ipv4() {
            std::net::Ipv4Addr::LOCALHOST.into()
        } else {
            std::net::Ipv6Addr::LOCALHOST.into()
        };
        SocketAddr::new(ip, a.port())
    } else {
        a
    }
}

pub fn run(a: ServeArgs) -> Result<()> {
    if a.worker_slots == 0 {
        bail!("--worker-slots: must be at least 1");
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(serve(a))
}

async fn serve(a: ServeArgs) -> Result<()> {
    let mut config = switchpush_server::ServerConfig::new(&a.db);
    config.client_tokens = tokens(&a.client_tokens, "SWITCHPUSH_CLIENT_TOKENS");
    config.worker_tokens = tokens(&a.worker_tokens, "SWITCHPUSH_WORKER_TOKENS");
    let grpc = tokio::net::TcpListener::bind(a.grpc_addr)
        .await
        .with_context(|| format!("--grpc-addr {}", a.grpc_addr))?;
    let http = tokio::net::TcpListener::bind(a.http_addr)
        .await
        .with_context(|| format!("--http-addr {}", a.http_addr))?;
    let (grpc_addr, http_addr) = (grpc.local_addr()?, http.local_addr()?);
    let worker_config = (!a.no_worker).then(|| {
        let mut w = switchpush_worker::WorkerConfig::new(format!("http://{}", dial_addr(grpc_addr)));
        w.token = config.worker_tokens.first().cloned();
        w.client_token = config.client_tokens.first().cloned();
        w.worker_id = format!("embedded-{}", std::process::id());
        w.slots = a.worker_slots;
        w
    });
    let open = config.client_tokens.is_empty() || config.worker_tokens.is_empty();

    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let wait = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    let mut server = tokio::spawn(switchpush_server::serve(config, grpc, http, wait(stop_rx.clone())));
    println!(
        "switchpush serving gRPC on {grpc_addr}, REST on http://{http_addr}/api/v1, database {}",
        a.db.display()
    );
    if open {
        println!("warning: no client and/or worker tokens configured: running without authentication (loopback only)");
    }
    let mut worker = worker_config.map(|w| {
        println!("embedded worker: {} slot(s)", w.slots);
        tokio::spawn(switchpush_worker::run(w, wait(stop_rx.clone())))
    });
    println!("press Ctrl-C to stop");
    tokio::select! {
        r = tokio::signal::ctrl_c() => { r.context("waiting for Ctrl-C")?; }
        r = &mut server => {
            // The server stopped by itself: an error.
            r.context("server task")??;
            bail!("the server stopped unexpectedly");
        }
    }
    println!("stopping");
    let _ = stop_tx.send(true);
    if let Some(w) = worker.take() {
        match tokio::time::timeout(Duration::from_secs(10), w).await {
            Ok(r) => r.context("worker task")??,
            Err(_) => eprintln!("warning: the embedded worker did not stop within 10 s"),
        }
    }
    tokio::time::timeout(Duration::from_secs(30), server)
        .await
        .context("the server did not stop within 30 s")?
        .context("server task")??;
    println!("stopped");
    Ok(())
}
