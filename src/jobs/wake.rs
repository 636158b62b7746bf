//! What wakes the dispatcher, and what it should then look for: a job to claim, k values to claim, or
//! both. Each waker says which, so that a submission does not cost a claim of k values nor a k value's
//! end a claim of a job; a wake-up is never lost (a notification sent while the dispatcher is busy is
//! kept for its next wait).

use std::sync::atomic::{AtomicBool, Ordering};

use tokio::sync::Notify;

#[derive(Default)]
pub(super) struct Wake {
    notify: Notify,
    jobs: AtomicBool,
    units: AtomicBool,
}

impl Wake {
    /// A job may be claimable: queued, queued again, or a job slot came free.
    pub(super) fn jobs(&self) {
        self.jobs.store(true, Ordering::Release);
        self.notify.notify_one();
    }

    /// k values may be claimable: opened, given back, or a k value's slot came free.
    pub(super) fn units(&self) {
        self.units.store(true, Ordering::Release);
        self.notify.notify_one();
    }

    /// Anything may be claimable (signals were missed, expired leases were taken back).
    pub(super) fn all(&self) {
        self.jobs.store(true, Ordering::Release);
        self.units.store(true, Ordering::Release);
        self.notify.notify_one();
    }

    /// What to look for since the last call: (jobs, k values).
    pub(super) fn take(&self) -> (bool, bool) {
        (
            self.jobs.swap(false, Ordering::AcqRel),
            self.units.swap(false, Ordering::AcqRel),
        )
    }

    pub(super) async fn notified(&self) {
        self.notify.notified().await
    }
}
