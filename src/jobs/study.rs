//! Comparison studies over the job service: a study's candidates are ordinary jobs, inserted with the
//! study in one transaction, claimed and run by any replica like every job (their k values spread over
//! the replicas too). A study keeps no state of its own beyond its document and a cancellation flag:
//! its status and its ranking are read off its jobs, so every replica answers the same.

use futures::StreamExt;
use serde::Serialize;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

use super::{Caller, IdempotencyKey, JobService, ServiceError, off_runtime};
use crate::domain::SpecError;
use crate::domain::solve::SolveResult;
use crate::domain::study::{CandidateOutcome, StudyResult, StudySpec, rank, within_candidate};
use crate::store::model::{JobRecord, JobStatus, StoredEvent, now_rfc3339};
use crate::store::{NewJob, NewStudy, QueueCaps, StudyInserted, StudyRecord};

/// Where a study stands, from its jobs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum StudyStatus {
    /// No candidate has started.
    Queued,
    /// Some candidate runs or waits.
    Running,
    /// Every candidate's job has ended, without a cancellation: the ranking is there (a candidate that
    /// could not be placed is in it, with its reason).
    Succeeded,
    /// Cancelled: its jobs are cancelled (those that had ended keep their results).
    Cancelled,
}

impl StudyStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            StudyStatus::Queued => "queued",
            StudyStatus::Running => "running",
            StudyStatus::Succeeded => "succeeded",
            StudyStatus::Cancelled => "cancelled",
        }
    }

    pub fn is_terminal(self) -> bool {
        matches!(self, StudyStatus::Succeeded | StudyStatus::Cancelled)
    }
}

/// A study as the transports show it.
#[derive(Debug, Clone)]
pub struct Study {
    pub record: StudyRecord,
    pub spec: StudySpec,
    pub status: StudyStatus,
    /// Once it has succeeded.
    pub result: Option<StudyResult>,
}

impl Study {
    fn of(record: StudyRecord) -> Result<Study, ServiceError> {
        let spec: StudySpec = serde_json::from_value(record.spec.clone())
            .map_err(|e| ServiceError::Internal(format!("stored study `{}` does not read: {e}", record.id)))?;
        let ended = record.jobs.iter().all(|j| j.status.is_terminal());
        let status = if ended && record.cancel_requested {
            StudyStatus::Cancelled
        } else if ended {
            StudyStatus::Succeeded
        } else if record.jobs.iter().all(|j| j.status == JobStatus::Queued) {
            StudyStatus::Queued
        } else {
            StudyStatus::Running
        };
        let result = (status == StudyStatus::Succeeded).then(|| {
            rank(
                &spec,
                record.jobs.iter().map(|j| (Some(j.id.clone()), outcome(j))).collect(),
            )
        });
        Ok(Study {
            record,
            spec,
            status,
            result,
        })
    }
}

/// One event of a study's stream.
#[derive(Debug, Clone)]
pub enum StudyEvent {
    /// An event of candidate `candidate`'s job, as that job's own stream has it.
    Job { candidate: usize, event: StoredEvent },
    /// Every job's stream has ended: the study as it stands then, with its ranking.
    Ended(Box<Study>),
}

/// How a candidate's ended job counts in the ranking.
fn outcome(job: &JobRecord) -> CandidateOutcome {
    match (&job.status, &job.result, &job.error) {
        (JobStatus::Succeeded, Some(r), _) => match serde_json::from_value::<SolveResult>(r.clone()) {
            Ok(r) => CandidateOutcome::Placed(Box::new(r.best)),
            Err(e) => CandidateOutcome::NotPlaced(format!("its result does not read: {e}")),
        },
        (_, _, Some(f)) => CandidateOutcome::NotPlaced(format!("{}: {}", f.code, f.message)),
        (status, _, None) => CandidateOutcome::NotPlaced(format!("its job was {status}")),
    }
}

impl JobService {
    /// Validate a study (each candidate's job as a job is validated, errors named where the study has
    /// the field) and persist it with its queued jobs. True with it when an earlier submission with the
    /// same idempotency key had created it.
    pub async fn submit_study(
        &self,
        caller: &Caller,
        spec: StudySpec,
        idempotency_key: Option<IdempotencyKey>,
    ) -> Result<(Study, bool), ServiceError> {
        if self.inner.shutdown.is_cancelled() {
            return Err(ServiceError::Unavailable("the server is shutting down".into()));
        }
        let max = self.inner.config.limits.max_candidates;
        let candidate_specs = {
            let spec = spec.clone();
            off_runtime(move || Ok(spec.candidate_jobs(max)?)).await?
        };
        let owner = caller.owner().to_string();
        let created_at = now_rfc3339();
        let mut jobs = Vec::with_capacity(candidate_specs.len());
        for (i, job) in candidate_specs.into_iter().enumerate() {
            let (job, k_total) = self.admit(job).await.map_err(|e| match e {
                ServiceError::Invalid(e) => ServiceError::Invalid(within_candidate(e, i)),
                e => e,
            })?;
            jobs.push(NewJob {
                id: uuid::Uuid::new_v4().to_string(),
                spec: serde_json::to_value(&job).map_err(|e| ServiceError::Internal(e.to_string()))?,
                k_total,
                created_at: created_at.clone(),
                owner: owner.clone(),
                idempotency_key: None,
            });
        }
        let document = serde_json::to_value(&spec).map_err(|e| ServiceError::Internal(e.to_string()))?;
        let study = NewStudy {
            id: uuid::Uuid::new_v4().to_string(),
            spec: document.clone(),
            created_at,
            owner,
            idempotency_key: idempotency_key.as_ref().map(|k| k.key.clone()),
        };
        let config = &self.inner.config;
        let caps = QueueCaps {
            total: config.queue_capacity,
            per_owner: config.limits.max_queued_per_key.unwrap_or(u64::MAX),
        };
        match self.inner.store.insert_study(&study, &jobs, caps).await? {
            StudyInserted::New(rec, events) => {
                ::metrics::counter!(super::metrics::SUBMITTED).increment(events.len() as u64);
                for ev in &events {
                    self.inner.hub.publish(ev);
                }
                self.inner.wake.jobs();
                Ok((Study::of(rec)?, false))
            }
            StudyInserted::Existing(rec) if rec.spec == document => Ok((Study::of(rec)?, true)),
            StudyInserted::Existing(rec) => {
                let field = idempotency_key.map_or("Idempotency-Key", |k| k.field);
                Err(ServiceError::Invalid(SpecError::new(
                    field,
                    format!(
                        "was already used for study `{}` with a different document; use a new key for a new study",
                        rec.id
                    ),
                )))
            }
            StudyInserted::QueueFull => Err(ServiceError::QueueFull {
                capacity: config.queue_capacity,
                retry_after_secs: config.retry_after_secs,
            }),
            StudyInserted::OwnerQueueFull => Err(ServiceError::QuotaExceeded {
                limit: caps.per_owner,
                retry_after_secs: config.retry_after_secs,
            }),
        }
    }

    /// One study, if the caller may see it. A study whose cancellation was recorded but whose jobs were
    /// not all reached (the replica stopped between) has them cancelled now.
    pub async fn get_study(&self, caller: &Caller, id: &str) -> Result<Study, ServiceError> {
        let rec = self.study_record(caller, id).await?;
        if rec.cancel_requested && rec.jobs.iter().any(|j| !j.status.is_terminal() && !j.cancel_requested) {
            return self.cancel_study(caller, id).await;
        }
        Study::of(rec)
    }

    /// The caller's studies, newest first; `cursor` is the `seq` of the last study of the previous page.
    pub async fn list_studies(
        &self,
        caller: &Caller,
        cursor: Option<i64>,
        limit: u32,
    ) -> Result<(Vec<Study>, Option<i64>), ServiceError> {
        let limit = limit.clamp(1, super::MAX_PAGE);
        let owner = caller.owner_filter();
        let mut found = self
            .inner
            .store
            .list_studies(owner.as_deref(), cursor, limit + 1)
            .await?;
        let next = if found.len() > limit as usize {
            found.truncate(limit as usize);
            found.last().map(|s| s.seq)
        } else {
            None
        };
        let studies = found.into_iter().map(Study::of).collect::<Result<Vec<_>, _>>()?;
        Ok((studies, next))
    }

    /// Cancel a study: every job of it that has not ended. Idempotent; a study that has succeeded is a
    /// conflict.
    pub async fn cancel_study(&self, caller: &Caller, id: &str) -> Result<Study, ServiceError> {
        let rec = self.study_record(caller, id).await?;
        if !rec.cancel_requested && rec.jobs.iter().all(|j| j.status.is_terminal()) {
            return Err(ServiceError::Conflict(format!(
                "study `{id}` already succeeded; only a study with a job still queued or running can be cancelled"
            )));
        }
        // The flag first: a replica that stops before every job is reached leaves a study whose next
        // read finishes the cancellation.
        self.inner.store.request_study_cancel(id).await?;
        for job in rec.jobs.iter().filter(|j| !j.status.is_terminal()) {
            match self.cancel(caller, &job.id).await {
                // Ended meanwhile: nothing to cancel.
                Ok(_) | Err(ServiceError::Conflict(_)) => {}
                Err(e) => return Err(e),
            }
        }
        Study::of(self.study_record(caller, id).await?)
    }

    /// The events of every job of the study, each job's in its order (the jobs' interleaved as they
    /// come), after `after[i]` for candidate i (missing: from the start); then, once every job has
    /// ended, [`StudyEvent::Ended`]. The stream ends there, at shutdown, or when the receiver is dropped.
    pub async fn study_events(
        &self,
        caller: &Caller,
        id: &str,
        after: &[u64],
    ) -> Result<ReceiverStream<Result<StudyEvent, ServiceError>>, ServiceError> {
        let rec = self.study_record(caller, id).await?;
        if after.len() > rec.jobs.len() {
            return Err(ServiceError::Invalid(SpecError::new(
                "Last-Event-ID",
                format!(
                    "has {} positions; the study has {} candidates",
                    after.len(),
                    rec.jobs.len()
                ),
            )));
        }
        let mut streams = Vec::with_capacity(rec.jobs.len());
        for (i, job) in rec.jobs.iter().enumerate() {
            let from = after.get(i).copied().unwrap_or(0);
            let events = self.events(caller, &job.id, from).await?;
            streams.push(
                events
                    .map(move |r| r.map(|event| StudyEvent::Job { candidate: i, event }))
                    .boxed(),
            );
        }
        let (tx, rx) = mpsc::channel(64);
        let svc = self.clone();
        let (caller, id) = (caller.clone(), id.to_string());
        self.inner.tasks.spawn(async move {
            let mut merged = futures::stream::select_all(streams);
            while let Some(item) = merged.next().await {
                let failed = item.is_err();
                if tx.send(item).await.is_err() || failed {
                    return;
                }
            }
            if svc.inner.shutdown.is_cancelled() {
                return;
            }
            let end = match svc.get_study(&caller, &id).await {
                Ok(study) if study.status.is_terminal() => Ok(StudyEvent::Ended(Box::new(study))),
                // A job's stream ended without the job ending (the server is stopping).
                Ok(_) => return,
                Err(e) => Err(e),
            };
            let _ = tx.send(end).await;
        });
        Ok(ReceiverStream::new(rx))
    }

    async fn study_record(&self, caller: &Caller, id: &str) -> Result<StudyRecord, ServiceError> {
        self.inner
            .store
            .get_study(id)
            .await?
            .filter(|s| match caller {
                Caller::Open => true,
                Caller::Key(name) => s.owner == *name,
            })
            .ok_or_else(|| ServiceError::not_found("study", id))
    }
}
