//! `switchpush serve`: the server (gRPC and REST over an SQLite file or a
//! PostgreSQL database) with one embedded worker by default, until Ctrl-C.
//!
//! Settings come from flags, then environment variables, then the
//! `[serve]` table of a TOML `--config` file, then the defaults (the first
//! that sets a value wins; a token list is taken whole from one source).
//! [`ConfigFile`] reads that file for `serve` and `worker` alike: unknown
//! keys are errors, and every error names the file and the key.

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use serde::de::DeserializeOwned;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;
use switchpush_server::store::Database;

#[derive(Args)]
pub struct ServeArgs {
    /// A TOML file whose [serve] table holds these settings (env
    /// SWITCHPUSH_CONFIG); flags and environment variables override it.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// gRPC listen address [default: 127.0.0.1:50051] (env
    /// SWITCHPUSH_GRPC_ADDR).
    #[arg(long = "grpc-addr")]
    grpc_addr: Option<SocketAddr>,
    /// REST listen address [default: 127.0.0.1:8080] (env
    /// SWITCHPUSH_HTTP_ADDR).
    #[arg(long = "http-addr")]
    http_addr: Option<SocketAddr>,
    /// The database: an SQLite file (created when missing) or
    /// `sqlite://PATH`, or `postgres://USER:PASSWORD@HOST:PORT/DATABASE`,
    /// which several servers may share [default: switchpush.db] (env
    /// SWITCHPUSH_DB).
    #[arg(long, value_name = "PATH_OR_URL")]
    db: Option<String>,
    /// Keep model weights and checkpoints above 1 MiB as files in this
    /// directory (shared by every server on the database), the database
    /// keeping their sha256 [default: all in the database] (env
    /// SWITCHPUSH_BLOB_DIR).
    #[arg(long = "blob-dir", value_name = "DIR")]
    blob_dir: Option<PathBuf>,
    /// A client bearer token (repeatable; env SWITCHPUSH_CLIENT_TOKENS,
    /// comma-separated). None: the client API is open (loopback only).
    #[arg(long = "client-token", value_name = "T")]
    client_tokens: Vec<String>,
    /// A worker bearer token (repeatable; env SWITCHPUSH_WORKER_TOKENS).
    #[arg(long = "worker-token", value_name = "T")]
    worker_tokens: Vec<String>,
    /// A token an operator types to HALT a cell from the dashboard
    /// (repeatable; env SWITCHPUSH_OPERATOR_TOKENS). None: any client may.
    #[arg(long = "operator-token", value_name = "T")]
    operator_tokens: Vec<String>,
    /// Do not start the embedded worker.
    #[arg(long = "no-worker")]
    no_worker: bool,
    /// Concurrent tasks of the embedded worker [default: 1].
    #[arg(long = "worker-slots")]
    worker_slots: Option<usize>,
    /// The embedded worker's memory limit (MiB), 256 to 1048576: it runs as
    /// a child process, and a job that allocates past this fails there,
    /// not in the server [default: half the machine's memory].
    #[arg(long = "worker-memory-mb", value_name = "MIB")]
    worker_memory_mb: Option<u64>,
    /// Lease length (s) when a worker asks for the default, 1 to 600
    /// [default: 30].
    #[arg(long = "lease-seconds")]
    lease_seconds: Option<u32>,
    /// A task whose lease lapses this many times fails [default: 3].
    #[arg(long = "max-attempts")]
    max_attempts: Option<u32>,
    /// Where the embedded worker finds the cells on zenoh: endpoints
    /// [default: connect to tcp/127.0.0.1:7447], multicast scouting, a
    /// zenoh configuration file and TLS (as `switchpush worker`).
    #[command(flatten)]
    zenoh: super::live::ZenohArgs,
}

/// Reads environment variables (injectable for tests).
pub type Env<'a> = &'a dyn Fn(&str) -> Option<String>;

/// The process environment; an empty variable counts as unset.
pub fn process_env(var: &str) -> Option<String> {
    std::env::var(var).ok().filter(|v| !v.is_empty())
}

/// A variable parsed, naming it on error.
pub fn env_parse<T: std::str::FromStr>(env: Env, var: &str) -> Result<Option<T>>
where
    T::Err: std::fmt::Display,
{
    match env(var) {
        None => Ok(None),
        Some(v) => v.trim().parse().map(Some).map_err(|e| anyhow!("{var}: {v:?}: {e}")),
    }
}

/// The flag's value, else the variable's (read only without the flag).
pub fn flag_or_env<T: std::str::FromStr>(flag: Option<T>, env: Env, var: &str) -> Result<Option<T>>
where
    T::Err: std::fmt::Display,
{
    match flag {
        Some(v) => Ok(Some(v)),
        None => env_parse(env, var),
    }
}

/// A comma-separated list variable (empty items dropped).
fn env_list(env: Env, var: &str) -> Option<Vec<String>> {
    let items: Vec<String> = env(var)?
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(String::from)
        .collect();
    (!items.is_empty()).then_some(items)
}

/// One table (`[serve]` or `[worker]`) of a `--config` TOML file. Its keys
/// are taken one by one with [`ConfigFile::take`]; [`ConfigFile::finish`]
/// refuses any left over.
pub struct ConfigFile {
    path: PathBuf,
    section: &'static str,
    table: toml::Table,
}

/// The tables a config file may have.
const SECTIONS: [&str; 2] = ["serve", "worker"];

impl ConfigFile {
    /// Reads `path` and takes its `section` table (empty when absent).
    /// Top-level keys other than `[serve]` and `[worker]` are errors.
    pub fn load(path: &Path, section: &'static str) -> Result<ConfigFile> {
        let text = std::fs::read_to_string(path).with_context(|| format!("--config {}", path.display()))?;
        ConfigFile::parse(&text, path, section)
    }

    /// As [`ConfigFile::load`], from the file's text.
    pub fn parse(text: &str, path: &Path, section: &'static str) -> Result<ConfigFile> {
        let shown = path.display();
        let mut doc: toml::Table = text.parse().map_err(|e| anyhow!("{shown}: {e}"))?;
        if let Some(k) = doc.keys().find(|k| !SECTIONS.contains(&k.as_str())) {
            bail!("{shown}: {k}: unknown key (a config file has a [serve] and a [worker] table)");
        }
        for (k, v) in &doc {
            if !v.is_table() {
                bail!("{shown}: {k}: must be a table ([{k}]), not a {}", v.type_str());
            }
        }
        let table = match doc.remove(section) {
            Some(toml::Value::Table(t)) => t,
            _ => toml::Table::new(),
        };
        Ok(ConfigFile {
            path: path.to_path_buf(),
            section,
            table,
        })
    }

    /// The value of `key`, if the table has it.
    pub fn take<T: DeserializeOwned>(&mut self, key: &str) -> Result<Option<T>> {
        match self.table.remove(key) {
            None => Ok(None),
            Some(v) => v.try_into().map(Some).map_err(|e: toml::de::Error| {
                anyhow!(
                    "{}: {}.{key}: {}",
                    self.path.display(),
                    self.section,
                    e.message().trim()
                )
            }),
        }
    }

    /// Refuses keys not taken; `known` lists the keys for the message.
    pub fn finish(self, known: &[&str]) -> Result<()> {
        match self.table.keys().next() {
            None => Ok(()),
            Some(k) => bail!(
                "{}: {}.{k}: unknown key (known keys: {})",
                self.path.display(),
                self.section,
                known.join(", ")
            ),
        }
    }
}

/// The config file named by `flag` or SWITCHPUSH_CONFIG, if any.
pub fn config_file(flag: Option<&Path>, env: Env, section: &'static str) -> Result<Option<ConfigFile>> {
    match flag
        .map(Path::to_path_buf)
        .or_else(|| env("SWITCHPUSH_CONFIG").map(PathBuf::from))
    {
        Some(p) => ConfigFile::load(&p, section).map(Some),
        None => Ok(None),
    }
}

/// The `[serve]` table's keys.
#[derive(Default)]
struct ServeFile {
    grpc_addr: Option<SocketAddr>,
    http_addr: Option<SocketAddr>,
    db: Option<String>,
    blob_dir: Option<PathBuf>,
    client_tokens: Option<Vec<String>>,
    worker_tokens: Option<Vec<String>>,
    operator_tokens: Option<Vec<String>>,
    embedded_worker: Option<bool>,
    worker_slots: Option<usize>,
    worker_memory_mb: Option<u64>,
    lease_seconds: Option<u32>,
    max_attempts: Option<u32>,
}

const SERVE_KEYS: [&str; 12] = [
    "grpc_addr",
    "http_addr",
    "db",
    "blob_dir",
    "client_tokens",
    "worker_tokens",
    "operator_tokens",
    "embedded_worker",
    "worker_slots",
    "worker_memory_mb",
    "lease_seconds",
    "max_attempts",
];

impl ServeFile {
    fn read(mut f: ConfigFile) -> Result<ServeFile> {
        let s = ServeFile {
            grpc_addr: f.take("grpc_addr")?,
            http_addr: f.take("http_addr")?,
            db: f.take("db")?,
            blob_dir: f.take("blob_dir")?,
            client_tokens: f.take("client_tokens")?,
            worker_tokens: f.take("worker_tokens")?,
            operator_tokens: f.take("operator_tokens")?,
            embedded_worker: f.take("embedded_worker")?,
            worker_slots: f.take("worker_slots")?,
            worker_memory_mb: f.take("worker_memory_mb")?,
            lease_seconds: f.take("lease_seconds")?,
            max_attempts: f.take("max_attempts")?,
        };
        f.finish(&SERVE_KEYS)?;
        Ok(s)
    }
}

/// `serve`'s settings, resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeSettings {
    pub grpc_addr: SocketAddr,
    pub http_addr: SocketAddr,
    pub db: Database,
    pub blob_dir: Option<PathBuf>,
    pub client_tokens: Vec<String>,
    pub worker_tokens: Vec<String>,
    pub operator_tokens: Vec<String>,
    pub embedded_worker: bool,
    pub worker_slots: usize,
    /// The embedded worker's memory limit (MiB); `None`: none (the
    /// machine's memory could not be read).
    pub worker_memory_mb: Option<u64>,
    pub lease_seconds: u32,
    pub max_attempts: u32,
    /// The embedded worker's zenoh session (cells).
    pub zenoh: switchpush_cell::ZenohOptions,
    /// The same as `switchpush worker` flags, for the embedded worker's
    /// command line.
    pub zenoh_args: Vec<String>,
}

/// Flags > environment > config file > defaults.
pub fn settings(a: &ServeArgs, env: Env) -> Result<ServeSettings> {
    let file = match config_file(a.config.as_deref(), env, "serve")? {
        Some(f) => ServeFile::read(f)?,
        None => ServeFile::default(),
    };
    let nonempty = |v: &[String]| (!v.is_empty()).then(|| v.to_vec());
    let s = ServeSettings {
        grpc_addr: flag_or_env(a.grpc_addr, env, "SWITCHPUSH_GRPC_ADDR")?
            .or(file.grpc_addr)
            .unwrap_or_else(|| SocketAddr::from(([127, 0, 0, 1], 50051))),
        http_addr: flag_or_env(a.http_addr, env, "SWITCHPUSH_HTTP_ADDR")?
            .or(file.http_addr)
            .unwrap_or_else(|| SocketAddr::from(([127, 0, 0, 1], 8080))),
        db: match (a.db.clone(), env("SWITCHPUSH_DB"), file.db) {
            (Some(d), _, _) => Database::parse(&d).context("--db")?,
            (None, Some(d), _) => Database::parse(&d).context("SWITCHPUSH_DB")?,
            (None, None, Some(d)) => Database::parse(&d).context("the config file's [serve] db")?,
            (None, None, None) => Database::Sqlite(PathBuf::from("switchpush.db")),
        },
        blob_dir: a
            .blob_dir
            .clone()
            .or_else(|| env("SWITCHPUSH_BLOB_DIR").map(PathBuf::from))
            .or(file.blob_dir),
        client_tokens: nonempty(&a.client_tokens)
            .or_else(|| env_list(env, "SWITCHPUSH_CLIENT_TOKENS"))
            .or(file.client_tokens)
            .unwrap_or_default(),
        worker_tokens: nonempty(&a.worker_tokens)
            .or_else(|| env_list(env, "SWITCHPUSH_WORKER_TOKENS"))
            .or(file.worker_tokens)
            .unwrap_or_default(),
        operator_tokens: nonempty(&a.operator_tokens)
            .or_else(|| env_list(env, "SWITCHPUSH_OPERATOR_TOKENS"))
            .or(file.operator_tokens)
            .unwrap_or_default(),
        embedded_worker: !a.no_worker && file.embedded_worker.unwrap_or(true),
        zenoh: a.zenoh.controller(),
        zenoh_args: a.zenoh.to_args(),
        worker_slots: a.worker_slots.or(file.worker_slots).unwrap_or(1),
        worker_memory_mb: a
            .worker_memory_mb
            .or(file.worker_memory_mb)
            .or_else(|| machine_memory_mb().map(|m| (m / 2).clamp(MIN_WORKER_MEMORY_MB, MAX_WORKER_MEMORY_MB))),
        lease_seconds: a.lease_seconds.or(file.lease_seconds).unwrap_or(30),
        max_attempts: a.max_attempts.or(file.max_attempts).unwrap_or(3),
    };
    if s.worker_slots == 0 {
        bail!("worker_slots (--worker-slots): must be at least 1");
    }
    if let Some(m) = s.worker_memory_mb
        && !(MIN_WORKER_MEMORY_MB..=MAX_WORKER_MEMORY_MB).contains(&m)
    {
        bail!(
            "worker_memory_mb (--worker-memory-mb): must be {MIN_WORKER_MEMORY_MB} to {MAX_WORKER_MEMORY_MB} MiB, got {m}"
        );
    }
    if !(1..=600).contains(&s.lease_seconds) {
        bail!(
            "lease_seconds (--lease-seconds): must be 1 to 600, got {}",
            s.lease_seconds
        );
    }
    if s.max_attempts == 0 {
        bail!("max_attempts (--max-attempts): must be at least 1");
    }
    if s.embedded_worker {
        s.zenoh.to_config().context("zenoh (--zenoh-*)")?;
    }
    Ok(s)
}

/// Bounds of the embedded worker's memory limit (MiB), as `worker
/// --memory-limit-mb` takes them.
const MIN_WORKER_MEMORY_MB: u64 = 256;
const MAX_WORKER_MEMORY_MB: u64 = 1 << 20;

/// The machine's memory (MiB) from /proc/meminfo's MemTotal.
fn machine_memory_mb() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    mem_total_mb(&text)
}

fn mem_total_mb(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line
        .trim_start_matches("MemTotal:")
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kib / 1024)
}

/// Logs of the server and the worker on stderr: `RUST_LOG` sets the
/// filter (e.g. `debug`, `switchpush_server=debug,info`); `info` without it.
pub fn init_tracing() {
    init_tracing_or("info");
}

/// Logs on stderr: `RUST_LOG` sets the filter, `default` without it (or
/// when it does not parse); colours only when stderr is a terminal.
pub fn init_tracing_or(default: &str) {
    use tracing_subscriber::EnvFilter;
    let filter = match std::env::var("RUST_LOG") {
        Ok(v) if !v.trim().is_empty() => EnvFilter::try_new(&v).unwrap_or_else(|e| {
            eprintln!("warning: RUST_LOG={v:?}: {e}; logging at {default}");
            EnvFilter::new(default)
        }),
        _ => EnvFilter::new(default),
    };
    // Colour only on a terminal: a log redirected to a file stays plain.
    use std::io::IsTerminal;
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .try_init();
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

/// The embedded worker's command line: `switchpush worker --supervised`
/// with this server's address, lease and slots, the zenoh flags `serve` was
/// given, and the first worker token in its environment.
fn embedded_worker(s: &ServeSettings, tokens: &[String], grpc_addr: SocketAddr) -> super::embedded::ChildSpec {
    let server = format!("http://{}", dial_addr(grpc_addr));
    let worker_id = format!("embedded-{}", std::process::id());
    // The server's lease length, heartbeating well within it.
    let heartbeat = Duration::from_secs(5).min(Duration::from_secs(s.lease_seconds.into()) / 3);
    let mut args: Vec<String> = [
        "worker",
        "--supervised",
        "--server",
        &server,
        "--slots",
        &s.worker_slots.to_string(),
        "--lease-seconds",
        &s.lease_seconds.to_string(),
        "--heartbeat-seconds",
        &heartbeat.as_secs_f64().to_string(),
        // A single-machine install runs live episodes too, on cells that
        // listen on tcp/127.0.0.1:7447 (e.g. `switchpush cell-sim`), on a
        // live slot of its own (training never takes it).
        "--live",
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    if let Some(m) = s.worker_memory_mb {
        args.extend(["--memory-limit-mb".to_string(), m.to_string()]);
    }
    args.extend(s.zenoh_args.iter().cloned());
    let token = tokens.first().cloned();
    let mut env = vec![("SWITCHPUSH_WORKER_TOKEN".to_string(), token.clone().unwrap_or_default())];
    // The child takes its settings from these flags alone, not from a
    // config file or variables meant for `serve`.
    env.push(("SWITCHPUSH_CONFIG".to_string(), String::new()));
    super::embedded::ChildSpec {
        program: std::env::current_exe().unwrap_or_else(|_| PathBuf::from("switchpush")),
        args,
        env,
        server,
        token,
        worker_id,
    }
}

pub fn run(a: ServeArgs) -> Result<()> {
    let s = settings(&a, &process_env)?;
    init_tracing();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(serve(s))
}

async fn serve(s: ServeSettings) -> Result<()> {
    let mut config = switchpush_server::ServerConfig::new(&s.db);
    config.blob_dir = s.blob_dir.clone();
    config.client_tokens = s.client_tokens.clone();
    config.worker_tokens = s.worker_tokens.clone();
    config.operator_tokens = s.operator_tokens.clone();
    config.default_lease_seconds = s.lease_seconds;
    config.max_attempts = s.max_attempts;
    let grpc = tokio::net::TcpListener::bind(s.grpc_addr)
        .await
        .with_context(|| format!("grpc_addr (--grpc-addr) {}", s.grpc_addr))?;
    let http = tokio::net::TcpListener::bind(s.http_addr)
        .await
        .with_context(|| format!("http_addr (--http-addr) {}", s.http_addr))?;
    let (grpc_addr, http_addr) = (grpc.local_addr()?, http.local_addr()?);
    let worker = s
        .embedded_worker
        .then(|| embedded_worker(&s, &config.worker_tokens, grpc_addr));
    let open = config.client_tokens.is_empty() || config.worker_tokens.is_empty();

    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let wait = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        let _ = rx.wait_for(|s| *s).await;
    };
    let mut server = tokio::spawn(switchpush_server::serve(config, grpc, http, wait(stop_rx.clone())));
    println!(
        "switchpush serving gRPC on {grpc_addr}, the dashboard on http://{http_addr}/, REST on http://{http_addr}/api/v1, database {}",
        s.db
    );
    if open {
        println!("warning: no client and/or worker tokens configured: running without authentication (loopback only)");
    }
    let worker = worker.map(|w| {
        println!(
            "embedded worker: {} training slot(s), 1 live slot, memory limit {}, as a supervised child process",
            s.worker_slots,
            s.worker_memory_mb.map_or("none".to_string(), |m| format!("{m} MiB"))
        );
        super::embedded::Supervisor::start(w, tokio::runtime::Handle::current())
    });
    let worker = worker
        .transpose()
        .context("starting the embedded worker's supervisor")?;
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
    if let Some(w) = worker {
        // Its stdin closes; it has 10 s to stop before it is killed.
        tokio::task::spawn_blocking(move || w.stop())
            .await
            .context("stopping the embedded worker")?;
    }
    tokio::time::timeout(Duration::from_secs(30), server)
        .await
        .context("the server did not stop within 30 s")?
        .context("server task")??;
    println!("stopped");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use std::collections::HashMap;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: ServeArgs,
    }

    fn args(flags: &[&str]) -> ServeArgs {
        Cli::try_parse_from(std::iter::once("serve").chain(flags.iter().copied()))
            .unwrap()
            .a
    }

    /// A config file in a fresh temporary folder.
    fn file(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("switchpush-serve-config-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("switchpush.toml");
        std::fs::write(&p, text).unwrap();
        p
    }

    fn env_of(vars: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> + use<> {
        let m: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        move |k: &str| m.get(k).cloned()
    }

    #[test]
    fn flags_beat_environment_beats_file_beats_defaults() {
        let p = file(
            "precedence",
            r#"
[serve]
grpc_addr = "127.0.0.1:7001"
http_addr = "127.0.0.1:7002"
db = "from-file.db"
client_tokens = ["file-client"]
worker_tokens = ["file-worker"]
worker_slots = 3
lease_seconds = 12

[worker]
server = "http://ignored-by-serve:1"
"#,
        );
        let path = p.to_str().unwrap();
        let env = env_of(&[
            ("SWITCHPUSH_HTTP_ADDR", "127.0.0.1:8002"),
            ("SWITCHPUSH_DB", "from-env.db"),
            ("SWITCHPUSH_CLIENT_TOKENS", "env-a, env-b"),
        ]);
        let s = settings(
            &args(&["--config", path, "--db", "from-flag.db", "--worker-slots", "2"]),
            &env,
        )
        .unwrap();
        // The flag wins over the environment and the file.
        assert_eq!(s.db, Database::Sqlite(PathBuf::from("from-flag.db")));
        assert_eq!(s.worker_slots, 2);
        // The environment wins over the file.
        assert_eq!(s.http_addr, "127.0.0.1:8002".parse().unwrap());
        assert_eq!(s.client_tokens, ["env-a", "env-b"]);
        // The file wins over the defaults.
        assert_eq!(s.grpc_addr, "127.0.0.1:7001".parse().unwrap());
        assert_eq!(s.worker_tokens, ["file-worker"]);
        assert_eq!(s.lease_seconds, 12);
        // The defaults fill the rest.
        assert_eq!(s.max_attempts, 3);
        assert!(s.embedded_worker);
        // A flag list replaces the environment's.
        let s = settings(&args(&["--config", path, "--client-token", "flag-c"]), &env).unwrap();
        assert_eq!(s.client_tokens, ["flag-c"]);
        // SWITCHPUSH_CONFIG names the file when --config does not.
        let env = env_of(&[("SWITCHPUSH_CONFIG", path)]);
        assert_eq!(
            settings(&args(&[]), &env).unwrap().db,
            Database::Sqlite(PathBuf::from("from-file.db"))
        );
        // Nothing at all: the defaults.
        let s = settings(&args(&[]), &env_of(&[])).unwrap();
        assert_eq!(s.grpc_addr, "127.0.0.1:50051".parse().unwrap());
        assert_eq!(s.http_addr, "127.0.0.1:8080".parse().unwrap());
        assert_eq!(s.db, Database::Sqlite(PathBuf::from("switchpush.db")));
        assert!(s.client_tokens.is_empty() && s.worker_tokens.is_empty());
        assert_eq!((s.worker_slots, s.lease_seconds, s.max_attempts), (1, 30, 3));
        let _ = std::fs::remove_dir_all(p.parent().unwrap());
    }

    #[test]
    fn config_errors_name_the_file_and_the_key() {
        let err = |name: &str, text: &str| {
            let p = file(name, text);
            let e = settings(&args(&["--config", p.to_str().unwrap()]), &env_of(&[])).unwrap_err();
            let _ = std::fs::remove_dir_all(p.parent().unwrap());
            (p.display().to_string(), format!("{e:#}"))
        };
        let (p, e) = err("unknown", "[serve]\ngrpc_addr = \"127.0.0.1:1\"\nworker_slot = 2\n");
        assert!(e.starts_with(&format!("{p}: serve.worker_slot: unknown key")), "{e}");
        assert!(e.contains("worker_slots"), "{e}");
        let (p, e) = err("type", "[serve]\nworker_slots = \"two\"\n");
        assert!(e.starts_with(&format!("{p}: serve.worker_slots: ")), "{e}");
        let (p, e) = err("addr", "[serve]\ngrpc_addr = \"localhost\"\n");
        assert!(e.starts_with(&format!("{p}: serve.grpc_addr: ")), "{e}");
        let (p, e) = err("section", "[server]\ndb = \"x.db\"\n");
        assert!(e.starts_with(&format!("{p}: server: unknown key")), "{e}");
        let (p, e) = err("syntax", "[serve\n");
        assert!(e.starts_with(&format!("{p}: ")), "{e}");
        let e = settings(&args(&["--config", "/nonexistent/switchpush.toml"]), &env_of(&[])).unwrap_err();
        assert!(
            format!("{e:#}").starts_with("--config /nonexistent/switchpush.toml: "),
            "{e:#}"
        );
        // An environment variable that does not parse is named too.
        let e = settings(&args(&[]), &env_of(&[("SWITCHPUSH_GRPC_ADDR", "nope")])).unwrap_err();
        assert!(e.to_string().starts_with("SWITCHPUSH_GRPC_ADDR: "), "{e}");
        let e = settings(&args(&["--worker-memory-mb", "8"]), &env_of(&[])).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("worker_memory_mb (--worker-memory-mb): must be 256 to"),
            "{e}"
        );
    }

    #[test]
    fn the_embedded_worker_is_limited_to_half_the_machine_by_default() {
        assert_eq!(
            mem_total_mb("MemTotal:       24576000 kB\nMemFree: 1 kB\n"),
            Some(24000)
        );
        assert_eq!(mem_total_mb("MemFree: 1 kB\n"), None);
        let s = settings(&args(&[]), &env_of(&[])).unwrap();
        let half = machine_memory_mb().map(|m| (m / 2).clamp(256, 1 << 20));
        assert!(half.is_some(), "/proc/meminfo has MemTotal on Linux");
        assert_eq!(s.worker_memory_mb, half);
        let s = settings(&args(&["--worker-memory-mb", "512"]), &env_of(&[])).unwrap();
        assert_eq!(s.worker_memory_mb, Some(512));
    }

    #[test]
    fn the_embedded_worker_gets_the_servers_lease_slots_and_zenoh_flags() {
        let s = settings(
            &args(&[
                "--worker-slots",
                "2",
                "--lease-seconds",
                "9",
                "--zenoh-connect",
                "tcp/127.0.0.1:7999",
                "--worker-memory-mb",
                "900",
            ]),
            &env_of(&[]),
        )
        .unwrap();
        let spec = embedded_worker(&s, &["w-secret".to_string()], "0.0.0.0:5005".parse().unwrap());
        let a = spec.args.join(" ");
        assert!(
            a.starts_with("worker --supervised --server http://127.0.0.1:5005 --slots 2"),
            "{a}"
        );
        // Each child leases as embedded-PID.N (the supervisor adds --id).
        assert!(!a.contains("--id"), "{a}");
        assert_eq!(spec.worker_id, format!("embedded-{}", std::process::id()));
        for want in [
            "--lease-seconds 9",
            "--heartbeat-seconds 3",
            "--live",
            "--memory-limit-mb 900",
            "--zenoh-connect tcp/127.0.0.1:7999",
        ] {
            assert!(a.contains(want), "{want}: {a}");
        }
        // The token is in the environment, not on the command line.
        assert!(!a.contains("w-secret"), "{a}");
        assert!(
            spec.env
                .contains(&("SWITCHPUSH_WORKER_TOKEN".to_string(), "w-secret".to_string()))
        );
        assert_eq!(spec.token.as_deref(), Some("w-secret"));
        assert_eq!(spec.server, "http://127.0.0.1:5005");
    }

    #[test]
    fn db_takes_a_postgres_url_and_a_bad_one_names_where_it_came_from() {
        let url = "postgres://sp:pw@127.0.0.1:5432/switchpush";
        let s = settings(&args(&[]), &env_of(&[("SWITCHPUSH_DB", url)])).unwrap();
        assert_eq!(s.db, Database::Postgres(url.into()));
        let e = settings(&args(&["--db", "mysql://u@h/x"]), &env_of(&[])).unwrap_err();
        let e = format!("{e:#}");
        assert!(e.starts_with("--db: db: mysql:// is not a database"), "{e}");
        let e = settings(&args(&[]), &env_of(&[("SWITCHPUSH_DB", "postgres://u:pw@h:x/db")])).unwrap_err();
        let e = format!("{e:#}");
        assert!(e.starts_with("SWITCHPUSH_DB: db: "), "{e}");
        assert!(!e.contains("pw"), "the password is not echoed: {e}");
    }
}
