//! The robot side of issue 11: zenoh's own security in front of a cell, and
//! exclusive control of a cell. Certificates are made here with rcgen (a CA,
//! one certificate per party, and a second "rogue" CA), in a temporary
//! folder; nothing leaves loopback and multicast scouting is off.
//!
//! - `untrusted_peers_cannot_connect_to_a_tls_cell`: a cell listening with
//!   mutual TLS and the access control of docs/zenoh/cell-peer.json5; a
//!   plain TCP peer, a peer whose certificate a rogue CA signed, and a TLS
//!   peer without a certificate never get a session (the cell has no peer,
//!   they see no heartbeat, their commands never reach it); an observer
//!   with the lab's certificate hears the cell but its commands and claims
//!   never reach it; a controller's certificate claims the cell.
//! - `behind_the_router_only_controllers_command_and_only_the_cell_publishes`:
//!   the router of docs/zenoh/router.json5 (run in-process), a cell and
//!   parties as docs/zenoh/client.json5 connects them: an authenticated
//!   observer that is not a controller cannot put commands or claims (the
//!   cell never sees them) nor publish a heartbeat in the cell's name (the
//!   controller never sees it); it still hears the cell. The controller
//!   claims the cell and runs.
//! - `a_second_controller_cannot_take_a_claimed_cell_but_its_halt_halts`:
//!   over TLS with docs/zenoh/cell-peer.json5, controller A runs an episode; controller B cannot open a link
//!   (the cell is claimed), its MOVE_TO is refused without disturbing A, and
//!   its HALT halts the cell within 200 ms, which ends A's episode with the
//!   reason naming B.
//! - `only_known_users_reach_a_cell_with_user_password_authentication`:
//!   zenoh's usrpwd authentication over plain TCP (a cell's dictionary of
//!   controllers, docs/cell-protocol.md "User-password"): a peer without
//!   credentials and one with a wrong password never get a session; the
//!   controller with its password hears the cell and claims it.
//! - `cell_check_passes_over_mutual_tls`: `switchpush cell-sim` and
//!   `switchpush cell-check` with `--zenoh-tls-*`: every check passes,
//!   including the claim checks, and the cell halts within 200 ms of a
//!   second controller's HALT.

mod common;

use common::{Killed, cell_check_passes};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};
use switchpush_cell::msg::{CellClaim, CellStatus, CommandMode, HaltCause, Heartbeat, PusherCommand};
use switchpush_cell::{CellKeys, TlsFiles, ZenohOptions, decode, encode};
use switchpush_core::executor::{EpisodeEnd, ExecConfig, GreedySelector};
use switchpush_core::{Object, Pose};
use switchpush_gateway_sim::{SimCell, SimCellConfig, SimCellHandle, free_loopback_endpoint};
use switchpush_worker::live::{CellLink, LiveConfig, run_live_episode};
use zenoh::Wait;

/// Runs `f` on a thread and fails the test if it takes longer than `limit`.
fn within<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(limit).expect("the step did not finish in time")
}

/// A CA, and certificates it signed for each party by common name, as PEM
/// files in a temporary folder (removed on drop); plus a rogue CA.
struct Pki {
    dir: PathBuf,
}

fn leaf_params(cn: &str) -> rcgen::CertificateParams {
    let mut p = rcgen::CertificateParams::new(vec!["localhost".to_string()]).unwrap();
    p.subject_alt_names
        .push(rcgen::SanType::IpAddress(std::net::IpAddr::from([127, 0, 0, 1])));
    p.distinguished_name = rcgen::DistinguishedName::new();
    p.distinguished_name.push(rcgen::DnType::CommonName, cn);
    p.extended_key_usages = vec![
        rcgen::ExtendedKeyUsagePurpose::ServerAuth,
        rcgen::ExtendedKeyUsagePurpose::ClientAuth,
    ];
    p.key_usages = vec![
        rcgen::KeyUsagePurpose::DigitalSignature,
        rcgen::KeyUsagePurpose::KeyEncipherment,
    ];
    p
}

fn ca(name: &str) -> (rcgen::Certificate, rcgen::Issuer<'static, rcgen::KeyPair>) {
    let key = rcgen::KeyPair::generate().unwrap();
    let mut p = rcgen::CertificateParams::new(Vec::<String>::new()).unwrap();
    p.distinguished_name = rcgen::DistinguishedName::new();
    p.distinguished_name.push(rcgen::DnType::CommonName, name);
    p.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    p.key_usages = vec![
        rcgen::KeyUsagePurpose::KeyCertSign,
        rcgen::KeyUsagePurpose::CrlSign,
        rcgen::KeyUsagePurpose::DigitalSignature,
    ];
    let cert = p.self_signed(&key).unwrap();
    (cert, rcgen::Issuer::new(p, key))
}

impl Pki {
    /// Certificates for `names` from the lab's CA, and `rogue` ones
    /// (same common names) from another CA.
    fn new(tag: &str, names: &[&str]) -> Pki {
        let dir = std::env::temp_dir().join(format!("switchpush-pki-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for (prefix, ca_name) in [("", "switchpush test CA"), ("rogue-", "a rogue CA")] {
            let (ca_cert, issuer) = ca(ca_name);
            std::fs::write(dir.join(format!("{prefix}ca.pem")), ca_cert.pem()).unwrap();
            for cn in names {
                let key = rcgen::KeyPair::generate().unwrap();
                let cert = leaf_params(cn).signed_by(&key, &issuer).unwrap();
                std::fs::write(dir.join(format!("{prefix}{cn}.pem")), cert.pem()).unwrap();
                std::fs::write(dir.join(format!("{prefix}{cn}.key")), key.serialize_pem()).unwrap();
            }
        }
        Pki { dir }
    }

    /// The files of `cn` (prefix "rogue-" for the rogue CA's), trusting the
    /// lab's CA.
    fn files(&self, cn: &str) -> TlsFiles {
        TlsFiles {
            ca: self.dir.join("ca.pem"),
            cert: self.dir.join(format!("{cn}.pem")),
            key: self.dir.join(format!("{cn}.key")),
        }
    }

    fn path(&self, name: &str) -> String {
        self.dir.join(name).to_str().unwrap().to_string()
    }
}

impl Drop for Pki {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn tls_endpoint() -> String {
    free_loopback_endpoint().unwrap().replacen("tcp/", "tls/", 1)
}

fn cell_config(id: &str) -> SimCellConfig {
    let mut c = SimCellConfig::new(id, Object::builtin("T").unwrap(), [0.1, 0.1, 0.0]);
    c.pusher_lifted = true;
    c
}

/// Heartbeats of `cell` received on `session`, into a channel.
fn heartbeats(session: &zenoh::Session, cell: &str) -> (zenoh::pubsub::Subscriber<()>, mpsc::Receiver<Heartbeat>) {
    let (tx, rx) = mpsc::channel();
    let sub = session
        .declare_subscriber(CellKeys::new(cell).unwrap().heartbeat)
        .callback(move |s| {
            if let Ok(h) = decode::<Heartbeat>(&s.payload().to_bytes()) {
                let _ = tx.send(h);
            }
        })
        .wait()
        .unwrap();
    (sub, rx)
}

fn command(controller: &str, seq: u64, mode: CommandMode, x: f64, y: f64) -> Vec<u8> {
    encode(&PusherCommand {
        seq,
        mode: mode as i32,
        x,
        y,
        speed: 0.05,
        controller: controller.into(),
        stamp: 0.0,
    })
}

/// Puts commands and a claim on the cell's keys for a while, as `who`.
fn try_to_command(session: &zenoh::Session, cell: &str, who: &str) {
    let k = CellKeys::new(cell).unwrap();
    for i in 0..20 {
        let _ = session
            .put(&k.command, command(who, 100 + i, CommandMode::MoveTo, 0.2, -0.2))
            .wait();
        let claim = CellClaim {
            controller: who.into(),
            release: false,
            stamp: 0.0,
        };
        let _ = session.put(&k.claim, encode(&claim)).wait();
        thread::sleep(Duration::from_millis(25));
    }
}

/// Every command and claim the cell handled, whatever it did with it.
fn handled(cell: &SimCellHandle) -> u64 {
    let s = cell.snapshot();
    s.commands_accepted
        + s.commands_ignored
        + s.commands_rejected
        + s.commands_refused
        + s.claims_granted
        + s.claims_refused
        + s.claims_released
        + s.payloads_dropped
}

/// `session` (`what` kind of peer) never got a session with `cell`: no
/// peer, no heartbeat heard, none of its commands or claims handled. Closes
/// it.
fn assert_shut_out(session: zenoh::Session, cell: &SimCellHandle, id: &str, what: &str) {
    let (_sub, hb) = heartbeats(&session, id);
    try_to_command(&session, id, "intruder");
    let peers = session.info().peers_zid().wait().count();
    assert_eq!(peers, 0, "{what}: connected to {peers} peer(s)");
    assert!(hb.try_recv().is_err(), "{what}: heard the cell");
    assert_eq!(
        handled(cell),
        0,
        "{what}: the cell saw its messages: {:?}",
        cell.snapshot()
    );
    within(Duration::from_secs(10), move || session.close().wait().unwrap());
}

/// A cell listening on `ep` over mutual TLS with the access control of
/// docs/zenoh/cell-peer.json5 (controllers worker-1 and worker-2, observer
/// dashboard).
fn peer_acl_cell(pki: &Pki, id: &str, ep: &str) -> SimCellHandle {
    let options = ZenohOptions {
        config_file: Some(docs_config(pki, "cell-peer.json5", id, ep, None)),
        default_endpoints: true,
        tls: Some(pki.files(&format!("cell-{id}"))),
        ..Default::default()
    };
    SimCell::start_with(cell_config(id), &options).unwrap()
}

/// A peer connecting to `ep` over mutual TLS with the certificate of `cn`.
fn tls_peer(pki: &Pki, ep: &str, cn: &str) -> zenoh::Session {
    ZenohOptions {
        connect: vec![ep.to_string()],
        tls: Some(pki.files(cn)),
        ..Default::default()
    }
    .open_blocking()
    .unwrap()
}

#[test]
fn untrusted_peers_cannot_connect_to_a_tls_cell() {
    let pki = Pki::new("connect", &["cell-t1", "worker-1", "dashboard"]);
    let ep = tls_endpoint();
    let cell = peer_acl_cell(&pki, "t1", &ep);
    let plain_tcp = ZenohOptions {
        connect: vec![ep.replacen("tls/", "tcp/", 1)],
        ..Default::default()
    };
    let rogue = ZenohOptions {
        connect: vec![ep.clone()],
        tls: Some(TlsFiles {
            cert: pki.dir.join("rogue-worker-1.pem"),
            key: pki.dir.join("rogue-worker-1.key"),
            ..pki.files("worker-1")
        }),
        ..Default::default()
    };
    // TLS that trusts the cell, but presents no certificate of its own.
    let mut no_cert = ZenohOptions {
        connect: vec![ep.clone()],
        ..Default::default()
    }
    .to_config()
    .unwrap();
    no_cert
        .insert_json5(
            "transport/link/tls/root_ca_certificate",
            &format!("{:?}", pki.path("ca.pem")),
        )
        .unwrap();
    let attackers: Vec<(&str, zenoh::Config)> = vec![
        ("plain TCP", plain_tcp.to_config().unwrap()),
        ("a rogue CA's certificate", rogue.to_config().unwrap()),
        ("no client certificate", no_cert),
    ];
    for (what, config) in attackers {
        let session = within(Duration::from_secs(20), move || zenoh::open(config).wait().unwrap());
        assert_shut_out(session, &cell, "t1", what);
    }
    assert_eq!(cell.snapshot().commands_accepted, 0);
    // An observer with the lab's certificate hears the cell, but the cell
    // never sees its commands or claims: it is not a controller.
    let observer = tls_peer(&pki, &ep, "dashboard");
    let (_sub, hb) = heartbeats(&observer, "t1");
    let h = hb
        .recv_timeout(Duration::from_secs(10))
        .expect("an authenticated observer hears the cell");
    assert_eq!(h.cell_id, "t1");
    try_to_command(&observer, "t1", "dashboard");
    thread::sleep(Duration::from_millis(200));
    assert_eq!(
        handled(&cell),
        0,
        "the cell saw the observer's messages: {:?}",
        cell.snapshot()
    );
    // A controller's certificate: it claims the cell.
    let controller = tls_peer(&pki, &ep, "worker-1");
    let name = within(Duration::from_secs(20), move || {
        let link = CellLink::open(&controller, "t1", LiveConfig::default()).unwrap();
        link.controller_name().to_string()
    });
    let released = cell.wait_for(Duration::from_secs(2), |s| {
        s.claims_granted >= 1 && s.claims_released >= 1
    });
    assert!(released.is_some(), "claimed and released: {:?}", cell.snapshot());
    assert!(name.starts_with("switchpush#"), "{name}");
    cell.stop().unwrap();
}

/// docs/zenoh/NAME with the test's certificates, cell id and endpoint.
fn docs_config(pki: &Pki, name: &str, cell: &str, endpoint: &str, tls_for: Option<&str>) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/zenoh").join(name);
    let mut text = std::fs::read_to_string(&path).unwrap();
    text = text
        .replace("/etc/switchpush/tls/", &format!("{}/", pki.dir.display()))
        .replace("switchpush/cells/lab1/", &format!("switchpush/cells/{cell}/"))
        .replace("tls/0.0.0.0:7447", endpoint)
        .replace("tls/router.lab.example:7447", endpoint)
        .replace("\"cell-lab1\"", &format!("\"cell-{cell}\""));
    if let Some(cn) = tls_for {
        text = text.replace("worker-1.", &format!("{cn}."));
    }
    let out = pki.dir.join(format!("{cell}-{name}"));
    std::fs::write(&out, text).unwrap();
    out
}

#[test]
fn behind_the_router_only_controllers_command_and_only_the_cell_publishes() {
    // The names of docs/zenoh/router.json5: worker-1 is a controller,
    // dashboard an observer.
    let pki = Pki::new("router", &["router", "cell-r1", "worker-1", "dashboard"]);
    let ep = tls_endpoint();
    let router = ZenohOptions {
        config_file: Some(docs_config(&pki, "router.json5", "r1", &ep, None)),
        default_endpoints: true,
        ..Default::default()
    };
    let router = within(Duration::from_secs(20), move || router.open_blocking().unwrap());
    let client = |cn: &str| ZenohOptions {
        config_file: Some(docs_config(&pki, "client.json5", "r1", &ep, Some(cn))),
        default_endpoints: true,
        tls: Some(pki.files(cn)),
        ..Default::default()
    };
    let cell = SimCell::start_with(cell_config("r1"), &client("cell-r1")).unwrap();
    let controller = client("worker-1").open_blocking().unwrap();
    let observer = client("dashboard").open_blocking().unwrap();

    // The observer is authenticated (it hears the cell) ...
    let (_obs_sub, obs_hb) = heartbeats(&observer, "r1");
    obs_hb
        .recv_timeout(Duration::from_secs(10))
        .expect("an authenticated observer hears the cell");
    // ... but its commands and claims never reach the cell ...
    let (_ctl_sub, ctl_hb) = heartbeats(&controller, "r1");
    try_to_command(&observer, "r1", "dashboard");
    // ... nor does a heartbeat it forges in the cell's name.
    let k = CellKeys::new("r1").unwrap();
    let forged = Heartbeat {
        cell_id: "r1".into(),
        seq: u64::MAX,
        status: CellStatus::Fault as i32,
        reason: "forged".into(),
        ..Default::default()
    };
    for _ in 0..10 {
        observer.put(&k.heartbeat, encode(&forged)).wait().unwrap();
        thread::sleep(Duration::from_millis(20));
    }
    thread::sleep(Duration::from_millis(300));
    assert_eq!(
        handled(&cell),
        0,
        "the cell saw the observer's messages: {:?}",
        cell.snapshot()
    );
    let heard: Vec<Heartbeat> = ctl_hb.try_iter().collect();
    assert!(
        heard.len() > 5,
        "the controller hears the cell ({} heartbeats)",
        heard.len()
    );
    assert!(
        heard.iter().all(|h| h.seq != u64::MAX && h.reason != "forged"),
        "the controller heard the forged heartbeat"
    );

    // The controller claims the cell and runs it.
    let object = Object::builtin("T").unwrap();
    let (name, episode) = within(Duration::from_secs(120), move || {
        let mut link = CellLink::open(&controller, "r1", LiveConfig::default()).unwrap();
        let name = link.controller_name().to_string();
        let config = ExecConfig {
            max_decisions: 1,
            ..ExecConfig::default()
        };
        let e = run_live_episode(
            &mut link,
            &object,
            Pose::new(0.0, 0.0, 0.0),
            &mut GreedySelector,
            config,
        )
        .unwrap();
        (name, e.episode)
    });
    assert_ne!(episode.end, EpisodeEnd::Aborted, "{:?}", episode.abort_reason);
    let s = cell.snapshot();
    assert!(s.commands_accepted > 3 && s.claims_granted >= 1, "{s:?}");
    assert!(name.starts_with("switchpush#"), "{name}");
    cell.stop().unwrap();
    within(Duration::from_secs(10), move || router.close().wait().unwrap());
}

#[test]
fn a_second_controller_cannot_take_a_claimed_cell_but_its_halt_halts() {
    let pki = Pki::new("claims", &["cell-c1", "worker-1", "worker-2"]);
    let ep = tls_endpoint();
    let cell = peer_acl_cell(&pki, "c1", &ep);
    let (a, b) = (tls_peer(&pki, &ep, "worker-1"), tls_peer(&pki, &ep, "worker-2"));
    // A runs an episode (the combined canonical case: long enough).
    let object = Object::builtin("T").unwrap();
    let (name_tx, name_rx) = mpsc::channel();
    let episode = thread::spawn(move || {
        let config = LiveConfig {
            controller: "controller-a".into(),
            ..LiveConfig::default()
        };
        let mut link = CellLink::open(&a, "c1", config).unwrap();
        name_tx.send(link.controller_name().to_string()).unwrap();
        let e = run_live_episode(
            &mut link,
            &object,
            Pose::new(0.0, 0.0, 0.0),
            &mut GreedySelector,
            ExecConfig::default(),
        );
        e.unwrap().episode
    });
    let a_name = name_rx
        .recv_timeout(Duration::from_secs(20))
        .expect("A claimed the cell");
    assert_eq!(cell.snapshot().claimed_by.as_deref(), Some(a_name.as_str()));

    // B cannot open a link: the cell is claimed.
    let b2 = b.clone();
    let err = within(Duration::from_secs(20), move || {
        let config = LiveConfig {
            controller: "controller-b".into(),
            connect_timeout: Duration::from_millis(2500),
            ..LiveConfig::default()
        };
        CellLink::open(&b2, "c1", config)
            .err()
            .expect("B must not get the cell")
    })
    .to_string();
    assert!(err.contains(&format!("the cell is claimed by {a_name:?}")), "{err}");

    // B's MOVE_TO is refused, and A's motion goes on.
    let (_sub, hb) = heartbeats(&b, "c1");
    thread::sleep(Duration::from_secs(2));
    let k = CellKeys::new("c1").unwrap();
    let before = cell.snapshot();
    b.put(
        &k.command,
        command("controller-b", 7, CommandMode::MoveTo, -0.25, -0.25),
    )
    .wait()
    .unwrap();
    let refused = within(Duration::from_secs(5), move || {
        loop {
            let h = hb.recv().unwrap();
            if h.refused_controller == "controller-b" && h.refused_seq == 7 {
                return (h, hb);
            }
        }
    });
    let (h, hb) = refused;
    assert!(
        h.refused_reason
            .starts_with("PusherCommand.controller: the cell is claimed by"),
        "{}",
        h.refused_reason
    );
    let after = cell.snapshot();
    assert!(after.commands_refused > before.commands_refused);
    assert_ne!(
        after.status,
        CellStatus::Halted,
        "a refusal does not halt the holder: {after:?}"
    );
    assert_eq!(h.claimed_by, a_name);

    // B's HALT halts the cell, within 200 ms, over TLS.
    thread::sleep(Duration::from_millis(500));
    while hb.try_recv().is_ok() {}
    let sent = Instant::now();
    b.put(&k.command, command("controller-b", 8, CommandMode::Halt, 0.0, 0.0))
        .wait()
        .unwrap();
    let halted = within(Duration::from_secs(5), move || {
        loop {
            let h = hb.recv().unwrap();
            if h.status == CellStatus::Halted as i32 && h.halt_cause == HaltCause::HaltCommand as i32 {
                return (Instant::now(), h);
            }
        }
    });
    let (at, h) = halted;
    eprintln!(
        "HALT from the second controller: heartbeat HALTED after {:?}",
        at - sent
    );
    assert!(
        at - sent < Duration::from_millis(200),
        "HALTED only {:?} after B's HALT",
        at - sent
    );
    assert!(h.reason.contains("from controller-b"), "{}", h.reason);
    assert_eq!(h.claimed_by, a_name, "a HALT does not take the claim");
    // A did not send it: its episode ends, aborted, naming B's HALT.
    let e = within(Duration::from_secs(30), move || episode.join().unwrap());
    assert_eq!(e.end, EpisodeEnd::Aborted);
    let reason = e.abort_reason.unwrap();
    assert!(
        reason.contains("halted by HALT") && reason.contains("controller-b"),
        "{reason}"
    );
    // A's link is gone: it released the claim.
    assert!(
        cell.wait_for(Duration::from_secs(2), |s| s.claimed_by.is_none())
            .is_some(),
        "A's claim is released when its link is dropped"
    );
    cell.stop().unwrap();
}

/// A zenoh JSON5 file in `dir` with user-password credentials and, when
/// given, a dictionary of the users it accepts.
fn usrpwd_config(dir: &Path, name: &str, user: &str, password: &str, accepts: &[(&str, &str)]) -> PathBuf {
    let mut auth = format!("user: {user:?}, password: {password:?}");
    if !accepts.is_empty() {
        let dict = dir.join(format!("{name}-users.txt"));
        let lines: Vec<String> = accepts.iter().map(|(u, p)| format!("{u}:{p}")).collect();
        std::fs::write(&dict, lines.join("\n") + "\n").unwrap();
        auth.push_str(&format!(", dictionary_file: {:?}", dict.to_str().unwrap()));
    }
    let path = dir.join(format!("{name}.json5"));
    std::fs::write(
        &path,
        format!("{{ transport: {{ auth: {{ usrpwd: {{ {auth} }} }} }} }}"),
    )
    .unwrap();
    path
}

#[test]
fn only_known_users_reach_a_cell_with_user_password_authentication() {
    let dir = std::env::temp_dir().join(format!("switchpush-usrpwd-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let ep = free_loopback_endpoint().unwrap();
    let cell_file = usrpwd_config(&dir, "cell", "cell-u1", "cell-secret", &[("worker-1", "w1-secret")]);
    let cell = SimCell::start_with(
        cell_config("u1"),
        &ZenohOptions {
            listen: vec![ep.clone()],
            config_file: Some(cell_file),
            ..Default::default()
        },
    )
    .unwrap();
    let peer = |file: Option<PathBuf>| ZenohOptions {
        connect: vec![ep.clone()],
        config_file: file,
        ..Default::default()
    };
    let attackers = [
        ("no credentials", peer(None)),
        (
            "a wrong password",
            peer(Some(usrpwd_config(
                &dir,
                "wrong",
                "worker-1",
                "guess",
                &[("cell-u1", "cell-secret")],
            ))),
        ),
        (
            "an unknown user",
            peer(Some(usrpwd_config(
                &dir,
                "unknown",
                "worker-9",
                "w1-secret",
                &[("cell-u1", "cell-secret")],
            ))),
        ),
    ];
    for (what, options) in attackers {
        let session = within(Duration::from_secs(20), move || options.open_blocking().unwrap());
        assert_shut_out(session, &cell, "u1", what);
    }
    // The controller with its password hears the cell and claims it.
    let good = peer(Some(usrpwd_config(
        &dir,
        "worker-1",
        "worker-1",
        "w1-secret",
        &[("cell-u1", "cell-secret")],
    )));
    let session = within(Duration::from_secs(20), move || good.open_blocking().unwrap());
    let (_sub, hb) = heartbeats(&session, "u1");
    hb.recv_timeout(Duration::from_secs(10))
        .expect("the controller hears the cell");
    let claim = CellClaim {
        controller: "worker-1#1.1".into(),
        release: false,
        stamp: 0.0,
    };
    let k = CellKeys::new("u1").unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while cell.snapshot().claims_granted == 0 {
        assert!(
            Instant::now() < deadline,
            "the claim never reached the cell: {:?}",
            cell.snapshot()
        );
        session.put(&k.claim, encode(&claim)).wait().unwrap();
        thread::sleep(Duration::from_millis(50));
    }
    within(Duration::from_secs(10), move || session.close().wait().unwrap());
    drop(cell);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cell_check_passes_over_mutual_tls() {
    let pki = Pki::new("check", &["cell-k1", "switchpush-cell-check"]);
    let ep = tls_endpoint();
    let (ca, cell_pem, cell_key) = (pki.path("ca.pem"), pki.path("cell-k1.pem"), pki.path("cell-k1.key"));
    let _cell = Killed(
        Command::new(env!("CARGO_BIN_EXE_switchpush"))
            .args(["cell-sim", "--cell", "k1", "--object", "T", "--from", "0.1,0.1,0"])
            .args(["--zenoh-listen", &ep, "--zenoh-tls-ca", &ca])
            .args(["--zenoh-tls-cert", &cell_pem, "--zenoh-tls-key", &cell_key])
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    let (me, my_key) = (
        pki.path("switchpush-cell-check.pem"),
        pki.path("switchpush-cell-check.key"),
    );
    let v = cell_check_passes(
        &[
            "--cell",
            "k1",
            "--zenoh-connect",
            &ep,
            "--zenoh-tls-ca",
            &ca,
            "--zenoh-tls-cert",
            &me,
            "--zenoh-tls-key",
            &my_key,
            "--connect-timeout-ms",
            "15000",
            "--rate-window-ms",
            "1500",
        ],
        Duration::from_secs(120),
    );
    let checks = v["checks"].as_array().unwrap();
    let check = |name: &str| checks.iter().find(|c| c["name"] == name).unwrap().clone();
    for name in [
        "claim",
        "refuse_second_controller",
        "halt_from_second_controller",
        "claim_release",
        "halt",
        "command_timeout",
    ] {
        assert_eq!(check(name)["outcome"], "pass", "{name}: {v}");
    }
    // "HALTED (HALT_COMMAND) 0.0xx s after the second controller's HALT".
    let m = check("halt_from_second_controller")["message"]
        .as_str()
        .unwrap()
        .to_string();
    let secs: f64 = m
        .split_whitespace()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{m}"));
    eprintln!("cell-check over TLS: {m}");
    assert!(secs < 0.2, "{m}");
}
