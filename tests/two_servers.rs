//! Two `switchpush serve` processes on one PostgreSQL database (issue 15):
//! 10 000 tasks submitted through both, leased and completed by workers
//! split between them; one server killed with SIGKILL mid-run; the other
//! carries on. Every task is present exactly once, completed once, and no
//! task is held by two leases at once.
//!
//! The servers run as child processes (`--no-worker`) on ephemeral loopback
//! ports; the workers are fake ones (the WorkerService API: lease, then
//! complete at once), so the test measures the queue, not the science.

mod common;

use common::{Serve, step, worker_client};
use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;
use switchpush_sdk::proto as pb;

const TASKS: usize = 10_000;
/// Submitters and workers on each server.
const SUBMITTERS: usize = 4;
const WORKERS: usize = 3;
/// Short leases, so a lease held through the killed server lapses soon.
const LEASE_SECONDS: u32 = 2;

fn spec(i: usize) -> pb::submit_task_request::Spec {
    pb::submit_task_request::Spec::Evaluate(pb::EvaluateSpec {
        object: "T".into(),
        selector: "random".into(),
        episodes: 1,
        seed: i as u64,
        ..Default::default()
    })
}

/// What the fake workers saw: every lease granted (task → lease ids) and
/// every completion the server accepted (task → worker).
#[derive(Default)]
struct Log {
    leases: BTreeMap<String, Vec<String>>,
    completed: BTreeMap<String, Vec<String>>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_servers_on_one_database_share_the_queue_and_survive_one_killed() {
    let db = step(
        "create database",
        30,
        switchpush_testkit::postgres::fresh_database("two_servers"),
    )
    .await;
    let mut a = Serve::start(&db).await;
    let b = Serve::start(&db).await;
    let urls = [a.grpc.clone(), b.grpc.clone()];
    let killed = Arc::new(AtomicBool::new(false));
    let submitted = Arc::new(AtomicUsize::new(0));
    let log = Arc::new(std::sync::Mutex::new(Log::default()));

    // Submitters: task i goes through server i % 2 with idempotency key
    // "t-i"; one whose server is gone (or whose answer was lost with it) is
    // sent again, with the same key, to the other.
    let mut submitters = tokio::task::JoinSet::new();
    for s in 0..2 * SUBMITTERS {
        let clients = [a.client().await, b.client().await];
        let killed = killed.clone();
        let submitted = submitted.clone();
        submitters.spawn(async move {
            let mut ids = Vec::new();
            for i in (s..TASKS).step_by(2 * SUBMITTERS) {
                let key = format!("t-{i}");
                let mut server = i % 2;
                let task = loop {
                    if server == 0 && killed.load(Ordering::SeqCst) {
                        server = 1;
                    }
                    match tokio::time::timeout(Duration::from_secs(10), clients[server].submit(spec(i), Some(&key)))
                        .await
                    {
                        Ok(Ok(t)) => break t,
                        Ok(Err(e)) if server == 0 => {
                            assert!(killed.load(Ordering::SeqCst), "server A failed before the kill: {e}");
                            server = 1;
                        }
                        Ok(Err(e)) => panic!("submitting task {i} through server B: {e}"),
                        Err(_) if server == 0 => server = 1,
                        Err(_) => panic!("submitting task {i} through server B: timed out"),
                    }
                };
                submitted.fetch_add(1, Ordering::SeqCst);
                ids.push((key, task.id));
            }
            ids
        });
    }

    // Workers: lease, then complete at once; a worker of the killed server
    // goes on through the other.
    let done = Arc::new(AtomicBool::new(false));
    let mut workers = tokio::task::JoinSet::new();
    for w in 0..2 * WORKERS {
        let urls = urls.clone();
        let (killed, done, log) = (killed.clone(), done.clone(), log.clone());
        workers.spawn(async move {
            let name = format!("w{w}");
            let mut server = w % 2;
            let mut client = worker_client(&urls[server]);
            while !done.load(Ordering::SeqCst) {
                if server == 0 && killed.load(Ordering::SeqCst) {
                    server = 1;
                    client = worker_client(&urls[1]);
                }
                let leased = tokio::time::timeout(
                    Duration::from_secs(10),
                    client.lease_task(pb::LeaseTaskRequest {
                        worker_id: name.clone(),
                        kinds: vec![],
                        lease_seconds: LEASE_SECONDS,
                    }),
                )
                .await;
                let r = match leased {
                    Ok(Ok(r)) => r.into_inner(),
                    Ok(Err(e)) => {
                        assert!(server == 0, "{name}: leasing from server B failed: {e}");
                        tokio::time::sleep(Duration::from_millis(20)).await;
                        continue;
                    }
                    Err(_) => {
                        assert!(server == 0, "{name}: leasing from server B timed out");
                        continue;
                    }
                };
                let Some(task) = r.task else {
                    tokio::time::sleep(Duration::from_millis(20)).await;
                    continue;
                };
                log.lock()
                    .unwrap()
                    .leases
                    .entry(task.id.clone())
                    .or_default()
                    .push(r.lease_id.clone());
                let completed = tokio::time::timeout(
                    Duration::from_secs(10),
                    client.complete_task(pb::CompleteTaskRequest {
                        lease_id: r.lease_id.clone(),
                        success: false,
                        error: format!("completed by the test's worker {name}"),
                        ..Default::default()
                    }),
                )
                .await;
                match completed {
                    Ok(Ok(_)) => {
                        log.lock()
                            .unwrap()
                            .completed
                            .entry(task.id.clone())
                            .or_default()
                            .push(name.clone());
                    }
                    // The killed server's lease lapses and the task is
                    // leased again through the other.
                    Ok(Err(_)) | Err(_) if server == 0 => {}
                    Ok(Err(e)) => panic!("{name}: completing {} through server B: {e}", task.id),
                    Err(_) => panic!("{name}: completing {} through server B timed out", task.id),
                }
            }
        });
    }

    // Kill server A once a third of the tasks are in.
    step("a third submitted", 300, async {
        while submitted.load(Ordering::SeqCst) < TASKS / 3 {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    killed.store(true, Ordering::SeqCst);
    a.kill();
    let completed_at_kill = log.lock().unwrap().completed.len();

    let mut ids: Vec<(String, String)> = Vec::new();
    while let Some(got) = step("submitters", 600, submitters.join_next()).await {
        ids.extend(got.expect("a submitter panicked"));
    }
    assert_eq!(ids.len(), TASKS);
    let by_key: BTreeMap<&str, &str> = ids.iter().map(|(k, id)| (k.as_str(), id.as_str())).collect();
    let unique_ids: BTreeSet<&str> = ids.iter().map(|(_, id)| id.as_str()).collect();
    assert_eq!(by_key.len(), TASKS);
    assert_eq!(unique_ids.len(), TASKS, "an idempotency key made two tasks");

    // Every task completed (the killed server's leases lapse and are reaped
    // by the other): none queued, leased or running.
    let c = b.client().await;
    step("every task completed", 600, async {
        loop {
            let mut open = 0;
            for state in [pb::TaskState::Queued, pb::TaskState::Leased, pb::TaskState::Running] {
                let page = c.list_tasks(Some(state), None, 1, "").await.expect("list open tasks");
                open += page.tasks.len();
            }
            if open == 0 {
                break;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    })
    .await;
    done.store(true, Ordering::SeqCst);
    while let Some(w) = step("workers", 60, workers.join_next()).await {
        w.expect("a worker panicked");
    }

    // What the surviving server holds.
    let mut listed: Vec<pb::Task> = Vec::new();
    let mut token = String::new();
    loop {
        let page = step("list", 30, c.list_tasks(None, None, 1000, &token))
            .await
            .expect("list");
        listed.extend(page.tasks);
        if page.next_page_token.is_empty() {
            break;
        }
        token = page.next_page_token;
    }
    let listed_ids: BTreeSet<&str> = listed.iter().map(|t| t.id.as_str()).collect();
    assert_eq!(listed.len(), TASKS, "every task is listed once");
    assert_eq!(listed_ids, unique_ids, "the listed tasks are the submitted ones");

    let log = log.lock().unwrap();
    let twice: Vec<_> = log.completed.iter().filter(|(_, w)| w.len() != 1).collect();
    assert!(twice.is_empty(), "tasks completed more than once: {twice:?}");
    let mut re_leased = 0;
    let mut answer_lost = 0;
    for t in &listed {
        assert_eq!(t.state, pb::TaskState::Failed as i32, "{}: {t:?}", t.id);
        match log.completed.get(&t.id) {
            Some(by) => assert_eq!(t.error, format!("completed by the test's worker {}", by[0]), "{}", t.id),
            None => {
                // Completed through the killed server, which died before it
                // answered: by one of its workers (even numbers).
                answer_lost += 1;
                let by = t
                    .error
                    .strip_prefix("completed by the test's worker w")
                    .unwrap_or_else(|| panic!("{t:?}"));
                assert!(by.parse::<usize>().is_ok_and(|w| w % 2 == 0), "{t:?}");
            }
        }
        // A second lease only ever follows one held through the killed
        // server (each of its workers held at most one when it died).
        let leases = log.leases.get(&t.id).map(Vec::len).unwrap_or(0);
        assert!(
            t.attempts as usize >= leases.max(1),
            "{}: {} attempts, {leases} leases seen",
            t.id,
            t.attempts
        );
        if t.attempts > 1 {
            re_leased += 1;
        }
    }
    assert!(answer_lost <= WORKERS, "{answer_lost} completions without an answer");
    assert!(
        re_leased <= WORKERS,
        "{re_leased} tasks were leased again; only the {WORKERS} held through the killed server may be"
    );
    assert!(
        completed_at_kill > 0 && completed_at_kill < TASKS,
        "the kill came mid-run ({completed_at_kill} done)"
    );
}
