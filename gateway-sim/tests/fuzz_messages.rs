//! Fuzzing every cell-protocol message a cell or a controller decodes
//! (issue 11): valid encodings mutated, and random bytes, through
//! `switchpush_cell::decode` for each of the seven messages, then the
//! commands, claims and resets that decode fed to the simulated cell's
//! command state machine in random order.
//!
//! Asserted for every input: no panic; an error names the message and the
//! field; what decodes passed validation (every number the cell or the
//! controller acts on is finite); a decoded input allocates at most a small
//! multiple of its own size; the cell never moves its pusher outside the
//! workspace or faster than its limit, and a command it does not execute is
//! answered with a reason.
//!
//! Cases: `SWITCHPUSH_FUZZ_CASES` (default 256 per target); the coverage-
//! guided run is `fuzz/` (BENCHMARKS.md, "Fuzzing").

use proptest::prelude::*;
use switchpush_cell::msg::{
    CellClaim, CellDescription, CellReset, CommandMode, Heartbeat, MocapSample, ProtocolVersion, PusherCommand,
    PusherState, Workspace,
};
use switchpush_cell::{CellError, decode, encode};
use switchpush_gateway_sim::logic::{CellLogic, ClaimVerdict, Verdict};
use switchpush_testkit::{Meter, bytes_input, config};

#[global_allocator]
static ALLOC: Meter = Meter;

fn desc() -> CellDescription {
    CellDescription {
        protocol_version: ProtocolVersion::ProtocolVersion1 as i32,
        cell_id: "lab1".into(),
        workspace: Some(Workspace {
            x_min: -0.25,
            x_max: 0.25,
            y_min: -0.25,
            y_max: 0.25,
        }),
        pusher_radius: 0.012,
        can_lift: true,
        mocap_rate_hz: 120.0,
        max_speed: 0.1,
        command_timeout_s: 0.3,
        object: "T".into(),
        simulated: true,
        heartbeat_period_s: 0.02,
        claim_ttl_s: 1.0,
    }
}

fn command(seq: u64, mode: CommandMode, x: f64, y: f64) -> PusherCommand {
    PusherCommand {
        seq,
        mode: mode as i32,
        x,
        y,
        speed: 0.05,
        controller: "worker-1#7.1".into(),
        stamp: 1.5,
    }
}

fn commands() -> Vec<Vec<u8>> {
    [
        CommandMode::MoveTo,
        CommandMode::PushStep,
        CommandMode::Lift,
        CommandMode::Lower,
        CommandMode::Halt,
    ]
    .iter()
    .enumerate()
    .map(|(i, m)| encode(&command(i as u64 + 1, *m, 0.1, -0.05)))
    .collect()
}

/// An error names its message (decode) or its field (validation).
fn named(e: &CellError, message: &str) {
    match e {
        CellError::Decode { message_type, reason } => {
            assert_eq!(*message_type, message);
            assert!(!reason.is_empty());
        }
        CellError::Invalid { field, message: m } => {
            assert!(!field.is_empty() && !m.is_empty(), "{e}");
        }
        CellError::Zenoh(_) => panic!("a decode error is never a zenoh one: {e}"),
    }
}

/// Decodes `bytes` as `M` with the allocation measured: at most 1 MiB
/// plus 64 times the input (prost keeps repeated fields and strings, no
/// more; the slack covers the other tests' threads, which the meter
/// counts too).
fn measured<M: prost::Message + Default + switchpush_cell::codec::Validate>(bytes: &[u8]) -> Result<M, CellError> {
    let (r, peak) = Meter::peak_during(|| decode::<M>(bytes));
    assert!(
        peak <= (1 << 20) + 64 * bytes.len(),
        "{} bytes decoding {} input bytes",
        peak,
        bytes.len()
    );
    r
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn descriptions(bytes in bytes_input(vec![encode(&desc())])) {
        match measured::<CellDescription>(&bytes) {
            Ok(d) => {
                let w = d.workspace.expect("a valid description has a workspace");
                prop_assert!(finite(&[w.x_min, w.x_max, w.y_min, w.y_max, d.pusher_radius, d.max_speed]));
                prop_assert!(w.x_min < w.x_max && w.y_min < w.y_max);
                prop_assert!(d.max_speed > 0.0 && d.command_timeout_s > 0.0);
            }
            Err(e) => named(&e, "CellDescription"),
        }
    }

    #[test]
    fn heartbeats_samples_and_states(
        hb in bytes_input(vec![encode(&Heartbeat { cell_id: "lab1".into(), seq: 9, stamp: 1.0, status: 1,
                                                   claimed_by: "w#1.1".into(), claim_remaining_s: 0.5,
                                                   ..Default::default() })]),
        mocap in bytes_input(vec![encode(&MocapSample { seq: 3, stamp: 2.0, x: 0.1, y: 0.2, theta: 0.3,
                                                        quality: Some(1.0) })]),
        state in bytes_input(vec![encode(&PusherState { seq: 4, stamp: 2.0, x: 0.1, y: 0.0, lifted: true,
                                                        last_command_seq: 3, moving: true, height: 2, status: 2,
                                                        ..Default::default() })]),
    ) {
        match measured::<Heartbeat>(&hb) {
            Ok(h) => prop_assert!(h.stamp.is_finite() && h.claim_remaining_s.is_finite()),
            Err(e) => named(&e, "Heartbeat"),
        }
        match measured::<MocapSample>(&mocap) {
            Ok(m) => prop_assert!(finite(&[m.stamp, m.x, m.y, m.theta])),
            Err(e) => named(&e, "MocapSample"),
        }
        match measured::<PusherState>(&state) {
            Ok(s) => prop_assert!(finite(&[s.stamp, s.x, s.y])),
            Err(e) => named(&e, "PusherState"),
        }
    }

    /// Commands, claims and resets in any order reach the cell's state
    /// machine, which never leaves the workspace, never exceeds its speed
    /// limit and says why whenever it does not execute a command.
    #[test]
    fn the_cell_survives_any_message_sequence(
        inputs in proptest::collection::vec(
            (0u8..3, bytes_input(commands()), bytes_input(vec![encode(&CellClaim { controller: "worker-1#7.1".into(),
                                                                              release: false, stamp: 1.0 })]),
             bytes_input(vec![encode(&CellReset { x: 0.0, y: 0.0, theta: 0.0, pusher_x: -0.1, pusher_y: 0.0,
                                                   ..Default::default() })]),
             0.0f64..0.2),
            1..24),
    ) {
        let d = desc();
        let w = d.workspace.unwrap();
        let mut cell = CellLogic::new(&d, 0.015, 0.062, 0.05);
        let mut p = [-0.1, 0.0, 0.062];
        let mut now = 0.0;
        let dt = 1.0 / 480.0;
        for (kind, cmd, claim, reset, wait) in inputs {
            match kind {
                0 => match measured::<PusherCommand>(&cmd) {
                    Ok(c) => match cell.on_command(&c, now, p) {
                        Verdict::Rejected(why) | Verdict::Refused(why) => prop_assert!(!why.is_empty()),
                        Verdict::Accepted | Verdict::Ignored => {}
                    },
                    Err(e) => named(&e, "PusherCommand"),
                },
                1 => match measured::<CellClaim>(&claim) {
                    Ok(c) => {
                        if let ClaimVerdict::Refused(why) = cell.on_claim(&c, now) {
                            prop_assert!(!why.is_empty());
                        }
                    }
                    Err(e) => named(&e, "CellClaim"),
                },
                _ => match measured::<CellReset>(&reset) {
                    Ok(r) => {
                        prop_assert!(finite(&[r.x, r.y, r.theta, r.pusher_x, r.pusher_y]));
                        cell.reset();
                    }
                    Err(e) => named(&e, "CellReset"),
                },
            }
            // The physics thread's steps until the next message.
            let end = now + wait;
            while now < end {
                cell.tick(now);
                let next = cell.next_pusher(p, dt);
                let speed = ((next[0] - p[0]).powi(2) + (next[1] - p[1]).powi(2)).sqrt() / dt;
                prop_assert!(finite(&next));
                prop_assert!(speed <= d.max_speed * (1.0 + 1e-6) + 1e-9, "{speed} m/s");
                let inside = |v: f64, lo: f64, hi: f64| v >= lo - 1e-9 && v <= hi + 1e-9;
                prop_assert!(inside(next[0], w.x_min, w.x_max) && inside(next[1], w.y_min, w.y_max),
                             "pusher at {next:?}");
                p = next;
                now += dt;
            }
        }
    }
}
