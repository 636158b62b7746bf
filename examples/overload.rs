//! Overload figures for the service: start the real `taskplace serve` as a child process on a loopback
//! port with a temporary store, submit a small job (experiment 1 with one k and two tunneling cycles)
//! from C concurrent clients for N seconds (each client sends its next request when the previous one is
//! answered), then wait for every accepted job to finish, and print:
//! submissions/s, accepted (202), rejected (429), other statuses, latency p50/p99 of `POST /v1/jobs`,
//! the server's peak RSS (VmHWM) and RSS at the end (VmRSS, from /proc/PID/status), and whether every
//! accepted job succeeded. It stops by itself and only talks to 127.0.0.1.
//!
//! ```sh
//! cargo build --release --bin taskplace --example overload
//! cargo run --release --example overload -- --seconds 10 --concurrency 32
//! ```
//!
//! The server binary is `--bin PATH`, else `$TASKPLACE_BIN`, else `target/release/taskplace` of this
//! crate. `--queue-capacity`, `--max-running` and `--workers` are passed on to `taskplace serve` (its
//! defaults otherwise: 64, 2, the number of cores). Exits 1 if a job did not succeed or a 5xx was seen.

mod support;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use clap::Parser;
use serde_json::Value;
use support::{ServerProcess, ms, percentile, server_bin, small_job};

#[derive(Parser)]
#[command(about = "Drive a taskplace server past its queue capacity and report what it did")]
struct Args {
    /// How long to submit, in seconds.
    #[arg(long, default_value_t = 10)]
    seconds: u64,
    /// Concurrent clients.
    #[arg(long, default_value_t = 32)]
    concurrency: usize,
    /// The taskplace binary (default: $TASKPLACE_BIN, else target/release/taskplace).
    #[arg(long)]
    bin: Option<PathBuf>,
    /// `--queue-capacity` of the server.
    #[arg(long)]
    queue_capacity: Option<u64>,
    /// `--max-running` of the server.
    #[arg(long)]
    max_running: Option<usize>,
    /// `--workers` of the server.
    #[arg(long)]
    workers: Option<usize>,
}

/// One answer to `POST /v1/jobs`.
struct Answer {
    status: Option<u16>,
    latency: Duration,
    id: Option<String>,
}

/// A field of /proc/PID/status in kB.
fn proc_status_kb(pid: u32, field: &str) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

fn metric(text: &str, name: &str) -> Option<f64> {
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
        .and_then(|v| v.trim().parse().ok())
}

#[tokio::main]
async fn main() -> Result<()> {
    let args = Args::parse();
    anyhow::ensure!(
        args.concurrency > 0 && args.seconds > 0,
        "--seconds and --concurrency must be positive"
    );
    let bin = server_bin(args.bin.clone())?;

    // The server, on a free loopback port with a temporary store.
    let mut serve_args = Vec::new();
    for (flag, value) in [
        ("--queue-capacity", args.queue_capacity.map(|n| n.to_string())),
        ("--max-running", args.max_running.map(|n| n.to_string())),
        ("--workers", args.workers.map(|n| n.to_string())),
    ] {
        if let Some(v) = value {
            serve_args.extend([flag.to_string(), v]);
        }
    }
    let server = ServerProcess::start(&bin, &serve_args).await?;
    let pid = server.pid();
    let base = server.base.clone();
    let http = reqwest::Client::new();
    let metrics_text = |http: reqwest::Client| {
        let url = format!("{base}/metrics");
        async move { http.get(url).send().await.ok()?.text().await.ok() }
    };
    let capacity = metrics_text(http.clone())
        .await
        .and_then(|t| metric(&t, "taskplace_queue_capacity"));
    println!(
        "server {} (pid {pid}) on {base}: queue capacity {}, max running {}, workers {}",
        bin.display(),
        args.queue_capacity.map_or_else(
            || capacity.map_or("default".into(), |c| c.to_string()),
            |c| c.to_string()
        ),
        args.max_running.map_or("default".into(), |n| n.to_string()),
        args.workers.map_or("default".into(), |n| n.to_string()),
    );
    println!(
        "driving {} concurrent clients for {} s with a small job …",
        args.concurrency, args.seconds
    );

    // Watch the queue depth while the load runs.
    let stop = tokio_util::sync::CancellationToken::new();
    let peak_queue = {
        let (http, stop) = (http.clone(), stop.clone());
        let url = format!("{base}/metrics");
        tokio::spawn(async move {
            let mut peak = 0f64;
            while !stop.is_cancelled() {
                if let Ok(r) = http.get(&url).send().await
                    && let Ok(t) = r.text().await
                    && let Some(d) = metric(&t, "taskplace_queue_depth")
                {
                    peak = peak.max(d);
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            peak
        })
    };

    let job = Arc::new(small_job());
    let started = Instant::now();
    let deadline = started + Duration::from_secs(args.seconds);
    let answers = Arc::new(Mutex::new(Vec::new()));
    let clients: Vec<_> = (0..args.concurrency)
        .map(|_| {
            let (job, answers) = (job.clone(), answers.clone());
            let url = format!("{base}/v1/jobs");
            tokio::spawn(async move {
                let http = reqwest::Client::new();
                let mut mine = Vec::new();
                while Instant::now() < deadline {
                    let t = Instant::now();
                    let r = http.post(&url).json(&*job).send().await;
                    let (status, id) = match r {
                        Ok(r) => {
                            let status = r.status().as_u16();
                            let body: Value = r.json().await.unwrap_or(Value::Null);
                            (Some(status), body["id"].as_str().map(str::to_string))
                        }
                        Err(_) => (None, None),
                    };
                    mine.push(Answer {
                        status,
                        latency: t.elapsed(),
                        id,
                    });
                }
                answers.lock().unwrap().extend(mine);
            })
        })
        .collect();
    for c in clients {
        c.await?;
    }
    let elapsed = started.elapsed();
    let rss_after_load = proc_status_kb(pid, "VmRSS");
    stop.cancel();
    let peak_queue = peak_queue.await?;
    let answers = std::mem::take(&mut *answers.lock().unwrap());

    // Wait for every accepted job (they run in submission order).
    let accepted: Vec<&str> = answers
        .iter()
        .filter(|a| a.status == Some(202))
        .filter_map(|a| a.id.as_deref())
        .collect();
    let drain = Instant::now();
    let mut finals: BTreeMap<String, usize> = BTreeMap::new();
    for id in &accepted {
        loop {
            let r = http.get(format!("{base}/v1/jobs/{id}")).send().await?;
            let v: Value = r.json().await?;
            let s = v["status"].as_str().unwrap_or("?").to_string();
            if s != "queued" && s != "running" {
                *finals.entry(s).or_default() += 1;
                break;
            }
            if drain.elapsed() > Duration::from_secs(600) {
                bail!("accepted jobs still unfinished after 600 s");
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
    let drained = drain.elapsed();
    let ready_after = http.get(format!("{base}/readyz")).send().await?.status().as_u16();
    let hwm = proc_status_kb(pid, "VmHWM");
    let rss_end = proc_status_kb(pid, "VmRSS");

    // The figures.
    let mut by_status: BTreeMap<String, usize> = BTreeMap::new();
    for a in &answers {
        *by_status
            .entry(a.status.map_or("transport error".into(), |s| s.to_string()))
            .or_default() += 1;
    }
    let n = answers.len();
    let rejected = by_status.get("429").copied().unwrap_or(0);
    let other: Vec<String> = by_status
        .iter()
        .filter(|(s, _)| s.as_str() != "202" && s.as_str() != "429")
        .map(|(s, c)| format!("{s}: {c}"))
        .collect();
    let mut all: Vec<Duration> = answers.iter().map(|a| a.latency).collect();
    all.sort();
    let lat = |code: u16| {
        let mut v: Vec<Duration> = answers
            .iter()
            .filter(|a| a.status == Some(code))
            .map(|a| a.latency)
            .collect();
        v.sort();
        format!("p50 {}, p99 {}", ms(percentile(&v, 50.0)), ms(percentile(&v, 99.0)))
    };
    let kb = |v: Option<u64>| v.map_or("n/a".into(), |k| format!("{:.1} MiB", k as f64 / 1024.0));
    let succeeded = finals.get("succeeded").copied().unwrap_or(0);
    let all_ok = succeeded == accepted.len();
    println!(
        "submissions        {n} in {:.2} s = {:.0}/s",
        elapsed.as_secs_f64(),
        n as f64 / elapsed.as_secs_f64()
    );
    println!("accepted (202)     {}", accepted.len());
    println!("rejected (429)     {rejected}");
    println!(
        "other statuses     {}",
        if other.is_empty() {
            "none".into()
        } else {
            other.join(", ")
        }
    );
    println!(
        "POST latency       p50 {}, p99 {}, max {} (202: {}; 429: {})",
        ms(percentile(&all, 50.0)),
        ms(percentile(&all, 99.0)),
        ms(all.last().copied().unwrap_or_default()),
        lat(202),
        lat(429)
    );
    println!("peak queue depth   {peak_queue} (sampled every 50 ms)");
    println!(
        "server RSS         peak (VmHWM) {}, after the load {}, at the end {}",
        kb(hwm),
        kb(rss_after_load),
        kb(rss_end)
    );
    println!(
        "accepted jobs      {} ({:?}) after draining for {:.2} s; /readyz {ready_after}",
        if all_ok { "all succeeded" } else { "NOT all succeeded" },
        finals,
        drained.as_secs_f64()
    );
    drop(server);
    let five_xx = by_status.keys().any(|s| s.starts_with('5'));
    if !all_ok || five_xx || ready_after != 200 {
        std::process::exit(1);
    }
    Ok(())
}
