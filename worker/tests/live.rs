//! The live executor's safety against a scripted cell: a fake cell on
//! loopback zenoh whose pusher goes wherever it is told at once and whose
//! object never moves, with switches to stop its mocap or heartbeat or
//! report a fault. Every command the controller publishes is recorded.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};
use switchpush_cell::msg::{
    CellDescription, CellStatus, CommandMode, Contact, Heartbeat, MocapSample, ProtocolVersion, PusherCommand,
    PusherState, Workspace,
};
use switchpush_cell::{CellKeys, ZenohOptions, decode, encode};
use switchpush_core::executor::{EpisodeEnd, ExecConfig, FixedSelector};
use switchpush_core::{Object, Pose};
use switchpush_worker::live::{CellLink, LiveConfig, LiveError, run_live_episode};
use zenoh::Wait;

const HALF: f64 = 0.3;

#[derive(Default)]
struct Switches {
    mocap_off: AtomicBool,
    heartbeat_off: AtomicBool,
    fault: AtomicBool,
    stop: AtomicBool,
}

struct FakeCell {
    endpoint: String,
    switches: Arc<Switches>,
    /// Every command received, with its arrival time.
    commands: Arc<Mutex<Vec<(PusherCommand, Instant)>>>,
    threads: Vec<thread::JoinHandle<()>>,
    _session: zenoh::Session,
}

impl FakeCell {
    fn start(cell_id: &str, object_at: [f64; 3]) -> FakeCell {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let session = ZenohOptions {
            listen: vec![endpoint.clone()],
            ..Default::default()
        }
        .open_blocking()
        .unwrap();
        let keys = CellKeys::new(cell_id).unwrap();
        let switches = Arc::new(Switches::default());
        let commands = Arc::new(Mutex::new(Vec::new()));
        // The pusher: (x, y, lifted, last seq).
        let pusher = Arc::new(Mutex::new((0.25, 0.25, true, 0u64)));
        let (c, p) = (commands.clone(), pusher.clone());
        let sub = session
            .declare_subscriber(keys.command.clone())
            .callback(move |s| {
                let Ok(cmd) = decode::<PusherCommand>(&s.payload().to_bytes()) else {
                    return;
                };
                c.lock().unwrap().push((cmd.clone(), Instant::now()));
                let mut p = p.lock().unwrap();
                match CommandMode::try_from(cmd.mode).unwrap() {
                    CommandMode::MoveTo | CommandMode::PushStep => (p.0, p.1) = (cmd.x, cmd.y),
                    CommandMode::Lift => p.2 = true,
                    CommandMode::Lower => p.2 = false,
                    _ => {}
                }
                p.3 = cmd.seq;
            })
            .wait()
            .unwrap();
        let description = CellDescription {
            protocol_version: ProtocolVersion::ProtocolVersion1 as i32,
            cell_id: cell_id.into(),
            workspace: Some(Workspace {
                x_min: -HALF,
                x_max: HALF,
                y_min: -HALF,
                y_max: HALF,
            }),
            pusher_radius: 0.012,
            can_lift: true,
            mocap_rate_hz: 120.0,
            max_speed: 0.1,
            command_timeout_s: 0.3,
            object: "T".into(),
            simulated: true,
            heartbeat_period_s: 0.02,
        };
        let mut threads = Vec::new();
        let (sw, s2, k) = (switches.clone(), session.clone(), keys.clone());
        threads.push(thread::spawn(move || {
            let _sub = sub;
            let t0 = Instant::now();
            let mut n = 0u64;
            while !sw.stop.load(Ordering::Relaxed) {
                n += 1;
                let stamp = t0.elapsed().as_secs_f64();
                if !sw.mocap_off.load(Ordering::Relaxed) {
                    let m = MocapSample {
                        seq: n,
                        stamp,
                        x: object_at[0],
                        y: object_at[1],
                        theta: object_at[2],
                        quality: None,
                    };
                    s2.put(&k.mocap, encode(&m)).wait().unwrap();
                    let (x, y, lifted, last) = *pusher.lock().unwrap();
                    let st = PusherState {
                        seq: n,
                        stamp,
                        x,
                        y,
                        lifted,
                        contact: Contact::Unknown as i32,
                        last_command_seq: last,
                        moving: false,
                    };
                    s2.put(&k.pusher_state, encode(&st)).wait().unwrap();
                }
                if n.is_multiple_of(2) && !sw.heartbeat_off.load(Ordering::Relaxed) {
                    let fault = sw.fault.load(Ordering::Relaxed);
                    let h = Heartbeat {
                        cell_id: k.cell_id.clone(),
                        seq: n / 2,
                        stamp,
                        status: if fault { CellStatus::Fault } else { CellStatus::Ready } as i32,
                        reason: if fault { "e-stop pressed".into() } else { String::new() },
                    };
                    s2.put(&k.heartbeat, encode(&h)).wait().unwrap();
                }
                if n % 60 == 1 {
                    s2.put(&k.description, encode(&description)).wait().unwrap();
                }
                thread::sleep(Duration::from_micros(8333));
            }
        }));
        FakeCell {
            endpoint,
            switches,
            commands,
            threads,
            _session: session,
        }
    }

    /// When the first HALT after `t` arrived (waiting up to a second for
    /// it to be delivered).
    fn halts_after(&self, t: Instant) -> Option<Instant> {
        let give_up = Instant::now() + Duration::from_secs(1);
        loop {
            let found = {
                let cmds = self.commands.lock().unwrap();
                cmds.iter()
                    .find(|(c, at)| *at >= t && c.mode == CommandMode::Halt as i32)
                    .map(|(_, at)| *at)
            };
            if found.is_some() || Instant::now() > give_up {
                return found;
            }
            thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for FakeCell {
    fn drop(&mut self) {
        self.switches.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

fn controller(endpoint: &str) -> zenoh::Session {
    ZenohOptions {
        connect: vec![endpoint.into()],
        ..Default::default()
    }
    .open_blocking()
    .unwrap()
}

/// Runs `f` on a thread and fails the test if it takes longer than `limit`.
fn within<T: Send + 'static>(limit: Duration, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(limit).expect("the step did not finish in time")
}

fn t_object() -> Object {
    Object::builtin("T").unwrap()
}

#[test]
fn no_cell_is_a_clear_error_naming_it() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let session = controller(&format!("tcp/127.0.0.1:{port}"));
    let config = LiveConfig {
        connect_timeout: Duration::from_millis(300),
        ..Default::default()
    };
    let err = within(Duration::from_secs(10), move || {
        CellLink::open(&session, "nowhere", config).err()
    })
    .unwrap();
    let text = err.to_string();
    assert!(matches!(err, LiveError::Cell { .. }), "{text}");
    assert!(
        text.starts_with("cell nowhere: no a description, a heartbeat"),
        "{text}"
    );
}

/// Runs a long episode (a fixed point pushing an object that never moves)
/// and flips `switch` after 0.6 s; returns the episode's end, its reason,
/// and the delay from the flip to the HALT command and to the episode's end.
fn abort_after(switch: fn(&Switches), cell_id: &'static str) -> (EpisodeEnd, String, Duration, Duration) {
    let cell = FakeCell::start(cell_id, [0.1, 0.1, 0.0]);
    let session = controller(&cell.endpoint);
    let mut link = CellLink::open(&session, cell_id, LiveConfig::default()).unwrap();
    let switches = cell.switches.clone();
    let flipped = Arc::new(Mutex::new(None));
    let f = flipped.clone();
    let flipper = thread::spawn(move || {
        thread::sleep(Duration::from_millis(600));
        *f.lock().unwrap() = Some(Instant::now());
        switch(&switches);
    });
    let (episode, ended) = within(Duration::from_secs(20), move || {
        let mut sel = FixedSelector(1);
        let e = run_live_episode(
            &mut link,
            &t_object(),
            Pose::new(0.0, 0.0, 0.0),
            &mut sel,
            ExecConfig::default(),
        );
        (e.unwrap().episode, Instant::now())
    });
    flipper.join().unwrap();
    let flip = flipped.lock().unwrap().unwrap();
    let halt = cell.halts_after(flip).unwrap_or_else(|| {
        panic!(
            "no HALT after the fault; the episode ended {:?}: {:?}",
            episode.end, episode.abort_reason
        )
    });
    eprintln!(
        "{cell_id}: HALT {:?} and episode end {:?} after the fault",
        halt - flip,
        ended - flip
    );
    (
        episode.end,
        episode.abort_reason.unwrap_or_default(),
        halt - flip,
        ended - flip,
    )
}

#[test]
fn stale_mocap_halts_and_aborts_within_200_ms() {
    let (end, reason, halt, ended) = abort_after(|s| s.mocap_off.store(true, Ordering::Relaxed), "stale1");
    assert_eq!(end, EpisodeEnd::Aborted);
    assert!(reason.starts_with("stale mocap: no sample for"), "{reason}");
    assert!(
        halt < Duration::from_millis(200),
        "HALT {halt:?} after the mocap stopped"
    );
    assert!(
        ended < Duration::from_millis(200),
        "episode ended {ended:?} after the mocap stopped"
    );
    assert!(
        halt > Duration::from_millis(90),
        "halted before the mocap was stale: {halt:?}"
    );
}

#[test]
fn lost_heartbeat_halts_and_aborts_within_200_ms() {
    let (end, reason, halt, ended) = abort_after(|s| s.heartbeat_off.store(true, Ordering::Relaxed), "hb1");
    assert_eq!(end, EpisodeEnd::Aborted);
    assert!(reason.starts_with("cell lost: no heartbeat for"), "{reason}");
    assert!(halt < Duration::from_millis(200), "{halt:?}");
    assert!(ended < Duration::from_millis(200), "{ended:?}");
}

#[test]
fn a_cell_fault_halts_and_aborts_with_its_reason() {
    let (end, reason, halt, _) = abort_after(|s| s.fault.store(true, Ordering::Relaxed), "fault1");
    assert_eq!(end, EpisodeEnd::Aborted);
    assert_eq!(reason, "cell fault: e-stop pressed");
    assert!(halt < Duration::from_millis(200), "{halt:?}");
}

#[test]
fn cancel_halts_and_aborts() {
    let cell = FakeCell::start("cancel1", [0.1, 0.1, 0.0]);
    let session = controller(&cell.endpoint);
    let mut link = CellLink::open(&session, "cancel1", LiveConfig::default()).unwrap();
    let handle = link.cancel_handle();
    let t = thread::spawn(move || {
        thread::sleep(Duration::from_millis(500));
        let at = Instant::now();
        handle.cancel("by the API");
        at
    });
    let episode = within(Duration::from_secs(20), move || {
        let mut sel = FixedSelector(1);
        run_live_episode(
            &mut link,
            &t_object(),
            Pose::new(0.0, 0.0, 0.0),
            &mut sel,
            ExecConfig::default(),
        )
        .unwrap()
        .episode
    });
    let at = t.join().unwrap();
    assert_eq!(episode.end, EpisodeEnd::Aborted);
    assert_eq!(episode.abort_reason.as_deref(), Some("cancelled: by the API"));
    let halt = cell.halts_after(at).expect("HALT after cancel");
    assert!(halt - at < Duration::from_millis(50), "{:?}", halt - at);
}

/// An object near the +x edge pushed from its +x side (T point #4,
/// Table 1: (0.064, -0.037)): the approach target is outside the workspace
/// less the pusher radius, so it is never published; the controller halts
/// and aborts instead.
#[test]
fn no_command_outside_the_workspace_is_published() {
    let cell = FakeCell::start("bounds1", [0.22, 0.0, 0.0]);
    let session = controller(&cell.endpoint);
    let mut link = CellLink::open(&session, "bounds1", LiveConfig::default()).unwrap();
    let commands = cell.commands.clone();
    let t0 = Instant::now();
    let episode = within(Duration::from_secs(30), move || {
        let mut sel = FixedSelector(4);
        run_live_episode(
            &mut link,
            &t_object(),
            Pose::new(-0.1, 0.0, 0.0),
            &mut sel,
            ExecConfig::default(),
        )
        .unwrap()
        .episode
    });
    assert!(cell.halts_after(t0).is_some(), "no HALT");
    let cmds = commands.lock().unwrap();
    let r = 0.012;
    for (c, _) in cmds.iter() {
        if c.mode == CommandMode::MoveTo as i32 || c.mode == CommandMode::PushStep as i32 {
            assert!(
                c.x.abs() <= HALF - r + 1e-12 && c.y.abs() <= HALF - r + 1e-12,
                "published ({}, {})",
                c.x,
                c.y
            );
        }
    }
    assert_eq!(episode.end, EpisodeEnd::Aborted, "{:?}", episode.abort_reason);
    let reason = episode.abort_reason.unwrap();
    assert!(
        reason.starts_with("safety: refused to send COMMAND_MODE_MOVE_TO to (0.29"),
        "{reason}"
    );
    assert_eq!(cmds.last().unwrap().0.mode, CommandMode::Halt as i32);
}

/// Commands have strictly increasing sequence numbers and name the controller.
#[test]
fn commands_are_sequenced_and_relocation_lifts() {
    let cell = FakeCell::start("seq1", [0.1, 0.1, 0.0]);
    let session = controller(&cell.endpoint);
    let mut link = CellLink::open(&session, "seq1", LiveConfig::default()).unwrap();
    let commands = cell.commands.clone();
    within(Duration::from_secs(30), move || {
        let mut sel = FixedSelector(1);
        let config = ExecConfig {
            max_decisions: 1,
            round_steps: 3,
            ..ExecConfig::default()
        };
        run_live_episode(&mut link, &t_object(), Pose::new(0.0, 0.0, 0.0), &mut sel, config).unwrap()
    });
    let cmds = commands.lock().unwrap();
    assert!(cmds.windows(2).all(|w| w[1].0.seq > w[0].0.seq));
    assert!(cmds.iter().all(|(c, _)| c.controller == "switchpush"));
    let modes: Vec<i32> = cmds.iter().map(|(c, _)| c.mode).collect();
    // LIFT, MOVE_TO the standoff point, LOWER, then pushing.
    assert_eq!(modes[0], CommandMode::Lift as i32);
    assert_eq!(modes[1], CommandMode::MoveTo as i32);
    assert_eq!(modes[2], CommandMode::Lower as i32);
    assert!(modes[3..].contains(&(CommandMode::PushStep as i32)));
    // The standoff target is 2 mm outside push point #1's contact position.
    let object = t_object();
    let pp = object.push_points().iter().find(|p| p.id == 1).unwrap();
    let want = Pose::new(0.1, 0.1, 0.0).to_world(pp.pusher_centre(0.012) - pp.normal * 0.002);
    let mv = &cmds[1].0;
    assert!(
        (mv.x - want.x).abs() < 1e-9 && (mv.y - want.y).abs() < 1e-9,
        "({}, {}) vs {want}",
        mv.x,
        mv.y
    );
}
