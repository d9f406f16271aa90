//! Two stores on one PostgreSQL database, as two servers are: events
//! announced across them, each task leased once, each lapsed lease reaped
//! once, a completion through both recorded once.

use crate::common::step;
use crate::{TestDb, eval_spec, open};
use switchpush_server::store::now_ms;
use switchpush_server::types::*;

/// Several servers share a database only on PostgreSQL (an SQLite file has
/// one server: its writes are serialised by the server's own lock).
#[tokio::test]
async fn postgres_two_stores_on_one_database_never_lease_a_task_twice_or_reap_it_twice() {
    two_stores_on_one_database_never_lease_a_task_twice_or_reap_it_twice(TestDb::postgres("two_stores").await).await
}

/// Two stores on one database, as two servers are: an event committed
/// through one is announced to the other's watchers; 120 tasks leased by 8
/// workers split between them are each leased once; their leases, lapsed,
/// are each ended by exactly one of four reapers running at once on both;
/// and a completion sent through both at once is recorded once.
async fn two_stores_on_one_database_never_lease_a_task_twice_or_reap_it_twice(dir: TestDb) {
    const TASKS: usize = 120;
    let a = open(&dir).await;
    let b = open(&dir).await;
    // An event committed through one store reaches the other's watchers
    // (LISTEN/NOTIFY), without waiting for their one-second poll.
    let mut heard = b.subscribe();
    let (first, _) = step("submit", a.submit(&eval_spec(u64::MAX), None)).await.unwrap();
    let t0 = std::time::Instant::now();
    step("notified through the other store", async {
        while heard.recv().await.unwrap() != first.id {}
    })
    .await;
    assert!(
        t0.elapsed() < std::time::Duration::from_millis(900),
        "{:?}",
        t0.elapsed()
    );
    drop(heard);
    a.cancel(&first.id).await.unwrap();

    // One idempotency key sent through both stores at once, ten times over:
    // one task each time, both answers naming it.
    for k in 0..10 {
        let key = format!("twice-{k}");
        let spec = eval_spec(1000 + k);
        let (ra, rb) = tokio::join!(a.submit(&spec, Some(&key)), b.submit(&spec, Some(&key)));
        let ((ta, newa), (tb, newb)) = (ra.unwrap(), rb.unwrap());
        assert_eq!(ta.id, tb.id, "{key}");
        assert!(newa ^ newb, "{key}: exactly one made it ({newa}, {newb})");
        a.cancel(&ta.id).await.unwrap();
    }
    let mut ids = std::collections::BTreeSet::new();
    for i in 0..TASKS {
        let store = if i % 2 == 0 { &a } else { &b };
        let (t, _) = step("submit", store.submit(&eval_spec(i as u64), None)).await.unwrap();
        ids.insert(t.id);
    }
    assert_eq!(ids.len(), TASKS);

    // Leasing: 4 workers on each store, until the queue is empty.
    let mut workers = tokio::task::JoinSet::new();
    for w in 0..8 {
        let store = if w % 2 == 0 { a.clone() } else { b.clone() };
        workers.spawn(async move {
            let mut got = Vec::new();
            while let Some(l) = step("lease", store.lease(&format!("w{w}"), &[], 1)).await.unwrap() {
                got.push(l.task.id);
            }
            got
        });
    }
    let mut leased: Vec<String> = Vec::new();
    while let Some(got) = workers.join_next().await {
        leased.extend(got.unwrap());
    }
    leased.sort();
    let unique: std::collections::BTreeSet<_> = leased.iter().cloned().collect();
    assert_eq!(unique.len(), leased.len(), "a task was leased twice");
    assert_eq!(unique, ids, "every task was leased");

    // Reaping: every lease lapsed (1 s leases, "now" 10 s on); four reapers
    // at once, two on each store.
    let later = now_ms() + 10_000;
    let mut reapers = tokio::task::JoinSet::new();
    for r in 0..4 {
        let store = if r % 2 == 0 { a.clone() } else { b.clone() };
        reapers.spawn(async move { step("reap", store.requeue_expired(later)).await.unwrap() });
    }
    let mut reaped: Vec<String> = Vec::new();
    while let Some(got) = reapers.join_next().await {
        reaped.extend(got.unwrap());
    }
    reaped.sort();
    let unique_reaped: std::collections::BTreeSet<_> = reaped.iter().cloned().collect();
    assert_eq!(unique_reaped.len(), reaped.len(), "a lapsed lease was reaped twice");
    assert_eq!(unique_reaped, ids, "every lapsed lease was reaped");
    for id in ids.iter().take(10) {
        let t = step("task", b.task(id)).await.unwrap();
        assert_eq!((t.state, t.attempts), (TaskState::Queued, 1), "{id}");
        let events = step("events", a.events_after(id, 0, 100)).await.unwrap();
        let states: Vec<_> = events
            .iter()
            .filter_map(|e| match &e.event {
                EventBody::State(s) => Some(*s),
                _ => None,
            })
            .collect();
        assert_eq!(
            states,
            [TaskState::Queued, TaskState::Leased, TaskState::Queued],
            "{id}"
        );
        let seqs: Vec<u64> = events.iter().map(|e| e.seq).collect();
        assert_eq!(
            seqs,
            (1..=events.len() as u64).collect::<Vec<_>>(),
            "{id}: events numbered once each"
        );
    }

    // Completion through both stores at once, with the same lease.
    let l = step("lease", a.lease("w-done", &[], 30)).await.unwrap().unwrap();
    let ok = Outcome {
        success: false,
        error: "stopped by the test".into(),
        ..Default::default()
    };
    let (ra, rb) = tokio::join!(a.complete(&l.lease_id, &ok), b.complete(&l.lease_id, &ok));
    let (ra, rb) = (ra.unwrap(), rb.unwrap());
    assert_eq!(ra, rb);
    assert_eq!(ra.state, TaskState::Failed);
    let finals = step("events", b.events_after(&l.task.id, 0, 100))
        .await
        .unwrap()
        .into_iter()
        .filter(|e| matches!(e.event, EventBody::State(TaskState::Failed)))
        .count();
    assert_eq!(finals, 1, "the completion was recorded once");
}
