//! `switchpush live`: one live episode on a lab cell over zenoh, without the
//! server. Prints what `switchpush episode` prints (with `end`, `reason`
//! and, for an abort, a never-empty `abort_reason`, and the `tolerance` of
//! `--tolerance`), plus the cell and the control loop's latency. Logs go to
//! stderr (`RUST_LOG`, default `warn`): every abort is a `WARN` line with
//! its reason.

use super::common::{ExecArgs, ToleranceArgs, check_ddpg_method, ddpg_policy, model_or_selector, tolerance_json};
use super::episode::episode_json;
use crate::args;
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use switchpush_cell::{TlsFiles, ZenohOptions};
use switchpush_core::Pose;
use switchpush_core::executor::Selector;
use switchpush_worker::live::{CellLink, LiveConfig, run_live_ddpg_episode, run_live_episode};

/// Mutual TLS on zenoh from PEM files, shared by every command that opens
/// a zenoh session (docs/cell-protocol.md, "Deployment").
#[derive(Args, Clone, Debug, Default)]
pub struct TlsArgs {
    /// zenoh over mutual TLS: the CA certificate (PEM) that signed every
    /// party's certificate. With --zenoh-tls-cert and --zenoh-tls-key;
    /// every endpoint is then tls/ (the defaults become
    /// tls/127.0.0.1:7447) and no plain TCP link is opened or accepted.
    #[arg(long = "zenoh-tls-ca", id = "zenoh_tls_ca", value_name = "FILE",
          requires_all = ["zenoh_tls_cert", "zenoh_tls_key"])]
    pub ca: Option<PathBuf>,
    /// zenoh over mutual TLS: this party's certificate (PEM), signed by
    /// the CA; its common name is what access-control rules match.
    #[arg(long = "zenoh-tls-cert", id = "zenoh_tls_cert", value_name = "FILE",
          requires_all = ["zenoh_tls_ca", "zenoh_tls_key"])]
    pub cert: Option<PathBuf>,
    /// zenoh over mutual TLS: the private key (PEM) of --zenoh-tls-cert.
    #[arg(long = "zenoh-tls-key", id = "zenoh_tls_key", value_name = "FILE",
          requires_all = ["zenoh_tls_ca", "zenoh_tls_cert"])]
    pub key: Option<PathBuf>,
}

impl TlsArgs {
    pub fn files(&self) -> Option<TlsFiles> {
        match (&self.ca, &self.cert, &self.key) {
            (Some(ca), Some(cert), Some(key)) => Some(TlsFiles {
                ca: ca.clone(),
                cert: cert.clone(),
                key: key.clone(),
            }),
            _ => None,
        }
    }
}

/// A zenoh configuration file and TLS, shared by every command that opens
/// a zenoh session.
#[derive(Args, Clone, Debug, Default)]
pub struct ZenohSecurityArgs {
    /// A zenoh JSON5 configuration file (TLS, user-password authentication,
    /// access control, a router, ...; see docs/cell-protocol.md,
    /// "Deployment"). Every key it sets wins over switchpush's defaults
    /// (peer mode, the default endpoint, multicast scouting off; an
    /// endpoint list in the file replaces the default endpoints); the
    /// --zenoh-connect/--zenoh-listen/--multicast-scouting/--zenoh-tls-*
    /// flags win over the file.
    #[arg(long = "zenoh-config", id = "zenoh_config", value_name = "FILE")]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub tls: TlsArgs,
}

impl ZenohSecurityArgs {
    /// Lays the file and TLS onto `o`.
    pub fn apply(&self, mut o: ZenohOptions) -> ZenohOptions {
        o.config_file = self.config.clone();
        o.tls = self.tls.files();
        o
    }
}

/// zenoh endpoints, discovery and security, shared by `live`, `worker` and
/// `cell-check`.
#[derive(Args, Clone, Debug, Default)]
pub struct ZenohArgs {
    /// zenoh endpoint to connect to (repeatable) [default:
    /// tcp/127.0.0.1:7447, or tls/127.0.0.1:7447 with --zenoh-tls-*].
    #[arg(long = "zenoh-connect", id = "zenoh_connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// zenoh endpoint to listen on (repeatable). Default: none.
    #[arg(long = "zenoh-listen", id = "zenoh_listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Discover peers by UDP multicast (off by default).
    #[arg(long = "multicast-scouting", id = "multicast_scouting")]
    pub multicast_scouting: bool,
    #[command(flatten)]
    pub security: ZenohSecurityArgs,
}

impl ZenohArgs {
    /// A controller's options: connect to tcp/127.0.0.1:7447 unless told
    /// otherwise (by the flags, or by the --zenoh-config file).
    pub fn controller(&self) -> ZenohOptions {
        self.over(ZenohOptions::controller())
    }

    /// These flags over `defaults` (a controller's or a cell's): given
    /// endpoints replace the default ones.
    pub fn over(&self, defaults: ZenohOptions) -> ZenohOptions {
        let mut o = defaults;
        if !self.connect.is_empty() || !self.listen.is_empty() {
            o.connect = self.connect.clone();
            o.listen = self.listen.clone();
            o.default_endpoints = false;
        }
        o.multicast_scouting = self.multicast_scouting;
        self.security.apply(o)
    }

    /// These flags as a command line again (for `serve`'s embedded worker,
    /// a child process that takes them as `switchpush worker` does).
    pub fn to_args(&self) -> Vec<String> {
        let mut v = Vec::new();
        let path = |p: &std::path::Path| p.display().to_string();
        for e in &self.connect {
            v.extend(["--zenoh-connect".to_string(), e.clone()]);
        }
        for e in &self.listen {
            v.extend(["--zenoh-listen".to_string(), e.clone()]);
        }
        if self.multicast_scouting {
            v.push("--multicast-scouting".into());
        }
        if let Some(c) = &self.security.config {
            v.extend(["--zenoh-config".to_string(), path(c)]);
        }
        if let Some(t) = self.security.tls.files() {
            v.extend(["--zenoh-tls-ca".to_string(), path(&t.ca)]);
            v.extend(["--zenoh-tls-cert".to_string(), path(&t.cert)]);
            v.extend(["--zenoh-tls-key".to_string(), path(&t.key)]);
        }
        v
    }
}

#[derive(Args)]
pub struct LiveArgs {
    /// The cell's id (its key expressions are switchpush/cells/ID/...).
    #[arg(long)]
    cell: String,
    /// Built-in object name or JSON object file: the object on the cell's table.
    #[arg(long)]
    object: String,
    /// Goal pose of {B} in {W}: X,Y,THETA (m, m, rad).
    #[arg(long, value_name = "X,Y,THETA", value_parser = args::pose, allow_hyphen_values = true)]
    to: Pose,
    /// A model file from `switchpush train` (DQN, or DDPG-HER: its actions
    /// are streamed as PUSH_STEPs).
    #[arg(long, value_name = "FILE", conflicts_with = "selector")]
    model: Option<PathBuf>,
    /// greedy | random | fixed:ID, when no --model.
    #[arg(long)]
    selector: Option<String>,
    /// Seed for the random selector.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    zenoh: ZenohArgs,
    /// Abort when no mocap sample arrives for this long (ms).
    #[arg(long = "stale-mocap-ms", default_value_t = 100)]
    stale_mocap_ms: u64,
    /// Abort when no heartbeat arrives for this long (ms).
    #[arg(long = "heartbeat-timeout-ms", default_value_t = 150)]
    heartbeat_timeout_ms: u64,
    /// How long to wait for the cell's description, heartbeat and first samples (ms).
    #[arg(long = "connect-timeout-ms", default_value_t = 3000)]
    connect_timeout_ms: u64,
    #[command(flatten)]
    exec: ExecArgs,
    #[command(flatten)]
    tolerance: ToleranceArgs,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Leave the trajectory out of the JSON.
    #[arg(long = "no-trajectory")]
    no_trajectory: bool,
}

pub fn run(a: LiveArgs) -> Result<()> {
    super::serve::init_tracing_or("warn");
    let object = args::load_object(&a.object)?;
    let mut config = a.exec.config()?;
    a.tolerance.apply(&mut config);
    config.validate()?;
    let ddpg = match &a.model {
        Some(path) => ddpg_policy(path, &object)?,
        None => None,
    };
    check_ddpg_method(&a.exec, ddpg.is_some())?;
    let mut sel: Option<Box<dyn Selector>> = match ddpg {
        Some(_) => None,
        None => Some(model_or_selector(
            a.model.as_deref(),
            a.selector.as_deref(),
            &object,
            config.method,
            a.seed,
        )?),
    };
    let live = LiveConfig {
        stale_mocap: std::time::Duration::from_millis(a.stale_mocap_ms),
        heartbeat_timeout: std::time::Duration::from_millis(a.heartbeat_timeout_ms),
        connect_timeout: std::time::Duration::from_millis(a.connect_timeout_ms),
        controller: "switchpush-live".into(),
        ..LiveConfig::default()
    };
    let session = a.zenoh.controller().open_blocking()?;
    let mut link = CellLink::open(&session, &a.cell, live).with_context(|| format!("opening cell {}", a.cell))?;
    let result = match (&ddpg, sel.as_mut()) {
        (Some(policy), _) => run_live_ddpg_episode(&mut link, &object, a.to, policy, config)?,
        (None, Some(sel)) => run_live_episode(&mut link, &object, a.to, sel.as_mut(), config)?,
        (None, None) => anyhow::bail!("--model or --selector: one is needed"),
    };
    let e = &result.episode;
    switchpush_worker::reasons::log_end(&format!("live episode on cell {}", a.cell), e);
    if a.json {
        let mut v = episode_json(e, !a.no_trajectory);
        v["tolerance"] = tolerance_json(&config);
        v["live"] = serde_json::json!({
            "cell": result.cell.cell_id,
            "latency_us": result.latency,
        });
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!(
            "{}: {} decisions, {} control steps; path {:.3} m; wall {:.1} s; final pose ({:.4}, {:.4}, {:.4}); command latency p50 {:.0} µs, p99 {:.0} µs",
            if e.success { "success" } else { "FAILED" },
            e.decisions,
            e.control_steps,
            e.path_length,
            e.wall_time_s,
            e.final_pose[0],
            e.final_pose[1],
            e.final_pose[2],
            result.latency.p50_us,
            result.latency.p99_us,
        );
        if let Some(reason) = switchpush_worker::reasons::abort_reason(e) {
            println!("  aborted: {reason}");
        } else if let Some(reason) = switchpush_worker::reasons::end_reason(e) {
            println!("  {reason}");
        }
    }
    Ok(())
}
