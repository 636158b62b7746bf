//! Durable storage of jobs and their events behind an async trait, with one policy ([`SqlStore`]) on two
//! databases and one contract (`tests/store_contract.rs` runs the same tests on both):
//! [`sqlite::SqliteStore`], the embedded default, and [`postgres::PostgresStore`], shared by any number of
//! replicas. Every method is one atomic step on the database.
//!
//! A running job is *leased*: the claim records the replica and an expiry, the holder renews it
//! ([`Store::renew`]), and recording its progress, its end or its requeueing is fenced by the [`Lease`]
//! (replica and attempt), so a worker that lost its lease cannot write over the next one's log.

pub mod dialect;
pub mod model;
pub mod policy;
pub mod postgres;
mod rows;
pub mod sqlite;

pub use policy::SqlStore;

use std::sync::Arc;
use std::time::Duration;

use async_trait::async_trait;
use thiserror::Error;

use model::{
    JobFailure, JobProgress, JobRecord, JobStatus, NewEvent, Outcome, StatusChange, StatusCounts, StoredEvent,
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

/// A comparison study to insert with its candidates' jobs (`NewJob`s, in candidate order).
#[derive(Debug, Clone)]
pub struct NewStudy {
    pub id: String,
    pub spec: serde_json::Value,
    pub created_at: String,
    pub owner: String,
    /// With a key, a second insert of the same (owner, key) returns the first study instead.
    pub idempotency_key: Option<String>,
}

/// A stored study and its candidates' jobs (in candidate order).
#[derive(Debug, Clone)]
pub struct StudyRecord {
    pub id: String,
    /// Submission order (the list cursor).
    pub seq: i64,
    pub spec: serde_json::Value,
    pub created_at: String,
    pub owner: String,
    pub idempotency_key: Option<String>,
    /// A cancellation was asked for: its jobs are cancelled.
    pub cancel_requested: bool,
    pub jobs: Vec<JobRecord>,
}

/// What `insert_study` did.
#[derive(Debug, Clone)]
pub enum StudyInserted {
    /// A new study; its jobs are queued, each with its first `status` event.
    New(StudyRecord, Vec<StoredEvent>),
    /// The owner already submitted a study with this idempotency key: that study, unchanged.
    Existing(StudyRecord),
    /// The queue has no room for all of its jobs.
    QueueFull,
    /// The owner's queued jobs and these would pass `per_owner`.
    OwnerQueueFull,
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
///
/// A lease of one k value of a running job (`unit`, see [`Store::claim_unit`]) fences that k's writes
/// the same way, with the k's own attempt.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lease {
    pub job_id: String,
    pub replica: String,
    pub attempt: u32,
    /// The k index it holds, for a lease of one k value; `None` for the whole job.
    pub unit: Option<u32>,
}

impl Lease {
    /// A lease of the whole job.
    pub fn job(job_id: &str, replica: &str, attempt: u32) -> Lease {
        Lease {
            job_id: job_id.to_string(),
            replica: replica.to_string(),
            attempt,
            unit: None,
        }
    }
}

/// A claimed k value: its job (queued or running) and the lease of the k.
#[derive(Debug, Clone)]
pub struct ClaimedUnit {
    pub job: JobRecord,
    pub lease: Lease,
}

/// What recording a k value's end answered ([`Store::finish_unit`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum UnitEnd {
    /// The lease was no longer held: nothing was written.
    Refused,
    /// The end is recorded; `next` is the job's next k value, claimed for the same replica when it was
    /// asked for and one was queued.
    Recorded { next: Option<Lease> },
}

impl UnitEnd {
    pub fn is_recorded(&self) -> bool {
        matches!(self, UnitEnd::Recorded { .. })
    }
}

/// How one k value of a job ended: its optimum (the `KOptimum` document), or the failure that ends the
/// job (the job reports the first in k order, as a single process does).
#[derive(Debug, Clone, PartialEq)]
pub enum UnitOutcome {
    Done(serde_json::Value),
    Failed(JobFailure),
}

/// What [`Store::open_units`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Opened {
    /// The leases of the k values claimed for the holder's replica, in k order.
    pub claimed: Vec<Lease>,
    /// Some k values are left queued, for any replica to claim.
    pub unclaimed: bool,
}

/// A claimed job: its record (now `running`), its `running` status event, and the lease.
#[derive(Debug, Clone)]
pub struct Claimed {
    pub job: JobRecord,
    pub event: StoredEvent,
    pub lease: Lease,
}

/// Something a process did on the database that another may be waiting for. A signal carries no data
/// the receiver needs: it reads the store. A lost one (a listener reconnecting) costs only a delay,
/// since every waiter also looks at the store now and then.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Signal {
    /// Events of a job were recorded, up to `seq`.
    Recorded { job_id: String, seq: u64 },
    /// A job was queued (or queued again): there may be a job to claim.
    JobQueued,
    /// k values were opened or given back: there may be k values to claim.
    UnitsQueued,
    /// A k value of the job ended (its holder may end the job now).
    UnitEnded { job_id: String },
    /// Cancellation of the running job was requested.
    CancelRequested { job_id: String },
    /// The job ended (its k values still running anywhere stop).
    Ended { job_id: String },
}

/// Where a job stands, for a run that checks whether it should go on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunState {
    pub status: JobStatus,
    pub cancel_requested: bool,
}

#[async_trait]
pub trait Store: Send + Sync + 'static {
    /// Is the database reachable?
    async fn ping(&self) -> Result<(), StoreError>;

    /// Insert a queued job and its first `status` event, unless the owner already has a job with the
    /// same idempotency key, or a cap of the queue is reached. Atomic, also across replicas: two
    /// submissions cannot both take the last place, nor both create a job for one idempotency key.
    async fn insert_job(&self, job: &NewJob, caps: QueueCaps) -> Result<Inserted, StoreError>;

    /// Insert a study and its jobs (queued, in candidate order) in one transaction: all or none, the
    /// queue's caps counting every job of it.
    async fn insert_study(
        &self,
        study: &NewStudy,
        jobs: &[NewJob],
        caps: QueueCaps,
    ) -> Result<StudyInserted, StoreError>;
    /// One study, with its jobs.
    async fn get_study(&self, id: &str) -> Result<Option<StudyRecord>, StoreError>;
    /// Studies newest first, strictly older than `before_seq` when given, with their jobs.
    async fn list_studies(
        &self,
        owner: Option<&str>,
        before_seq: Option<i64>,
        limit: u32,
    ) -> Result<Vec<StudyRecord>, StoreError>;
    /// Record that a study is to be cancelled (its jobs are cancelled one by one after); false if there
    /// is no such study.
    async fn request_study_cancel(&self, id: &str) -> Result<bool, StoreError>;

    async fn get_job(&self, id: &str) -> Result<Option<JobRecord>, StoreError>;

    async fn list_jobs(&self, filter: &JobFilter) -> Result<Vec<JobRecord>, StoreError>;

    /// Take the oldest queued job for `replica`: mark it running (started_at, attempts + 1) with a lease
    /// of `ttl`, and its `status` event. Two replicas never claim the same job.
    async fn claim_next(&self, replica: &str, ttl: Duration) -> Result<Option<Claimed>, StoreError>;

    /// Extend a held lease to `ttl` from now; false if it is no longer held (expired and taken back).
    async fn renew(&self, lease: &Lease, ttl: Duration) -> Result<bool, StoreError>;

    /// Append events to a running job's log (sequence numbers follow on) and store its progress, in one
    /// transaction. `None` (nothing written) if the lease is no longer held. With the lease of a k value
    /// the progress is not written (the job's holder writes it, for every k) and the k's lease fences
    /// the write, also while the job waits for a new holder (queued again after its holder died).
    ///
    /// `batch` is the caller's id of these events, unique within the job: when a batch of that id is
    /// recorded already (the commit succeeded but its answer was lost, and the caller retries), nothing is
    /// appended and the recorded events are returned, after checking that they are the same events
    /// ([`StoreError::Corrupt`] if not: a caller reused an id).
    async fn append_events(
        &self,
        lease: &Lease,
        batch: &str,
        events: &[NewEvent],
        progress: &JobProgress,
    ) -> Result<Option<Vec<StoredEvent>>, StoreError>;

    /// Record the end of a running job with its terminal `status` event. `None` if the lease is no longer
    /// held (or the job not running).
    async fn finish(&self, lease: &Lease, outcome: &Outcome) -> Result<Option<StoredEvent>, StoreError>;

    /// Open the k values `0..k_total` of the job `lease` holds to claims by any replica
    /// ([`Store::claim_unit`]), and claim the first `claim` of those still queued for the holder's replica
    /// with a lease of `ttl` (attempt + 1 for each, as `claim_unit` does), so that the holder's own share
    /// starts without a claim of its own; store `reference` (the job's reference document) with the job
    /// unless it has one. Idempotent: a later holder of the job (after its first one died) opens none
    /// again, keeps the k values that ended and the first reference. `None` if the lease is no longer held.
    async fn open_units(
        &self,
        lease: &Lease,
        k_total: u32,
        claim: u32,
        ttl: Duration,
        reference: &serde_json::Value,
    ) -> Result<Option<Opened>, StoreError>;

    /// Take the first queued k value of the oldest open job (running, or queued again until a new holder
    /// takes it; not one whose cancellation was requested) of which `replica` holds fewer than `per_job`
    /// k values, with a lease of `ttl` (attempt + 1 for that k). Two replicas never claim the same k.
    async fn claim_unit(&self, replica: &str, ttl: Duration, per_job: u32) -> Result<Option<ClaimedUnit>, StoreError>;

    /// Record how a claimed k value ended, and with `next` = `Some(ttl)` claim the first queued k value of
    /// the same job for the same replica in the same transaction (as [`Store::claim_unit`] would, with a
    /// lease of `ttl`; none once the job has ended or its cancellation was requested), so that a replica
    /// goes on with the job it has prepared without a claim of its own. The k that ends makes room for
    /// the one claimed: the replica holds no more of the job than before.
    async fn finish_unit(
        &self,
        lease: &Lease,
        outcome: &UnitOutcome,
        next: Option<Duration>,
    ) -> Result<UnitEnd, StoreError>;

    /// Give a claimed k value back to the queue (its holder stops). False if the lease was not held.
    async fn release_unit(&self, lease: &Lease) -> Result<bool, StoreError>;

    /// How many of a job's k values have ended (0 if none is open): cheaper than [`Store::unit_outcomes`],
    /// for whoever waits until they all have.
    async fn units_ended(&self, job_id: &str) -> Result<u32, StoreError>;

    /// How each k value of a job ended so far, in k order (`None`: not yet); empty if none is open.
    async fn unit_outcomes(&self, job_id: &str) -> Result<Vec<Option<UnitOutcome>>, StoreError>;

    /// Cancel a job: a queued one at once, a running one by request.
    async fn cancel(&self, job_id: &str) -> Result<CancelOutcome, StoreError>;

    /// The job's status and whether its cancellation was requested (by any replica); `None` if there is
    /// no such job.
    async fn run_state(&self, job_id: &str) -> Result<Option<RunState>, StoreError>;

    /// Put a running job back in the queue (its holder shuts down) with a `status` event. `None` if
    /// the lease is no longer held.
    async fn requeue(&self, lease: &Lease, change: &StatusChange) -> Result<Option<StoredEvent>, StoreError>;

    /// Take back the running jobs whose lease has expired (their replica died, stalled or lost the
    /// database): each is queued again, or ended as [`policy::expired_lease`] says, with its `status` event.
    /// Likewise the k values: queued again, or, after `max_attempts` runs of one k, their job ends
    /// `abandoned` ([`policy::expired_unit`]); a k's requeueing has no event (the job's status is unchanged).
    async fn reap_expired(&self, max_attempts: u32) -> Result<Vec<StoredEvent>, StoreError>;

    /// Delete the events and k values of at most `limit` jobs that ended (succeeded, failed or
    /// cancelled) before `ended_before` (an RFC 3339 timestamp, as the store writes them), oldest first,
    /// keeping each job's record, document and result. The number of jobs pruned; a job already pruned
    /// is not counted again.
    async fn prune(&self, ended_before: &str, limit: u32) -> Result<u64, StoreError>;

    /// Events of a job with sequence number greater than `after`, in order, at most `limit`.
    async fn events_after(&self, job_id: &str, after: u64, limit: u32) -> Result<Vec<StoredEvent>, StoreError>;

    async fn counts(&self) -> Result<StatusCounts, StoreError>;

    /// Signals of what other processes on the same database did ([`Signal`]). `None` when the store is
    /// one process's own (SQLite): the job service then knows of everything as it happens here, and
    /// only polls, slowly, for a second process on the same file.
    fn signals(&self) -> Option<tokio::sync::broadcast::Receiver<Signal>> {
        None
    }

    /// Close the connections (waits for those in use).
    async fn close(&self) {}
}
