//! The checks that command the pusher: the sequence, and the helpers that
//! send a command and judge what the cell reports back.

use super::plan::{self, Track};
use super::probe::Probe;
use super::{CHECKS, Check, CheckOptions, Outcome};
use crate::codec::{cell_status, effective_height, halt_cause, pusher_height};
use crate::msg::{
    CellDescription, CellReset, CellStatus, CommandMode, HaltCause, MocapSample, PusherHeight, PusherState,
};
use std::time::{Duration, Instant};

/// The shortest track the motion checks need (m).
const MIN_TRACK: f64 = 0.06;
/// A motion is complete within this distance of its target (m).
const ARRIVAL: f64 = 1e-3 + 1e-9;

/// How a check ended, before it is recorded.
pub(crate) enum Res {
    Pass(String),
    Fail(String),
    Skip(String),
}

impl From<Result<String, String>> for Res {
    fn from(r: Result<String, String>) -> Res {
        match r {
            Ok(m) => Res::Pass(m),
            Err(m) => Res::Fail(m),
        }
    }
}

/// What a completed motion must show besides `last_command_seq`,
/// `moving = false` and status READY.
#[derive(Default, Clone, Copy)]
struct Want {
    target: Option<[f64; 2]>,
    /// The raw `height` field (revision 2).
    height: Option<PusherHeight>,
}

/// A completed motion.
struct Done {
    state: PusherState,
    elapsed: f64,
    keepalives: u32,
    /// The states that arrived while it ran.
    during: Vec<(Instant, PusherState)>,
}

/// The checker's state while it drives a cell.
pub(crate) struct Ctx {
    pub probe: Probe,
    pub opts: CheckOptions,
    pub desc: Option<CellDescription>,
    pub checks: Vec<Check>,
    blocked: Option<String>,
    track: Option<Track>,
    v: f64,
    initial: Option<(PusherState, MocapSample)>,
    halted_between: bool,
    moving_rate: Option<(f64, f64)>,
}

pub(crate) fn describe(s: &PusherState) -> String {
    format!(
        "at ({:.4}, {:.4}), moving {}, status {}, height {}, lifted {}, halt_cause {}, last_command_seq {}, rejected_seq {}",
        s.x,
        s.y,
        s.moving,
        cell_status(s.status).as_str_name(),
        pusher_height(s.height).as_str_name(),
        s.lifted,
        halt_cause(s.halt_cause).as_str_name(),
        s.last_command_seq,
        s.rejected_seq
    )
}

fn last_seen(s: Option<PusherState>) -> String {
    s.map_or("no pusher state at all".into(), |s| format!("last pusher state {}", describe(&s)))
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn xy(s: &PusherState) -> [f64; 2] {
    [s.x, s.y]
}

fn secs(s: f64) -> Duration {
    Duration::from_secs_f64(s.max(0.0))
}

impl Ctx {
    pub fn new(probe: Probe, opts: &CheckOptions) -> Ctx {
        Ctx {
            probe,
            opts: opts.clone(),
            desc: None,
            checks: Vec::new(),
            blocked: None,
            track: None,
            v: opts.speed,
            initial: None,
            halted_between: false,
            moving_rate: None,
        }
    }

    pub fn probe_cell_id(&self) -> String {
        self.probe.cell_id().to_string()
    }

    pub fn record(&mut self, name: &'static str, r: Result<String, String>) {
        self.put(name, r.into());
    }

    pub fn put(&mut self, name: &'static str, r: Res) {
        let (outcome, message) = match r {
            Res::Pass(m) => (Outcome::Pass, m),
            Res::Fail(m) => (Outcome::Fail, m),
            Res::Skip(m) => (Outcome::Skipped, m),
        };
        self.checks.push(Check { name, outcome, message });
    }

    /// Skips every check from now on, saying why.
    pub fn block(&mut self, why: &str) {
        if self.blocked.is_none() {
            self.blocked = Some(why.to_string());
        }
    }

    fn run(&mut self, name: &'static str, f: impl FnOnce(&mut Ctx) -> Res) {
        match &self.blocked {
            Some(why) => {
                let m = format!("not run: {why}");
                self.put(name, Res::Skip(m));
            }
            None => {
                let r = f(self);
                self.put(name, r);
            }
        }
    }

    fn d(&self) -> CellDescription {
        self.desc.clone().unwrap_or_default()
    }

    fn timeout(&self) -> f64 {
        self.d().command_timeout_s
    }

    fn here(&self) -> [f64; 2] {
        self.probe.latest_state().map_or([f64::NAN; 2], |s| xy(&s))
    }

    fn track(&self) -> Track {
        self.track.unwrap_or(Track {
            start: self.here(),
            dir: [1.0, 0.0],
            length: 0.0,
        })
    }

    /// A point of the track `d` from the pusher.
    fn away(&self, d: f64) -> [f64; 2] {
        self.track().away(self.here(), d)
    }

    /// How far the pusher can go along the track in the roomier direction.
    fn room(&self) -> f64 {
        let t = self.track();
        let s = t.param(self.here());
        s.max(t.length - s)
    }

    /// The heartbeat reason, for messages.
    fn reason(&self) -> String {
        self.probe
            .latest_heartbeat()
            .map_or(String::new(), |h| format!(" (heartbeat reason {:?})", h.reason))
    }

    /// Sends a command and waits for its completion as the cell reports
    /// it, re-sending it every command_timeout_s / 3 when `keepalive`.
    fn motion(&mut self, mode: CommandMode, to: [f64; 2], speed: f64, want: Want, keepalive: bool) -> Result<Done, String> {
        let from = self.here();
        let (seq, sent) = self.probe.send(mode, to[0], to[1], speed);
        let expect = if matches!(mode, CommandMode::Lift | CommandMode::Lower) {
            2.0
        } else {
            dist(from, to) / speed
        };
        self.await_done(seq, sent, (mode, to, speed), want, keepalive, expect + 2.0)
    }

    fn await_done(
        &mut self,
        seq: u64,
        sent: Instant,
        cmd: (CommandMode, [f64; 2], f64),
        want: Want,
        keepalive: bool,
        limit_s: f64,
    ) -> Result<Done, String> {
        let deadline = sent + secs(limit_s);
        let ka = secs(self.timeout() / 3.0);
        let mut last_sent = sent;
        let mut keepalives = 0;
        let name = cmd.0.as_str_name();
        let judge = |s: &PusherState| -> Option<Result<PusherState, String>> {
            if s.last_command_seq < seq {
                return (s.rejected_seq >= seq && s.rejected_seq > 0).then(|| {
                    Err(format!("expected {name} seq {seq} to be accepted; the cell rejected it: {}", describe(s)))
                });
            }
            let st = cell_status(s.status);
            if matches!(st, CellStatus::Halted | CellStatus::Fault) {
                return Some(Err(format!("expected {name} seq {seq} to complete; the cell halted: {}", describe(s))));
            }
            if s.moving || st != CellStatus::Ready {
                return None;
            }
            if let Some(t) = want.target
                && dist(xy(s), t) > ARRIVAL
            {
                return None;
            }
            if let Some(h) = want.height
                && pusher_height(s.height) != h
            {
                return Some(Err(format!(
                    "expected {name} seq {seq} to complete with height {}; it completed with {}",
                    h.as_str_name(),
                    describe(s)
                )));
            }
            Some(Ok(s.clone()))
        };
        loop {
            let now = Instant::now();
            if now >= deadline {
                let last = self.probe.latest_state();
                let target = want
                    .target
                    .map_or(String::new(), |t| format!(" within 1 mm of ({:.4}, {:.4})", t[0], t[1]));
                return Err(format!(
                    "expected {name} seq {seq} to complete{target} (moving = false, READY) within {limit_s:.1} s; {}",
                    last_seen(last)
                ));
            }
            let mut slice = deadline - now;
            if keepalive {
                slice = slice.min((last_sent + ka).saturating_duration_since(now));
            }
            match self.probe.wait_state(sent, slice, &judge) {
                Ok(Ok(state)) => {
                    // A keepalive may have left after the completing state:
                    // wait until the cell has seen our last seq too.
                    let last = self.probe.seq;
                    let state = self
                        .probe
                        .wait_state(sent, secs(0.5), |s| {
                            (s.last_command_seq >= last && !s.moving && cell_status(s.status) == CellStatus::Ready)
                                .then(|| s.clone())
                        })
                        .unwrap_or(state);
                    let during = self.probe.between(|l| &l.states, sent, Instant::now());
                    return Ok(Done {
                        state,
                        elapsed: sent.elapsed().as_secs_f64(),
                        keepalives,
                        during,
                    });
                }
                Ok(Err(m)) => return Err(format!("{m}{}", self.reason())),
                Err(_) => {
                    if keepalive && Instant::now() >= last_sent + ka {
                        self.probe.send(cmd.0, cmd.1[0], cmd.1[1], cmd.2);
                        last_sent = Instant::now();
                        keepalives += 1;
                    }
                }
            }
        }
    }

    /// Stops the pusher (HALT) and waits until it is still.
    fn stop(&mut self) {
        let (h, at) = self.probe.send(CommandMode::Halt, 0.0, 0.0, 0.0);
        let _ = self
            .probe
            .wait_state(at, secs(1.0), |s| (s.last_command_seq >= h && !s.moving).then_some(()));
    }

    /// Sends a command the cell must reject, and judges the rejection.
    fn expect_rejected(&mut self, what: &str, mode: i32, to: [f64; 2], speed: f64) -> Res {
        let Some(before) = self.probe.latest_state() else {
            return Res::Fail("no pusher state".into());
        };
        self.probe.seq += 1;
        let seq = self.probe.seq;
        let sent = self.probe.send_seq(seq, mode, to[0], to[1], speed);
        let got = self.probe.wait_state(sent, secs(1.5), |s| {
            if s.rejected_seq == seq {
                Some(Ok(s.clone()))
            } else if s.last_command_seq >= seq {
                Some(Err(s.clone()))
            } else {
                None
            }
        });
        let expected = format!("expected {what} (seq {seq}) to be rejected: HALTED, halt_cause REJECTED, rejected_seq {seq}");
        let state = match got {
            Ok(Ok(s)) => s,
            Ok(Err(s)) => {
                // Accepted: stop it and go back to where the pusher was.
                self.stop();
                let back = self.motion(CommandMode::MoveTo, xy(&before), self.v, Want::default(), true);
                if let Err(e) = back {
                    self.block(&format!("could not return to the track after an accepted {what}: {e}"));
                }
                return Res::Fail(format!("{expected}; the cell accepted it: {}", describe(&s)));
            }
            Err(last) => return Res::Fail(format!("{expected}; within 1.5 s: {}", last_seen(last))),
        };
        let hb = self
            .probe
            .wait_heartbeat(sent, secs(0.5), |h| (h.rejected_seq == seq).then(|| h.clone()));
        let st = cell_status(state.status);
        let cause = halt_cause(state.halt_cause);
        if st != CellStatus::Halted || cause != HaltCause::Rejected {
            return Res::Fail(format!("{expected}; observed {}", describe(&state)));
        }
        if state.last_command_seq != before.last_command_seq {
            return Res::Fail(format!(
                "{expected} and last_command_seq unchanged ({}); observed {}",
                before.last_command_seq,
                describe(&state)
            ));
        }
        let hb = match hb {
            Ok(h) => h,
            Err(last) => {
                return Res::Fail(format!(
                    "{expected}, also in the heartbeat; no heartbeat with rejected_seq {seq} within 0.5 s (last: {:?})",
                    last.map(|h| (h.status, h.halt_cause, h.rejected_seq, h.reason))
                ));
            }
        };
        if cell_status(hb.status) != CellStatus::Halted
            || halt_cause(hb.halt_cause) != HaltCause::Rejected
            || hb.reason.is_empty()
        {
            return Res::Fail(format!(
                "{expected}, in the heartbeat too, with a reason; the heartbeat says status {}, halt_cause {}, reason {:?}",
                cell_status(hb.status).as_str_name(),
                halt_cause(hb.halt_cause).as_str_name(),
                hb.reason
            ));
        }
        std::thread::sleep(secs(0.2));
        let now = self.probe.latest_state().unwrap_or(state);
        if dist(xy(&now), xy(&before)) > ARRIVAL {
            return Res::Fail(format!(
                "{expected}, the pusher not moving; it went from ({:.4}, {:.4}) to ({:.4}, {:.4})",
                before.x, before.y, now.x, now.y
            ));
        }
        Res::Pass(format!("rejected: {:?}", hb.reason))
    }

    /// The pusher's rate of states and its largest distance from the line
    /// `from`–`to` while moving.
    fn moving_stats(&mut self, done: &Done, from: [f64; 2], to: [f64; 2]) -> f64 {
        let moving: Vec<&(Instant, PusherState)> = done.during.iter().filter(|(_, s)| s.moving).collect();
        if let (Some(a), Some(b)) = (moving.first(), moving.last())
            && moving.len() >= 2
        {
            let span = (b.0 - a.0).as_secs_f64();
            if span > 0.0 {
                self.moving_rate = Some(((moving.len() - 1) as f64 / span, span));
            }
        }
        moving
            .iter()
            .map(|(_, s)| plan::segment_distance(from, to, xy(s)))
            .fold(0.0, f64::max)
    }
}

/// Runs the motion checks, in the order of [`CHECKS`], then fills in any
/// check not reached as skipped.
pub(crate) fn run(cx: &mut Ctx) {
    if cx.blocked.is_none()
        && let Err(why) = setup(cx)
    {
        cx.block(&why);
    }
    let can_lift = cx.desc.as_ref().is_some_and(|d| d.can_lift);
    if can_lift {
        lifting(cx);
    } else {
        planar(cx);
    }
    common(cx);
    cx.run("reset", reset);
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
        .wait_state(now, wait, |s| Some(s.clone()))
        .map_err(|_| "no PusherState arrived".to_string())?;
    let mocap = cx
        .probe
        .wait_for(|l| &l.mocap, now, wait, |m| Some(m.clone()))
        .map_err(|_| "no MocapSample arrived".to_string())?;
    let state = cx.probe.latest_state().unwrap_or(state);
    let mocap = cx.probe.latest_mocap().unwrap_or(mocap);
    cx.probe.seq = state.last_command_seq;
    cx.initial = Some((state, mocap.clone()));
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
        let moving = cx
            .probe
            .wait_state(sent, secs(1.0), |s| (s.last_command_seq >= seq && s.moving).then_some(()));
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
            Ok(d) => Res::Fail(format!("expected lifted = true with height LIFTED; {}", describe(&d.state))),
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
            Ok(d) => Res::Fail(format!("expected lifted = false with height LOWERED; {}", describe(&d.state))),
            Err(e) => Res::Fail(e),
        };
        if cx.probe.latest_state().is_none_or(|s| effective_height(&s) != PusherHeight::Lowered) {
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
        if cx.probe.latest_state().is_none_or(|s| effective_height(&s) != PusherHeight::Lowered) {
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
        .wait_state(at, secs(1.0), |s| (s.last_command_seq >= h && !s.moving).then(|| s.clone()));
    let s = match got {
        Ok(s) => s,
        Err(last) => return Res::Fail(format!("expected moving = false within 1 s of HALT; {}", last_seen(last))),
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
        Some(s) => Res::Fail(format!("expected a planar cell to report height LOWERED; {}", describe(&s))),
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
                Res::Fail(format!("expected the pusher within 2 mm of the line; it was {:.1} mm off", off * 1e3))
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
            Ok(d) => Res::Pass(format!("speed = max_speed ({max} m/s) accepted, completed in {:.2} s", d.elapsed)),
            Err(e) => Res::Fail(e),
        }
    });
    cx.run("reject_speed_above_max", |cx| {
        let to = cx.away(0.02);
        let v = cx.d().max_speed * 1.5;
        cx.expect_rejected(&format!("speed {v} m/s (1.5 × max_speed)"), CommandMode::MoveTo as i32, to, v)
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
                Res::Pass(format!("resumed and completed in {:.2} s; heartbeat READY", done.elapsed))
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
    cx.run("keepalive", keepalive);
    cx.run("command_timeout", |cx| timeout(cx, false));
    cx.run("timeout_ignores_duplicates", |cx| timeout(cx, true));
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
    cx.probe.send_seq(n.saturating_sub(1), CommandMode::MoveTo as i32, b[0], b[1], v);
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
    Res::Pass(format!("seq {n} again and seq {} ignored ({} states)", n.saturating_sub(1), after.len()))
}

fn halt(cx: &mut Ctx) -> Res {
    let v = cx.v;
    let to = cx.away((v * 1.0).min(cx.room()));
    let (n, sent) = cx.probe.send(CommandMode::MoveTo, to[0], to[1], v);
    if let Err(last) = cx
        .probe
        .wait_state(sent, secs(1.0), |s| (s.last_command_seq >= n && s.moving).then_some(()))
    {
        cx.stop();
        return Res::Fail(format!("expected MOVE_TO seq {n} to start moving; {}", last_seen(last)));
    }
    std::thread::sleep(secs(0.1));
    let (h, at) = cx.probe.send(CommandMode::Halt, 0.0, 0.0, 0.0);
    let hb = cx.probe.wait_heartbeat(at, secs(0.5), |hb| {
        (cell_status(hb.status) == CellStatus::Halted && halt_cause(hb.halt_cause) == HaltCause::HaltCommand)
            .then_some(())
    });
    let still = cx
        .probe
        .wait_state(at, secs(1.0), |s| (s.last_command_seq >= h && !s.moving).then(|| s.clone()));
    let s = match still {
        Ok(s) => s,
        Err(last) => return Res::Fail(format!("expected moving = false within 1 s of HALT; {}", last_seen(last))),
    };
    let stopped_in = at.elapsed().as_secs_f64();
    if let Err(last) = hb {
        return Res::Fail(format!(
            "expected a heartbeat HALTED with halt_cause HALT_COMMAND within 0.5 s of HALT; last heartbeat {:?}",
            last.map(|h| (cell_status(h.status).as_str_name(), halt_cause(h.halt_cause).as_str_name(), h.reason))
        ));
    }
    if cell_status(s.status) != CellStatus::Halted || halt_cause(s.halt_cause) != HaltCause::HaltCommand {
        return Res::Fail(format!("expected the pusher state HALTED with HALT_COMMAND; {}", describe(&s)));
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
    Res::Pass(format!("HALTED (HALT_COMMAND), still {stopped_in:.3} s after the HALT was sent"))
}

fn lift_replaces_move(cx: &mut Ctx) -> Res {
    let v = cx.v;
    let to = cx.away((v * 1.0).min(cx.room()));
    let (n, sent) = cx.probe.send(CommandMode::MoveTo, to[0], to[1], v);
    if let Err(last) = cx
        .probe
        .wait_state(sent, secs(1.0), |s| (s.last_command_seq >= n && s.moving).then_some(()))
    {
        cx.stop();
        return Res::Fail(format!("expected MOVE_TO seq {n} to start moving; {}", last_seen(last)));
    }
    std::thread::sleep(secs(0.05));
    let (l, at) = cx.probe.send(CommandMode::Lift, 0.0, 0.0, 0.0);
    let accepted = cx
        .probe
        .wait_state(at, secs(1.0), |s| (s.last_command_seq >= l).then(|| s.clone()));
    let r = match accepted {
        Err(last) => Res::Fail(format!("expected LIFT seq {l} to be accepted; {}", last_seen(last))),
        Ok(p) => {
            let want = Want::default();
            match cx.await_done(l, at, (CommandMode::Lift, [0.0; 2], 0.0), want, true, 4.0) {
                Ok(d) if d.state.lifted => {
                    let moved = dist(xy(&d.state), xy(&p));
                    if moved <= 0.002 {
                        Res::Pass(format!("the horizontal motion stopped ({:.2} mm after LIFT)", moved * 1e3))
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
    if back.is_err() || cx.probe.latest_state().is_none_or(|s| effective_height(&s) != PusherHeight::Lowered) {
        cx.block("the pusher did not lower after lift_replaces_move");
    }
    r
}

/// A speed that makes a motion last `dur` within the room on the track.
fn long_motion(cx: &Ctx, dur: f64) -> Option<(f64, f64)> {
    let room = cx.room() * 0.95;
    let v = cx.v.min(room / dur);
    (v >= 0.002).then_some((v, v * dur))
}

fn keepalive(cx: &mut Ctx) -> Res {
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
fn timeout(cx: &mut Ctx, duplicates: bool) -> Res {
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
            CellStatus::Halted | CellStatus::Fault => Some(Ok(s.clone())),
            CellStatus::Ready if !s.moving => Some(Err(s.clone())),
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
            Res::Fail(format!("{expected}; still moving after {:.2} s{}", t + 1.0, cx.reason()))
        }
        Some(Err(s)) => Res::Fail(format!("{expected}; the motion completed instead: {}", describe(&s))),
        Some(Ok(s)) => {
            let after = sent.elapsed().as_secs_f64();
            let _ = cx
                .probe
                .wait_state(sent, secs(1.0), |s| (!s.moving && s.last_command_seq >= n).then_some(()));
            if halt_cause(s.halt_cause) != HaltCause::CommandTimeout {
                Res::Fail(format!("{expected}; observed after {after:.2} s: {}{}", describe(&s), cx.reason()))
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

fn reset(cx: &mut Ctx) -> Res {
    let d = cx.d();
    if !d.simulated {
        return Res::Skip("a real cell (simulated = false): CellReset is for simulated cells only".into());
    }
    if !cx.opts.reset {
        return Res::Skip("disabled (--no-reset)".into());
    }
    let Some((state0, mocap0)) = cx.initial.clone() else {
        return Res::Skip("no initial state".into());
    };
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
    let _ = cx.probe.wait_for(|l| &l.mocap, from, secs(2.0), |m| {
        samples.push(m.clone());
        (samples.len() >= 10).then_some(())
    });
    let states = cx.probe.between(|l| &l.states, from, Instant::now());
    let result = (|| {
        if samples.len() < 10 {
            return Err(format!("expected mocap samples after the reset; {} arrived in 2 s", samples.len()));
        }
        let n = samples.len() as f64;
        let (mx, my) = (samples.iter().map(|m| m.x).sum::<f64>() / n, samples.iter().map(|m| m.y).sum::<f64>() / n);
        let (s, c) = samples.iter().fold((0.0, 0.0), |(s, c), m| (s + m.theta.sin(), c + m.theta.cos()));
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
