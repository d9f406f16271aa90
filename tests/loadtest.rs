//! `switchpush loadtest` on both stores (issue 15): a short run on SQLite,
//! on PostgreSQL with one server and with two servers on one database. Each
//! must finish, answer every Plan call, and list every submitted task
//! exactly once; more servers than an SQLite file can have is refused,
//! naming the flag.

mod common;

use common::run;
use std::time::Duration;

/// Runs a short loadtest with `extra` flags; its stdout, after checking it
/// succeeded with every Plan call answered and every task listed once.
fn short_loadtest(extra: &[&str]) -> String {
    let mut args = vec![
        "loadtest",
        "--plan",
        "fixed",
        "--clients",
        "4",
        "--seconds",
        "1",
        "--tasks",
        "400",
        "--submitters",
        "8",
    ];
    args.extend_from_slice(extra);
    let out = run(&args, Duration::from_secs(300));
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{args:?}: {stdout}\n{stderr}");
    let plan = stdout
        .lines()
        .find(|l| l.starts_with("plan[fixed]:"))
        .unwrap_or_else(|| panic!("no plan line: {stdout}"));
    assert!(plan.ends_with("; 0 errors"), "{plan}");
    let calls: f64 = plan
        .split(" calls/s")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{plan}"));
    assert!(calls > 0.0, "{plan}");
    let tasks = stdout
        .lines()
        .find(|l| l.starts_with("tasks: 400 submitted"))
        .unwrap_or_else(|| panic!("no tasks line: {stdout}"));
    assert!(tasks.ends_with("400 of 400 present exactly once"), "{tasks}");
    stdout
}

fn postgres_database(label: &str) -> String {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(switchpush_testkit::postgres::fresh_database(label))
}

#[test]
fn a_short_loadtest_on_sqlite() {
    let out = short_loadtest(&[]);
    assert!(out.contains("1 in-process server(s) on "), "{out}");
}

#[test]
fn a_short_loadtest_on_postgres_with_one_and_with_two_servers() {
    let one = postgres_database("loadtest_one");
    let out = short_loadtest(&["--db", &one]);
    assert!(out.contains("1 in-process server(s) on postgres://"), "{out}");
    let two = postgres_database("loadtest_two");
    let out = short_loadtest(&["--db", &two, "--servers", "2"]);
    assert!(out.contains("2 in-process server(s) on postgres://"), "{out}");
}

#[test]
fn two_servers_on_an_sqlite_file_are_refused() {
    for extra in [&["--servers", "2"][..], &["--servers", "2", "--db", "x.db"][..]] {
        let mut args = vec!["loadtest", "--tasks", "0", "--plan", "fixed"];
        args.extend_from_slice(extra);
        let out = run(&args, Duration::from_secs(60));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?}");
        assert!(
            stderr.contains("--servers: 2 servers need a PostgreSQL --db"),
            "{stderr}"
        );
    }
}
