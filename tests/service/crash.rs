//! Crash recovery: the real binary killed with SIGKILL in the middle of a job, restarted on the same
//! SQLite file.

use serde_json::{Value, json};

use crate::common::*;
use crate::process::{ServerProcess, clean_log, solve_in_process};

/// A killed server's job runs again once its lease expires: short, so that the test is.
const ARGS: &[&str] = &[
    "--workers",
    "2",
    "--max-running",
    "1",
    "--queue-capacity",
    "16",
    "--lease-ttl",
    "3s",
];

/// Experiment 3 over 41 values of k: several seconds of computing on two workers in the test profile
/// (about 6 s measured), so that the kill lands in the middle of it.
fn long_job() -> Value {
    let mut v = big_job();
    v["k"] = json!((0..=40).map(|i| i as f64 / 40.0).collect::<Vec<_>>());
    v["optimizer"] = json!({"max_cycles": 30, "seed": 3});
    v
}

/// Needs the optimiser: `kill -9` in the middle of a job, restart on the same store. The job runs again
/// (attempt 2) to the result an uninterrupted run gives, its event log stays gap-free with each cycle and
/// each k once and one terminal status, and a job finished before the kill is unchanged.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigkill_mid_job_then_restart_resumes_it() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db");
    let log = dir.path().join("server.log");
    let job = long_job();
    let k_total = job["k"].as_array().unwrap().len();

    // What an uninterrupted run gives, computed in this process meanwhile.
    let uninterrupted = solve_in_process(&job);
    let url = format!("sqlite://{}", db.display());

    let mut a = ServerProcess::start(&url, ARGS, &log).await;
    let done = submit_ok(&a.base, &small_job()).await;
    let done_before = wait_finished(&a.base, &done).await;
    assert_eq!(done_before["status"], "succeeded", "{done_before}");
    let done_events = follow(&a.base, &done).await;

    // The long job: kill the server once it runs and has recorded cycles and at least two finished k.
    let id = submit_ok(&a.base, &job).await;
    let mut k_done = 0;
    let seen = read_sse_until(events(&a.base, &id, None).await, |e| {
        k_done += (e.event == "k_done") as usize;
        k_done >= 2
    })
    .await;
    assert!(seen.iter().any(|e| e.event == "iteration"), "{seen:?}");
    let before_kill = get_job(&a.base, &id).await;
    assert_eq!(
        before_kill["status"], "running",
        "the job must still run when killed: {before_kill}"
    );
    a.kill9();
    drop(a);

    let b = ServerProcess::start(&url, ARGS, &log).await;
    // The job finished before the kill is unchanged, and so is its log.
    assert_eq!(get_job(&b.base, &done).await, done_before);
    assert_eq!(follow(&b.base, &done).await, done_events);

    let after = wait_finished(&b.base, &id).await;
    assert_eq!(after["status"], "succeeded", "{after}");
    assert_eq!(after["attempts"], 2, "{after}");

    // Gap-free with each k and each cycle once, starting with what was recorded before the kill.
    let evs = clean_log(&b.base, &id, k_total).await;
    assert_eq!(
        evs[..seen.len()],
        seen[..],
        "the events recorded before the kill are kept"
    );
    let statuses: Vec<&str> = evs.iter().filter_map(status_of).collect();
    assert_eq!(
        statuses,
        ["queued", "running", "queued", "running", "succeeded"],
        "{statuses:?}"
    );
    // Taken back by the new process once the killed one's lease expired.
    let requeued = evs.iter().filter(|e| e.event == "status").nth(2).unwrap();
    assert!(
        requeued.data["reason"].as_str().unwrap().contains("restart"),
        "{requeued:?}"
    );
    let cycles = check_iteration_log(&evs, &after["result"]);
    assert_eq!(after["progress"]["k_done"], k_total);
    assert_eq!(after["progress"]["cycles"], cycles);

    // The result is that of an uninterrupted run.
    let want = tokio::time::timeout(GUARD, uninterrupted).await.unwrap().unwrap();
    assert_eq!(after["result"]["per_k"], want["per_k"]);
    assert_eq!(after["result"]["best"], want["best"]);
    assert_eq!(after["result"], want);
    drop(b);
}
