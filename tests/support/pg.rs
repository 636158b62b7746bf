//! A fresh Postgres database per test, dropped afterwards. The server is `TASKPLACE_TEST_POSTGRES`
//! (default `postgres://postgres@127.0.0.1:5432`, the project machines' trust-auth server). When it does
//! not answer, the Postgres tests fail under CI (`CI=true`) and are reported as ignored, with the reason,
//! elsewhere (their binaries use a harness that can say so at run time: libtest-mimic).

use sqlx::Connection;
use sqlx::postgres::PgConnection;

pub struct PgDb {
    pub name: String,
    pub url: String,
    admin: String,
}

fn server() -> String {
    std::env::var("TASKPLACE_TEST_POSTGRES").unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432".into())
}

fn ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

/// Whether Postgres answers; why not, if it does not.
pub async fn answers() -> Result<(), String> {
    let admin = format!("{}/postgres", server());
    match PgConnection::connect(&admin).await {
        Ok(c) => {
            let _ = c.close().await;
            Ok(())
        }
        Err(e) => Err(format!("Postgres at {admin} does not answer ({e})")),
    }
}

/// Whether the Postgres tests are to be reported as ignored: Postgres does not answer, outside CI (under
/// `CI=true` they run, and fail). Says why on stderr. Not from inside a runtime.
pub fn ignored() -> bool {
    if ci() {
        return false;
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    match rt.block_on(answers()) {
        Ok(()) => false,
        Err(e) => {
            eprintln!("{e}: its tests are ignored; set CI=true to make this a failure");
            true
        }
    }
}

impl PgDb {
    /// Create `taskplace_t_<uuid>` (a test that runs has Postgres: [`ignored`] said so).
    pub async fn create() -> PgDb {
        let admin = format!("{}/postgres", server());
        let mut conn = PgConnection::connect(&admin)
            .await
            .unwrap_or_else(|e| panic!("Postgres at {admin} does not answer: {e}"));
        let name = format!("taskplace_t_{}", uuid::Uuid::new_v4().simple());
        sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
            .execute(&mut conn)
            .await
            .expect("CREATE DATABASE");
        let _ = conn.close().await;
        PgDb {
            url: format!("{}/{name}", server()),
            name,
            admin,
        }
    }
}

impl Drop for PgDb {
    fn drop(&mut self) {
        // Drop runs inside a test's runtime: drop the database from a thread with its own.
        let (admin, name) = (self.admin.clone(), self.name.clone());
        let _ = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async {
                if let Ok(mut c) = PgConnection::connect(&admin).await {
                    let sql = format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)");
                    if let Err(e) = sqlx::query(sqlx::AssertSqlSafe(sql)).execute(&mut c).await {
                        eprintln!("dropping test database {name}: {e}");
                    }
                }
            })
        })
        .join();
    }
}
