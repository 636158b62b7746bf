//! Recording a run's progress, shared by a job's holder ([`super::run`]) and a k value's runner
//! ([`super::units`]): the observer the solver reports to ([`JobObserver`]), the recorder that appends
//! what it reports to the job's log ([`record_run`]), and the tracker that derives the job's progress
//! from that log ([`ProgressTracker`], [`read_log`]).

use std::collections::HashSet;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime};

use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

use super::Inner;
use super::lease::Held;
use super::metrics as m;
use super::units::JobPrep;
use crate::domain::solve::{CycleRecord, KOptimum, Observer, Phase, Progress, Termination};
use crate::store::model::{BestPlacement, BestSoFar, EventKind, JobProgress, JobStatus, NewEvent, StoredEvent};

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
    /// When the job first started running (its first `running` event), as replayed from its log.
    first_started: Option<SystemTime>,
}

/// Whether a k's `k_done` is the report of a search the job's end interrupted.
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
                // A k that the job's end interrupted reports its best placement, but is not done. The
                // holder takes its report in before the store records it; if the k's own end reached the
                // store first, the store leaves the report out (one `k_done` per k) and the k's own end,
                // read from the log after it, is the one kept.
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

    /// How long ago the job first started, by its log's first `running` event (zero when none was
    /// replayed: this is its first run). The wall-clock limit counts from there, across attempts.
    pub(super) fn running_for(&self) -> Duration {
        self.first_started
            .and_then(|t| SystemTime::now().duration_since(t).ok())
            .unwrap_or_default()
    }

    pub(super) fn replay(&mut self, ev: &StoredEvent) {
        let p = match ev.kind {
            EventKind::Iteration => serde_json::from_value(ev.data.clone()).ok().map(Progress::Iteration),
            EventKind::KDone => serde_json::from_value(ev.data.clone()).ok().map(Progress::KDone),
            EventKind::Status => {
                if self.first_started.is_none() && ev.status() == Some(JobStatus::Running) {
                    self.first_started = humantime::parse_rfc3339(&ev.created_at).ok();
                }
                None
            }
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
    /// Hold the `k_done` event back until this is set or the run stops (`JobsConfig::hold_k_end`).
    hold_end: Option<Arc<AtomicBool>>,
    /// When the last iteration event was passed on, in nanoseconds since `started`.
    last_iteration: AtomicU64,
    started: Instant,
}

/// `JobObserver::last_iteration` before the first event.
const NONE_YET: u64 = u64::MAX;

/// Least time between two step events of one job: at most 20 a second, enough for a live chart, where a
/// job's k values report thousands of steps a second together. Cycle ends always pass.
const STEP_EVENT_INTERVAL: Duration = Duration::from_millis(50);

impl JobObserver {
    pub(super) fn new(
        tx: mpsc::Sender<Progress>,
        cancel: Arc<AtomicBool>,
        held: Arc<Held>,
        timed_out: Arc<AtomicBool>,
        shutdown: CancellationToken,
        hold_end: Option<Arc<AtomicBool>>,
    ) -> JobObserver {
        JobObserver {
            tx,
            cancel,
            held,
            timed_out,
            shutdown,
            hold_end,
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
        if let (Some(release), Progress::KDone(_)) = (&self.hold_end, event) {
            // A test's hold: this thread waits, the pool's others go on.
            while !self.cancelled() && !release.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(10));
            }
            if !release.load(Ordering::Relaxed) {
                // Stopped while held: the k was still running when its job stopped, and a k stopped in
                // its search reports no end of its own (whatever the race with its job's end).
                return;
            }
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

/// Record what a unit of work reports until it has ended (its observer dropped the channel), marking the
/// run timed out at `deadline`. It also looks at the job in the store now and then, for a cancellation or
/// an end that no signal brought (see [`STATE_POLL`]).
pub(super) async fn record_run(
    inner: &Arc<Inner>,
    held: &Held,
    tracker: &mut ProgressTracker,
    rx: &mut mpsc::Receiver<Progress>,
    local: &JobPrep,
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
    // The first look after a period: a run of milliseconds never needs one.
    let mut poll = tokio::time::interval_at(tokio::time::Instant::now() + STATE_POLL, STATE_POLL);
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
                match inner.store.run_state(id).await {
                    Ok(Some(state)) => {
                        if state.cancel_requested {
                            local.cancel.store(true, Ordering::Relaxed);
                        }
                        if state.status.is_terminal() {
                            local.ended.store(true, Ordering::Relaxed);
                        }
                    }
                    Ok(None) => local.ended.store(true, Ordering::Relaxed),
                    Err(_) => {}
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

/// How often a run looks at its job in the store: the longest a run goes on after its job was cancelled or
/// ended when no signal told it (a second process on one SQLite file, a lost notification).
const STATE_POLL: Duration = Duration::from_millis(500);

/// Events not yet known to be recorded. They go to the store in batches whose id and content are fixed
/// from their first attempt on, one batch in flight at a time: when a commit succeeded but its answer was
/// lost, the retry names the same batch and the store returns what it recorded instead of recording it
/// twice. Events that come meanwhile wait in `next`, bounded: past the bound, its oldest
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
                held.refused(inner).await;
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

/// Events read from the store per page of a job's log.
const LOG_PAGE: u32 = 1000;

/// Replay the events an earlier attempt recorded into `tracker`, so that they are not recorded twice.
pub(super) async fn replay_log(inner: &Inner, id: &str, tracker: &mut ProgressTracker) {
    if let Err(e) = read_log(inner, id, &mut 0, tracker).await {
        tracing::warn!(job = %id, error = %e, "cannot read earlier events");
    }
}

/// Read the job's log after event `after` into `tracker`, moving `after` on. A store error stops the
/// reading at the last page read; the caller decides whether that matters.
pub(super) async fn read_log(
    inner: &Inner,
    id: &str,
    after: &mut u64,
    tracker: &mut ProgressTracker,
) -> Result<(), crate::store::StoreError> {
    loop {
        let page = inner.store.events_after(id, *after, LOG_PAGE).await?;
        *after = page.last().map_or(*after, |e| e.seq);
        page.iter().for_each(|e| tracker.replay(e));
        if page.len() < LOG_PAGE as usize {
            return Ok(());
        }
    }
}
