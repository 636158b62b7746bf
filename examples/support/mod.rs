//! What the examples that drive a real server share: starting `taskplace serve` as a child on a loopback
//! port with a temporary store (or a given database), the small job, latency percentiles, and a fresh
//! Postgres database (the tests' own helper, `tests/support/pg.rs`).

#![allow(dead_code)] // each example uses its part

#[path = "../../tests/support/pg.rs"]
pub mod pg;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

/// The server binary: `bin`, else `$TASKPLACE_BIN`, else `target/release/taskplace` of this crate.
pub fn server_bin(bin: Option<PathBuf>) -> Result<PathBuf> {
    let bin = bin
        .or_else(|| std::env::var_os("TASKPLACE_BIN").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/release/taskplace"));
    if !bin.exists() {
        bail!(
            "{} does not exist: build it with `cargo build --release --bin taskplace`, or pass --bin",
            bin.display()
        );
    }
    Ok(bin)
}

/// A `taskplace serve` child. Dropping it kills it, whatever happened.
pub struct ServerProcess {
    pub child: std::process::Child,
    pub base: String,
    /// Holds the store and the log until the server is gone.
    _dir: tempfile::TempDir,
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl ServerProcess {
    /// Start `bin serve` with `args` on a free loopback port and a temporary store; wait until ready.
    pub async fn start(bin: &Path, args: &[String]) -> Result<ServerProcess> {
        Self::start_on(bin, None, args).await
    }

    /// Start `bin serve` with `args` on a free loopback port and the store `database_url` (a temporary
    /// SQLite file when `None`); wait until ready.
    pub async fn start_on(bin: &Path, database_url: Option<&str>, args: &[String]) -> Result<ServerProcess> {
        let dir = tempfile::tempdir()?;
        let log_path = dir.path().join("server.log");
        let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
        let base = format!("http://127.0.0.1:{port}");
        let log = std::fs::File::create(&log_path)?;
        let child = Command::new(bin)
            .args(["serve", "--addr", &format!("127.0.0.1:{port}")])
            .args([
                "--database-url",
                &database_url.map_or_else(
                    || format!("sqlite://{}", dir.path().join("db").display()),
                    str::to_string,
                ),
            ])
            .args(args)
            .env("TASKPLACE_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {}", bin.display()))?;
        let mut server = ServerProcess { child, base, _dir: dir };
        let http = reqwest::Client::new();
        let ready = Instant::now();
        loop {
            if let Some(status) = server.child.try_wait()? {
                bail!("the server exited ({status}):\n{}", std::fs::read_to_string(&log_path)?);
            }
            if let Ok(r) = http.get(format!("{}/readyz", server.base)).send().await
                && r.status() == 200
            {
                return Ok(server);
            }
            if ready.elapsed() > Duration::from_secs(60) {
                server.child.kill().ok();
                bail!(
                    "the server is not ready after 60 s:\n{}",
                    std::fs::read_to_string(&log_path)?
                );
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The CPU time the server has used so far, user and system (utime + stime of /proc/PID/stat).
    pub fn cpu_seconds(&self) -> Result<f64> {
        stat_seconds(&format!("/proc/{}/stat", self.pid()), 11)
    }
}

/// The CPU time of this process's children that have ended and been waited for, user and system
/// (cutime + cstime of /proc/self/stat).
pub fn children_cpu_seconds() -> Result<f64> {
    stat_seconds("/proc/self/stat", 13)
}

/// The sum of the two clock-tick fields of a /proc stat file at `first` and `first + 1` (counted after the
/// command name), in seconds: ticks are 1/100 s, Linux's USER_HZ on every architecture it exports to
/// user space.
fn stat_seconds(path: &str, first: usize) -> Result<f64> {
    let stat = std::fs::read_to_string(path)?;
    // The fields after the command name, which is in parentheses and may hold spaces: state is field 3
    // of the whole line, utime and stime fields 14 and 15, cutime and cstime 16 and 17.
    let rest = stat.rsplit_once(')').context("a /proc stat file has a command name")?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks =
        |i: usize| -> Result<f64> { Ok(fields.get(i).context("a field of a /proc stat file")?.parse::<f64>()?) };
    Ok((ticks(first)? + ticks(first + 1)?) / 100.0)
}

/// Experiment 1 with one k and two tunneling cycles: a job of a moment.
pub fn small_job() -> Value {
    let mut v: Value = serde_json::from_str(include_str!("../experiment1.json")).expect("experiment1.json");
    v["k"] = json!([0.5]);
    v["optimizer"] = json!({"max_cycles": 2, "seed": 7});
    v
}

/// Submit a job; its id (the submission must be accepted).
pub async fn submit(http: &reqwest::Client, base: &str, job: &Value) -> Result<String> {
    let r = http.post(format!("{base}/v1/jobs")).json(job).send().await?;
    let status = r.status();
    let v: Value = r.json().await?;
    anyhow::ensure!(status == 202, "submission answered {status}: {v}");
    Ok(v["id"].as_str().context("a job id")?.to_string())
}

/// The p-th percentile (nearest rank) of sorted durations.
pub fn percentile(sorted: &[Duration], p: f64) -> Duration {
    if sorted.is_empty() {
        return Duration::ZERO;
    }
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

pub fn ms(d: Duration) -> String {
    format!("{:.2} ms", d.as_secs_f64() * 1e3)
}
