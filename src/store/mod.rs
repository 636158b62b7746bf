//! Durable storage of jobs and their events behind an async trait, in two implementations with one
//! contract (`tests/store_contract.rs` runs the same tests on both): [`sqlite::SqliteStore`], the embedded
//! default, and [`postgres::PostgresStore`], shared by any number of replicas. Every method is one atomic
//! step on the database.
//!
//! A running job is *leased*: the claim records the replica and an expiry, the holder renews it
//! ([`Store::renew`]), and recording its progress, its end or its requeueing is fenced by the [`Lease`]
//! (replica and attempt), so a worker that lost its lease cannot write over the next one's log.

pub mod postgres;
mod rows;
pub mod sqlite;

use std::sync::Arc;
use std::time::Duration;

use async_trait::async_trait;
use thiserror::Error;

use crate::jobs::model::{
    JobProgress, JobRecord, JobStatus, NewEvent, Outcome, StatusChange, StatusCounts, StoredEvent,
};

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

/// How the store waits for a locked database.
#[derive(Debug, Clone, Copy)]
pub struct StoreOptions {
    /// How long a statement waits for another process's lock before the store answers `Unavailable`.
    pub busy_timeout: Duration,
}

impl Default for StoreOptions {
    fn default() -> Self {
        Self {
            busy_timeout: Duration::from_secs(5),
        }
    }
}

/// Open the store a URL names: `sqlite://PATH` or `postgres://…` (`postgresql://…`), running its
/// migrations.
pub async fn connect(url: &str, options: StoreOptions) -> Result<Arc<dyn Store>, StoreError> {
    if url.starts_with("postgres://") || url.starts_with("postgresql://") {
        Ok(Arc::new(postgres::PostgresStore::connect_with(url, options).await?))
    } else if url.starts_with("sqlite:") {
        Ok(Arc::new(sqlite::SqliteStore::connect_with(url, options).await?))
    } else {
        Err(StoreError::Unavailable(format!(
            "--database-url must start with sqlite:// or postgres://, not `{}`",
            url.split(':').next().unwrap_or(url)
        )))
    }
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

/// The right to write a running job's log: the replica that claimed it, for its `attempt`-th run. A
/// later claim (after the lease expired) has a higher attempt, so an old holder's writes are refused
/// even when the same replica claims the job again.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lease {
    pub job_id: String,
    pub replica: String,
    pub attempt: u32,
}

/// A claimed job: its record (now `running`), its `running` status event, and the lease.
#[derive(Debug, Clone)]
pub struct Claimed {
    pub job: JobRecord,
    pub event: StoredEvent,
    pub lease: Lease,
}

/// Events of a job were recorded, up to `seq` (possibly by another replica). Subscribers then read them
/// from the store: the notification carries no event, so a lost one costs only a delay.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recorded {
    pub job_id: String,
    pub seq: u64,
}

#[async_trait]
pub trait Store: Send + Sync + 'static {
    /// Is the database reachable?
    async fn ping(&self) -> Result<(), StoreError>;

    /// Insert a queued job and its first `status` event, unless the owner already has a job with the
    /// same idempotency key, or a cap of the queue is reached. Atomic, also across replicas: two
    /// submissions cannot both take the last place, nor both create a job for one idempotency key.
    async fn insert_job(&self, job: &NewJob, caps: QueueCaps) -> Result<Inserted, StoreError>;

    async fn get_job(&self, id: &str) -> Result<Option<JobRecord>, StoreError>;

    async fn list_jobs(&self, filter: &JobFilter) -> Result<Vec<JobRecord>, StoreError>;

    /// Take the oldest queued job for `replica`: mark it running (started_at, attempts + 1) with a lease
    /// of `ttl`, and its `status` event. Two replicas never claim the same job.
    async fn claim_next(&self, replica: &str, ttl: Duration) -> Result<Option<Claimed>, StoreError>;

    /// Extend a held lease to `ttl` from now; false if it is no longer held (expired and taken back).
    async fn renew(&self, lease: &Lease, ttl: Duration) -> Result<bool, StoreError>;

    /// Append events to a running job's log (sequence numbers follow on) and store its progress, in one
    /// transaction. `None` (nothing written) if the lease is no longer held.
    async fn append_events(
        &self,
        lease: &Lease,
        events: &[NewEvent],
        progress: &JobProgress,
    ) -> Result<Option<Vec<StoredEvent>>, StoreError>;

    /// Record the end of a running job with its terminal `status` event. `None` if the lease is no longer
    /// held (or the job not running).
    async fn finish(&self, lease: &Lease, outcome: &Outcome) -> Result<Option<StoredEvent>, StoreError>;

    /// Cancel a job: a queued one at once, a running one by request.
    async fn cancel(&self, job_id: &str) -> Result<CancelOutcome, StoreError>;

    /// Has cancellation of this job been requested (by any replica)?
    async fn cancel_requested(&self, job_id: &str) -> Result<bool, StoreError>;

    /// Put a running job back in the queue (its holder shuts down) with a `status` event. `None` if
    /// the lease is no longer held.
    async fn requeue(&self, lease: &Lease, change: &StatusChange) -> Result<Option<StoredEvent>, StoreError>;

    /// Take back the running jobs whose lease has expired (their replica died, stalled or lost the
    /// database): each is queued again, or ended as [`expired_lease`] says, with its `status` event.
    async fn reap_expired(&self, max_attempts: u32) -> Result<Vec<StoredEvent>, StoreError>;

    /// Events of a job with sequence number greater than `after`, in order, at most `limit`.
    async fn events_after(&self, job_id: &str, after: u64, limit: u32) -> Result<Vec<StoredEvent>, StoreError>;

    async fn counts(&self) -> Result<StatusCounts, StoreError>;

    /// Notifications of events recorded by other processes on the same database. `None` when the store
    /// is one process's own (SQLite): the job service's in-process fan-out then sees every event.
    fn notifications(&self) -> Option<tokio::sync::broadcast::Receiver<Recorded>> {
        None
    }

    /// Close the connections (waits for those in use).
    async fn close(&self) {}
}

/// What becomes of a running job whose lease expired, decided the same way by every store.
#[derive(Debug, Clone, PartialEq)]
pub enum Expired {
    /// Queued again, to run from the start (its recorded events are kept and not recorded twice).
    Requeue(StatusChange),
    /// Ended: cancelled (cancellation had been requested) or failed `abandoned` after `max_attempts`.
    End(Outcome),
}

/// The fate of a job whose lease (held by `replica`, `None` for a job left by a version without
/// leases) expired on its `attempts`-th run.
pub fn expired_lease(attempts: u32, cancel_requested: bool, max_attempts: u32, replica: Option<&str>) -> Expired {
    let who = replica.map_or_else(|| "its replica".to_string(), |r| format!("replica `{r}`"));
    if cancel_requested {
        Expired::End(Outcome::Cancelled)
    } else if attempts >= max_attempts {
        Expired::End(Outcome::Failed(crate::jobs::model::JobFailure::new(
            "abandoned",
            format!(
                "abandoned after {attempts} attempts (--max-attempts {max_attempts}): each replica that ran it \
                 stopped renewing its lease, the last one {who}"
            ),
        )))
    } else {
        Expired::Requeue(StatusChange::new(JobStatus::Queued).with_reason(format!(
            "the lease of {who} expired (it crashed, restarted or lost the database); it will run again"
        )))
    }
}

/// How an outcome is stored: its status, `result` and `error` columns, and its terminal status change.
pub(crate) struct EndColumns {
    pub status: JobStatus,
    pub result: Option<String>,
    pub error: Option<String>,
    pub change: StatusChange,
}

impl EndColumns {
    pub fn of(outcome: &Outcome) -> EndColumns {
        let (status, result, error) = match outcome {
            Outcome::Succeeded(r) => (JobStatus::Succeeded, Some(r.to_string()), None),
            Outcome::Failed(f) => (JobStatus::Failed, None, Some(f.clone())),
            Outcome::Cancelled => (JobStatus::Cancelled, None, None),
        };
        EndColumns {
            status,
            result,
            error: error
                .as_ref()
                .map(|e| serde_json::to_string(e).expect("failure serialises")),
            change: StatusChange {
                status,
                reason: error.as_ref().map(|e| e.message.clone()),
                error,
            },
        }
    }
}

/// The progress column of a new job.
pub(crate) fn initial_progress(k_total: u32) -> String {
    progress_text(&JobProgress {
        k_total,
        ..Default::default()
    })
}

pub(crate) fn progress_text(p: &JobProgress) -> String {
    serde_json::to_string(p).expect("progress serialises")
}

/// The status change of a claim (`attempt N` after the first).
pub(crate) fn running_change(attempts: u32) -> StatusChange {
    let change = StatusChange::new(JobStatus::Running);
    if attempts > 1 {
        change.with_reason(format!("attempt {attempts}"))
    } else {
        change
    }
}
