//! The queue's policy, written once for every database: idempotency and the queue's caps, the state
//! transitions of jobs and of their k values, the lease checks that fence every write, and what the
//! reaper makes of an expired lease. [`SqlStore`] runs it on a [`Dialect`]; a dialect only spells the
//! statements.
//!
//! Every writer of a job's log first locks the job's row ([`Dialect::FOR_UPDATE`]: where a transaction is
//! the only writer, it is the lock), so that the next sequence number is never taken twice and a lease
//! checked stays held until the commit.

use std::collections::HashSet;
use std::time::Duration;

use async_trait::async_trait;
use sqlx::Transaction;

use super::dialect::{Conn, Dialect, Durability, Row, args, unavailable};
use super::model::{
    EventKind, JobFailure, JobProgress, JobRecord, JobStatus, NewEvent, Outcome, SCHEMA_VERSION, StatusChange,
    StatusCounts, StoredEvent, now_rfc3339,
};
use super::rows::{self, EVENT_COLUMNS, JOB_COLUMNS, STUDY_COLUMNS, corrupt};
use super::{
    CancelOutcome, Claimed, ClaimedUnit, Inserted, JobFilter, Lease, NewJob, NewStudy, Opened, QueueCaps, RunState,
    Signal, Store, StoreError, StudyInserted, StudyRecord, UnitEnd, UnitOutcome,
};

/// The store on the database of dialect `D`.
pub struct SqlStore<D> {
    pub(crate) db: D,
}

type Tx<D> = Transaction<'static, <D as Dialect>::Db>;

/// The rows a lease may write: its job, still running, still claimed by this replica for this attempt
/// (`$1` job, `$2` replica, `$3` attempt).
const HELD: &str = "id = $1 AND status = 'running' AND lease_owner = $2 AND attempts = $3";

/// The rows a lease of one k value may write: its k, still running, claimed by this replica for this
/// attempt (`$1` job, `$2` k index, `$3` replica, `$4` attempt).
const UNIT_HELD: &str = "job_id = $1 AND k_index = $2 AND status = 'running' AND lease_owner = $3 AND attempts = $4";

fn ms(ttl: Duration) -> i64 {
    i64::try_from(ttl.as_millis()).unwrap_or(i64::MAX)
}

async fn one<C: Conn>(c: &mut C, sql: &str, a: &[super::dialect::Arg<'_>]) -> Result<Option<Row>, StoreError> {
    Ok(c.fetch(sql, a).await?.into_iter().next())
}

async fn job_by_id<C: Conn>(c: &mut C, id: &str, lock: &str) -> Result<Option<JobRecord>, StoreError> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1{lock}");
    one(c, &sql, args![id]).await?.map(|r| rows::job(&r)).transpose()
}

async fn keyed_job<C: Conn>(c: &mut C, owner: &str, key: &str) -> Result<Option<JobRecord>, StoreError> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE owner = $1 AND idempotency_key = $2");
    one(c, &sql, args![owner, key])
        .await?
        .map(|r| rows::job(&r))
        .transpose()
}

async fn study_jobs<C: Conn>(c: &mut C, study_id: &str) -> Result<Vec<JobRecord>, StoreError> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE study_id = $1 ORDER BY candidate");
    c.fetch(&sql, args![study_id]).await?.iter().map(rows::job).collect()
}

/// A study with its jobs, from its row.
async fn with_jobs<C: Conn>(c: &mut C, row: &Row) -> Result<StudyRecord, StoreError> {
    let mut rec = rows::study(row)?;
    rec.jobs = study_jobs(c, &rec.id).await?;
    Ok(rec)
}

async fn study_by_id<C: Conn>(c: &mut C, id: &str) -> Result<Option<StudyRecord>, StoreError> {
    let sql = format!("SELECT {STUDY_COLUMNS} FROM studies WHERE id = $1");
    match one(c, &sql, args![id]).await? {
        Some(row) => Ok(Some(with_jobs(c, &row).await?)),
        None => Ok(None),
    }
}

async fn keyed_study<C: Conn>(c: &mut C, owner: &str, key: &str) -> Result<Option<StudyRecord>, StoreError> {
    let sql = format!("SELECT {STUDY_COLUMNS} FROM studies WHERE owner = $1 AND idempotency_key = $2");
    match one(c, &sql, args![owner, key]).await? {
        Some(row) => Ok(Some(with_jobs(c, &row).await?)),
        None => Ok(None),
    }
}

/// Append events, numbered after the job's last one, under the caller's `batch` id if any; a `k_done` of
/// a k that has one already is left out ([`to_append`]).
async fn append<C: Conn>(
    c: &mut C,
    job_id: &str,
    batch: Option<&str>,
    events: &[NewEvent],
) -> Result<Vec<StoredEvent>, StoreError> {
    let ended: Vec<i64> = if events.iter().any(|e| k_done_index(e).is_some()) {
        c.fetch(
            "SELECT k_index FROM events WHERE job_id = $1 AND k_index IS NOT NULL",
            args![job_id],
        )
        .await?
        .iter()
        .map(|r| r.int("k_index"))
        .collect::<Result<_, _>>()?
    } else {
        Vec::new()
    };
    let events = to_append(events, &ended);
    if events.is_empty() {
        return Ok(Vec::new());
    }
    let now = now_rfc3339();
    let last = c.insert_events(job_id, batch, &events, &now).await?;
    Ok(events
        .iter()
        .zip(last as u64 + 1..)
        .map(|(e, seq)| StoredEvent {
            job_id: job_id.to_string(),
            seq,
            kind: e.kind,
            data: e.data.clone(),
            created_at: now.clone(),
        })
        .collect())
}

/// Append one status event.
async fn append_status<C: Conn>(c: &mut C, job_id: &str, change: &StatusChange) -> Result<StoredEvent, StoreError> {
    let ev = append(c, job_id, None, &[NewEvent::status(change)]).await?;
    ev.into_iter()
        .next()
        .ok_or_else(|| corrupt("event", "a status event was not recorded"))
}

/// The events recorded under `batch`, checked against `events` (see [`Store::append_events`]); `None`
/// if that batch was never recorded.
async fn recorded<C: Conn>(
    c: &mut C,
    job_id: &str,
    batch: &str,
    events: &[NewEvent],
) -> Result<Option<Vec<StoredEvent>>, StoreError> {
    if events.is_empty() {
        // Nothing to append, nor to have appended before: only the progress is written.
        return Ok(Some(Vec::new()));
    }
    let sql = format!("SELECT {EVENT_COLUMNS} FROM events WHERE job_id = $1 AND batch = $2 ORDER BY seq");
    let found = c.fetch(&sql, args![job_id, batch]).await?;
    let found = found.iter().map(rows::event).collect::<Result<Vec<_>, _>>()?;
    recorded_batch(batch, found, events)
}

/// The batch's events: those recorded before under its id, or appended now.
async fn append_batch<C: Conn>(
    c: &mut C,
    job_id: &str,
    batch: &str,
    events: &[NewEvent],
) -> Result<Vec<StoredEvent>, StoreError> {
    match recorded(c, job_id, batch, events).await? {
        Some(out) => Ok(out),
        None => append(c, job_id, Some(batch), events).await,
    }
}

impl<D: Dialect> SqlStore<D> {
    async fn begin(&self, durability: Durability) -> Result<Tx<D>, StoreError> {
        self.db.begin(durability).await
    }

    async fn signal(&self, c: &mut D::Conn, signal: Signal) -> Result<(), StoreError> {
        c.signal(self.db.origin(), &signal).await
    }

    /// Does `lease` still hold its job? Locks the job's row, so the answer holds until the commit.
    async fn holds(&self, c: &mut D::Conn, lease: &Lease) -> Result<bool, StoreError> {
        let sql = format!("SELECT 1 AS held FROM jobs WHERE {HELD}{}", D::FOR_UPDATE);
        let rows = c
            .fetch(&sql, args![&lease.job_id, &lease.replica, lease.attempt])
            .await?;
        Ok(!rows.is_empty())
    }

    /// Does `lease`, of the k value `k`, still hold it, and is its job still open (not ended)? Locks the
    /// job's row (the lock every writer of its log takes first), then the k's.
    async fn holds_unit(&self, c: &mut D::Conn, lease: &Lease, k: u32) -> Result<bool, StoreError> {
        let sql = format!(
            "SELECT status FROM jobs WHERE id = $1 AND status IN ('queued', 'running'){}",
            D::FOR_UPDATE
        );
        if c.fetch(&sql, args![&lease.job_id]).await?.is_empty() {
            return Ok(false);
        }
        let sql = format!("SELECT 1 AS held FROM job_units WHERE {UNIT_HELD}{}", D::FOR_UPDATE);
        let rows = c
            .fetch(&sql, args![&lease.job_id, k, &lease.replica, lease.attempt])
            .await?;
        Ok(!rows.is_empty())
    }

    /// The queued jobs in all and the owner's. Where the owner has a cap and the dialect needs a lock for
    /// it, the owner's inserts go one at a time from here until the transaction ends; other owners' do
    /// not wait. No lock is common to every insert: where several processes insert at once, the total
    /// capacity may be passed by as many (it bounds the queue's growth; a quota is the per-owner cap).
    async fn queued_counts(&self, c: &mut D::Conn, owner: &str, caps: QueueCaps) -> Result<(u64, u64), StoreError> {
        if caps.per_owner != u64::MAX
            && let Some(lock) = D::OWNER_LOCK
        {
            c.execute(lock, args![owner]).await?;
        }
        let row = one(
            c,
            "SELECT COUNT(*) AS total, COUNT(*) FILTER (WHERE owner = $1) AS mine FROM jobs WHERE status = 'queued'",
            args![owner],
        )
        .await?
        .ok_or_else(|| corrupt("count", "no row"))?;
        Ok((row.int("total")? as u64, row.int("mine")? as u64))
    }

    /// Insert a queued job (a study's candidate where `study` names the study and the place) and its first
    /// `status` event; `None` if the owner's idempotency key is taken (a concurrent insert of the same key
    /// waits on the unique index, then inserts nothing).
    async fn insert_queued(
        &self,
        c: &mut D::Conn,
        job: &NewJob,
        study: Option<(&str, i64)>,
    ) -> Result<Option<(JobRecord, StoredEvent)>, StoreError> {
        let sql = format!(
            "INSERT INTO jobs (id, status, spec, created_at, progress, owner, idempotency_key, schema_version, \
             study_id, candidate) VALUES ($1, 'queued', $2, $3, $4, $5, $6, $7, $8, $9) \
             ON CONFLICT (owner, idempotency_key) WHERE idempotency_key IS NOT NULL DO NOTHING \
             RETURNING {JOB_COLUMNS}"
        );
        let spec = job.spec.to_string();
        let progress = initial_progress(job.k_total);
        let a = args![
            &job.id,
            spec.as_str(),
            &job.created_at,
            progress.as_str(),
            &job.owner,
            &job.idempotency_key,
            SCHEMA_VERSION,
            study.map(|s| s.0),
            study.map(|s| s.1),
        ];
        let Some(row) = one(c, &sql, a).await? else {
            return Ok(None);
        };
        let rec = rows::job(&row)?;
        let ev = append_status(c, &job.id, &StatusChange::new(JobStatus::Queued)).await?;
        Ok(Some((rec, ev)))
    }

    /// End a job whose row `c` has locked, with its terminal status event.
    async fn end_job(&self, c: &mut D::Conn, job_id: &str, outcome: &Outcome) -> Result<StoredEvent, StoreError> {
        let end = EndColumns::of(outcome);
        c.execute(
            "UPDATE jobs SET status = $1, result = $2, error = $3, finished_at = $4, lease_owner = NULL, \
             lease_expires_at = NULL, schema_version = $5 WHERE id = $6",
            args![
                end.status.as_str(),
                &end.result,
                &end.error,
                now_rfc3339().as_str(),
                SCHEMA_VERSION,
                job_id
            ],
        )
        .await?;
        self.signal(c, Signal::Ended { job_id: job_id.into() }).await?;
        append_status(c, job_id, &end.change).await
    }

    /// Put a job whose row `c` has locked back in the queue, with its status event.
    async fn requeue_job(
        &self,
        c: &mut D::Conn,
        job_id: &str,
        change: &StatusChange,
    ) -> Result<StoredEvent, StoreError> {
        c.execute(
            "UPDATE jobs SET status = 'queued', started_at = NULL, lease_owner = NULL, lease_expires_at = NULL \
             WHERE id = $1",
            args![job_id],
        )
        .await?;
        self.signal(c, Signal::JobQueued).await?;
        append_status(c, job_id, change).await
    }

    /// The k values whose lease expired: each in a transaction of its own that locks its job's row
    /// first (the order every writer of the job's log locks in), then the k's, skipping a k that another
    /// process is reaping or that was renewed meanwhile.
    async fn reap_expired_units(&self, max_attempts: u32) -> Result<Vec<StoredEvent>, StoreError> {
        let expired = {
            let mut c = self.db.read().await?;
            let sql = format!(
                "SELECT job_id, k_index FROM job_units WHERE status = 'running' \
                 AND (lease_expires_at IS NULL OR lease_expires_at < {}) ORDER BY job_id, k_index",
                D::NOW
            );
            c.fetch(&sql, args![]).await?
        };
        let mut out = Vec::new();
        for unit in expired {
            let (job_id, k) = (unit.text("job_id")?, unit.int("k_index")?);
            let mut tx = self.begin(Durability::Durable).await?;
            let sql = format!(
                "SELECT status, cancel_requested FROM jobs WHERE id = $1{}",
                D::FOR_UPDATE
            );
            let job = one(&mut *tx, &sql, args![&job_id]).await?;
            let sql = format!(
                "SELECT attempts, lease_owner FROM job_units WHERE job_id = $1 AND k_index = $2 \
                 AND status = 'running' AND (lease_expires_at IS NULL OR lease_expires_at < {}){}",
                D::NOW,
                D::SKIP_LOCKED
            );
            let unit = one(&mut *tx, &sql, args![&job_id, k]).await?;
            let (Some(job), Some(unit)) = (job, unit) else {
                continue;
            };
            tx.execute(
                "UPDATE job_units SET status = 'queued', lease_owner = NULL, lease_expires_at = NULL \
                 WHERE job_id = $1 AND k_index = $2",
                args![&job_id, k],
            )
            .await?;
            self.signal(&mut tx, Signal::UnitsQueued).await?;
            let state = rows::run_state(&job)?;
            let (attempts, owner) = (unit.int("attempts")? as u32, unit.opt_text("lease_owner")?);
            if !state.status.is_terminal()
                && !state.cancel_requested
                && let Some(end) = expired_unit(k as u32, attempts, max_attempts, owner.as_deref())
            {
                out.push(self.end_job(&mut tx, &job_id, &end).await?);
            }
            tx.commit().await.map_err(unavailable)?;
        }
        Ok(out)
    }
}

#[async_trait]
impl<D: Dialect> Store for SqlStore<D> {
    async fn ping(&self) -> Result<(), StoreError> {
        self.db.read().await?.fetch("SELECT 1 AS one", args![]).await?;
        Ok(())
    }

    async fn insert_job(&self, job: &NewJob, caps: QueueCaps) -> Result<Inserted, StoreError> {
        let mut tx = self.begin(Durability::Durable).await?;
        if let Some(key) = &job.idempotency_key
            && let Some(existing) = keyed_job(&mut *tx, &job.owner, key).await?
        {
            return Ok(Inserted::Existing(existing));
        }
        let (total, mine) = self.queued_counts(&mut tx, &job.owner, caps).await?;
        if total >= caps.total {
            return Ok(Inserted::QueueFull);
        }
        if mine >= caps.per_owner {
            return Ok(Inserted::OwnerQueueFull);
        }
        let Some((rec, ev)) = self.insert_queued(&mut tx, job, None).await? else {
            // Another process inserted a job of this key since the look above: that job is the answer.
            tx.rollback().await.map_err(unavailable)?;
            let mut c = self.db.read().await?;
            let key = job.idempotency_key.as_deref().unwrap_or_default();
            return match keyed_job(&mut *c, &job.owner, key).await? {
                Some(existing) => Ok(Inserted::Existing(existing)),
                None => Err(corrupt("job", "an idempotency key conflicted with no job")),
            };
        };
        self.signal(&mut tx, Signal::JobQueued).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Inserted::New(rec, ev))
    }

    async fn insert_study(
        &self,
        study: &NewStudy,
        jobs: &[NewJob],
        caps: QueueCaps,
    ) -> Result<StudyInserted, StoreError> {
        let mut tx = self.begin(Durability::Durable).await?;
        if let Some(key) = &study.idempotency_key
            && let Some(existing) = keyed_study(&mut *tx, &study.owner, key).await?
        {
            return Ok(StudyInserted::Existing(existing));
        }
        let (total, mine) = self.queued_counts(&mut tx, &study.owner, caps).await?;
        let n = jobs.len() as u64;
        if total.saturating_add(n) > caps.total {
            return Ok(StudyInserted::QueueFull);
        }
        if mine.saturating_add(n) > caps.per_owner {
            return Ok(StudyInserted::OwnerQueueFull);
        }
        let spec = study.spec.to_string();
        let inserted = tx
            .execute(
                "INSERT INTO studies (id, spec, created_at, owner, idempotency_key) VALUES ($1, $2, $3, $4, $5) \
                 ON CONFLICT (owner, idempotency_key) WHERE idempotency_key IS NOT NULL DO NOTHING",
                args![
                    &study.id,
                    spec.as_str(),
                    &study.created_at,
                    &study.owner,
                    &study.idempotency_key
                ],
            )
            .await?;
        if inserted == 0 {
            tx.rollback().await.map_err(unavailable)?;
            let mut c = self.db.read().await?;
            let key = study.idempotency_key.as_deref().unwrap_or_default();
            return match keyed_study(&mut *c, &study.owner, key).await? {
                Some(existing) => Ok(StudyInserted::Existing(existing)),
                None => Err(corrupt("study", "an idempotency key conflicted with no study")),
            };
        }
        let mut events = Vec::with_capacity(jobs.len());
        for (i, job) in jobs.iter().enumerate() {
            let (_, ev) = self
                .insert_queued(&mut tx, job, Some((&study.id, i as i64)))
                .await?
                .ok_or_else(|| corrupt("job", "a study's job conflicted on an idempotency key"))?;
            events.push(ev);
        }
        self.signal(&mut tx, Signal::JobQueued).await?;
        let rec = study_by_id(&mut *tx, &study.id)
            .await?
            .ok_or_else(|| corrupt("study", "vanished after insert"))?;
        tx.commit().await.map_err(unavailable)?;
        Ok(StudyInserted::New(rec, events))
    }

    async fn get_study(&self, id: &str) -> Result<Option<StudyRecord>, StoreError> {
        study_by_id(&mut *self.db.read().await?, id).await
    }

    async fn list_studies(
        &self,
        owner: Option<&str>,
        before_seq: Option<i64>,
        limit: u32,
    ) -> Result<Vec<StudyRecord>, StoreError> {
        let mut c = self.db.read().await?;
        let sql = format!(
            "SELECT {STUDY_COLUMNS} FROM studies WHERE ($1 IS NULL OR seq < $1) AND ($2 IS NULL OR owner = $2) \
             ORDER BY seq DESC LIMIT $3"
        );
        let found = c.fetch(&sql, args![before_seq, owner, limit]).await?;
        let mut out = Vec::with_capacity(found.len());
        for row in &found {
            out.push(with_jobs(&mut *c, row).await?);
        }
        Ok(out)
    }

    async fn request_study_cancel(&self, id: &str) -> Result<bool, StoreError> {
        let mut tx = self.begin(Durability::Durable).await?;
        let n = tx
            .execute("UPDATE studies SET cancel_requested = 1 WHERE id = $1", args![id])
            .await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(n == 1)
    }

    async fn get_job(&self, id: &str) -> Result<Option<JobRecord>, StoreError> {
        job_by_id(&mut *self.db.read().await?, id, "").await
    }

    async fn list_jobs(&self, filter: &JobFilter) -> Result<Vec<JobRecord>, StoreError> {
        let sql = format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE ($1 IS NULL OR status = $1) AND ($2 IS NULL OR seq < $2) \
             AND ($3 IS NULL OR owner = $3) ORDER BY seq DESC LIMIT $4"
        );
        let a = args![
            filter.status.map(|s| s.as_str()),
            filter.before_seq,
            filter.owner.as_deref(),
            filter.limit
        ];
        let found = self.db.read().await?.fetch(&sql, a).await?;
        found.iter().map(rows::job).collect()
    }

    async fn claim_next(&self, replica: &str, ttl: Duration) -> Result<Option<Claimed>, StoreError> {
        let mut tx = self.begin(Durability::Relaxed).await?;
        let sql = format!(
            "UPDATE jobs SET status = 'running', started_at = $1, attempts = attempts + 1, lease_owner = $2, \
             lease_expires_at = {} \
             WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1{}) \
             RETURNING {JOB_COLUMNS}",
            D::lease_end(3),
            D::SKIP_LOCKED
        );
        let Some(row) = one(&mut *tx, &sql, args![now_rfc3339().as_str(), replica, ms(ttl)]).await? else {
            return Ok(None);
        };
        let job = rows::job(&row)?;
        let event = append_status(&mut *tx, &job.id, &running_change(job.attempts)).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(Claimed {
            lease: Lease::job(&job.id, replica, job.attempts),
            job,
            event,
        }))
    }

    async fn renew(&self, lease: &Lease, ttl: Duration) -> Result<bool, StoreError> {
        let mut tx = self.begin(Durability::Durable).await?;
        let n = match lease.unit {
            Some(k) => {
                let sql = format!(
                    "UPDATE job_units SET lease_expires_at = {} WHERE {UNIT_HELD}",
                    D::lease_end(5)
                );
                tx.execute(&sql, args![&lease.job_id, k, &lease.replica, lease.attempt, ms(ttl)])
                    .await?
            }
            None => {
                let sql = format!("UPDATE jobs SET lease_expires_at = {} WHERE {HELD}", D::lease_end(4));
                tx.execute(&sql, args![&lease.job_id, &lease.replica, lease.attempt, ms(ttl)])
                    .await?
            }
        };
        tx.commit().await.map_err(unavailable)?;
        Ok(n == 1)
    }

    async fn append_events(
        &self,
        lease: &Lease,
        batch: &str,
        events: &[NewEvent],
        progress: &JobProgress,
    ) -> Result<Option<Vec<StoredEvent>>, StoreError> {
        let mut tx = self.begin(Durability::Relaxed).await?;
        let held = match lease.unit {
            Some(k) => self.holds_unit(&mut tx, lease, k).await?,
            None => {
                // The update locks the job's row, and writes only if the lease holds.
                let sql = format!("UPDATE jobs SET progress = $4 WHERE {HELD}");
                let progress = progress_text(progress);
                let a = args![&lease.job_id, &lease.replica, lease.attempt, progress.as_str()];
                tx.execute(&sql, a).await? == 1
            }
        };
        if !held {
            return Ok(None);
        }
        let out = append_batch(&mut *tx, &lease.job_id, batch, events).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(out))
    }

    async fn finish(&self, lease: &Lease, outcome: &Outcome) -> Result<Option<StoredEvent>, StoreError> {
        let mut tx = self.begin(Durability::Durable).await?;
        if lease.unit.is_some() || !self.holds(&mut tx, lease).await? {
            return Ok(None);
        }
        let ev = self.end_job(&mut tx, &lease.job_id, outcome).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(ev))
    }

    async fn open_units(
        &self,
        lease: &Lease,
        k_total: u32,
        claim: u32,
        ttl: Duration,
        reference: &serde_json::Value,
    ) -> Result<Option<Opened>, StoreError> {
        let mut tx = self.begin(Durability::Relaxed).await?;
        if lease.unit.is_some() || !self.holds(&mut tx, lease).await? {
            return Ok(None);
        }
        let reference = reference.to_string();
        tx.execute(
            "UPDATE jobs SET reference = COALESCE(reference, $2) WHERE id = $1",
            args![&lease.job_id, reference.as_str()],
        )
        .await?;
        // `WHERE true` lets SQLite tell the upsert's ON from a join's.
        tx.execute(
            "WITH RECURSIVE k(i) AS (SELECT 0 WHERE $2 > 0 UNION ALL SELECT i + 1 FROM k WHERE i + 1 < $2) \
             INSERT INTO job_units (job_id, k_index, status, schema_version) \
             SELECT $1, i, 'queued', $3 FROM k WHERE true ON CONFLICT DO NOTHING",
            args![&lease.job_id, k_total, SCHEMA_VERSION],
        )
        .await?;
        let sql = format!(
            "UPDATE job_units SET {} \
             WHERE job_id = $1 AND k_index IN (SELECT k_index FROM job_units WHERE job_id = $1 AND status = 'queued' \
               ORDER BY k_index LIMIT $3{}) \
             RETURNING k_index, attempts",
            lease_unit::<D>(2, 4),
            D::SKIP_LOCKED
        );
        let found = tx
            .fetch(&sql, args![&lease.job_id, &lease.replica, claim, ms(ttl)])
            .await?;
        let mut claimed = found
            .iter()
            .map(|r| Ok((r.int("k_index")?, r.int("attempts")?)))
            .collect::<Result<Vec<_>, StoreError>>()?;
        claimed.sort();
        let unclaimed = !tx
            .fetch(
                "SELECT 1 AS queued FROM job_units WHERE job_id = $1 AND status = 'queued' LIMIT 1",
                args![&lease.job_id],
            )
            .await?
            .is_empty();
        if unclaimed {
            self.signal(&mut tx, Signal::UnitsQueued).await?;
        }
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(opened(lease, claimed, unclaimed)))
    }

    async fn claim_unit(&self, replica: &str, ttl: Duration, per_job: u32) -> Result<Option<ClaimedUnit>, StoreError> {
        let mut tx = self.begin(Durability::Relaxed).await?;
        // SKIP LOCKED: a k another process is claiming (or whose holder is writing) is left to it.
        let sql = format!(
            "UPDATE job_units SET {} \
             WHERE (job_id, k_index) = (SELECT u.job_id, u.k_index FROM job_units u JOIN jobs j ON j.id = u.job_id \
               WHERE u.status = 'queued' AND j.status IN ('queued', 'running') AND NOT j.cancel_requested \
               AND (SELECT COUNT(*) FROM job_units h WHERE h.job_id = u.job_id AND h.status = 'running' \
                    AND h.lease_owner = $1) < $3 \
               ORDER BY j.seq, u.k_index LIMIT 1{}) \
             RETURNING job_id, k_index, attempts",
            lease_unit::<D>(1, 2),
            D::SKIP_LOCKED_UNITS
        );
        let Some(row) = one(&mut *tx, &sql, args![replica, ms(ttl), per_job]).await? else {
            return Ok(None);
        };
        let (job_id, k, attempts) = (row.text("job_id")?, row.int("k_index")?, row.int("attempts")?);
        let job = job_by_id(&mut *tx, &job_id, "")
            .await?
            .ok_or_else(|| corrupt("job", "vanished after a claim of its k"))?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(ClaimedUnit {
            lease: unit_lease(&job_id, replica, k, attempts),
            job,
        }))
    }

    async fn finish_unit(
        &self,
        lease: &Lease,
        outcome: &UnitOutcome,
        next: Option<Duration>,
    ) -> Result<UnitEnd, StoreError> {
        let Some(k) = lease.unit else {
            return Ok(UnitEnd::Refused);
        };
        let mut tx = self.begin(Durability::Relaxed).await?;
        if !self.holds_unit(&mut tx, lease, k).await? {
            return Ok(UnitEnd::Refused);
        }
        let (result, error) = unit_columns(outcome);
        tx.execute(
            "UPDATE job_units SET status = 'done', result = $3, error = $4, lease_owner = NULL, \
             lease_expires_at = NULL, schema_version = $5 WHERE job_id = $1 AND k_index = $2",
            args![&lease.job_id, k, &result, &error, SCHEMA_VERSION],
        )
        .await?;
        // `holds_unit` read the job open (and locked it where the dialect locks): only a cancellation
        // requested since stops the claim.
        let next = match next {
            None => None,
            Some(ttl) => {
                let sql = format!(
                    "UPDATE job_units SET {} \
                     WHERE (job_id, k_index) = (SELECT u.job_id, u.k_index FROM job_units u JOIN jobs j ON j.id = u.job_id \
                       WHERE u.job_id = $1 AND u.status = 'queued' AND NOT j.cancel_requested \
                       ORDER BY u.k_index LIMIT 1{}) \
                     RETURNING k_index, attempts",
                    lease_unit::<D>(2, 3),
                    D::SKIP_LOCKED_UNITS
                );
                one(&mut *tx, &sql, args![&lease.job_id, &lease.replica, ms(ttl)])
                    .await?
                    .map(|r| {
                        Ok::<_, StoreError>(unit_lease(
                            &lease.job_id,
                            &lease.replica,
                            r.int("k_index")?,
                            r.int("attempts")?,
                        ))
                    })
                    .transpose()?
            }
        };
        self.signal(
            &mut tx,
            Signal::UnitEnded {
                job_id: lease.job_id.clone(),
            },
        )
        .await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(UnitEnd::Recorded { next })
    }

    async fn release_unit(&self, lease: &Lease) -> Result<bool, StoreError> {
        let Some(k) = lease.unit else {
            return Ok(false);
        };
        let mut tx = self.begin(Durability::Relaxed).await?;
        let sql = format!(
            "UPDATE job_units SET status = 'queued', lease_owner = NULL, lease_expires_at = NULL WHERE {UNIT_HELD}"
        );
        let n = tx
            .execute(&sql, args![&lease.job_id, k, &lease.replica, lease.attempt])
            .await?;
        if n == 1 {
            self.signal(&mut tx, Signal::UnitsQueued).await?;
        }
        tx.commit().await.map_err(unavailable)?;
        Ok(n == 1)
    }

    async fn units_ended(&self, job_id: &str) -> Result<u32, StoreError> {
        let mut c = self.db.read().await?;
        let row = one(
            &mut *c,
            "SELECT COUNT(*) AS n FROM job_units WHERE job_id = $1 AND status = 'done'",
            args![job_id],
        )
        .await?
        .ok_or_else(|| corrupt("job_units", "a count answered no row"))?;
        Ok(row.int("n")? as u32)
    }

    async fn unit_outcomes(&self, job_id: &str) -> Result<Vec<Option<UnitOutcome>>, StoreError> {
        let found = self
            .db
            .read()
            .await?
            .fetch(
                "SELECT status, result, error FROM job_units WHERE job_id = $1 ORDER BY k_index",
                args![job_id],
            )
            .await?;
        found
            .iter()
            .map(|r| unit_outcome(&r.text("status")?, r.opt_text("result")?, r.opt_text("error")?))
            .collect()
    }

    async fn cancel(&self, job_id: &str) -> Result<CancelOutcome, StoreError> {
        let mut tx = self.begin(Durability::Durable).await?;
        let Some(rec) = job_by_id(&mut *tx, job_id, D::FOR_UPDATE).await? else {
            return Ok(CancelOutcome::NotFound);
        };
        let out = match rec.status {
            JobStatus::Queued => {
                let k_ended = one(
                    &mut *tx,
                    "SELECT COUNT(*) AS n FROM events WHERE job_id = $1 AND k_index IS NOT NULL",
                    args![job_id],
                )
                .await?
                .ok_or_else(|| corrupt("count", "no row"))?
                .int("n")?;
                let (change, progress) = cancel_queued(&rec, k_ended);
                let progress = progress_text(&progress);
                tx.execute(
                    "UPDATE jobs SET status = 'cancelled', cancel_requested = TRUE, finished_at = $1, progress = $2 \
                     WHERE id = $3",
                    args![now_rfc3339().as_str(), progress.as_str(), job_id],
                )
                .await?;
                // A job queued again (its holder died) may have k values running elsewhere: they stop.
                self.signal(&mut tx, Signal::Ended { job_id: job_id.into() }).await?;
                let ev = append_status(&mut *tx, job_id, &change).await?;
                let rec = job_by_id(&mut *tx, job_id, "")
                    .await?
                    .ok_or_else(|| corrupt("job", "vanished"))?;
                CancelOutcome::CancelledQueued(rec, ev)
            }
            JobStatus::Running => {
                tx.execute("UPDATE jobs SET cancel_requested = TRUE WHERE id = $1", args![job_id])
                    .await?;
                self.signal(&mut tx, Signal::CancelRequested { job_id: job_id.into() })
                    .await?;
                let rec = job_by_id(&mut *tx, job_id, "")
                    .await?
                    .ok_or_else(|| corrupt("job", "vanished"))?;
                CancelOutcome::Requested(rec)
            }
            _ => CancelOutcome::AlreadyFinished(rec),
        };
        tx.commit().await.map_err(unavailable)?;
        Ok(out)
    }

    async fn run_state(&self, job_id: &str) -> Result<Option<RunState>, StoreError> {
        let mut c = self.db.read().await?;
        one(
            &mut *c,
            "SELECT status, cancel_requested FROM jobs WHERE id = $1",
            args![job_id],
        )
        .await?
        .map(|r| rows::run_state(&r))
        .transpose()
    }

    async fn requeue(&self, lease: &Lease, change: &StatusChange) -> Result<Option<StoredEvent>, StoreError> {
        let mut tx = self.begin(Durability::Durable).await?;
        if lease.unit.is_some() || !self.holds(&mut tx, lease).await? {
            return Ok(None);
        }
        let ev = self.requeue_job(&mut tx, &lease.job_id, change).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(ev))
    }

    async fn reap_expired(&self, max_attempts: u32) -> Result<Vec<StoredEvent>, StoreError> {
        let mut tx = self.begin(Durability::Durable).await?;
        // SKIP LOCKED: a job another process is reaping (or whose holder is writing) is left to it.
        let sql = format!(
            "SELECT id, attempts, cancel_requested, lease_owner FROM jobs WHERE status = 'running' \
             AND (lease_expires_at IS NULL OR lease_expires_at < {}) ORDER BY seq{}",
            D::NOW,
            D::SKIP_LOCKED
        );
        let expired = tx.fetch(&sql, args![]).await?;
        let mut out = Vec::with_capacity(expired.len());
        for job in expired {
            let id = job.text("id")?;
            let attempts = job.int("attempts")? as u32;
            let owner = job.opt_text("lease_owner")?;
            out.push(
                match expired_lease(attempts, job.flag("cancel_requested")?, max_attempts, owner.as_deref()) {
                    Expired::Requeue(change) => self.requeue_job(&mut tx, &id, &change).await?,
                    Expired::End(outcome) => self.end_job(&mut tx, &id, &outcome).await?,
                },
            );
        }
        tx.commit().await.map_err(unavailable)?;
        out.extend(self.reap_expired_units(max_attempts).await?);
        Ok(out)
    }

    async fn prune(&self, ended_before: &str, limit: u32) -> Result<u64, StoreError> {
        let mut tx = self.begin(Durability::Durable).await?;
        // SKIP LOCKED: a job another process is pruning is left to it.
        let sql = format!(
            "SELECT id FROM jobs WHERE pruned_at IS NULL AND finished_at IS NOT NULL AND finished_at < $1 \
             AND status IN ('succeeded', 'failed', 'cancelled') ORDER BY finished_at LIMIT $2{}",
            D::SKIP_LOCKED
        );
        let ids = tx.fetch(&sql, args![ended_before, limit]).await?;
        let now = now_rfc3339();
        for row in &ids {
            let id = row.text("id")?;
            tx.execute("UPDATE jobs SET pruned_at = $1 WHERE id = $2", args![now.as_str(), &id])
                .await?;
            tx.execute("DELETE FROM events WHERE job_id = $1", args![&id]).await?;
            tx.execute("DELETE FROM job_units WHERE job_id = $1", args![&id])
                .await?;
        }
        tx.commit().await.map_err(unavailable)?;
        Ok(ids.len() as u64)
    }

    async fn events_after(&self, job_id: &str, after: u64, limit: u32) -> Result<Vec<StoredEvent>, StoreError> {
        let sql = format!("SELECT {EVENT_COLUMNS} FROM events WHERE job_id = $1 AND seq > $2 ORDER BY seq LIMIT $3");
        let found = self
            .db
            .read()
            .await?
            .fetch(&sql, args![job_id, after as i64, limit])
            .await?;
        found.iter().map(rows::event).collect()
    }

    async fn counts(&self) -> Result<StatusCounts, StoreError> {
        let found = self
            .db
            .read()
            .await?
            .fetch("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status", args![])
            .await?;
        rows::counts(&found)
    }

    fn signals(&self) -> Option<tokio::sync::broadcast::Receiver<Signal>> {
        self.db.signals()
    }

    async fn close(&self) {
        self.db.close().await
    }
}

/// What becomes of a running job whose lease expired.
#[derive(Debug, Clone, PartialEq)]
pub enum Expired {
    /// Queued again, to run from the start (its recorded events are kept and not recorded twice).
    Requeue(StatusChange),
    /// Ended: cancelled (cancellation had been requested) or failed `abandoned` after `max_attempts`.
    End(Outcome),
}

/// The fate of a job whose lease (held by `replica`, `None` for a job left by a version without
/// leases) expired on its `attempts`-th run.
pub fn expired_lease(attempts: u32, cancel_requested: bool, max_attempts: u32, replica: Option<&str>) -> Expired {
    let who = replica.map_or_else(|| "its replica".to_string(), |r| format!("replica `{r}`"));
    if cancel_requested {
        Expired::End(Outcome::Cancelled)
    } else if attempts >= max_attempts {
        Expired::End(Outcome::Failed(JobFailure::new(
            "abandoned",
            format!(
                "abandoned after {attempts} attempts (--max-attempts {max_attempts}): each replica that ran it \
                 stopped renewing its lease, the last one {who}"
            ),
        )))
    } else {
        Expired::Requeue(StatusChange::new(JobStatus::Queued).with_reason(format!(
            "the lease of {who} expired (it crashed, restarted or lost the database); it will run again"
        )))
    }
}

/// The end of a job one of whose k values lost its lease on its `attempts`-th run (held by `replica`), if
/// that was its last allowed run; `None`: the k is queued again.
pub fn expired_unit(k_index: u32, attempts: u32, max_attempts: u32, replica: Option<&str>) -> Option<Outcome> {
    let who = replica.map_or_else(|| "its replica".to_string(), |r| format!("replica `{r}`"));
    (attempts >= max_attempts).then(|| {
        Outcome::Failed(JobFailure::new(
            "abandoned",
            format!(
                "k index {k_index} abandoned after {attempts} attempts (--max-attempts {max_attempts}): each replica \
                 that ran it stopped renewing its lease, the last one {who}"
            ),
        ))
    })
}

/// How a k value's outcome is stored: its `result` and `error` columns.
fn unit_columns(outcome: &UnitOutcome) -> (Option<String>, Option<String>) {
    match outcome {
        UnitOutcome::Done(v) => (Some(v.to_string()), None),
        UnitOutcome::Failed(f) => (None, Some(serde_json::to_string(f).expect("failure serialises"))),
    }
}

/// A k value's outcome from its `status`, `result` and `error` columns.
fn unit_outcome(
    status: &str,
    result: Option<String>,
    error: Option<String>,
) -> Result<Option<UnitOutcome>, StoreError> {
    let corrupt = |e: serde_json::Error| StoreError::Corrupt(format!("k value outcome: {e}"));
    Ok(match (status, result, error) {
        ("done", Some(r), None) => Some(UnitOutcome::Done(serde_json::from_str(&r).map_err(corrupt)?)),
        ("done", None, Some(e)) => Some(UnitOutcome::Failed(serde_json::from_str(&e).map_err(corrupt)?)),
        ("done", ..) => {
            return Err(StoreError::Corrupt(
                "a k value done with neither result nor error".into(),
            ));
        }
        _ => None,
    })
}

/// How an outcome is stored: its status, `result` and `error` columns, and its terminal status change.
struct EndColumns {
    status: JobStatus,
    result: Option<String>,
    error: Option<String>,
    change: StatusChange,
}

impl EndColumns {
    fn of(outcome: &Outcome) -> EndColumns {
        let (status, result, error) = match outcome {
            Outcome::Succeeded(r) => (JobStatus::Succeeded, Some(r.to_string()), None),
            Outcome::Failed(f) => (JobStatus::Failed, None, Some(f.clone())),
            Outcome::Cancelled => (JobStatus::Cancelled, None, None),
        };
        EndColumns {
            status,
            result,
            error: error
                .as_ref()
                .map(|e| serde_json::to_string(e).expect("failure serialises")),
            change: StatusChange {
                status,
                reason: error.as_ref().map(|e| e.message.clone()),
                error,
            },
        }
    }
}

/// The answer to a retried batch: the events recorded under its id, if it was recorded, checked against
/// the events of the retry (same number, kinds and documents, in order).
fn recorded_batch(
    batch: &str,
    recorded: Vec<StoredEvent>,
    events: &[NewEvent],
) -> Result<Option<Vec<StoredEvent>>, StoreError> {
    if recorded.is_empty() {
        return Ok(None);
    }
    if is_batch_of(&recorded, events) {
        Ok(Some(recorded))
    } else {
        Err(StoreError::Corrupt(format!(
            "event batch `{batch}` of job `{}` was recorded with other events ({} recorded, {} given): a batch id \
             must not be reused",
            recorded[0].job_id,
            recorded.len(),
            events.len()
        )))
    }
}

/// Whether `recorded` are the events of a batch of `events`: the same kinds and documents, in order,
/// but for `k_done` events that were left out because their k had ended before ([`to_append`]).
fn is_batch_of(recorded: &[StoredEvent], events: &[NewEvent]) -> bool {
    let mut given = events.iter();
    for r in recorded {
        loop {
            match given.next() {
                Some(e) if e.kind == r.kind && e.data == r.data => break,
                Some(e) if e.kind == EventKind::KDone => continue,
                _ => return false,
            }
        }
    }
    given.all(|e| e.kind == EventKind::KDone)
}

/// The k index a `k_done` event carries (its `k_index` column, unique among the job's `k_done` events);
/// `None` for the other kinds.
pub(crate) fn k_done_index(e: &NewEvent) -> Option<i64> {
    match e.kind {
        EventKind::KDone => e.data.get("k_index").and_then(serde_json::Value::as_i64),
        _ => None,
    }
}

/// The events of `events` to record, given the k indices whose `k_done` the job's log holds already
/// (`ended`): a k's end is recorded once, the first that reaches the store. A cancel or a timeout may
/// race a k's own end, and the job's holder then reports the k as interrupted while the k reports its
/// optimum; whichever comes second is left out.
fn to_append<'e>(events: &'e [NewEvent], ended: &[i64]) -> Vec<&'e NewEvent> {
    let mut seen: HashSet<i64> = ended.iter().copied().collect();
    events
        .iter()
        .filter(|e| k_done_index(e).is_none_or(|k| seen.insert(k)))
        .collect()
}

/// How a queued job's cancellation ends it: its `cancelled` status change, and its progress counting the
/// k values that had ended (`k_ended`, the `k_done` events of its log): a job queued again after its
/// holder died keeps them, and its record says how many.
fn cancel_queued(rec: &JobRecord, k_ended: i64) -> (StatusChange, JobProgress) {
    let mut progress = rec.progress.clone();
    progress.k_done = progress.k_done.max(k_ended as u32);
    let reason = if rec.attempts == 0 {
        "cancelled before it started".to_string()
    } else {
        format!(
            "cancelled while queued again; {} of its {} k values had ended, and their ends stay in its log",
            progress.k_done, progress.k_total
        )
    };
    (StatusChange::new(JobStatus::Cancelled).with_reason(reason), progress)
}

/// What `open_units` did, from the `(k_index, attempts)` of the k values it claimed, in k order.
fn opened(lease: &Lease, claimed: Vec<(i64, i64)>, unclaimed: bool) -> Opened {
    Opened {
        claimed: claimed
            .into_iter()
            .map(|(k, attempts)| unit_lease(&lease.job_id, &lease.replica, k, attempts))
            .collect(),
        unclaimed,
    }
}

/// The lease of k index `k` of a job, claimed by `replica` for its `attempts`-th run.
fn unit_lease(job_id: &str, replica: &str, k: i64, attempts: i64) -> Lease {
    Lease {
        unit: Some(k as u32),
        ..Lease::job(job_id, replica, attempts as u32)
    }
}

/// The assignment that leases a queued k value to the replica of parameter `$owner` for the TTL in ms of
/// parameter `$ttl`, as its next attempt.
fn lease_unit<D: Dialect>(owner: usize, ttl: usize) -> String {
    format!(
        "status = 'running', attempts = attempts + 1, lease_owner = ${owner}, lease_expires_at = {}",
        D::lease_end(ttl)
    )
}

/// The progress column of a new job.
fn initial_progress(k_total: u32) -> String {
    progress_text(&JobProgress {
        k_total,
        ..Default::default()
    })
}

fn progress_text(p: &JobProgress) -> String {
    serde_json::to_string(p).expect("progress serialises")
}

/// The status change of a claim (`attempt N` after the first).
fn running_change(attempts: u32) -> StatusChange {
    let change = StatusChange::new(JobStatus::Running);
    if attempts > 1 {
        change.with_reason(format!("attempt {attempts}"))
    } else {
        change
    }
}
