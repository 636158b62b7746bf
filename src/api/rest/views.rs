//! The JSON shapes of the REST API.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::domain::robot::Robot;
use crate::domain::solve::SolveResult;
use crate::domain::spec::JobSpec;
use crate::store::model::{JobFailure, JobProgress, JobRecord, JobStatus};

/// A job: its summary (status, progress, failure) with its document and, once it succeeded, its result.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobView {
    #[serde(flatten)]
    pub summary: JobSummary,
    /// The job document as accepted.
    #[schema(value_type = JobSpec)]
    pub spec: serde_json::Value,
    /// The optimiser's result, for `succeeded`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<SolveResult>)]
    pub result: Option<serde_json::Value>,
    /// A cancellation was asked for.
    pub cancel_requested: bool,
    /// Runs started (more than 1 after a restart interrupted it).
    pub attempts: u32,
    /// The submission's Idempotency-Key, if it had one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub idempotency_key: Option<String>,
}

impl From<JobRecord> for JobView {
    fn from(mut r: JobRecord) -> Self {
        let result = r.result.take().map(|v| current_shape(v, r.schema_version));
        let spec = std::mem::take(&mut r.spec);
        let (cancel_requested, attempts, idempotency_key) = (r.cancel_requested, r.attempts, r.idempotency_key.take());
        JobView {
            summary: JobSummary::from(r),
            spec,
            result,
            cancel_requested,
            attempts,
            idempotency_key,
        }
    }
}

/// A result of schema version 1 names each k's termination `stopped` (with `cycle_cap`,
/// `evaluation_cap`): it is shown in today's shape, read through the domain type, which takes both. Only
/// such results are converted, so a current one is passed on untouched.
fn current_shape(v: serde_json::Value, schema_version: i64) -> serde_json::Value {
    if schema_version >= 2 {
        return v;
    }
    match serde_json::from_value::<SolveResult>(v.clone()) {
        Ok(r) => serde_json::to_value(r).unwrap_or(v),
        Err(_) => v,
    }
}

/// A job in a list: everything but the document and the result.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobSummary {
    pub id: String,
    pub status: JobStatus,
    /// RFC 3339 UTC.
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub progress: JobProgress,
    /// Why it failed, for `failed`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<JobFailure>,
}

impl From<JobRecord> for JobSummary {
    fn from(r: JobRecord) -> Self {
        JobSummary {
            id: r.id,
            status: r.status,
            created_at: r.created_at,
            started_at: r.started_at,
            finished_at: r.finished_at,
            progress: r.progress,
            error: r.error,
        }
    }
}

/// One page of jobs, newest first.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobList {
    pub jobs: Vec<JobSummary>,
    /// Pass as `cursor` for the next page; absent on the last page.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub next_cursor: Option<String>,
}

/// A built-in robot in the list.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct RobotSummary {
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// The number of joints: the degrees of freedom.
    pub joints: usize,
    /// The sum of the link lengths from the base to the tool point (m): an upper bound on the reach.
    pub reach: f64,
    /// Where the model's data come from, and their licence.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// The arm's maker; absent for a model of no one's product.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vendor: Option<String>,
    /// The moving links' masses summed (kg): the arm without its fixed base.
    pub mass: f64,
    /// The maker's rated payload (kg), where published.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub payload: Option<f64>,
}

impl From<&Robot> for RobotSummary {
    fn from(r: &Robot) -> Self {
        RobotSummary {
            name: r.name.clone(),
            description: r.description.clone(),
            joints: r.dof(),
            reach: r.reach(),
            source: r.source.clone(),
            vendor: r.vendor.clone(),
            mass: r.mass(),
            payload: r.payload,
        }
    }
}

#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct RobotList {
    pub robots: Vec<RobotSummary>,
}

/// Health and readiness.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct HealthBody {
    /// `ok` (alive) or `ready` (the store answers).
    pub status: String,
}

/// A ticket for a job's event stream.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct EventTicket {
    pub ticket: String,
    /// The stream's URL with the ticket, relative to the server.
    pub events_url: String,
    /// When the ticket stops opening streams (RFC 3339 UTC); absent on a server without keys.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expires_at: Option<String>,
}

/// One Server-Sent Event of a job's stream, as an event-stream parser reads it.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct SseEvent {
    /// The event's sequence number in the job's log (1, 2, …); absent on an `error` event.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub id: Option<String>,
    /// `iteration`, `k_done` or `status`; `error` when the stream broke (its `data` is an ErrorBody).
    pub event: String,
    /// The JSON of an IterationEvent, a KOptimum, a StatusChange or an ErrorBody, as `event` says.
    pub data: String,
}

/// The queue at a glance: what `/metrics` has as gauges, as JSON for a console.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct QueueView {
    /// Jobs waiting to run, over every API key.
    pub queued: u64,
    /// Jobs computing now.
    pub running: u64,
    /// Most queued jobs this server accepts (`--queue-capacity`).
    pub queue_capacity: u64,
    /// Most jobs computing at once (`--max-running`).
    pub max_running: u64,
    /// Finished jobs, by how they ended.
    pub succeeded: u64,
    pub failed: u64,
    pub cancelled: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::solve::{NoObserver, solve};

    #[test]
    fn a_result_stored_before_the_termination_rename_is_shown_in_todays_shape() {
        let mut spec: serde_json::Value =
            serde_json::from_str(include_str!("../../../examples/experiment1.json")).unwrap();
        spec["k"] = serde_json::json!([0.5]);
        spec["optimizer"] = serde_json::json!({"max_cycles": 1});
        let r = solve(&crate::domain::error::from_json_value(spec).unwrap(), &NoObserver).unwrap();
        let now = serde_json::to_value(&r).unwrap();
        assert_eq!(now["per_k"][0]["termination"], "max_cycles");
        // As stored before: `stopped`, with the old name, in per_k and in the best optimum.
        let mut before = now.clone();
        for path in ["/per_k/0", "/best"] {
            let o = before.pointer_mut(path).unwrap().as_object_mut().unwrap();
            o.remove("termination");
            o.insert("stopped".into(), serde_json::json!("cycle_cap"));
        }
        assert_eq!(current_shape(before.clone(), 1), now);
        assert_eq!(
            current_shape(now.clone(), 1),
            now,
            "a version 1 row in today's shape reads the same"
        );
        assert_eq!(
            current_shape(before.clone(), 2),
            before,
            "a current row is passed on untouched"
        );
    }
}
