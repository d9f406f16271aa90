//! Exclusive control (revision 3, docs/cell-protocol.md §6.4): the checker
//! claims the cell before it moves it and renews the claim while it runs;
//! a second controller (the checker under another `controller` string) is
//! refused — its MOVE_TO is not executed and does not halt the cell, its
//! claim is not granted — but its HALT halts the cell; and a release frees
//! the cell. Cells without claims (`claim_ttl_s = 0`) skip these checks.

use super::ctx::{ARRIVAL, Ctx, Res, describe, dist, secs, xy};
use crate::codec::{cell_status, halt_cause};
use crate::msg::{CellStatus, CommandMode, HaltCause, Heartbeat};
use std::time::{Duration, Instant};

/// How long a cell has to show a claim or a refusal in its heartbeat (s).
const CLAIM_WAIT: f64 = 1.0;

fn ttl(cx: &Ctx) -> f64 {
    cx.d().claim_ttl_s
}

/// The name of the checker's second controller.
fn second(cx: &Ctx) -> String {
    format!("{}-second", cx.probe.controller())
}

fn no_claims(cx: &Ctx) -> Option<Res> {
    (ttl(cx) <= 0.0).then(|| Res::Skip("the cell has no exclusive control (claim_ttl_s = 0, revision 2)".into()))
}

fn claim_of(h: &Heartbeat) -> String {
    if h.claimed_by.is_empty() {
        "unclaimed".into()
    } else {
        format!("claimed by {:?} ({:.2} s left)", h.claimed_by, h.claim_remaining_s)
    }
}

/// Claims the cell, and keeps renewing it (every claim_ttl_s / 4) for the
/// rest of the run. A cell claimed by another controller blocks every
/// motion check: the checker never fights a controller in charge.
pub(crate) fn take(cx: &mut Ctx) -> Res {
    if let Some(r) = no_claims(cx) {
        return r;
    }
    let me = cx.probe.controller().to_string();
    let at = cx.probe.claim_as(&me, false);
    let got = cx
        .probe
        .wait_heartbeat(at, secs(CLAIM_WAIT), |h| (h.claimed_by == me).then(|| h.clone()));
    match got {
        Ok(h) => {
            cx.probe
                .start_renewing(Duration::from_secs_f64((ttl(cx) / 4.0).clamp(0.01, 60.0)));
            Res::Pass(format!(
                "claimed within {:.3} s: heartbeat claimed_by {:?}, {:.2} s left (claim_ttl_s {} s)",
                at.elapsed().as_secs_f64(),
                h.claimed_by,
                h.claim_remaining_s,
                ttl(cx)
            ))
        }
        Err(last) => {
            let seen = last.as_ref().map_or("no heartbeat".into(), claim_of);
            if let Some(h) = last.filter(|h| !h.claimed_by.is_empty()) {
                cx.block(&format!(
                    "the cell is claimed by another controller ({:?}): it is in use",
                    h.claimed_by
                ));
            }
            Res::Fail(format!(
                "expected a heartbeat with claimed_by {me:?} within {CLAIM_WAIT} s of a CellClaim; last: {seen}"
            ))
        }
    }
}

/// A second controller's MOVE_TO and claim are refused, and change nothing.
pub(crate) fn refuse_second(cx: &mut Ctx) -> Res {
    if let Some(r) = no_claims(cx) {
        return r;
    }
    let me = cx.probe.controller().to_string();
    let other = second(cx);
    let Some(before) = cx.probe.latest_state() else {
        return Res::Fail("no pusher state".into());
    };
    let to = cx.away(0.02);
    let seq = before.last_command_seq + 1000;
    let sent = cx
        .probe
        .send_as(&other, seq, CommandMode::MoveTo as i32, to[0], to[1], cx.v);
    let expected = format!(
        "expected a MOVE_TO from a second controller ({other:?}, seq {seq}) while {me:?} holds the claim to be \
         refused: not executed, no halt, last_command_seq and rejected_seq unchanged, and the heartbeat's \
         refused_controller/refused_seq/refused_reason saying so"
    );
    let hb = cx.probe.wait_heartbeat(sent, secs(CLAIM_WAIT), |h| {
        (h.refused_controller == other && h.refused_seq == seq).then(|| h.clone())
    });
    std::thread::sleep(secs(0.3));
    let after = cx.probe.between(|l| &l.states, sent, Instant::now());
    if let Some((_, s)) = after.iter().find(|(_, s)| {
        dist(xy(s), xy(&before)) > ARRIVAL
            || s.last_command_seq != before.last_command_seq
            || s.rejected_seq != before.rejected_seq
            || s.status != before.status
    }) {
        let s = *s;
        cx.stop();
        let back = cx.motion(CommandMode::MoveTo, xy(&before), cx.v, Default::default(), true);
        if let Err(e) = back {
            cx.block(&format!(
                "could not return to the track after the second controller's move: {e}"
            ));
        }
        return Res::Fail(format!("{expected}; observed {}", describe(&s)));
    }
    let h = match hb {
        Ok(h) => h,
        Err(last) => {
            return Res::Fail(format!(
                "{expected}; no such heartbeat within {CLAIM_WAIT} s (last: refused_controller {:?}, refused_seq {:?})",
                last.as_ref().map(|h| h.refused_controller.clone()),
                last.as_ref().map(|h| h.refused_seq)
            ));
        }
    };
    if h.refused_reason.is_empty() || h.claimed_by != me {
        return Res::Fail(format!(
            "{expected}; the heartbeat says refused_reason {:?}, {}",
            h.refused_reason,
            claim_of(&h)
        ));
    }
    // Its claim is refused too.
    let at = cx.probe.claim_as(&other, false);
    let claim = cx.probe.wait_heartbeat(at, secs(CLAIM_WAIT), |h| {
        (h.refused_controller == other && h.refused_seq == 0).then(|| h.clone())
    });
    std::thread::sleep(secs(0.1));
    match (claim, cx.probe.latest_heartbeat()) {
        (Ok(c), Some(now)) if now.claimed_by == me => Res::Pass(format!(
            "refused without halting: {:?}; its claim refused: {:?}",
            h.refused_reason, c.refused_reason
        )),
        (_, now) => Res::Fail(format!(
            "expected a CellClaim from {other:?} to be refused (refused_seq 0) and the claim to stay {me:?}; \
             heartbeat: {}",
            now.as_ref().map_or("none".into(), claim_of)
        )),
    }
}

/// A second controller's HALT during the checker's MOVE_TO halts the cell
/// (HALTED, HALT_COMMAND within 0.5 s), and the claim stays the checker's.
pub(crate) fn halt_from_second(cx: &mut Ctx) -> Res {
    if let Some(r) = no_claims(cx) {
        return r;
    }
    let me = cx.probe.controller().to_string();
    let other = second(cx);
    if let Err(r) = cx.start_move() {
        return r;
    }
    std::thread::sleep(secs(0.1));
    let at = cx.probe.send_as(&other, 1, CommandMode::Halt as i32, 0.0, 0.0, 0.0);
    let hb = cx.probe.wait_heartbeat(at, secs(0.5), |h| {
        (cell_status(h.status) == CellStatus::Halted && halt_cause(h.halt_cause) == HaltCause::HaltCommand)
            .then(|| (h.clone(), at.elapsed()))
    });
    let still = cx.probe.wait_state(at, secs(1.0), |s| (!s.moving).then_some(*s));
    let (h, took) = match hb {
        Ok(x) => x,
        Err(last) => {
            cx.stop();
            return Res::Fail(format!(
                "expected a heartbeat HALTED with HALT_COMMAND within 0.5 s of a HALT from a second controller \
                 ({other:?}) while {me:?} holds the claim; last heartbeat: {:?}",
                last.map(|h| (
                    cell_status(h.status).as_str_name(),
                    halt_cause(h.halt_cause).as_str_name(),
                    h.reason
                ))
            ));
        }
    };
    if let Err(last) = still {
        return Res::Fail(format!(
            "expected moving = false within 1 s of the second controller's HALT; {}",
            super::ctx::last_seen(last)
        ));
    }
    if h.claimed_by != me {
        return Res::Fail(format!(
            "expected the claim to stay {me:?} after another controller's HALT; heartbeat: {}",
            claim_of(&h)
        ));
    }
    Res::Pass(format!(
        "HALTED (HALT_COMMAND) {:.3} s after the second controller's HALT ({:?}); claim still ours",
        took.as_secs_f64(),
        h.reason
    ))
}

/// Claims again (a reset clears claims), then releases: the heartbeat
/// says unclaimed.
pub(crate) fn release(cx: &mut Ctx) -> Res {
    if let Some(r) = no_claims(cx) {
        return r;
    }
    cx.probe.stop_renewing();
    let me = cx.probe.controller().to_string();
    let at = cx.probe.claim_as(&me, false);
    if cx
        .probe
        .wait_heartbeat(at, secs(CLAIM_WAIT), |h| (h.claimed_by == me).then_some(()))
        .is_err()
    {
        return Res::Fail(format!("expected our claim granted again within {CLAIM_WAIT} s"));
    }
    let at = cx.probe.claim_as(&me, true);
    match cx
        .probe
        .wait_heartbeat(at, secs(CLAIM_WAIT), |h| h.claimed_by.is_empty().then_some(()))
    {
        Ok(()) => Res::Pass(format!(
            "released: unclaimed {:.3} s after the release",
            at.elapsed().as_secs_f64()
        )),
        Err(last) => Res::Fail(format!(
            "expected the heartbeat unclaimed within {CLAIM_WAIT} s of our release; last: {}",
            last.as_ref().map_or("no heartbeat".into(), claim_of)
        )),
    }
}
