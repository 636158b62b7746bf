//! An evaluation whose caller has gone (a REST client that hung up, a gRPC deadline that passed) stops at
//! its next sample and frees its place on the evaluate lane, instead of computing an answer nobody reads.

use std::time::Duration;

use serde_json::{Value, json};

use crate::common::*;

/// Evaluations stopped because their caller had gone, as `/metrics` counts them (every server of this
/// test process shares the counter).
async fn abandoned(base: &str) -> u64 {
    metrics_text(base)
        .await
        .lines()
        .find_map(|l| l.strip_prefix("taskplace_evaluations_abandoned_total "))
        .map_or(0, |n| n.trim().parse().unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_evaluation_whose_caller_hung_up_stops_and_frees_its_lane() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(&dir.path().join("t.db"));
    cfg.jobs.max_evaluates = 1;
    cfg.jobs.limits.max_samples = 10_000;
    let s = start(cfg).await;
    // The glue bead with its orientation requirement at 10,000 samples: tens of milliseconds of pose IK,
    // far longer than the client waits below.
    let mut big: Value = serde_json::from_str(include_str!("../../examples/ur5e-glue-bead.json")).unwrap();
    big["task"]["samples"] = json!(10_000);
    let url = format!("{}/v1/evaluate", s.base);

    let before = abandoned(&s.base).await;
    let mut stopped = false;
    // The client hangs up after a few milliseconds; if that was before the server even started (or after
    // it answered), try again, waiting a little longer.
    for wait_ms in 2..20 {
        let r = http()
            .post(&url)
            .json(&big)
            .timeout(Duration::from_millis(wait_ms))
            .send()
            .await;
        if r.is_ok() {
            continue;
        }
        let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
        while tokio::time::Instant::now() < deadline && abandoned(&s.base).await == before {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        if abandoned(&s.base).await > before {
            stopped = true;
            break;
        }
    }
    assert!(stopped, "no evaluation was stopped when its client hung up");
    // The lane (one place) is free: the next evaluation is answered, not refused as busy.
    let r = http().post(&url).json(&small_job()).send().await.unwrap();
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
}
