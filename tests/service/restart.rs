//! Persistence across restarts: a second server on the same SQLite file.

use serde_json::Value;
use taskplace::store::sqlite::SqliteStore;
use taskplace::store::{NewJob, Store};

use crate::common::*;

/// A queued job survives a restart and runs on the next server; finished jobs are all there.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queued_and_finished_jobs_survive_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");

    // First server runs one job to its end, then stops accepting work with another one queued.
    let a = start(config(&db)).await;
    let done = submit_ok(&a.base, &small_job()).await;
    let done_events = follow(&a.base, &done).await;
    let done_before = get_job(&a.base, &done).await;
    a.server.shutdown().await.unwrap();

    let mut cfg = config(&db);
    cfg.jobs.run_jobs = false;
    let b = start(cfg).await;
    let queued = submit_ok(&b.base, &small_job()).await;
    b.server.shutdown().await.unwrap();

    // Third server: the finished job is unchanged, the queued one runs.
    let c = start(config(&db)).await;
    assert_eq!(get_job(&c.base, &done).await, done_before);
    assert_eq!(follow(&c.base, &done).await, done_events);
    let evs = follow(&c.base, &queued).await;
    let last = status_of(evs.last().unwrap()).unwrap();
    assert!(["succeeded", "failed"].contains(&last), "{evs:?}");
    let job = get_job(&c.base, &queued).await;
    assert_eq!(job["status"], last);
    // Deterministic: the same document gives the same outcome as before the restart.
    assert_eq!(job["result"], done_before["result"]);
    assert_eq!(job["error"], done_before["error"]);
    let list: Value = http()
        .get(format!("{}/v1/jobs", c.base))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["jobs"].as_array().unwrap().len(), 2);
    c.server.shutdown().await.unwrap();
}

/// The job `id` as a submission leaves it in `store`: queued.
async fn insert_queued(store: &SqliteStore, id: &str, spec: Value, k_total: u32) {
    let job = NewJob {
        id: id.into(),
        spec,
        k_total,
        created_at: taskplace::store::model::now_rfc3339(),
        owner: String::new(),
        idempotency_key: None,
    };
    let caps = taskplace::store::QueueCaps {
        total: 10,
        per_owner: 10,
    };
    assert!(matches!(
        store.insert_job(&job, caps).await.unwrap(),
        taskplace::store::Inserted::New(..)
    ));
}

/// What a crashed server leaves behind in the store at `db`: the job `id`, claimed (its first attempt)
/// with a lease of `ttl` that nobody renews.
async fn leave_claimed(db: &std::path::Path, id: &str, spec: Value, k_total: u32, ttl: std::time::Duration) {
    let store = SqliteStore::connect(&format!("sqlite://{}", db.display()))
        .await
        .unwrap();
    insert_queued(&store, id, spec, k_total).await;
    let claimed = store.claim_next("crashed-replica", ttl).await.unwrap().unwrap();
    assert_eq!(claimed.job.attempts, 1);
    store.close().await;
}

/// A job whose first holder died after opening its k values is finished by a later holder with the
/// reference the first stored, not one of its own: here a stored f1⁰ twice the one the job computes, so
/// that the result says which was used (another build or CPU would differ only in the last bits).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_later_holder_normalises_with_the_stored_reference() {
    use taskplace::domain::solve::{self, NoObserver};
    use taskplace::jobs::StoredReference;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let mut job = small_job();
    job["k"] = serde_json::json!([0.3, 0.7]);
    let spec = taskplace::domain::spec::JobSpec::from_json(&job.to_string()).unwrap();
    let mut stored = solve::prepare(&spec, &NoObserver).unwrap().reference().clone();
    stored.f1 *= 2.0;
    let want = {
        let p = solve::prepare_with(&spec, stored.clone()).unwrap();
        let per_k = (0..p.k_count()).map(|k| p.run_k(k, &NoObserver).unwrap()).collect();
        serde_json::to_value(p.finish(per_k).unwrap()).unwrap()
    };

    let store = SqliteStore::connect(&format!("sqlite://{}", db.display()))
        .await
        .unwrap();
    insert_queued(&store, "opened", job.clone(), 2).await;
    let ttl = std::time::Duration::from_secs(1);
    let lease = store.claim_next("crashed-replica", ttl).await.unwrap().unwrap().lease;
    let doc = serde_json::to_value(StoredReference::new(stored.clone())).unwrap();
    store.open_units(&lease, 2, 0, ttl, &doc).await.unwrap().unwrap();
    store.close().await;

    let s = start(config(&db)).await;
    let done = wait_finished(&s.base, "opened").await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 2, "{done}");
    assert_eq!(done["result"]["reference"]["f1"].as_f64(), Some(stored.f1));
    assert_eq!(done["result"], want, "the result of the stored reference, bit for bit");
    s.server.shutdown().await.unwrap();
}

/// A job left `running` by a process that died is queued again once its lease has expired, and finishes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn interrupted_running_job_runs_again() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    // Its lease is short, as a crashed server's would be past by the time a new one starts.
    leave_claimed(&db, "crashed-job", small_job(), 1, std::time::Duration::from_secs(1)).await;
    // An API-only instance starting on the same store leaves a running job alone: it may be running
    // in the worker instance.
    let mut api_only = config(&db);
    api_only.jobs.run_jobs = false;
    let s = start(api_only).await;
    let job = get_job(&s.base, "crashed-job").await;
    assert_eq!(
        (job["status"].as_str(), job["attempts"].as_u64()),
        (Some("running"), Some(1))
    );
    s.server.shutdown().await.unwrap();

    // A worker instance takes the job back once its lease has expired (it reaps every third of its own
    // lease TTL).
    let mut worker = config(&db);
    worker.jobs.lease_ttl = std::time::Duration::from_secs(2);
    let s = start(worker).await;
    let evs = follow(&s.base, "crashed-job").await;
    let statuses: Vec<&str> = evs.iter().filter_map(status_of).collect();
    assert_eq!(&statuses[..4], ["queued", "running", "queued", "running"], "{evs:?}");
    assert!(evs[2].data["reason"].as_str().unwrap().contains("restart"));
    let job = get_job(&s.base, "crashed-job").await;
    assert_eq!(job["attempts"], 2);
    assert!(["succeeded", "failed"].contains(&job["status"].as_str().unwrap()));
    s.server.shutdown().await.unwrap();
}

/// Needs the optimiser: a job running when the server stops goes back to the queue, runs again on the
/// next start, and its log holds each event once, in order, with every cycle's end.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn running_job_resumes_after_a_graceful_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let mut job = big_job();
    job["optimizer"] = serde_json::json!({"max_cycles": 30, "seed": 3});

    let a = start(config(&db)).await;
    let id = submit_ok(&a.base, &job).await;
    let seen = read_sse_until(events(&a.base, &id, None).await, |e| e.event == "iteration").await;
    assert_eq!(seen.last().unwrap().event, "iteration", "the job runs: {seen:?}");
    a.server.shutdown().await.unwrap();

    let b = start(config(&db)).await;
    let evs = follow(&b.base, &id).await;
    let job = get_job(&b.base, &id).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let statuses: Vec<&str> = evs.iter().filter_map(status_of).collect();
    if job["attempts"] == 2 {
        // Interrupted (the usual case): requeued by the shutdown, then run again.
        assert_eq!(
            statuses,
            ["queued", "running", "queued", "running", "succeeded"],
            "{evs:?}"
        );
    } else {
        // It had finished before the shutdown took effect.
        assert_eq!(statuses, ["queued", "running", "succeeded"], "{evs:?}");
    }
    let cycles = check_iteration_log(&evs, &job["result"]);
    assert_eq!(job["progress"]["cycles"], cycles);
    assert_eq!(evs.iter().filter(|e| e.event == "k_done").count(), 11);
    assert_eq!(job["progress"]["k_done"], 11);
    b.server.shutdown().await.unwrap();
}

/// The wall-clock limit counts from a job's first start, across attempts: a job whose first attempt
/// started longer ago than the limit fails with `timeout` as soon as it is taken back, without
/// computing again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_wall_clock_limit_counts_from_the_first_attempt() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let limit = std::time::Duration::from_secs(1);
    // Its first attempt's `running` event is recorded now.
    leave_claimed(&db, "old-job", long_running_job(), 2, limit).await;
    // Past both the crashed claim's lease and the job's limit, whatever the machine's speed.
    tokio::time::sleep(limit + std::time::Duration::from_millis(500)).await;
    let mut cfg = config(&db);
    cfg.jobs.limits.job_timeout = Some(limit);
    let s = start(cfg).await;
    let evs = follow(&s.base, "old-job").await;
    let statuses: Vec<&str> = evs.iter().filter_map(status_of).collect();
    assert_eq!(
        statuses,
        ["queued", "running", "queued", "running", "failed"],
        "{evs:?}"
    );
    assert!(
        evs.iter().all(|e| e.event == "status"),
        "the second attempt computed: {evs:?}"
    );
    let job = get_job(&s.base, "old-job").await;
    assert_eq!(job["error"]["code"], "timeout", "{job}");
    s.server.shutdown().await.unwrap();
}
