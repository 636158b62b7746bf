//! Crash recovery: the real binary killed with SIGKILL in the middle of a job, restarted on the same
//! SQLite file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::{Value, json};

use crate::common::*;

/// A `taskplace serve` child process. Dropping it kills it (SIGKILL) and reaps it, so that a failing or
/// panicking test never leaves a server behind.
struct ServerProcess {
    child: std::process::Child,
    base: String,
    log: PathBuf,
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl ServerProcess {
    /// Start `taskplace serve` on a free loopback port with the store at `db`, and wait until it is ready.
    async fn start(db: &Path, log: &Path) -> ServerProcess {
        // The port is free when asked for; another process may take it before the server binds it, in
        // which case the server exits and we try another one.
        for _ in 0..5 {
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .unwrap()
                .local_addr()
                .unwrap()
                .port();
            let out = std::fs::OpenOptions::new().create(true).append(true).open(log).unwrap();
            let child = Command::new(env!("CARGO_BIN_EXE_taskplace"))
                .args(["serve", "--addr", &format!("127.0.0.1:{port}")])
                .args(["--database-url", &format!("sqlite://{}", db.display())])
                .args(["--workers", "2", "--max-running", "1", "--queue-capacity", "16"])
                .env("TASKPLACE_LOG", "info")
                .stdin(Stdio::null())
                .stdout(out.try_clone().unwrap())
                .stderr(out)
                .spawn()
                .expect("the taskplace binary starts");
            let mut p = ServerProcess {
                child,
                base: format!("http://127.0.0.1:{port}"),
                log: log.to_path_buf(),
            };
            if p.wait_ready().await {
                return p;
            }
        }
        panic!(
            "the server did not start:\n{}",
            std::fs::read_to_string(log).unwrap_or_default()
        );
    }

    /// Poll `/readyz` until 200; false if the process exited first.
    async fn wait_ready(&mut self) -> bool {
        let c = http();
        let url = format!("{}/readyz", self.base);
        let wait = async {
            loop {
                if self.child.try_wait().unwrap().is_some() {
                    return false;
                }
                if let Ok(r) = c.get(&url).send().await
                    && r.status() == 200
                {
                    return true;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        };
        tokio::time::timeout(GUARD, wait).await.unwrap_or_else(|_| {
            panic!(
                "the server is not ready:\n{}",
                std::fs::read_to_string(&self.log).unwrap_or_default()
            )
        })
    }

    /// SIGKILL, and reap the process.
    fn kill9(&mut self) {
        self.child.kill().unwrap();
        let status = self.child.wait().unwrap();
        assert!(!status.success(), "killed, not exited: {status:?}");
    }
}

/// Poll `GET /v1/jobs/{id}` until it is finished.
async fn wait_finished(base: &str, id: &str) -> Value {
    let wait = async {
        loop {
            let job = get_job(base, id).await;
            if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap()) {
                return job;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    };
    tokio::time::timeout(GUARD, wait).await.expect("the job finishes")
}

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
    let spec = taskplace::domain::spec::JobSpec::from_json(&job.to_string()).unwrap();
    let uninterrupted = tokio::task::spawn_blocking(move || {
        serde_json::to_value(taskplace::domain::solve::solve(&spec, &taskplace::domain::solve::NoObserver).unwrap())
            .unwrap()
    });

    let mut a = ServerProcess::start(&db, &log).await;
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

    let b = ServerProcess::start(&db, &log).await;
    // The job finished before the kill is unchanged, and so is its log.
    assert_eq!(get_job(&b.base, &done).await, done_before);
    assert_eq!(follow(&b.base, &done).await, done_events);

    let evs = follow(&b.base, &id).await;
    let after = wait_finished(&b.base, &id).await;
    assert_eq!(after["status"], "succeeded", "{after}");
    assert_eq!(after["attempts"], 2, "{after}");

    // Gap-free, starting with what was recorded before the kill.
    for (i, e) in evs.iter().enumerate() {
        assert_eq!(e.id, Some(i as u64 + 1), "sequence numbers 1..N without gaps");
    }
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
    let requeued = evs.iter().filter(|e| e.event == "status").nth(2).unwrap();
    assert!(
        requeued.data["reason"].as_str().unwrap().contains("restart"),
        "{requeued:?}"
    );
    assert_eq!(
        status_of(evs.last().unwrap()),
        Some("succeeded"),
        "the terminal status is last"
    );
    let terminal = evs
        .iter()
        .filter(|e| matches!(status_of(e), Some("succeeded" | "failed" | "cancelled")))
        .count();
    assert_eq!(terminal, 1);

    // Each k finished once, each cycle recorded once.
    let mut k_seen: BTreeMap<u64, usize> = BTreeMap::new();
    for e in evs.iter().filter(|e| e.event == "k_done") {
        *k_seen.entry(e.data["k_index"].as_u64().unwrap()).or_default() += 1;
    }
    assert_eq!(k_seen.len(), k_total, "{k_seen:?}");
    assert!(k_seen.values().all(|&n| n == 1), "a k_done recorded twice: {k_seen:?}");
    assert_eq!(
        k_seen.keys().copied().collect::<Vec<_>>(),
        (0..k_total as u64).collect::<Vec<_>>()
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
