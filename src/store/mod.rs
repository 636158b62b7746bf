//! Durable storage of jobs and their events behind an async trait. The embedded SQLite implementation is
//! [`sqlite::SqliteStore`]; a Postgres one can follow with the same contract: every method is one atomic
//! step on the shared database, so several replicas could share one queue (`claim_next` would become
//! `FOR UPDATE SKIP LOCKED`).

pub mod sqlite;

use async_trait::async_trait;
use thiserror::Error;

use crate::jobs::model::{JobRecord, JobStatus, NewEvent, Outcome, StatusChange, StatusCounts, StoredEvent};

/// The store could not do what was asked.
#[derive(Debug, Error)]
pub enum StoreError {
    /// The database cannot be reached or refused the operation (→ 503).
    #[error("store unavailable: {0}")]
    Unavailable(String),
    /// A stored document could not be read back (→ 500; a bug or a hand-edited database).
    #[error("corrupt store record: {0}")]
    Corrupt(String),
}

/// A job to insert, already validated.
#[derive(Debug, Clone)]
pub struct NewJob {
    pub id: String,
    pub spec: serde_json::Value,
    pub k_total: u32,
    pub created_at: String,
    /// The submitting key's name (`""` without keys).
    pub owner: String,
    /// With a key, a second insert of the same (owner, key) returns the first job instead.
    pub idempotency_key: Option<String>,
}

/// The queue's caps, checked atomically with the insert.
#[derive(Debug, Clone, Copy)]
pub struct QueueCaps {
    /// Queued jobs in all.
    pub total: u64,
    /// Queued jobs of one owner.
    pub per_owner: u64,
}

/// What `insert_job` did.
#[derive(Debug, Clone)]
pub enum Inserted {
    /// A new queued job, with its first `status` event.
    New(JobRecord, StoredEvent),
    /// The owner already submitted a job with this idempotency key: that job, unchanged.
    Existing(JobRecord),
    /// `total` jobs are queued already.
    QueueFull,
    /// The owner has `per_owner` jobs queued already.
    OwnerQueueFull,
}

/// Filter and page of `list_jobs`: newest first, strictly older than `before_seq` when given.
#[derive(Debug, Clone, Default)]
pub struct JobFilter {
    /// Only this owner's jobs (`None`: everyone's).
    pub owner: Option<String>,
    pub status: Option<JobStatus>,
    pub before_seq: Option<i64>,
    pub limit: u32,
}

/// What a cancellation did.
#[derive(Debug, Clone)]
pub enum CancelOutcome {
    /// No such job.
    NotFound,
    /// It was queued and is now cancelled (with its status event).
    CancelledQueued(JobRecord, StoredEvent),
    /// It is running: cancellation is requested and the worker will record `cancelled`.
    Requested(JobRecord),
    /// It had already finished: nothing changed.
    AlreadyFinished(JobRecord),
}

#[async_trait]
pub trait Store: Send + Sync + 'static {
    /// Is the database reachable?
    async fn ping(&self) -> Result<(), StoreError>;

    /// Insert a queued job and its first `status` event, unless the owner already has a job with the
    /// same idempotency key, or a cap of the queue is reached. Atomic: two submissions cannot both take
    /// the last place, nor both create a job for one idempotency key.
    async fn insert_job(&self, job: &NewJob, caps: QueueCaps) -> Result<Inserted, StoreError>;

    async fn get_job(&self, id: &str) -> Result<Option<JobRecord>, StoreError>;

    async fn list_jobs(&self, filter: &JobFilter) -> Result<Vec<JobRecord>, StoreError>;

    /// Take the oldest queued job: mark it running (started_at, attempts + 1) with its `status` event.
    async fn claim_next(&self) -> Result<Option<(JobRecord, StoredEvent)>, StoreError>;

    /// Append events to a running job's log (sequence numbers follow on) and store its progress, in one
    /// transaction.
    async fn append_events(
        &self,
        job_id: &str,
        events: &[NewEvent],
        progress: &crate::jobs::model::JobProgress,
    ) -> Result<Vec<StoredEvent>, StoreError>;

    /// Record the end of a running job with its terminal `status` event. `None` if it was not running.
    async fn finish(&self, job_id: &str, outcome: &Outcome) -> Result<Option<StoredEvent>, StoreError>;

    /// Cancel a job: a queued one at once, a running one by request.
    async fn cancel(&self, job_id: &str) -> Result<CancelOutcome, StoreError>;

    /// Has cancellation of this job been requested (by any replica)?
    async fn cancel_requested(&self, job_id: &str) -> Result<bool, StoreError>;

    /// Put a running job back in the queue (shutdown, or start-up recovery) with a `status` event.
    async fn requeue(&self, job_id: &str, change: &StatusChange) -> Result<Option<StoredEvent>, StoreError>;

    /// Every running job's id (start-up recovery of an interrupted process).
    async fn running_jobs(&self) -> Result<Vec<String>, StoreError>;

    /// Events of a job with sequence number greater than `after`, in order, at most `limit`.
    async fn events_after(&self, job_id: &str, after: u64, limit: u32) -> Result<Vec<StoredEvent>, StoreError>;

    async fn counts(&self) -> Result<StatusCounts, StoreError>;
}
