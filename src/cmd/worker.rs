//! `switchpush worker`: lease tasks from a server and run them.
//!
//! Settings come from flags, then environment variables, then the
//! `[worker]` table of a TOML `--config` file, then the defaults (as
//! `serve`, see [`super::serve::ConfigFile`]).

use super::serve::{ConfigFile, Env, config_file, process_env};
use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Args)]
pub struct WorkerArgs {
    /// A TOML file whose [worker] table holds these settings (env
    /// SWITCHPUSH_CONFIG); flags and environment variables override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The server's gRPC URL [default: http://127.0.0.1:50051] (env
    /// SWITCHPUSH_SERVER).
    #[arg(long)]
    server: Option<String>,
    /// A worker token (env SWITCHPUSH_WORKER_TOKEN). It is all a worker
    /// needs: objects and models are read through the worker API.
    #[arg(long)]
    token: Option<String>,
    /// Training slots: concurrent training and evaluation tasks [default: 1].
    #[arg(long)]
    slots: Option<usize>,
    /// Live slots, each leasing only live-episode tasks (so training never
    /// takes their room); implies --live [default: 1 with --live].
    #[arg(long = "live-slots")]
    live_slots: Option<usize>,
    /// This worker's name [default: worker-<pid>].
    #[arg(long)]
    id: Option<String>,
    /// Lease length (s), 1 to 600 [default: 30].
    #[arg(long = "lease-seconds")]
    lease_seconds: Option<u32>,
    /// Heartbeat interval (s), shorter than the lease [default: 5].
    #[arg(long = "heartbeat-seconds")]
    heartbeat_seconds: Option<f64>,
    /// Scratch folder for checkpoints [default: in the system temp folder].
    #[arg(long = "work-dir")]
    work_dir: Option<PathBuf>,
    /// Also lease live-episode tasks and run them on cells over zenoh.
    #[arg(long)]
    live: bool,
    /// Where the cells are: zenoh endpoints to connect to [default:
    /// tcp/127.0.0.1:7447], to listen on [default: none], multicast
    /// scouting, a zenoh configuration file and TLS (file keys
    /// zenoh_connect, zenoh_config, zenoh_tls_ca, zenoh_tls_cert,
    /// zenoh_tls_key).
    #[command(flatten)]
    zenoh: super::live::ZenohArgs,
    /// Cap this process's data memory (heap and anonymous mappings) at
    /// this many MiB, 256 to 1048576: an allocation past it fails, and the
    /// worker aborts saying so, instead of the machine running out
    /// [default: no limit].
    #[arg(long = "memory-limit-mb", value_name = "MIB",
          value_parser = clap::value_parser!(u64).range(256..=1 << 20))]
    memory_limit_mb: Option<u64>,
    /// Run under a supervisor (`serve`'s embedded worker): stop when stdin
    /// closes (the supervisor stopped or died), and be the process the
    /// kernel's OOM killer takes first.
    #[arg(long, hide = true)]
    supervised: bool,
}

const WORKER_KEYS: [&str; 15] = [
    "live_episodes",
    "live_slots",
    "zenoh_connect",
    "zenoh_config",
    "zenoh_tls_ca",
    "zenoh_tls_cert",
    "zenoh_tls_key",
    "server",
    "token",
    "slots",
    "id",
    "lease_seconds",
    "heartbeat_seconds",
    "work_dir",
    "eval_episodes",
];

fn get<T: serde::de::DeserializeOwned>(file: &mut Option<ConfigFile>, key: &str) -> Result<Option<T>> {
    match file.as_mut() {
        Some(f) => f.take(key),
        None => Ok(None),
    }
}

/// Flags > environment > config file > defaults; the zenoh configuration
/// is built (its files read) to check it.
pub fn settings(a: &WorkerArgs, env: Env) -> Result<switchpush_worker::WorkerConfig> {
    let c = settings_unchecked(a, env)?;
    c.zenoh.to_config().context("zenoh")?;
    Ok(c)
}

/// [`settings`] without reading the zenoh files.
fn settings_unchecked(a: &WorkerArgs, env: Env) -> Result<switchpush_worker::WorkerConfig> {
    let mut file: Option<ConfigFile> = config_file(a.config.as_deref(), env, "worker")?;
    // Read (and so check) every key of the file, whatever overrides it.
    let f_server: Option<String> = get(&mut file, "server")?;
    let f_token: Option<String> = get(&mut file, "token")?;
    let f_slots: Option<usize> = get(&mut file, "slots")?;
    let f_id: Option<String> = get(&mut file, "id")?;
    let f_lease: Option<u32> = get(&mut file, "lease_seconds")?;
    let f_heartbeat: Option<f64> = get(&mut file, "heartbeat_seconds")?;
    let f_work_dir: Option<PathBuf> = get(&mut file, "work_dir")?;
    let f_eval: Option<usize> = get(&mut file, "eval_episodes")?;
    let f_live: Option<bool> = get(&mut file, "live_episodes")?;
    let f_live_slots: Option<usize> = get(&mut file, "live_slots")?;
    let f_connect: Option<Vec<String>> = get(&mut file, "zenoh_connect")?;
    let f_zenoh_config: Option<PathBuf> = get(&mut file, "zenoh_config")?;
    let f_tls: [Option<PathBuf>; 3] = [
        get(&mut file, "zenoh_tls_ca")?,
        get(&mut file, "zenoh_tls_cert")?,
        get(&mut file, "zenoh_tls_key")?,
    ];
    if let Some(f) = file {
        f.finish(&WORKER_KEYS)?;
    }

    let server = a
        .server
        .clone()
        .or_else(|| env("SWITCHPUSH_SERVER"))
        .or(f_server)
        .unwrap_or_else(|| "http://127.0.0.1:50051".to_string());
    let mut c = switchpush_worker::WorkerConfig::new(server);
    c.token = a
        .token
        .clone()
        .filter(|t| !t.is_empty())
        .or_else(|| env("SWITCHPUSH_WORKER_TOKEN"))
        .or(f_token.filter(|t| !t.is_empty()));
    c.slots = a.slots.or(f_slots).unwrap_or(1);
    if let Some(id) = a.id.clone().or(f_id) {
        c.worker_id = id;
    }
    if let Some(d) = a.work_dir.clone().or(f_work_dir) {
        c.work_dir = d;
    }
    c.lease_seconds = a.lease_seconds.or(f_lease).unwrap_or(30);
    if let Some(n) = f_eval {
        c.eval_episodes = n;
    }
    c.live_episodes = a.live || a.live_slots.is_some() || f_live.unwrap_or(false);
    c.live_slots = a.live_slots.or(f_live_slots).unwrap_or(1);
    if c.live_episodes && !(1..=switchpush_worker::MAX_LIVE_SLOTS).contains(&c.live_slots) {
        bail!(
            "live_slots (--live-slots): must be 1 to {}, got {}",
            switchpush_worker::MAX_LIVE_SLOTS,
            c.live_slots
        );
    }
    let mut zenoh = a.zenoh.clone();
    if zenoh.connect.is_empty()
        && let Some(connect) = f_connect
    {
        zenoh.connect = connect;
    }
    if zenoh.security.config.is_none() {
        zenoh.security.config = f_zenoh_config;
    }
    if zenoh.security.tls.files().is_none() {
        let [ca, cert, key] = f_tls;
        if ca.is_some() || cert.is_some() || key.is_some() {
            if ca.is_none() || cert.is_none() || key.is_none() {
                bail!("zenoh_tls_ca, zenoh_tls_cert, zenoh_tls_key: give all three or none");
            }
            zenoh.security.tls = super::live::TlsArgs { ca, cert, key };
        }
    }
    c.zenoh = zenoh.controller();
    let heartbeat = a.heartbeat_seconds.or(f_heartbeat).unwrap_or(5.0);
    if !(heartbeat.is_finite() && heartbeat > 0.0) {
        bail!("heartbeat_seconds (--heartbeat-seconds): must be positive");
    }
    c.heartbeat = Duration::from_secs_f64(heartbeat);
    if c.slots == 0 {
        bail!("slots (--slots): must be at least 1");
    }
    if !(1..=600).contains(&c.lease_seconds) {
        bail!(
            "lease_seconds (--lease-seconds): must be 1 to 600, got {}",
            c.lease_seconds
        );
    }
    if c.heartbeat >= Duration::from_secs(c.lease_seconds.into()) {
        bail!(
            "heartbeat_seconds (--heartbeat-seconds): must be shorter than the lease ({} s)",
            c.lease_seconds
        );
    }
    Ok(c)
}

pub fn run(a: WorkerArgs) -> Result<()> {
    let c = settings(&a, &process_env)?;
    super::serve::init_tracing();
    if let Some(mib) = a.memory_limit_mb {
        // The soft limit; the hard one stays as inherited (never raised).
        let (_, hard) = rlimit::Resource::DATA.get().context("reading RLIMIT_DATA")?;
        let bytes = (mib << 20).min(hard);
        rlimit::Resource::DATA
            .set(bytes, hard)
            .with_context(|| format!("--memory-limit-mb {mib}: setting RLIMIT_DATA"))?;
    }
    if a.supervised {
        // Best effort (Linux): if memory runs out, the kernel kills this
        // worker before the server that supervises it.
        if let Err(e) = std::fs::write("/proc/self/oom_score_adj", "500") {
            tracing::debug!("oom_score_adj: {e}");
        }
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let live = if c.live_episodes {
        format!(
            "; {} live slot(s), cells on zenoh {}{}",
            c.live_slots,
            c.zenoh.endpoints().0.join(", "),
            if c.zenoh.tls.is_some() { " (mutual TLS)" } else { "" }
        )
    } else {
        String::new()
    };
    println!(
        "worker {} of {}: {} training slot(s){live}; Ctrl-C stops",
        c.worker_id, c.server, c.slots
    );
    let stdin_closed = a.supervised.then(stdin_closed);
    rt.block_on(switchpush_worker::run(c, async move {
        match stdin_closed {
            Some(closed) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = closed => tracing::info!("the supervisor closed stdin: stopping"),
                }
            }
            None => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }))?;
    Ok(())
}

/// Resolves when stdin reaches its end (or fails): a thread reads and drops
/// whatever arrives until then.
fn stdin_closed() -> tokio::sync::oneshot::Receiver<()> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    std::thread::spawn(move || {
        use std::io::Read;
        let mut buf = [0u8; 256];
        let mut stdin = std::io::stdin().lock();
        while let Ok(n) = stdin.read(&mut buf) {
            if n == 0 {
                break;
            }
        }
        let _ = tx.send(());
    });
    rx
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use std::collections::HashMap;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: WorkerArgs,
    }

    fn args(flags: &[&str]) -> WorkerArgs {
        Cli::try_parse_from(std::iter::once("worker").chain(flags.iter().copied()))
            .unwrap()
            .a
    }

    fn env_of(vars: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> + use<> {
        let m: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        move |k: &str| m.get(k).cloned()
    }

    fn file(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("switchpush-worker-config-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("switchpush.toml");
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn flags_beat_environment_beats_file_beats_defaults() {
        let p = file(
            "precedence",
            r#"
[serve]
db = "ignored-by-the-worker.db"

[worker]
server = "http://10.0.0.5:50051"
token = "file-token"
slots = 4
id = "file-id"
lease_seconds = 20
heartbeat_seconds = 2.5
"#,
        );
        let path = p.to_str().unwrap();
        let env = env_of(&[
            ("SWITCHPUSH_SERVER", "http://env-host:50051"),
            ("SWITCHPUSH_WORKER_TOKEN", "env-token"),
        ]);
        let c = settings(
            &args(&["--config", path, "--token", "flag-token", "--slots", "2"]),
            &env,
        )
        .unwrap();
        assert_eq!(c.token.as_deref(), Some("flag-token"));
        assert_eq!(c.slots, 2);
        assert_eq!(c.server, "http://env-host:50051");
        assert_eq!(c.worker_id, "file-id");
        assert_eq!(c.lease_seconds, 20);
        assert_eq!(c.heartbeat, Duration::from_millis(2500));
        let c = settings(&args(&["--config", path]), &env).unwrap();
        assert_eq!(c.token.as_deref(), Some("env-token"));
        let c = settings(&args(&["--config", path]), &env_of(&[])).unwrap();
        assert_eq!(c.token.as_deref(), Some("file-token"));
        assert_eq!(c.server, "http://10.0.0.5:50051");
        let c = settings(&args(&[]), &env_of(&[])).unwrap();
        assert_eq!(c.server, "http://127.0.0.1:50051");
        assert_eq!(c.token, None);
        assert_eq!((c.slots, c.lease_seconds), (1, 30));
        assert_eq!(c.heartbeat, Duration::from_secs(5));
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }

    #[test]
    fn live_slots_come_from_the_flag_or_the_file_and_imply_live_episodes() {
        let c = settings(&args(&[]), &env_of(&[])).unwrap();
        assert!(!c.live_episodes);
        let c = settings(&args(&["--live"]), &env_of(&[])).unwrap();
        assert!(c.live_episodes);
        assert_eq!(c.live_slots, 1);
        let c = settings(&args(&["--live-slots", "3"]), &env_of(&[])).unwrap();
        assert!(c.live_episodes);
        assert_eq!(c.live_slots, 3);
        let p = file("live-slots", "[worker]\nlive_episodes = true\nlive_slots = 2\n");
        let c = settings(&args(&["--config", p.to_str().unwrap()]), &env_of(&[])).unwrap();
        assert!(c.live_episodes);
        assert_eq!(c.live_slots, 2);
        let e = settings(&args(&["--live-slots", "0"]), &env_of(&[])).unwrap_err();
        assert!(
            e.to_string().starts_with("live_slots (--live-slots): must be 1 to"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }

    #[test]
    fn zenoh_security_comes_from_the_flags_or_the_file() {
        let p = file(
            "zenoh",
            "[worker]\nzenoh_config = \"/etc/z.json5\"\nzenoh_tls_ca = \"ca.pem\"\nzenoh_tls_cert = \"w.pem\"\nzenoh_tls_key = \"w.key\"\n",
        );
        let path = p.to_str().unwrap();
        // The files need not exist for the settings (zenoh reads them).
        let c = settings_unchecked(&args(&["--config", path]), &env_of(&[])).unwrap();
        assert_eq!(
            c.zenoh.config_file.as_deref(),
            Some(std::path::Path::new("/etc/z.json5"))
        );
        assert_eq!(c.zenoh.tls.as_ref().unwrap().cert, PathBuf::from("w.pem"));
        assert_eq!(c.zenoh.endpoints().0, vec!["tls/127.0.0.1:7447".to_string()]);
        let c = settings_unchecked(
            &args(&[
                "--config",
                path,
                "--zenoh-config",
                "/x.json5",
                "--zenoh-tls-ca",
                "a",
                "--zenoh-tls-cert",
                "b",
                "--zenoh-tls-key",
                "c",
            ]),
            &env_of(&[]),
        )
        .unwrap();
        assert_eq!(c.zenoh.config_file.as_deref(), Some(std::path::Path::new("/x.json5")));
        assert_eq!(c.zenoh.tls.as_ref().unwrap().cert, PathBuf::from("b"));
        std::fs::write(&p, "[worker]\nzenoh_tls_ca = \"ca.pem\"\n").unwrap();
        let e = settings_unchecked(&args(&["--config", path]), &env_of(&[])).unwrap_err();
        assert!(
            e.to_string().starts_with("zenoh_tls_ca, zenoh_tls_cert, zenoh_tls_key"),
            "{e}"
        );
        // A TLS flag alone is refused by the parser.
        let cli = Cli::try_parse_from(["worker", "--zenoh-tls-ca", "a"]);
        assert!(cli.is_err());
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }

    #[test]
    fn config_errors_name_the_file_and_the_key() {
        let p = file("errors", "[worker]\nsever = \"http://x:1\"\n");
        let e = settings(&args(&["--config", p.to_str().unwrap()]), &env_of(&[])).unwrap_err();
        assert!(
            e.to_string()
                .starts_with(&format!("{}: worker.sever: unknown key", p.display())),
            "{e}"
        );
        std::fs::write(&p, "[worker]\nslots = -1\n").unwrap();
        let e = settings(&args(&["--config", p.to_str().unwrap()]), &env_of(&[])).unwrap_err();
        assert!(
            e.to_string().starts_with(&format!("{}: worker.slots: ", p.display())),
            "{e}"
        );
        std::fs::write(&p, "[worker]\nheartbeat_seconds = 40\n").unwrap();
        let e = settings(&args(&["--config", p.to_str().unwrap()]), &env_of(&[])).unwrap_err();
        assert!(e.to_string().starts_with("heartbeat_seconds"), "{e}");
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }
}
