//! Fair compute: a large job must not stall the next job or Evaluate, and Evaluate is bounded.
//!
//! These tests measure waits, so they run one at a time (`SERIAL`) and allow [`PROMPT`], several times
//! what an idle machine needs (tens of milliseconds, see docs/performance.md, "The service") and far below
//! what a wait behind the large job costs (its 101 k values take tens of seconds).

use std::time::{Duration, Instant};

use serde_json::{Value, json};
use taskplace::api::grpc::pb;
use tokio::sync::Mutex;
use tonic::Code;

use crate::common::*;

/// The timing tests must not compete with each other for the two cores.
static SERIAL: Mutex<()> = Mutex::const_new(());

/// What "at once" means on a loaded 2-core CI machine. The aim is 1 s; the large job alone takes about
/// 40 s, which is what a small job or an evaluation would wait behind it without a fair scheduler.
const PROMPT: Duration = Duration::from_secs(3);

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
    c.jobs.limits.job_timeout = Some(Duration::from_secs(90));
    c.jobs.limits.max_samples = 10_000;
    start(c).await
}

/// Submit the large job and wait until its k values compute (its first tunneling cycle is reported).
async fn start_large(base: &str) -> String {
    let id = submit_ok(base, &large_job()).await;
    let first = read_sse_until(events(base, &id, None).await, |e| e.event == "iteration").await;
    assert_eq!(first.last().unwrap().event, "iteration");
    id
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

/// Needs the optimiser. With the large job computing on both workers, a small job
/// reports its first cycle at once and succeeds while the large one still runs.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_small_job_computes_at_once_beside_a_large_one() {
    let _serial = SERIAL.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let s = server(dir.path(), 2).await;
    let _stop = s.server.jobs().shutdown_token().drop_guard();
    let large = start_large(&s.base).await;

    let submitted = Instant::now();
    let small = submit_ok(&s.base, &small_job()).await;
    let first = read_sse_until(events(&s.base, &small, None).await, |e| e.event == "iteration").await;
    let first_event = submitted.elapsed();
    assert_eq!(first.last().unwrap().event, "iteration");
    assert!(
        first_event < PROMPT,
        "the small job's first cycle came {first_event:?} after its submission, beside the large job"
    );
    let done = wait_finished(&s.base, &small).await;
    assert_eq!(done["status"], "succeeded", "{done}");
    // Long before the large one ends: it still has most of its k values to do.
    let l = get_job(&s.base, &large).await;
    assert_eq!(l["status"], "running", "{l}");
    assert!(l["progress"]["k_done"].as_u64().unwrap() < 50, "{}", l["progress"]);
    // And the small job's result is the one it gets alone (the scheduler changes when, not what).
    let alone = taskplace::domain::solve::solve(
        &taskplace::domain::spec::JobSpec::from_json(&small_job().to_string()).unwrap(),
        &taskplace::domain::solve::NoObserver,
    )
    .unwrap();
    assert_eq!(done["result"], serde_json::to_value(&alone).unwrap());
    cancel_large(&s.base, &large).await;
}

/// Evaluate, over REST and gRPC, answers at once beside the large job.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn evaluate_answers_at_once_beside_a_large_job() {
    let _serial = SERIAL.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let s = server(dir.path(), 2).await;
    let _stop = s.server.jobs().shutdown_token().drop_guard();
    let job = evaluate_job();
    let idle: Value = evaluate_rest(&s.base, &job).await.json().await.unwrap();
    let large = start_large(&s.base).await;

    for _ in 0..3 {
        let t = Instant::now();
        let r = evaluate_rest(&s.base, &job).await;
        let took = t.elapsed();
        assert_eq!(r.status(), 200);
        assert!(took < PROMPT, "REST evaluate took {took:?} beside the large job");
        let busy: Value = r.json().await.unwrap();
        assert_eq!(busy, idle, "the same evaluation, busy or not");

        let t = Instant::now();
        let g = evaluate_grpc(&s, &job).await.expect("gRPC evaluate answers");
        let took = t.elapsed();
        assert!(took < PROMPT, "gRPC Evaluate took {took:?} beside the large job");
        assert_eq!(g.f1, idle["f1"].as_f64().unwrap());
        assert_eq!(g.f2, idle["f2"].as_f64().unwrap());
    }
    cancel_large(&s.base, &large).await;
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
