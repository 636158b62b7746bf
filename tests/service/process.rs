//! `taskplace serve` as a child process (for kill -9, SIGSTOP, several replicas), and the checks of a
//! job's log that every such test makes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::*;

/// A `taskplace serve` child process. Dropping it kills it (SIGKILL) and reaps it, so that a failing or
/// panicking test never leaves a server behind.
pub struct ServerProcess {
    child: std::process::Child,
    pub base: String,
    log: PathBuf,
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl ServerProcess {
    /// Start `taskplace serve --database-url URL ARGS…` on a free loopback port, appending its output to
    /// `log`, and wait until it is ready.
    pub async fn start(database_url: &str, args: &[&str], log: &Path) -> ServerProcess {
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
                .args(["--database-url", database_url])
                .args(args)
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
    pub fn kill9(&mut self) {
        self.child.kill().unwrap();
        let status = self.child.wait().unwrap();
        assert!(!status.success(), "killed, not exited: {status:?}");
    }

    /// Send a signal by name (`STOP`, `CONT`) with kill(1).
    // Used by the replica tests (tests/replicas/), which include this file.
    #[allow(dead_code)]
    pub fn signal(&self, name: &str) {
        let ok = Command::new("kill")
            .args([format!("-{name}"), self.child.id().to_string()])
            .status()
            .expect("kill(1) runs")
            .success();
        assert!(ok, "kill -{name} failed");
    }
}

/// The job log of a finished job, read from `base`, checked: sequence numbers 1..N without gaps, one
/// terminal status and it is last, each of the `k_total` k values finished exactly once, each tunneling
/// cycle recorded once. Returns the events.
pub async fn clean_log(base: &str, id: &str, k_total: usize) -> Vec<Sse> {
    let evs = follow(base, id).await;
    for (i, e) in evs.iter().enumerate() {
        assert_eq!(e.id, Some(i as u64 + 1), "sequence numbers 1..N without gaps: {id}");
    }
    let terminal = evs
        .iter()
        .filter(|e| matches!(status_of(e), Some("succeeded" | "failed" | "cancelled")))
        .count();
    assert_eq!(terminal, 1, "one terminal status: {id}");
    assert!(
        matches!(
            status_of(evs.last().unwrap()),
            Some("succeeded" | "failed" | "cancelled")
        ),
        "the terminal status is last: {id}"
    );
    let mut k_seen: BTreeMap<u64, usize> = BTreeMap::new();
    for e in evs.iter().filter(|e| e.event == "k_done") {
        *k_seen.entry(e.data["k_index"].as_u64().unwrap()).or_default() += 1;
    }
    assert!(k_seen.values().all(|&n| n == 1), "a k_done recorded twice: {k_seen:?}");
    assert_eq!(
        k_seen.keys().copied().collect::<Vec<_>>(),
        (0..k_total as u64).collect::<Vec<_>>(),
        "each k once: {id}"
    );
    // Each k's iteration events once and in its search's order: `step` rises (see check_iteration_log).
    let mut last_step: BTreeMap<u64, u64> = BTreeMap::new();
    for e in evs.iter().filter(|e| e.event == "iteration") {
        let (k, step) = (e.data["k_index"].as_u64().unwrap(), e.data["step"].as_u64().unwrap());
        let before = last_step.insert(k, step);
        assert!(
            before.is_none_or(|s| step > s),
            "an iteration recorded twice or out of order: {e:?}"
        );
    }
    evs
}

/// The result of the in-process `solve` of a job document, computed on a blocking thread.
pub fn solve_in_process(job: &serde_json::Value) -> tokio::task::JoinHandle<serde_json::Value> {
    let spec = taskplace::domain::spec::JobSpec::from_json(&job.to_string()).unwrap();
    tokio::task::spawn_blocking(move || {
        serde_json::to_value(taskplace::domain::solve::solve(&spec, &taskplace::domain::solve::NoObserver).unwrap())
            .unwrap()
    })
}
