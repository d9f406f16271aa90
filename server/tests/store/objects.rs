//! Objects in the store: the built-ins present once, object versions (an
//! identical spec is not a new one), and the schema's foreign keys (with
//! SQLite's pragmas).

use crate::common::step;
use crate::{TestDb, open, train_spec};
use switchpush_core::Object;
use switchpush_server::store::{Backend, StoreError};
use switchpush_server::types::*;

on_both_stores!(
    builtins_present_once_after_reopen,
    object_versions_increase_and_identical_spec_is_not_a_new_version,
    foreign_keys_are_enforced,
);

async fn builtins_present_once_after_reopen(dir: TestDb) {
    let store = open(&dir).await;
    let names: Vec<String> = step("list", store.list_objects())
        .await
        .unwrap()
        .into_iter()
        .map(|o| o.name)
        .collect();
    assert_eq!(names, vec!["L", "T", "trapezoid", "triangle"]);
    store.close().await;
    let store = open(&dir).await;
    let objects = step("list", store.list_objects()).await.unwrap();
    assert_eq!(objects.len(), 4);
    for o in objects {
        assert!(o.builtin);
        assert_eq!(o.version, 1);
        let rebuilt = Object::from_spec(&o.spec).unwrap();
        assert_eq!(rebuilt.push_points().len(), 6);
    }
}

async fn object_versions_increase_and_identical_spec_is_not_a_new_version(dir: TestDb) {
    let store = open(&dir).await;
    let square = |side: f64| switchpush_core::ObjectSpec {
        name: "square".into(),
        polygon: vec![[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]],
        com: None,
        h: None,
        pusher_radius: None,
        push_points: None,
    };
    let v1 = step("reg", store.register_object(&square(0.1))).await.unwrap();
    assert_eq!(v1.version, 1);
    let again = step("reg", store.register_object(&square(0.1))).await.unwrap();
    assert_eq!(again.version, 1);
    let v2 = step("reg", store.register_object(&square(0.12))).await.unwrap();
    assert_eq!(v2.version, 2);
    assert_eq!(step("get", store.object("square", 0)).await.unwrap().version, 2);
    assert_eq!(step("get", store.object("square", 1)).await.unwrap().spec, square(0.1));
    match step("get", store.object("square", 9)).await {
        Err(StoreError::NotFound { field: "version", .. }) => {}
        other => panic!("expected NotFound version, got {other:?}"),
    }
    match step("get", store.object("hexagon", 0)).await {
        Err(StoreError::NotFound { field: "name", .. }) => {}
        other => panic!("expected NotFound name, got {other:?}"),
    }
    let mut builtin = Object::builtin("T").unwrap().to_spec();
    builtin.pusher_radius = Some(0.01);
    assert!(matches!(
        step("reg", store.register_object(&builtin)).await,
        Err(StoreError::Invalid { field: "name", .. })
    ));
}

async fn foreign_keys_are_enforced(dir: TestDb) {
    let store = open(&dir).await;
    if store.backend() == Backend::Sqlite {
        let fk: i64 = sqlx::query_scalar("PRAGMA foreign_keys")
            .fetch_one(store.pool())
            .await
            .unwrap();
        assert_eq!(fk, 1);
        let mode: String = sqlx::query_scalar("PRAGMA journal_mode")
            .fetch_one(store.pool())
            .await
            .unwrap();
        assert_eq!(mode.to_lowercase(), "wal");
    }
    let r = sqlx::query(
        "INSERT INTO task_events (task_id, seq, unix_ms, payload_json) VALUES ('no-such-task', 1, 0, '{}')",
    )
    .execute(store.pool())
    .await;
    assert!(r.is_err(), "an event of a missing task must be refused");
    let r = sqlx::query(
        "INSERT INTO tasks (id, kind, state, spec_json, object, object_version, created_ms, updated_ms) \
         VALUES ('t', 'train', 'queued', '{}', 'hexagon', 1, 0, 0)",
    )
    .execute(store.pool())
    .await;
    assert!(r.is_err(), "a task of a missing object version must be refused");
    assert!(matches!(
        step("submit", store.submit(&train_spec("hexagon", 1, 0), None)).await,
        Err(StoreError::NotFound { field: "object", .. })
    ));
    let e = step(
        "episode",
        store.insert_episode(
            "no-such-lease",
            &NewEpisode {
                success: true,
                metrics_json: "{}".into(),
                trajectory_json: "{}".into(),
                ..Default::default()
            },
        ),
    )
    .await;
    assert!(
        matches!(e, Err(StoreError::NotFound { field: "lease_id", .. })),
        "{e:?}"
    );
}
