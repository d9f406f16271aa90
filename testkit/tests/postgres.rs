//! `fresh_database` against the server SWITCHPUSH_TEST_POSTGRES_URL names
//! (run through `scripts/with-postgres`; without a server it fails saying
//! so, like every PostgreSQL test).

use sqlx::Connection;
use sqlx::postgres::PgConnection;
use switchpush_testkit::postgres::{configured, fresh_database};

#[tokio::test]
async fn fresh_databases_are_distinct_empty_and_usable() {
    let a = fresh_database("testkit fresh-database").await;
    let b = fresh_database("testkit fresh-database").await;
    assert!(configured());
    assert_ne!(a, b);

    let mut names = Vec::new();
    for url in [&a, &b] {
        let mut conn = PgConnection::connect(url)
            .await
            .unwrap_or_else(|e| panic!("{url}: {e}"));
        let name: String = sqlx::query_scalar("SELECT current_database()")
            .fetch_one(&mut conn)
            .await
            .unwrap();
        assert!(name.starts_with("sp_testkit_fresh_database_"), "{name}");
        assert!(url.ends_with(&format!("/{name}")), "{url} is not the database {name}");
        let (tables, collation): (i64, String) = sqlx::query_as(
            "SELECT (SELECT count(*) FROM pg_tables WHERE schemaname = 'public'), \
             (SELECT datcollate::text FROM pg_database WHERE datname = current_database())",
        )
        .fetch_one(&mut conn)
        .await
        .unwrap();
        assert_eq!(tables, 0, "{name} is not empty");
        assert_eq!(collation, "C");
        sqlx::raw_sql("CREATE TABLE t (id BIGINT PRIMARY KEY, v TEXT NOT NULL)")
            .execute(&mut conn)
            .await
            .unwrap_or_else(|e| panic!("CREATE TABLE in {name}: {e}"));
        sqlx::raw_sql("INSERT INTO t VALUES (1, 'a')")
            .execute(&mut conn)
            .await
            .unwrap();
        conn.close().await.unwrap();
        names.push(name);
    }
    assert_ne!(names[0], names[1]);
}
