//! The revision 2 command state machine of the simulated cell, step by
//! step without networking: vertical motions under the command timeout and
//! keepalives, a LOWER halted part-way, LIFT replacing a planar move,
//! completion on the measured pusher, seqs across a reset, and each of the
//! deliberate violations ([`Quirks`]) on its own.

use switchpush_cell::msg::{
    CellDescription, CellStatus, CommandMode, HaltCause, ProtocolVersion, PusherCommand, PusherHeight, Workspace,
};
use switchpush_gateway_sim::logic::{CellLogic, Quirks, Verdict};

fn desc(can_lift: bool) -> CellDescription {
    CellDescription {
        protocol_version: ProtocolVersion::ProtocolVersion1 as i32,
        cell_id: "t".into(),
        workspace: Some(Workspace {
            x_min: -0.3,
            x_max: 0.3,
            y_min: -0.3,
            y_max: 0.3,
        }),
        pusher_radius: 0.012,
        can_lift,
        mocap_rate_hz: 120.0,
        max_speed: 0.1,
        command_timeout_s: 0.3,
        object: "T".into(),
        simulated: true,
        heartbeat_period_s: 0.02,
        claim_ttl_s: 0.0,
    }
}

fn cmd(seq: u64, mode: CommandMode, x: f64, y: f64, speed: f64) -> PusherCommand {
    PusherCommand {
        seq,
        mode: mode as i32,
        x,
        y,
        speed,
        controller: "c".into(),
        stamp: 0.0,
    }
}

const LO: f64 = 0.015;
const HI: f64 = 0.062;

/// Steps the logic as the physics thread does, with a kinematic pusher
/// (the measured position is the last reference), for `secs` from `t`.
fn run(l: &mut CellLogic, mut p: [f64; 3], t: &mut f64, secs: f64) -> [f64; 3] {
    let dt = 1.0 / 480.0;
    let end = *t + secs;
    while *t < end {
        l.tick(*t);
        p = l.next_pusher(p, dt);
        *t += dt;
    }
    p
}

#[test]
fn vertical_motions_time_out_and_keepalives_continue_them() {
    // A slow lift: 0.047 m at 0.05 m/s is 0.94 s, over the 0.3 s timeout.
    let mut l = CellLogic::new(&desc(true), LO, HI, 0.05);
    let mut t = 0.0;
    let p = [0.0, 0.0, LO];
    assert_eq!(
        l.on_command(&cmd(1, CommandMode::Lift, 0.0, 0.0, 0.0), t, p),
        Verdict::Accepted
    );
    let p = run(&mut l, p, &mut t, 0.5);
    assert_eq!(
        (l.status(), l.halt_cause()),
        (CellStatus::Halted, HaltCause::CommandTimeout)
    );
    assert!(
        l.reason().starts_with("command timeout: no command accepted"),
        "{}",
        l.reason()
    );
    assert_eq!(l.height(p[2]), PusherHeight::Between);
    assert!(p[2] > LO + 0.01 && p[2] < HI - 0.01, "z {}", p[2]);
    // LIFT from BETWEEN continues; re-sent every 0.1 s it completes.
    let mut p = p;
    for seq in 2..20 {
        assert_eq!(
            l.on_command(&cmd(seq, CommandMode::Lift, 0.0, 0.0, 0.0), t, p),
            Verdict::Accepted
        );
        p = run(&mut l, p, &mut t, 0.1);
    }
    assert_eq!(p[2], HI);
    let r = l.report(p[2]);
    assert_eq!(
        (r.status, r.height, r.lifted, r.moving),
        (CellStatus::Ready, PusherHeight::Lifted, true, false)
    );
    // LIFT when lifted: accepted, READY at once.
    assert_eq!(
        l.on_command(&cmd(30, CommandMode::Lift, 0.0, 0.0, 0.0), t, p),
        Verdict::Accepted
    );
    assert_eq!(
        (l.status(), l.moving(), l.last_command_seq()),
        (CellStatus::Ready, false, 30)
    );
}

#[test]
fn a_lower_halted_part_way_is_between() {
    let mut l = CellLogic::new(&desc(true), LO, HI, 0.25);
    let mut t = 0.0;
    let p = [0.0, 0.0, HI];
    l.on_command(&cmd(1, CommandMode::Lower, 0.0, 0.0, 0.0), t, p);
    let p = run(&mut l, p, &mut t, 0.05);
    assert_eq!(l.report(p[2]).height, PusherHeight::Between);
    l.on_command(&cmd(2, CommandMode::Halt, 0.0, 0.0, 0.0), t, p);
    let p = run(&mut l, p, &mut t, 0.05);
    let r = l.report(p[2]);
    assert_eq!(
        (r.status, r.halt_cause, r.height, r.lifted, r.moving),
        (
            CellStatus::Halted,
            HaltCause::HaltCommand,
            PusherHeight::Between,
            false,
            false
        )
    );
    for (seq, mode) in [(3, CommandMode::MoveTo), (4, CommandMode::PushStep)] {
        let v = l.on_command(&cmd(seq, mode, 0.1, 0.0, 0.05), t, p);
        assert!(
            matches!(&v, Verdict::Rejected(r) if r.contains("between lowered and lifted")),
            "{v:?}"
        );
        let r = l.report(p[2]);
        assert_eq!(
            (r.halt_cause, r.rejected_seq, r.last_command_seq),
            (HaltCause::Rejected, seq, 2)
        );
        assert!(
            r.reason
                .starts_with(&format!("rejected command seq {seq}: PusherCommand.mode")),
            "{}",
            r.reason
        );
    }
    // LOWER from BETWEEN continues down.
    assert_eq!(
        l.on_command(&cmd(5, CommandMode::Lower, 0.0, 0.0, 0.0), t, p),
        Verdict::Accepted
    );
    assert_eq!(l.halt_cause(), HaltCause::Unspecified);
    let p = run(&mut l, p, &mut t, 0.5);
    assert_eq!(
        (p[2], l.height(p[2]), l.status()),
        (LO, PusherHeight::Lowered, CellStatus::Ready)
    );
    assert_eq!(l.rejected_seq(), 4, "rejected_seq stays until a reset");
}

#[test]
fn lift_replaces_a_planar_move_where_the_pusher_is() {
    let mut l = CellLogic::new(&desc(true), LO, HI, 0.25);
    let mut t = 0.0;
    let p = [0.0, 0.0, LO];
    l.on_command(&cmd(1, CommandMode::MoveTo, 0.2, 0.0, 0.1), t, p);
    let p = run(&mut l, p, &mut t, 0.1);
    assert!((p[0] - 0.01).abs() < 1e-3, "{p:?}");
    l.on_command(&cmd(2, CommandMode::Lift, 0.0, 0.0, 0.0), t, p);
    let q = run(&mut l, p, &mut t, 0.5);
    assert_eq!(
        (q[0], q[1], q[2]),
        (p[0], p[1], HI),
        "the horizontal motion stopped at once"
    );
    assert!(l.is_lifted(q[2]) && !l.moving());
    // A MOVE_TO during a LIFT in progress is rejected (BETWEEN).
    l.on_command(&cmd(3, CommandMode::Lower, 0.0, 0.0, 0.0), t, q);
    let q = run(&mut l, q, &mut t, 0.02);
    assert!(matches!(
        l.on_command(&cmd(4, CommandMode::MoveTo, 0.1, 0.0, 0.05), t, q),
        Verdict::Rejected(_)
    ));
}

#[test]
fn completion_waits_for_the_measured_pusher() {
    let mut l = CellLogic::new(&desc(true), LO, HI, 0.25);
    let dt = 0.01;
    l.on_command(&cmd(1, CommandMode::MoveTo, 0.01, 0.0, 0.1), 0.0, [0.0, 0.0, LO]);
    // A pusher lagging its reference: 2 mm short of the target, then 0.5 mm.
    let mut p = [0.0, 0.0, LO];
    for _ in 0..20 {
        l.next_pusher(p, dt);
    }
    assert!(l.moving(), "the reference arrived, the pusher did not");
    p[0] = 0.008;
    l.next_pusher(p, dt);
    l.next_pusher(p, dt);
    assert!(l.moving(), "2 mm away");
    p[0] = 0.0095;
    l.next_pusher(p, dt);
    assert!(l.moving(), "within 1 mm but moving at 0.15 m/s");
    l.next_pusher(p, dt);
    assert!(!l.moving() && l.status() == CellStatus::Ready);
    // The next line starts from the measured position, not the reference.
    l.on_command(&cmd(2, CommandMode::MoveTo, 0.0095, 0.01, 0.1), 1.0, p);
    let r = l.next_pusher(p, dt);
    assert!((r[0] - 0.0095).abs() < 1e-12 && (r[1] - 0.001).abs() < 1e-12, "{r:?}");
}

#[test]
fn reset_zeroes_the_seqs_and_starts_a_session() {
    let mut l = CellLogic::new(&desc(true), LO, HI, 0.25);
    let p = [0.0, 0.0, LO];
    l.on_command(&cmd(7, CommandMode::MoveTo, 0.1, 0.0, 0.05), 0.0, p);
    l.on_command(&cmd(8, CommandMode::MoveTo, 0.5, 0.0, 0.05), 0.01, p);
    assert_eq!((l.last_command_seq(), l.rejected_seq()), (7, 8));
    l.reset();
    assert_eq!(
        (l.last_command_seq(), l.rejected_seq(), l.status()),
        (0, 0, CellStatus::Ready)
    );
    assert_eq!(
        l.on_command(&cmd(1, CommandMode::MoveTo, 0.1, 0.0, 0.05), 0.02, p),
        Verdict::Accepted
    );
}

#[test]
fn each_quirk_is_its_one_deviation() {
    let quirk = |name: &str| Quirks::each().into_iter().find(|(n, _)| *n == name).unwrap().1;
    let logic = |name: &str| CellLogic::new(&desc(true), LO, HI, 0.25).with_quirks(quirk(name));
    let p = [0.0, 0.0, LO];
    assert_eq!(Quirks::each().len(), 11);
    assert!(Quirks::each().iter().all(|(_, q)| *q != Quirks::default()));

    let mut l = logic("no_command_timeout");
    l.on_command(&cmd(1, CommandMode::MoveTo, 0.2, 0.0, 0.05), 0.0, p);
    l.tick(5.0);
    assert_eq!(l.status(), CellStatus::Moving);

    let mut l = logic("timeout_counts_ignored");
    l.on_command(&cmd(1, CommandMode::MoveTo, 0.2, 0.0, 0.05), 0.0, p);
    assert_eq!(
        l.on_command(&cmd(1, CommandMode::MoveTo, 0.2, 0.0, 0.05), 0.25, p),
        Verdict::Ignored
    );
    l.tick(0.4);
    assert_eq!(l.status(), CellStatus::Moving);

    let mut l = logic("accept_outside_workspace");
    assert_eq!(
        l.on_command(&cmd(1, CommandMode::MoveTo, 0.5, 0.0, 0.05), 0.0, p),
        Verdict::Accepted
    );
    assert!(matches!(
        l.on_command(&cmd(2, CommandMode::MoveTo, 0.1, 0.0, 0.5), 0.0, p),
        Verdict::Rejected(_)
    ));

    let mut l = logic("ignore_speed_limit");
    assert_eq!(
        l.on_command(&cmd(1, CommandMode::MoveTo, 0.1, 0.0, 0.5), 0.0, p),
        Verdict::Accepted
    );
    assert!(matches!(
        l.on_command(&cmd(2, CommandMode::MoveTo, 0.5, 0.0, 0.05), 0.0, p),
        Verdict::Rejected(_)
    ));

    let l = logic("height_unreported");
    assert_eq!(
        (l.report(LO).height, l.report(LO).lifted),
        (PusherHeight::Unspecified, false)
    );
    assert_eq!(l.height(LO), PusherHeight::Lowered);

    let mut l = logic("halted_lower_reports_lowered");
    let mut t = 0.0;
    let hi = [0.0, 0.0, HI];
    l.on_command(&cmd(1, CommandMode::Lower, 0.0, 0.0, 0.0), t, hi);
    let q = run(&mut l, hi, &mut t, 0.05);
    assert_eq!(l.report(q[2]).height, PusherHeight::Between, "while lowering");
    l.on_command(&cmd(2, CommandMode::Halt, 0.0, 0.0, 0.0), t, q);
    assert_eq!(l.report(q[2]).height, PusherHeight::Lowered);
    assert_eq!(l.height(q[2]), PusherHeight::Between);

    let mut l = logic("accept_duplicate_seq");
    l.on_command(&cmd(3, CommandMode::MoveTo, 0.1, 0.0, 0.05), 0.0, p);
    assert_eq!(
        l.on_command(&cmd(3, CommandMode::MoveTo, 0.2, 0.0, 0.05), 0.01, p),
        Verdict::Accepted
    );

    let mut l = logic("halt_cause_unreported");
    l.on_command(&cmd(1, CommandMode::Halt, 0.0, 0.0, 0.0), 0.0, p);
    assert_eq!(
        (l.halt_cause(), l.report(LO).halt_cause),
        (HaltCause::HaltCommand, HaltCause::Unspecified)
    );

    let mut l = logic("keep_seq_on_reset");
    l.on_command(&cmd(4, CommandMode::MoveTo, 0.1, 0.0, 0.05), 0.0, p);
    l.reset();
    assert_eq!(l.last_command_seq(), 4);
    assert!(logic("slow_heartbeat").quirks().slow_heartbeat);

    // A cell with claims that executes another controller's commands.
    let mut d = desc(true);
    d.claim_ttl_s = 2.0;
    let mut l = CellLogic::new(&d, LO, HI, 0.25).with_quirks(quirk("ignore_claims"));
    let claim = switchpush_gateway_sim::msg::CellClaim {
        controller: "c".into(),
        release: false,
        stamp: 0.0,
    };
    l.on_claim(&claim, 0.0);
    let mut other = cmd(1, CommandMode::MoveTo, 0.1, 0.0, 0.05);
    other.controller = "d".into();
    assert_eq!(l.on_command(&other, 0.1, p), Verdict::Accepted);
    assert_eq!(l.claim().map(|(w, _)| w), Some("c"), "the claim is still reported");
}
