//! What the queue costs per job: real `taskplace serve` processes as children on loopback ports, driven
//! over REST as a client would, on SQLite (one process) and on a fresh Postgres database with one and
//! with three replicas. For each it prints
//!
//! 1. **latency** of a trivial job, one at a time: from the start of `POST /v1/jobs` to its terminal
//!    `status` event on the job's event stream (`GET /v1/jobs/{id}/events`), p50 and p99 over
//!    `--latency-jobs` jobs;
//! 2. **throughput**: `--jobs` trivial jobs submitted by 16 clients at once (round-robin over the
//!    replicas), jobs per second from the first submission to the moment every one is seen finished;
//! 3. **submissions/s**: `--submissions` more submitted by 32 clients at once, accepted per second (the
//!    replicas run them meanwhile).
//!
//! The trivial job is experiment 1 with one k, N = 10 samples and `max_evaluations` 50. Then, with
//! `--big`, one big job across replicas: experiment 3 with 41 k values and N = 300, on one replica and on
//! two (each `--workers 1`), from submission to the job's end, and the speed-up. With `--experiment3 R`,
//! experiment 3 (`examples/experiment3.json`) `R` times through one SQLite server (default flags), from
//! the start of `POST /v1/jobs` to its `succeeded` event, each run beside one of `taskplace solve` of the
//! same file (process start included), alternately, so that both see the same machine; the medians and
//! their ratio.
//!
//! ```sh
//! cargo build --release --locked --bin taskplace --example throughput
//! target/release/examples/throughput --big
//! ```
//!
//! The server binary is `--bin PATH`, else `$TASKPLACE_BIN`, else `target/release/taskplace` of this
//! crate. Postgres is `$TASKPLACE_TEST_POSTGRES` (default `postgres://postgres@127.0.0.1:5432`); where
//! it does not answer, only SQLite is measured. Exits 1 if a job did not succeed.

mod support;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use clap::Parser;
use futures::StreamExt;
use serde_json::{Value, json};
use support::pg::PgDb;
use support::{ServerProcess, children_cpu_seconds, ms, percentile, server_bin, submit};

#[derive(Parser)]
#[command(about = "Measure the queue's per-job latency and throughput on SQLite and on 1 and 3 Postgres replicas")]
struct Args {
    /// Trivial jobs run one at a time for the latency.
    #[arg(long, default_value_t = 50)]
    latency_jobs: usize,
    /// Trivial jobs of the throughput burst.
    #[arg(long, default_value_t = 400)]
    jobs: usize,
    /// Submissions of the submission burst.
    #[arg(long, default_value_t = 2000)]
    submissions: usize,
    /// Also time one big job (experiment 3, 41 k values, N = 300) on one and on two replicas.
    #[arg(long)]
    big: bool,
    /// Only compare experiment 3 through the service with `taskplace solve`, this many runs of each.
    #[arg(long)]
    experiment3: Option<usize>,
    /// Only these configurations (`sqlite`, `postgres`, `postgres3`), comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = ["sqlite".to_string(), "postgres".into(), "postgres3".into()])]
    only: Vec<String>,
    /// Flags for every `taskplace serve` (e.g. `--max-running 4`), as one string.
    #[arg(long, default_value = "", allow_hyphen_values = true)]
    serve_args: String,
    /// The taskplace binary (default: $TASKPLACE_BIN, else target/release/taskplace).
    #[arg(long)]
    bin: Option<PathBuf>,
}

/// Experiment 1 with one k, N = 10 and at most 50 evaluations: a job of a millisecond or two.
fn trivial_job() -> Value {
    let mut v: Value = serde_json::from_str(include_str!("experiment1.json")).expect("experiment1.json");
    v["k"] = json!([0.5]);
    v["task"]["samples"] = json!(10);
    v["optimizer"] = json!({"max_evaluations": 50, "seed": 7});
    v
}

/// Experiment 3 with 41 k values and N = 300.
fn big_job() -> Value {
    let mut v: Value = serde_json::from_str(include_str!("experiment3.json")).expect("experiment3.json");
    v["k"] = json!((0..=40).map(|i| f64::from(i) / 40.0).collect::<Vec<_>>());
    v["task"]["samples"] = json!(300);
    v
}

async fn replicas(
    bin: &Path,
    database_url: Option<&str>,
    n: usize,
    flags: &[&str],
    extra: &str,
) -> Result<Vec<ServerProcess>> {
    let starts = (0..n).map(|i| {
        let mut args: Vec<String> = ["--queue-capacity", "100000", "--replica-id", &format!("r{i}")]
            .map(str::to_string)
            .into();
        args.extend(flags.iter().map(|f| f.to_string()));
        args.extend(extra.split_whitespace().map(str::to_string));
        async move { ServerProcess::start_on(bin, database_url, &args).await }
    });
    futures::future::join_all(starts).await.into_iter().collect()
}

/// Follow the job's event stream to its terminal status; that status.
async fn await_end(http: &reqwest::Client, base: &str, id: &str) -> Result<String> {
    let r = http.get(format!("{base}/v1/jobs/{id}/events")).send().await?;
    ensure!(r.status() == 200, "the event stream answered {}", r.status());
    let mut body = r.bytes_stream();
    let mut text = String::new();
    while let Some(chunk) = body.next().await {
        text.push_str(std::str::from_utf8(&chunk?)?);
        // One SSE event per blank-line-terminated block; the job's status events carry `"status"`.
        while let Some(end) = text.find("\n\n") {
            let block: String = text.drain(..end + 2).collect();
            if let Some(data) = block.lines().find_map(|l| l.strip_prefix("data:")) {
                let v: Value = serde_json::from_str(data.trim())?;
                if let Some(s @ ("succeeded" | "failed" | "cancelled")) = v["status"].as_str() {
                    return Ok(s.to_string());
                }
            }
        }
    }
    bail!("the event stream of {id} ended without a terminal status")
}

/// How many jobs have ended, and how many of them did not succeed, by `GET /v1/queue`.
async fn ended(http: &reqwest::Client, base: &str) -> Result<(u64, u64)> {
    let q: Value = http.get(format!("{base}/v1/queue")).send().await?.json().await?;
    let n = |f: &str| q[f].as_u64().with_context(|| format!("{f} of {q}"));
    Ok((
        n("succeeded")? + n("failed")? + n("cancelled")?,
        n("failed")? + n("cancelled")?,
    ))
}

/// Wait until `n` more jobs than `before` (ended ones, as [`ended`] counts them) have ended, looking at the
/// queue's counts (cheap for the server, unlike reading each job); every one must have succeeded.
async fn all_succeeded(http: &reqwest::Client, base: &str, before: (u64, u64), n: usize) -> Result<()> {
    let deadline = Instant::now() + Duration::from_secs(600);
    loop {
        let (done, bad) = ended(http, base).await?;
        ensure!(bad == before.1, "{} jobs did not succeed", bad - before.1);
        if done >= before.0 + n as u64 {
            return Ok(());
        }
        ensure!(Instant::now() < deadline, "jobs still running after 600 s");
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

/// `n` submissions by `clients` clients at once, round-robin over `bases`; the ids, in order.
async fn burst(
    http: &reqwest::Client,
    bases: &[String],
    job: &Arc<Value>,
    n: usize,
    clients: usize,
) -> Result<Vec<String>> {
    let next = Arc::new(AtomicUsize::new(0));
    let tasks = (0..clients).map(|_| {
        let (http, bases, job, next) = (http.clone(), bases.to_vec(), job.clone(), next.clone());
        async move {
            let mut mine = Vec::new();
            loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= n {
                    return Ok::<_, anyhow::Error>(mine);
                }
                mine.push((i, submit(&http, &bases[i % bases.len()], &job).await?));
            }
        }
    });
    let mut ids: Vec<(usize, String)> = futures::future::try_join_all(tasks).await?.concat();
    ids.sort();
    Ok(ids.into_iter().map(|(_, id)| id).collect())
}

async fn measure(name: &str, servers: &[ServerProcess], args: &Args) -> Result<()> {
    let http = reqwest::Client::new();
    let bases: Vec<String> = servers.iter().map(|s| s.base.clone()).collect();
    let job = Arc::new(trivial_job());

    // Warm up the connections and the servers' first-use paths.
    let before = ended(&http, &bases[0]).await?;
    burst(&http, &bases, &job, 8, 4).await?;
    all_succeeded(&http, &bases[0], before, 8).await?;

    let mut latencies = Vec::with_capacity(args.latency_jobs);
    for i in 0..args.latency_jobs {
        let base = &bases[i % bases.len()];
        let t0 = Instant::now();
        let id = submit(&http, base, &job).await?;
        let status = await_end(&http, base, &id).await?;
        latencies.push(t0.elapsed());
        ensure!(status == "succeeded", "job {id} ended {status}");
    }
    latencies.sort();

    let before = ended(&http, &bases[0]).await?;
    let t0 = Instant::now();
    burst(&http, &bases, &job, args.jobs, 16).await?;
    all_succeeded(&http, &bases[0], before, args.jobs).await?;
    let jobs_per_s = args.jobs as f64 / t0.elapsed().as_secs_f64();

    let before = ended(&http, &bases[0]).await?;
    let t0 = Instant::now();
    burst(&http, &bases, &job, args.submissions, 32).await?;
    let submissions_per_s = args.submissions as f64 / t0.elapsed().as_secs_f64();
    all_succeeded(&http, &bases[0], before, args.submissions).await?;

    println!(
        "{name:<24} latency p50 {:>9}, p99 {:>9}   throughput {jobs_per_s:>6.0} jobs/s   submissions {submissions_per_s:>6.0}/s",
        ms(percentile(&latencies, 50.0)),
        ms(percentile(&latencies, 99.0)),
    );
    Ok(())
}

/// One big job from submission to its end, on `servers`.
async fn big(servers: &[ServerProcess]) -> Result<Duration> {
    let http = reqwest::Client::new();
    let t0 = Instant::now();
    let id = submit(&http, &servers[0].base, &big_job()).await?;
    let status = await_end(&http, &servers[0].base, &id).await?;
    ensure!(status == "succeeded", "the big job ended {status}");
    Ok(t0.elapsed())
}

/// Experiment 3 through one SQLite server beside `taskplace solve` of the same file, `runs` times each,
/// alternately.
async fn experiment3(bin: &Path, runs: usize) -> Result<()> {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/experiment3.json");
    let job: Value = serde_json::from_str(&std::fs::read_to_string(&file)?)?;
    let server = ServerProcess::start(bin, &[]).await?;
    let http = reqwest::Client::new();
    let service = || async {
        let t0 = Instant::now();
        let id = submit(&http, &server.base, &job).await?;
        let status = await_end(&http, &server.base, &id).await?;
        ensure!(status == "succeeded", "experiment 3 ended {status}");
        Ok::<_, anyhow::Error>(t0.elapsed())
    };
    // Nothing else runs on this client meanwhile: waiting for the child blocks no one.
    let cli = || {
        let t0 = Instant::now();
        let out = std::process::Command::new(bin)
            .arg("solve")
            .arg(&file)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .status()?;
        ensure!(out.success(), "taskplace solve exited {out}");
        Ok::<_, anyhow::Error>(t0.elapsed())
    };
    // The first of each warms the page cache, the server's connections and its first-use paths.
    service().await?;
    cli()?;
    let (mut on_service, mut on_cli) = (Vec::with_capacity(runs), Vec::with_capacity(runs));
    let (mut service_cpu, mut cli_cpu) = (0.0, 0.0);
    for _ in 0..runs {
        let before = children_cpu_seconds()?;
        on_cli.push(cli()?);
        cli_cpu += children_cpu_seconds()? - before;
        let before = server.cpu_seconds()?;
        on_service.push(service().await?);
        service_cpu += server.cpu_seconds()? - before;
    }
    on_service.sort();
    on_cli.sort();
    let median = |v: &[Duration]| percentile(v, 50.0);
    let show = |v: &[Duration]| format!("{} .. {}, median {}", ms(v[0]), ms(v[v.len() - 1]), ms(median(v)));
    println!(
        "experiment 3 ({runs} runs each): service {}; taskplace solve {}; service / solve {:.3}",
        show(&on_service),
        show(&on_cli),
        median(&on_service).as_secs_f64() / median(&on_cli).as_secs_f64()
    );
    println!(
        "CPU per run: the server {:.0} ms, taskplace solve {:.0} ms",
        service_cpu * 1e3 / runs as f64,
        cli_cpu * 1e3 / runs as f64
    );
    Ok(())
}

#[tokio::main]
async fn main() -> Result<()> {
    let args = Args::parse();
    let bin = server_bin(args.bin.clone())?;
    if let Some(runs) = args.experiment3 {
        ensure!(runs > 0, "--experiment3 needs at least one run");
        return experiment3(&bin, runs).await;
    }
    println!(
        "trivial job: experiment 1, one k, N = 10, max_evaluations 50; {} cores",
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    let on = |name: &str| args.only.iter().any(|o| o == name);
    if on("sqlite") {
        measure(
            "SQLite, 1 process",
            &replicas(&bin, None, 1, &[], &args.serve_args).await?,
            &args,
        )
        .await?;
    }
    if let Err(e) = support::pg::answers().await {
        println!("{e}: only SQLite measured");
        return Ok(());
    }
    for (name, n) in [("postgres", 1), ("postgres3", 3)] {
        if on(name) {
            let db = PgDb::create().await;
            let label = format!("Postgres, {n} replica{}", if n > 1 { "s" } else { "" });
            measure(
                &label,
                &replicas(&bin, Some(&db.url), n, &[], &args.serve_args).await?,
                &args,
            )
            .await?;
        }
    }
    if args.big {
        let one_db = PgDb::create().await;
        let one = big(&replicas(&bin, Some(&one_db.url), 1, &["--workers", "1"], &args.serve_args).await?).await?;
        let two_db = PgDb::create().await;
        let two = big(&replicas(&bin, Some(&two_db.url), 2, &["--workers", "1"], &args.serve_args).await?).await?;
        println!(
            "big job (experiment 3, 41 k, N = 300, --workers 1): 1 replica {:.2} s, 2 replicas {:.2} s ({:.2}×)",
            one.as_secs_f64(),
            two.as_secs_f64(),
            one.as_secs_f64() / two.as_secs_f64()
        );
    }
    Ok(())
}
