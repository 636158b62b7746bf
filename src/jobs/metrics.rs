//! Prometheus metrics: counters and histograms recorded as things happen, gauges read from the store at
//! scrape time (so every replica reports the shared queue).

use std::sync::OnceLock;

use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};

use crate::store::model::{JobStatus, StatusCounts};

pub const SUBMITTED: &str = "taskplace_jobs_submitted_total";
pub const REJECTED: &str = "taskplace_jobs_rejected_total";
pub const FINISHED: &str = "taskplace_jobs_finished_total";
pub const EVALUATIONS: &str = "taskplace_evaluations_total";
pub const EVALUATIONS_ABANDONED: &str = "taskplace_evaluations_abandoned_total";
pub const DURATION: &str = "taskplace_job_duration_seconds";
pub const JOBS: &str = "taskplace_jobs";
pub const QUEUE_DEPTH: &str = "taskplace_queue_depth";
pub const QUEUE_CAPACITY: &str = "taskplace_queue_capacity";
pub const RUNNING: &str = "taskplace_running_jobs";
pub const STORE_ERRORS: &str = "taskplace_store_errors_total";
pub const AUTH_FAILURES: &str = "taskplace_auth_failures_total";
pub const LEASES_EXPIRED: &str = "taskplace_leases_expired_total";
pub const LEASES_LOST: &str = "taskplace_leases_lost_total";

static HANDLE: OnceLock<Option<PrometheusHandle>> = OnceLock::new();

/// The process-wide recorder (installed once; several servers in one test process share it).
fn handle() -> Option<&'static PrometheusHandle> {
    HANDLE
        .get_or_init(|| {
            let recorder = PrometheusBuilder::new()
                .set_buckets_for_metric(
                    Matcher::Full(DURATION.to_string()),
                    &[0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0],
                )
                .ok()?
                .build_recorder();
            let handle = recorder.handle();
            metrics::set_global_recorder(recorder).ok()?;
            describe();
            Some(handle)
        })
        .as_ref()
}

fn describe() {
    metrics::describe_counter!(SUBMITTED, "Jobs accepted");
    metrics::describe_counter!(REJECTED, "Jobs refused, by reason");
    metrics::describe_counter!(FINISHED, "Jobs that reached a terminal state, by status");
    metrics::describe_counter!(EVALUATIONS, "Objective evaluations of finished k values");
    metrics::describe_counter!(
        EVALUATIONS_ABANDONED,
        "Evaluations (POST /v1/evaluate, Evaluate) stopped before their end because their caller had gone"
    );
    metrics::describe_histogram!(DURATION, metrics::Unit::Seconds, "Run time of finished jobs, by status");
    metrics::describe_gauge!(JOBS, "Jobs in the store, by status");
    metrics::describe_gauge!(QUEUE_DEPTH, "Queued jobs");
    metrics::describe_gauge!(QUEUE_CAPACITY, "Most queued jobs accepted");
    metrics::describe_gauge!(RUNNING, "Running jobs");
    metrics::describe_counter!(
        STORE_ERRORS,
        "Store operations of running jobs that failed (and are retried), by operation"
    );
    metrics::describe_counter!(
        LEASES_EXPIRED,
        "Running jobs this replica took back because their lease expired, by what became of them"
    );
    metrics::describe_counter!(
        LEASES_LOST,
        "Runs on this replica stopped because their lease had expired and was taken back"
    );
    metrics::describe_counter!(
        AUTH_FAILURES,
        "Requests refused for a missing or invalid API key, by reason"
    );
}

/// Make sure the recorder is installed before anything is recorded.
pub fn init() {
    let _ = handle();
}

/// Render the Prometheus text exposition, with the store's counts as gauges.
pub fn render(counts: &StatusCounts, queue_capacity: u64) -> String {
    let Some(h) = handle() else {
        return String::new();
    };
    for s in JobStatus::ALL {
        metrics::gauge!(JOBS, "status" => s.as_str()).set(counts.get(s) as f64);
    }
    metrics::gauge!(QUEUE_DEPTH).set(counts.queued as f64);
    metrics::gauge!(RUNNING).set(counts.running as f64);
    metrics::gauge!(QUEUE_CAPACITY).set(queue_capacity as f64);
    h.run_upkeep();
    h.render()
}
