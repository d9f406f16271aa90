//! The checker's state while it drives a cell, and the helpers that send a
//! command and judge what the cell reports back (completion, rejection).

use super::plan::{self, Track};
use super::probe::Probe;
use super::{Check, CheckOptions, Outcome};
use crate::codec::{cell_status, halt_cause, pusher_height};
use crate::msg::{CellDescription, CellStatus, CommandMode, HaltCause, MocapSample, PusherHeight, PusherState};
use std::time::{Duration, Instant};

/// The shortest track the motion checks need (m).
pub(crate) const MIN_TRACK: f64 = 0.06;
/// A motion is complete within this distance of its target (m).
pub(crate) const ARRIVAL: f64 = 1e-3 + 1e-9;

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
pub(crate) struct Want {
    pub(crate) target: Option<[f64; 2]>,
    /// The raw `height` field (revision 2).
    pub(crate) height: Option<PusherHeight>,
}

/// A completed motion.
pub(crate) struct Done {
    pub(crate) state: PusherState,
    pub(crate) elapsed: f64,
    pub(crate) keepalives: u32,
    /// The states that arrived while it ran.
    pub(crate) during: Vec<(Instant, PusherState)>,
}

/// The checker's state while it drives a cell.
pub(crate) struct Ctx {
    pub probe: Probe,
    pub opts: CheckOptions,
    pub desc: Option<CellDescription>,
    pub checks: Vec<Check>,
    pub(crate) blocked: Option<String>,
    pub(crate) track: Option<Track>,
    pub(crate) v: f64,
    pub(crate) initial: Option<(PusherState, MocapSample)>,
    pub(crate) halted_between: bool,
    pub(crate) moving_rate: Option<(f64, f64)>,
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

pub(crate) fn last_seen(s: Option<PusherState>) -> String {
    s.map_or("no pusher state at all".into(), |s| {
        format!("last pusher state {}", describe(&s))
    })
}

pub(crate) fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

pub(crate) fn xy(s: &PusherState) -> [f64; 2] {
    [s.x, s.y]
}

pub(crate) fn secs(s: f64) -> Duration {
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

    pub(crate) fn run(&mut self, name: &'static str, f: impl FnOnce(&mut Ctx) -> Res) {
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

    pub(crate) fn d(&self) -> CellDescription {
        self.desc.clone().unwrap_or_default()
    }

    pub(crate) fn timeout(&self) -> f64 {
        self.d().command_timeout_s
    }

    pub(crate) fn here(&self) -> [f64; 2] {
        self.probe.latest_state().map_or([f64::NAN; 2], |s| xy(&s))
    }

    pub(crate) fn track(&self) -> Track {
        self.track.unwrap_or(Track {
            start: self.here(),
            dir: [1.0, 0.0],
            length: 0.0,
        })
    }

    /// A point of the track `d` from the pusher.
    pub(crate) fn away(&self, d: f64) -> [f64; 2] {
        self.track().away(self.here(), d)
    }

    /// How far the pusher can go along the track in the roomier direction.
    pub(crate) fn room(&self) -> f64 {
        let t = self.track();
        let s = t.param(self.here());
        s.max(t.length - s)
    }

    /// The heartbeat reason, for messages.
    pub(crate) fn reason(&self) -> String {
        self.probe
            .latest_heartbeat()
            .map_or(String::new(), |h| format!(" (heartbeat reason {:?})", h.reason))
    }

    /// Sends a command and waits for its completion as the cell reports
    /// it, re-sending it every command_timeout_s / 3 when `keepalive`.
    pub(crate) fn motion(
        &mut self,
        mode: CommandMode,
        to: [f64; 2],
        speed: f64,
        want: Want,
        keepalive: bool,
    ) -> Result<Done, String> {
        let from = self.here();
        let (seq, sent) = self.probe.send(mode, to[0], to[1], speed);
        let expect = if matches!(mode, CommandMode::Lift | CommandMode::Lower) {
            2.0
        } else {
            dist(from, to) / speed
        };
        self.await_done(seq, sent, (mode, to, speed), want, keepalive, expect + 2.0)
    }

    pub(crate) fn await_done(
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
                    Err(format!(
                        "expected {name} seq {seq} to be accepted; the cell rejected it: {}",
                        describe(s)
                    ))
                });
            }
            let st = cell_status(s.status);
            if matches!(st, CellStatus::Halted | CellStatus::Fault) {
                return Some(Err(format!(
                    "expected {name} seq {seq} to complete; the cell halted: {}",
                    describe(s)
                )));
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
            Some(Ok(*s))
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
                                .then_some(*s)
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

    /// Starts a MOVE_TO of about a second along the track and waits until
    /// the cell reports it moving; its seq and when it left. Err: the
    /// failed check (the pusher stopped).
    pub(crate) fn start_move(&mut self) -> Result<(u64, Instant), Res> {
        let v = self.v;
        let to = self.away((v * 1.0).min(self.room()));
        let (n, sent) = self.probe.send(CommandMode::MoveTo, to[0], to[1], v);
        if let Err(last) = self
            .probe
            .wait_state(sent, secs(1.0), |s| (s.last_command_seq >= n && s.moving).then_some(()))
        {
            self.stop();
            return Err(Res::Fail(format!(
                "expected MOVE_TO seq {n} to start moving; {}",
                last_seen(last)
            )));
        }
        Ok((n, sent))
    }

    /// Stops the pusher (HALT) and waits until it is still.
    pub(crate) fn stop(&mut self) {
        let (h, at) = self.probe.send(CommandMode::Halt, 0.0, 0.0, 0.0);
        let _ = self
            .probe
            .wait_state(at, secs(1.0), |s| (s.last_command_seq >= h && !s.moving).then_some(()));
    }

    /// Sends a command the cell must reject, and judges the rejection.
    pub(crate) fn expect_rejected(&mut self, what: &str, mode: i32, to: [f64; 2], speed: f64) -> Res {
        let Some(before) = self.probe.latest_state() else {
            return Res::Fail("no pusher state".into());
        };
        self.probe.seq += 1;
        let seq = self.probe.seq;
        let sent = self.probe.send_seq(seq, mode, to[0], to[1], speed);
        let got = self.probe.wait_state(sent, secs(1.5), |s| {
            if s.rejected_seq == seq {
                Some(Ok(*s))
            } else if s.last_command_seq >= seq {
                Some(Err(*s))
            } else {
                None
            }
        });
        let expected =
            format!("expected {what} (seq {seq}) to be rejected: HALTED, halt_cause REJECTED, rejected_seq {seq}");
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
    pub(crate) fn moving_stats(&mut self, done: &Done, from: [f64; 2], to: [f64; 2]) -> f64 {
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
