//! The job service: validation, a bounded queue kept in the store, a worker pool shared fairly between
//! running jobs ([`scheduler`]), a separate lane for `evaluate`, live progress, cancellation and start-up
//! recovery. It knows nothing of HTTP or gRPC: both transports call it.
//!
//! - `submit` validates, then persists the job (`queued`) before returning; a full queue is
//!   [`ServiceError::QueueFull`].
//! - A dispatcher task claims the oldest queued job from the store whenever fewer than `max_running` run,
//!   and, while its pool has room, the k values of any replica's running jobs (`units`): a job's
//!   holder computes its reference, opens its k values to every replica, and ends it once each k has
//!   ended. Units run on the scheduler's rayon pool, which gives every job its share of the workers;
//!   the tokio runtime never computes. Progress comes back through a
//!   channel, is recorded in batches, then fanned out live ([`hub`]).
//! - Cancellation sets a per-job flag that the solver polls (`Observer::cancelled`); the store keeps the
//!   request so that any replica's worker sees it.
//! - A claimed job is leased to this replica and its lease renewed while it runs (`lease`); every
//!   replica that runs jobs takes back jobs whose lease expired (their replica died), so any number of
//!   replicas can share one store. Shutdown stops the dispatcher and asks running solves to stop; their
//!   jobs go back to `queued` at once. Results are deterministic, and the events an earlier attempt
//!   recorded are not recorded twice.
//! - Waiting is for events, not polls: a submission, a k value's end, a cancellation or a job's end wakes
//!   whoever waits for it, in this process directly and on other replicas through the store's
//!   [`Signal`]s (Postgres LISTEN/NOTIFY), which also bring other replicas' events to this one's
//!   subscribers. Slow polls stay only as a safety net for a lost signal.

mod failure;
pub mod hub;
mod lease;
pub mod limits;
pub mod metrics;
mod record;
mod reference;
mod retention;
mod run;
pub mod scheduler;
pub mod study;
mod units;
mod wake;

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{Semaphore, broadcast, mpsc};
use tokio_stream::wrappers::ReceiverStream;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

use crate::domain::report::{EvaluateReport, check_placement, evaluate_report_until};
use crate::domain::spec::JobSpec;
use crate::domain::task::Placement;
use crate::error::ServiceError;
use crate::store::model::{self, JobRecord, JobStatus, StoredEvent};
use crate::store::{CancelOutcome, Inserted, JobFilter, NewJob, QueueCaps, Signal, Store, StoreError};
use hub::Live;
pub use limits::Limits;
pub use reference::StoredReference;

/// Sizes of the queue and the pool.
#[derive(Debug, Clone)]
pub struct JobsConfig {
    /// Threads computing jobs at once (the scheduler's slots, shared fairly between running jobs).
    pub workers: usize,
    /// Jobs computing at once; the scheduler shares the workers fairly between them.
    pub max_running: usize,
    /// Evaluations computing at once, on threads of their own; more are refused with [`ServiceError::Busy`].
    pub max_evaluates: usize,
    /// Most queued (not yet running) jobs; more are refused with `QueueFull`.
    pub queue_capacity: u64,
    /// Seconds a refused client is told to wait.
    pub retry_after_secs: u64,
    /// Claim and run queued jobs. False makes an API-only instance that accepts and serves jobs but
    /// leaves running them to another instance on the same store.
    pub run_jobs: bool,
    /// What one job may ask for.
    pub limits: Limits,
    /// This replica's name in the leases it holds (unique per process: see [`replica_id`]).
    pub replica_id: String,
    /// How long a claimed job stays leased without a renewal (`--lease-ttl`); its holder renews it every
    /// third of this. A dead replica's jobs run again about this long after it died.
    pub lease_ttl: Duration,
    /// Runs a job may start before a lapsed lease ends it `abandoned` instead of queueing it again.
    pub max_attempts: u32,
    /// How long the events and k values of an ended job are kept (`--retention`; `None`: for ever). The
    /// job's record and result are kept regardless.
    pub retention: Option<Duration>,
    /// For tests only (no flag sets it; `None` in the service): one k value, once computed, holds back
    /// its end until the test releases it or its job stops (cancelled, timed out, ended elsewhere), so
    /// that a test sees that k running for as long as it needs, whatever the machine's speed. A k whose
    /// job stopped while it was held does not report its end, as a k stopped in its search does not.
    pub hold_k_end: Option<KHold>,
}

/// A test's hold on the end of one k value ([`JobsConfig::hold_k_end`]).
#[derive(Debug, Clone)]
pub struct KHold {
    /// The index of the k value whose end is held.
    pub k_index: usize,
    /// Set by the test to let the end go on; never set, the hold lasts until the job stops.
    pub release: Arc<std::sync::atomic::AtomicBool>,
}

impl KHold {
    /// A hold on k index `k_index` that only the job's stop ends.
    pub fn until_stopped(k_index: usize) -> Self {
        Self {
            k_index,
            release: Arc::default(),
        }
    }

    /// A hold on k index `k_index` that ends, for every job, once the file `release` exists (or for one
    /// job when it stops): a test's hold on servers in other processes (`serve --hold-k-end K:FILE`, a
    /// flag for tests, hidden from `--help`).
    pub fn until_file(k_index: usize, release: std::path::PathBuf) -> Self {
        let hold = Self::until_stopped(k_index);
        let go = hold.release.clone();
        std::thread::spawn(move || {
            while !release.exists() {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            go.store(true, std::sync::atomic::Ordering::Relaxed);
        });
        hold
    }
}

/// A replica id unique to this process: `NAME-` (or none) followed by a random suffix, so that two
/// processes given the same name still hold distinct leases.
pub fn replica_id(name: Option<&str>) -> String {
    let suffix = &uuid::Uuid::new_v4().simple().to_string()[..8];
    match name {
        Some(n) if !n.is_empty() => format!("{n}-{suffix}"),
        _ => format!("replica-{suffix}"),
    }
}

/// The default lease: renewed every 10 s, so a replica must be unreachable or stalled for 30 s before
/// its jobs are taken back (the default).
pub const DEFAULT_LEASE_TTL: Duration = Duration::from_secs(30);

impl Default for JobsConfig {
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        Self {
            workers: cores,
            max_running: 2,
            max_evaluates: 2,
            queue_capacity: 64,
            retry_after_secs: 5,
            run_jobs: true,
            limits: Limits::default(),
            replica_id: replica_id(None),
            lease_ttl: DEFAULT_LEASE_TTL,
            max_attempts: 3,
            retention: Some(retention::DEFAULT_RETENTION),
            hold_k_end: None,
        }
    }
}

/// Seconds a refused evaluation is told to wait: evaluations take milliseconds.
pub const EVALUATE_RETRY_AFTER_SECS: u64 = 1;

/// Most jobs one list page holds.
pub const MAX_PAGE: u32 = 200;

/// Who is asking. Jobs belong to the API key that submitted them; another key cannot see them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Caller {
    /// The server runs without API keys: one tenant, every job visible.
    Open,
    /// Authenticated with the API key of this name.
    Key(String),
}

impl Caller {
    /// The owner recorded with the jobs this caller submits.
    pub fn owner(&self) -> &str {
        match self {
            Caller::Open => "",
            Caller::Key(name) => name,
        }
    }

    fn owner_filter(&self) -> Option<String> {
        match self {
            Caller::Open => None,
            Caller::Key(name) => Some(name.clone()),
        }
    }

    fn may_see(&self, rec: &JobRecord) -> bool {
        match self {
            Caller::Open => true,
            Caller::Key(name) => rec.owner == *name,
        }
    }
}

/// A client's key for retrying a submission safely (`Idempotency-Key`): the same key and the same job
/// document from the same API key return the job the first submission created.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IdempotencyKey {
    key: String,
    /// How the transport names it in errors (`Idempotency-Key`, `idempotency_key`).
    field: &'static str,
}

/// Longest accepted idempotency key.
pub const MAX_IDEMPOTENCY_KEY: usize = 255;

impl IdempotencyKey {
    pub fn parse(field: &'static str, key: &str) -> Result<IdempotencyKey, ServiceError> {
        let ok = !key.is_empty() && key.len() <= MAX_IDEMPOTENCY_KEY && key.bytes().all(|b| b.is_ascii_graphic());
        if !ok {
            return Err(ServiceError::Invalid(crate::domain::SpecError::new(
                field,
                format!(
                    "must be 1 to {MAX_IDEMPOTENCY_KEY} printable ASCII characters without spaces (a UUID is a good choice)"
                ),
            )));
        }
        Ok(IdempotencyKey {
            key: key.to_string(),
            field,
        })
    }
}

/// The answer to `submit`.
#[derive(Debug, Clone)]
pub struct Submission {
    pub job: JobRecord,
    /// True when an earlier submission with the same idempotency key had created the job.
    pub replayed: bool,
}

/// The result of `cancel`.
#[derive(Debug, Clone)]
pub enum Cancelled {
    /// The job is cancelled now (it was queued, or had been cancelled before).
    Done(JobRecord),
    /// The job is running; it will be recorded `cancelled` promptly.
    Requested(JobRecord),
}

#[derive(Clone)]
pub struct JobService {
    inner: Arc<Inner>,
}

struct Inner {
    store: Arc<dyn Store>,
    scheduler: scheduler::Scheduler,
    evaluate_lane: scheduler::EvaluateLane,
    config: JobsConfig,
    /// Wakes the dispatcher.
    wake: wake::Wake,
    /// Jobs this replica runs at once (`max_running`): a permit per job it holds.
    job_slots: Arc<Semaphore>,
    /// k values this replica runs at once (`workers × max_running`, the pool's threads): a permit each.
    unit_slots: Arc<Semaphore>,
    hub: hub::Hub,
    /// The jobs this replica holds or runs k values of: their references, flags and wake-ups.
    preps: units::Preps,
    shutdown: CancellationToken,
    tasks: TaskTracker,
}

impl JobService {
    /// Recover interrupted jobs and start the dispatcher. `shutdown` stops everything.
    pub async fn start(
        store: Arc<dyn Store>,
        config: JobsConfig,
        shutdown: CancellationToken,
    ) -> Result<JobService, ServiceError> {
        metrics::init();
        let scheduler = scheduler::Scheduler::new(config.workers, config.max_running)?;
        let evaluate_lane = scheduler::EvaluateLane::new(config.max_evaluates, EVALUATE_RETRY_AFTER_SECS)?;
        let max_running = config.max_running.max(1);
        let max_units = config.workers.max(1) * max_running;
        let inner = Arc::new(Inner {
            store,
            scheduler,
            evaluate_lane,
            config,
            wake: wake::Wake::default(),
            job_slots: Arc::new(Semaphore::new(max_running)),
            unit_slots: Arc::new(Semaphore::new(max_units)),
            hub: hub::Hub::default(),
            preps: units::Preps::default(),
            shutdown,
            tasks: TaskTracker::new(),
        });
        if let Some(mut signals) = inner.store.signals() {
            // What other replicas did (and this one, which the handlers take in their stride).
            let i = inner.clone();
            inner.tasks.spawn(async move {
                loop {
                    tokio::select! {
                        r = signals.recv() => match r {
                            Ok(s) => i.on_signal(s),
                            // Missed signals: whoever waited for one polls (and the dispatcher looks now).
                            Err(broadcast::error::RecvError::Lagged(_)) => i.wake.all(),
                            Err(broadcast::error::RecvError::Closed) => return,
                        },
                        _ = i.shutdown.cancelled() => return,
                    }
                }
            });
        }
        let svc = JobService { inner };
        if svc.inner.config.run_jobs {
            // Only an instance that runs jobs takes back expired leases: an API-only one (`run_jobs`
            // false) touches no running job. The first reap also recovers the jobs a previous process
            // left running, once their lease has expired.
            svc.inner.tasks.spawn(lease::reap(svc.inner.clone()));
            if let Some(age) = svc.inner.config.retention {
                svc.inner.tasks.spawn(retention::prune(svc.inner.clone(), age));
            }
            let d = svc.inner.clone();
            svc.inner.tasks.spawn(run::dispatch(d));
        }
        Ok(svc)
    }

    pub fn config(&self) -> &JobsConfig {
        &self.inner.config
    }

    /// Validate a job document (everything `solve` will check up front), naming the field, and check it
    /// against this server's limits, writing into it the optimiser caps it will run with; returns it with
    /// its number of k values. Validation is CPU work that grows with the document (convex hulls of a
    /// cell's shapes, the robot's contacts at home), so it runs on the blocking pool, not on the async
    /// runtime's threads.
    async fn admit(&self, mut spec: JobSpec) -> Result<(JobSpec, u32), ServiceError> {
        let limits = self.inner.config.limits.clone();
        off_runtime(move || {
            let valid = spec.validate()?;
            limits.admit(&mut spec, &valid)?;
            Ok((spec, valid.k.len() as u32))
        })
        .await
    }

    /// Validate and persist a job; it is `queued` when this returns. With an idempotency key already used
    /// by this caller, the job it created is returned instead (if the document is the same).
    pub async fn submit(
        &self,
        caller: &Caller,
        spec: JobSpec,
        idempotency_key: Option<IdempotencyKey>,
    ) -> Result<Submission, ServiceError> {
        if self.inner.shutdown.is_cancelled() {
            return Err(ServiceError::Unavailable("the server is shutting down".into()));
        }
        let (spec, k_total) = self.admit(spec).await?;
        let spec = serde_json::to_value(&spec).map_err(|e| ServiceError::Internal(e.to_string()))?;
        let job = NewJob {
            id: uuid::Uuid::new_v4().to_string(),
            spec,
            k_total,
            created_at: model::now_rfc3339(),
            owner: caller.owner().to_string(),
            idempotency_key: idempotency_key.as_ref().map(|k| k.key.clone()),
        };
        let config = &self.inner.config;
        let caps = QueueCaps {
            total: config.queue_capacity,
            per_owner: config.limits.max_queued_per_key.unwrap_or(u64::MAX),
        };
        match self.inner.store.insert_job(&job, caps).await? {
            Inserted::New(rec, ev) => {
                ::metrics::counter!(metrics::SUBMITTED).increment(1);
                self.inner.hub.publish(&ev);
                self.inner.wake.jobs();
                Ok(Submission {
                    job: rec,
                    replayed: false,
                })
            }
            Inserted::Existing(rec) if rec.spec == job.spec => Ok(Submission {
                job: rec,
                replayed: true,
            }),
            Inserted::Existing(rec) => {
                let field = idempotency_key.map_or("Idempotency-Key", |k| k.field);
                Err(ServiceError::Invalid(crate::domain::SpecError::new(
                    field,
                    format!(
                        "was already used for job `{}` with a different job document; use a new key for a new job",
                        rec.id
                    ),
                )))
            }
            Inserted::QueueFull => {
                ::metrics::counter!(metrics::REJECTED, "reason" => "queue_full").increment(1);
                Err(ServiceError::QueueFull {
                    capacity: config.queue_capacity,
                    retry_after_secs: config.retry_after_secs,
                })
            }
            Inserted::OwnerQueueFull => {
                ::metrics::counter!(metrics::REJECTED, "reason" => "quota_exceeded").increment(1);
                Err(ServiceError::QuotaExceeded {
                    limit: caps.per_owner,
                    retry_after_secs: config.retry_after_secs,
                })
            }
        }
    }

    /// One job, if the caller may see it (another key's job is "not found", as if it did not exist).
    pub async fn get(&self, caller: &Caller, id: &str) -> Result<JobRecord, ServiceError> {
        self.inner
            .store
            .get_job(id)
            .await?
            .filter(|rec| caller.may_see(rec))
            .ok_or_else(|| ServiceError::not_found("job", id))
    }

    /// The caller's jobs, newest first; `cursor` is the `seq` of the last job of the previous page.
    pub async fn list(
        &self,
        caller: &Caller,
        status: Option<JobStatus>,
        cursor: Option<i64>,
        limit: u32,
    ) -> Result<(Vec<JobRecord>, Option<i64>), ServiceError> {
        let limit = limit.clamp(1, MAX_PAGE);
        let mut jobs = self
            .inner
            .store
            .list_jobs(&JobFilter {
                owner: caller.owner_filter(),
                status,
                before_seq: cursor,
                limit: limit + 1,
            })
            .await?;
        let next = if jobs.len() > limit as usize {
            jobs.truncate(limit as usize);
            jobs.last().map(|j| j.seq)
        } else {
            None
        };
        Ok((jobs, next))
    }

    /// Cancel a job. Idempotent: cancelling a cancelled job returns it; a finished job is a conflict.
    pub async fn cancel(&self, caller: &Caller, id: &str) -> Result<Cancelled, ServiceError> {
        self.get(caller, id).await?;
        match self.inner.store.cancel(id).await? {
            CancelOutcome::NotFound => Err(ServiceError::not_found("job", id)),
            CancelOutcome::CancelledQueued(rec, ev) => {
                // Queued again after its holder died, it may have k values running here: they stop.
                self.inner.preps.ended(id);
                self.inner.hub.publish(&ev);
                ::metrics::counter!(metrics::FINISHED, "status" => "cancelled").increment(1);
                Ok(Cancelled::Done(rec))
            }
            CancelOutcome::Requested(rec) => {
                self.inner.preps.cancel(id);
                Ok(Cancelled::Requested(rec))
            }
            CancelOutcome::AlreadyFinished(rec) if rec.status == JobStatus::Cancelled => Ok(Cancelled::Done(rec)),
            CancelOutcome::AlreadyFinished(rec) => Err(ServiceError::Conflict(format!(
                "job `{id}` already {}; only queued or running jobs can be cancelled",
                rec.status
            ))),
        }
    }

    /// The job's events with sequence number above `after`, then its live events, ending after the
    /// terminal status (or at shutdown, or when the receiver is dropped).
    pub async fn events(
        &self,
        caller: &Caller,
        id: &str,
        after: u64,
    ) -> Result<ReceiverStream<Result<StoredEvent, ServiceError>>, ServiceError> {
        self.get(caller, id).await?;
        let (tx, rx) = mpsc::channel(64);
        let inner = self.inner.clone();
        let id = id.to_string();
        self.inner.tasks.spawn(follow(inner, id, after, tx));
        Ok(ReceiverStream::new(rx))
    }

    /// One evaluation (`taskplace evaluate`), computed on the evaluate lane: threads of its own, so that
    /// running jobs never delay it; beyond `max_evaluates` at once it is refused with
    /// [`ServiceError::Busy`].
    pub async fn evaluate(&self, spec: JobSpec, placement: Option<Placement>) -> Result<EvaluateReport, ServiceError> {
        // Checked before the lane is asked for a place, off the runtime as `submit` checks.
        let limits = self.inner.config.limits.clone();
        let spec = off_runtime(move || {
            let valid = spec.validate()?;
            limits.check_size(&spec, &valid)?;
            Ok(spec)
        })
        .await?;
        if let Some(x) = &placement {
            check_placement("placement", x)?;
        }
        self.inner
            .evaluate_lane
            .run(move |stop| evaluate_report_until(&spec, placement, stop))
            .await?
            .map_err(ServiceError::Invalid)?
            // Stopped only once this call's future is dropped, so never seen here.
            .ok_or_else(|| ServiceError::Internal("an evaluation stopped while its caller waited".into()))
    }

    /// Import a URDF document (`urdf`) as a robot, on the interactive lane of `evaluate` (parsing a large
    /// file is CPU work, and a planner waits for the answer).
    pub async fn import_robot(
        &self,
        urdf: String,
        opts: crate::domain::robot::import::ImportOptions,
    ) -> Result<crate::domain::robot::import::Imported, ServiceError> {
        self.inner
            .evaluate_lane
            .run(move |_| crate::domain::robot::import::import(&urdf, &opts))
            .await?
            .map_err(ServiceError::from)
    }

    /// Is the store reachable?
    pub async fn ready(&self) -> Result<(), ServiceError> {
        Ok(self.inner.store.ping().await?)
    }

    /// Jobs per status, over every owner (what an operator watches: the queue is shared).
    pub async fn counts(&self) -> Result<crate::store::model::StatusCounts, ServiceError> {
        Ok(self.inner.store.counts().await?)
    }

    pub async fn metrics_text(&self) -> Result<String, ServiceError> {
        let counts = self.inner.store.counts().await?;
        Ok(metrics::render(&counts, self.inner.config.queue_capacity))
    }

    pub fn shutdown_token(&self) -> CancellationToken {
        self.inner.shutdown.clone()
    }

    /// After the shutdown token fired: wait for running jobs to be put back in the queue and for event
    /// followers to end.
    pub async fn wait_stopped(&self) {
        self.inner.hub.close_all();
        self.inner.tasks.close();
        self.inner.tasks.wait().await;
    }
}

impl Inner {
    /// Wake whoever here waits for what another replica did.
    fn on_signal(&self, signal: Signal) {
        match signal {
            Signal::Recorded { job_id, seq } => self.hub.notify(&job_id, seq),
            Signal::JobQueued => self.wake.jobs(),
            Signal::UnitsQueued => self.wake.units(),
            Signal::UnitEnded { job_id } => self.preps.unit_ended(&job_id),
            Signal::CancelRequested { job_id } => self.preps.cancel(&job_id),
            Signal::Ended { job_id } => self.preps.ended(&job_id),
        }
    }
}

/// Run CPU work of a request (validating a document) on tokio's blocking pool, so that the async
/// runtime's threads stay free for I/O; a panic in it is an internal error, not a lost request.
async fn off_runtime<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, ServiceError> + Send + 'static,
) -> Result<T, ServiceError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ServiceError::Internal(format!("validation stopped: {e}")))?
}

/// How long a subscriber's stream waits for the store to answer again (its connection was killed, the
/// database is failing over) before it ends with the error; the client may then resume from the last
/// event id it got. Five seconds is the store's own wait for a locked database (`StoreOptions`).
const FOLLOW_STORE_PATIENCE: Duration = Duration::from_secs(5);

/// A store read for a subscriber, tried again while the store is unavailable, for at most
/// [`FOLLOW_STORE_PATIENCE`] (and not once the server stops).
async fn patiently<T, F: Future<Output = Result<T, StoreError>>>(
    inner: &Inner,
    read: impl Fn() -> F,
) -> Result<T, StoreError> {
    let give_up = tokio::time::Instant::now() + FOLLOW_STORE_PATIENCE;
    let mut backoff = Duration::from_millis(50);
    loop {
        match read().await {
            Err(StoreError::Unavailable(e)) if tokio::time::Instant::now() + backoff < give_up => {
                tracing::debug!(error = %e, retry_in = ?backoff, "a subscriber's read of the store failed; will retry");
                tokio::select! {
                    _ = tokio::time::sleep(backoff) => {}
                    _ = inner.shutdown.cancelled() => return Err(StoreError::Unavailable(e)),
                }
                backoff = (backoff * 2).min(Duration::from_secs(1));
            }
            r => return r,
        }
    }
}

/// Feed one subscriber: recorded events first, then live ones, re-reading the store when needed.
async fn follow(inner: Arc<Inner>, id: String, mut after: u64, out: mpsc::Sender<Result<StoredEvent, ServiceError>>) {
    const PAGE: u32 = 500;
    let mut rx = inner.hub.subscribe(&id);
    let mut recorded_any = false;
    'outer: loop {
        // A finished job records nothing more (its status and terminal event are recorded in one
        // transaction): once the recorded events are sent, the stream ends, also for a subscriber that
        // resumes after the terminal event, which would otherwise wait forever.
        let finished = match patiently(&inner, || inner.store.get_job(&id)).await {
            Ok(job) => job.filter(|j| j.status.is_terminal()),
            Err(e) => {
                let _ = out.send(Err(e.into())).await;
                break 'outer;
            }
        };
        // Catch up from the store.
        loop {
            let batch = match patiently(&inner, || inner.store.events_after(&id, after, PAGE)).await {
                Ok(b) => b,
                Err(e) => {
                    let _ = out.send(Err(e.into())).await;
                    break 'outer;
                }
            };
            let n = batch.len();
            recorded_any |= n > 0;
            for ev in batch {
                after = ev.seq;
                let terminal = ev.is_terminal();
                if !send(&inner, &out, ev).await || terminal {
                    break 'outer;
                }
            }
            if n < PAGE as usize {
                break;
            }
        }
        if let Some(job) = finished {
            // Every job records at least two events: none left means retention deleted them.
            if !recorded_any {
                for ev in retention::pruned_log(&job).into_iter().filter(|e| e.seq > after) {
                    if !send(&inner, &out, ev).await {
                        break;
                    }
                }
            }
            break 'outer;
        }
        // Follow live events until something calls for the store again.
        loop {
            let msg = tokio::select! {
                _ = inner.shutdown.cancelled() => break 'outer,
                _ = out.closed() => break 'outer,
                r = tokio::time::timeout(Duration::from_secs(2), rx.recv()) => r,
            };
            match msg {
                Err(_) => continue 'outer,
                Ok(Ok(Live::Recorded(seq))) if seq <= after => {}
                Ok(Ok(Live::Recorded(_))) => continue 'outer,
                Ok(Ok(Live::Event(ev))) if ev.seq <= after => {}
                Ok(Ok(Live::Event(ev))) if ev.seq == after + 1 => {
                    after = ev.seq;
                    let terminal = ev.is_terminal();
                    if !send(&inner, &out, ev).await || terminal {
                        break 'outer;
                    }
                }
                Ok(Ok(_)) | Ok(Err(broadcast::error::RecvError::Lagged(_))) => continue 'outer,
                Ok(Err(broadcast::error::RecvError::Closed)) => {
                    if inner.shutdown.is_cancelled() {
                        break 'outer;
                    }
                    rx = inner.hub.subscribe(&id);
                    continue 'outer;
                }
            }
        }
    }
    drop(rx);
    inner.hub.release(&id);
}

/// Hand one event to a subscriber; false when it has gone or the server is stopping.
async fn send(inner: &Inner, out: &mpsc::Sender<Result<StoredEvent, ServiceError>>, ev: StoredEvent) -> bool {
    tokio::select! {
        r = out.send(Ok(ev)) => r.is_ok(),
        _ = inner.shutdown.cancelled() => false,
    }
}
