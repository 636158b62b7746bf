//! `optimizer.share_k` through the service: submitted over gRPC, read over REST and gRPC.

use taskplace::api::grpc::pb;
use taskplace::domain::spec::OptimizerSpec;

use crate::common::*;

/// Needs the optimiser: experiment 2 at seed 4 with the paper's search otherwise (12 directions, no
/// restarts), where two k values' own searches end above a point another k's search saw (the domain's
/// unit test checks the values; this checks the contracts, and that what each k's unit saw goes through
/// the store to the job's end).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shared_optima_say_where_they_come_from_over_rest_and_grpc() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(config(&dir.path().join("t.db"))).await;
    let path = format!("{}/examples/experiment2.json", env!("CARGO_MANIFEST_DIR"));
    let mut job: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    job["optimizer"] = serde_json::to_value(OptimizerSpec::paper_method()).unwrap();
    job["optimizer"]["seed"] = 4.into();
    job["optimizer"]["share_k"] = true.into();
    let mut c = client(&s).await;
    let id = c
        .submit_job(pb::SubmitJobRequest {
            job: Some(pb_job(&job)),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner()
        .id;
    let rest = wait_finished(&s.base, &id).await;
    assert_eq!(rest["status"], "succeeded", "{rest}");
    assert_eq!(
        rest["spec"]["optimizer"]["share_k"], true,
        "the job as stored keeps the option"
    );
    let per_k = rest["result"]["per_k"].as_array().unwrap();
    let reference = &rest["result"]["reference"];
    let (f1_0, f2_0) = (reference["f1"].as_f64().unwrap(), reference["f2"].as_f64().unwrap());
    // Eq. 10 with this k's weights, from a result's f1 and f2.
    let f3 = |o: &serde_json::Value, k: f64| {
        k * f1_0 / o["f1"].as_f64().unwrap() + (1.0 - k) * o["f2"].as_f64().unwrap() / f2_0
    };
    let shared: Vec<(f64, f64)> = per_k
        .iter()
        .filter_map(|o| Some((o["k"].as_f64()?, o.get("shared_from")?.as_f64()?)))
        .collect();
    assert!(shared.len() >= 2, "{shared:?}");
    for &(k, from) in &shared {
        let donor = per_k.iter().find(|o| o["k"].as_f64() == Some(from)).unwrap();
        let me = per_k.iter().find(|o| o["k"].as_f64() == Some(k)).unwrap();
        assert_ne!(from, k);
        // What k = `from` saw includes its own optimum, and the k's minimisation from there only descends.
        assert!(
            me["f3"].as_f64().unwrap() <= f3(donor, k) * (1.0 + 1e-12),
            "k = {k}: not at or below k = {from}'s optimum by its own f3"
        );
        assert!(me.get("seen").is_none(), "what a unit saw stays inside the job");
    }
    let got = c.get_job(pb::GetJobRequest { id }).await.unwrap().into_inner();
    let typed: Vec<(f64, f64)> = got
        .result
        .unwrap()
        .per_k
        .iter()
        .filter_map(|o| Some((o.k, o.shared_from?)))
        .collect();
    assert_eq!(typed, shared);
    s.server.shutdown().await.unwrap();
}
