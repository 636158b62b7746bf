//! A fresh Postgres database per test, dropped afterwards. The server is `TASKPLACE_TEST_POSTGRES`
//! (default `postgres://postgres@127.0.0.1:5432`, the project machines' trust-auth server). When it does
//! not answer, the Postgres tests fail under CI (`CI=true`) and are skipped, with the reason, elsewhere.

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

impl PgDb {
    /// Create `taskplace_t_<uuid>`; `None` (after printing why) when Postgres is unreachable outside CI.
    pub async fn create() -> Option<PgDb> {
        let admin = format!("{}/postgres", server());
        let mut conn = match PgConnection::connect(&admin).await {
            Ok(c) => c,
            Err(e) if std::env::var("CI").is_ok_and(|v| v == "true") => {
                panic!("CI=true and Postgres at {admin} does not answer: {e}")
            }
            Err(e) => {
                eprintln!("SKIPPED: Postgres at {admin} does not answer ({e}); set CI=true to make this a failure");
                return None;
            }
        };
        let name = format!("taskplace_t_{}", uuid::Uuid::new_v4().simple());
        sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
            .execute(&mut conn)
            .await
            .expect("CREATE DATABASE");
        let _ = conn.close().await;
        Some(PgDb {
            url: format!("{}/{name}", server()),
            name,
            admin,
        })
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
