//! Retention: the events and k values of a job that ended more than `--retention` ago are deleted, its
//! record, document and result kept. `GET` of such a job still answers as before; its event stream
//! replays a short log made from the record ([`pruned_log`]): its `queued` status and its terminal one.

use std::sync::Arc;
use std::time::{Duration, SystemTime};

use super::Inner;
use super::metrics as m;
use crate::store::model::{EventKind, JobRecord, JobStatus, NewEvent, StatusChange, StoredEvent};

/// The default retention: a month of events, which is what a planner looks back at; the results stay.
pub const DEFAULT_RETENTION: Duration = Duration::from_secs(30 * 24 * 3600);

/// Jobs pruned per transaction: short transactions, so that pruning a large backlog never holds the
/// database for long.
const PRUNE_BATCH: u32 = 500;

/// How often to prune: a quarter of the retention (so that events outlive it by at most that much),
/// between a second and an hour.
fn period(retention: Duration) -> Duration {
    (retention / 4).clamp(Duration::from_secs(1), Duration::from_secs(3600))
}

/// Prune, now and then every [`period`], until the shutdown.
pub(super) async fn prune(inner: Arc<Inner>, retention: Duration) {
    loop {
        let cutoff = SystemTime::now()
            .checked_sub(retention)
            .unwrap_or(SystemTime::UNIX_EPOCH);
        let cutoff = humantime::format_rfc3339_millis(cutoff).to_string();
        let mut pruned = 0;
        loop {
            match inner.store.prune(&cutoff, PRUNE_BATCH).await {
                Ok(n) => {
                    pruned += n;
                    if n < u64::from(PRUNE_BATCH) || inner.shutdown.is_cancelled() {
                        break;
                    }
                }
                Err(e) => {
                    ::metrics::counter!(m::STORE_ERRORS, "op" => "prune").increment(1);
                    tracing::warn!(error = %e, "cannot delete the events of old jobs; will retry");
                    break;
                }
            }
        }
        if pruned > 0 {
            tracing::info!(jobs = pruned, ended_before = %cutoff, "deleted the events and k values of old jobs");
        }
        tokio::select! {
            _ = tokio::time::sleep(period(retention)) => {}
            _ = inner.shutdown.cancelled() => return,
        }
    }
}

/// The log a pruned job's event stream replays: `queued` at its creation, then its terminal status at its
/// end, with its failure or the reason it was cancelled, and a word on where the rest went.
pub(super) fn pruned_log(job: &JobRecord) -> Vec<StoredEvent> {
    let end = StatusChange {
        status: job.status,
        reason: Some(match &job.error {
            Some(f) => f.message.clone(),
            None => "the events of this job were deleted after the server's retention period (--retention); \
                     its record and result are kept"
                .to_string(),
        }),
        error: job.error.clone(),
    };
    let event = |seq, change: &StatusChange, at: &str| {
        let new = NewEvent::status(change);
        debug_assert_eq!(new.kind, EventKind::Status);
        StoredEvent {
            job_id: job.id.clone(),
            seq,
            kind: new.kind,
            data: new.data,
            created_at: at.to_string(),
        }
    };
    let ended = job.finished_at.as_deref().unwrap_or(&job.created_at);
    vec![
        event(1, &StatusChange::new(JobStatus::Queued), &job.created_at),
        event(2, &end, ended),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pruning_runs_a_quarter_of_the_retention_apart_within_a_second_and_an_hour() {
        assert_eq!(period(DEFAULT_RETENTION), Duration::from_secs(3600));
        assert_eq!(period(Duration::from_secs(60)), Duration::from_secs(15));
        assert_eq!(period(Duration::from_millis(100)), Duration::from_secs(1));
    }
}
