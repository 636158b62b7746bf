//! Fair compute: a large job must not stall the next job or Evaluate, and Evaluate is bounded.
//!
//! "At once" is counted in the large job's k values, not in seconds, so that neither a faster solver nor
//! a loaded machine changes what these tests see: the large job's last k holds its end until the job
//! stops (`KHold`), so the large job is still running whatever the machine's speed, and what waited
//! behind it would wait for ever; what runs beside it ends while few of its k values do. They run one at
//! a time (`SERIAL`), so that they do not compete with each other for the two cores.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use serde_json::{Value, json};
use taskplace::api::grpc::pb;
use taskplace::jobs::KHold;
use tokio::sync::Mutex;
use tonic::Code;

use crate::common::*;

static SERIAL: Mutex<()> = Mutex::const_new(());

/// How many of the large job's k values may end while a small job or an evaluation runs beside it: a
/// few (each of its k values takes hundreds of evaluations of a path of 200 samples), against the 100
/// that a wait behind it would see end.
const BESIDE: u64 = 10;

/// The index of the large job's last k, whose end is held.
const HELD_K: usize = 100;

/// The large job: experiment 3 with 101 k values and N = 200.
fn large_job() -> Value {
    let mut v = big_job();
    v["k"] = json!((0..=100).map(|i| f64::from(i) / 100.0).collect::<Vec<_>>());
    v["task"]["samples"] = json!(200);
    v["optimizer"] = json!({"seed": 1});
    v
}

/// Experiment 3 as it is: what the tests evaluate beside the large job.
fn evaluate_job() -> Value {
    let mut v = big_job();
    v.as_object_mut().unwrap().remove("optimizer");
    v
}

/// The defaults of the release binary (2 workers, 2 running jobs); a job timeout so that the large job
/// stops by itself even if a test fails before cancelling it.
async fn server(dir: &std::path::Path, max_evaluates: usize) -> TestServer {
    let mut c = config(&dir.join("t.db"));
    c.jobs.max_running = 2;
    c.jobs.max_evaluates = max_evaluates;
    c.jobs.limits.job_timeout = Some(std::time::Duration::from_secs(120));
    c.jobs.hold_k_end = Some(KHold::until_stopped(HELD_K));
    c.jobs.limits.max_samples = 10_000;
    start(c).await
}

/// The large job, and how many of its k values have ended, counted live from its event stream.
struct Large {
    id: String,
    k_done: Arc<AtomicU64>,
}

impl Large {
    /// Submit the large job and wait until its k values compute (its first tunneling cycle is reported).
    async fn start(base: &str) -> Large {
        let id = submit_ok(base, &large_job()).await;
        let (k_done, started) = (Arc::new(AtomicU64::new(0)), Arc::new(tokio::sync::Notify::new()));
        let (count, go) = (k_done.clone(), started.clone());
        let stream = events(base, &id, None).await;
        tokio::spawn(read_sse_until(stream, move |e| {
            match e.event.as_str() {
                "iteration" => go.notify_one(),
                "k_done" => {
                    count.fetch_add(1, Ordering::SeqCst);
                }
                _ => {}
            }
            false
        }));
        tokio::time::timeout(GUARD, started.notified())
            .await
            .expect("the large job computes");
        Large { id, k_done }
    }

    fn k_done(&self) -> u64 {
        self.k_done.load(Ordering::SeqCst)
    }
}

/// Cancel the large job, check that it had not finished, and wait until it stopped.
async fn cancel_large(base: &str, id: &str) {
    let r = http().delete(format!("{base}/v1/jobs/{id}")).send().await.unwrap();
    assert_eq!(r.status(), 202, "the large job still runs when the test ends");
    assert_eq!(wait_finished(base, id).await["status"], "cancelled");
}

async fn evaluate_rest(base: &str, job: &Value) -> reqwest::Response {
    http()
        .post(format!("{base}/v1/evaluate"))
        .json(job)
        .send()
        .await
        .unwrap()
}

async fn evaluate_grpc(s: &TestServer, job: &Value) -> Result<pb::EvaluateResponse, tonic::Status> {
    client(s)
        .await
        .evaluate(pb::EvaluateRequest {
            job: Some(pb_job(job)),
            placement: None,
        })
        .await
        .map(|r| r.into_inner())
}

/// With the large job computing on both workers, a small job runs and succeeds while few of the large
/// one's k values end.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_small_job_computes_at_once_beside_a_large_one() {
    let _serial = SERIAL.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let s = server(dir.path(), 2).await;
    let _stop = s.server.jobs().shutdown_token().drop_guard();
    let large = Large::start(&s.base).await;

    let before = large.k_done();
    let small = submit_ok(&s.base, &small_job()).await;
    let done = wait_finished(&s.base, &small).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    let beside = large.k_done() - before;
    assert!(
        beside < BESIDE,
        "{beside} of the large job's k values ended while the small job ran"
    );
    // And the small job's result is the one it gets alone (the scheduler changes when, not what).
    let alone = taskplace::domain::solve::solve(
        &taskplace::domain::spec::JobSpec::from_json(&small_job().to_string()).unwrap(),
        &taskplace::domain::solve::NoObserver,
    )
    .unwrap();
    assert_eq!(done["result"], serde_json::to_value(&alone).unwrap());
    cancel_large(&s.base, &large.id).await;
}

/// Evaluate, over REST and gRPC, answers beside the large job while few of its k values end.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn evaluate_answers_at_once_beside_a_large_job() {
    let _serial = SERIAL.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let s = server(dir.path(), 2).await;
    let _stop = s.server.jobs().shutdown_token().drop_guard();
    let job = evaluate_job();
    let idle: Value = evaluate_rest(&s.base, &job).await.json().await.unwrap();
    let large = Large::start(&s.base).await;

    let before = large.k_done();
    for _ in 0..3 {
        let r = evaluate_rest(&s.base, &job).await;
        assert_eq!(r.status(), 200);
        let busy: Value = r.json().await.unwrap();
        assert_eq!(busy, idle, "the same evaluation, busy or not");
        let g = evaluate_grpc(&s, &job).await.expect("gRPC evaluate answers");
        assert_eq!(g.f1, idle["f1"].as_f64().unwrap());
        assert_eq!(g.f2, idle["f2"].as_f64().unwrap());
    }
    let beside = large.k_done() - before;
    assert!(
        beside < BESIDE,
        "{beside} of the large job's k values ended during six evaluations"
    );
    cancel_large(&s.base, &large.id).await;
}

/// Over `--max-evaluates`, an evaluation is refused at once: 429 with `Retry-After` and code `busy`
/// (REST), RESOURCE_EXHAUSTED with `retry-after` metadata (gRPC); never a wait in an unbounded queue.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn evaluations_over_the_cap_are_refused_with_retry_after() {
    let _serial = SERIAL.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let s = server(dir.path(), 1).await;
    // A slow evaluation (N = 10,000), so that concurrent ones overlap.
    let mut job = evaluate_job();
    job["task"]["samples"] = json!(10_000);
    let (mut rest_refused, mut grpc_refused, mut answered) = (false, false, 0);
    let deadline = Instant::now() + GUARD;
    while !(rest_refused && grpc_refused) {
        assert!(Instant::now() < deadline, "{answered} evaluations, never two at once");
        let rest = (0..3).map(|_| evaluate_rest(&s.base, &job));
        let grpc = (0..3).map(|_| evaluate_grpc(&s, &job));
        let (rest, grpc) = tokio::join!(futures::future::join_all(rest), futures::future::join_all(grpc));
        for r in rest {
            match r.status().as_u16() {
                200 => answered += 1,
                429 => {
                    rest_refused = true;
                    assert_eq!(r.headers()["retry-after"], "1");
                    let v: Value = r.json().await.unwrap();
                    assert_eq!(v["error"]["code"], "busy", "{v}");
                    assert!(
                        v["error"]["message"].as_str().unwrap().contains("--max-evaluates"),
                        "{v}"
                    );
                }
                other => panic!("evaluate answered {other}: {:?}", r.text().await),
            }
        }
        for g in grpc {
            match g {
                Ok(_) => answered += 1,
                Err(e) if e.code() == Code::ResourceExhausted => {
                    grpc_refused = true;
                    assert_eq!(e.metadata().get("retry-after").unwrap(), "1");
                    assert!(e.message().contains("--max-evaluates"), "{}", e.message());
                }
                Err(e) => panic!("Evaluate failed: {e:?}"),
            }
        }
    }
    // One at a time, every evaluation is answered.
    assert_eq!(evaluate_rest(&s.base, &job).await.status(), 200);
}
