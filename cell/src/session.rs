//! A zenoh configuration that is safe by default.
//!
//! zenoh 1.x's default peer listens on every interface and scouts for
//! peers by UDP multicast (DESIGN.md, "Known facts"). Here a session is a
//! peer that listens only where it is told (loopback by default), connects
//! only where it is told, and scouts by multicast only when asked to.

use crate::codec::CellError;

/// Where a cell listens by default, and where controllers connect by default.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// Endpoints and discovery of a zenoh session.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ZenohOptions {
    /// Endpoints to connect to (e.g. `tcp/127.0.0.1:7447`, a router).
    pub connect: Vec<String>,
    /// Endpoints to listen on. Empty: listen nowhere.
    pub listen: Vec<String>,
    /// UDP multicast scouting. Off unless asked for.
    pub multicast_scouting: bool,
}

impl ZenohOptions {
    /// A controller's defaults: connect to the local cell or router.
    pub fn controller() -> ZenohOptions {
        ZenohOptions {
            connect: vec![DEFAULT_ENDPOINT.into()],
            ..Default::default()
        }
    }

    /// A cell's defaults: listen on loopback.
    pub fn cell() -> ZenohOptions {
        ZenohOptions {
            listen: vec![DEFAULT_ENDPOINT.into()],
            ..Default::default()
        }
    }

    /// The zenoh configuration: peer mode, exactly these endpoints,
    /// multicast scouting as asked.
    pub fn to_config(&self) -> Result<zenoh::Config, CellError> {
        for (field, list) in [("zenoh.connect", &self.connect), ("zenoh.listen", &self.listen)] {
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
            }
        }
        let json = |v: &[String]| format!("[{}]", v.iter().map(|e| format!("{e:?}")).collect::<Vec<_>>().join(","));
        let mut c = zenoh::Config::default();
        let mut set = |key: &str, value: String| {
            c.insert_json5(key, &value)
                .map_err(|e| CellError::Zenoh(format!("{key} = {value}: {e}")))
        };
        set("mode", "\"peer\"".into())?;
        set("connect/endpoints", json(&self.connect))?;
        set("listen/endpoints", json(&self.listen))?;
        set("scouting/multicast/enabled", self.multicast_scouting.to_string())?;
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
