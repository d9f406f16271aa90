//! A zenoh configuration that is safe by default, and secure when asked.
//!
//! zenoh 1.x's default peer listens on every interface and scouts for
//! peers by UDP multicast (DESIGN.md, "Known facts"). Here a session is a
//! peer that listens only where it is told (loopback by default), connects
//! only where it is told, and scouts by multicast only when asked to.
//!
//! Security is zenoh's own (docs/cell-protocol.md, "Deployment"): a zenoh
//! JSON5 configuration file ([`ZenohOptions::config_file`]: TLS, user-
//! password authentication, access control, a router to connect to, ...)
//! and, for the common case, [`TlsFiles`]: mutual TLS with one CA, one
//! certificate and its key.
//!
//! What overrides what, from weakest to strongest:
//! 1. zenoh's own defaults;
//! 2. switchpush's defaults: peer mode, the default endpoint (a controller
//!    connects to, a cell listens on, `tcp/127.0.0.1:7447`), multicast
//!    scouting off, and a transmission queue of [`TX_QUEUE_BATCHES`]
//!    batches for data (zenoh's default is 2);
//! 3. the configuration file: every key it sets wins over 1 and 2 (if it
//!    sets `connect/endpoints` or `listen/endpoints`, switchpush's default
//!    endpoints are dropped, both of them);
//! 4. endpoints given explicitly ([`ZenohOptions::default_endpoints`]
//!    false), `multicast_scouting = true`, and [`TlsFiles`]: they win over
//!    the file.

use crate::codec::CellError;
use std::path::{Path, PathBuf};

/// Where a cell listens by default, and where controllers connect by default.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// The default endpoint with TLS ([`TlsFiles`] given, no endpoint given).
pub const DEFAULT_TLS_ENDPOINT: &str = "tls/127.0.0.1:7447";

/// Batches in a link's transmission queue for data publications
/// (`transport/link/tx/queue/size/data`; zenoh allows 1 to 16, default 2).
///
/// Every publication of the cell protocol is express, and an express
/// message takes a batch to itself. A cell's tick can publish three at
/// once (mocap, pusher state, heartbeat), and after the machine stalls
/// its physics loop catches up with a burst; with zenoh's 2 batches the
/// third message waits for the transmission task, and on a loaded machine
/// a dropping publication (`put`'s default) is lost after 1 ms, a blocking
/// one (the controller's PUSH_STEPs) holds its thread. Sixteen batches
/// absorb such bursts; batches are allocated lazily, so an idle link costs
/// nothing more.
pub const TX_QUEUE_BATCHES: u32 = 16;

/// Mutual TLS from PEM files: the CA that signs every party's certificate,
/// this party's certificate and its private key. With them every link is
/// TLS (`transport/link/protocols = ["tls"]`: no plain TCP link is opened
/// or accepted), both ends present a certificate signed by the CA
/// (`enable_mtls`), and a connecting party checks that the listener's
/// certificate names the host of the endpoint (a DNS name, or an IP address
/// SAN for `tls/127.0.0.1:…`). zenoh's access control can then tell the
/// parties apart by their certificates' common names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// The CA certificate (PEM) that signed every party's certificate.
    pub ca: PathBuf,
    /// This party's certificate (PEM), signed by the CA.
    pub cert: PathBuf,
    /// This party's private key (PEM, PKCS#8, RSA or SEC1).
    pub key: PathBuf,
}

/// Endpoints, discovery and security of a zenoh session.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ZenohOptions {
    /// Endpoints to connect to (e.g. `tcp/127.0.0.1:7447`, a router).
    pub connect: Vec<String>,
    /// Endpoints to listen on. Empty: listen nowhere.
    pub listen: Vec<String>,
    /// UDP multicast scouting. Off unless asked for.
    pub multicast_scouting: bool,
    /// Whether `connect` and `listen` are switchpush's defaults (which a
    /// configuration file that names endpoints replaces) rather than
    /// given (which override the file). With [`TlsFiles`], default
    /// `tcp/` endpoints become `tls/` ones.
    pub default_endpoints: bool,
    /// A zenoh JSON5 configuration file laid over switchpush's defaults
    /// (module docs).
    pub config_file: Option<PathBuf>,
    /// Mutual TLS (module docs); wins over the file.
    pub tls: Option<TlsFiles>,
}

/// Whether the JSON value `v` has a value at the zenoh key `path` (`a/b`).
fn sets(v: &serde_json::Value, path: &str) -> bool {
    let mut cur = v;
    for part in path.split('/') {
        match cur.get(part) {
            Some(next) => cur = next,
            None => return false,
        }
    }
    true
}

fn check_endpoints(field: &str, list: &[String], tls: bool) -> Result<(), CellError> {
    for e in list {
        let ok = e
            .split_once('/')
            .is_some_and(|(proto, addr)| !proto.is_empty() && !addr.is_empty());
        if !ok {
            return Err(CellError::invalid(
                field,
                format!("{e:?} is not an endpoint like tcp/127.0.0.1:7447"),
            ));
        }
        if tls && !e.starts_with("tls/") {
            return Err(CellError::invalid(
                field,
                format!("{e:?}: with TLS (--zenoh-tls-*) every endpoint must be tls/, e.g. tls/127.0.0.1:7447"),
            ));
        }
    }
    Ok(())
}

fn readable(field: &str, path: &Path) -> Result<String, CellError> {
    std::fs::metadata(path).map_err(|e| CellError::invalid(field, format!("{}: {e}", path.display())))?;
    path.to_str()
        .map(str::to_string)
        .ok_or_else(|| CellError::invalid(field, format!("{}: not a UTF-8 path", path.display())))
}

impl ZenohOptions {
    /// A controller's defaults: connect to the local cell or router.
    pub fn controller() -> ZenohOptions {
        ZenohOptions {
            connect: vec![DEFAULT_ENDPOINT.into()],
            default_endpoints: true,
            ..Default::default()
        }
    }

    /// A cell's defaults: listen on loopback.
    pub fn cell() -> ZenohOptions {
        ZenohOptions {
            listen: vec![DEFAULT_ENDPOINT.into()],
            default_endpoints: true,
            ..Default::default()
        }
    }

    /// The endpoints the session will use, before the configuration file
    /// (for messages): `connect`, `listen`, with TLS's `tls/` defaults.
    pub fn endpoints(&self) -> (Vec<String>, Vec<String>) {
        let fix = |v: &[String]| -> Vec<String> {
            if self.tls.is_some() && self.default_endpoints {
                v.iter()
                    .map(|e| match e.strip_prefix("tcp/") {
                        Some(rest) => format!("tls/{rest}"),
                        None => e.clone(),
                    })
                    .collect()
            } else {
                v.to_vec()
            }
        };
        (fix(&self.connect), fix(&self.listen))
    }

    /// The zenoh configuration (module docs: what overrides what).
    pub fn to_config(&self) -> Result<zenoh::Config, CellError> {
        let (connect, listen) = self.endpoints();
        let tls = self.tls.is_some();
        check_endpoints("zenoh.connect", &connect, tls)?;
        check_endpoints("zenoh.listen", &listen, tls)?;
        let (mut c, file) = match &self.config_file {
            None => (zenoh::Config::default(), serde_json::Value::Null),
            Some(path) => {
                let shown = path.display();
                let text = std::fs::read_to_string(path)
                    .map_err(|e| CellError::invalid("zenoh.config_file", format!("{shown}: {e}")))?;
                let v: serde_json::Value = json5::from_str(&text)
                    .map_err(|e| CellError::invalid("zenoh.config_file", format!("{shown}: not JSON5: {e}")))?;
                let c = zenoh::Config::from_file(path)
                    .map_err(|e| CellError::invalid("zenoh.config_file", format!("{shown}: {e}")))?;
                (c, v)
            }
        };
        let json = |v: &[String]| format!("[{}]", v.iter().map(|e| format!("{e:?}")).collect::<Vec<_>>().join(","));
        let mut set = |key: &str, value: String| {
            c.insert_json5(key, &value)
                .map_err(|e| CellError::Zenoh(format!("{key} = {value}: {e}")))
        };
        if !sets(&file, "mode") {
            set("mode", "\"peer\"".into())?;
        }
        if !sets(&file, "scouting/multicast/enabled") || self.multicast_scouting {
            set("scouting/multicast/enabled", self.multicast_scouting.to_string())?;
        }
        if !sets(&file, "transport/link/tx/queue/size/data") {
            set("transport/link/tx/queue/size/data", TX_QUEUE_BATCHES.to_string())?;
        }
        let file_endpoints = sets(&file, "connect/endpoints") || sets(&file, "listen/endpoints");
        if !(self.default_endpoints && file_endpoints) {
            set("connect/endpoints", json(&connect))?;
            set("listen/endpoints", json(&listen))?;
        }
        if let Some(t) = &self.tls {
            let ca = readable("zenoh.tls.ca (--zenoh-tls-ca)", &t.ca)?;
            let cert = readable("zenoh.tls.cert (--zenoh-tls-cert)", &t.cert)?;
            let key = readable("zenoh.tls.key (--zenoh-tls-key)", &t.key)?;
            let q = |s: &str| format!("{s:?}");
            set("transport/link/protocols", r#"["tls"]"#.into())?;
            set("transport/link/tls/root_ca_certificate", q(&ca))?;
            set("transport/link/tls/listen_certificate", q(&cert))?;
            set("transport/link/tls/listen_private_key", q(&key))?;
            set("transport/link/tls/connect_certificate", q(&cert))?;
            set("transport/link/tls/connect_private_key", q(&key))?;
            set("transport/link/tls/enable_mtls", "true".into())?;
        }
        Ok(c)
    }

    /// Opens a session with this configuration, blocking (for threads
    /// outside an async runtime).
    pub fn open_blocking(&self) -> Result<zenoh::Session, CellError> {
        use zenoh::Wait;
        zenoh::open(self.to_config()?)
            .wait()
            .map_err(|e| CellError::Zenoh(e.to_string()))
    }

    /// Opens a session with this configuration.
    pub async fn open(&self) -> Result<zenoh::Session, CellError> {
        zenoh::open(self.to_config()?)
            .await
            .map_err(|e| CellError::Zenoh(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_loopback_without_multicast() {
        let c = ZenohOptions::cell().to_config().unwrap();
        let s = format!("{c}");
        assert!(s.contains("tcp/127.0.0.1:7447"), "{s}");
        let multicast = c.get_json("scouting/multicast/enabled").unwrap();
        assert_eq!(multicast, "false");
        assert_eq!(c.get_json("listen/endpoints").unwrap(), r#"["tcp/127.0.0.1:7447"]"#);
        let ctl = ZenohOptions::controller().to_config().unwrap();
        assert_eq!(ctl.get_json("listen/endpoints").unwrap(), "[]");
        assert_eq!(ctl.get_json("mode").unwrap(), r#""peer""#);
        for c in [&c, &ctl] {
            assert_eq!(c.get_json("transport/link/tx/queue/size/data").unwrap(), "16");
        }
    }

    #[test]
    fn the_file_wins_over_defaults_and_flags_win_over_the_file() {
        let dir = std::env::temp_dir().join(format!("switchpush-zcfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("z.json5");
        std::fs::write(
            &file,
            r#"{ // a comment: JSON5
              mode: "client",
              connect: { endpoints: ["tcp/127.0.0.1:7999"] },
              scouting: { multicast: { enabled: true } },
              transport: { unicast: { open_timeout: 1234 }, link: { tx: { queue: { size: { data: 3 } } } } },
            }"#,
        )
        .unwrap();
        let mut o = ZenohOptions::controller();
        o.config_file = Some(file.clone());
        let c = o.to_config().unwrap();
        assert_eq!(c.get_json("mode").unwrap(), r#""client""#);
        assert_eq!(c.get_json("connect/endpoints").unwrap(), r#"["tcp/127.0.0.1:7999"]"#);
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "true");
        assert_eq!(c.get_json("transport/unicast/open_timeout").unwrap(), "1234");
        assert_eq!(c.get_json("transport/link/tx/queue/size/data").unwrap(), "3");
        // Explicit endpoints win over the file.
        o.connect = vec!["tcp/127.0.0.1:7000".into()];
        o.default_endpoints = false;
        let c = o.to_config().unwrap();
        assert_eq!(c.get_json("connect/endpoints").unwrap(), r#"["tcp/127.0.0.1:7000"]"#);
        // A file that says nothing of endpoints or scouting keeps ours.
        std::fs::write(&file, "{ transport: { unicast: { open_timeout: 1234 } } }").unwrap();
        let mut o = ZenohOptions::cell();
        o.config_file = Some(file.clone());
        let c = o.to_config().unwrap();
        assert_eq!(c.get_json("listen/endpoints").unwrap(), r#"["tcp/127.0.0.1:7447"]"#);
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("mode").unwrap(), r#""peer""#);
        assert_eq!(c.get_json("transport/link/tx/queue/size/data").unwrap(), "16");
        // Errors name the file.
        std::fs::write(&file, "{ nonsense_key: 1 }").unwrap();
        let e = o.to_config().unwrap_err().to_string();
        assert!(e.starts_with("zenoh.config_file: "), "{e}");
        o.config_file = Some(dir.join("missing.json5"));
        let e = o.to_config().unwrap_err().to_string();
        assert!(
            e.starts_with("zenoh.config_file: ") && e.contains("missing.json5"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn tls_makes_every_link_tls() {
        let dir = std::env::temp_dir().join(format!("switchpush-ztls-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Only their existence is checked here (tests/zenoh_security.rs
        // opens real TLS sessions).
        for f in ["ca.pem", "c.pem", "c.key"] {
            std::fs::write(dir.join(f), "-").unwrap();
        }
        let tls = TlsFiles {
            ca: dir.join("ca.pem"),
            cert: dir.join("c.pem"),
            key: dir.join("c.key"),
        };
        let mut o = ZenohOptions::controller();
        o.tls = Some(tls.clone());
        let c = o.to_config().unwrap();
        assert_eq!(c.get_json("connect/endpoints").unwrap(), r#"["tls/127.0.0.1:7447"]"#);
        assert_eq!(c.get_json("transport/link/protocols").unwrap(), r#"["tls"]"#);
        assert_eq!(c.get_json("transport/link/tls/enable_mtls").unwrap(), "true");
        // A plain TCP endpoint given with TLS would be a way around it.
        let o = ZenohOptions {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            tls: Some(tls.clone()),
            ..Default::default()
        };
        let e = o.to_config().unwrap_err().to_string();
        assert!(e.starts_with("zenoh.connect: \"tcp/127.0.0.1:7447\": with TLS"), "{e}");
        let o = ZenohOptions {
            connect: vec!["tls/127.0.0.1:7447".into()],
            tls: Some(TlsFiles {
                key: dir.join("nope.key"),
                ..tls
            }),
            ..Default::default()
        };
        let e = o.to_config().unwrap_err().to_string();
        assert!(e.starts_with("zenoh.tls.key (--zenoh-tls-key): "), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn bad_endpoints_name_the_field() {
        let o = ZenohOptions {
            connect: vec!["127.0.0.1:7447".into()],
            ..Default::default()
        };
        let e = o.to_config().unwrap_err().to_string();
        assert!(e.starts_with("zenoh.connect: \"127.0.0.1:7447\""), "{e}");
    }

    /// Two loopback peers exchange a message, with multicast off: the
    /// connection comes from the explicit endpoints alone.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn loopback_peers_talk() {
        use std::time::Duration;
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let ep = format!("tcp/127.0.0.1:{port}");
        let step = Duration::from_secs(10);
        let a = tokio::time::timeout(
            step,
            ZenohOptions {
                listen: vec![ep.clone()],
                ..Default::default()
            }
            .open(),
        )
        .await
        .unwrap()
        .unwrap();
        let b = tokio::time::timeout(
            step,
            ZenohOptions {
                connect: vec![ep],
                ..Default::default()
            }
            .open(),
        )
        .await
        .unwrap()
        .unwrap();
        let sub = a.declare_subscriber("switchpush/test/x").await.unwrap();
        let got = tokio::time::timeout(step, async {
            loop {
                b.put("switchpush/test/x", vec![1u8, 2, 3]).await.unwrap();
                if let Ok(Ok(s)) = tokio::time::timeout(Duration::from_millis(100), sub.recv_async()).await {
                    return s.payload().to_bytes().to_vec();
                }
            }
        })
        .await
        .unwrap();
        assert_eq!(got, vec![1, 2, 3]);
    }
}
