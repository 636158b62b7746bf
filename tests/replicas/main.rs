//! Several stateless replicas on one Postgres database: real `taskplace serve` processes on a
//! fresh database each, killed (`kill -9`), paused (SIGSTOP) and cut off from the database
//! (`pg_terminate_backend`) while they run jobs. Reported as ignored, with the reason, where Postgres does
//! not answer (never under `CI=true`): this binary has a harness of its own (libtest-mimic) that can say
//! so at run time. It shares the service tests' helpers.

// Each binary that includes the helpers uses some of them.
#[allow(dead_code)]
#[path = "../service/common.rs"]
mod common;
#[path = "../support/mimic.rs"]
mod mimic;
#[allow(dead_code)]
#[path = "../support/pg.rs"]
mod pg;
#[allow(dead_code)]
#[path = "../service/process.rs"]
mod process;

use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime};

use libtest_mimic::{Arguments, Trial};
use mimic::run;
use serde_json::{Value, json};

use crate::common::*;
use crate::pg::PgDb;
use crate::process::{ServerProcess, clean_log, solve_in_process};

struct Replicas {
    database_url: String,
    procs: Vec<Option<ServerProcess>>,
    logs: Vec<PathBuf>,
    /// The file whose existence ends the replicas' hold on the end of a k value (`--hold-k-end`).
    release: PathBuf,
    dir: tempfile::TempDir,
}

/// The k index whose end the replicas hold, where a test must act on a job in the middle of it: the last
/// of [`long_job`]'s 11, so that such a job is still running, whatever the machine's speed, until the
/// test lets it end ([`Replicas::release`]).
const HELD_K: usize = 10;

impl Replicas {
    /// No replica yet, on `db`: [`Replicas::add`] starts them one at a time.
    fn none(db: &PgDb) -> Replicas {
        let dir = tempfile::tempdir().unwrap();
        Replicas {
            database_url: db.url.clone(),
            procs: Vec::new(),
            logs: Vec::new(),
            release: dir.path().join("release"),
            dir,
        }
    }

    /// `n` replicas `r0`, `r1`, … started at once (so they also migrate the fresh database at once), one
    /// worker and one running job each; with `hold`, each holds the end of k index [`HELD_K`] of every
    /// job until [`Replicas::release`].
    async fn start(db: &PgDb, n: usize, lease_ttl: &str, hold: bool) -> Replicas {
        let mut r = Replicas::none(db);
        let held = r.hold(HELD_K);
        let mut args = vec!["--workers", "1", "--max-running", "1", "--queue-capacity", "64"];
        args.extend(["--lease-ttl", lease_ttl]);
        if hold {
            args.extend(["--hold-k-end", &held]);
        }
        r.launch(&vec![args; n]).await;
        r
    }

    /// Start the next replica (`r0`, `r1`, … in order) with `args` besides its name and the database, and
    /// wait until it is ready; returns its index.
    async fn add(&mut self, args: &[&str]) -> usize {
        self.launch(&[args.to_vec()]).await;
        self.procs.len() - 1
    }

    /// Start one replica for each of `args`, at once, each named after its index.
    async fn launch(&mut self, args: &[Vec<&str>]) {
        let first = self.procs.len();
        let logs: Vec<PathBuf> = (first..first + args.len())
            .map(|i| self.dir.path().join(format!("r{i}.log")))
            .collect();
        let starts = args.iter().zip(&logs).enumerate().map(|(j, (args, log))| {
            let name = format!("r{}", first + j);
            let url = &self.database_url;
            async move {
                let args: Vec<&str> = args.iter().copied().chain(["--replica-id", &name]).collect();
                ServerProcess::start(url, &args, log).await
            }
        });
        let started = futures::future::join_all(starts).await;
        self.procs.extend(started.into_iter().map(Some));
        self.logs.extend(logs);
    }

    /// The `--hold-k-end` value that holds the end of k index `k` of every job until
    /// [`Replicas::release`].
    fn hold(&self, k: usize) -> String {
        format!("{k}:{}", self.release.display())
    }

    /// End the hold: the held k values end, and so can their jobs.
    fn release(&self) {
        std::fs::write(&self.release, b"").unwrap();
    }

    fn base(&self, i: usize) -> &str {
        &self.procs[i].as_ref().expect("a live replica").base
    }

    fn log(&self, i: usize) -> String {
        std::fs::read_to_string(&self.logs[i]).unwrap_or_default()
    }

    /// Which replica claimed the job for its `attempt`-th run, waiting for the claim.
    async fn holder(&self, id: &str, attempt: u32) -> usize {
        let (job, att) = (format!("job={id}"), format!("attempt={attempt}"));
        let find = async {
            loop {
                let found = (0..self.logs.len()).find(|&i| {
                    self.log(i)
                        .lines()
                        .any(|l| l.contains("claimed a job") && l.contains(&job) && l.contains(&att))
                });
                if let Some(i) = found {
                    return i;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        };
        tokio::time::timeout(GUARD, find).await.expect("the job is claimed")
    }
}

/// Experiment 3 over `n` values of k with twice its samples (N = 108): a job of several k values for
/// each replica to compute.
fn long_job(n: usize, seed: u64) -> Value {
    let mut v = big_job();
    v["task"]["samples"] = json!(108);
    v["k"] = json!((0..n).map(|i| i as f64 / (n - 1) as f64).collect::<Vec<_>>());
    v["optimizer"] = json!({"max_cycles": 30, "seed": seed});
    v
}

fn small(seed: u64) -> Value {
    let mut v = small_job();
    v["optimizer"]["seed"] = json!(seed);
    v
}

/// Read a job's events on `base` until `k` of its k values have finished.
async fn until_k_done(base: &str, id: &str, k: usize) -> Vec<Sse> {
    let mut n = 0;
    read_sse_until(events(base, id, None).await, |e| {
        n += (e.event == "k_done") as usize;
        n >= k
    })
    .await
}

/// Needs the optimiser. Three replicas, one queue: a subscriber on one replica follows live a job that
/// another runs, and a cancel sent to the third stops it; then jobs submitted round-robin all succeed
/// exactly once with the single-process results although the replica running the long one is
/// `kill -9`ed in the middle of it (30 jobs).
async fn three_replicas_serve_one_queue_and_survive_a_kill() {
    let db = PgDb::create().await;
    let mut r = Replicas::start(&db, 3, "2s", true).await;

    // Live across replicas, and a cancel through a third one.
    let target = submit_ok(r.base(0), &long_running_job()).await;
    let b = r.holder(&target, 1).await;
    let (a, c) = ((b + 1) % 3, (b + 2) % 3);
    let stream = events(r.base(a), &target, None).await;
    let canceller = {
        let (base, id) = (r.base(c).to_string(), target.clone());
        let mut seen_iterations = 0;
        let mut cancelled_at = None;
        read_sse_until(stream, move |e| {
            seen_iterations += (e.event == "iteration") as usize;
            if seen_iterations == 3 && cancelled_at.is_none() {
                // Cancel through the third replica, without waiting here.
                let (base, id) = (base.clone(), id.clone());
                cancelled_at = Some(Instant::now());
                tokio::spawn(async move {
                    let r = http().delete(format!("{base}/v1/jobs/{id}")).send().await.unwrap();
                    assert_eq!(r.status(), 202, "a running job's cancel is accepted");
                });
            }
            matches!(status_of(e), Some("cancelled" | "succeeded" | "failed"))
        })
    };
    let started = Instant::now();
    let live = canceller.await;
    eprintln!(
        "the cancelled job's stream on another replica ended {:?} after it began",
        started.elapsed()
    );
    assert_eq!(status_of(live.last().unwrap()), Some("cancelled"), "{:?}", live.last());
    assert!(live.iter().filter(|e| e.event == "iteration").count() >= 3);
    // What the subscriber got live is the job's log, as every replica serves it.
    for i in 0..3 {
        assert_eq!(
            follow(r.base(i), &target).await,
            live,
            "replica {i} serves the same log"
        );
    }
    for (i, e) in live.iter().enumerate() {
        assert_eq!(e.id, Some(i as u64 + 1));
    }
    assert_eq!(get_job(r.base(c), &target).await["status"], "cancelled");

    // Round-robin submissions; the long job's replica is killed while it runs it.
    let long = long_job(11, 3);
    let long_id = submit_ok(r.base(0), &long).await;
    let mut jobs = vec![(long_id.clone(), long.clone())];
    for i in 0..29 {
        let job = small(i % 3);
        jobs.push((submit_ok(r.base((i as usize + 1) % 3), &job).await, job));
    }
    let want_long = solve_in_process(&long);
    let want_small: Vec<_> = (0..3).map(|s| solve_in_process(&small(s))).collect();
    let k = r.holder(&long_id, 1).await;
    let watcher = (k + 1) % 3;
    let seen = until_k_done(r.base(watcher), &long_id, 2).await;
    assert_eq!(
        get_job(r.base(watcher), &long_id).await["status"],
        "running",
        "killed mid-job"
    );
    r.procs[k].as_mut().unwrap().kill9();
    r.procs[k] = None;
    r.release();
    let killed = format!("`r{k}-");

    let mut want = vec![tokio::time::timeout(GUARD, want_long).await.unwrap().unwrap()];
    for w in want_small {
        want.push(tokio::time::timeout(GUARD, w).await.unwrap().unwrap());
    }
    for (n, (id, job)) in jobs.iter().enumerate() {
        let done = wait_finished(r.base(watcher), id).await;
        assert_eq!(done["status"], "succeeded", "{done}");
        let k_total = job["k"].as_array().unwrap().len();
        let evs = clean_log(r.base(watcher), id, k_total).await;
        let want = if n == 0 { &want[0] } else { &want[1 + (n - 1) % 3] };
        assert_eq!(&done["result"], want, "job {n}: the single-process result, bit for bit");
        if *id == long_id {
            assert_eq!(done["attempts"], 2, "{done}");
            assert_eq!(evs[..seen.len()], seen[..], "what was recorded before the kill is kept");
            let statuses: Vec<&str> = evs.iter().filter_map(status_of).collect();
            assert_eq!(statuses, ["queued", "running", "queued", "running", "succeeded"]);
            let requeue = evs.iter().filter(|e| e.event == "status").nth(2).unwrap();
            assert!(
                requeue.data["reason"].as_str().unwrap().contains(&killed),
                "{requeue:?}"
            );
        }
    }
    // The queue's metrics are the shared queue's: both survivors count the same.
    for i in (0..3).filter(|&i| i != k) {
        let text = metrics_text(r.base(i)).await;
        assert!(text.contains("taskplace_jobs{status=\"succeeded\"} 30"), "{text}");
        assert!(text.contains("taskplace_queue_depth 0"), "{text}");
    }
}

/// Needs the optimiser. A replica paused (SIGSTOP) past its lease loses the job to the other one; when it
/// wakes (SIGCONT) its late writes are refused, so the log holds each k and each cycle once and the result
/// is the single-process one.
async fn a_paused_replica_loses_its_lease_and_its_late_writes_are_refused() {
    let db = PgDb::create().await;
    let r = Replicas::start(&db, 2, "1s", true).await;
    let job = long_job(11, 5);
    let want = solve_in_process(&job);
    let id = submit_ok(r.base(0), &job).await;
    let h = r.holder(&id, 1).await;
    let other = 1 - h;
    let seen = until_k_done(r.base(other), &id, 1).await;
    r.procs[h].as_ref().unwrap().signal("STOP");
    // The other replica takes it over once the lease lapses.
    assert_eq!(r.holder(&id, 2).await, other);
    r.procs[h].as_ref().unwrap().signal("CONT");
    r.release();

    let done = wait_finished(r.base(other), &id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 2);
    let evs = clean_log(r.base(other), &id, 11).await;
    assert_eq!(evs[..seen.len()], seen[..]);
    let statuses: Vec<&str> = evs.iter().filter_map(status_of).collect();
    assert_eq!(statuses, ["queued", "running", "queued", "running", "succeeded"]);
    assert_eq!(
        done["result"],
        tokio::time::timeout(GUARD, want).await.unwrap().unwrap()
    );

    // The paused replica learnt that it lost the lease (a renewal or a write was refused) and stopped.
    let lost = async {
        loop {
            let text = metrics_text(r.base(h)).await;
            if text
                .lines()
                .any(|l| l.starts_with("taskplace_leases_lost_total") && !l.ends_with(" 0"))
            {
                return;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    };
    tokio::time::timeout(GUARD, lost)
        .await
        .expect("the paused replica counts the lost lease");
    assert!(r.log(h).contains("lost the lease"), "{}", r.log(h));
    // Nothing it did after waking reached the log.
    assert_eq!(follow(r.base(h), &id).await, evs);
}

/// Needs the optimiser. The database kills a replica's connections (`pg_terminate_backend`) in the middle
/// of a job: the replica reconnects, the job finishes on its first attempt, nothing is lost, and a
/// subscriber following it on that replica gets it to the end.
async fn a_replica_reconnects_after_its_connections_are_killed() {
    let db = PgDb::create().await;
    let r = Replicas::start(&db, 1, "10s", true).await;
    let job = long_job(11, 7);
    let want = solve_in_process(&job);
    let id = submit_ok(r.base(0), &job).await;
    let subscriber = tokio::spawn(follow_owned(r.base(0).to_string(), id.clone()));
    until_k_done(r.base(0), &id, 1).await;

    use sqlx::Connection;
    let mut admin = sqlx::PgConnection::connect(&db.url).await.unwrap();
    let killed: Vec<bool> = sqlx::query_scalar(
        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity \
         WHERE datname = current_database() AND application_name = 'taskplace' AND pid <> pg_backend_pid()",
    )
    .fetch_all(&mut admin)
    .await
    .unwrap();
    assert!(!killed.is_empty() && killed.iter().all(|&k| k), "{killed:?}");
    r.release();

    let done = wait_finished(r.base(0), &id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 1, "the lease survived the reconnection: {done}");
    let evs = clean_log(r.base(0), &id, 11).await;
    assert_eq!(
        done["result"],
        tokio::time::timeout(GUARD, want).await.unwrap().unwrap()
    );
    let streamed = tokio::time::timeout(GUARD, subscriber).await.unwrap().unwrap();
    assert_eq!(streamed, evs, "the subscriber got the whole log");
    let ready = http().get(format!("{}/readyz", r.base(0))).send().await.unwrap();
    assert_eq!(ready.status(), 200);
}

/// Needs the optimiser. One job of 41 k values on three replicas: each replica computes some of its k
/// values (its log names those it claimed), each k is claimed and recorded once, and the result is the
/// single-process one bit for bit.
async fn one_big_job_spreads_over_three_replicas() {
    let db = PgDb::create().await;
    let r = Replicas::start(&db, 3, "10s", false).await;
    let job = long_job(41, 11);
    let want = solve_in_process(&job);
    let id = submit_ok(r.base(1), &job).await;
    let done = wait_finished(r.base(2), &id).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    assert_eq!(done["attempts"], 1, "{done}");
    let evs = clean_log(r.base(0), &id, 41).await;
    let statuses: Vec<&str> = evs.iter().filter_map(status_of).collect();
    assert_eq!(statuses, ["queued", "running", "succeeded"]);
    assert_eq!(
        done["result"],
        tokio::time::timeout(GUARD, want).await.unwrap().unwrap(),
        "the single-process result, bit for bit"
    );
    let tag = format!("job={id}");
    let claims: Vec<usize> = (0..3)
        .map(|i| {
            r.log(i)
                .lines()
                .filter(|l| l.contains("claimed a k value") && l.contains(&tag))
                .count()
        })
        .collect();
    eprintln!("k values claimed by each replica: {claims:?}");
    assert!(
        claims.iter().all(|&n| n > 0),
        "every replica computed some k: {claims:?}"
    );
    assert_eq!(claims.iter().sum::<usize>(), 41, "each k claimed once: {claims:?}");
}

async fn follow_owned(base: String, id: String) -> Vec<Sse> {
    follow(&base, &id).await
}

/// A finished study's view less what differs between two runs of it: ids, times and job ids.
fn study_outcome(v: &Value) -> Value {
    let mut r = v["result"].clone();
    for entry in r["ranking"].as_array_mut().unwrap() {
        entry.as_object_mut().unwrap().remove("job");
    }
    r
}

/// Needs the optimiser. A study's candidates are jobs like any other: the replica running one of them is
/// `kill -9`ed in the middle of it, and still every candidate's job ends once with a clean log, and the
/// study's ranking is the one the same study gives undisturbed.
async fn a_study_survives_the_loss_of_a_replica() {
    let db = PgDb::create().await;
    let mut r = Replicas::start(&db, 2, "2s", true).await;
    let mut job = long_job(11, 4);
    job.as_object_mut().unwrap().remove("robot");
    let study = json!({
        "job": job,
        "candidates": [{"robot": "puma560"}, {"robot": "ur5e"}, {"robot": "puma560", "mount": "ceiling"}]
    });
    let submitted = submit_study(r.base(0), &study).await;
    let jobs: Vec<String> = submitted["candidates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["job"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(jobs.len(), 3);

    // One replica runs a job at a time: the first candidate's is claimed first.
    let k = r.holder(&jobs[0], 1).await;
    let survivor = 1 - k;
    until_k_done(r.base(survivor), &jobs[0], 2).await;
    assert_eq!(
        get_job(r.base(survivor), &jobs[0]).await["status"],
        "running",
        "killed mid-job"
    );
    r.procs[k].as_mut().unwrap().kill9();
    r.procs[k] = None;
    r.release();

    let done = wait_study(r.base(survivor), submitted["id"].as_str().unwrap()).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    // A candidate infeasible everywhere ends `failed` with its reason and does not fail the study.
    for id in &jobs {
        let job = get_job(r.base(survivor), id).await;
        match job["status"].as_str() {
            Some("succeeded") => drop(clean_log(r.base(survivor), id, 11).await),
            Some("failed") => assert!(job["error"]["code"].is_string(), "{job}"),
            _ => panic!("a candidate's job did not end: {job}"),
        }
    }
    assert_eq!(get_job(r.base(survivor), &jobs[0]).await["status"], "succeeded");
    assert_eq!(get_job(r.base(survivor), &jobs[0]).await["attempts"], 2);

    // The same study on the survivor alone, undisturbed: the same ranking and figures, bit for bit.
    let again = submit_study(r.base(survivor), &study).await;
    let again = wait_study(r.base(survivor), again["id"].as_str().unwrap()).await;
    assert_eq!(again["status"], "succeeded", "{again}");
    assert_eq!(study_outcome(&done), study_outcome(&again));
    let ranking = done["result"]["ranking"].as_array().unwrap();
    assert_eq!(ranking.len(), 3);
    assert!(ranking.iter().all(|c| c["job"].is_string()), "{ranking:?}");
}

/// Experiment 1 over two k values, each a moment's work: one for the job's holder, one for another
/// replica.
fn two_k_job(seed: u64) -> Value {
    let mut v = small(seed);
    v["k"] = json!([0.25, 0.75]);
    v
}

/// How a job is ended while a k value of it runs on a replica other than its holder.
#[derive(Clone, Copy, PartialEq)]
enum JobEnd {
    /// Cancelled through its holder.
    Cancel,
    /// Its holder's wall-clock limit (`--job-timeout`, [`JOB_TIMEOUT`]) passes.
    Timeout,
}

impl std::fmt::Display for JobEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            JobEnd::Cancel => "the job's cancel was requested",
            JobEnd::Timeout => "the job's timeout was recorded",
        })
    }
}

/// The holder's wall-clock limit in the timeout trial: long enough for the second replica to start and
/// begin the job's second k value (a second or two on a loaded machine; the trial says so if not), short
/// enough not to make the trial wait long for it.
const JOB_TIMEOUT: &str = "5s";

/// How long a stopped k may take, from its job's end, to no longer be leased to the replica that ran it.
/// Its runner is told by a signal at once (by its look at the job within 0.5 s if the signal is lost),
/// and stops within milliseconds; the rest is margin for a loaded machine that schedules the replica late.
const STOP_BOUND: Duration = Duration::from_secs(3);

/// How long a trial waits for a stopped k to be no longer leased to its replica before it fails: far
/// past [`STOP_BOUND`], so that a slow stop is reported with the time it took.
const STOP_WAIT: Duration = Duration::from_secs(10);

/// A job's row and that of one of its k values, as the database has them.
struct UnitRow {
    job_status: String,
    cancel_requested: bool,
    /// `None` before the holder opened the job's k values.
    status: Option<String>,
    lease_owner: Option<String>,
}

impl UnitRow {
    async fn read(db: &mut sqlx::PgConnection, job: &str, k: i64) -> UnitRow {
        let (job_status, cancel_requested, status, lease_owner) = sqlx::query_as(
            "SELECT j.status, j.cancel_requested, u.status, u.lease_owner FROM jobs j \
             LEFT JOIN job_units u ON u.job_id = j.id AND u.k_index = $2 WHERE j.id = $1",
        )
        .bind(job)
        .bind(k)
        .fetch_one(db)
        .await
        .unwrap();
        UnitRow {
            job_status,
            cancel_requested,
            status,
            lease_owner,
        }
    }

    /// Whether the k runs on replica `r{i}`: leased to it (its replica id is `r{i}-` and a suffix).
    fn running_on(&self, i: usize) -> bool {
        self.status.as_deref() == Some("running")
            && self
                .lease_owner
                .as_deref()
                .is_some_and(|o| o.starts_with(&format!("r{i}-")))
    }

    fn job_ended(&self) -> bool {
        matches!(self.job_status.as_str(), "succeeded" | "failed" | "cancelled")
    }
}

impl std::fmt::Debug for UnitRow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "job {} (cancel requested: {}), k {:?} leased to {:?}",
            self.job_status, self.cancel_requested, self.status, self.lease_owner
        )
    }
}

/// Read the rows of `job` and its k index `k` until `until` holds of them, for at most `within`; returns
/// them. Failing, says what it waited for, the rows and the replicas' logs.
async fn poll_unit(
    r: &Replicas,
    db: &mut sqlx::PgConnection,
    (job, k): (&str, i64),
    what: &str,
    within: Duration,
    until: impl Fn(&UnitRow) -> bool,
) -> UnitRow {
    let deadline = Instant::now() + within;
    loop {
        let row = UnitRow::read(db, job, k).await;
        if until(&row) {
            return row;
        }
        if Instant::now() > deadline {
            let logs: Vec<String> = (0..r.logs.len()).map(|i| format!("r{i}:\n{}", r.log(i))).collect();
            panic!("{what}: {row:?}\n{}", logs.join("\n"));
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Needs the optimiser. A job's k value running on a replica other than the job's holder stops once the
/// job ends there (`end`): the replica is told (a signal, or its look at the job), and the k is no longer
/// leased to it, although its end is held (`--hold-k-end`, never released) so that nothing else could
/// have ended it. The holder `r0` has one worker, kept by its own k (0, held too), so that the other k
/// can only run on `r1`, started once the k values are open.
async fn a_k_on_another_replica_stops_when_its_job_ends(end: JobEnd) {
    use sqlx::Connection;
    let db = PgDb::create().await;
    let mut conn = sqlx::PgConnection::connect(&db.url).await.unwrap();
    let mut r = Replicas::none(&db);
    // A lease far longer than the wait for the stop: no lapse of it could pass for one.
    let common = ["--workers", "1", "--max-running", "1", "--lease-ttl", "30s"];
    let (hold_0, hold_1) = (r.hold(0), r.hold(1));
    let mut a_args = common.to_vec();
    a_args.extend(["--hold-k-end", &hold_0]);
    if end == JobEnd::Timeout {
        a_args.extend(["--job-timeout", JOB_TIMEOUT]);
    }
    let a = r.add(&a_args).await;
    let id = submit_ok(r.base(a), &two_k_job(3)).await;
    poll_unit(&r, &mut conn, (&id, 0), "the holder runs k 0", GUARD, |u| {
        u.running_on(a)
    })
    .await;
    let open = UnitRow::read(&mut conn, &id, 1).await;
    assert_eq!(
        open.status.as_deref(),
        Some("queued"),
        "k 1 is left to other replicas: {open:?}"
    );

    let mut b_args = common.to_vec();
    b_args.extend(["--hold-k-end", &hold_1]);
    let b = r.add(&b_args).await;
    let claimed = poll_unit(&r, &mut conn, (&id, 1), "r1 claims k 1", GUARD, |u| {
        u.running_on(b) || u.job_ended()
    })
    .await;
    // Its search under way, recorded: what the job's end reports of k 1.
    let stream = events(r.base(a), &id, None).await;
    read_sse_until(stream, |e| {
        (e.event == "iteration" && e.data["k_index"] == 1 && e.data["f4"].is_f64())
            || status_of(e).is_some_and(|s| s != "queued" && s != "running")
    })
    .await;
    let running = UnitRow::read(&mut conn, &id, 1).await;
    assert!(
        running.running_on(b) && !running.job_ended(),
        "the job ended before r1 ran k 1 ({JOB_TIMEOUT} too short for this machine?): {claimed:?}, then {running:?}"
    );

    // The end, and when it was recorded (the clock of this machine, which runs the replicas too).
    let ended_at = match end {
        JobEnd::Cancel => {
            let at = SystemTime::now();
            let resp = http()
                .delete(format!("{}/v1/jobs/{id}", r.base(a)))
                .send()
                .await
                .unwrap();
            assert_eq!(resp.status(), 202, "a running job's cancel is accepted");
            at
        }
        JobEnd::Timeout => {
            let limit = humantime::parse_duration(JOB_TIMEOUT).unwrap();
            let what = "the job ends at its wall-clock limit";
            poll_unit(&r, &mut conn, (&id, 1), what, limit + STOP_WAIT, |u| u.job_ended()).await;
            let (started, finished): (String, String) =
                sqlx::query_as("SELECT started_at, finished_at FROM jobs WHERE id = $1")
                    .bind(&id)
                    .fetch_one(&mut conn)
                    .await
                    .unwrap();
            let [started, finished] = [started, finished].map(|t| humantime::parse_rfc3339(&t).unwrap());
            let ran = finished.duration_since(started).unwrap();
            eprintln!("the job ended {ran:?} after it started, with a limit of {JOB_TIMEOUT}");
            finished
        }
    };
    let stopped = poll_unit(&r, &mut conn, (&id, 1), "r1 stops k 1", STOP_WAIT, |u| !u.running_on(b)).await;
    let took = SystemTime::now().duration_since(ended_at).unwrap_or_default();
    eprintln!("k 1 on r1 stopped at most {took:?} after {end}: {stopped:?}");
    assert!(took < STOP_BOUND, "k 1 on r1 stopped {took:?} after {end}");

    let done = wait_finished(r.base(b), &id).await;
    match end {
        JobEnd::Cancel => assert_eq!(done["status"], "cancelled", "{done}"),
        JobEnd::Timeout => assert_eq!(done["error"]["code"], "timeout", "{done}"),
    }
    clean_log(r.base(b), &id, 2).await;
    for i in [a, b] {
        let log = r.log(i);
        assert!(!log.contains("panicked"), "{log}");
        // A k whose job ended lost nothing: neither replica reports a lost lease.
        assert!(!log.contains("lost the lease"), "{log}");
    }
}

fn main() -> std::process::ExitCode {
    let args = Arguments::from_args();
    let ignored = pg::ignored();
    let trials: Vec<Trial> = vec![
        Trial::test("three_replicas_serve_one_queue_and_survive_a_kill", || {
            run(three_replicas_serve_one_queue_and_survive_a_kill())
        }),
        Trial::test(
            "a_paused_replica_loses_its_lease_and_its_late_writes_are_refused",
            || run(a_paused_replica_loses_its_lease_and_its_late_writes_are_refused()),
        ),
        Trial::test("a_replica_reconnects_after_its_connections_are_killed", || {
            run(a_replica_reconnects_after_its_connections_are_killed())
        }),
        Trial::test("one_big_job_spreads_over_three_replicas", || {
            run(one_big_job_spreads_over_three_replicas())
        }),
        Trial::test("a_study_survives_the_loss_of_a_replica", || {
            run(a_study_survives_the_loss_of_a_replica())
        }),
        Trial::test("a_k_on_another_replica_stops_when_its_job_is_cancelled", || {
            run(a_k_on_another_replica_stops_when_its_job_ends(JobEnd::Cancel))
        }),
        Trial::test("a_k_on_another_replica_stops_when_its_job_times_out", || {
            run(a_k_on_another_replica_stops_when_its_job_ends(JobEnd::Timeout))
        }),
    ];
    let trials = trials.into_iter().map(|t| t.with_ignored_flag(ignored)).collect();
    libtest_mimic::run(&args, trials).exit_code()
}
