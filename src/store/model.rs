//! What the store keeps and the job service hands out: job records, their status, progress and events.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// Where a job is in its life. `succeeded`, `failed` and `cancelled` are terminal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub const ALL: [JobStatus; 5] = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::Succeeded,
        JobStatus::Failed,
        JobStatus::Cancelled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    pub fn parse(s: &str) -> Option<JobStatus> {
        JobStatus::ALL.into_iter().find(|v| v.as_str() == s)
    }

    pub fn is_terminal(self) -> bool {
        matches!(self, JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled)
    }
}

impl std::fmt::Display for JobStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// How far a job has got. Updated as its events are recorded.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobProgress {
    /// Number of k values of the job.
    pub k_total: u32,
    /// k values finished so far.
    pub k_done: u32,
    /// Tunneling cycles recorded so far, over every k.
    pub cycles: u64,
    /// Objective evaluations so far (the latest count of each k, summed).
    pub evaluations: u64,
    /// Lowest f4 over every k so far.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_f4: Option<f64>,
}

/// Why a job failed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobFailure {
    /// `infeasible_everywhere` (no placement in the bounds meets every constraint; the message says
    /// which was closest and where), `infeasible`, `degenerate_reference`, `invalid_input`,
    /// `unknown_robot`, `timeout`, `abandoned` (every replica that ran it lost its lease, `--max-attempts`
    /// times) or `internal`.
    pub code: String,
    pub message: String,
    /// The offending field of the job document, for `invalid_input`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// What the run had found when it stopped, for `timeout`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_so_far: Option<BestSoFar>,
}

impl JobFailure {
    pub fn new(code: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            code: code.into(),
            message: message.into(),
            field: None,
            best_so_far: None,
        }
    }
}

/// The best placement a stopped run had found: the k values it finished, and the lowest f4 of the
/// cycles it recorded (finished or not).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct BestSoFar {
    /// The optima of the k values that finished, by k index.
    pub per_k: Vec<crate::domain::solve::KOptimum>,
    /// The lowest f4 recorded, over every k, finished or not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best: Option<BestPlacement>,
}

/// One placement with its objective values, from the progress of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct BestPlacement {
    pub k_index: usize,
    pub k: f64,
    pub placement: crate::domain::task::Placement,
    pub f3: f64,
    pub f4: f64,
}

/// A job as the store keeps it. `spec` and `result` are the JSON documents of the domain.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    pub id: String,
    /// Submission order (the queue's order and the list cursor).
    pub seq: i64,
    pub status: JobStatus,
    pub spec: serde_json::Value,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub progress: JobProgress,
    pub result: Option<serde_json::Value>,
    pub error: Option<JobFailure>,
    pub cancel_requested: bool,
    /// How many times a worker has started it (more than 1 after a restart interrupted it).
    pub attempts: u32,
    /// The name of the API key that submitted it (`""` without keys).
    pub owner: String,
    /// The submission's `Idempotency-Key`, if it had one.
    pub idempotency_key: Option<String>,
    /// The shape of `result` and `error` ([`SCHEMA_VERSION`] for a row this version wrote).
    pub schema_version: i64,
    /// The job's reference document (the jobs layer's `StoredReference`), once its holder has opened its
    /// k values.
    pub reference: Option<serde_json::Value>,
}

/// The shape of the JSON documents the store keeps for a job (`result`, `error`) and for each k value
/// (its `KOutcome` or failure), recorded with every row written, so that code reading an older shape
/// names the version it reads:
/// - 1: rows written before versions were recorded. A k's termination is named `stopped` (with
///   `cycle_cap` and `evaluation_cap` for today's `max_cycles` and `max_evaluations`), and a k value's
///   outcome may be a bare `KOptimum`, with nothing seen for other k values.
/// - 2: the current shape.
pub const SCHEMA_VERSION: i64 = 2;

/// The kinds of event of a job's log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// An accepted step or a cycle's end of one k's search (data: `IterationEvent`).
    Iteration,
    /// A k finished (data: `KOptimum`).
    KDone,
    /// The job changed status (data: `StatusChange`).
    Status,
}

impl EventKind {
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::Iteration => "iteration",
            EventKind::KDone => "k_done",
            EventKind::Status => "status",
        }
    }

    pub fn parse(s: &str) -> Option<EventKind> {
        [EventKind::Iteration, EventKind::KDone, EventKind::Status]
            .into_iter()
            .find(|v| v.as_str() == s)
    }
}

/// The data of a `status` event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StatusChange {
    pub status: JobStatus,
    /// Why, when it is not obvious (a failure's message, a requeue after a restart).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The failure, for `failed`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<JobFailure>,
}

impl StatusChange {
    pub fn new(status: JobStatus) -> Self {
        Self {
            status,
            reason: None,
            error: None,
        }
    }
    pub fn with_reason(mut self, reason: impl Into<String>) -> Self {
        self.reason = Some(reason.into());
        self
    }
}

/// An event to append to a job's log.
#[derive(Debug, Clone, PartialEq)]
pub struct NewEvent {
    pub kind: EventKind,
    pub data: serde_json::Value,
}

impl NewEvent {
    pub fn status(change: &StatusChange) -> Self {
        Self {
            kind: EventKind::Status,
            data: serde_json::to_value(change).expect("status changes serialise"),
        }
    }
}

/// An event of a job's log, with its per-job sequence number (1, 2, …).
#[derive(Debug, Clone, PartialEq)]
pub struct StoredEvent {
    pub job_id: String,
    pub seq: u64,
    pub kind: EventKind,
    pub data: serde_json::Value,
    pub created_at: String,
}

impl StoredEvent {
    /// The status this event moves the job to, for a `status` event.
    pub fn status(&self) -> Option<JobStatus> {
        if self.kind != EventKind::Status {
            return None;
        }
        self.data
            .get("status")
            .and_then(|s| s.as_str())
            .and_then(JobStatus::parse)
    }

    pub fn is_terminal(&self) -> bool {
        self.status().is_some_and(JobStatus::is_terminal)
    }
}

/// How a run ended, as recorded.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Succeeded(serde_json::Value),
    Failed(JobFailure),
    Cancelled,
}

/// Jobs per status.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StatusCounts {
    pub queued: u64,
    pub running: u64,
    pub succeeded: u64,
    pub failed: u64,
    pub cancelled: u64,
}

impl StatusCounts {
    pub fn get(&self, s: JobStatus) -> u64 {
        match s {
            JobStatus::Queued => self.queued,
            JobStatus::Running => self.running,
            JobStatus::Succeeded => self.succeeded,
            JobStatus::Failed => self.failed,
            JobStatus::Cancelled => self.cancelled,
        }
    }
}

/// Current time as RFC 3339 UTC with milliseconds.
pub fn now_rfc3339() -> String {
    humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string()
}
