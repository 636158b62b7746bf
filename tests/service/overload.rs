//! Overload: more submissions than the queue holds, from many concurrent clients. A bounded number of
//! submissions on loopback (not a duration), so the test stops by itself in a few seconds.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use serde_json::Value;

use crate::common::*;

const CLIENTS: usize = 16;
const SUBMISSIONS: usize = 240;
const CAPACITY: u64 = 8;

/// One answer to `POST /v1/jobs`.
struct Answer {
    status: u16,
    retry_after: Option<String>,
    body: Value,
}

fn queue_depth(metrics: &str) -> u64 {
    metrics
        .lines()
        .find_map(|l| l.strip_prefix("taskplace_queue_depth "))
        .and_then(|v| v.trim().parse::<f64>().ok())
        .unwrap_or_else(|| panic!("no taskplace_queue_depth in\n{metrics}")) as u64
}

/// Needs the optimiser (the accepted jobs must succeed): 240 submissions of a small job from 16
/// concurrent clients against a queue of 8 and one running job. Some are refused with 429, Retry-After
/// and `queue_full`; none gets a 5xx; the queue never holds more than 8 jobs (sampled throughout through
/// the list and /metrics); every accepted job succeeds; the server is still ready afterwards.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn overload_is_refused_with_429_and_the_queue_stays_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&dir.path().join("t.db"));
    cfg.jobs.queue_capacity = CAPACITY;
    cfg.jobs.max_running = 1;
    let s = start(cfg).await;
    let retry_after = s.server.jobs().config().retry_after_secs.to_string();

    // Watch the queue while the clients submit.
    let stop = Arc::new(AtomicBool::new(false));
    let monitor = {
        let (base, stop) = (s.base.clone(), stop.clone());
        tokio::spawn(async move {
            let c = http();
            let (mut samples, mut most) = (0u32, 0u64);
            loop {
                let last = stop.load(Ordering::SeqCst);
                let r = c
                    .get(format!("{base}/v1/jobs?status=queued&limit=200"))
                    .send()
                    .await
                    .unwrap();
                assert_eq!(r.status(), 200);
                let listed = r.json::<Value>().await.unwrap()["jobs"].as_array().unwrap().len() as u64;
                let m = c.get(format!("{base}/metrics")).send().await.unwrap();
                assert_eq!(m.status(), 200);
                let depth = queue_depth(&m.text().await.unwrap());
                most = most.max(listed).max(depth);
                samples += 1;
                if last {
                    return (samples, most);
                }
            }
        })
    };

    let next = Arc::new(AtomicUsize::new(0));
    let clients: Vec<_> = (0..CLIENTS)
        .map(|_| {
            let (base, next) = (s.base.clone(), next.clone());
            tokio::spawn(async move {
                let c = http();
                let job = small_job();
                let mut answers = Vec::new();
                while next.fetch_add(1, Ordering::SeqCst) < SUBMISSIONS {
                    let r = c.post(format!("{base}/v1/jobs")).json(&job).send().await.unwrap();
                    answers.push(Answer {
                        status: r.status().as_u16(),
                        retry_after: r.headers().get("retry-after").map(|v| v.to_str().unwrap().to_string()),
                        body: r.json().await.unwrap_or(Value::Null),
                    });
                }
                answers
            })
        })
        .collect();
    let mut answers = Vec::new();
    for c in clients {
        answers.extend(
            tokio::time::timeout(GUARD, c)
                .await
                .expect("the clients finish")
                .unwrap(),
        );
    }
    stop.store(true, Ordering::SeqCst);
    let (samples, most) = tokio::time::timeout(GUARD, monitor).await.unwrap().unwrap();
    assert_eq!(answers.len(), SUBMISSIONS);

    let mut accepted = Vec::new();
    let mut rejected = 0;
    for a in &answers {
        assert!(a.status < 500, "a 5xx under load: {} {}", a.status, a.body);
        match a.status {
            202 => {
                assert_eq!(a.body["status"], "queued", "{}", a.body);
                accepted.push(a.body["id"].as_str().unwrap().to_string());
            }
            429 => {
                rejected += 1;
                assert_eq!(a.retry_after.as_deref(), Some(retry_after.as_str()), "{}", a.body);
                assert_eq!(a.body["error"]["code"], "queue_full", "{}", a.body);
            }
            other => panic!("unexpected {other}: {}", a.body),
        }
    }
    assert!(rejected > 0, "the queue never filled: {} accepted", accepted.len());
    assert!(accepted.len() >= CAPACITY as usize, "{} accepted", accepted.len());
    assert!(samples > 0);
    assert!(
        most <= CAPACITY,
        "{most} jobs queued, more than the capacity {CAPACITY}"
    );

    // Every accepted job runs to success.
    for id in &accepted {
        let wait = async {
            loop {
                let job = get_job(&s.base, id).await;
                match job["status"].as_str().unwrap() {
                    "queued" | "running" => tokio::time::sleep(Duration::from_millis(20)).await,
                    _ => return job,
                }
            }
        };
        let job = tokio::time::timeout(GUARD, wait)
            .await
            .expect("an accepted job finishes");
        assert_eq!(job["status"], "succeeded", "{job}");
    }
    let r = http().get(format!("{}/readyz", s.base)).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let m = http().get(format!("{}/metrics", s.base)).send().await.unwrap();
    assert_eq!(queue_depth(&m.text().await.unwrap()), 0);
    s.server.shutdown().await.unwrap();
}
