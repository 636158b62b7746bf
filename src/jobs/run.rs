//! The dispatcher and one job's run: claim from the store, solve with the scheduler's fair share of the
//! workers, record progress and the outcome.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tokio::sync::{OwnedSemaphorePermit, mpsc, oneshot};

use super::Inner;
use super::failure::{failure, internal, panic_message, timeout_failure};
use super::lease::{self, Held};
use super::metrics as m;
use super::record::{JobObserver, ProgressTracker, record_run, replay_log};
use super::reference::StoredReference;
use super::units::JobPrep;
use crate::domain::DomainError;
use crate::domain::error::from_json_value;
use crate::domain::solve::Progress;
use crate::domain::spec::JobSpec;
use crate::store::Claimed;
use crate::store::model::{JobRecord, JobStatus, Outcome, StatusChange};

/// Claim queued jobs while fewer than `max_running` run, and k values of open jobs (any replica's)
/// while this replica's pool has room: at most `workers` of one job (a share of its slots, so that one
/// job's k values spread over the replicas) and `workers × max_running` in all (the pool's threads).
/// It looks only for what it was told may be there ([`super::wake`]), and for both now and then.
pub(super) async fn dispatch(inner: Arc<Inner>) {
    let workers = inner.config.workers.max(1);
    let (replica, ttl) = (&inner.config.replica_id, inner.config.lease_ttl);
    let (mut jobs, mut units) = (true, true);
    loop {
        if inner.shutdown.is_cancelled() {
            return;
        }
        let (j, u) = inner.wake.take();
        jobs |= j;
        units |= u;
        if jobs {
            // No slot free: a run's end says so. Nothing queued, or the store away: the next wake-up
            // or poll says when to look again.
            jobs = false;
            if let Ok(permit) = inner.job_slots.clone().try_acquire_owned() {
                match inner.store.claim_next(replica, ttl).await {
                    Ok(Some(c)) => {
                        jobs = true;
                        inner.tasks.spawn(run_job(inner.clone(), c, permit));
                    }
                    Ok(None) => {}
                    Err(e) => {
                        ::metrics::counter!(m::STORE_ERRORS, "op" => "claim").increment(1);
                        tracing::warn!(error = %e, "cannot claim a job");
                    }
                }
            }
        }
        if units {
            units = false;
            if let Ok(permit) = inner.unit_slots.clone().try_acquire_owned() {
                match inner.store.claim_unit(replica, ttl, workers as u32).await {
                    Ok(Some(u)) => {
                        units = true;
                        inner.tasks.spawn(super::units::run_unit(inner.clone(), u, permit));
                    }
                    Ok(None) => {}
                    Err(e) => {
                        ::metrics::counter!(m::STORE_ERRORS, "op" => "claim_unit").increment(1);
                        tracing::warn!(error = %e, "cannot claim a k value");
                    }
                }
            }
        }
        if jobs || units {
            // Claimed one: there may be more.
            continue;
        }
        // Woken by a submission, a job's k values opening or given back, or a run ending, here or (by the
        // store's signal) on another replica; the poll covers a signal that never came.
        tokio::select! {
            _ = inner.wake.notified() => {}
            _ = tokio::time::sleep(CLAIM_POLL) => (jobs, units) = (true, true),
            _ = inner.shutdown.cancelled() => return,
        }
    }
}

/// How often an idle replica looks for work without being told of any: the longest a job or k value
/// waits when its signal is lost (a listener reconnecting), or comes from a second process on one SQLite
/// file, which cannot signal.
const CLAIM_POLL: Duration = Duration::from_secs(1);

async fn run_job(inner: Arc<Inner>, claimed: Claimed, slot: OwnedSemaphorePermit) {
    run_job_in_slot(&inner, claimed).await;
    // The slot is free before the dispatcher is told, so that it finds it free.
    drop(slot);
    inner.wake.jobs();
}

async fn run_job_in_slot(inner: &Arc<Inner>, claimed: Claimed) {
    inner.hub.publish(&claimed.event);
    let rec = claimed.job;
    let held = Arc::new(lease::hold(inner, claimed.lease));
    let id = rec.id.clone();
    let started = Instant::now();
    let outcome = match from_json_value::<JobSpec>(rec.spec.clone()) {
        Err(e) => Some(Outcome::Failed(failure(&DomainError::Spec(e)))),
        Ok(spec) => match StoredReference::of(&rec) {
            Err(e) => Some(Outcome::Failed(internal(e))),
            // An earlier attempt stored the reference as it opened the k values: the same one again.
            Ok(stored) => {
                let local = inner.preps.get(&id, spec, stored.map(|r| r.reference));
                if rec.cancel_requested {
                    local.cancel.store(true, Ordering::Relaxed);
                }
                solve_and_record(inner, &rec, &local, &held).await
            }
        },
    };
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
                // The k values still running here stop now; those elsewhere when the store's signal or
                // their next look at the job tells them.
                inner.preps.ended(&id);
                inner.hub.publish(&ev);
                ::metrics::counter!(m::FINISHED, "status" => status.as_str()).increment(1);
                ::metrics::histogram!(m::DURATION, "status" => status.as_str()).record(started.elapsed().as_secs_f64());
                tracing::info!(job = %id, %status, seconds = started.elapsed().as_secs_f64(), "job finished");
            }
            Ok(None) => held.refused(inner).await,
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
}

/// Run the job as its holder: its reference on this replica, then its k values as units that any
/// replica claims ([`super::units`]; this one too), then its end once every k has ended. `None` when
/// it was stopped by the shutdown.
async fn solve_and_record(
    inner: &Arc<Inner>,
    rec: &JobRecord,
    prep: &Arc<JobPrep>,
    held: &Arc<Held>,
) -> Option<Outcome> {
    let id = &rec.id;
    let mut tracker = ProgressTracker::new(rec.progress.k_total);
    if rec.attempts > 1 {
        // An earlier attempt recorded some events: do not record them twice.
        replay_log(inner, id, &mut tracker).await;
    } else {
        tracker.progress = rec.progress.clone();
    }
    let timeout = inner.config.limits.job_timeout;
    // One deadline for the whole job (none with --job-timeout off), counted from its first start: a job
    // queued again (its replica died or stopped) has what its earlier attempts left of it.
    let ran = tracker.running_for();
    if let Some(t) = timeout
        && ran >= t
    {
        tracing::warn!(job = %id, timeout = ?t, "the job reached its wall-clock limit in earlier attempts");
        return Some(timeout_failure(timeout, &tracker));
    }
    let deadline = timeout.map(|t| tokio::time::Instant::now() + (t - ran));
    let timed_out = Arc::new(AtomicBool::new(false));
    let cancel = &prep.cancel;

    // The reference (docs/method.md §6), with this replica's share of the workers; its search's steps are
    // recorded as a single process records them.
    let (tx, mut rx) = mpsc::channel::<Progress>(1024);
    let (done_tx, done_rx) = oneshot::channel();
    let observer = JobObserver::new(
        tx,
        cancel.clone(),
        held.clone(),
        timed_out.clone(),
        inner.shutdown.clone(),
        None,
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
    record_run(inner, held, &mut tracker, &mut rx, prep, &timed_out, deadline).await;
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
    super::units::await_units(inner, rec, held, prep, k_count, &timed_out, deadline, timeout).await
}

/// What a run that stopped with `e` ends with: cancelled, timed out, failed, or `None` (the shutdown
/// stopped it: it runs again).
fn stopped_or_failed(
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
