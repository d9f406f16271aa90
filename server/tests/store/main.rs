//! Unit tests of the store, each run on SQLite (`sqlite::…`) and on
//! PostgreSQL (`postgres::…`, a fresh database of the server that
//! `scripts/with-postgres` starts), one module per concern:
//!
//! - `objects`: built-ins, object versioning and foreign keys;
//! - `tasks`: leases and the reaper, exactly-once completion, cancel,
//!   idempotent submit, pagination, checkpoints and an epoch without a loss;
//! - `models`: model versions and aliases, one model version per task, an
//!   older database's models kept, large artefacts in the blob directory;
//! - `reattempts`: nothing a re-leased task does counted twice (episodes one
//!   per index, events labelled by attempt, epochs once, lapsed leases
//!   refused, an evaluation succeeding only with every episode);
//! - `two_stores`: two stores on one PostgreSQL database (two servers) never
//!   leasing or reaping a task twice.
//!
//! This file holds what they share: the test database, `open`, the
//! `on_both_stores!` macro and the task specs.

#[path = "../common/mod.rs"]
mod common;

use common::step;
use switchpush_server::store::{Database, Store, StoreOptions};
use switchpush_server::types::*;

/// A test's database: an SQLite file in a temporary folder, or a fresh
/// PostgreSQL database.
struct TestDb {
    dir: tempfile::TempDir,
    db: Database,
}

impl TestDb {
    fn sqlite() -> TestDb {
        let dir = tempfile::tempdir().unwrap();
        let db = Database::Sqlite(dir.path().join("s.db"));
        TestDb { dir, db }
    }

    async fn postgres(label: &str) -> TestDb {
        let url = step("create database", switchpush_testkit::postgres::fresh_database(label)).await;
        TestDb {
            dir: tempfile::tempdir().unwrap(),
            db: Database::Postgres(url),
        }
    }
}

async fn open(dir: &TestDb) -> Store {
    step("open", Store::open(&dir.db, StoreOptions::default()))
        .await
        .expect("open")
}

/// Each test `async fn name(db: TestDb)` runs as `sqlite::name` and
/// `postgres::name`.
macro_rules! on_both_stores {
    ($($name:ident),* $(,)?) => {
        mod sqlite {
            $(
                #[tokio::test]
                async fn $name() {
                    super::$name(super::TestDb::sqlite()).await
                }
            )*
        }
        mod postgres {
            $(
                #[tokio::test]
                async fn $name() {
                    super::$name(super::TestDb::postgres(stringify!($name)).await).await
                }
            )*
        }
    };
}

mod models;
mod objects;
mod reattempts;
mod tasks;
mod two_stores;

fn train_spec(object: &str, version: u32, seed: u64) -> TaskSpec {
    TaskSpec::Train(TrainSpec {
        object: object.into(),
        object_version: version,
        method: Method::SpMpc,
        seed,
        ..Default::default()
    })
}

fn eval_spec(seed: u64) -> TaskSpec {
    TaskSpec::Evaluate(EvaluateSpec {
        object: "T".into(),
        object_version: 1,
        selector: "greedy".into(),
        method: Method::SpMpc,
        episodes: 10,
        seed,
        ..Default::default()
    })
}
