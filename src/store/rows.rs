//! Reading rows back, the same for both databases: both keep the same columns (JSON and timestamps as
//! text, integers as 64-bit).

use sqlx::{ColumnIndex, Decode, Row, Type};

use super::{RunState, StoreError};
use crate::jobs::model::{EventKind, JobFailure, JobRecord, JobStatus, StatusCounts, StoredEvent};

fn unavailable(e: sqlx::Error) -> StoreError {
    StoreError::Unavailable(e.to_string())
}

pub(crate) fn corrupt(what: &str, e: impl std::fmt::Display) -> StoreError {
    StoreError::Corrupt(format!("{what}: {e}"))
}

/// Types both drivers decode: text and 64-bit integers, optional or not.
pub(crate) trait Decodes<'r>: Row
where
    Self: 'r,
{
    fn text(&'r self, column: &'static str) -> Result<String, StoreError>;
    fn opt_text(&'r self, column: &'static str) -> Result<Option<String>, StoreError>;
    fn int(&'r self, column: &'static str) -> Result<i64, StoreError>;
}

impl<'r, R> Decodes<'r> for R
where
    R: Row + 'r,
    &'static str: ColumnIndex<R>,
    String: Decode<'r, R::Database> + Type<R::Database>,
    i64: Decode<'r, R::Database> + Type<R::Database>,
{
    fn text(&'r self, column: &'static str) -> Result<String, StoreError> {
        self.try_get(column).map_err(unavailable)
    }
    fn opt_text(&'r self, column: &'static str) -> Result<Option<String>, StoreError> {
        self.try_get(column).map_err(unavailable)
    }
    fn int(&'r self, column: &'static str) -> Result<i64, StoreError> {
        self.try_get(column).map_err(unavailable)
    }
}

fn json<T: serde::de::DeserializeOwned>(what: &str, text: &str) -> Result<T, StoreError> {
    serde_json::from_str(text).map_err(|e| corrupt(what, e))
}

fn opt_json<T: serde::de::DeserializeOwned>(what: &str, text: Option<String>) -> Result<Option<T>, StoreError> {
    text.map(|s| json(what, &s)).transpose()
}

/// A job from the columns of `JOB_COLUMNS` (each store's own list).
pub(crate) fn job<'r, R: Decodes<'r>>(row: &'r R) -> Result<JobRecord, StoreError> {
    let status = row.text("status")?;
    Ok(JobRecord {
        seq: row.int("seq")?,
        id: row.text("id")?,
        status: JobStatus::parse(&status).ok_or_else(|| corrupt("status", &status))?,
        spec: json("spec", &row.text("spec")?)?,
        created_at: row.text("created_at")?,
        started_at: row.opt_text("started_at")?,
        finished_at: row.opt_text("finished_at")?,
        progress: json("progress", &row.text("progress")?)?,
        result: opt_json("result", row.opt_text("result")?)?,
        error: opt_json::<JobFailure>("error", row.opt_text("error")?)?,
        cancel_requested: row.int("cancel_requested")? != 0,
        attempts: row.int("attempts")? as u32,
        owner: row.text("owner")?,
        idempotency_key: row.opt_text("idempotency_key")?,
        schema_version: row.int("schema_version")?,
        reference: opt_json("reference", row.opt_text("reference")?)?,
    })
}

/// An event from its columns `job_id, seq, kind, data, created_at`.
pub(crate) fn event<'r, R: Decodes<'r>>(row: &'r R) -> Result<StoredEvent, StoreError> {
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
pub(crate) fn run_state(status: &str, cancel_requested: bool) -> Result<RunState, StoreError> {
    Ok(RunState {
        status: JobStatus::parse(status).ok_or_else(|| corrupt("status", status))?,
        cancel_requested,
    })
}

/// Jobs per status from `(status, count)` rows.
pub(crate) fn counts(rows: impl IntoIterator<Item = (String, i64)>) -> Result<StatusCounts, StoreError> {
    let mut c = StatusCounts::default();
    for (s, n) in rows {
        let n = n as u64;
        match JobStatus::parse(&s) {
            Some(JobStatus::Queued) => c.queued = n,
            Some(JobStatus::Running) => c.running = n,
            Some(JobStatus::Succeeded) => c.succeeded = n,
            Some(JobStatus::Failed) => c.failed = n,
            Some(JobStatus::Cancelled) => c.cancelled = n,
            None => return Err(corrupt("status", s)),
        }
    }
    Ok(c)
}

/// A study from its columns `seq, id, spec, created_at, owner, idempotency_key, cancel_requested` (its
/// jobs are read apart).
pub(crate) fn study<'r, R: Decodes<'r>>(row: &'r R) -> Result<super::StudyRecord, StoreError> {
    Ok(super::StudyRecord {
        seq: row.int("seq")?,
        id: row.text("id")?,
        spec: json("study spec", &row.text("spec")?)?,
        created_at: row.text("created_at")?,
        owner: row.text("owner")?,
        idempotency_key: row.opt_text("idempotency_key")?,
        cancel_requested: row.int("cancel_requested")? != 0,
        jobs: Vec::new(),
    })
}
