//! PostgreSQL for the tests: a fresh database per test on the server `SALM_TEST_POSTGRES` names
//! (a URL whose user may create databases), so tests run in parallel without seeing each other.
//! Unset, a PostgreSQL test says it did not run and passes, unless `SALM_REQUIRE_POSTGRES=1` (as CI
//! sets it): then it fails, so a CI run never passes without PostgreSQL having been tested.

use std::io::Write;

use salm::memory::DbLocation;
use sqlx::{Connection, Executor, PgConnection};

pub struct TestDb {
    pub db: DbLocation,
    admin_url: String,
    name: String,
}

/// A new, empty database for `test`, or `None` (after saying so) when no server is configured.
pub async fn fresh(test: &str) -> Option<TestDb> {
    let admin_url = match std::env::var("SALM_TEST_POSTGRES") {
        Ok(url) if !url.is_empty() => url,
        _ if std::env::var("SALM_REQUIRE_POSTGRES").as_deref() == Ok("1") => {
            panic!("{test}: SALM_REQUIRE_POSTGRES=1 but SALM_TEST_POSTGRES names no PostgreSQL server")
        }
        _ => {
            // Straight to stderr, past the test harness's capture: a skip must show.
            let _ = writeln!(
                std::io::stderr(),
                "{test}: PostgreSQL not tested (set SALM_TEST_POSTGRES to a postgres:// URL)"
            );
            return None;
        }
    };
    let name = format!("salm_test_{}", uuid::Uuid::new_v4().simple());
    let mut admin = PgConnection::connect(&admin_url).await.expect("SALM_TEST_POSTGRES accepts a connection");
    admin.execute(format!("CREATE DATABASE {name}").as_str()).await.expect("a test database is created");
    admin.close().await.ok();
    let mut url = reqwest::Url::parse(&admin_url).expect("SALM_TEST_POSTGRES is a URL");
    url.set_path(&format!("/{name}"));
    Some(TestDb { db: DbLocation::Postgres(url.to_string()), admin_url, name })
}

impl TestDb {
    /// Drops the database (a failed test leaves its database behind, to be looked at).
    pub async fn drop(self) {
        let mut admin = PgConnection::connect(&self.admin_url).await.expect("SALM_TEST_POSTGRES connects");
        admin
            .execute(format!("DROP DATABASE IF EXISTS {} WITH (FORCE)", self.name).as_str())
            .await
            .expect("the test database is dropped");
        admin.close().await.ok();
    }
}
