//! Starting servers and talking to them.

use std::path::Path;
use std::time::Duration;

use futures::StreamExt;
use serde_json::{Value, json};
use taskplace::api::grpc::convert;
use taskplace::api::grpc::pb;
use taskplace::api::grpc::pb::taskplace_client::TaskplaceClient;
use taskplace::domain::spec::JobSpec;
use taskplace::jobs::JobsConfig;
use taskplace::server::{Server, ServerConfig};
use tonic::transport::Channel;

/// A bound on any single wait of a test, so that a bug fails the test instead of hanging it. Not a
/// timing assertion: the tests never depend on how fast anything is.
pub const GUARD: Duration = Duration::from_secs(120);

pub struct TestServer {
    pub server: Server,
    pub base: String,
}

pub fn config(db: &Path) -> ServerConfig {
    ServerConfig {
        addr: "127.0.0.1:0".parse().unwrap(),
        database_url: format!("sqlite://{}", db.display()),
        jobs: JobsConfig {
            workers: 2,
            max_running: 1,
            queue_capacity: 16,
            retry_after_secs: 7,
            ..JobsConfig::default()
        },
        ..ServerConfig::default()
    }
}

pub async fn start(config: ServerConfig) -> TestServer {
    let server = Server::bind(config).await.expect("server starts");
    let addr = server.local_addr();
    TestServer {
        server,
        base: format!("http://{addr}"),
    }
}

pub fn http() -> reqwest::Client {
    reqwest::Client::builder().build().unwrap()
}

/// A job document of `examples/`.
pub fn example(name: &str) -> Value {
    let path = format!("{}/examples/{name}.json", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Experiment 1 reduced to one k and two tunneling cycles: a job of a moment.
pub fn small_job() -> Value {
    let mut v = example("experiment1");
    v["k"] = json!([0.5]);
    v["optimizer"] = json!({"max_cycles": 2, "seed": 7});
    v
}

/// `optimizer` with the paper's method where the job defaults differ from it
/// (`OptimizerSpec::paper_method`).
pub fn paper_method(mut optimizer: Value) -> Value {
    let paper = serde_json::to_value(taskplace::domain::spec::OptimizerSpec::paper_method()).unwrap();
    for (name, value) in paper.as_object().unwrap() {
        optimizer[name] = value.clone();
    }
    optimizer
}

/// Experiment 3 with every k and many cycles, with the paper's tunneling (12 start directions, no
/// restarts, independent k values), which takes more evaluations than the job defaults. A running k
/// that must still run when a request reaches it needs [`long_running_job`].
pub fn big_job() -> Value {
    let mut v = example("experiment3");
    v["optimizer"] = paper_method(json!({"max_cycles": 10000, "patience": 1000, "seed": 1}));
    v
}

/// [`big_job`] with ten times the samples (N = 540), so ten times the work per evaluation: each k runs
/// for well over half a second in the dev profile (measured: 7.2 s of CPU for the 11), ten times what
/// [`big_job`]'s take whatever the searches' own speed. For the tests that cancel a running k:
/// [`big_job`]'s k values end in about 60 ms (0.69 s of CPU for the 11), so that with it
/// `rest::cancelling_a_running_job` can see k values end before the cancellation reaches them and none
/// cut by it.
pub fn long_running_job() -> Value {
    let mut v = big_job();
    v["task"]["samples"] = json!(540);
    v
}

/// One Server-Sent Event.
#[derive(Debug, Clone, PartialEq)]
pub struct Sse {
    pub id: Option<u64>,
    pub event: String,
    pub data: Value,
}

/// Read a whole SSE response until the server ends it.
pub async fn read_sse(resp: reqwest::Response) -> Vec<Sse> {
    let mut out = Vec::new();
    let mut stream = resp.bytes_stream();
    let mut buf = String::new();
    let collect = async {
        while let Some(chunk) = stream.next().await {
            buf.push_str(&String::from_utf8_lossy(&chunk.expect("stream chunk")));
            while let Some(end) = buf.find("\n\n") {
                let block: String = buf.drain(..end + 2).collect();
                if let Some(ev) = parse_block(&block) {
                    out.push(ev);
                }
            }
        }
    };
    tokio::time::timeout(GUARD, collect)
        .await
        .expect("the event stream ends");
    out
}

/// Read SSE events until `stop` says so, then drop the connection.
pub async fn read_sse_until(resp: reqwest::Response, mut stop: impl FnMut(&Sse) -> bool) -> Vec<Sse> {
    let mut out = Vec::new();
    let mut stream = resp.bytes_stream();
    let mut buf = String::new();
    let collect = async {
        while let Some(chunk) = stream.next().await {
            buf.push_str(&String::from_utf8_lossy(&chunk.expect("stream chunk")));
            while let Some(end) = buf.find("\n\n") {
                let block: String = buf.drain(..end + 2).collect();
                if let Some(ev) = parse_block(&block) {
                    let done = stop(&ev);
                    out.push(ev);
                    if done {
                        return;
                    }
                }
            }
        }
    };
    tokio::time::timeout(GUARD, collect)
        .await
        .expect("the awaited event arrives");
    out
}

/// One SSE block (the lines between blank lines), if it holds a field.
pub fn parse_block(block: &str) -> Option<Sse> {
    let (mut id, mut event, mut data) = (None, String::from("message"), String::new());
    let mut any = false;
    for line in block.lines() {
        if let Some(v) = line.strip_prefix("id:") {
            id = v.trim().parse().ok();
            any = true;
        } else if let Some(v) = line.strip_prefix("event:") {
            event = v.trim().to_string();
            any = true;
        } else if let Some(v) = line.strip_prefix("data:") {
            data.push_str(v.strip_prefix(' ').unwrap_or(v));
            any = true;
        }
    }
    any.then(|| Sse {
        id,
        event,
        data: serde_json::from_str(&data).unwrap_or(Value::String(data)),
    })
}

pub async fn submit(base: &str, job: &Value) -> reqwest::Response {
    http().post(format!("{base}/v1/jobs")).json(job).send().await.unwrap()
}

pub async fn submit_ok(base: &str, job: &Value) -> String {
    let r = submit(base, job).await;
    assert_eq!(r.status(), 202, "{:?}", r.text().await);
    let v: Value = r.json().await.unwrap();
    v["id"].as_str().unwrap().to_string()
}

pub async fn events(base: &str, id: &str, last_event_id: Option<u64>) -> reqwest::Response {
    let mut req = http().get(format!("{base}/v1/jobs/{id}/events"));
    if let Some(l) = last_event_id {
        req = req.header("Last-Event-ID", l.to_string());
    }
    let r = req.send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream"),
        "{:?}",
        r.headers()
    );
    r
}

/// Follow a job's events to its end; returns them.
pub async fn follow(base: &str, id: &str) -> Vec<Sse> {
    read_sse(events(base, id, None).await).await
}

pub async fn get_job(base: &str, id: &str) -> Value {
    get_json(&format!("{base}/v1/jobs/{id}")).await
}

/// `GET url`, which must answer 200 with JSON.
pub async fn get_json(url: &str) -> Value {
    let r = http().get(url).send().await.unwrap();
    assert_eq!(r.status(), 200, "GET {url}");
    r.json().await.unwrap()
}

pub fn status_of(ev: &Sse) -> Option<&str> {
    (ev.event == "status").then(|| ev.data["status"].as_str()).flatten()
}

/// Poll a job until it reaches a terminal status; returns it.
pub async fn wait_finished(base: &str, id: &str) -> Value {
    let deadline = tokio::time::Instant::now() + GUARD;
    loop {
        let v = get_job(base, id).await;
        if matches!(v["status"].as_str(), Some("succeeded" | "failed" | "cancelled")) {
            return v;
        }
        assert!(tokio::time::Instant::now() < deadline, "job {id} did not finish: {v}");
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}

/// A gRPC request carrying `authorization: Bearer KEY`.
pub fn with_key<T>(message: T, key: &str) -> tonic::Request<T> {
    let mut r = tonic::Request::new(message);
    r.metadata_mut()
        .insert("authorization", format!("Bearer {key}").parse().unwrap());
    r
}

/// A gRPC client of the server.
pub async fn client(s: &TestServer) -> TaskplaceClient<Channel> {
    TaskplaceClient::connect(s.base.clone()).await.expect("gRPC connects")
}

/// A job document as the typed gRPC message.
pub fn pb_job(v: &Value) -> pb::JobSpec {
    convert::pb_job_spec(&JobSpec::from_json(&v.to_string()).unwrap())
}

/// A job's iteration events as recorded, however many attempts ran it: per k, each event once and in the
/// search's order (`step` rises), and every cycle's end there (cycles 1 to the k's `cycles`, once each),
/// while steps between them may be skipped by the rate limit. Returns the number of cycle ends, which
/// `progress.cycles` must equal.
pub fn check_iteration_log(evs: &[Sse], result: &Value) -> usize {
    let mut last_step: std::collections::BTreeMap<u64, u64> = Default::default();
    let mut ends: std::collections::BTreeMap<u64, Vec<u64>> = Default::default();
    for e in evs.iter().filter(|e| e.event == "iteration") {
        let k = e.data["k_index"].as_u64().unwrap();
        let step = e.data["step"].as_u64().unwrap();
        if let Some(&s) = last_step.get(&k) {
            assert!(
                step > s,
                "k {k}: step {step} after step {s}: recorded twice or out of order: {e:?}"
            );
        }
        last_step.insert(k, step);
        if e.data["cycle_end"] == true && e.data["phase"] != "feasibility" {
            ends.entry(k).or_default().push(e.data["cycle"].as_u64().unwrap());
        }
    }
    for o in result["per_k"].as_array().unwrap() {
        let k = o["k_index"].as_u64().unwrap();
        let want: Vec<u64> = (1..=o["cycles"].as_u64().unwrap()).collect();
        assert_eq!(ends.get(&k), Some(&want), "k {k}: the cycle ends recorded");
    }
    let feasibility = evs
        .iter()
        .filter(|e| e.event == "iteration" && e.data["phase"] == "feasibility")
        .count();
    ends.values().map(Vec::len).sum::<usize>() + feasibility
}

/// The Prometheus text of `GET /metrics`.
pub async fn metrics_text(base: &str) -> String {
    http()
        .get(format!("{base}/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}

/// POST `body` as JSON to `url`: the answer's status and its JSON.
pub async fn post_json(url: &str, body: &Value) -> (reqwest::StatusCode, Value) {
    let r = http().post(url).json(body).send().await.unwrap();
    (r.status(), r.json().await.unwrap())
}

/// Submit a study and expect 202; its view.
pub async fn submit_study(base: &str, study: &Value) -> Value {
    let (status, v) = post_json(&format!("{base}/v1/studies"), study).await;
    assert_eq!(status, 202, "{v}");
    v
}

/// Poll a study until it has ended; its view.
pub async fn wait_study(base: &str, id: &str) -> Value {
    let deadline = tokio::time::Instant::now() + GUARD;
    loop {
        let v = get_json(&format!("{base}/v1/studies/{id}")).await;
        if matches!(v["status"].as_str(), Some("succeeded" | "cancelled")) {
            return v;
        }
        assert!(tokio::time::Instant::now() < deadline, "study {id} did not end: {v}");
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}
