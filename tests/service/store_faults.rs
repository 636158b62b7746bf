//! A store that fails: a locked database, a deleted file, a read-only file. Requests that need the store
//! get 503 with the reason, the server stays up, running jobs keep their outcome until it can be
//! recorded, and everything recovers when the store does.

use std::sync::atomic::Ordering;
use std::time::Duration;

use serde_json::Value;
use sqlx::Connection;
use sqlx::sqlite::SqliteConnection;
use taskplace::jobs::KHold;

use crate::common::*;

async fn expect_503(r: reqwest::Response, reason: &str) {
    assert_eq!(r.status(), 503);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["error"]["code"], "unavailable", "{v}");
    let m = v["error"]["message"].as_str().unwrap();
    assert!(m.contains(reason), "{m}");
}

/// Needs the optimiser: while another process holds the database's write lock, submissions get 503
/// and a running job cannot record its progress; once the lock goes, both recover, and the job's result
/// and event log are those of an undisturbed run.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_locked_database_answers_503_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let mut c = config(&db);
    c.store.busy_timeout = Duration::from_millis(200);
    // The job's only k, once computed, waits to end until the lock is taken: it is still running then
    // however fast the machine (the reference job below is held too, and released at once).
    let hold = KHold::until_stopped(0);
    let release = hold.release.clone();
    c.jobs.hold_k_end = Some(hold);
    let s = start(c).await;
    let mut job = big_job();
    job["k"] = serde_json::json!([0.5]);
    job["optimizer"] = serde_json::json!({"max_cycles": 12, "patience": 12, "seed": 4});
    release.store(true, Ordering::Relaxed);
    let reference = submit_ok(&s.base, &job).await;
    let reference = wait_finished(&s.base, &reference).await;
    assert_eq!(reference["status"], "succeeded");
    release.store(false, Ordering::Relaxed);

    let id = submit_ok(&s.base, &job).await;
    // Wait until it runs (its k is held), then take the write lock as another process would.
    let deadline = tokio::time::Instant::now() + GUARD;
    loop {
        let v = get_job(&s.base, &id).await;
        if v["status"] == "running" {
            break;
        }
        assert_eq!(v["status"], "queued", "{v}");
        assert!(tokio::time::Instant::now() < deadline);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let mut other = SqliteConnection::connect(&format!("sqlite://{}", db.display()))
        .await
        .unwrap();
    sqlx::query("BEGIN EXCLUSIVE").execute(&mut other).await.unwrap();
    release.store(true, Ordering::Relaxed);

    expect_503(submit(&s.base, &small_job()).await, "locked").await;
    // Reads do not need the lock (WAL): the server still answers them.
    assert_eq!(get_job(&s.base, &id).await["id"], id.as_str());
    assert_eq!(
        http().get(format!("{}/healthz", s.base)).send().await.unwrap().status(),
        200
    );
    // Let the job run into the lock for a while: it cannot record progress nor finish.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(
        get_job(&s.base, &id).await["status"],
        "running",
        "the job cannot finish while locked"
    );
    let metrics = metrics_text(&s.base).await;
    let failed_writes: f64 = metrics
        .lines()
        .filter(|l| l.starts_with("taskplace_store_errors_total"))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum();
    assert!(failed_writes > 0.0, "{metrics}");
    sqlx::query("COMMIT").execute(&mut other).await.unwrap();
    other.close().await.unwrap();

    let done = wait_finished(&s.base, &id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["result"]["per_k"], reference["result"]["per_k"]);
    assert_eq!(done["result"]["best"], reference["result"]["best"]);
    // The log is gap-free and ends once.
    let evs = follow(&s.base, &id).await;
    let seqs: Vec<u64> = evs.iter().map(|e| e.id.unwrap()).collect();
    assert_eq!(seqs, (1..=seqs.len() as u64).collect::<Vec<_>>());
    assert_eq!(evs.iter().filter(|e| e.event == "k_done").count(), 1);
    assert_eq!(evs.iter().filter(|e| status_of(e) == Some("succeeded")).count(), 1);
    assert_eq!(submit(&s.base, &small_job()).await.status(), 202);
}

/// A deleted database file is not silently replaced by writes to its ghost: 503 until it is restored,
/// then the restored jobs are served again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_deleted_database_file_answers_503_until_restored() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let mut c = config(&db);
    c.jobs.run_jobs = false;
    let s = start(c).await;
    let id = submit_ok(&s.base, &small_job()).await;
    // A subscriber follows the queued job throughout.
    let subscriber = tokio::spawn(follow_owned(s.base.clone(), id.clone()));
    // The operator's backup, then the accident.
    let backup = dir.path().join("backup.db");
    let mut conn = SqliteConnection::connect(&format!("sqlite://{}", db.display()))
        .await
        .unwrap();
    sqlx::query(sqlx::AssertSqlSafe(format!("VACUUM INTO '{}'", backup.display())))
        .execute(&mut conn)
        .await
        .unwrap();
    conn.close().await.unwrap();
    std::fs::remove_file(&db).unwrap();

    expect_503(submit(&s.base, &small_job()).await, "deleted").await;
    expect_503(
        http().get(format!("{}/readyz", s.base)).send().await.unwrap(),
        "deleted",
    )
    .await;
    expect_503(
        http().get(format!("{}/v1/jobs/{id}", s.base)).send().await.unwrap(),
        "deleted",
    )
    .await;
    assert_eq!(
        http().get(format!("{}/healthz", s.base)).send().await.unwrap().status(),
        200
    );
    // Longer than the 2 s after which an idle stream reads the store again: the subscriber's read fails
    // meanwhile, and its stream waits for the store rather than ending.
    tokio::time::sleep(Duration::from_millis(2500)).await;

    std::fs::rename(&backup, &db).unwrap();
    assert_eq!(
        http().get(format!("{}/readyz", s.base)).send().await.unwrap().status(),
        200
    );
    assert_eq!(get_job(&s.base, &id).await["status"], "queued");
    let second = submit_ok(&s.base, &small_job()).await;
    assert_eq!(get_job(&s.base, &second).await["status"], "queued");
    // The subscriber's stream goes on to the job's end.
    let r = http().delete(format!("{}/v1/jobs/{id}", s.base)).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let evs = tokio::time::timeout(GUARD, subscriber).await.unwrap().unwrap();
    let statuses: Vec<_> = evs.iter().map(|e| (e.event.as_str(), status_of(e))).collect();
    assert_eq!(
        statuses,
        [("status", Some("queued")), ("status", Some("cancelled"))],
        "{evs:?}"
    );
}

async fn follow_owned(base: String, id: String) -> Vec<Sse> {
    follow(&base, &id).await
}

/// A read-only database file: 503 naming it, until it is writable again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_read_only_database_file_answers_503_until_writable() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let mut c = config(&db);
    c.jobs.run_jobs = false;
    let s = start(c).await;
    submit_ok(&s.base, &small_job()).await;
    std::fs::set_permissions(&db, std::fs::Permissions::from_mode(0o444)).unwrap();
    expect_503(submit(&s.base, &small_job()).await, "read-only").await;
    expect_503(
        http().get(format!("{}/readyz", s.base)).send().await.unwrap(),
        "read-only",
    )
    .await;
    std::fs::set_permissions(&db, std::fs::Permissions::from_mode(0o644)).unwrap();
    submit_ok(&s.base, &small_job()).await;
}
