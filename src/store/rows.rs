//! Reading the store's records back from rows, the same for both databases: both keep the same columns
//! (JSON and timestamps as text, integers as 64-bit, flags as integers or booleans).

use super::dialect::Row;
use super::model::{EventKind, JobFailure, JobRecord, JobStatus, StatusCounts, StoredEvent};
use super::{RunState, StoreError, StudyRecord};

pub(crate) fn corrupt(what: &str, e: impl std::fmt::Display) -> StoreError {
    StoreError::Corrupt(format!("{what}: {e}"))
}

fn json<T: serde::de::DeserializeOwned>(what: &str, text: &str) -> Result<T, StoreError> {
    serde_json::from_str(text).map_err(|e| corrupt(what, e))
}

fn opt_json<T: serde::de::DeserializeOwned>(what: &str, text: Option<String>) -> Result<Option<T>, StoreError> {
    text.map(|s| json(what, &s)).transpose()
}

fn status(row: &Row) -> Result<JobStatus, StoreError> {
    let status = row.text("status")?;
    JobStatus::parse(&status).ok_or_else(|| corrupt("status", &status))
}

/// The columns [`job`] reads.
pub(crate) const JOB_COLUMNS: &str = "seq, id, status, spec, created_at, started_at, finished_at, progress, \
                                      result, error, cancel_requested, attempts, owner, idempotency_key, \
                                      schema_version, reference";

/// A job from the columns of [`JOB_COLUMNS`].
pub(crate) fn job(row: &Row) -> Result<JobRecord, StoreError> {
    Ok(JobRecord {
        seq: row.int("seq")?,
        id: row.text("id")?,
        status: status(row)?,
        spec: json("spec", &row.text("spec")?)?,
        created_at: row.text("created_at")?,
        started_at: row.opt_text("started_at")?,
        finished_at: row.opt_text("finished_at")?,
        progress: json("progress", &row.text("progress")?)?,
        result: opt_json("result", row.opt_text("result")?)?,
        error: opt_json::<JobFailure>("error", row.opt_text("error")?)?,
        cancel_requested: row.flag("cancel_requested")?,
        attempts: row.int("attempts")? as u32,
        owner: row.text("owner")?,
        idempotency_key: row.opt_text("idempotency_key")?,
        schema_version: row.int("schema_version")?,
        reference: opt_json("reference", row.opt_text("reference")?)?,
    })
}

/// The columns [`event`] reads.
pub(crate) const EVENT_COLUMNS: &str = "job_id, seq, kind, data, created_at";

/// An event from the columns of [`EVENT_COLUMNS`].
pub(crate) fn event(row: &Row) -> Result<StoredEvent, StoreError> {
    let kind = row.text("kind")?;
    Ok(StoredEvent {
        job_id: row.text("job_id")?,
        seq: row.int("seq")? as u64,
        kind: EventKind::parse(&kind).ok_or_else(|| corrupt("event kind", &kind))?,
        data: json("event data", &row.text("data")?)?,
        created_at: row.text("created_at")?,
    })
}

/// A run state from its `status` and `cancel_requested` columns.
pub(crate) fn run_state(row: &Row) -> Result<RunState, StoreError> {
    Ok(RunState {
        status: status(row)?,
        cancel_requested: row.flag("cancel_requested")?,
    })
}

/// Jobs per status from rows of `status` and `n`.
pub(crate) fn counts(rows: &[Row]) -> Result<StatusCounts, StoreError> {
    let mut c = StatusCounts::default();
    for row in rows {
        let n = row.int("n")? as u64;
        match status(row)? {
            JobStatus::Queued => c.queued = n,
            JobStatus::Running => c.running = n,
            JobStatus::Succeeded => c.succeeded = n,
            JobStatus::Failed => c.failed = n,
            JobStatus::Cancelled => c.cancelled = n,
        }
    }
    Ok(c)
}

/// The columns [`study`] reads.
pub(crate) const STUDY_COLUMNS: &str = "seq, id, spec, created_at, owner, idempotency_key, cancel_requested";

/// A study from the columns of [`STUDY_COLUMNS`] (its jobs are read apart).
pub(crate) fn study(row: &Row) -> Result<StudyRecord, StoreError> {
    Ok(StudyRecord {
        seq: row.int("seq")?,
        id: row.text("id")?,
        spec: json("study spec", &row.text("spec")?)?,
        created_at: row.text("created_at")?,
        owner: row.text("owner")?,
        idempotency_key: row.opt_text("idempotency_key")?,
        cancel_requested: row.flag("cancel_requested")?,
        jobs: Vec::new(),
    })
}
