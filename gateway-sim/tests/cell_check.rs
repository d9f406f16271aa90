//! The conformance checker (`switchpush_cell::check_cell`) against the
//! simulated cell: a conforming cell-sim passes every check (lifting and
//! planar), and each deliberate violation ([`Quirks`]) fails the check that
//! names it. Loopback only, multicast off; every run is bounded by the
//! checker's own timeouts and by `within`.

use std::sync::{Mutex, mpsc};
use std::time::{Duration, Instant};
use switchpush_cell::{CheckOptions, CheckReport, Outcome, ZenohOptions, check_cell};
use switchpush_core::Object;
use switchpush_gateway_sim::logic::Quirks;
use switchpush_gateway_sim::{SimCell, SimCellConfig, free_loopback_endpoint};
use zenoh::Wait;

/// The three tests take turns, and the violations run three cells at a
/// time: rate checks on a 2-core CI machine must not measure the load of
/// a dozen simulated cells.
static TURN: Mutex<()> = Mutex::new(());

/// Cells checked at once by the violations test.
const AT_ONCE: usize = 3;

/// Runs `f` on a thread and waits at most `timeout` for it.
fn within<T: Send + 'static>(timeout: Duration, what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(timeout)
        .unwrap_or_else(|_| panic!("{what}: no answer within {timeout:?}"))
}

/// Starts a cell-sim (T at (0.1, 0.1, 0)), checks it, stops it.
fn check(cell_id: &str, can_lift: bool, quirks: Quirks) -> CheckReport {
    let id = cell_id.to_string();
    within(Duration::from_secs(90), cell_id, move || {
        let ep = free_loopback_endpoint().unwrap();
        let mut c = SimCellConfig::new(&id, Object::builtin("T").unwrap(), [0.1, 0.1, 0.0]);
        c.can_lift = can_lift;
        c.quirks = quirks;
        let cell = SimCell::start_with(
            c,
            &ZenohOptions {
                listen: vec![ep.clone()],
                ..Default::default()
            },
        )
        .unwrap();
        let session = zenoh::open(
            ZenohOptions {
                connect: vec![ep],
                ..Default::default()
            }
            .to_config()
            .unwrap(),
        )
        .wait()
        .unwrap();
        let opts = CheckOptions {
            rate_window: Duration::from_millis(1600),
            ..CheckOptions::default()
        };
        let report = check_cell(&session, &id, &opts);
        // The checker must never have pushed the object.
        let p = cell.true_pose();
        assert!((p[0] - 0.1).hypot(p[1] - 0.1) < 1e-3, "{id}: the object moved to {p:?}");
        cell.stop().unwrap();
        report
    })
}

fn table(r: &CheckReport) -> String {
    r.checks
        .iter()
        .map(|c| format!("  {:<28} {:<7} {}", c.name, c.outcome.as_str(), c.message))
        .collect::<Vec<_>>()
        .join("\n")
}

fn assert_conforms(r: &CheckReport, not_applicable: &[&str]) {
    println!("{} in {:.1} s:\n{}", r.cell_id, r.elapsed.as_secs_f64(), table(r));
    assert_eq!(r.failed(), 0, "failures: {:?}\n{}", r.failures(), table(r));
    let skipped: Vec<&str> = r
        .checks
        .iter()
        .filter(|c| c.outcome == Outcome::Skipped)
        .map(|c| c.name)
        .collect();
    assert_eq!(skipped, not_applicable, "\n{}", table(r));
    assert_eq!(r.checks.len(), switchpush_cell::CHECKS.len());
}

#[test]
fn a_lifting_cell_sim_passes_every_check() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let t0 = Instant::now();
    let r = check("ok-lift", true, Quirks::default());
    assert_conforms(&r, &["reject_lift_on_planar", "planar_height"]);
    assert!(t0.elapsed() < Duration::from_secs(40), "took {:?}", t0.elapsed());
}

#[test]
fn a_planar_cell_sim_passes_every_check() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let r = check("ok-planar", false, Quirks::default());
    assert_conforms(
        &r,
        &[
            "lift",
            "lift_when_lifted",
            "reject_push_step_lifted",
            "lower",
            "lower_halted_part_way",
            "reject_move_to_between",
            "lower_from_between",
            "lift_replaces_move",
        ],
    );
}

/// Which check names each violation.
fn named_by(quirk: &str) -> &'static str {
    match quirk {
        "no_command_timeout" => "command_timeout",
        "timeout_counts_ignored" => "timeout_ignores_duplicates",
        "accept_outside_workspace" => "reject_outside_workspace",
        "ignore_speed_limit" => "reject_speed_above_max",
        "height_unreported" => "lift",
        "halted_lower_reports_lowered" => "lower_halted_part_way",
        "accept_duplicate_seq" => "duplicate_seq_ignored",
        "halt_cause_unreported" => "halt",
        "slow_heartbeat" => "heartbeat_rate",
        "keep_seq_on_reset" => "reset",
        "ignore_claims" => "refuse_second_controller",
        other => panic!("no check for quirk {other}"),
    }
}

#[test]
fn each_violation_fails_the_check_that_names_it() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let mut reports = Vec::new();
    for batch in Quirks::each().chunks(AT_ONCE) {
        let runs: Vec<_> = batch
            .iter()
            .map(|(name, q)| {
                let (name, q) = (*name, *q);
                let id = format!("q-{}", name.replace('_', "-"));
                (name, std::thread::spawn(move || check(&id, true, q)))
            })
            .collect();
        for (name, h) in runs {
            reports.push((name, h.join().unwrap()));
        }
    }
    let mut summary = Vec::new();
    for (name, r) in reports {
        let check = named_by(name);
        let c = r.get(check).unwrap_or_else(|| panic!("{name}: no check {check}"));
        summary.push(format!(
            "{name}: {check} {} ({:?} failed)",
            c.outcome.as_str(),
            r.failures()
        ));
        assert_eq!(
            c.outcome,
            Outcome::Fail,
            "quirk {name}: expected {check} to fail\n{}",
            table(&r)
        );
        assert!(!c.message.is_empty());
    }
    println!("{}", summary.join("\n"));
}
