//! The checks that command the pusher, in order: LIFT/LOWER and the rules of
//! height (lifting cells), LIFT rejected (planar cells), reaching the
//! track, MOVE_TO, PUSH_STEP, duplicates, the speed bound, rejections and
//! HALT. The timing checks (keepalive, timeout, reset) are in `timing`.

use super::ctx::{ARRIVAL, Ctx, MIN_TRACK, Res, Want, describe, dist, last_seen, secs, xy};
use super::plan;
use super::{CHECKS, claims, timing};
use crate::codec::{cell_status, effective_height, halt_cause, pusher_height};
use crate::msg::{CellStatus, CommandMode, HaltCause, PusherHeight};
use std::time::Instant;

/// Runs the motion checks, in the order of [`CHECKS`], then fills in any
/// check not reached as skipped.
pub(crate) fn run(cx: &mut Ctx) {
    if cx.blocked.is_none()
        && let Err(why) = setup(cx)
    {
        cx.block(&why);
    }
    cx.run("claim", claims::take);
    let can_lift = cx.desc.as_ref().is_some_and(|d| d.can_lift);
    if can_lift {
        lifting(cx);
    } else {
        planar(cx);
    }
    common(cx);
    cx.run("reset", timing::reset);
    cx.run("claim_release", claims::release);
    let order = |n: &str| CHECKS.iter().position(|c| *c == n).unwrap_or(usize::MAX);
    for &name in CHECKS {
        if name != "payloads_valid" && !cx.checks.iter().any(|c| c.name == name) {
            let why = cx.blocked.clone().unwrap_or_else(|| "not reached".into());
            cx.put(name, Res::Skip(format!("not run: {why}")));
        }
    }
    cx.checks.sort_by_key(|c| order(c.name));
}

fn setup(cx: &mut Ctx) -> Result<(), String> {
    let d = cx.d();
    let wait = cx.opts.connect_timeout;
    let now = Instant::now().checked_sub(secs(60.0)).unwrap_or_else(Instant::now);
    let state = cx
        .probe
        .wait_state(now, wait, |s| Some(*s))
        .map_err(|_| "no PusherState arrived".to_string())?;
    let mocap = cx
        .probe
        .wait_for(|l| &l.mocap, now, wait, |m| Some(*m))
        .map_err(|_| "no MocapSample arrived".to_string())?;
    let state = cx.probe.latest_state().unwrap_or(state);
    let mocap = cx.probe.latest_mocap().unwrap_or(mocap);
    cx.probe.seq = state.last_command_seq;
    cx.initial = Some((state, mocap));
    cx.v = cx.opts.speed.min(d.max_speed);
    let w = d.workspace.unwrap_or_default();
    let object = [mocap.x, mocap.y];
    let clearance = cx.opts.object_clearance;
    match plan::track(&w, d.pusher_radius + 0.005, object, clearance) {
        Some(t) if t.length >= MIN_TRACK => {
            cx.track = Some(t);
            Ok(())
        }
        _ => Err(format!(
            "no room: the workspace has no straight stretch of {MIN_TRACK} m at least {clearance} m from the \
             object at ({:.3}, {:.3}) (see --object-clearance)",
            object[0], object[1]
        )),
    }
}

fn lifting(cx: &mut Ctx) {
    for n in ["reject_lift_on_planar", "planar_height"] {
        cx.put(n, Res::Skip("not applicable: this cell can lift".into()));
    }
    cx.run("lift", |cx| {
        let (seq, sent) = cx.probe.send(CommandMode::Lift, 0.0, 0.0, 0.0);
        let moving = cx.probe.wait_state(sent, secs(1.0), |s| {
            (s.last_command_seq >= seq && s.moving).then_some(())
        });
        let note = if moving.is_ok() {
            cx.probe.send(CommandMode::Lift, 0.0, 0.0, 0.0);
            "LIFT re-sent while lifting (keepalive)"
        } else {
            "completed before a keepalive could be sent"
        };
        let want = Want {
            target: None,
            height: Some(PusherHeight::Lifted),
        };
        let r = cx.await_done(seq, sent, (CommandMode::Lift, [0.0; 2], 0.0), want, true, 4.0);
        match r {
            Ok(d) if d.state.lifted => Res::Pass(format!("LIFTED after {:.2} s; {note}", d.elapsed)),
            Ok(d) => Res::Fail(format!(
                "expected lifted = true with height LIFTED; {}",
                describe(&d.state)
            )),
            Err(e) => Res::Fail(e),
        }
    });
    cx.run("lift_when_lifted", |cx| {
        let want = Want {
            target: None,
            height: Some(PusherHeight::Lifted),
        };
        match cx.motion(CommandMode::Lift, [0.0; 2], 1.0, want, false) {
            Ok(d) => Res::Pass(format!("accepted and READY after {:.3} s", d.elapsed)),
            Err(e) => Res::Fail(e),
        }
    });
    cx.run("reject_push_step_lifted", |cx| {
        if cx.probe.latest_state().is_none_or(|s| !s.lifted) {
            return Res::Skip("the pusher is not lifted (see lift)".into());
        }
        let (to, v) = (cx.track().start, cx.v);
        cx.expect_rejected("PUSH_STEP while lifted", CommandMode::PushStep as i32, to, v)
    });
    cx.run("reach_track", reach_track);
    cx.run("lower", |cx| {
        let want = Want {
            target: None,
            height: Some(PusherHeight::Lowered),
        };
        let r = match cx.motion(CommandMode::Lower, [0.0; 2], 1.0, want, true) {
            Ok(d) if !d.state.lifted => Res::Pass(format!("LOWERED after {:.2} s", d.elapsed)),
            Ok(d) => Res::Fail(format!(
                "expected lifted = false with height LOWERED; {}",
                describe(&d.state)
            )),
            Err(e) => Res::Fail(e),
        };
        if cx
            .probe
            .latest_state()
            .is_none_or(|s| effective_height(&s) != PusherHeight::Lowered)
        {
            cx.block("the pusher did not lower");
        }
        r
    });
    cx.run("lower_halted_part_way", lower_halted);
    cx.run("reject_move_to_between", |cx| {
        if !cx.halted_between {
            return Res::Skip("no LOWER halted part-way (see lower_halted_part_way)".into());
        }
        let (to, v) = (cx.away(0.02), cx.v);
        cx.expect_rejected("MOVE_TO while BETWEEN", CommandMode::MoveTo as i32, to, v)
    });
    cx.run("lower_from_between", |cx| {
        let from_between = cx
            .probe
            .latest_state()
            .is_some_and(|s| pusher_height(s.height) == PusherHeight::Between);
        let want = Want {
            target: None,
            height: Some(PusherHeight::Lowered),
        };
        let r = cx.motion(CommandMode::Lower, [0.0; 2], 1.0, want, true);
        if cx
            .probe
            .latest_state()
            .is_none_or(|s| effective_height(&s) != PusherHeight::Lowered)
        {
            cx.block("the pusher did not lower");
        }
        match r {
            Ok(_) if from_between => Res::Pass("LOWER from BETWEEN continued down to LOWERED".into()),
            Ok(_) => Res::Skip("LOWERED, but the pusher was not BETWEEN before".into()),
            Err(e) => Res::Fail(e),
        }
    });
}

/// LIFT, LOWER, and a HALT while lowering: height must be BETWEEN.
fn lower_halted(cx: &mut Ctx) -> Res {
    if let Err(e) = cx.motion(CommandMode::Lift, [0.0; 2], 1.0, Want::default(), true) {
        return Res::Skip(format!("could not lift first: {e}"));
    }
    let (n, sent) = cx.probe.send(CommandMode::Lower, 0.0, 0.0, 0.0);
    let started = cx.probe.wait_state(sent, secs(1.0), |s| {
        (s.last_command_seq >= n && (s.moving || cell_status(s.status) != CellStatus::Moving)).then_some(s.moving)
    });
    match started {
        Ok(true) => {}
        Ok(false) => return Res::Skip("the LOWER completed before a HALT could be sent".into()),
        Err(last) => return Res::Fail(format!("expected LOWER seq {n} to be accepted; {}", last_seen(last))),
    }
    let (h, at) = cx.probe.send(CommandMode::Halt, 0.0, 0.0, 0.0);
    let got = cx
        .probe
        .wait_state(at, secs(1.0), |s| (s.last_command_seq >= h && !s.moving).then_some(*s));
    let s = match got {
        Ok(s) => s,
        Err(last) => {
            return Res::Fail(format!(
                "expected moving = false within 1 s of HALT; {}",
                last_seen(last)
            ));
        }
    };
    let states = cx.probe.between(|l| &l.states, sent, Instant::now());
    let completed_first = states.iter().any(|(_, s)| {
        s.last_command_seq >= n && s.last_command_seq < h && !s.moving && cell_status(s.status) == CellStatus::Ready
    });
    let ok = cell_status(s.status) == CellStatus::Halted
        && halt_cause(s.halt_cause) == HaltCause::HaltCommand
        && pusher_height(s.height) == PusherHeight::Between
        && !s.lifted;
    if ok {
        cx.halted_between = true;
        Res::Pass("HALTED by HALT_COMMAND with height BETWEEN".into())
    } else if completed_first {
        Res::Skip("the LOWER completed before the HALT arrived".into())
    } else {
        Res::Fail(format!(
            "expected after a LOWER halted part-way: HALTED, halt_cause HALT_COMMAND, height BETWEEN, lifted false; \
             observed {}",
            describe(&s)
        ))
    }
}

fn planar(cx: &mut Ctx) {
    for n in [
        "lift",
        "lift_when_lifted",
        "reject_push_step_lifted",
        "lower",
        "lower_halted_part_way",
        "reject_move_to_between",
        "lower_from_between",
        "lift_replaces_move",
    ] {
        cx.put(n, Res::Skip("not applicable: this cell cannot lift".into()));
    }
    cx.run("reject_lift_on_planar", |cx| {
        let (to, v) = (cx.here(), cx.v);
        cx.expect_rejected("LIFT on a planar cell", CommandMode::Lift as i32, to, v)
    });
    cx.run("planar_height", |cx| match cx.probe.latest_state() {
        Some(s) if pusher_height(s.height) == PusherHeight::Lowered && !s.lifted => {
            Res::Pass("height LOWERED, lifted false".into())
        }
        Some(s) => Res::Fail(format!(
            "expected a planar cell to report height LOWERED; {}",
            describe(&s)
        )),
        None => Res::Fail("no pusher state".into()),
    });
    cx.run("reach_track", reach_track);
}

/// Brings the pusher to the track's start: straight when lifted, else on
/// a path clear of the object.
fn reach_track(cx: &mut Ctx) -> Res {
    let d = cx.d();
    let t = cx.track();
    let lifted = cx.probe.latest_state().is_some_and(|s| s.lifted);
    let here = cx.here();
    let object = cx.initial.as_ref().map_or([0.0; 2], |(_, m)| [m.x, m.y]);
    let path = if lifted {
        Some(vec![t.start])
    } else {
        plan::path(
            &d.workspace.unwrap_or_default(),
            d.pusher_radius + 0.005,
            here,
            t.start,
            object,
            cx.opts.object_clearance,
        )
    };
    let Some(path) = path else {
        cx.block("no path to the track clear of the object");
        return Res::Fail(format!(
            "no straight or one-corner path from the pusher at ({:.3}, {:.3}) to ({:.3}, {:.3}) clear of the object",
            here[0], here[1], t.start[0], t.start[1]
        ));
    };
    for p in path {
        let want = Want {
            target: Some(p),
            height: None,
        };
        if let Err(e) = cx.motion(CommandMode::MoveTo, p, cx.v, want, true) {
            cx.block("the pusher did not reach the track");
            return Res::Fail(e);
        }
    }
    Res::Pass(format!(
        "at ({:.3}, {:.3}){}; track of {:.3} m along ({}, {})",
        t.start[0],
        t.start[1],
        if lifted { " (lifted)" } else { "" },
        t.length,
        t.dir[0],
        t.dir[1]
    ))
}

fn done_line(cx: &mut Ctx, mode: CommandMode, d: f64) -> Res {
    let from = cx.here();
    let to = cx.away(d);
    let want = Want {
        target: Some(to),
        height: None,
    };
    let v = cx.v;
    match cx.motion(mode, to, v, want, true) {
        Ok(done) => {
            let off = cx.moving_stats(&done, from, to);
            let nominal = dist(from, to) / v;
            if off > 0.002 {
                Res::Fail(format!(
                    "expected the pusher within 2 mm of the line; it was {:.1} mm off",
                    off * 1e3
                ))
            } else if done.elapsed < 0.9 * nominal - 0.02 {
                Res::Fail(format!(
                    "expected no faster than commanded: {:.3} m at {v} m/s takes {nominal:.2} s; completed in {:.2} s",
                    dist(from, to),
                    done.elapsed
                ))
            } else {
                Res::Pass(format!(
                    "{:.3} m completed in {:.2} s (nominal {nominal:.2} s), at {:.2} mm of the target, \
                     {:.2} mm off the line at most",
                    dist(from, to),
                    done.elapsed,
                    dist(xy(&done.state), to) * 1e3,
                    off * 1e3
                ))
            }
        }
        Err(e) => Res::Fail(e),
    }
}

fn common(cx: &mut Ctx) {
    cx.run("move_to", |cx| done_line(cx, CommandMode::MoveTo, 0.04));
    cx.run("pusher_state_rate_moving", |cx| {
        let need = 0.75 * cx.d().mocap_rate_hz;
        match cx.moving_rate {
            Some((_, span)) if span < 0.25 => Res::Skip(format!("the motion lasted only {span:.2} s")),
            Some((rate, _)) if rate >= need => Res::Pass(format!(
                "{rate:.1} Hz while moving (at least the mocap rate, −25 % allowed: {need:.1} Hz)"
            )),
            Some((rate, _)) => Res::Fail(format!(
                "expected a PusherState at least at the mocap rate while moving ({:.1} Hz); observed {rate:.1} Hz",
                cx.d().mocap_rate_hz
            )),
            None => Res::Skip("no motion observed (see move_to)".into()),
        }
    });
    cx.run("push_step", |cx| done_line(cx, CommandMode::PushStep, 0.03));
    cx.run("duplicate_seq_ignored", duplicate_seq);
    cx.run("accept_speed_at_max", |cx| {
        let to = cx.away(0.02);
        let want = Want {
            target: Some(to),
            height: None,
        };
        let max = cx.d().max_speed;
        match cx.motion(CommandMode::MoveTo, to, max, want, true) {
            Ok(d) => Res::Pass(format!(
                "speed = max_speed ({max} m/s) accepted, completed in {:.2} s",
                d.elapsed
            )),
            Err(e) => Res::Fail(e),
        }
    });
    cx.run("reject_speed_above_max", |cx| {
        let to = cx.away(0.02);
        let v = cx.d().max_speed * 1.5;
        cx.expect_rejected(
            &format!("speed {v} m/s (1.5 × max_speed)"),
            CommandMode::MoveTo as i32,
            to,
            v,
        )
    });
    cx.run("reject_outside_workspace", |cx| {
        let w = cx.d().workspace.unwrap_or_default();
        let p = cx.here();
        let object = cx.initial.as_ref().map_or([0.0; 2], |(_, m)| [m.x, m.y]);
        let mut out = [
            ([w.x_min - 0.02, p[1]], p[0] - w.x_min),
            ([w.x_max + 0.02, p[1]], w.x_max - p[0]),
            ([p[0], w.y_min - 0.02], p[1] - w.y_min),
            ([p[0], w.y_max + 0.02], w.y_max - p[1]),
        ];
        out.sort_by(|a, b| a.1.total_cmp(&b.1));
        let clearance = cx.opts.object_clearance;
        let Some((to, _)) = out.into_iter().find(|(o, _)| plan::clear(p, *o, object, clearance)) else {
            return Res::Skip("no target outside the workspace reachable clear of the object".into());
        };
        let v = cx.v;
        let what = format!("MOVE_TO ({:.3}, {:.3}) outside the workspace", to[0], to[1]);
        cx.expect_rejected(&what, CommandMode::MoveTo as i32, to, v)
    });
    cx.run("reject_unknown_mode", |cx| {
        let (to, v) = (cx.away(0.02), cx.v);
        cx.expect_rejected("mode 42", 42, to, v)
    });
    cx.run("halt", halt);
    cx.run("resume_after_halt", |cx| {
        let to = cx.away(0.02);
        let want = Want {
            target: Some(to),
            height: None,
        };
        let v = cx.v;
        let done = match cx.motion(CommandMode::MoveTo, to, v, want, true) {
            Ok(d) => d,
            Err(e) => return Res::Fail(e),
        };
        let at = Instant::now();
        match cx.probe.wait_heartbeat(at, secs(0.5), |h| Some(h.clone())) {
            Ok(h)
                if cell_status(h.status) == CellStatus::Ready
                    && h.reason.is_empty()
                    && halt_cause(h.halt_cause) == HaltCause::Unspecified =>
            {
                Res::Pass(format!(
                    "resumed and completed in {:.2} s; heartbeat READY",
                    done.elapsed
                ))
            }
            Ok(h) => Res::Fail(format!(
                "expected the heartbeat READY with no reason and halt_cause UNSPECIFIED after completion; it says \
                 status {}, halt_cause {}, reason {:?}",
                cell_status(h.status).as_str_name(),
                halt_cause(h.halt_cause).as_str_name(),
                h.reason
            )),
            Err(_) => Res::Fail("no heartbeat within 0.5 s".into()),
        }
    });
    let can_lift = cx.desc.as_ref().is_some_and(|d| d.can_lift);
    if can_lift {
        cx.run("lift_replaces_move", lift_replaces_move);
    }
    cx.run("refuse_second_controller", claims::refuse_second);
    cx.run("halt_from_second_controller", claims::halt_from_second);
    cx.run("keepalive", timing::keepalive);
    cx.run("command_timeout", |cx| timing::timeout(cx, false));
    cx.run("timeout_ignores_duplicates", |cx| timing::timeout(cx, true));
}

fn duplicate_seq(cx: &mut Ctx) -> Res {
    let a = cx.away(0.02);
    let want = Want {
        target: Some(a),
        height: None,
    };
    let v = cx.v;
    let done = match cx.motion(CommandMode::MoveTo, a, v, want, true) {
        Ok(d) => d,
        Err(e) => return Res::Skip(format!("the first move failed: {e}")),
    };
    let n = done.state.last_command_seq;
    let b = cx.track().away(a, 0.02);
    let sent = cx.probe.send_seq(n, CommandMode::MoveTo as i32, b[0], b[1], v);
    cx.probe
        .send_seq(n.saturating_sub(1), CommandMode::MoveTo as i32, b[0], b[1], v);
    std::thread::sleep(secs(0.4));
    let after = cx.probe.between(|l| &l.states, sent, Instant::now());
    let bad = after.iter().find(|(_, s)| {
        s.last_command_seq != n
            || s.rejected_seq != done.state.rejected_seq
            || dist(xy(s), a) > ARRIVAL
            || cell_status(s.status) == CellStatus::Halted
    });
    if let Some((_, s)) = bad {
        cx.stop();
        return Res::Fail(format!(
            "expected MOVE_TO with seq {n} (again) and {} to be ignored: no motion, no halt, no rejection, \
             last_command_seq {n}; observed {}",
            n.saturating_sub(1),
            describe(s)
        ));
    }
    if after.is_empty() {
        return Res::Fail("no pusher state for 0.4 s".into());
    }
    Res::Pass(format!(
        "seq {n} again and seq {} ignored ({} states)",
        n.saturating_sub(1),
        after.len()
    ))
}

fn halt(cx: &mut Ctx) -> Res {
    let sent = match cx.start_move() {
        Ok((_, sent)) => sent,
        Err(r) => return r,
    };
    std::thread::sleep(secs(0.1));
    let (h, at) = cx.probe.send(CommandMode::Halt, 0.0, 0.0, 0.0);
    let hb = cx.probe.wait_heartbeat(at, secs(0.5), |hb| {
        (cell_status(hb.status) == CellStatus::Halted && halt_cause(hb.halt_cause) == HaltCause::HaltCommand)
            .then_some(())
    });
    let still = cx
        .probe
        .wait_state(at, secs(1.0), |s| (s.last_command_seq >= h && !s.moving).then_some(*s));
    let s = match still {
        Ok(s) => s,
        Err(last) => {
            return Res::Fail(format!(
                "expected moving = false within 1 s of HALT; {}",
                last_seen(last)
            ));
        }
    };
    let stopped_in = at.elapsed().as_secs_f64();
    if let Err(last) = hb {
        return Res::Fail(format!(
            "expected a heartbeat HALTED with halt_cause HALT_COMMAND within 0.5 s of HALT; last heartbeat {:?}",
            last.map(|h| (
                cell_status(h.status).as_str_name(),
                halt_cause(h.halt_cause).as_str_name(),
                h.reason
            ))
        ));
    }
    if cell_status(s.status) != CellStatus::Halted || halt_cause(s.halt_cause) != HaltCause::HaltCommand {
        return Res::Fail(format!(
            "expected the pusher state HALTED with HALT_COMMAND; {}",
            describe(&s)
        ));
    }
    let t1 = Instant::now();
    std::thread::sleep(secs(0.2));
    let later = cx.probe.between(|l| &l.states, t1, Instant::now());
    let drift = later.iter().map(|(_, q)| dist(xy(q), xy(&s))).fold(0.0, f64::max);
    if drift > 0.0005 || later.iter().any(|(_, q)| q.moving) {
        return Res::Fail(format!(
            "expected the pusher still after HALT; it moved {:.2} mm in 0.2 s",
            drift * 1e3
        ));
    }
    let _ = sent;
    Res::Pass(format!(
        "HALTED (HALT_COMMAND), still {stopped_in:.3} s after the HALT was sent"
    ))
}

fn lift_replaces_move(cx: &mut Ctx) -> Res {
    if let Err(r) = cx.start_move() {
        return r;
    }
    std::thread::sleep(secs(0.05));
    let (l, at) = cx.probe.send(CommandMode::Lift, 0.0, 0.0, 0.0);
    let accepted = cx
        .probe
        .wait_state(at, secs(1.0), |s| (s.last_command_seq >= l).then_some(*s));
    let r = match accepted {
        Err(last) => Res::Fail(format!("expected LIFT seq {l} to be accepted; {}", last_seen(last))),
        Ok(p) => {
            let want = Want::default();
            match cx.await_done(l, at, (CommandMode::Lift, [0.0; 2], 0.0), want, true, 4.0) {
                Ok(d) if d.state.lifted => {
                    let moved = dist(xy(&d.state), xy(&p));
                    if moved <= 0.002 {
                        Res::Pass(format!(
                            "the horizontal motion stopped ({:.2} mm after LIFT)",
                            moved * 1e3
                        ))
                    } else {
                        Res::Fail(format!(
                            "expected the horizontal motion to stop at once when LIFT replaces MOVE_TO; \
                             the pusher went on {:.1} mm",
                            moved * 1e3
                        ))
                    }
                }
                Ok(d) => Res::Fail(format!("expected the LIFT to complete lifted; {}", describe(&d.state))),
                Err(e) => Res::Fail(e),
            }
        }
    };
    let back = cx.motion(CommandMode::Lower, [0.0; 2], 1.0, Want::default(), true);
    if back.is_err()
        || cx
            .probe
            .latest_state()
            .is_none_or(|s| effective_height(&s) != PusherHeight::Lowered)
    {
        cx.block("the pusher did not lower after lift_replaces_move");
    }
    r
}
