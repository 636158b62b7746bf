//! Scale-out figures: real `taskplace serve` processes as children on loopback ports, and print
//!
//! 1. **Throughput of small jobs** (experiment 1, one k, two tunneling cycles) through SQLite (one
//!    process) and 1, 2 and 3 replicas on one fresh Postgres database each (created here and dropped at
//!    the end): a burst of `--jobs` jobs submitted round-robin by 8 clients, then
//!    - claims/s: jobs started per second, (n − 1) / (last `started_at` − first `started_at`);
//!    - jobs/s end to end: n / (last `finished_at` − first `created_at`);
//!
//!    and `--paced` jobs submitted round-robin at `--rate` a second (below capacity, so that no queue
//!    builds up): submit-to-start p50/p99, `started_at` − `created_at` of each job. The timestamps are the
//!    store's (RFC 3339, milliseconds, from the clocks of the replicas, which share this machine's).
//! 2. **The cross-replica event delay**: two 1-k jobs (experiment 3) run by replica B (started alone, so
//!    that it holds both jobs and their k values); then replica A starts, subscribes to both jobs' event
//!    streams, and for `--seconds` records when each event reaches it. The delay of an event is its
//!    delivery on A (this process's clock) minus its `events.created_at` in the database (B's clock, taken
//!    in the transaction that records it, just before the commit), p50/p99/max. Only events recorded after
//!    A's stream was open count. The jobs are then cancelled through A (if still running).
//!
//! ```sh
//! cargo build --release --locked --bin taskplace --example replicas
//! target/release/examples/replicas --jobs 100 --paced 20 --rate 5 --seconds 5
//! ```
//!
//! The server binary is `--bin PATH`, else `$TASKPLACE_BIN`, else `target/release/taskplace` of this
//! crate. Postgres is `$TASKPLACE_TEST_POSTGRES` (default `postgres://postgres@127.0.0.1:5432`); where
//! it does not answer, only SQLite is measured. Every replica gets `--workers` and `--max-running`.
//! Exits 1 if a job did not succeed.

mod support;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime};

use anyhow::{Context, Result, bail, ensure};
use clap::Parser;
use futures::StreamExt;
use serde_json::{Value, json};
use support::pg::PgDb;
use support::{ServerProcess, ms, percentile, server_bin, small_job, submit};

#[derive(Parser)]
#[command(about = "Measure job throughput over 1–3 taskplace replicas and the cross-replica event delay")]
struct Args {
    /// Jobs of the throughput burst, per configuration.
    #[arg(long, default_value_t = 100)]
    jobs: usize,
    /// Jobs submitted at `--rate` for the submit-to-start latency, per configuration.
    #[arg(long, default_value_t = 20)]
    paced: usize,
    /// Paced submissions per second (over all replicas).
    #[arg(long, default_value_t = 5.0)]
    rate: f64,
    /// How long the event delay is measured, in seconds.
    #[arg(long, default_value_t = 5)]
    seconds: u64,
    /// `--workers` of every replica.
    #[arg(long, default_value_t = 1)]
    workers: usize,
    /// `--max-running` of every replica.
    #[arg(long, default_value_t = 2)]
    max_running: usize,
    /// The taskplace binary (default: $TASKPLACE_BIN, else target/release/taskplace).
    #[arg(long)]
    bin: Option<PathBuf>,
}

/// `n` replicas on `database_url` (a temporary SQLite store when `None`), started at once.
async fn replicas(bin: &Path, database_url: Option<&str>, n: usize, args: &Args) -> Result<Vec<ServerProcess>> {
    let starts = (0..n).map(|i| {
        let flags: Vec<String> = [
            "--workers",
            &args.workers.to_string(),
            "--max-running",
            &args.max_running.to_string(),
            "--queue-capacity",
            "100000",
            "--replica-id",
            &format!("r{i}"),
        ]
        .map(str::to_string)
        .into();
        async move { ServerProcess::start_on(bin, database_url, &flags).await }
    });
    futures::future::join_all(starts).await.into_iter().collect()
}

fn time(v: &Value, field: &str) -> Result<SystemTime> {
    let s = v[field].as_str().with_context(|| format!("{field} of {v}"))?;
    Ok(humantime::parse_rfc3339(s)?)
}

/// `b − a`, which the millisecond timestamps of two clocks may make slightly negative (then zero).
fn since(a: SystemTime, b: SystemTime) -> Duration {
    b.duration_since(a).unwrap_or_default()
}

/// Wait for every job to end; their views, each of which must have succeeded.
async fn finished(http: &reqwest::Client, base: &str, ids: &[String]) -> Result<Vec<Value>> {
    let deadline = Instant::now() + Duration::from_secs(600);
    let mut out = Vec::with_capacity(ids.len());
    for id in ids {
        loop {
            let v: Value = http.get(format!("{base}/v1/jobs/{id}")).send().await?.json().await?;
            match v["status"].as_str() {
                Some("queued" | "running") if Instant::now() < deadline => {
                    tokio::time::sleep(Duration::from_millis(20)).await
                }
                Some("succeeded") => {
                    out.push(v);
                    break;
                }
                _ => bail!("job {id} did not succeed: {v}"),
            }
        }
    }
    Ok(out)
}

/// The throughput burst and the paced submissions on `servers`.
async fn throughput(name: &str, servers: &[ServerProcess], args: &Args) -> Result<()> {
    let http = reqwest::Client::new();
    let bases: Vec<String> = servers.iter().map(|s| s.base.clone()).collect();
    let job = Arc::new(small_job());

    // The burst: 8 clients, job i to replica i mod n.
    let next = Arc::new(Mutex::new(0usize));
    let clients = (0..8).map(|_| {
        let (http, bases, job, next, total) = (http.clone(), bases.clone(), job.clone(), next.clone(), args.jobs);
        async move {
            let mut mine = Vec::new();
            loop {
                let i = {
                    let mut n = next.lock().unwrap();
                    *n += 1;
                    *n - 1
                };
                if i >= total {
                    return Ok::<_, anyhow::Error>(mine);
                }
                mine.push(submit(&http, &bases[i % bases.len()], &job).await?);
            }
        }
    });
    let ids: Vec<String> = futures::future::try_join_all(clients).await?.concat();
    let views = finished(&http, &bases[0], &ids).await?;
    let mut starts = views
        .iter()
        .map(|v| time(v, "started_at"))
        .collect::<Result<Vec<_>>>()?;
    starts.sort();
    let first_created = views
        .iter()
        .map(|v| time(v, "created_at"))
        .collect::<Result<Vec<_>>>()?;
    let last_finished = views
        .iter()
        .map(|v| time(v, "finished_at"))
        .collect::<Result<Vec<_>>>()?;
    let span = since(starts[0], *starts.last().unwrap()).as_secs_f64();
    let end_to_end = since(
        *first_created.iter().min().unwrap(),
        *last_finished.iter().max().unwrap(),
    )
    .as_secs_f64();

    // Paced submissions.
    let period = Duration::from_secs_f64(1.0 / args.rate);
    let t0 = tokio::time::Instant::now();
    let paced = (0..args.paced).map(|i| {
        let (http, base, job) = (http.clone(), bases[i % bases.len()].clone(), job.clone());
        async move {
            tokio::time::sleep_until(t0 + period * i as u32).await;
            submit(&http, &base, &job).await
        }
    });
    let paced_ids = futures::future::try_join_all(paced).await?;
    let paced_views = finished(&http, &bases[0], &paced_ids).await?;
    let mut to_start = Vec::new();
    let mut to_end = Vec::new();
    for v in &paced_views {
        let created = time(v, "created_at")?;
        to_start.push(since(created, time(v, "started_at")?));
        to_end.push(since(created, time(v, "finished_at")?));
    }
    to_start.sort();
    to_end.sort();
    println!(
        "{name:<22} claims/s {:>6.1}   jobs/s end to end {:>6.1}   submit-to-start p50 {}, p99 {}   \
         submit-to-end p50 {}",
        (ids.len() - 1) as f64 / span,
        ids.len() as f64 / end_to_end,
        ms(percentile(&to_start, 50.0)),
        ms(percentile(&to_start, 99.0)),
        ms(percentile(&to_end, 50.0)),
    );
    Ok(())
}

/// A 1-k job of experiment 3 (N = 400) that computes for longer than the measurement (then cancelled).
fn long_job(seed: u64) -> Value {
    let mut v: Value = serde_json::from_str(include_str!("experiment3.json")).expect("experiment3.json");
    v["k"] = json!([0.5]);
    v["task"]["samples"] = json!(400);
    v["optimizer"] = json!({"max_cycles": 10000, "patience": 1000, "seed": seed});
    v
}

/// Read a job's event stream from `base` until its terminal status: (seq, when it arrived) of each
/// event. When the stream opened is sent on `opened`.
async fn deliveries(
    base: String,
    id: String,
    opened: tokio::sync::oneshot::Sender<SystemTime>,
) -> Result<Vec<(u64, SystemTime)>> {
    let r = reqwest::get(format!("{base}/v1/jobs/{id}/events")).await?;
    ensure!(r.status() == 200, "events answered {}", r.status());
    let _ = opened.send(SystemTime::now());
    let mut stream = r.bytes_stream();
    let (mut buf, mut out) = (String::new(), Vec::new());
    while let Some(chunk) = stream.next().await {
        let at = SystemTime::now();
        buf.push_str(&String::from_utf8_lossy(&chunk?));
        while let Some(end) = buf.find("\n\n") {
            let block: String = buf.drain(..end + 2).collect();
            let field = |name: &str| block.lines().find_map(|l| l.strip_prefix(name)).map(str::trim);
            if let Some(seq) = field("id:").and_then(|s| s.parse().ok()) {
                out.push((seq, at));
            }
            if field("event:") == Some("status")
                && let Some(data) = field("data:")
                && let Ok(v) = serde_json::from_str::<Value>(data)
                && !matches!(v["status"].as_str(), Some("queued" | "running"))
            {
                return Ok(out);
            }
        }
    }
    bail!("the event stream of {id} ended without a terminal status")
}

async fn event_delay(bin: &Path, db: &PgDb, args: &Args) -> Result<()> {
    let http = reqwest::Client::new();
    let b = replicas(bin, Some(&db.url), 1, args).await?.remove(0);
    let ids = vec![
        submit(&http, &b.base, &long_job(1)).await?,
        submit(&http, &b.base, &long_job(2)).await?,
    ];
    // Each job's k is claimed by B once the job has counted evaluations (A is not running yet).
    for id in &ids {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let v: Value = http
                .get(format!("{}/v1/jobs/{id}", b.base))
                .send()
                .await?
                .json()
                .await?;
            if v["progress"]["evaluations"].as_u64().unwrap_or(0) > 0 {
                break;
            }
            ensure!(Instant::now() < deadline, "job {id} did not start on B: {v}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    let mut a_flags = vec!["--replica-id".to_string(), "a".to_string()];
    a_flags.extend(["--workers", "1", "--max-running", "1"].map(str::to_string));
    let a = ServerProcess::start_on(bin, Some(&db.url), &a_flags).await?;
    let mut readers = Vec::new();
    let mut opened_at = Vec::new();
    for id in &ids {
        let (tx, rx) = tokio::sync::oneshot::channel();
        readers.push(tokio::spawn(deliveries(a.base.clone(), id.clone(), tx)));
        opened_at.push(rx.await?);
    }
    tokio::time::sleep(Duration::from_secs(args.seconds)).await;
    for id in &ids {
        let r = http.delete(format!("{}/v1/jobs/{id}", a.base)).send().await?;
        // 409: it has ended by itself.
        ensure!(
            matches!(r.status().as_u16(), 202 | 409),
            "cancel answered {}",
            r.status()
        );
    }
    let mut delays = Vec::new();
    let pool = sqlx::postgres::PgPoolOptions::new()
        .max_connections(1)
        .connect(&db.url)
        .await?;
    for ((id, reader), opened) in ids.iter().zip(readers).zip(opened_at) {
        let got = reader.await??;
        let recorded: Vec<(i64, String)> =
            sqlx::query_as("SELECT seq, created_at FROM events WHERE job_id = $1 ORDER BY seq")
                .bind(id)
                .fetch_all(&pool)
                .await?;
        for (seq, at) in got {
            let (_, created) = recorded
                .iter()
                .find(|(s, _)| *s as u64 == seq)
                .with_context(|| format!("event {seq} of {id} in the database"))?;
            let created = humantime::parse_rfc3339(created)?;
            if created >= opened {
                delays.push(since(created, at));
            }
        }
    }
    pool.close().await;
    delays.sort();
    println!(
        "event delay B → A      {} events over {} s: p50 {}, p99 {}, max {}",
        delays.len(),
        args.seconds,
        ms(percentile(&delays, 50.0)),
        ms(percentile(&delays, 99.0)),
        ms(delays.last().copied().unwrap_or_default()),
    );
    Ok(())
}

#[tokio::main]
async fn main() -> Result<()> {
    let args = Args::parse();
    ensure!(
        args.jobs >= 2 && args.paced >= 1 && args.rate > 0.0,
        "--jobs ≥ 2, --paced ≥ 1, --rate > 0"
    );
    let bin = server_bin(args.bin.clone())?;
    println!(
        "{}: --workers {} --max-running {} per replica; burst of {} small jobs, then {} at {}/s",
        bin.display(),
        args.workers,
        args.max_running,
        args.jobs,
        args.paced,
        args.rate
    );
    {
        let servers = replicas(&bin, None, 1, &args).await?;
        throughput("SQLite, 1 process", &servers, &args).await?;
    }
    if let Err(e) = support::pg::answers().await {
        println!("{e}: only SQLite measured");
        return Ok(());
    }
    for n in 1..=3 {
        let db = PgDb::create().await;
        let servers = replicas(&bin, Some(&db.url), n, &args).await?;
        throughput(
            &format!("Postgres, {n} replica{}", if n > 1 { "s" } else { "" }),
            &servers,
            &args,
        )
        .await?;
        drop(servers);
    }
    let db = PgDb::create().await;
    event_delay(&bin, &db, &args).await
}
