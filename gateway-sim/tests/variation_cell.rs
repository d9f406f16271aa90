//! A simulated cell with a lagging (PD-driven) pusher over zenoh: the
//! PusherState reports the actual pusher, and `moving` goes false only
//! once the actual pusher has arrived. Loopback endpoints on free ports,
//! multicast scouting off, every wait bounded.

use prost::Message;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use switchpush_cell::msg::{CommandMode, PusherCommand, PusherState};
use switchpush_cell::{CellKeys, ZenohOptions};
use switchpush_core::Object;
use switchpush_gateway_sim::{ARRIVAL_TOLERANCE_M, PusherDrive, SimCell, SimCellConfig, free_loopback_endpoint};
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

type Sub = Subscriber<FifoChannelHandler<Sample>>;

/// The next pusher state satisfying `pred`, within `timeout`.
fn next_state(sub: &Sub, timeout: Duration, pred: impl Fn(&PusherState) -> bool) -> Option<PusherState> {
    let end = Instant::now() + timeout;
    loop {
        let left = end.checked_duration_since(Instant::now())?;
        let sample = sub.recv_timeout(left).ok()??;
        if let Ok(m) = PusherState::decode(&*sample.payload().to_bytes())
            && pred(&m)
        {
            return Some(m);
        }
    }
}

/// Moves a planar cell's pusher 0.1 m at 0.05 m/s with `drive`; returns
/// (the state that reported completion, how long the motion took in the
/// cell's time, the largest distance between the pusher and the ideal
/// line position while moving).
fn move_once(drive: PusherDrive) -> (PusherState, f64, f64) {
    let ep = free_loopback_endpoint().unwrap();
    let mut config = SimCellConfig::new("pd1", Object::builtin("T").unwrap(), [0.15, 0.15, 0.0]);
    config.can_lift = false;
    config.pusher_start = Some([-0.2, -0.2]);
    config.physics.variation.drive = drive;
    let keys = CellKeys::new(&config.cell_id).unwrap();
    let listen = ZenohOptions {
        listen: vec![ep.clone()],
        ..Default::default()
    };
    let cell = within(STEP, "cell start", move || {
        SimCell::start_with(config, &listen).unwrap()
    });
    let connect = ZenohOptions {
        connect: vec![ep],
        ..Default::default()
    };
    let ctl = within(STEP, "zenoh open", move || {
        zenoh::open(connect.to_config().unwrap()).wait().unwrap()
    });
    let states: Sub = ctl.declare_subscriber(keys.pusher_state.clone()).wait().unwrap();
    next_state(&states, STEP, |_| true).expect("no pusher state");
    let send = |seq: u64| {
        let cmd = PusherCommand {
            seq,
            mode: CommandMode::MoveTo as i32,
            x: -0.1,
            y: -0.2,
            speed: 0.05,
            controller: "test".into(),
            stamp: 0.0,
        };
        ctl.put(keys.command.clone(), cmd.encode_to_vec()).wait().unwrap();
    };
    send(1);
    let first = next_state(&states, STEP, |s| s.last_command_seq == 1 && s.moving).expect("never moving");
    // Keepalives every 0.1 s until completion, as a controller sends them.
    let mut seq = 1;
    let mut worst: f64 = 0.0;
    let mut last_keepalive = Instant::now();
    let done = loop {
        let s = next_state(&states, STEP, |_| true).expect("pusher states stopped");
        if s.last_command_seq >= 1 && !s.moving {
            break s;
        }
        let ideal = (-0.2 + 0.05 * (s.stamp - first.stamp)).min(-0.1);
        worst = worst.max((s.x - ideal).abs());
        if last_keepalive.elapsed() >= Duration::from_millis(100) {
            seq += 1;
            send(seq);
            last_keepalive = Instant::now();
        }
        assert!(s.stamp - first.stamp < 6.0, "no completion after 6 s: {s:?}");
    };
    // After completion the pusher is still.
    let later = next_state(&states, STEP, |s| s.stamp > done.stamp + 0.2).expect("no later state");
    assert!(
        (later.x - done.x).hypot(later.y - done.y) < 0.5e-3,
        "moved on after completion: {done:?} → {later:?}"
    );
    within(STEP, "cell stop", move || cell.stop().unwrap());
    (done, done.stamp - first.stamp, worst)
}

#[test]
fn a_pd_cell_reports_the_lagging_pusher_and_completes_on_its_actual_position() {
    let (kp, kv) = (400.0, 40.0);
    let (exact, t_exact, lag_exact) = move_once(PusherDrive::Kinematic);
    let (pd, t_pd, lag_pd) = move_once(PusherDrive::Pd { kp, kv });
    eprintln!(
        "kinematic: done in {t_exact:.3} s, worst lag {:.2} mm; PD: done in {t_pd:.3} s, worst lag {:.2} mm",
        lag_exact * 1e3,
        lag_pd * 1e3
    );
    for s in [&exact, &pd] {
        assert!(
            (s.x + 0.1).hypot(s.y + 0.2) <= ARRIVAL_TOLERANCE_M,
            "completed away from the target: {s:?}"
        );
    }
    // The exact pusher is on the ideal line (within a mocap period of
    // stamp resolution); the PD one lags it by about kv/kp·v = 5 mm.
    assert!(lag_exact < 1e-3, "kinematic lag {lag_exact}");
    assert!(lag_pd > 4e-3 && lag_pd < 7e-3, "PD lag {lag_pd}");
    assert!((t_exact - 2.0).abs() < 0.05, "kinematic took {t_exact} s");
    assert!(
        t_pd > t_exact + 0.05 && t_pd < t_exact + 0.6,
        "PD took {t_pd} s vs {t_exact}"
    );
}
