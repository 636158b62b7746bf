//! The dispatcher and one job's run: claim from the store, solve with the scheduler's fair share of the
//! workers, record progress and the outcome.

use std::collections::HashSet;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc, oneshot};
use tokio_util::sync::CancellationToken;

use super::Inner;
use super::lease::{self, Held};
use super::metrics as m;
use super::model::{
    BestPlacement, BestSoFar, EventKind, JobFailure, JobProgress, JobRecord, JobStatus, NewEvent, Outcome,
    StatusChange, StoredEvent,
};
use crate::domain::DomainError;
use crate::domain::error::from_json_value;
use crate::domain::solve::{CycleRecord, KOptimum, Observer, Phase, Progress, Termination};
use crate::domain::spec::JobSpec;
use crate::store::Claimed;

/// Claim queued jobs while fewer than `max_running` run, and k values of open jobs (any replica's)
/// while this replica's pool has room: at most `workers` of one job (a share of its slots, so that one
/// job's k values spread over the replicas) and `workers × max_running` in all (the pool's threads).
pub(super) async fn dispatch(inner: Arc<Inner>) {
    let workers = inner.config.workers.max(1);
    let max_running = inner.config.max_running.max(1);
    let jobs = Arc::new(Semaphore::new(max_running));
    let units = Arc::new(Semaphore::new(workers * max_running));
    let (replica, ttl) = (&inner.config.replica_id, inner.config.lease_ttl);
    loop {
        if inner.shutdown.is_cancelled() {
            return;
        }
        let mut claimed = false;
        if let Ok(permit) = jobs.clone().try_acquire_owned() {
            match inner.store.claim_next(replica, ttl).await {
                Ok(Some(c)) => {
                    claimed = true;
                    inner.tasks.spawn(run_job(inner.clone(), c, permit));
                }
                Ok(None) => {}
                Err(e) => {
                    ::metrics::counter!(m::STORE_ERRORS, "op" => "claim").increment(1);
                    tracing::warn!(error = %e, "cannot claim a job");
                }
            }
        }
        if let Ok(permit) = units.clone().try_acquire_owned() {
            match inner.store.claim_unit(replica, ttl, workers as u32).await {
                Ok(Some(u)) => {
                    claimed = true;
                    inner.tasks.spawn(super::units::run_unit(inner.clone(), u, permit));
                }
                Ok(None) => {}
                Err(e) => {
                    ::metrics::counter!(m::STORE_ERRORS, "op" => "claim_unit").increment(1);
                    tracing::warn!(error = %e, "cannot claim a k value");
                }
            }
        }
        if claimed {
            continue;
        }
        // Woken by a submission, a job's k values opening or a run ending here; the timeout picks up
        // jobs and k values of other replicas.
        tokio::select! {
            _ = inner.wake.notified() => {}
            _ = tokio::time::sleep(CLAIM_POLL) => {}
            _ = inner.shutdown.cancelled() => return,
        }
    }
}

/// How often an idle replica looks for work that another replica queued or opened: the delay before a
/// replica joins another's job.
const CLAIM_POLL: Duration = Duration::from_millis(250);

/// Tracks a job's progress from its events (including those of an earlier, interrupted attempt).
#[derive(Default)]
pub(super) struct ProgressTracker {
    pub(super) progress: JobProgress,
    evaluations: std::collections::BTreeMap<usize, u64>,
    /// The last iteration event recorded of each k, by its number in the k's search (`step`): a rerun
    /// reports the same numbers for the same search, so anything up to it is recorded already (or was
    /// skipped by the rate limit, and stays skipped so that each k's events stay in the search's order).
    last_step: std::collections::BTreeMap<usize, u64>,
    seen_k: HashSet<usize>,
    /// What a stopped run keeps (`timeout`).
    per_k: std::collections::BTreeMap<usize, KOptimum>,
    best: Option<BestPlacement>,
    /// What each k's search had reached by its last recorded event, for a k still running when the job
    /// is cancelled or times out.
    reached: std::collections::BTreeMap<usize, Reached>,
}

/// Whether a k's `k_done` is the report of a search the job's end interrupted (issue 14).
fn interrupted(k: &KOptimum) -> bool {
    matches!(k.termination, Termination::Cancelled | Termination::Timeout)
}

/// The best placement a k's recorded events carry, with the cycles they ended.
#[derive(Default, Clone)]
pub(super) struct Reached {
    pub(super) placement: Option<crate::domain::task::Placement>,
    pub(super) history: Vec<CycleRecord>,
    pub(super) evaluations: u64,
}

impl ProgressTracker {
    /// A tracker of a job of `k_total` k values with nothing seen yet.
    pub(super) fn new(k_total: u32) -> ProgressTracker {
        ProgressTracker {
            progress: JobProgress {
                k_total,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    /// Account for an event; false if an earlier attempt already recorded it.
    pub(super) fn ingest(&mut self, p: &Progress) -> bool {
        match p {
            Progress::Iteration(e) => {
                if self.last_step.get(&e.k_index).is_some_and(|&s| e.step <= s) {
                    return false;
                }
                self.last_step.insert(e.k_index, e.step);
                if e.cycle_end {
                    self.progress.cycles += 1;
                }
                let v = self.evaluations.entry(e.k_index).or_default();
                *v = (*v).max(e.evaluations);
                // The reference's feasibility search reports as k index 0, but is no k's search.
                if e.phase != Phase::Feasibility {
                    let r = self.reached.entry(e.k_index).or_default();
                    if e.f4.is_finite() {
                        r.placement = Some(e.placement);
                    }
                    r.evaluations = r.evaluations.max(e.evaluations);
                    if e.cycle_end {
                        r.history.push(CycleRecord {
                            cycle: e.cycle,
                            f3: e.f3,
                            f4: e.f4,
                        });
                    }
                }
                // Its own f4, not `best_f4`: that may come from a step the rate limit did not pass, whose
                // placement is then not recorded, and `best_so_far` must have a placement for the best f4.
                self.note_f4(e.f4);
                self.note_best(BestPlacement {
                    k_index: e.k_index,
                    k: e.k,
                    placement: e.placement,
                    f3: e.f3,
                    f4: e.f4,
                });
            }
            Progress::KDone(k) => {
                // A k that the job's end interrupted reports its best placement, but is not done. Its own
                // end may still come after that report (it ended while the holder was reporting it):
                // then its own end is the one kept.
                let cut = interrupted(k);
                if !self.seen_k.insert(k.k_index) && (cut || self.per_k.get(&k.k_index).is_none_or(|o| !interrupted(o)))
                {
                    return false;
                }
                if !cut {
                    self.progress.k_done += 1;
                }
                let v = self.evaluations.entry(k.k_index).or_default();
                *v = (*v).max(k.evaluations);
                self.note_f4(k.f4);
                self.note_best(BestPlacement {
                    k_index: k.k_index,
                    k: k.k,
                    placement: k.placement,
                    f3: k.f3,
                    f4: k.f4,
                });
                self.per_k.insert(k.k_index, k.clone());
            }
        }
        self.progress.evaluations = self.evaluations.values().sum();
        true
    }

    fn note_f4(&mut self, f4: f64) {
        if f4.is_finite() && self.progress.best_f4.is_none_or(|b| f4 < b) {
            self.progress.best_f4 = Some(f4);
        }
    }

    fn note_best(&mut self, b: BestPlacement) {
        if b.f4.is_finite() && self.best.as_ref().is_none_or(|x| b.f4 < x.f4) {
            self.best = Some(b);
        }
    }

    /// The k values whose search has started and not ended, with what their events had reached.
    pub(super) fn unfinished(&self) -> Vec<(usize, Reached)> {
        self.reached
            .iter()
            .filter(|(k, r)| !self.seen_k.contains(k) && r.placement.is_some())
            .map(|(k, r)| (*k, r.clone()))
            .collect()
    }

    pub(super) fn best_so_far(&self) -> BestSoFar {
        BestSoFar {
            per_k: self.per_k.values().cloned().collect(),
            best: self.best.clone(),
        }
    }

    pub(super) fn replay(&mut self, ev: &StoredEvent) {
        let p = match ev.kind {
            EventKind::Iteration => serde_json::from_value(ev.data.clone()).ok().map(Progress::Iteration),
            EventKind::KDone => serde_json::from_value(ev.data.clone()).ok().map(Progress::KDone),
            EventKind::Status => None,
        };
        if let Some(p) = p {
            self.ingest(&p);
        }
    }
}

/// What the solver sees: progress goes to a channel, cancellation is a flag or the shutdown.
pub(super) struct JobObserver {
    tx: mpsc::Sender<Progress>,
    cancel: Arc<AtomicBool>,
    held: Arc<Held>,
    timed_out: Arc<AtomicBool>,
    shutdown: CancellationToken,
    /// When the last iteration event was passed on, in nanoseconds since `started`.
    last_iteration: AtomicU64,
    started: Instant,
}

/// `JobObserver::last_iteration` before the first event.
const NONE_YET: u64 = u64::MAX;

/// Least time between two step events of one job (issue 13: at most 20 a second, enough for a live chart;
/// a job's k values report thousands of steps a second together). Cycle ends always pass.
const STEP_EVENT_INTERVAL: Duration = Duration::from_millis(50);

impl JobObserver {
    pub(super) fn new(
        tx: mpsc::Sender<Progress>,
        cancel: Arc<AtomicBool>,
        held: Arc<Held>,
        timed_out: Arc<AtomicBool>,
        shutdown: CancellationToken,
    ) -> JobObserver {
        JobObserver {
            tx,
            cancel,
            held,
            timed_out,
            shutdown,
            last_iteration: AtomicU64::new(NONE_YET),
            started: Instant::now(),
        }
    }

    /// Whether an event goes on: every cycle end, k_done and feasibility event; a step only if none went
    /// for `STEP_EVENT_INTERVAL`. The wall clock decides only which steps are shown, never the result.
    fn passes(&self, event: &Progress) -> bool {
        let Progress::Iteration(e) = event else {
            return true;
        };
        let now = self.started.elapsed().as_nanos() as u64;
        let last = self.last_iteration.load(Ordering::Relaxed);
        if e.cycle_end {
            self.last_iteration.store(now, Ordering::Relaxed);
            return true;
        }
        (last == NONE_YET || now.saturating_sub(last) >= STEP_EVENT_INTERVAL.as_nanos() as u64)
            && self
                .last_iteration
                .compare_exchange(last, now, Ordering::Relaxed, Ordering::Relaxed)
                .is_ok()
    }
}

impl Observer for JobObserver {
    fn on_progress(&self, event: &Progress) {
        if !self.passes(event) {
            return;
        }
        // Called on a rayon thread, never inside the runtime: blocking here is back-pressure from the
        // recorder, bounded by the channel.
        let _ = self.tx.blocking_send(event.clone());
    }

    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
            || self.timed_out.load(Ordering::Relaxed)
            || self.shutdown.is_cancelled()
            || self.held.is_lost()
    }
}

pub(super) fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

pub(super) fn failure(e: &DomainError) -> JobFailure {
    let (code, field) = match e {
        DomainError::Spec(s) => ("invalid_input", Some(s.field.clone()).filter(|f| !f.is_empty())),
        DomainError::UnknownRobot(_) => ("unknown_robot", Some("robot".to_string())),
        DomainError::DegenerateReference(_) => ("degenerate_reference", None),
        DomainError::Infeasible(_) => ("infeasible", None),
        DomainError::InfeasibleEverywhere(_) => ("infeasible_everywhere", None),
        DomainError::Cancelled => ("cancelled", None),
    };
    JobFailure {
        field,
        ..JobFailure::new(code, e.to_string())
    }
}

pub(super) fn internal(message: String) -> JobFailure {
    JobFailure::new("internal", message)
}

async fn run_job(inner: Arc<Inner>, claimed: Claimed, _slot: OwnedSemaphorePermit) {
    inner.hub.publish(&claimed.event);
    let rec = claimed.job;
    let held = Arc::new(lease::hold(&inner, claimed.lease));
    let id = rec.id.clone();
    let started = Instant::now();
    let cancel = Arc::new(AtomicBool::new(rec.cancel_requested));
    inner.live.lock().expect("live lock").insert(id.clone(), cancel.clone());

    let outcome = match from_json_value::<JobSpec>(rec.spec.clone()) {
        Err(e) => Some(Outcome::Failed(failure(&DomainError::Spec(e)))),
        Ok(spec) => solve_and_record(&inner, &rec, spec, &cancel, &held).await,
    };
    inner.live.lock().expect("live lock").remove(&id);
    if held.is_lost() {
        // Another replica runs it now; this run's end is not ours to record.
        return;
    }

    let Some(outcome) = outcome else {
        // Stopped by the shutdown: back to the queue, to run again on the next start.
        let change = StatusChange::new(JobStatus::Queued).with_reason("the server stopped; it will run again");
        match inner.store.requeue(&held.lease, &change).await {
            Ok(Some(ev)) => {
                held.release();
                inner.hub.publish(&ev);
            }
            Ok(None) => {}
            Err(e) => tracing::warn!(job = %id, error = %e, "cannot requeue; recovery will at start-up"),
        }
        return;
    };
    let status = match &outcome {
        Outcome::Succeeded(_) => JobStatus::Succeeded,
        Outcome::Failed(_) => JobStatus::Failed,
        Outcome::Cancelled => JobStatus::Cancelled,
    };
    // The outcome is only kept once the store has it: retry while the store is down (the job stays
    // `running`, so a restart meanwhile runs it again and, being deterministic, gets the same result).
    let mut backoff = Duration::from_millis(200);
    loop {
        match inner.store.finish(&held.lease, &outcome).await {
            Ok(Some(ev)) => {
                held.release();
                inner.hub.publish(&ev);
                ::metrics::counter!(m::FINISHED, "status" => status.as_str()).increment(1);
                ::metrics::histogram!(m::DURATION, "status" => status.as_str()).record(started.elapsed().as_secs_f64());
                tracing::info!(job = %id, %status, seconds = started.elapsed().as_secs_f64(), "job finished");
            }
            Ok(None) => held.mark_lost(),
            Err(e) => {
                ::metrics::counter!(m::STORE_ERRORS, "op" => "finish").increment(1);
                tracing::error!(job = %id, error = %e, retry_in = ?backoff, "cannot record the end of a job");
                tokio::select! {
                    _ = tokio::time::sleep(backoff) => {}
                    _ = inner.shutdown.cancelled() => {
                        tracing::warn!(job = %id, "stopping with the end of a job unrecorded; it runs again at the next start");
                        return;
                    }
                }
                backoff = (backoff * 2).min(Duration::from_secs(5));
                continue;
            }
        }
        break;
    }
    // Wake the dispatcher in case jobs wait for this slot (the permit is released on return).
    inner.wake.notify_one();
}

/// Replay the events an earlier attempt recorded into `tracker`, so that they are not recorded twice.
pub(super) async fn replay_log(inner: &Inner, id: &str, tracker: &mut ProgressTracker) {
    let mut after = 0;
    loop {
        match inner.store.events_after(id, after, 1000).await {
            Ok(b) if b.is_empty() => break,
            Ok(b) => {
                after = b.last().map_or(after, |e| e.seq);
                b.iter().for_each(|e| tracker.replay(e));
            }
            Err(e) => {
                tracing::warn!(job = %id, error = %e, "cannot read earlier events");
                break;
            }
        }
    }
}

/// Run the job as its holder: its reference on this replica, then its k values as units that any
/// replica claims ([`super::units`]; this one too), then its end once every k has ended. `None` when
/// it was stopped by the shutdown.
async fn solve_and_record(
    inner: &Arc<Inner>,
    rec: &JobRecord,
    spec: JobSpec,
    cancel: &Arc<AtomicBool>,
    held: &Arc<Held>,
) -> Option<Outcome> {
    let id = &rec.id;
    let mut tracker = ProgressTracker {
        progress: rec.progress.clone(),
        ..Default::default()
    };
    if rec.attempts > 1 {
        // An earlier attempt recorded some events: do not record them twice.
        tracker.progress = JobProgress {
            k_total: rec.progress.k_total,
            ..Default::default()
        };
        replay_log(inner, id, &mut tracker).await;
    }
    let timeout = inner.config.limits.job_timeout;
    // One deadline for the whole run (none with --job-timeout off).
    let deadline = timeout.map(|t| tokio::time::Instant::now() + t);
    let timed_out = Arc::new(AtomicBool::new(false));
    let prep = inner.preps.get(id, spec);

    // The reference (METHOD §6), with this replica's share of the workers; its search's steps are
    // recorded as a single process records them.
    let (tx, mut rx) = mpsc::channel::<Progress>(1024);
    let (done_tx, done_rx) = oneshot::channel();
    let observer = JobObserver::new(
        tx,
        cancel.clone(),
        held.clone(),
        timed_out.clone(),
        inner.shutdown.clone(),
    );
    let p = prep.clone();
    inner.scheduler.run(
        id,
        Arc::new(observer),
        move |obs| p.prepared(obs).map(|p| p.k_count()),
        move |r| {
            let _ = done_tx.send(r);
        },
    );
    record_run(inner, held, &mut tracker, &mut rx, cancel, &timed_out, deadline).await;
    let k_count = match done_rx.await {
        Ok(Ok(Ok(n))) => n,
        Ok(Ok(Err(e))) => return stopped_or_failed(inner, &e, cancel, &timed_out, timeout, &tracker),
        Ok(Err(p)) => {
            return Some(Outcome::Failed(internal(format!(
                "the solver panicked: {}",
                panic_message(&p)
            ))));
        }
        Err(_) => return Some(Outcome::Failed(internal("the worker pool dropped the job".into()))),
    };
    super::units::await_units(inner, held, &prep, k_count, cancel, &timed_out, deadline, timeout).await
}

/// What a run that stopped with `e` ends with: cancelled, timed out, failed, or `None` (the shutdown
/// stopped it: it runs again).
pub(super) fn stopped_or_failed(
    inner: &Inner,
    e: &DomainError,
    cancel: &AtomicBool,
    timed_out: &AtomicBool,
    timeout: Option<Duration>,
    tracker: &ProgressTracker,
) -> Option<Outcome> {
    let user_cancelled = cancel.load(Ordering::Relaxed);
    Some(match e {
        DomainError::Cancelled if timed_out.load(Ordering::Relaxed) && !user_cancelled => {
            timeout_failure(timeout, tracker)
        }
        DomainError::Cancelled if user_cancelled => Outcome::Cancelled,
        DomainError::Cancelled if inner.shutdown.is_cancelled() => return None,
        e => Outcome::Failed(failure(e)),
    })
}

pub(super) fn timeout_failure(timeout: Option<Duration>, tracker: &ProgressTracker) -> Outcome {
    let secs = timeout.map_or(0.0, |t| t.as_secs_f64());
    Outcome::Failed(JobFailure {
        best_so_far: Some(tracker.best_so_far()),
        ..JobFailure::new(
            "timeout",
            format!(
                "the job ran longer than this server's limit of {secs} s (--job-timeout); best_so_far has what it had found"
            ),
        )
    })
}

/// Record what a unit of work reports until it has ended (its observer dropped the channel), polling
/// for a cancellation requested through another replica and marking the run timed out at `deadline`.
pub(super) async fn record_run(
    inner: &Arc<Inner>,
    held: &Held,
    tracker: &mut ProgressTracker,
    rx: &mut mpsc::Receiver<Progress>,
    cancel: &AtomicBool,
    timed_out: &AtomicBool,
    deadline: Option<tokio::time::Instant>,
) {
    let id = &held.lease.job_id;
    let limit = async move {
        match deadline {
            Some(d) => tokio::time::sleep_until(d).await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(limit);
    let mut buf = Vec::with_capacity(256);
    let mut pending = Pending::default();
    let mut poll = tokio::time::interval(Duration::from_millis(500));
    loop {
        tokio::select! {
            n = rx.recv_many(&mut buf, 256) => {
                if n == 0 {
                    break;
                }
                pending.push(
                    buf.drain(..)
                        .filter(|p| tracker.ingest(p))
                        .map(|p| match p {
                            Progress::Iteration(e) => NewEvent { kind: EventKind::Iteration, data: to_json(&e) },
                            Progress::KDone(k) => {
                                ::metrics::counter!(m::EVALUATIONS).increment(k.evaluations);
                                NewEvent { kind: EventKind::KDone, data: to_json(&k) }
                            }
                        }),
                );
                record(inner, held, &mut pending, &tracker.progress).await;
            }
            _ = &mut limit, if !timed_out.load(Ordering::Relaxed) => {
                tracing::warn!(job = %id, "the job reached its wall-clock limit (--job-timeout)");
                timed_out.store(true, Ordering::Relaxed);
            }
            _ = poll.tick() => {
                // A cancellation requested through another replica.
                if let Ok(true) = inner.store.cancel_requested(id).await {
                    cancel.store(true, Ordering::Relaxed);
                }
                if !pending.is_empty() {
                    record(inner, held, &mut pending, &tracker.progress).await;
                }
            }
        }
    }
    // What the solver sent last must be recorded before what follows (a k's end, the job's end).
    let mut backoff = Duration::from_millis(200);
    while !pending.is_empty() && !inner.shutdown.is_cancelled() && !held.is_lost() {
        record(inner, held, &mut pending, &tracker.progress).await;
        if !pending.is_empty() {
            tokio::select! {
                _ = tokio::time::sleep(backoff) => {}
                _ = inner.shutdown.cancelled() => {}
            }
            backoff = (backoff * 2).min(Duration::from_secs(5));
        }
    }
}

/// Events not yet known to be recorded. They go to the store in batches whose id and content are fixed
/// from their first attempt on, one batch in flight at a time: when a commit succeeded but its answer was
/// lost, the retry names the same batch and the store returns what it recorded instead of recording it
/// twice (issue 11). Events that come meanwhile wait in `next`, bounded: past the bound, its oldest
/// iteration events are dropped (k_done ones are kept: the result does not depend on them, but a client
/// following the job does). A batch in flight is never edited, since it may be recorded already.
#[derive(Default)]
struct Pending {
    in_flight: Option<(String, Vec<NewEvent>)>,
    next: Vec<NewEvent>,
}

impl Pending {
    fn is_empty(&self) -> bool {
        self.in_flight.is_none() && self.next.is_empty()
    }

    fn len(&self) -> usize {
        self.in_flight.as_ref().map_or(0, |(_, b)| b.len()) + self.next.len()
    }

    fn push(&mut self, events: impl IntoIterator<Item = NewEvent>) {
        self.next.extend(events);
        if self.next.len() > MAX_PENDING_EVENTS {
            let before = self.next.len();
            let mut excess = before - MAX_PENDING_EVENTS;
            self.next.retain(|ev| {
                if excess > 0 && ev.kind == EventKind::Iteration {
                    excess -= 1;
                    false
                } else {
                    true
                }
            });
            tracing::warn!(
                dropped = before - self.next.len(),
                "dropped unrecorded iteration events"
            );
        }
    }

    /// The batch to send: the one in flight, else the waiting events as a new batch.
    fn batch(&mut self) -> Option<&(String, Vec<NewEvent>)> {
        if self.in_flight.is_none() && !self.next.is_empty() {
            let id = uuid::Uuid::new_v4().simple().to_string();
            self.in_flight = Some((id, std::mem::take(&mut self.next)));
        }
        self.in_flight.as_ref()
    }
}

/// Record the pending events (with the progress they lead to); on failure keep them for the next try.
/// Refused (the lease was lost): they are dropped, and the run stops.
async fn record(inner: &Arc<Inner>, held: &Held, pending: &mut Pending, progress: &JobProgress) {
    let id = &held.lease.job_id;
    while let Some((batch, events)) = pending.batch() {
        match inner.store.append_events(&held.lease, batch, events, progress).await {
            Ok(Some(stored)) => {
                pending.in_flight = None;
                stored.iter().for_each(|e| inner.hub.publish(e));
            }
            Ok(None) => {
                *pending = Pending::default();
                held.mark_lost();
                return;
            }
            Err(e) => {
                ::metrics::counter!(m::STORE_ERRORS, "op" => "append_events").increment(1);
                tracing::warn!(job = %id, error = %e, pending = pending.len(), "cannot record progress; will retry");
                return;
            }
        }
    }
}

/// Most events kept in memory while the store cannot record them.
const MAX_PENDING_EVENTS: usize = 20_000;

pub(super) fn to_json<T: serde::Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or_else(|e| serde_json::json!({ "error": e.to_string() }))
}
