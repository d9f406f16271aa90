//! `switchpush worker`: lease tasks from a server and run them.

use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Args)]
pub struct WorkerArgs {
    /// The server's gRPC URL.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    server: String,
    /// A worker token (env SWITCHPUSH_WORKER_TOKEN).
    #[arg(long, env = "SWITCHPUSH_WORKER_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// A client token for reading custom objects and downloading models
    /// (env SWITCHPUSH_TOKEN).
    #[arg(long = "client-token", env = "SWITCHPUSH_TOKEN", hide_env_values = true)]
    client_token: Option<String>,
    /// Concurrent tasks.
    #[arg(long, default_value_t = 1)]
    slots: usize,
    /// This worker's name (default: worker-<pid>).
    #[arg(long)]
    id: Option<String>,
    /// Lease length (s).
    #[arg(long = "lease-seconds", default_value_t = 30)]
    lease_seconds: u32,
    /// Heartbeat interval (s).
    #[arg(long = "heartbeat-seconds", default_value_t = 5.0)]
    heartbeat_seconds: f64,
    /// Scratch folder for checkpoints.
    #[arg(long = "work-dir")]
    work_dir: Option<PathBuf>,
}

pub fn run(a: WorkerArgs) -> Result<()> {
    let mut c = switchpush_worker::WorkerConfig::new(a.server);
    c.token = a.token.filter(|t| !t.is_empty());
    c.client_token = a.client_token.filter(|t| !t.is_empty());
    c.slots = a.slots;
    if let Some(id) = a.id {
        c.worker_id = id;
    }
    if let Some(d) = a.work_dir {
        c.work_dir = d;
    }
    c.lease_seconds = a.lease_seconds;
    if !(a.heartbeat_seconds.is_finite() && a.heartbeat_seconds > 0.0) {
        anyhow::bail!("--heartbeat-seconds: must be positive");
    }
    c.heartbeat = Duration::from_secs_f64(a.heartbeat_seconds);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    println!(
        "worker {} of {}: {} slot(s); Ctrl-C stops",
        c.worker_id, c.server, c.slots
    );
    rt.block_on(switchpush_worker::run(c, async {
        let _ = tokio::signal::ctrl_c().await;
    }))?;
    Ok(())
}
