//! Why a placement fails, through the service: evaluate's violations and summary over REST and gRPC, and
//! a job that is infeasible everywhere failing with `infeasible_everywhere` (needs the optimiser).

use serde_json::{Value, json};
use taskplace::api::grpc::pb;
use taskplace::api::grpc::pb::taskplace_client::TaskplaceClient;

use crate::common::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn evaluate_says_why_a_placement_fails_over_rest_and_grpc() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    // 0.5 m out the far samples leave the SCARA's reach.
    let job = small_job();
    let r: Value = http()
        .post(format!("{}/v1/evaluate?placement=0,0.5,0,0", s.base))
        .json(&job)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(r["feasible"], false);
    let samples = r["samples"].as_array().unwrap();
    let reach: Vec<f64> = samples
        .iter()
        .flat_map(|s| s["violations"].as_array().cloned().unwrap_or_default())
        .filter(|v| v["kind"] == "reach")
        .map(|v| v["value"].as_f64().unwrap())
        .collect();
    let s_e = r["s_e"].as_f64().unwrap();
    assert!(!reach.is_empty());
    assert!((reach.iter().sum::<f64>() - s_e).abs() <= 1e-12 * s_e);
    let failing = samples.iter().filter(|s| s.get("violations").is_some()).count();
    assert_eq!(r["summary"]["failing_samples"], json!(failing));
    assert_eq!(r["summary"]["by_kind"]["reach"], json!(reach.len()));
    assert_eq!(r["summary"]["worst"]["kind"], "reach");

    let mut c = TaskplaceClient::connect(s.base.clone()).await.unwrap();
    let g = c
        .evaluate(pb::EvaluateRequest {
            job: Some(pb_job(&job)),
            placement: Some(pb::Placement {
                beta: 0.0,
                dx: 0.5,
                dy: 0.0,
                dz: 0.0,
            }),
        })
        .await
        .unwrap()
        .into_inner();
    let summary = g.summary.unwrap();
    assert_eq!(summary.failing_samples as usize, failing);
    assert_eq!(summary.by_kind.unwrap().reach as usize, reach.len());
    let worst = summary.worst.unwrap();
    assert_eq!(worst.kind, pb::ViolationKind::Reach as i32);
    assert_eq!(worst.value, r["summary"]["worst"]["value"].as_f64().unwrap());
    let g_reach: Vec<f64> = g
        .samples
        .iter()
        .flat_map(|s| s.violations.iter())
        .filter(|v| v.kind == pb::ViolationKind::Reach as i32)
        .map(|v| v.value)
        .collect();
    assert_eq!(g_reach, reach);
    assert_eq!((g.s_v, g.s_t), (None, None));

    // A velocity limit the job counts: s_V and the violation, the same over both transports.
    let mut robot = serde_json::to_value(taskplace::domain::robot::Robot::builtin("scara").unwrap()).unwrap();
    for (j, v) in [1.0, 1.0, 0.05, 1.0].into_iter().enumerate() {
        robot["joints"][j]["velocity"] = json!(v);
    }
    let job = json!({
        "robot": robot,
        "task": {"path": [[0.0, 0.4, 0.0, -0.3], [1.0, 0.4, 0.0, -0.35], [2.0, 0.4, 0.0, -0.4]]},
        "epsilon": 0.001,
        "limits": {"velocity": true},
    });
    let r: Value = http()
        .post(format!("{}/v1/evaluate", s.base))
        .json(&job)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let g = c
        .evaluate(pb::EvaluateRequest {
            job: Some(pb_job(&job)),
            placement: None,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(g.s_v, r["s_v"].as_f64());
    assert!((g.s_v.unwrap() - 0.025).abs() < 1e-9, "{:?}", g.s_v);
    assert_eq!(r["samples"][1]["violations"][0]["kind"], "velocity");
    let v = &g.samples[1].violations[0];
    assert_eq!(
        (v.kind, v.joint, v.limit),
        (pb::ViolationKind::Velocity as i32, Some(2), 0.05)
    );
    s.server.shutdown().await.unwrap();
}

/// Needs the optimiser: its feasibility search runs out of evaluations without a feasible point.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_infeasible_everywhere_fails_with_its_code_over_rest_and_grpc() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let mut job = small_job();
    job["task"]["points"] = json!([[0.0, 3.0, 0.0, -0.3], [1.0, 3.1, 0.0, -0.3]]);
    job["optimizer"] = json!({"max_evaluations": 300});
    let id = submit_ok(&s.base, &job).await;
    let v = wait_finished(&s.base, &id).await;
    assert_eq!(v["status"], "failed", "{v}");
    assert_eq!(v["error"]["code"], "infeasible_everywhere", "{v}");
    let message = v["error"]["message"].as_str().unwrap();
    assert!(message.contains("closest to being met: reach"), "{message}");
    assert!(message.contains("first failing sample there"), "{message}");

    let mut c = TaskplaceClient::connect(s.base.clone()).await.unwrap();
    let got = c.get_job(pb::GetJobRequest { id }).await.unwrap().into_inner();
    let err = got.error.unwrap();
    assert_eq!(err.code, "infeasible_everywhere");
    assert_eq!(err.message, message);
    s.server.shutdown().await.unwrap();
}
