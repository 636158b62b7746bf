//! Fair-compute figures for the service: start the real `taskplace serve` as a child process on
//! a loopback port with a temporary store and print
//!
//! 1. the latency p50/p99 of `POST /v1/evaluate` (experiment 3, N = `--evaluate-samples`) idle;
//! 2. beside a saturating job (experiment 3 with 101 k values and N = 200, computing on every
//!    worker), for several small jobs (experiment 1, one k, two tunneling cycles) one after the other: the
//!    time from submission to the job's first `iteration` event, and to `succeeded`;
//! 3. the latency of the same evaluations beside that job.
//!
//! The large job is cancelled at the end. It stops by itself and only talks to 127.0.0.1.
//!
//! ```sh
//! cargo build --release --bin taskplace --example fairness
//! cargo run --release --example fairness -- --evaluations 200 --small-jobs 10 --evaluate-samples 54
//! ```
//!
//! The server binary is `--bin PATH`, else `$TASKPLACE_BIN`, else `target/release/taskplace` of this
//! crate; `--workers` and `--max-running` are passed on (defaults otherwise: the number of cores, 2).

mod support;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use futures::StreamExt;
use serde_json::{Value, json};
use support::{ServerProcess, ms, percentile, server_bin, small_job};

#[derive(Parser)]
#[command(about = "Measure Evaluate and small-job latency of a taskplace server beside a saturating job")]
struct Args {
    /// Evaluations measured idle, and again beside the large job (one after the other).
    #[arg(long, default_value_t = 200)]
    evaluations: usize,
    /// N (`task.samples`) of the evaluated experiment 3.
    #[arg(long, default_value_t = 54)]
    evaluate_samples: u64,
    /// Small jobs submitted one after the other beside the large job.
    #[arg(long, default_value_t = 10)]
    small_jobs: usize,
    /// The taskplace binary (default: $TASKPLACE_BIN, else target/release/taskplace).
    #[arg(long)]
    bin: Option<PathBuf>,
    /// `--workers` of the server.
    #[arg(long)]
    workers: Option<usize>,
    /// `--max-running` of the server.
    #[arg(long)]
    max_running: Option<usize>,
}

fn experiment3() -> Value {
    serde_json::from_str(include_str!("experiment3.json")).expect("experiment3.json")
}

/// The large job: experiment 3 with 101 k values and N = 200.
fn large_job() -> Value {
    let mut v = experiment3();
    v["k"] = json!((0..=100).map(|i| f64::from(i) / 100.0).collect::<Vec<_>>());
    v["task"]["samples"] = json!(200);
    v
}

/// `n` evaluations one after the other; their latencies, sorted.
async fn evaluations(http: &reqwest::Client, base: &str, n: usize, samples: u64) -> Result<Vec<Duration>> {
    let mut job = experiment3();
    job["task"]["samples"] = json!(samples);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        let r = http.post(format!("{base}/v1/evaluate")).json(&job).send().await?;
        let status = r.status();
        r.bytes().await?;
        out.push(t.elapsed());
        if status != 200 {
            bail!("evaluate answered {status}");
        }
    }
    out.sort();
    Ok(out)
}

fn summary(v: &[Duration]) -> String {
    format!(
        "p50 {}, p99 {}, max {}",
        ms(percentile(v, 50.0)),
        ms(percentile(v, 99.0)),
        ms(v.last().copied().unwrap_or_default())
    )
}

async fn submit(http: &reqwest::Client, base: &str, job: &Value) -> Result<String> {
    let r = http.post(format!("{base}/v1/jobs")).json(job).send().await?;
    if r.status() != 202 {
        bail!("submission answered {}", r.status());
    }
    let v: Value = r.json().await?;
    Ok(v["id"].as_str().context("a job id")?.to_string())
}

/// Follow a job's events: the time of its first `iteration` event and of its terminal status (from
/// `since`), and that status.
async fn follow(http: &reqwest::Client, base: &str, id: &str, since: Instant) -> Result<(Duration, Duration, String)> {
    let r = http.get(format!("{base}/v1/jobs/{id}/events")).send().await?;
    let mut stream = r.bytes_stream();
    let (mut buf, mut first) = (String::new(), None);
    while let Some(chunk) = stream.next().await {
        buf.push_str(&String::from_utf8_lossy(&chunk?));
        while let Some(end) = buf.find("\n\n") {
            let block: String = buf.drain(..end + 2).collect();
            let field = |name: &str| {
                block
                    .lines()
                    .find_map(|l| l.strip_prefix(name))
                    .map(|v| v.trim().to_string())
            };
            match field("event:").as_deref() {
                Some("iteration") => {
                    first.get_or_insert_with(|| since.elapsed());
                }
                Some("status") => {
                    let data: Value = serde_json::from_str(&field("data:").unwrap_or_default())?;
                    let status = data["status"].as_str().unwrap_or("?").to_string();
                    if !matches!(status.as_str(), "queued" | "running") {
                        let first = first.context("a cycle before the end")?;
                        return Ok((first, since.elapsed(), status));
                    }
                }
                _ => {}
            }
        }
    }
    bail!("the event stream of {id} ended without a terminal status")
}

#[tokio::main]
async fn main() -> Result<()> {
    let args = Args::parse();
    anyhow::ensure!(
        args.evaluations > 0 && args.small_jobs > 0,
        "--evaluations and --small-jobs must be positive"
    );
    let bin = server_bin(args.bin.clone())?;
    let mut serve_args = Vec::new();
    for (flag, value) in [("--workers", args.workers), ("--max-running", args.max_running)] {
        if let Some(n) = value {
            serve_args.extend([flag.to_string(), n.to_string()]);
        }
    }
    let server = ServerProcess::start(&bin, &serve_args).await?;
    let base = server.base.clone();
    let http = reqwest::Client::new();
    println!(
        "server {} on {base}: workers {}, max running {}",
        bin.display(),
        args.workers.map_or("default".into(), |n| n.to_string()),
        args.max_running.map_or("default".into(), |n| n.to_string()),
    );

    let n = args.evaluate_samples;
    evaluations(&http, &base, 5, n).await?; // warm-up
    let idle = evaluations(&http, &base, args.evaluations, n).await?;
    println!(
        "evaluate N = {n}, idle         {} ({} calls)",
        summary(&idle),
        idle.len()
    );

    // The large job, until its k values compute.
    let large = submit(&http, &base, &large_job()).await?;
    let started = Instant::now();
    loop {
        let v: Value = http.get(format!("{base}/v1/jobs/{large}")).send().await?.json().await?;
        if v["progress"]["cycles"].as_u64().unwrap_or(0) > 0 {
            break;
        }
        if started.elapsed() > Duration::from_secs(120) {
            bail!("the large job did not start computing: {v}");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let (mut firsts, mut ends) = (Vec::new(), Vec::new());
    for _ in 0..args.small_jobs {
        let t = Instant::now();
        let id = submit(&http, &base, &small_job()).await?;
        let (first, end, status) = follow(&http, &base, &id, t).await?;
        if status != "succeeded" {
            bail!("small job {id} ended {status}");
        }
        firsts.push(first);
        ends.push(end);
    }
    firsts.sort();
    ends.sort();
    println!(
        "small job beside the large   first event {}; succeeded {} ({} jobs)",
        summary(&firsts),
        summary(&ends),
        firsts.len()
    );
    let busy = evaluations(&http, &base, args.evaluations, n).await?;
    println!(
        "evaluate N = {n}, beside it    {} ({} calls)",
        summary(&busy),
        busy.len()
    );
    let v: Value = http.get(format!("{base}/v1/jobs/{large}")).send().await?.json().await?;
    println!(
        "the large job meanwhile      {} with {}/{} k done after {:.1} s",
        v["status"].as_str().unwrap_or("?"),
        v["progress"]["k_done"],
        v["progress"]["k_total"],
        started.elapsed().as_secs_f64()
    );
    http.delete(format!("{base}/v1/jobs/{large}")).send().await?;
    drop(server);
    Ok(())
}
