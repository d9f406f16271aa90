//! The live executor against a scripted cell: a fake cell on loopback
//! zenoh whose pusher moves in straight lines at the commanded speed and
//! whose object never moves, with switches to stop its mocap or
//! heartbeat, report a fault, halt on its own command timeout, or reject
//! the next push step. Every command the controller publishes is recorded.
//! The fake fills the revision 2 fields (status, halt_cause, rejected_seq)
//! but not `height`, so the controller's revision 1 fallback for the
//! height is exercised too.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};
use switchpush_cell::msg::{
    CellDescription, CellStatus, CommandMode, Contact, HaltCause, Heartbeat, MocapSample, ProtocolVersion,
    PusherCommand, PusherState, Workspace,
};
use switchpush_cell::{CellKeys, ZenohOptions, decode, encode};
use switchpush_core::executor::{EpisodeEnd, ExecConfig, FixedSelector, RandomSelector};
use switchpush_core::{Object, Pose};
use switchpush_worker::live::{CellLink, LiveConfig, LiveError, run_live_episode};
use zenoh::Wait;

const HALF: f64 = 0.3;
const TICK: Duration = Duration::from_micros(8333);

#[derive(Default)]
struct Switches {
    mocap_off: AtomicBool,
    heartbeat_off: AtomicBool,
    fault: AtomicBool,
    stop: AtomicBool,
    /// The next PUSH_STEP is accepted, then the cell halts on its own
    /// command timeout at once.
    timeout_next_push: AtomicBool,
    /// The next PUSH_STEP is rejected.
    reject_next_push: AtomicBool,
}

/// The fake cell's pusher and command state.
struct FakePusher {
    x: f64,
    y: f64,
    lifted: bool,
    last_seq: u64,
    rejected_seq: u64,
    /// Straight-line target and speed, or a vertical move ending at a time.
    target: Option<(f64, f64, f64)>,
    vertical_until: Option<Instant>,
    status: CellStatus,
    cause: HaltCause,
    reason: String,
}

impl FakePusher {
    fn halt(&mut self, cause: HaltCause, reason: &str) {
        self.target = None;
        self.vertical_until = None;
        self.status = CellStatus::Halted;
        self.cause = cause;
        self.reason = reason.into();
    }

    fn on_command(&mut self, cmd: &PusherCommand, sw: &Switches) {
        let mode = CommandMode::try_from(cmd.mode).unwrap_or(CommandMode::Unspecified);
        if mode == CommandMode::Halt {
            self.last_seq = self.last_seq.max(cmd.seq);
            return self.halt(HaltCause::HaltCommand, "halted by HALT");
        }
        if cmd.seq <= self.last_seq {
            return;
        }
        if mode == CommandMode::PushStep && sw.reject_next_push.swap(false, Ordering::SeqCst) {
            self.rejected_seq = cmd.seq;
            return self.halt(HaltCause::Rejected, "PusherCommand.x/y: rejected by the test");
        }
        self.last_seq = cmd.seq;
        self.status = CellStatus::Moving;
        self.cause = HaltCause::Unspecified;
        self.reason.clear();
        match mode {
            CommandMode::MoveTo | CommandMode::PushStep => {
                self.vertical_until = None;
                self.target = Some((cmd.x, cmd.y, cmd.speed));
                if mode == CommandMode::PushStep && sw.timeout_next_push.swap(false, Ordering::SeqCst) {
                    self.halt(HaltCause::CommandTimeout, "command timeout (0.3 s without a command)");
                }
            }
            CommandMode::Lift | CommandMode::Lower => {
                self.target = None;
                self.lifted = mode == CommandMode::Lift;
                self.vertical_until = Some(Instant::now() + Duration::from_millis(60));
            }
            _ => {}
        }
    }

    /// Advances the motion by one tick.
    fn tick(&mut self, dt: f64) {
        if let Some(until) = self.vertical_until
            && Instant::now() >= until
        {
            self.vertical_until = None;
            self.status = CellStatus::Ready;
        }
        if let Some((tx, ty, v)) = self.target {
            let (dx, dy) = (tx - self.x, ty - self.y);
            let d = dx.hypot(dy);
            let step = v * dt;
            if d <= step {
                (self.x, self.y) = (tx, ty);
                self.target = None;
                self.status = CellStatus::Ready;
            } else {
                self.x += dx / d * step;
                self.y += dy / d * step;
            }
        }
    }

    fn moving(&self) -> bool {
        self.target.is_some() || self.vertical_until.is_some()
    }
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
        let pusher = Arc::new(Mutex::new(FakePusher {
            x: 0.25,
            y: 0.25,
            lifted: true,
            last_seq: 0,
            rejected_seq: 0,
            target: None,
            vertical_until: None,
            status: CellStatus::Ready,
            cause: HaltCause::Unspecified,
            reason: String::new(),
        }));
        let (c, p, sw) = (commands.clone(), pusher.clone(), switches.clone());
        let sub = session
            .declare_subscriber(keys.command.clone())
            .callback(move |s| {
                let Ok(cmd) = decode::<PusherCommand>(&s.payload().to_bytes()) else {
                    return;
                };
                c.lock().unwrap().push((cmd.clone(), Instant::now()));
                p.lock().unwrap().on_command(&cmd, &sw);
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
            claim_ttl_s: 0.0,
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
                let fault = sw.fault.load(Ordering::Relaxed);
                let (state, status, cause, reason) = {
                    let mut p = pusher.lock().unwrap();
                    p.tick(TICK.as_secs_f64());
                    let status = if fault { CellStatus::Fault } else { p.status };
                    let reason = if fault {
                        "e-stop pressed".to_string()
                    } else {
                        p.reason.clone()
                    };
                    let st = PusherState {
                        seq: n,
                        stamp,
                        x: p.x,
                        y: p.y,
                        lifted: p.lifted && p.vertical_until.is_none(),
                        contact: Contact::Unknown as i32,
                        last_command_seq: p.last_seq,
                        moving: p.moving(),
                        status: status as i32,
                        halt_cause: p.cause as i32,
                        rejected_seq: p.rejected_seq,
                        ..Default::default()
                    };
                    (st, status, p.cause, reason)
                };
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
                    s2.put(&k.pusher_state, encode(&state)).wait().unwrap();
                }
                if n.is_multiple_of(2) && !sw.heartbeat_off.load(Ordering::Relaxed) {
                    let h = Heartbeat {
                        cell_id: k.cell_id.clone(),
                        seq: n / 2,
                        stamp,
                        status: status as i32,
                        reason,
                        halt_cause: cause as i32,
                        rejected_seq: state.rejected_seq,
                        ..Default::default()
                    };
                    s2.put(&k.heartbeat, encode(&h)).wait().unwrap();
                }
                if n % 60 == 1 {
                    s2.put(&k.description, encode(&description)).wait().unwrap();
                }
                thread::sleep(TICK);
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

/// What [`during_episode`] observed.
struct Observed {
    end: EpisodeEnd,
    reason: String,
    recoveries: Vec<String>,
    /// From the flip to the first HALT after it, and to the episode's end.
    halt: Option<Duration>,
    ended: Duration,
}

/// Runs an episode (random feasible points pushing an object that never
/// moves: each round stalls and masks its point, so the episode ends with
/// no feasible point after six rounds, several seconds) and calls `flip`
/// 0.6 s in; then `unflip` after `hold` if given.
/// A switch flipped back after a pause.
type Unflip = Option<(Duration, fn(&Switches))>;

fn during_episode(cell_id: &'static str, flip: fn(&Switches), unflip: Unflip) -> Observed {
    let cell = FakeCell::start(cell_id, [0.1, 0.1, 0.0]);
    let session = controller(&cell.endpoint);
    let mut link = CellLink::open(&session, cell_id, LiveConfig::default()).unwrap();
    let switches = cell.switches.clone();
    let flipped = Arc::new(Mutex::new(None));
    let f = flipped.clone();
    let flipper = thread::spawn(move || {
        thread::sleep(Duration::from_millis(600));
        *f.lock().unwrap() = Some(Instant::now());
        flip(&switches);
        if let Some((after, unflip)) = unflip {
            thread::sleep(after);
            unflip(&switches);
        }
    });
    let (live, ended) = within(Duration::from_secs(40), move || {
        let mut sel = RandomSelector::new(3);
        let e = run_live_episode(
            &mut link,
            &t_object(),
            Pose::new(0.0, 0.0, 0.0),
            &mut sel,
            ExecConfig::default(),
        );
        (e.unwrap(), Instant::now())
    });
    flipper.join().unwrap();
    let flip = flipped.lock().unwrap().unwrap();
    let halt = cell.halts_after(flip).map(|h| h - flip);
    let e = live.episode;
    eprintln!(
        "{cell_id}: end {:?} ({:?}), HALT {halt:?} and end {:?} after the flip, recoveries {:?}",
        e.end,
        e.abort_reason,
        ended - flip,
        live.recoveries
    );
    Observed {
        end: e.end,
        reason: e.abort_reason.unwrap_or_default(),
        recoveries: live.recoveries,
        halt,
        ended: ended - flip,
    }
}

#[test]
fn stale_mocap_holds_within_200_ms_and_aborts_after_a_second() {
    let o = during_episode("stale1", |s| s.mocap_off.store(true, Ordering::Relaxed), None);
    assert_eq!(o.end, EpisodeEnd::Aborted);
    assert!(o.reason.starts_with("stale mocap: no sample for"), "{}", o.reason);
    let halt = o.halt.expect("a HALT after the mocap stopped");
    assert!(
        halt < Duration::from_millis(200),
        "HALT {halt:?} after the mocap stopped"
    );
    assert!(
        halt > Duration::from_millis(90),
        "halted before the mocap was stale: {halt:?}"
    );
    assert!(
        o.ended > Duration::from_millis(990) && o.ended < Duration::from_millis(1400),
        "episode ended {:?} after the mocap stopped (abort limit 1 s)",
        o.ended
    );
}

#[test]
fn a_mocap_pause_shorter_than_the_lost_limit_is_held_and_recovered() {
    let o = during_episode(
        "pause1",
        |s| s.mocap_off.store(true, Ordering::Relaxed),
        Some((Duration::from_millis(300), |s| {
            s.mocap_off.store(false, Ordering::Relaxed)
        })),
    );
    let halt = o.halt.expect("a HALT during the pause");
    assert!(halt < Duration::from_millis(200), "{halt:?}");
    assert!(
        !o.reason.starts_with("stale mocap"),
        "a 300 ms pause aborted the episode: {}",
        o.reason
    );
    assert!(
        o.recoveries.iter().any(|r| r.starts_with("stale mocap: no sample for")),
        "{:?}",
        o.recoveries
    );
    // It went on to the end it would have had: every point stalled.
    assert!(o.reason.starts_with("no feasible push point: point "), "{}", o.reason);
}

#[test]
fn lost_heartbeat_holds_within_200_ms_and_aborts_after_a_second() {
    let o = during_episode("hb1", |s| s.heartbeat_off.store(true, Ordering::Relaxed), None);
    assert_eq!(o.end, EpisodeEnd::Aborted);
    assert!(o.reason.starts_with("cell lost: no heartbeat for"), "{}", o.reason);
    let halt = o.halt.expect("a HALT after the heartbeats stopped");
    assert!(halt < Duration::from_millis(200), "{halt:?}");
    assert!(o.ended < Duration::from_millis(1400), "{:?}", o.ended);
}

#[test]
fn a_cell_fault_halts_and_aborts_with_its_reason() {
    let o = during_episode("fault1", |s| s.fault.store(true, Ordering::Relaxed), None);
    assert_eq!(o.end, EpisodeEnd::Aborted);
    assert_eq!(o.reason, "cell fault: e-stop pressed");
    let halt = o.halt.expect("a HALT after the fault");
    assert!(halt < Duration::from_millis(200), "{halt:?}");
}

#[test]
fn the_cells_own_command_timeout_mid_push_is_recovered() {
    let o = during_episode("timeout1", |s| s.timeout_next_push.store(true, Ordering::SeqCst), None);
    assert!(
        o.recoveries.iter().any(|r| r.contains("command timeout")),
        "{:?}",
        o.recoveries
    );
    assert!(o.reason.starts_with("no feasible push point: point "), "{}", o.reason);
}

#[test]
fn a_rejected_push_step_aborts_with_the_cells_reason() {
    let o = during_episode("reject1", |s| s.reject_next_push.store(true, Ordering::SeqCst), None);
    assert_eq!(o.end, EpisodeEnd::Aborted);
    assert!(
        o.reason.starts_with("cell rejected command seq ")
            && o.reason
                .contains("(COMMAND_MODE_PUSH_STEP): PusherCommand.x/y: rejected by the test"),
        "{}",
        o.reason
    );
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
        let mut sel = RandomSelector::new(1);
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

/// An object near the +x edge: T point #4 (Table 1: (0.064, -0.037), on
/// the +x side) has its approach outside the workspace. A fixed selector
/// that insists on it gets a clear error before anything is sent; a
/// random one never picks it, and no command outside the workspace is
/// ever published.
#[test]
fn infeasible_points_are_never_chosen_and_nothing_outside_the_workspace_is_sent() {
    let cell = FakeCell::start("bounds1", [0.26, 0.0, 0.0]);
    let session = controller(&cell.endpoint);
    let mut link = CellLink::open(&session, "bounds1", LiveConfig::default()).unwrap();
    let commands = cell.commands.clone();
    let (fixed, random) = within(Duration::from_secs(60), move || {
        let fixed = run_live_episode(
            &mut link,
            &t_object(),
            Pose::new(-0.1, 0.0, 0.0),
            &mut FixedSelector(4),
            ExecConfig::default(),
        );
        let random = run_live_episode(
            &mut link,
            &t_object(),
            Pose::new(-0.1, 0.0, 0.0),
            &mut RandomSelector::new(5),
            ExecConfig::default(),
        );
        (fixed.unwrap().episode, random.unwrap().episode)
    });
    assert_eq!(fixed.end, EpisodeEnd::Aborted);
    assert!(fixed.rounds.is_empty(), "{:?}", fixed.rounds);
    let why = fixed.abort_reason.unwrap_or_default();
    assert!(
        why.starts_with("fixed:4: selector: chose push point 4, which is not feasible now: approach (")
            && why.ends_with("is outside the workspace"),
        "{why}"
    );
    assert!(random.rounds.iter().all(|r| r.point != 4), "{:?}", random.rounds);
    assert!(!random.rounds.is_empty());
    let reason = random.abort_reason.unwrap_or_default();
    assert!(!reason.starts_with("safety"), "{reason}");
    let cmds = commands.lock().unwrap();
    for (c, _) in cmds.iter() {
        if c.mode == CommandMode::MoveTo as i32 || c.mode == CommandMode::PushStep as i32 {
            assert!(c.x.abs() <= HALF && c.y.abs() <= HALF, "published ({}, {})", c.x, c.y);
        }
    }
}

/// Commands have strictly increasing sequence numbers and name the
/// controller; a relocation is LIFT, MOVE_TO the approach point 5 mm
/// outside the contact position, LOWER, then one slow PUSH_STEP to the
/// contact position, then the MPC's steps.
#[test]
fn commands_are_sequenced_and_relocation_lifts_lowers_clear_and_approaches() {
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
    // The configured name, made unique per link: {name}#{pid}.{n}.
    let prefix = format!("switchpush#{}.", std::process::id());
    assert!(
        cmds.iter().all(|(c, _)| c.controller.starts_with(&prefix)),
        "{:?}",
        cmds[0].0.controller
    );
    // Keepalives repeat a command with a new seq: look at the distinct ones.
    let mut distinct: Vec<&PusherCommand> = Vec::new();
    for (c, _) in cmds.iter() {
        if distinct
            .last()
            .is_none_or(|l| (l.mode, l.x, l.y, l.speed) != (c.mode, c.x, c.y, c.speed))
        {
            distinct.push(c);
        }
    }
    let modes: Vec<i32> = distinct.iter().map(|c| c.mode).collect();
    assert_eq!(modes[0], CommandMode::Lift as i32);
    assert_eq!(modes[1], CommandMode::MoveTo as i32);
    assert_eq!(modes[2], CommandMode::Lower as i32);
    assert_eq!(modes[3], CommandMode::PushStep as i32);
    assert!(modes[4..].contains(&(CommandMode::PushStep as i32)));
    let object = t_object();
    let pp = object.push_points().iter().find(|p| p.id == 1).unwrap();
    let pose = Pose::new(0.1, 0.1, 0.0);
    let near =
        |c: &PusherCommand, want: nalgebra::Point2<f64>| (c.x - want.x).abs() < 1e-9 && (c.y - want.y).abs() < 1e-9;
    // `normal` is the inward normal: the approach point is P − (r + 5 mm)·normal.
    let approach = pose.to_world(pp.pusher_centre(0.012) - pp.normal * 0.005);
    assert!(
        near(distinct[1], approach),
        "MOVE_TO ({}, {}) vs {approach}",
        distinct[1].x,
        distinct[1].y
    );
    let touch = pose.to_world(pp.pusher_centre(0.012));
    assert!(
        near(distinct[3], touch),
        "approach PUSH_STEP ({}, {}) vs {touch}",
        distinct[3].x,
        distinct[3].y
    );
    assert!(
        (distinct[3].speed - 0.02).abs() < 1e-12,
        "approach speed {}",
        distinct[3].speed
    );
}
