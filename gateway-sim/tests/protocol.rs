//! The simulated cell over zenoh, as a controller sees it: loopback
//! endpoints on free ports, multicast scouting off, every wait bounded.

use prost::Message;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use switchpush_cell::msg::{
    CellDescription, CellReset, CellStatus, CommandMode, HaltCause, Heartbeat, MocapSample, PusherCommand,
    PusherHeight, PusherState,
};
use switchpush_cell::{CellKeys, ZenohOptions};
use switchpush_core::Object;
use switchpush_gateway_sim::{MocapConfig, SimCell, SimCellConfig, SimCellHandle, free_loopback_endpoint};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

const STEP: Duration = Duration::from_secs(10);

/// Runs `f` on a thread and waits at most `timeout` for it.
fn within<T: Send + 'static>(timeout: Duration, what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(timeout)
        .unwrap_or_else(|_| panic!("{what}: no answer within {timeout:?}"))
}

struct Rig {
    cell: Option<SimCellHandle>,
    ctl: zenoh::Session,
    keys: CellKeys,
    seq: u64,
}

type Sub = Subscriber<FifoChannelHandler<Sample>>;

fn config(object: &str, start: [f64; 3]) -> SimCellConfig {
    let mut c = SimCellConfig::new("t1", Object::builtin(object).unwrap(), start);
    c.pusher_start = Some([-0.25, -0.25]);
    c
}

fn open(options: ZenohOptions) -> zenoh::Session {
    within(STEP, "zenoh open", move || {
        zenoh::open(options.to_config().unwrap()).wait().unwrap()
    })
}

impl Rig {
    fn new(config: SimCellConfig) -> Rig {
        let ep = free_loopback_endpoint().unwrap();
        let listen = ZenohOptions {
            listen: vec![ep.clone()],
            ..Default::default()
        };
        let keys = CellKeys::new(&config.cell_id).unwrap();
        let cell = within(STEP, "cell start", move || {
            SimCell::start_with(config, &listen).unwrap()
        });
        let ctl = open(ZenohOptions {
            connect: vec![ep],
            ..Default::default()
        });
        let rig = Rig {
            cell: Some(cell),
            ctl,
            keys,
            seq: 0,
        };
        // Connected both ways once a heartbeat arrives.
        let hb = rig.sub(&rig.keys.heartbeat.clone());
        next::<Heartbeat>(&hb, STEP, |_| true).expect("no heartbeat");
        rig
    }

    fn cell(&self) -> &SimCellHandle {
        self.cell.as_ref().unwrap()
    }

    fn sub(&self, key: &str) -> Sub {
        self.ctl.declare_subscriber(key.to_string()).wait().unwrap()
    }

    fn send(&mut self, mode: CommandMode, x: f64, y: f64, speed: f64) -> u64 {
        self.seq += 1;
        let seq = self.seq;
        self.send_seq(seq, mode, x, y, speed);
        seq
    }

    fn send_seq(&self, seq: u64, mode: CommandMode, x: f64, y: f64, speed: f64) {
        let cmd = PusherCommand {
            seq,
            mode: mode as i32,
            x,
            y,
            speed,
            controller: "test".into(),
            stamp: 0.0,
        };
        self.ctl
            .put(self.keys.command.clone(), cmd.encode_to_vec())
            .wait()
            .unwrap();
    }

    fn state_sub(&self) -> Sub {
        self.sub(&self.keys.pusher_state.clone())
    }
}

/// The next message on `sub` satisfying `pred`, within `timeout`.
fn next<M: Message + Default>(sub: &Sub, timeout: Duration, pred: impl Fn(&M) -> bool) -> Option<M> {
    let end = Instant::now() + timeout;
    loop {
        let left = end.checked_duration_since(Instant::now())?;
        let sample = sub.recv_timeout(left).ok()??;
        if let Ok(m) = M::decode(&*sample.payload().to_bytes())
            && pred(&m)
        {
            return Some(m);
        }
    }
}

/// Every message on `sub` during `window`.
fn collect<M: Message + Default>(sub: &Sub, window: Duration) -> Vec<M> {
    let end = Instant::now() + window;
    let mut out = Vec::new();
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        match sub.recv_timeout(left) {
            Ok(Some(s)) => out.extend(M::decode(&*s.payload().to_bytes()).ok()),
            _ => break,
        }
    }
    out
}

fn drain(sub: &Sub) {
    while let Ok(Some(_)) = sub.try_recv() {}
}

#[test]
fn publishes_description_heartbeat_mocap_and_pusher_state_at_their_rates() {
    let rig = Rig::new(config("T", [0.1, 0.1, 0.0]));
    let subs = [
        rig.keys.description.clone(),
        rig.keys.heartbeat.clone(),
        rig.keys.mocap.clone(),
        rig.keys.pusher_state.clone(),
    ]
    .map(|k| rig.sub(&k));
    let first = next::<MocapSample>(&subs[2], STEP, |_| true).expect("mocap");
    assert!(
        (first.x - 0.1).abs() < 1e-4 && (first.y - 0.1).abs() < 1e-4,
        "{first:?}"
    );
    for s in &subs {
        drain(s);
    }
    let window = Duration::from_millis(2500);
    let t0 = Instant::now();
    let (desc, hb, mocap, ps) = std::thread::scope(|sc| {
        let d = sc.spawn(|| collect::<CellDescription>(&subs[0], window));
        let h = sc.spawn(|| collect::<Heartbeat>(&subs[1], window));
        let m = sc.spawn(|| collect::<MocapSample>(&subs[2], window));
        let p = collect::<PusherState>(&subs[3], window);
        (d.join().unwrap(), h.join().unwrap(), m.join().unwrap(), p)
    });
    let secs = t0.elapsed().as_secs_f64();
    let rate = |n: usize| n as f64 / secs;
    assert!(desc.len() >= 2, "{} descriptions in {secs:.2} s", desc.len());
    assert_eq!(&desc[0], rig.cell().description());
    assert!(
        (rate(hb.len()) - 50.0).abs() < 7.5,
        "heartbeat {:.1} Hz",
        rate(hb.len())
    );
    assert!(
        (rate(mocap.len()) - 120.0).abs() < 18.0,
        "mocap {:.1} Hz",
        rate(mocap.len())
    );
    assert!(
        (rate(ps.len()) - 120.0).abs() < 18.0,
        "pusher state {:.1} Hz",
        rate(ps.len())
    );
    // No drops configured: consecutive seqs, stamps 1/120 s apart.
    assert!(mocap.windows(2).all(|w| w[1].seq == w[0].seq + 1), "mocap seq gaps");
    assert!(hb.windows(2).all(|w| w[1].seq == w[0].seq + 1), "heartbeat seq gaps");
    let span = mocap.last().unwrap().stamp - mocap[0].stamp;
    let mean = span / (mocap.len() - 1) as f64;
    assert!((mean - 1.0 / 120.0).abs() < 1e-6, "mocap stamp spacing {mean}");
    assert!(
        hb.iter()
            .all(|h| h.status == CellStatus::Ready as i32 && h.reason.is_empty())
    );
    let snap = rig.cell().snapshot();
    println!(
        "rates over {secs:.2} s: heartbeat {:.1} Hz, mocap {:.1} Hz, pusher state {:.1} Hz, {} descriptions; \
         mean physics step {:.1} µs, overruns {}",
        rate(hb.len()),
        rate(mocap.len()),
        rate(ps.len()),
        desc.len(),
        snap.mean_step_us,
        snap.overruns
    );
}

#[test]
fn commands_outside_the_limits_are_rejected_naming_the_field() {
    let mut rig = Rig::new(config("T", [0.1, 0.1, 0.0]));
    let hb = rig.sub(&rig.keys.heartbeat.clone());
    let ps = rig.state_sub();
    let before = next::<PusherState>(&ps, STEP, |_| true).unwrap();
    for (mode, x, speed, field) in [
        (CommandMode::MoveTo, 0.5, 0.05, "PusherCommand.x/y"),
        (CommandMode::PushStep, -0.25, 0.5, "PusherCommand.speed"),
        (CommandMode::MoveTo, -0.25, 0.0, "PusherCommand.speed"),
        // Over max_speed by more than the 1e-6 tolerance.
        (CommandMode::MoveTo, -0.25, 0.1 * (1.0 + 2e-6), "PusherCommand.speed"),
    ] {
        let seq = rig.send(mode, x, -0.2, speed);
        let h = next::<Heartbeat>(&hb, STEP, |h| {
            h.status == CellStatus::Halted as i32 && h.reason.contains(field) && h.rejected_seq == seq
        })
        .unwrap_or_else(|| panic!("no rejection naming {field}"));
        assert!(
            h.reason.starts_with(&format!("rejected command seq {seq}")),
            "{}",
            h.reason
        );
        assert_eq!(h.halt_cause, HaltCause::Rejected as i32);
        // The pusher state says the same.
        let s = next::<PusherState>(&ps, STEP, |s| s.rejected_seq == seq).expect("pusher state");
        assert_eq!(
            (s.status, s.halt_cause, s.last_command_seq),
            (CellStatus::Halted as i32, HaltCause::Rejected as i32, 0)
        );
    }
    let mut unknown = PusherCommand {
        seq: 99,
        mode: 42,
        x: 0.0,
        y: 0.0,
        speed: 0.05,
        ..Default::default()
    };
    unknown.controller = "test".into();
    rig.ctl
        .put(rig.keys.command.clone(), unknown.encode_to_vec())
        .wait()
        .unwrap();
    next::<Heartbeat>(&hb, STEP, |h| h.reason.contains("PusherCommand.mode: unknown mode 42")).expect("unknown mode");
    std::thread::sleep(Duration::from_millis(300));
    drain(&ps);
    let after = next::<PusherState>(&ps, STEP, |_| true).unwrap();
    assert_eq!((after.x, after.y), (before.x, before.y), "the pusher must not move");
    assert_eq!(after.last_command_seq, 0);
    assert!(!after.moving);
    // A valid command resumes.
    let seq = rig.send(CommandMode::MoveTo, -0.25, -0.24, 0.05);
    next::<PusherState>(&ps, STEP, |s| {
        s.last_command_seq == seq && !s.moving && (s.y + 0.24).abs() < 1e-9
    })
    .expect("resumed and arrived");
    next::<Heartbeat>(&hb, STEP, |h| {
        h.status == CellStatus::Ready as i32 && h.reason.is_empty()
    })
    .expect("ready again");
}

#[test]
fn old_and_duplicate_seqs_are_ignored() {
    let rig = Rig::new(config("T", [0.1, 0.1, 0.0]));
    let ps = rig.state_sub();
    // 0.02 m at 0.1 m/s: 0.2 s, inside the command timeout.
    rig.send_seq(10, CommandMode::MoveTo, -0.25, -0.23, 0.1);
    next::<PusherState>(&ps, STEP, |s| s.last_command_seq == 10).expect("seq 10 accepted");
    rig.send_seq(5, CommandMode::MoveTo, -0.23, -0.25, 0.1);
    rig.send_seq(10, CommandMode::MoveTo, -0.23, -0.25, 0.1);
    let done = next::<PusherState>(&ps, STEP, |s| !s.moving).expect("arrived");
    assert!(
        (done.x + 0.25).abs() < 1e-9 && (done.y + 0.23).abs() < 1e-9,
        "went elsewhere: {done:?}"
    );
    assert_eq!(done.last_command_seq, 10);
    let snap = rig
        .cell()
        .wait_for(STEP, |s| s.commands_ignored == 2)
        .expect("two ignored");
    assert_eq!(snap.commands_accepted, 1);
    // A greater seq is accepted.
    rig.send_seq(11, CommandMode::MoveTo, -0.24, -0.23, 0.1);
    next::<PusherState>(&ps, STEP, |s| {
        s.last_command_seq == 11 && !s.moving && (s.x + 0.24).abs() < 1e-9
    })
    .expect("seq 11");
}

#[test]
fn halt_stops_the_pusher_at_once() {
    let mut rig = Rig::new(config("T", [0.1, 0.1, 0.0]));
    let hb = rig.sub(&rig.keys.heartbeat.clone());
    let ps = rig.state_sub();
    rig.send(CommandMode::MoveTo, -0.25, 0.0, 0.05);
    next::<PusherState>(&ps, STEP, |s| s.moving).expect("moving");
    std::thread::sleep(Duration::from_millis(100));
    rig.send_seq(0, CommandMode::Halt, f64::NAN, 0.0, 0.0);
    let h = next::<Heartbeat>(&hb, STEP, |h| h.status == CellStatus::Halted as i32).expect("halted");
    assert!(h.reason.contains("HALT"), "{}", h.reason);
    assert_eq!(h.halt_cause, HaltCause::HaltCommand as i32);
    drain(&ps);
    let s1 = next::<PusherState>(&ps, STEP, |s| !s.moving).unwrap();
    std::thread::sleep(Duration::from_millis(200));
    drain(&ps);
    let s2 = next::<PusherState>(&ps, STEP, |_| true).unwrap();
    assert_eq!((s1.x, s1.y), (s2.x, s2.y), "moved after HALT");
    assert!(
        s2.y > -0.25 + 0.002 && s2.y < -0.25 + 0.014,
        "travelled {} m before HALT",
        s2.y + 0.25
    );
}

#[test]
fn the_cell_halts_by_itself_when_commands_stop() {
    let mut rig = Rig::new(config("T", [0.1, 0.1, 0.0]));
    let hb = rig.sub(&rig.keys.heartbeat.clone());
    let ps = rig.state_sub();
    // Keepalive every 0.1 s for 0.6 s: still moving, no timeout.
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(600) {
        rig.send(CommandMode::MoveTo, -0.25, 0.1, 0.05);
        std::thread::sleep(Duration::from_millis(100));
    }
    drain(&ps);
    let s = next::<PusherState>(&ps, STEP, |_| true).unwrap();
    assert!(s.moving, "kept alive: {s:?}");
    assert!(s.y + 0.25 > 0.02, "travelled {}", s.y + 0.25);
    // Then silence: halted by the timeout within 0.3 s (+ slack).
    let y0 = s.y;
    let h = next::<Heartbeat>(&hb, STEP, |h| h.status == CellStatus::Halted as i32).expect("self-halt");
    assert!(h.reason.starts_with("command timeout"), "{}", h.reason);
    assert_eq!(h.halt_cause, HaltCause::CommandTimeout as i32);
    let quiet = t0.elapsed() - Duration::from_millis(600);
    assert!(quiet < Duration::from_millis(900), "halted only after {quiet:?}");
    drain(&ps);
    let s = next::<PusherState>(&ps, STEP, |_| true).unwrap();
    assert!(!s.moving);
    // At 0.05 m/s for ≤ 0.3 s after the last command (sent ≤ 0.1 s before y0 was read).
    assert!(s.y - y0 < 0.05 * 0.3 + 0.002, "went on for {} m", s.y - y0);
}

#[test]
fn reset_puts_the_object_where_asked() {
    let rig = Rig::new(config("L", [0.1, 0.1, 0.0]));
    let mocap = rig.sub(&rig.keys.mocap.clone());
    let hb = rig.sub(&rig.keys.heartbeat.clone());
    let put_reset = |r: &CellReset| rig.ctl.put(rig.keys.reset.clone(), r.encode_to_vec()).wait().unwrap();
    let r = CellReset {
        x: -0.1,
        y: 0.05,
        theta: 1.0,
        pusher_x: 0.25,
        pusher_y: 0.25,
        lifted: true,
        seed: 3,
    };
    put_reset(&r);
    let m = next::<MocapSample>(&mocap, STEP, |m| (m.x + 0.1).abs() < 1e-4 && (m.y - 0.05).abs() < 1e-4)
        .expect("mocap at the reset pose");
    assert!((m.theta - 1.0).abs() < 1e-3, "θ {}", m.theta);
    let snap = rig.cell().wait_for(STEP, |s| s.resets == 1).unwrap();
    let p = snap.object;
    assert!(
        (p[0] + 0.1).abs() < 1e-4 && (p[1] - 0.05).abs() < 1e-4 && (p[2] - 1.0).abs() < 1e-3,
        "{p:?}"
    );
    assert!(snap.lifted && (snap.pusher[0] - 0.25).abs() < 1e-9);
    // The object stays there.
    std::thread::sleep(Duration::from_millis(500));
    let q = rig.cell().true_pose();
    assert!((q[0] - p[0]).hypot(q[1] - p[1]) < 1e-4, "{q:?}");
    // A reset out of the workspace is refused, with the reason.
    put_reset(&CellReset { x: 0.5, ..r });
    let h = next::<Heartbeat>(&hb, STEP, |h| h.reason.starts_with("reset rejected")).expect("refused");
    assert!(h.reason.contains("CellReset.x/y"), "{}", h.reason);
    assert_eq!(h.halt_cause, HaltCause::ResetRejected as i32);
    assert!((rig.cell().true_pose()[0] + 0.1).abs() < 1e-4);
    // A lowered pusher inside the object is refused too.
    put_reset(&CellReset {
        pusher_x: -0.1,
        pusher_y: 0.05,
        lifted: false,
        ..r
    });
    next::<Heartbeat>(&hb, STEP, |h| h.reason.contains("overlaps the object")).expect("overlap refused");
}

#[test]
fn mocap_noise_is_deterministic_for_a_seed() {
    let ep = free_loopback_endpoint().unwrap();
    let cells_session = open(ZenohOptions {
        listen: vec![ep.clone()],
        ..Default::default()
    });
    let ctl = open(ZenohOptions {
        connect: vec![ep],
        ..Default::default()
    });
    // Three cells on one shared session: two with seed 42, one with 43.
    let cells: Vec<SimCellHandle> = [("a", 42), ("b", 42), ("c", 43)]
        .into_iter()
        .map(|(id, seed)| {
            let mut c = config("T", [0.1, 0.1, 0.0]);
            c.cell_id = id.into();
            c.mocap = MocapConfig {
                noise_xy: 0.001,
                noise_theta: 0.01,
                seed,
                ..Default::default()
            };
            SimCell::start(c, cells_session.clone()).unwrap()
        })
        .collect();
    let subs: Vec<Sub> = cells
        .iter()
        .map(|c| ctl.declare_subscriber(c.keys().mocap.clone()).wait().unwrap())
        .collect();
    let window = |sub: &Sub| -> Vec<MocapSample> {
        // Samples 200..=230, ~1.7 s after the start.
        let mut out = Vec::new();
        while out.len() < 31 {
            let m = next::<MocapSample>(sub, STEP, |m| (200..=230).contains(&m.seq)).expect("mocap window");
            out.push(m);
        }
        out
    };
    let runs: Vec<Vec<MocapSample>> = std::thread::scope(|sc| {
        let handles: Vec<_> = subs.iter().map(|s| sc.spawn(move || window(s))).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(runs[0], runs[1], "same seed, same noise");
    assert_ne!(runs[0], runs[2], "another seed, other noise");
    let spread = runs[0].iter().map(|m| (m.x - 0.1).abs()).fold(0.0, f64::max);
    assert!(spread > 2e-4 && spread < 5e-3, "noise amplitude {spread}");
    for c in cells {
        within(STEP, "stop", move || c.stop().unwrap());
    }
}

#[test]
fn dropped_samples_leave_seq_gaps_and_latency_delays_samples() {
    let mut c = config("T", [0.1, 0.1, 0.0]);
    c.mocap = MocapConfig {
        drop_probability: 0.3,
        latency_s: 0.05,
        seed: 5,
        ..Default::default()
    };
    let rig = Rig::new(c);
    let mocap = rig.sub(&rig.keys.mocap.clone());
    let ps = rig.state_sub();
    next::<MocapSample>(&mocap, STEP, |_| true).unwrap();
    let (samples, states) = std::thread::scope(|sc| {
        let m = sc.spawn(|| collect::<MocapSample>(&mocap, Duration::from_secs(2)));
        let p = collect::<PusherState>(&ps, Duration::from_secs(2));
        (m.join().unwrap(), p)
    });
    assert!(samples.windows(2).all(|w| w[1].seq > w[0].seq), "seq increases");
    let span = (samples.last().unwrap().seq - samples[0].seq + 1) as f64;
    let lost = 1.0 - samples.len() as f64 / span;
    assert!((0.2..0.4).contains(&lost), "lost {lost:.2} of the samples");
    assert!(
        samples.windows(2).filter(|w| w[1].seq > w[0].seq + 1).count() > 20,
        "gaps"
    );
    // The newest pusher state (no latency) is ~50 ms ahead of the newest
    // mocap sample received at about the same time.
    let lag = states.last().unwrap().stamp - samples.last().unwrap().stamp;
    assert!((0.03..0.2).contains(&lag), "mocap lags by {lag:.3} s");
}

#[test]
fn a_planar_cell_rejects_lift_and_lower() {
    let mut c = config("L", [0.1, 0.1, 0.0]);
    c.can_lift = false;
    let mut rig = Rig::new(c);
    let desc = rig.sub(&rig.keys.description.clone());
    let d = next::<CellDescription>(&desc, STEP, |_| true).expect("description");
    assert!(!d.can_lift);
    let hb = rig.sub(&rig.keys.heartbeat.clone());
    for mode in [CommandMode::Lift, CommandMode::Lower] {
        rig.send(mode, 0.0, 0.0, 0.0);
        let h = next::<Heartbeat>(&hb, STEP, |h| h.status == CellStatus::Halted as i32).expect("rejected");
        assert!(
            h.reason.contains(mode.as_str_name()) && h.reason.contains("cannot lift"),
            "{}",
            h.reason
        );
        // The next heartbeat still reports it (the reason stays until a command is accepted).
        drain(&hb);
    }
}

#[test]
fn push_step_while_lifted_is_rejected_until_lowered() {
    let mut c = config("T", [0.1, 0.1, 0.0]);
    c.pusher_lifted = true;
    let mut rig = Rig::new(c);
    let hb = rig.sub(&rig.keys.heartbeat.clone());
    let ps = rig.state_sub();
    let s = next::<PusherState>(&ps, STEP, |_| true).unwrap();
    assert!(s.lifted && s.height == PusherHeight::Lifted as i32, "{s:?}");
    rig.send(CommandMode::PushStep, -0.25, -0.24, 0.05);
    let h = next::<Heartbeat>(&hb, STEP, |h| h.status == CellStatus::Halted as i32).expect("rejected");
    assert!(
        h.reason.contains("PUSH_STEP while the pusher is lifted"),
        "{}",
        h.reason
    );
    let seq = rig.send(CommandMode::Lower, 0.0, 0.0, 0.0);
    let s = next::<PusherState>(&ps, STEP, |s| s.last_command_seq == seq && !s.moving && !s.lifted).expect("lowered");
    assert_eq!(
        (s.height, s.status),
        (PusherHeight::Lowered as i32, CellStatus::Ready as i32)
    );
    let seq = rig.send(CommandMode::PushStep, -0.25, -0.24, 0.05);
    next::<PusherState>(&ps, STEP, |s| {
        s.last_command_seq == seq && !s.moving && (s.y + 0.24).abs() < 1e-9
    })
    .expect("pushed");
}

#[test]
fn pushing_over_the_protocol_moves_the_object() {
    let mut c = config("T", [0.0, 0.0, 0.0]);
    let t = c.object.clone();
    let (lo, _) = t.polygon().bounds();
    let start_y = lo.y - c.physics.pusher_radius - 0.002;
    c.pusher_start = Some([t.com().x, start_y]);
    let mut rig = Rig::new(c);
    let mocap = rig.sub(&rig.keys.mocap.clone());
    // 3 cm at 0.05 m/s (0.6 s), with a keepalive every 0.1 s.
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(700) {
        rig.send(CommandMode::PushStep, t.com().x, start_y + 0.03, 0.05);
        std::thread::sleep(Duration::from_millis(100));
    }
    let snap = rig.cell().wait_for(STEP, |s| !s.moving).unwrap();
    assert_eq!(snap.status, CellStatus::Ready, "{}", snap.reason);
    std::thread::sleep(Duration::from_millis(200));
    drain(&mocap);
    let m = next::<MocapSample>(&mocap, STEP, |_| true).unwrap();
    assert!((m.y - 0.028).abs() < 0.002, "object at {m:?}");
    assert!(m.x.abs() < 0.002 && m.theta.abs() < 0.02, "{m:?}");
}

#[test]
fn kill_is_silent_and_stop_says_goodbye() {
    let rig = Rig::new(config("T", [0.1, 0.1, 0.0]));
    let hb = rig.sub(&rig.keys.heartbeat.clone());
    let Rig { mut cell, ctl, .. } = rig;
    let c = cell.take().unwrap();
    within(STEP, "kill", move || c.kill());
    drain(&hb);
    std::thread::sleep(Duration::from_millis(50));
    drain(&hb);
    assert!(
        collect::<Heartbeat>(&hb, Duration::from_millis(300)).is_empty(),
        "heartbeats after kill"
    );
    drop(ctl);

    let rig = Rig::new(config("T", [0.1, 0.1, 0.0]));
    let hb = rig.sub(&rig.keys.heartbeat.clone());
    let Rig {
        mut cell, ctl: _ctl, ..
    } = rig;
    let c = cell.take().unwrap();
    within(STEP, "stop", move || c.stop().unwrap());
    let last = collect::<Heartbeat>(&hb, Duration::from_millis(300));
    let last = last.last().expect("a last heartbeat");
    assert_eq!(last.status, CellStatus::Halted as i32);
    assert_eq!(last.reason, "cell stopped");
}

#[test]
fn bad_configurations_name_the_field() {
    let mut c = config("T", [0.1, 0.1, 0.0]);
    c.cell_id = "a/b".into();
    assert!(c.validate().unwrap_err().to_string().starts_with("cell_id:"));
    let mut c = config("T", [0.5, 0.1, 0.0]);
    assert!(c.validate().unwrap_err().to_string().starts_with("start:"));
    c.start = [0.1, 0.1, 0.0];
    c.pusher_start = Some([0.1, 0.1]);
    assert!(c.validate().unwrap_err().to_string().starts_with("pusher_start:"));
    c.pusher_start = None;
    c.mocap.rate_hz = 1000.0;
    assert!(c.validate().unwrap_err().to_string().starts_with("mocap.rate_hz:"));
}

#[test]
fn fault_injection_reports_fault_and_pauses_streams() {
    let mut rig = Rig::new(config("T", [0.1, 0.1, 0.0]));
    let hb = rig.sub(&rig.keys.heartbeat.clone());
    let mocap = rig.sub(&rig.keys.mocap.clone());
    let ps = rig.state_sub();
    rig.cell().set_fault(Some("e-stop pressed".into())).unwrap();
    let h = next::<Heartbeat>(&hb, STEP, |h| h.status == CellStatus::Fault as i32).expect("FAULT");
    assert_eq!(h.reason, "e-stop pressed");
    rig.send(CommandMode::MoveTo, -0.25, -0.2, 0.05);
    std::thread::sleep(Duration::from_millis(200));
    drain(&ps);
    let s = next::<PusherState>(&ps, STEP, |_| true).unwrap();
    assert_eq!((s.x, s.y, s.moving), (-0.25, -0.25, false), "moved in FAULT");
    rig.cell().set_fault(None).unwrap();
    let h = next::<Heartbeat>(&hb, STEP, |h| h.status == CellStatus::Halted as i32).expect("cleared");
    assert_eq!(h.reason, "fault cleared");

    // Mocap paused: heartbeats go on, mocap stops, then resumes with a seq jump.
    drain(&mocap);
    let before = next::<MocapSample>(&mocap, STEP, |_| true).unwrap();
    rig.cell().set_mocap_paused(true);
    std::thread::sleep(Duration::from_millis(30));
    drain(&mocap);
    drain(&hb);
    assert!(
        collect::<MocapSample>(&mocap, Duration::from_millis(250)).is_empty(),
        "mocap while paused"
    );
    assert!(
        collect::<Heartbeat>(&hb, Duration::from_millis(100)).len() >= 3,
        "heartbeats stopped too"
    );
    rig.cell().set_mocap_paused(false);
    let after = next::<MocapSample>(&mocap, STEP, |_| true).unwrap();
    assert!(after.seq > before.seq + 30, "seq {} → {}", before.seq, after.seq);

    // Heartbeat paused: mocap goes on.
    rig.cell().set_heartbeat_paused(true);
    std::thread::sleep(Duration::from_millis(30));
    drain(&hb);
    drain(&mocap);
    assert!(
        collect::<Heartbeat>(&hb, Duration::from_millis(250)).is_empty(),
        "heartbeats while paused"
    );
    assert!(
        collect::<MocapSample>(&mocap, Duration::from_millis(100)).len() >= 6,
        "mocap stopped too"
    );
    rig.cell().set_heartbeat_paused(false);
    next::<Heartbeat>(&hb, STEP, |_| true).expect("heartbeats again");
}

#[test]
fn a_lower_halted_part_way_reports_between_and_a_reset_zeroes_the_seqs() {
    let mut c = config("T", [0.1, 0.1, 0.0]);
    c.pusher_lifted = true;
    let mut rig = Rig::new(c);
    let ps = rig.state_sub();
    let lower = rig.send(CommandMode::Lower, 0.0, 0.0, 0.0);
    let s = next::<PusherState>(&ps, STEP, |s| s.last_command_seq == lower && s.moving).expect("lowering");
    assert_eq!((s.height, s.lifted), (PusherHeight::Between as i32, false));
    let halt = rig.send(CommandMode::Halt, 0.0, 0.0, 0.0);
    let s = next::<PusherState>(&ps, STEP, |s| s.last_command_seq == halt && !s.moving).expect("halted");
    assert_eq!(
        (s.status, s.halt_cause, s.height, s.lifted),
        (
            CellStatus::Halted as i32,
            HaltCause::HaltCommand as i32,
            PusherHeight::Between as i32,
            false
        ),
        "a LOWER halted part-way does not look complete"
    );
    // PUSH_STEP needs LOWERED.
    let push = rig.send(CommandMode::PushStep, -0.25, -0.24, 0.05);
    let s = next::<PusherState>(&ps, STEP, |s| s.rejected_seq == push).expect("rejected");
    assert_eq!((s.halt_cause, s.last_command_seq), (HaltCause::Rejected as i32, halt));
    // LOWER from BETWEEN goes on down; then a reset zeroes both seqs.
    let lower = rig.send(CommandMode::Lower, 0.0, 0.0, 0.0);
    let s = next::<PusherState>(&ps, STEP, |s| s.last_command_seq == lower && !s.moving).expect("lowered");
    assert_eq!(
        (s.height, s.status),
        (PusherHeight::Lowered as i32, CellStatus::Ready as i32)
    );
    let r = CellReset {
        x: 0.1,
        y: 0.1,
        theta: 0.0,
        pusher_x: -0.25,
        pusher_y: -0.25,
        lifted: false,
        seed: 0,
    };
    rig.ctl.put(rig.keys.reset.clone(), r.encode_to_vec()).wait().unwrap();
    let s = next::<PusherState>(&ps, STEP, |s| s.last_command_seq == 0).expect("seq reset");
    assert_eq!((s.rejected_seq, s.status), (0, CellStatus::Ready as i32));
    // A new session: seq 1 is accepted although it is below the old seqs.
    rig.send_seq(1, CommandMode::MoveTo, -0.25, -0.24, 0.05);
    next::<PusherState>(&ps, STEP, |s| s.last_command_seq == 1 && !s.moving).expect("seq 1 accepted");
}

#[test]
fn a_lift_during_a_planar_move_replaces_it_and_keepalives_continue_it() {
    let mut rig = Rig::new(config("T", [0.1, 0.1, 0.0]));
    let ps = rig.state_sub();
    rig.send(CommandMode::MoveTo, -0.25, 0.0, 0.05);
    next::<PusherState>(&ps, STEP, |s| s.moving && s.y > -0.245).expect("moving");
    let lift = rig.send(CommandMode::Lift, 0.0, 0.0, 0.0);
    let at = next::<PusherState>(&ps, STEP, |s| s.last_command_seq == lift).expect("lift accepted");
    // LIFT again while lifting: a keepalive, accepted, the lift goes on.
    let again = rig.send(CommandMode::Lift, 0.0, 0.0, 0.0);
    let done = next::<PusherState>(&ps, STEP, |s| s.last_command_seq == again && !s.moving).expect("lifted");
    assert_eq!(
        (done.height, done.status),
        (PusherHeight::Lifted as i32, CellStatus::Ready as i32)
    );
    assert!(
        (done.y - at.y).abs() < 5e-4,
        "the horizontal motion went on after LIFT: {} → {}",
        at.y,
        done.y
    );
}
