//! The dispatcher and one job's run: claim from the store, solve on the rayon pool, record progress and
//! the outcome.

use std::collections::HashSet;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use tokio::sync::{OwnedSemaphorePermit, Semaphore, mpsc, oneshot};
use tokio_util::sync::CancellationToken;

use super::Inner;
use super::metrics as m;
use super::model::{
    BestPlacement, BestSoFar, EventKind, JobFailure, JobProgress, JobRecord, JobStatus, NewEvent, Outcome,
    StatusChange, StoredEvent,
};
use crate::domain::DomainError;
use crate::domain::error::from_json_value;
use crate::domain::solve::{KOptimum, Observer, Progress, SolveResult, solve};
use crate::domain::spec::JobSpec;

/// Claim queued jobs while fewer than `max_running` run.
pub(super) async fn dispatch(inner: Arc<Inner>) {
    let slots = Arc::new(Semaphore::new(inner.config.max_running.max(1)));
    loop {
        let permit = tokio::select! {
            p = slots.clone().acquire_owned() => p.expect("semaphore never closed"),
            _ = inner.shutdown.cancelled() => return,
        };
        let claimed = loop {
            if inner.shutdown.is_cancelled() {
                return;
            }
            match inner.store.claim_next().await {
                Ok(Some(c)) => break c,
                Ok(None) => {}
                Err(e) => tracing::warn!(error = %e, "cannot claim a job"),
            }
            // Woken by a submission; the timeout also picks up jobs queued by another replica.
            tokio::select! {
                _ = inner.wake.notified() => {}
                _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                _ = inner.shutdown.cancelled() => return,
            }
        };
        let i = inner.clone();
        inner.tasks.spawn(run_job(i, claimed.0, claimed.1, permit));
    }
}

/// Tracks a job's progress from its events (including those of an earlier, interrupted attempt).
#[derive(Default)]
struct ProgressTracker {
    progress: JobProgress,
    evaluations: std::collections::BTreeMap<usize, u64>,
    /// The last iteration event recorded of each k, by its number in the k's search (`step`): a rerun
    /// reports the same numbers for the same search, so anything up to it is recorded already (or was
    /// skipped by the rate limit, and stays skipped so that each k's events stay in the search's order).
    last_step: std::collections::BTreeMap<usize, u64>,
    seen_k: HashSet<usize>,
    /// What a stopped run keeps (`timeout`).
    per_k: std::collections::BTreeMap<usize, KOptimum>,
    best: Option<BestPlacement>,
}

impl ProgressTracker {
    /// Account for an event; false if an earlier attempt already recorded it.
    fn ingest(&mut self, p: &Progress) -> bool {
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
                self.note_f4(e.best_f4);
                self.note_best(BestPlacement {
                    k_index: e.k_index,
                    k: e.k,
                    placement: e.placement,
                    f3: e.f3,
                    f4: e.f4,
                });
            }
            Progress::KDone(k) => {
                if !self.seen_k.insert(k.k_index) {
                    return false;
                }
                self.progress.k_done += 1;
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

    fn best_so_far(&self) -> BestSoFar {
        BestSoFar {
            per_k: self.per_k.values().cloned().collect(),
            best: self.best.clone(),
        }
    }

    fn replay(&mut self, ev: &StoredEvent) {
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
struct JobObserver {
    tx: mpsc::Sender<Progress>,
    cancel: Arc<AtomicBool>,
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
        self.cancel.load(Ordering::Relaxed) || self.timed_out.load(Ordering::Relaxed) || self.shutdown.is_cancelled()
    }
}

pub(super) fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

fn failure(e: &DomainError) -> JobFailure {
    let (code, field) = match e {
        DomainError::Spec(s) => ("invalid_input", Some(s.field.clone()).filter(|f| !f.is_empty())),
        DomainError::UnknownRobot(_) => ("unknown_robot", Some("robot".to_string())),
        DomainError::DegenerateReference(_) => ("degenerate_reference", None),
        DomainError::Infeasible(_) => ("infeasible", None),
        DomainError::Cancelled => ("cancelled", None),
    };
    JobFailure {
        field,
        ..JobFailure::new(code, e.to_string())
    }
}

fn internal(message: String) -> JobFailure {
    JobFailure::new("internal", message)
}

type SolveOutput = std::thread::Result<Result<SolveResult, DomainError>>;

async fn run_job(inner: Arc<Inner>, rec: JobRecord, claimed: StoredEvent, _slot: OwnedSemaphorePermit) {
    inner.hub.publish(&claimed);
    let id = rec.id.clone();
    let started = Instant::now();
    let cancel = Arc::new(AtomicBool::new(rec.cancel_requested));
    inner.live.lock().expect("live lock").insert(id.clone(), cancel.clone());

    let outcome = match from_json_value::<JobSpec>(rec.spec.clone()) {
        Err(e) => Some(Outcome::Failed(failure(&DomainError::Spec(e)))),
        Ok(spec) => solve_and_record(&inner, &rec, spec, &cancel).await,
    };
    inner.live.lock().expect("live lock").remove(&id);

    let Some(outcome) = outcome else {
        // Stopped by the shutdown: back to the queue, to run again on the next start.
        let change = StatusChange::new(JobStatus::Queued).with_reason("the server stopped; it will run again");
        match inner.store.requeue(&id, &change).await {
            Ok(Some(ev)) => inner.hub.publish(&ev),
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
        match inner.store.finish(&id, &outcome).await {
            Ok(Some(ev)) => {
                inner.hub.publish(&ev);
                ::metrics::counter!(m::FINISHED, "status" => status.as_str()).increment(1);
                ::metrics::histogram!(m::DURATION, "status" => status.as_str()).record(started.elapsed().as_secs_f64());
                tracing::info!(job = %id, %status, seconds = started.elapsed().as_secs_f64(), "job finished");
            }
            Ok(None) => tracing::warn!(job = %id, "job was no longer running when it finished"),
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

/// Run the solver and record its events; `None` when it was stopped by the shutdown.
async fn solve_and_record(
    inner: &Arc<Inner>,
    rec: &JobRecord,
    spec: JobSpec,
    cancel: &Arc<AtomicBool>,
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

    let (tx, mut rx) = mpsc::channel::<Progress>(1024);
    let (done_tx, done_rx) = oneshot::channel::<SolveOutput>();
    let timed_out = Arc::new(AtomicBool::new(false));
    let observer = JobObserver {
        tx,
        cancel: cancel.clone(),
        timed_out: timed_out.clone(),
        shutdown: inner.shutdown.clone(),
        last_iteration: AtomicU64::new(NONE_YET),
        started: Instant::now(),
    };
    let timeout = inner.config.limits.job_timeout;
    // One timer for the whole run (never with --job-timeout off).
    let limit = async move {
        match timeout {
            Some(t) => tokio::time::sleep(t).await,
            None => std::future::pending().await,
        }
    };
    tokio::pin!(limit);
    inner.pool.spawn(move || {
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| solve(&spec, &observer)));
        drop(observer);
        let _ = done_tx.send(r);
    });

    let mut buf = Vec::with_capacity(256);
    // Events not yet recorded because the store failed; retried with the next batch. Bounded: past the
    // bound, iteration events are dropped (k_done ones are kept: the result does not depend on them, but
    // a client following the job does).
    let mut pending: Vec<NewEvent> = Vec::new();
    let mut poll = tokio::time::interval(Duration::from_millis(500));
    loop {
        tokio::select! {
            n = rx.recv_many(&mut buf, 256) => {
                if n == 0 {
                    break;
                }
                pending.extend(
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
                record(inner, id, &mut pending, &tracker.progress).await;
            }
            _ = &mut limit, if !timed_out.load(Ordering::Relaxed) => {
                tracing::warn!(job = %id, timeout = ?timeout, "the job reached its wall-clock limit");
                timed_out.store(true, Ordering::Relaxed);
            }
            _ = poll.tick() => {
                // A cancellation requested through another replica.
                if let Ok(true) = inner.store.cancel_requested(id).await {
                    cancel.store(true, Ordering::Relaxed);
                }
                if !pending.is_empty() {
                    record(inner, id, &mut pending, &tracker.progress).await;
                }
            }
        }
    }
    // What the solver sent last must be recorded before the terminal status.
    let mut backoff = Duration::from_millis(200);
    while !pending.is_empty() && !inner.shutdown.is_cancelled() {
        record(inner, id, &mut pending, &tracker.progress).await;
        if !pending.is_empty() {
            tokio::select! {
                _ = tokio::time::sleep(backoff) => {}
                _ = inner.shutdown.cancelled() => {}
            }
            backoff = (backoff * 2).min(Duration::from_secs(5));
        }
    }

    let user_cancelled = cancel.load(Ordering::Relaxed);
    Some(match done_rx.await {
        Ok(Ok(Ok(result))) => Outcome::Succeeded(to_json(&result)),
        Ok(Ok(Err(DomainError::Cancelled))) if timed_out.load(Ordering::Relaxed) && !user_cancelled => {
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
        Ok(Ok(Err(DomainError::Cancelled))) if user_cancelled => Outcome::Cancelled,
        Ok(Ok(Err(DomainError::Cancelled))) if inner.shutdown.is_cancelled() => return None,
        Ok(Ok(Err(e))) => Outcome::Failed(failure(&e)),
        Ok(Err(p)) => Outcome::Failed(internal(format!("the solver panicked: {}", panic_message(&p)))),
        Err(_) => Outcome::Failed(internal("the worker pool dropped the job".into())),
    })
}

/// Record the pending events (with the progress they lead to); on failure keep them for the next try.
async fn record(inner: &Arc<Inner>, id: &str, pending: &mut Vec<NewEvent>, progress: &JobProgress) {
    if pending.is_empty() {
        return;
    }
    match inner.store.append_events(id, pending, progress).await {
        Ok(stored) => {
            pending.clear();
            stored.iter().for_each(|e| inner.hub.publish(e));
        }
        Err(e) => {
            ::metrics::counter!(m::STORE_ERRORS, "op" => "append_events").increment(1);
            tracing::warn!(job = %id, error = %e, pending = pending.len(), "cannot record progress; will retry");
            if pending.len() > MAX_PENDING_EVENTS {
                let before = pending.len();
                let mut excess = before - MAX_PENDING_EVENTS;
                pending.retain(|ev| {
                    if excess > 0 && ev.kind == EventKind::Iteration {
                        excess -= 1;
                        false
                    } else {
                        true
                    }
                });
                tracing::warn!(job = %id, dropped = before - pending.len(), "dropped unrecorded iteration events");
            }
        }
    }
}

/// Most events kept in memory while the store cannot record them.
const MAX_PENDING_EVENTS: usize = 20_000;

fn to_json<T: serde::Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or_else(|e| serde_json::json!({ "error": e.to_string() }))
}
