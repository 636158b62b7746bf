//! Leases of running jobs. A claim leases the job to this replica for `lease_ttl`; while it
//! runs, a heartbeat renews the lease every third of the TTL, so two renewals can fail before it lapses.
//! Every replica that runs jobs also reaps: running jobs whose lease expired (their replica died, was
//! paused, or lost the database) are queued again, or end `abandoned` after `max_attempts` runs.
//! Recording progress and the outcome is fenced by the lease in the store, so a worker that lost its
//! lease stops at its next write and cannot write over the next holder's log.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use tokio_util::sync::CancellationToken;

use super::Inner;
use super::metrics as m;
use crate::store::Lease;

/// A lease this replica holds, and whether it has learnt that it lost it. Dropping it (the run has
/// ended) stops the heartbeat.
pub(super) struct Held {
    pub lease: Lease,
    lost: Arc<AtomicBool>,
    stop: CancellationToken,
}

impl Held {
    pub fn is_lost(&self) -> bool {
        self.lost.load(Ordering::Relaxed)
    }

    /// The store refused a write: another replica has the lease now, or the job has ended. The run
    /// stops.
    pub async fn refused(&self, inner: &Inner) {
        refused(inner, &self.lease, &self.lost).await;
    }

    /// The run's end is recorded: stop renewing (a renewal now would find the lease gone).
    pub fn release(&self) {
        self.stop.cancel();
    }
}

impl Drop for Held {
    fn drop(&mut self) {
        self.stop.cancel();
    }
}

/// The store refused a write or a renewal of `lease`: it was lost (it expired and was taken back), or,
/// for a k value's lease, its job ended (its holder, here or on another replica, or the reaper ended it),
/// which loses nothing and is not counted as a lost lease. A job's own lease is refused only once lost:
/// a job that ends under its lease ends by its holder's write.
async fn refused(inner: &Inner, lease: &Lease, lost: &AtomicBool) {
    if lost.load(Ordering::Relaxed) {
        return;
    }
    let job_ended = lease.unit.is_some()
        && matches!(inner.store.run_state(&lease.job_id).await, Ok(Some(s)) if s.status.is_terminal());
    if lost.swap(true, Ordering::Relaxed) {
        return;
    }
    if job_ended {
        tracing::info!(job = %lease.job_id, k_index = ?lease.unit, attempt = lease.attempt,
            "the job of this k value ended; stopping its run here");
    } else {
        ::metrics::counter!(m::LEASES_LOST).increment(1);
        tracing::warn!(job = %lease.job_id, k_index = ?lease.unit, attempt = lease.attempt,
            "lost the lease of a running job or k value (it expired and was taken back); stopping this run");
    }
}

/// How often the holder renews: a third of the TTL.
fn renew_period(ttl: Duration) -> Duration {
    (ttl / 3).max(Duration::from_millis(10))
}

/// Hold a claimed job's lease: renew it until the returned handle is dropped or released.
pub(super) fn hold(inner: &Arc<Inner>, lease: Lease) -> Held {
    match lease.unit {
        None => tracing::info!(job = %lease.job_id, replica = %lease.replica, attempt = lease.attempt, "claimed a job"),
        Some(k) => tracing::info!(job = %lease.job_id, k_index = k, replica = %lease.replica, attempt = lease.attempt,
            "claimed a k value"),
    }
    let held = Held {
        lease,
        lost: Arc::new(AtomicBool::new(false)),
        stop: CancellationToken::new(),
    };
    // The heartbeat owns copies, not the handle, so that dropping the handle ends it.
    let (lease, lost, stop, i) = (held.lease.clone(), held.lost.clone(), held.stop.clone(), inner.clone());
    inner.tasks.spawn(async move {
        let ttl = i.config.lease_ttl;
        let mut period = renew_period(ttl);
        loop {
            tokio::select! {
                _ = tokio::time::sleep(period) => {}
                _ = stop.cancelled() => return,
            }
            match i.store.renew(&lease, ttl).await {
                Ok(true) => period = renew_period(ttl),
                // Gone because the run just recorded its end: nothing was lost.
                Ok(false) if stop.is_cancelled() => return,
                Ok(false) => return refused(&i, &lease, &lost).await,
                Err(e) => {
                    // Try again sooner: the lease lapses only if the store stays away for the TTL.
                    ::metrics::counter!(m::STORE_ERRORS, "op" => "renew").increment(1);
                    tracing::warn!(job = %lease.job_id, error = %e, "cannot renew a lease; retrying");
                    period = (renew_period(ttl) / 4).max(Duration::from_millis(10));
                }
            }
        }
    });
    held
}

/// Take back expired leases, every third of the TTL, until the shutdown.
pub(super) async fn reap(inner: Arc<Inner>) {
    let period = renew_period(inner.config.lease_ttl);
    loop {
        match inner.store.reap_expired(inner.config.max_attempts).await {
            Ok(events) => {
                for ev in &events {
                    let status = ev.status().map_or("?", |s| s.as_str());
                    tracing::warn!(job = %ev.job_id, %status, reason = ?ev.data.get("reason"),
                        "took back a job whose lease expired");
                    ::metrics::counter!(m::LEASES_EXPIRED, "then" => status).increment(1);
                    if ev.is_terminal() {
                        inner.preps.ended(&ev.job_id);
                        ::metrics::counter!(m::FINISHED, "status" => status).increment(1);
                    }
                    inner.hub.publish(ev);
                }
                if !events.is_empty() {
                    inner.wake.all();
                }
            }
            Err(e) => {
                ::metrics::counter!(m::STORE_ERRORS, "op" => "reap").increment(1);
                tracing::warn!(error = %e, "cannot look for expired leases");
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(period) => {}
            _ = inner.shutdown.cancelled() => return,
        }
    }
}
