//! Models in the store: model versions with checked sha256, lineage and
//! aliases; at most one model version per task; an older database's models
//! kept when ddpg_her is allowed; large weights and checkpoints in the blob
//! directory, checked when read.

use crate::common::step;
use crate::{TestDb, open, train_spec};
use switchpush_server::store::{Store, StoreError, StoreOptions, now_ms};
use switchpush_server::types::*;

on_both_stores!(
    model_versions_have_checked_sha256_lineage_and_aliases,
    a_task_stores_at_most_one_model_version,
    large_artefacts_go_to_the_blob_directory_and_are_checked_when_read,
);

async fn model_versions_have_checked_sha256_lineage_and_aliases(dir: TestDb) {
    let store = open(&dir).await;
    let new = |weights: &[u8], parent: Option<String>| NewModelVersion {
        object: "T".into(),
        object_version: 1,
        method: Method::SpMpc,
        seed: u64::MAX,
        hyperparameters_json: r#"{"lr":0.001}"#.into(),
        metrics_json: r#"{"success":0.9}"#.into(),
        parent_id: parent,
        weights: weights.to_vec(),
        expected_sha256: None,
        task_id: None,
        lease_id: None,
    };
    let a = step("insert", store.insert_model_version(&new(b"weights-a", None)))
        .await
        .unwrap();
    use sha2::Digest;
    assert_eq!(a.sha256, hex::encode(sha2::Sha256::digest(b"weights-a")));
    assert_eq!(a.seed, u64::MAX);
    assert_eq!(a.size_bytes, 9);
    let b = step(
        "insert",
        store.insert_model_version(&new(b"weights-b", Some(a.id.clone()))),
    )
    .await
    .unwrap();
    assert_eq!(b.parent_id, a.id);
    let mut bad = new(b"x", None);
    bad.expected_sha256 = Some("00".repeat(32));
    assert!(matches!(
        step("insert", store.insert_model_version(&bad)).await,
        Err(StoreError::Invalid { field: "sha256", .. })
    ));
    assert!(matches!(
        step("insert", store.insert_model_version(&new(b"y", Some("nope".into())))).await,
        Err(StoreError::NotFound { field: "parent_id", .. })
    ));
    assert_eq!(step("weights", store.model_weights(&b.id)).await.unwrap(), b"weights-b");
    let listed: Vec<String> = step("list", store.list_models(Some("T")))
        .await
        .unwrap()
        .into_iter()
        .map(|m| m.id)
        .collect();
    assert_eq!(listed, vec![b.id.clone(), a.id.clone()]);
    assert!(step("list", store.list_models(Some("L"))).await.unwrap().is_empty());
    let with = step("alias", store.set_alias(&a.id, "production")).await.unwrap();
    assert_eq!(with.aliases, vec!["production"]);
    assert_eq!(
        step("by alias", store.model_by_alias("T", "production"))
            .await
            .unwrap()
            .id,
        a.id
    );
    step("alias", store.set_alias(&b.id, "production")).await.unwrap();
    assert_eq!(
        step("by alias", store.model_by_alias("T", "production"))
            .await
            .unwrap()
            .id,
        b.id
    );
    assert!(
        step("get", store.model_version(&a.id))
            .await
            .unwrap()
            .aliases
            .is_empty()
    );
    assert!(matches!(
        step("alias", store.set_alias(&a.id, "bad alias")).await,
        Err(StoreError::Invalid { field: "alias", .. })
    ));
}

/// A training task stores one model version: its re-leased attempt's
/// upload (other weights) gets the first version back, and the database
/// refuses a second row for the task.
async fn a_task_stores_at_most_one_model_version(dir: TestDb) {
    let store = open(&dir).await;
    let (task, _) = step("submit", store.submit(&train_spec("T", 1, 9), None))
        .await
        .unwrap();
    let new = |weights: &[u8], lease_id: &str| NewModelVersion {
        object: "T".into(),
        object_version: 1,
        method: Method::SpMpc,
        seed: 9,
        hyperparameters_json: "{}".into(),
        metrics_json: "{}".into(),
        parent_id: None,
        weights: weights.to_vec(),
        expected_sha256: None,
        task_id: None,
        lease_id: Some(lease_id.to_string()),
    };
    let l1 = step("lease", store.lease("w-a", &[], 30)).await.unwrap().unwrap();
    let m1 = step("upload", store.insert_model_version(&new(b"first", &l1.lease_id)))
        .await
        .unwrap();
    assert_eq!(m1.task_id, task.id);
    step("reap", store.requeue_expired(now_ms() + 60_000)).await.unwrap();
    let stale = step("stale", store.insert_model_version(&new(b"late", &l1.lease_id))).await;
    assert!(matches!(stale, Err(StoreError::StaleLease { .. })), "{stale:?}");
    let l2 = step("lease", store.lease("w-b", &[], 30)).await.unwrap().unwrap();
    let m2 = step("upload", store.insert_model_version(&new(b"second", &l2.lease_id)))
        .await
        .unwrap();
    assert_eq!(m2.id, m1.id);
    assert_eq!(step("list", store.list_models(Some("T"))).await.unwrap().len(), 1);
    let raw = sqlx::query(
        "INSERT INTO model_versions (id, model_id, object, object_version, method, seed, hyperparameters_json, \
         metrics_json, weights, sha256, size_bytes, task_id, created_ms) SELECT 'dup', model_id, object, \
         object_version, method, seed, hyperparameters_json, metrics_json, weights, sha256, size_bytes, task_id, \
         created_ms FROM model_versions WHERE id = $1",
    )
    .bind(&m1.id)
    .execute(store.pool())
    .await;
    assert!(raw.is_err(), "a second model version of a task must be refused");
}

/// Issue 13: a database whose model tables still have the old method
/// CHECK (only sp_mpc and sp_pp) keeps every model version, alias and
/// lineage when the store widens it, and then takes ddpg_her models.
/// (SQLite only: PostgreSQL's schema has allowed ddpg_her from its first
/// version.)
#[tokio::test]
async fn an_older_database_keeps_its_models_when_ddpg_her_is_allowed() {
    use sqlx::{ConnectOptions, Connection, Executor};
    let dir = TestDb::sqlite();
    let new = |weights: &[u8], method: Method, parent: Option<String>| NewModelVersion {
        object: "T".into(),
        object_version: 1,
        method,
        seed: 7,
        hyperparameters_json: "{}".into(),
        metrics_json: "{}".into(),
        parent_id: parent,
        weights: weights.to_vec(),
        expected_sha256: None,
        task_id: None,
        lease_id: None,
    };
    let (a, b) = {
        let store = open(&dir).await;
        let a = step("insert", store.insert_model_version(&new(b"a", Method::SpMpc, None)))
            .await
            .unwrap();
        let b = step(
            "insert",
            store.insert_model_version(&new(b"b", Method::SpPp, Some(a.id.clone()))),
        )
        .await
        .unwrap();
        step("alias", store.set_alias(&b.id, "production")).await.unwrap();
        store.close().await;
        (a, b)
    };
    // Put the old CHECKs back, as a database from before this version has
    // them (the same rebuild, narrowed).
    {
        let mut conn = sqlx::sqlite::SqliteConnectOptions::new()
            .filename(dir.dir.path().join("s.db"))
            .foreign_keys(false)
            .connect()
            .await
            .unwrap();
        let schema: Vec<(String, String)> = sqlx::query_as(
            "SELECT name, sql FROM sqlite_master WHERE type = 'table' AND name IN ('models', 'model_versions')",
        )
        .fetch_all(&mut conn)
        .await
        .unwrap();
        assert_eq!(schema.len(), 2);
        let mut tx = conn.begin().await.unwrap();
        for table in ["models", "model_versions"] {
            let sql = &schema.iter().find(|(n, _)| n == table).unwrap().1;
            assert!(sql.contains("'ddpg_her'"), "{sql}");
            let old = sql
                .replacen(&format!("CREATE TABLE \"{table}\""), "CREATE TABLE old_t", 1)
                .replacen(&format!("CREATE TABLE {table}"), "CREATE TABLE old_t", 1)
                .replace(", 'ddpg_her'", "");
            tx.execute(old.as_str()).await.unwrap();
            tx.execute(format!("INSERT INTO old_t SELECT * FROM {table}").as_str())
                .await
                .unwrap();
            tx.execute(format!("DROP TABLE {table}").as_str()).await.unwrap();
            tx.execute(format!("ALTER TABLE old_t RENAME TO {table}").as_str())
                .await
                .unwrap();
        }
        tx.commit().await.unwrap();
        let e = conn
            .execute("UPDATE model_versions SET method = 'ddpg_her' WHERE id = 'none'; INSERT INTO models (id, object, method, created_ms) VALUES ('x', 'T', 'ddpg_her', 0)")
            .await;
        assert!(e.is_err(), "the old CHECK is back");
        conn.close().await.unwrap();
    }
    let store = open(&dir).await;
    assert_eq!(step("a", store.model_version(&a.id)).await.unwrap(), a);
    let b2 = step("b", store.model_version(&b.id)).await.unwrap();
    assert_eq!(
        (b2.parent_id.as_str(), b2.aliases.clone()),
        (a.id.as_str(), vec!["production".to_string()])
    );
    assert_eq!(step("weights", store.model_weights(&b.id)).await.unwrap(), b"b");
    let c = step("ddpg", store.insert_model_version(&new(b"c", Method::DdpgHer, None)))
        .await
        .unwrap();
    assert_eq!(c.method, Method::DdpgHer);
    assert_eq!(step("list", store.list_models(Some("T"))).await.unwrap().len(), 3);
    // Opening again changes nothing.
    store.close().await;
    let store = open(&dir).await;
    assert_eq!(
        step("c", store.model_version(&c.id)).await.unwrap().method,
        Method::DdpgHer
    );
}

/// With an object-store directory, weights and checkpoints above the
/// inline limit are files named by their sha256 (their rows hold no
/// bytes), read back checked against the row; smaller ones stay in the
/// row; a replaced checkpoint's file goes; a changed file is corrupt; a
/// store without the directory says it needs one.
async fn large_artefacts_go_to_the_blob_directory_and_are_checked_when_read(dir: TestDb) {
    let blob_dir = dir.dir.path().join("blobs");
    let options = StoreOptions {
        blob_dir: Some(blob_dir.clone()),
        blob_inline_max: 16,
        ..StoreOptions::default()
    };
    let store = step("open", Store::open(&dir.db, options)).await.unwrap();
    let blobs = switchpush_server::store::BlobDir::open(&blob_dir).unwrap();
    let new = |weights: &[u8]| NewModelVersion {
        object: "T".into(),
        object_version: 1,
        method: Method::SpMpc,
        seed: 1,
        hyperparameters_json: "{}".into(),
        metrics_json: "{}".into(),
        parent_id: None,
        weights: weights.to_vec(),
        expected_sha256: None,
        task_id: None,
        lease_id: None,
    };
    let row_bytes = |id: String| {
        let pool = store.pool().clone();
        async move {
            let n: i64 = sqlx::query_scalar("SELECT length(weights) FROM model_versions WHERE id = $1")
                .bind(id)
                .fetch_one(&pool)
                .await
                .unwrap();
            n
        }
    };
    let big = vec![7u8; 100];
    let m = step("insert", store.insert_model_version(&new(&big))).await.unwrap();
    assert_eq!(m.size_bytes, 100);
    assert!(blobs.path_of(&m.sha256).is_file());
    assert_eq!(row_bytes(m.id.clone()).await, 0, "the row holds no bytes");
    assert_eq!(step("weights", store.model_weights(&m.id)).await.unwrap(), big);
    let small = step("insert", store.insert_model_version(&new(b"tiny"))).await.unwrap();
    assert_eq!(row_bytes(small.id.clone()).await, 4);
    assert!(!blobs.path_of(&small.sha256).exists());
    assert_eq!(step("weights", store.model_weights(&small.id)).await.unwrap(), b"tiny");

    // Checkpoints: a file each, the replaced one removed.
    step("submit", store.submit(&train_spec("T", 1, 9), None))
        .await
        .unwrap();
    let l = step("lease", store.lease("w", &[TaskKind::Train], 30))
        .await
        .unwrap()
        .unwrap();
    let (one, two) = (vec![1u8; 64], vec![2u8; 64]);
    step("put", store.put_checkpoint(&l.lease_id, 1, &one, None))
        .await
        .unwrap();
    let one_sha = hex_sha(&one);
    assert!(blobs.path_of(&one_sha).is_file());
    step("put", store.put_checkpoint(&l.lease_id, 2, &two, None))
        .await
        .unwrap();
    assert!(
        !blobs.path_of(&one_sha).exists(),
        "the replaced checkpoint's file is removed"
    );
    let c = step("get", store.checkpoint(&l.lease_id)).await.unwrap().unwrap();
    assert_eq!((c.epoch, c.data), (2, two.clone()));

    // A changed file is never served.
    std::fs::write(blobs.path_of(&m.sha256), vec![8u8; 100]).unwrap();
    let e = step("weights", store.model_weights(&m.id)).await.unwrap_err();
    assert!(matches!(e, StoreError::Corrupt { .. }), "{e}");
    store.close().await;

    // Without the directory, the store says what it needs.
    let bare = open(&dir).await;
    let e = step("weights", bare.model_weights(&m.id))
        .await
        .unwrap_err()
        .to_string();
    assert!(e.contains("--blob-dir"), "{e}");
    assert_eq!(step("weights", bare.model_weights(&small.id)).await.unwrap(), b"tiny");
}

fn hex_sha(bytes: &[u8]) -> String {
    use sha2::Digest;
    hex::encode(sha2::Sha256::digest(bytes))
}
