//! The timing checks: keepalives, the command timeout (from accepted
//! commands only) and, on simulated cells, CellReset.

use super::ctx::{ARRIVAL, Ctx, Res, Want, describe, dist, secs, xy};
use crate::codec::{cell_status, effective_height, halt_cause};
use crate::msg::{CellReset, CellStatus, CommandMode, HaltCause, PusherHeight, PusherState};
use std::time::Instant;

/// A speed that makes a motion last `dur` within the room on the track.
fn long_motion(cx: &Ctx, dur: f64) -> Option<(f64, f64)> {
    let room = cx.room() * 0.95;
    let v = cx.v.min(room / dur);
    (v >= 0.002).then_some((v, v * dur))
}

pub(crate) fn keepalive(cx: &mut Ctx) -> Res {
    let t = cx.timeout();
    let dur = 3.0 * t + 0.3;
    let Some((v, d)) = long_motion(cx, dur) else {
        return Res::Skip(format!("no room on the track for a {dur:.1} s motion"));
    };
    let to = cx.away(d);
    let want = Want {
        target: Some(to),
        height: None,
    };
    match cx.motion(CommandMode::MoveTo, to, v, want, true) {
        Ok(done) if done.elapsed >= 3.0 * t => Res::Pass(format!(
            "{d:.3} m at {v:.3} m/s kept alive by {} re-sent commands over {:.2} s (timeout {t} s)",
            done.keepalives, done.elapsed
        )),
        Ok(done) => Res::Fail(format!(
            "expected {d:.3} m at {v:.3} m/s to take {dur:.2} s; it completed in {:.2} s (faster than commanded)",
            done.elapsed
        )),
        Err(e) => Res::Fail(format!("keepalives every {:.3} s: {e}", t / 3.0)),
    }
}

/// A long motion, then silence (or only duplicates of its seq): the cell
/// must halt with COMMAND_TIMEOUT within timeout + 0.2 s.
pub(crate) fn timeout(cx: &mut Ctx, duplicates: bool) -> Res {
    let t = cx.timeout();
    let dur = t + 0.6;
    let Some((v, d)) = long_motion(cx, dur) else {
        return Res::Skip(format!("no room on the track for a {dur:.1} s motion"));
    };
    let to = cx.away(d);
    let (n, sent) = cx.probe.send(CommandMode::MoveTo, to[0], to[1], v);
    let end = sent + secs(t + 1.0);
    let judge = |s: &PusherState| {
        if s.last_command_seq < n {
            return None;
        }
        match cell_status(s.status) {
            CellStatus::Halted | CellStatus::Fault => Some(Ok(*s)),
            CellStatus::Ready if !s.moving => Some(Err(*s)),
            _ => None,
        }
    };
    let got = loop {
        let slice = if duplicates { secs(t / 4.0) } else { secs(t + 1.0) };
        let slice = slice.min(end.saturating_duration_since(Instant::now()));
        match cx.probe.wait_state(sent, slice, &judge) {
            Ok(r) => break Some(r),
            Err(_) if Instant::now() >= end => break None,
            Err(_) => {
                if duplicates {
                    cx.probe.send_seq(n, CommandMode::MoveTo as i32, to[0], to[1], v);
                }
            }
        }
    };
    let how = if duplicates {
        format!("only duplicates of seq {n} every {:.3} s", t / 4.0)
    } else {
        "no more commands".into()
    };
    let expected = format!(
        "expected HALTED with halt_cause COMMAND_TIMEOUT within {:.2} s of MOVE_TO seq {n}, {how}",
        t + 0.2
    );
    match got {
        None => {
            cx.stop();
            Res::Fail(format!(
                "{expected}; still moving after {:.2} s{}",
                t + 1.0,
                cx.reason()
            ))
        }
        Some(Err(s)) => Res::Fail(format!("{expected}; the motion completed instead: {}", describe(&s))),
        Some(Ok(s)) => {
            let after = sent.elapsed().as_secs_f64();
            let _ = cx.probe.wait_state(sent, secs(1.0), |s| {
                (!s.moving && s.last_command_seq >= n).then_some(())
            });
            if halt_cause(s.halt_cause) != HaltCause::CommandTimeout {
                Res::Fail(format!(
                    "{expected}; observed after {after:.2} s: {}{}",
                    describe(&s),
                    cx.reason()
                ))
            } else if after > t + 0.2 || after < t - 0.05 {
                Res::Fail(format!("{expected}; it halted after {after:.3} s"))
            } else {
                Res::Pass(format!("COMMAND_TIMEOUT after {after:.3} s (timeout {t} s), {how}"))
            }
        }
    }
}

fn wrap(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

pub(crate) fn reset(cx: &mut Ctx) -> Res {
    let d = cx.d();
    if !d.simulated {
        return Res::Skip("a real cell (simulated = false): CellReset is for simulated cells only".into());
    }
    if !cx.opts.reset {
        return Res::Skip("disabled (--no-reset)".into());
    }
    let Some((state0, mocap0)) = cx.initial else {
        return Res::Skip("no initial state".into());
    };
    // Nothing of ours may still be in flight when the reset lands: commands
    // and resets travel on different keys, which zenoh does not order.
    cx.stop();
    std::thread::sleep(secs(0.1));
    let here = cx.here();
    let pose = [mocap0.x, mocap0.y, wrap(mocap0.theta + 0.1)];
    let r = CellReset {
        x: pose[0],
        y: pose[1],
        theta: pose[2],
        pusher_x: here[0],
        pusher_y: here[1],
        lifted: false,
        seed: 1,
    };
    let sent = cx.probe.reset(&r);
    std::thread::sleep(secs(0.15));
    let from = Instant::now();
    let mut samples = Vec::new();
    let _ = cx.probe.wait_for(
        |l| &l.mocap,
        from,
        secs(2.0),
        |m| {
            samples.push(*m);
            (samples.len() >= 10).then_some(())
        },
    );
    let states = cx.probe.between(|l| &l.states, from, Instant::now());
    let result = (|| {
        if samples.len() < 10 {
            return Err(format!(
                "expected mocap samples after the reset; {} arrived in 2 s",
                samples.len()
            ));
        }
        let n = samples.len() as f64;
        let (mx, my) = (
            samples.iter().map(|m| m.x).sum::<f64>() / n,
            samples.iter().map(|m| m.y).sum::<f64>() / n,
        );
        let (s, c) = samples
            .iter()
            .fold((0.0, 0.0), |(s, c), m| (s + m.theta.sin(), c + m.theta.cos()));
        let mt = s.atan2(c);
        let (ep, et) = ((mx - pose[0]).hypot(my - pose[1]), wrap(mt - pose[2]).abs());
        if ep > 0.002 || et > 0.01 {
            return Err(format!(
                "expected the mocap pose within 2 mm / 0.01 rad of the reset pose ({:.4}, {:.4}, {:.4}); \
                 observed ({mx:.4}, {my:.4}, {mt:.4})",
                pose[0], pose[1], pose[2]
            ));
        }
        let Some((_, s)) = states.last() else {
            return Err("no pusher state after the reset".into());
        };
        if s.last_command_seq != 0
            || s.rejected_seq != 0
            || cell_status(s.status) != CellStatus::Ready
            || dist(xy(s), here) > ARRIVAL
            || effective_height(s) != PusherHeight::Lowered
        {
            return Err(format!(
                "expected after the reset: READY, last_command_seq 0, rejected_seq 0, lowered at ({:.4}, {:.4}); \
                 observed {}",
                here[0],
                here[1],
                describe(s)
            ));
        }
        // A new session: seq 1 is accepted whatever came before.
        cx.probe.seq = 0;
        let to = cx.away(0.02);
        let want = Want {
            target: Some(to),
            height: None,
        };
        let v = cx.v;
        cx.motion(CommandMode::MoveTo, to, v, want, true)
            .map_err(|e| format!("after the reset, a new session's first seq must be accepted: {e}"))?;
        Ok(format!(
            "pose within {:.2} mm / {:.4} rad, seqs 0, seq 1 then accepted ({:.2} s)",
            ep * 1e3,
            et,
            sent.elapsed().as_secs_f64()
        ))
    })();
    // Put the world back as it was.
    cx.probe.reset(&CellReset {
        x: mocap0.x,
        y: mocap0.y,
        theta: mocap0.theta,
        pusher_x: state0.x,
        pusher_y: state0.y,
        lifted: state0.lifted,
        seed: 0,
    });
    std::thread::sleep(secs(0.1));
    result.into()
}
