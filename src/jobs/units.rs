//! One big job across replicas: a job's k values are units of work that any replica claims,
//! leases and ends like a job, so that one job spreads over every replica's workers.
//!
//! The job's holder ([`super::run`]) computes the reference f1⁰, f2⁰ (docs/method.md §6), stores it with the
//! job as it opens the k values, and waits, following the log for the job's progress, until each has
//! ended; it then ends the job from the k values' optima (Eq. 15) with [`Prepared::finish`]. A replica
//! that claims a k value reads the stored reference ([`solve::prepare_with`]) rather than computing it
//! again: another build or another CPU could give other bits, and one job would then mix references.
//! The reference and each k's optimum go through the store as JSON, which keeps every `f64` exactly
//! (serde_json's `float_roundtrip`), and a k's result depends only on the job, the reference and the k's
//! index, so the result is the same bit for bit as on one process.
//!
//! Each k's events are recorded under its own lease, so a replica that lost it cannot write them; a
//! k whose replica died runs again elsewhere once its lease expired, without recording its events twice.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::time::Duration;

use tokio::sync::{Notify, OwnedSemaphorePermit, mpsc, oneshot};

use super::Inner;
use super::failure::{failure, internal, panic_message, timeout_failure};
use super::lease::{self, Held};
use super::metrics as m;
use super::record::{JobObserver, ProgressTracker, read_log, record_run, replay_log, to_json};
use super::reference::StoredReference;
use crate::domain::DomainError;
use crate::domain::error::from_json_value;
use crate::domain::solve::{self, KOutcome, NoObserver, Observer, Prepared, Progress, ReferenceResult, Termination};
use crate::domain::spec::JobSpec;
use crate::store::model::{EventKind, JobFailure, JobProgress, JobRecord, NewEvent, Outcome};
use crate::store::{ClaimedUnit, Lease, UnitEnd, UnitOutcome};

/// What this replica keeps of a job while it holds the job or runs one of its k values: the reference,
/// computed once for all of them, and the flags and wake-up they share.
pub(super) struct JobPrep {
    spec: JobSpec,
    /// The reference the job's holder stored with the job, if it had stored one when this replica first
    /// took up the job; otherwise this replica computes it (as the holder does, once).
    stored: Option<ReferenceResult>,
    prepared: Mutex<Option<Arc<Prepared>>>,
    /// Cancellation was requested (here or through another replica): the runs here stop.
    pub(super) cancel: Arc<AtomicBool>,
    /// The job has ended (here or on another replica), or its holder here is ending it at its wall-clock
    /// limit: its k values still running here stop.
    pub(super) ended: Arc<AtomicBool>,
    /// Wakes the job's holder, if it is here: a k value ended, or cancellation was requested.
    pub(super) changed: Notify,
}

impl JobPrep {
    /// The prepared job, computed on first use with `observer` (a stopped computation is not kept, so the
    /// next unit computes it again).
    pub(super) fn prepared(&self, observer: &dyn Observer) -> Result<Arc<Prepared>, DomainError> {
        // Held while computing: the job's other units here wait for it instead of computing it again.
        let mut slot = self.prepared.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(p) = &*slot {
            return Ok(p.clone());
        }
        let p = Arc::new(match &self.stored {
            Some(r) => solve::prepare_with(&self.spec, r.clone())?,
            None => solve::prepare(&self.spec, observer)?,
        });
        *slot = Some(p.clone());
        Ok(p)
    }

    /// The prepared job, if it has been computed (never computes it: for the async side).
    pub(super) fn computed(&self) -> Option<Arc<Prepared>> {
        self.prepared.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

/// The prepared jobs of this replica, for as long as a unit of the job holds them.
#[derive(Default)]
pub(super) struct Preps(Mutex<HashMap<String, Weak<JobPrep>>>);

impl Preps {
    /// The job's entry, made with `spec` and the `stored` reference if this replica has none for it yet.
    pub(super) fn get(&self, job_id: &str, spec: JobSpec, stored: Option<ReferenceResult>) -> Arc<JobPrep> {
        let mut map = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(p) = map.get(job_id).and_then(Weak::upgrade) {
            return p;
        }
        map.retain(|_, w| w.strong_count() > 0);
        let p = Arc::new(JobPrep {
            spec,
            stored,
            prepared: Mutex::new(None),
            cancel: Arc::new(AtomicBool::new(false)),
            ended: Arc::new(AtomicBool::new(false)),
            changed: Notify::new(),
        });
        map.insert(job_id.to_string(), Arc::downgrade(&p));
        p
    }

    /// The job, if this replica holds it or runs one of its k values.
    pub(super) fn find(&self, job_id: &str) -> Option<Arc<JobPrep>> {
        self.0
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .get(job_id)
            .and_then(Weak::upgrade)
    }

    /// Cancellation of the job was requested: its runs here stop, its holder (if here) ends it.
    pub(super) fn cancel(&self, job_id: &str) {
        if let Some(p) = self.find(job_id) {
            p.cancel.store(true, Ordering::Relaxed);
            p.changed.notify_one();
        }
    }

    /// A k value of the job ended: its holder (if here) looks at its k values again.
    pub(super) fn unit_ended(&self, job_id: &str) {
        if let Some(p) = self.find(job_id) {
            p.changed.notify_one();
        }
    }

    /// The job ended: its k values still running here stop.
    pub(super) fn ended(&self, job_id: &str) {
        if let Some(p) = self.find(job_id) {
            p.ended.store(true, Ordering::Relaxed);
        }
    }
}

/// A unit's view of the reference computation: it may stop it, but the steps of the reference search are
/// the job holder's to record.
struct Quiet<'a>(&'a dyn Observer);

impl Observer for Quiet<'_> {
    fn on_progress(&self, _: &Progress) {}
    fn cancelled(&self) -> bool {
        self.0.cancelled()
    }
}

/// Run one claimed k value: compute it with this replica's fair share of the workers, record its events
/// under its lease, then its outcome; that end claims the job's next queued k for this replica
/// ([`Store::finish_unit`](crate::store::Store::finish_unit)), which runs in the same slot with what
/// this replica has prepared of the job, and so on until none is left. A replica that holds a k of a job
/// thus goes on with that job: no claim of its own per k, no new reading of the job.
pub(super) async fn run_unit(inner: Arc<Inner>, claimed: ClaimedUnit, slot: OwnedSemaphorePermit) {
    run_units_in_slot(&inner, claimed).await;
    // The slot is free before the dispatcher is told, so that it finds it free.
    drop(slot);
    inner.wake.units();
}

async fn run_units_in_slot(inner: &Arc<Inner>, claimed: ClaimedUnit) {
    let rec = claimed.job;
    // Every k of the job would fail the same way: none is claimed after this one.
    let spec = match from_json_value::<JobSpec>(rec.spec.clone()) {
        Ok(spec) => spec,
        Err(e) => return fail_unit(inner, claimed.lease, failure(&DomainError::Spec(e))).await,
    };
    let stored = match StoredReference::of(&rec) {
        Ok(r) => r.map(|r| r.reference),
        Err(e) => return fail_unit(inner, claimed.lease, internal(e)).await,
    };
    let prep = inner.preps.get(&rec.id, spec, stored);
    if rec.cancel_requested {
        prep.cancel.store(true, Ordering::Relaxed);
    }
    let mut lease = claimed.lease;
    while let Some(next) = run_k(inner, &prep, Arc::new(lease::hold(inner, lease))).await {
        lease = next;
    }
}

/// End the k value `lease` leases with `failure`, claiming no other.
async fn fail_unit(inner: &Arc<Inner>, lease: Lease, failure: JobFailure) {
    let held = lease::hold(inner, lease);
    end_unit(inner, &held, UnitOutcome::Failed(failure), false).await;
}

/// Run the k value `held` leases, and record how it ended; the job's next k, if that end claimed one.
async fn run_k(inner: &Arc<Inner>, prep: &Arc<JobPrep>, held: Arc<Held>) -> Option<Lease> {
    let id = held.lease.job_id.clone();
    let k_index = held.lease.unit.expect("a k value's lease") as usize;
    let mut tracker = ProgressTracker::default();
    if held.lease.attempt > 1 {
        // An earlier run of this k recorded some of its events: do not record them twice.
        replay_log(inner, &id, &mut tracker).await;
    }
    let (tx, mut rx) = mpsc::channel::<Progress>(1024);
    let (done_tx, done_rx) = oneshot::channel();
    // A unit stops when the job is cancelled or has ended (a timeout or a failure at another k).
    let observer = JobObserver::new(
        tx,
        prep.cancel.clone(),
        held.clone(),
        prep.ended.clone(),
        inner.shutdown.clone(),
        inner
            .config
            .hold_k_end
            .as_ref()
            .filter(|h| h.k_index == k_index)
            .map(|h| h.release.clone()),
    );
    let p = prep.clone();
    inner.scheduler.run(
        &id,
        Arc::new(observer),
        move |obs| p.prepared(&Quiet(obs))?.run_k(k_index, obs),
        move |r| {
            let _ = done_tx.send(r);
        },
    );
    // The job's wall-clock limit is its holder's to enforce.
    record_run(inner, &held, &mut tracker, &mut rx, prep, &prep.ended, None).await;
    let outcome = match done_rx.await {
        Ok(Ok(Ok(opt))) => UnitOutcome::Done(to_json(&opt)),
        Ok(Ok(Err(DomainError::Cancelled))) => {
            // Stopped (cancelled, its job ended, shutting down, lease lost): the job's holder ends a
            // cancelled job, and a k given back runs elsewhere.
            give_back(inner, &held).await;
            return None;
        }
        Ok(Ok(Err(e))) => UnitOutcome::Failed(failure(&e)),
        Ok(Err(p)) => UnitOutcome::Failed(internal(format!(
            "the solver panicked at k index {k_index}: {}",
            panic_message(&p)
        ))),
        Err(_) => UnitOutcome::Failed(internal("the worker pool dropped a k value".into())),
    };
    // A job stopping here (cancelled, or at its limit) needs no more of its k values run.
    let go_on = !prep.cancel.load(Ordering::Relaxed) && !prep.ended.load(Ordering::Relaxed);
    let next = end_unit(inner, &held, outcome, go_on).await;
    if held.is_lost() {
        // Its end was refused: the k is another replica's now, or its job has ended.
        give_back(inner, &held).await;
    }
    // The holder of the job, if it is here; one elsewhere hears of it from the store's signal.
    prep.changed.notify_one();
    next
}

/// Give a k value whose run stopped back to the queue. The release is fenced by this lease (its replica
/// and attempt), so it changes nothing once another replica holds the k; after the job's end (which
/// refuses this lease's writes) it clears a lease that would otherwise show the k running here until it
/// lapsed, although it no longer runs anywhere.
async fn give_back(inner: &Arc<Inner>, held: &Held) {
    match inner.store.release_unit(&held.lease).await {
        Ok(_) => held.release(),
        Err(e) => {
            tracing::warn!(job = %held.lease.job_id, k_index = ?held.lease.unit, error = %e,
                "cannot give a k value back; its lease will expire")
        }
    }
}

/// Record a k value's outcome, retrying while the store is down (the k stays leased meanwhile; if the
/// lease lapses, the k runs again elsewhere and, being deterministic, ends the same). With `go_on`, the
/// job's next k, claimed for this replica with the end unless the replica is shutting down.
async fn end_unit(inner: &Arc<Inner>, held: &Held, outcome: UnitOutcome, go_on: bool) -> Option<Lease> {
    let mut backoff = Duration::from_millis(200);
    while !held.is_lost() {
        let next = (go_on && !inner.shutdown.is_cancelled()).then_some(inner.config.lease_ttl);
        match inner.store.finish_unit(&held.lease, &outcome, next).await {
            Ok(UnitEnd::Recorded { next }) => {
                held.release();
                return next;
            }
            Ok(UnitEnd::Refused) => held.refused(inner).await,
            Err(e) => {
                ::metrics::counter!(m::STORE_ERRORS, "op" => "finish_unit").increment(1);
                tracing::warn!(job = %held.lease.job_id, error = %e, retry_in = ?backoff, "cannot record the end of a k value");
                tokio::select! {
                    _ = tokio::time::sleep(backoff) => {}
                    _ = inner.shutdown.cancelled() => return None,
                }
                backoff = (backoff * 2).min(Duration::from_secs(5));
            }
        }
    }
    None
}

/// Before a cancelled or timed-out job ends, the k values still running end too, each with the best
/// placement its recorded events had reached, evaluated again (on the pool, in the job's lane) and
/// recorded as its `k_done` with the `termination` that stopped it: the job's log, and a timeout's
/// `best_so_far`, then say what every k had found and why it stopped. Their own runs stop when the job
/// has ended (their later events are refused).
async fn interrupt_units(
    inner: &Arc<Inner>,
    held: &Arc<Held>,
    prep: &Arc<JobPrep>,
    log: &mut ProgressTracker,
    after: &mut u64,
    termination: Termination,
) {
    let unfinished = log.unfinished();
    if unfinished.is_empty() {
        return;
    }
    let id = held.lease.job_id.clone();
    let (done_tx, done_rx) = oneshot::channel();
    let prep = prep.clone();
    inner.scheduler.run(
        &id,
        Arc::new(NoObserver),
        move |obs| {
            prep.prepared(obs).map(|p| {
                unfinished
                    .into_iter()
                    .filter_map(|(k, r)| {
                        let best = r.placement?;
                        Some(p.interrupted_optimum(k, best, r.history, r.evaluations, termination))
                    })
                    .collect::<Vec<_>>()
            })
        },
        move |r| {
            let _ = done_tx.send(r);
        },
    );
    let optima = match done_rx.await {
        Ok(Ok(Ok(optima))) => optima,
        _ => {
            tracing::warn!(job = %id, "cannot evaluate what the interrupted k values had reached");
            return;
        }
    };
    // A k that ended on its own meanwhile keeps its own end; one that ends between this read and the
    // record below keeps it too: the store records one `k_done` per k, the first to reach it, and the
    // log read after the record brings the k's own end to `log` (see `ProgressTracker::ingest`).
    if let Err(e) = read_log(inner, &id, after, log).await {
        tracing::warn!(job = %id, error = %e, "cannot read the job's events before recording its interrupted k values");
    }
    let events: Vec<NewEvent> = optima
        .into_iter()
        .filter(|k| log.ingest(&Progress::KDone(k.clone())))
        .map(|k| NewEvent {
            kind: EventKind::KDone,
            data: to_json(&k),
        })
        .collect();
    let batch = uuid::Uuid::new_v4().simple().to_string();
    match inner
        .store
        .append_events(&held.lease, &batch, &events, &log.progress)
        .await
    {
        Ok(Some(stored)) => stored.iter().for_each(|e| inner.hub.publish(e)),
        Ok(None) => {
            held.refused(inner).await;
            return;
        }
        Err(e) => {
            tracing::warn!(job = %id, error = %e, "cannot record the ends of the interrupted k values");
            return;
        }
    }
    let written = log.progress.clone();
    if let Err(e) = read_log(inner, &id, after, log).await {
        tracing::warn!(job = %id, error = %e, "cannot read the job's events after recording its interrupted k values");
    }
    // A k's own end that was recorded instead of its report counts as done: the record says so too.
    if log.progress != written {
        let batch = uuid::Uuid::new_v4().simple().to_string();
        match inner.store.append_events(&held.lease, &batch, &[], &log.progress).await {
            Ok(Some(_)) => {}
            Ok(None) => held.refused(inner).await,
            Err(e) => tracing::warn!(job = %id, error = %e, "cannot record the progress of the interrupted job"),
        }
    }
}

/// How often the job's holder looks at its k values while they run, besides when it is told that one
/// ended or that cancellation was requested (the signal of a replica that stopped before sending it, or
/// of a second process on one SQLite file, comes no other way), and reads its log: the job's progress in
/// its record is this fresh (its events, which a client follows, are live), and a k's end alone, before
/// the last, is only counted.
const FOLLOW_POLL: Duration = Duration::from_secs(1);

/// How long the holder waits before trying again to open the k values when the store is away.
const OPEN_RETRY: Duration = Duration::from_millis(200);

/// The job holder's second half: open the `k_count` k values to claims, taking this replica's share of
/// them at once, follow the log (for the job's progress, and `best_so_far` on a timeout) until each k has
/// ended, then end the job. `None` when the shutdown stopped it (or the lease was lost: the caller
/// checks).
#[allow(clippy::too_many_arguments)]
pub(super) async fn await_units(
    inner: &Arc<Inner>,
    rec: &JobRecord,
    held: &Arc<Held>,
    prep: &Arc<JobPrep>,
    k_count: usize,
    timed_out: &AtomicBool,
    deadline: Option<tokio::time::Instant>,
    timeout: Option<Duration>,
) -> Option<Outcome> {
    let id = held.lease.job_id.clone();
    let cancel = &*prep.cancel;
    // This replica's share of the k values (as many as a claim by its dispatcher could take, while its
    // pool has room) is claimed with the opening: the holder runs them without a claim of their own.
    let share = k_count.min(inner.config.workers.max(1));
    let mut slots: Vec<_> = std::iter::from_fn(|| inner.unit_slots.clone().try_acquire_owned().ok())
        .take(share)
        .collect();
    // The reference as this replica holds it: the one computed here, or the one an earlier attempt stored.
    let Some(prepared) = prep.computed() else {
        return Some(Outcome::Failed(internal(
            "the job's reference was not kept after it was computed".into(),
        )));
    };
    let reference = to_json(&StoredReference::new(prepared.reference().clone()));
    // A store that is away (locked, cut off) is waited for while the lease holds: giving up here would
    // leave the job to lapse and run again from the start a lease TTL later.
    loop {
        let (ttl, claim) = (inner.config.lease_ttl, slots.len() as u32);
        match inner
            .store
            .open_units(&held.lease, k_count as u32, claim, ttl, &reference)
            .await
        {
            Ok(Some(opened)) => {
                for lease in opened.claimed {
                    let slot = slots.pop().expect("no more k values claimed than slots taken");
                    let unit = ClaimedUnit {
                        job: rec.clone(),
                        lease,
                    };
                    inner.tasks.spawn(run_unit(inner.clone(), unit, slot));
                }
                // Slots not used are free again; the k values left are any replica's to claim.
                let spare = !slots.is_empty();
                slots.clear();
                if opened.unclaimed || spare {
                    inner.wake.units();
                }
                break;
            }
            Ok(None) => {
                held.refused(inner).await;
                return None;
            }
            Err(e) => {
                ::metrics::counter!(m::STORE_ERRORS, "op" => "open_units").increment(1);
                tracing::warn!(job = %id, error = %e, "cannot open the k values of a job; will retry");
                tokio::select! {
                    _ = tokio::time::sleep(OPEN_RETRY) => {}
                    _ = inner.shutdown.cancelled() => return None,
                }
                if held.is_lost() {
                    return None;
                }
            }
        }
    }
    let mut log = ProgressTracker::new(k_count as u32);
    let mut after = 0;
    let mut written = None::<JobProgress>;
    let outcomes = loop {
        let limit = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(d).await,
                None => std::future::pending().await,
            }
        };
        let polled = tokio::select! {
            _ = prep.changed.notified() => false,
            _ = tokio::time::sleep(FOLLOW_POLL) => true,
            _ = limit, if !timed_out.load(Ordering::Relaxed) => {
                timed_out.store(true, Ordering::Relaxed);
                // The job's k values running here stop now, as for a cancel: they hold this replica's
                // slots, and the end below needs one. Those elsewhere stop once that end is recorded.
                prep.ended.store(true, Ordering::Relaxed);
                false
            }
            _ = inner.shutdown.cancelled() => return None,
        };
        if held.is_lost() {
            return None;
        }
        // A cancellation whose signal never came (a cancellation told reaches `cancel` directly).
        if polled
            && let Ok(Some(state)) = inner.store.run_state(&id).await
            && state.cancel_requested
        {
            cancel.store(true, Ordering::Relaxed);
        }
        // Whether every k has ended, asked before reading the log: a k's events are recorded before its
        // end, so the progress below then counts them all.
        let all_ended = match inner.store.units_ended(&id).await {
            Ok(n) => n as usize == k_count,
            Err(e) => {
                tracing::warn!(job = %id, error = %e, "cannot count the ended k values of a job; will retry");
                false
            }
        };
        let (cancelled, timed) = (cancel.load(Ordering::Relaxed), timed_out.load(Ordering::Relaxed));
        // The log is followed at each poll (the job's progress in its record), and read whole before the
        // job ends; a k's end alone, before the last, needs nothing more.
        if !(polled || all_ended || cancelled || timed) {
            continue;
        }
        // Every replica's events of this job, for its progress.
        if let Err(e) = read_log(inner, &id, &mut after, &mut log).await {
            tracing::warn!(job = %id, error = %e, "cannot read the job's events; will retry");
        }
        if written.as_ref() != Some(&log.progress) {
            match inner.store.append_events(&held.lease, "", &[], &log.progress).await {
                Ok(Some(_)) => written = Some(log.progress.clone()),
                Ok(None) => {
                    held.refused(inner).await;
                    return None;
                }
                Err(e) => tracing::warn!(job = %id, error = %e, "cannot record the progress of a job; will retry"),
            }
        }
        // After the log is read, so that the k values still running are known with what they reached.
        if cancelled {
            interrupt_units(inner, held, prep, &mut log, &mut after, Termination::Cancelled).await;
            return Some(Outcome::Cancelled);
        }
        if timed {
            tracing::warn!(job = %id, timeout = ?timeout, "the job reached its wall-clock limit");
            interrupt_units(inner, held, prep, &mut log, &mut after, Termination::Timeout).await;
            return Some(timeout_failure(timeout, &log));
        }
        if all_ended && written.as_ref() == Some(&log.progress) {
            match inner.store.unit_outcomes(&id).await {
                Ok(o) if o.len() == k_count && o.iter().all(Option::is_some) => break o,
                Ok(o) => tracing::warn!(job = %id, ended = o.iter().flatten().count(), k_count,
                    "the k values of a job counted ended are not all read ended; will retry"),
                Err(e) => tracing::warn!(job = %id, error = %e, "cannot read the k values of a job; will retry"),
            }
        }
    };
    // The first failure in k order, as a single process reports it; else the optimum of each k.
    let mut per_k = Vec::with_capacity(k_count);
    for o in outcomes.into_iter().flatten() {
        match o {
            UnitOutcome::Failed(f) => return Some(Outcome::Failed(f)),
            UnitOutcome::Done(v) => match serde_json::from_value::<KOutcome>(v) {
                Ok(k) => per_k.push(k),
                Err(e) => {
                    return Some(Outcome::Failed(internal(format!("a k value's stored optimum: {e}"))));
                }
            },
        }
    }
    // The end (Eq. 15, and the best placement's trajectory) is CPU work: on the pool, in the job's lane.
    let (done_tx, done_rx) = oneshot::channel();
    let prep = prep.clone();
    inner.scheduler.run(
        &id,
        Arc::new(NoObserver),
        move |obs| prep.prepared(obs).and_then(|p| p.finish(per_k)),
        move |r| {
            let _ = done_tx.send(r);
        },
    );
    Some(match done_rx.await {
        Ok(Ok(Ok(result))) => Outcome::Succeeded(to_json(&result)),
        Ok(Ok(Err(e))) => Outcome::Failed(failure(&e)),
        Ok(Err(p)) => Outcome::Failed(internal(format!("the solver panicked: {}", panic_message(&p)))),
        Err(_) => Outcome::Failed(internal("the worker pool dropped the job".into())),
    })
}
