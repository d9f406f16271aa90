//! A conformance checker for cells: [`check_cell`] drives any cell through
//! the protocol of docs/cell-protocol.md (revision 3) over an open zenoh
//! session and reports, check by check, what conforms and what does not
//! (`switchpush cell-check`). Blocking; every wait is bounded.
//!
//! The checks, in order: the description and its rate; heartbeats and
//! their period; the mocap rate; the pusher-state rate; the claim (cells
//! with exclusive control: the checker claims the cell and renews the
//! claim while it runs); on lifting cells
//! LIFT, LOWER, a LOWER halted part-way and the rules of height; on planar
//! cells the rejection of LIFT; then MOVE_TO and PUSH_STEP, completion
//! reporting, duplicate seqs, the speed bound, rejections, HALT, keepalives
//! and the command timeout; a second controller refused, and its HALT
//! obeyed; on simulated cells a CellReset; the release of the claim. The
//! pusher only
//! ever moves lowered on a straight "track" kept `object_clearance` from
//! the object's mocap origin (lifted, it may cross the object).

mod claims;
mod ctx;
mod motion;
mod plan;
mod probe;
mod timing;

use crate::msg::{CellDescription, CellStatus};
use probe::Probe;
use std::time::{Duration, Instant};

/// What [`check_cell`] does.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckOptions {
    /// The `controller` string of the checker's commands.
    pub controller: String,
    /// How long to wait for the cell's first description (and then for a
    /// heartbeat, a mocap sample and a pusher state).
    pub connect_timeout: Duration,
    /// How long the rates are measured while the cell is still (≥ 2 s for
    /// the description rate to be meaningful).
    pub rate_window: Duration,
    /// The pusher, lowered, stays at least this far from the object's
    /// {B} origin (m). The description has no footprint: set it to more
    /// than the object's largest extent from its origin plus the pusher
    /// radius. Default 0.15 m.
    pub object_clearance: f64,
    /// Speed of the test motions (m/s), clamped to the cell's max_speed.
    pub speed: f64,
    /// Run the CellReset check on simulated cells.
    pub reset: bool,
}

impl Default for CheckOptions {
    fn default() -> CheckOptions {
        CheckOptions {
            controller: "switchpush-cell-check".into(),
            connect_timeout: Duration::from_secs(3),
            rate_window: Duration::from_millis(2500),
            object_clearance: 0.15,
            speed: 0.05,
            reset: true,
        }
    }
}

/// How a check ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Pass,
    Fail,
    /// Not run (not applicable, no room, or a prerequisite failed); the
    /// message says why.
    Skipped,
}

impl Outcome {
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Pass => "pass",
            Outcome::Fail => "FAIL",
            Outcome::Skipped => "skipped",
        }
    }
}

/// One check: its name, how it ended, and what was expected and observed.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    pub name: &'static str,
    pub outcome: Outcome,
    pub message: String,
}

/// Everything [`check_cell`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckReport {
    pub cell_id: String,
    /// The cell's description, if one arrived.
    pub description: Option<CellDescription>,
    pub checks: Vec<Check>,
    /// Wall time of the whole run.
    pub elapsed: Duration,
}

impl CheckReport {
    fn count(&self, o: Outcome) -> usize {
        self.checks.iter().filter(|c| c.outcome == o).count()
    }
    pub fn passed(&self) -> usize {
        self.count(Outcome::Pass)
    }
    pub fn failed(&self) -> usize {
        self.count(Outcome::Fail)
    }
    pub fn skipped(&self) -> usize {
        self.count(Outcome::Skipped)
    }
    /// The check called `name`.
    pub fn get(&self, name: &str) -> Option<&Check> {
        self.checks.iter().find(|c| c.name == name)
    }
    /// The names of the failed checks.
    pub fn failures(&self) -> Vec<&'static str> {
        self.checks
            .iter()
            .filter(|c| c.outcome == Outcome::Fail)
            .map(|c| c.name)
            .collect()
    }
}

/// The names of every check [`check_cell`] may report, in order.
pub const CHECKS: &[&str] = &[
    "description",
    "description_rate",
    "heartbeat",
    "heartbeat_rate",
    "mocap_rate",
    "pusher_state_rate_still",
    "claim",
    "lift",
    "lift_when_lifted",
    "reject_push_step_lifted",
    "reject_lift_on_planar",
    "planar_height",
    "reach_track",
    "lower",
    "lower_halted_part_way",
    "reject_move_to_between",
    "lower_from_between",
    "move_to",
    "pusher_state_rate_moving",
    "push_step",
    "duplicate_seq_ignored",
    "accept_speed_at_max",
    "reject_speed_above_max",
    "reject_outside_workspace",
    "reject_unknown_mode",
    "halt",
    "resume_after_halt",
    "lift_replaces_move",
    "refuse_second_controller",
    "halt_from_second_controller",
    "keepalive",
    "command_timeout",
    "timeout_ignores_duplicates",
    "reset",
    "claim_release",
    "payloads_valid",
];

/// Checks the cell `cell_id` on `session` against the protocol. Never
/// fails as a whole: a cell that does not answer gives failed and skipped
/// checks. Moves the pusher (never lowered within `object_clearance` of
/// the object's origin) and, on simulated cells with `opts.reset`, resets
/// the world and then restores the object's and the pusher's start.
pub fn check_cell(session: &zenoh::Session, cell_id: &str, opts: &CheckOptions) -> CheckReport {
    let t0 = Instant::now();
    let mut report = CheckReport {
        cell_id: cell_id.to_string(),
        description: None,
        checks: Vec::new(),
        elapsed: Duration::ZERO,
    };
    let probe = match Probe::open(session, cell_id, &opts.controller) {
        Ok(p) => p,
        Err(e) => {
            report.checks.push(Check {
                name: "description",
                outcome: Outcome::Fail,
                message: format!("cannot listen to the cell: {e}"),
            });
            return finish(report, t0);
        }
    };
    let mut cx = ctx::Ctx::new(probe, opts);
    passive(&mut cx);
    report.description = cx.desc.clone();
    if cx.desc.is_some() {
        motion::run(&mut cx);
    } else {
        cx.block("no valid description");
        motion::run(&mut cx);
    }
    let invalid = cx.probe.log().invalid.clone();
    cx.record(
        "payloads_valid",
        if invalid.is_empty() {
            Ok("every payload decoded and validated".into())
        } else {
            let shown: Vec<String> = invalid.iter().take(3).map(|(k, e)| format!("{k}: {e}")).collect();
            Err(format!(
                "expected every payload to decode and validate; {} did not, e.g. {}",
                invalid.len(),
                shown.join("; ")
            ))
        },
    );
    report.checks = std::mem::take(&mut cx.checks);
    finish(report, t0)
}

fn finish(mut r: CheckReport, t0: Instant) -> CheckReport {
    r.elapsed = t0.elapsed();
    r
}

/// Mean period (s) of arrival times, if there are at least two.
fn mean_period(times: &[Instant]) -> Option<f64> {
    let (first, last) = (times.first()?, times.last()?);
    (times.len() >= 2).then(|| (*last - *first).as_secs_f64() / (times.len() - 1) as f64)
}

fn max_gap(times: &[Instant], from: Instant, to: Instant) -> f64 {
    let mut prev = from;
    let mut gap: f64 = 0.0;
    for t in times.iter().chain(std::iter::once(&to)) {
        gap = gap.max((*t - prev).as_secs_f64());
        prev = *t;
    }
    gap
}

/// The checks that only listen: description, heartbeats, rates.
fn passive(cx: &mut ctx::Ctx) {
    let opts = cx.opts.clone();
    let start = Instant::now();
    let got = cx
        .probe
        .wait_for(|l| &l.descriptions, start, opts.connect_timeout, |d| Some(d.clone()));
    let desc = match got {
        Ok(d) => d,
        Err(_) => {
            let invalid: Vec<String> = cx
                .probe
                .log()
                .invalid
                .iter()
                .filter(|(k, _)| k.ends_with("/description"))
                .map(|(_, e)| e.clone())
                .take(1)
                .collect();
            let why = match invalid.first() {
                Some(e) => format!("descriptions arrived but failed validation: {e}"),
                None => "none arrived".to_string(),
            };
            cx.record(
                "description",
                Err(format!(
                    "expected a valid CellDescription within {:.1} s; {why}",
                    opts.connect_timeout.as_secs_f64()
                )),
            );
            return;
        }
    };
    let id_ok = desc.cell_id == cx.probe_cell_id();
    cx.record(
        "description",
        if id_ok {
            Ok(format!(
                "version 1, workspace x [{}, {}] y [{}, {}], pusher radius {} m, can_lift {}, max speed {} m/s, \
                 command timeout {} s, heartbeat {} s, mocap {} Hz, simulated {}",
                desc.workspace.unwrap_or_default().x_min,
                desc.workspace.unwrap_or_default().x_max,
                desc.workspace.unwrap_or_default().y_min,
                desc.workspace.unwrap_or_default().y_max,
                desc.pusher_radius,
                desc.can_lift,
                desc.max_speed,
                desc.command_timeout_s,
                desc.heartbeat_period_s,
                desc.mocap_rate_hz,
                desc.simulated
            ))
        } else {
            Err(format!(
                "expected cell_id {:?} (the key's), the description says {:?}",
                cx.probe_cell_id(),
                desc.cell_id
            ))
        },
    );
    cx.desc = Some(desc.clone());
    // Listen while the cell is still.
    let from = Instant::now();
    std::thread::sleep(opts.rate_window);
    let to = Instant::now();
    let window = (to - from).as_secs_f64();
    let descs: Vec<Instant> = cx
        .probe
        .between(|l| &l.descriptions, from, to)
        .iter()
        .map(|(t, _)| *t)
        .collect();
    let gap = max_gap(&descs, from, to);
    cx.record(
        "description_rate",
        if window < 1.5 {
            Err(format!(
                "the rate window ({window:.1} s) is too short to measure a 1 Hz rate"
            ))
        } else if gap <= 1.25 {
            Ok(format!(
                "{} descriptions in {window:.1} s, longest gap {gap:.2} s",
                descs.len()
            ))
        } else {
            Err(format!(
                "expected a description at least once a second; longest gap {gap:.2} s ({} in {window:.1} s)",
                descs.len()
            ))
        },
    );
    let hbs = cx.probe.between(|l| &l.heartbeats, from, to);
    let times: Vec<Instant> = hbs.iter().map(|(t, _)| *t).collect();
    let heartbeat = if hbs.is_empty() {
        Err(format!("expected heartbeats; none arrived in {window:.1} s"))
    } else {
        let bad_id = hbs.iter().find(|(_, h)| h.cell_id != desc.cell_id);
        let not_increasing = hbs.windows(2).filter(|w| w[1].1.seq <= w[0].1.seq).count();
        let gaps = hbs.windows(2).filter(|w| w[1].1.seq > w[0].1.seq + 1).count();
        let fault = hbs.iter().rev().find(|(_, h)| h.status == CellStatus::Fault as i32);
        if let Some((_, h)) = bad_id {
            Err(format!(
                "expected cell_id {:?}, a heartbeat says {:?}",
                desc.cell_id, h.cell_id
            ))
        } else if not_increasing > 0 {
            Err(format!(
                "expected seq to increase by one per heartbeat; it did not {not_increasing} times"
            ))
        } else if let Some((_, h)) = fault {
            Err(format!("the cell is in FAULT: {:?}", h.reason))
        } else {
            Ok(format!(
                "{} heartbeats, seq increasing{}",
                hbs.len(),
                if gaps > 0 {
                    format!(" ({gaps} seq gaps: lost in transit)")
                } else {
                    String::new()
                }
            ))
        }
    };
    let fault = heartbeat.as_ref().err().is_some_and(|e| e.contains("FAULT"));
    cx.record("heartbeat", heartbeat);
    if fault {
        cx.block("the cell is in FAULT");
    }
    let p = desc.heartbeat_period_s;
    cx.record(
        "heartbeat_rate",
        match mean_period(&times) {
            Some(m) if (m - p).abs() <= 0.5 * p => Ok(format!(
                "mean period {:.1} ms (advertised {:.1} ms), longest gap {:.1} ms",
                m * 1e3,
                p * 1e3,
                max_gap(&times, times[0], times[times.len() - 1]) * 1e3
            )),
            Some(m) => Err(format!(
                "expected a mean period within ±50 % of the advertised {:.1} ms; observed {:.1} ms",
                p * 1e3,
                m * 1e3
            )),
            None => Err("expected heartbeats; fewer than two arrived".into()),
        },
    );
    let mocap = cx.probe.between(|l| &l.mocap, from, to);
    cx.record("mocap_rate", mocap_rate(&mocap, desc.mocap_rate_hz, window));
    let states: Vec<Instant> = cx
        .probe
        .between(|l| &l.states, from, to)
        .iter()
        .map(|(t, _)| *t)
        .collect();
    let need = 1.0 / (1.5 * p);
    cx.record(
        "pusher_state_rate_still",
        match mean_period(&states) {
            Some(m) if 1.0 / m >= need => Ok(format!(
                "{:.1} Hz while still (at least once per heartbeat period: {:.1} Hz, −33 % allowed)",
                1.0 / m,
                1.0 / p
            )),
            Some(m) => Err(format!(
                "expected a PusherState at least once per heartbeat period ({:.1} Hz) while still; observed {:.1} Hz",
                1.0 / p,
                1.0 / m
            )),
            None => Err("expected pusher states; fewer than two arrived".into()),
        },
    );
}

fn mocap_rate(mocap: &[(Instant, crate::msg::MocapSample)], nominal: f64, window: f64) -> Result<String, String> {
    if mocap.len() < 2 {
        return Err(format!(
            "expected mocap samples at {nominal} Hz; {} arrived in {window:.1} s",
            mocap.len()
        ));
    }
    let (t0, m0) = &mocap[0];
    let (t1, m1) = &mocap[mocap.len() - 1];
    if mocap
        .windows(2)
        .any(|w| w[1].1.seq <= w[0].1.seq || w[1].1.stamp <= w[0].1.stamp)
    {
        return Err("expected seq and stamp to increase from sample to sample; they did not".into());
    }
    let span = (*t1 - *t0).as_secs_f64();
    let measured = (m1.seq - m0.seq) as f64 / span;
    let received = (mocap.len() - 1) as f64 / span;
    let dropped = 1.0 - mocap.len() as f64 / (m1.seq - m0.seq + 1) as f64;
    let times: Vec<Instant> = mocap.iter().map(|(t, _)| *t).collect();
    let gap = max_gap(&times, *t0, *t1);
    let text = format!(
        "{measured:.1} Hz measured (advertised {nominal} Hz), {received:.1} Hz received, {:.1} % dropped, \
         longest gap {:.0} ms{}",
        dropped * 100.0,
        gap * 1e3,
        if gap > 0.1 {
            " (over the 100 ms a cell SHOULD NOT exceed)"
        } else {
            ""
        }
    );
    if (measured - nominal).abs() <= 0.25 * nominal {
        Ok(text)
    } else {
        Err(format!("expected the advertised rate ±25 %; {text}"))
    }
}
