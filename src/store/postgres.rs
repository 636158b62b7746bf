//! The shared store: one PostgreSQL database for any number of replicas. Every method is one
//! transaction; what must not happen twice across replicas is decided by the database:
//!
//! - claims take the oldest queued job with `FOR UPDATE SKIP LOCKED` (two replicas never take the same);
//! - an idempotency key makes one job: a unique index decides between concurrent inserts;
//! - a per-owner cap holds exactly: inserts of one owner with a cap take that owner's transaction-scoped
//!   advisory lock while they count and insert. No lock is common to every insert: the total capacity
//!   is counted without one, so submissions in flight at once on several replicas may pass it by as
//!   many (it bounds the queue's growth; a quota is the per-owner cap);
//! - every writer of a job's log first locks the job's row, so MAX(seq) + 1 is never taken twice, and
//!   fenced writes check the lease under that lock;
//! - lease expiry is the database's clock (`now()`), the same for every replica.
//!
//! Each append also sends `NOTIFY taskplace_events, '<job id> <seq>'`, and what other replicas wait for
//! sends `NOTIFY taskplace_signals` (`queued`, `units`, `unit <job id>`, `cancel <job id>`, `ended <job
//! id>`, each after the sending store's mark), all
//! delivered at commit; every replica LISTENs and turns them into [`Signal`]s, on which its waiters then
//! read the store. NOTIFY is not durable: a listener that reconnects misses what was sent meanwhile, and
//! the waiters' slow polls cover that. The migrations (`migrations/postgres/`) run under sqlx's session advisory lock, so replicas
//! starting at once apply them once.

use std::str::FromStr;
use std::time::Duration;

use async_trait::async_trait;
use sqlx::postgres::{PgConnectOptions, PgListener, PgPool, PgPoolOptions};
use sqlx::{Postgres, Transaction};
use tokio::sync::broadcast;

use super::rows::{self, corrupt};
use super::{
    CancelOutcome, Claimed, ClaimedUnit, EndColumns, Expired, Inserted, JobFilter, Lease, NewJob, NewStudy, Opened,
    QueueCaps, RunState, Signal, Store, StoreError, StoreOptions, StudyInserted, StudyRecord, UnitOutcome,
    expired_lease,
};
use crate::jobs::model::{
    JobProgress, JobRecord, JobStatus, NewEvent, Outcome, SCHEMA_VERSION, StatusChange, StatusCounts, StoredEvent,
    now_rfc3339,
};

/// The first key of the per-owner advisory locks (`pg_advisory_xact_lock(int4, int4)`, the second key
/// being the owner's hash): the bytes of "tplq", an arbitrary class that other applications on the
/// database are unlikely to use.
const OWNER_LOCK_CLASS: i32 = 0x7470_6c71;

/// The NOTIFY channel of recorded events.
const CHANNEL: &str = "taskplace_events";

/// The NOTIFY channel of the other [`Signal`]s.
const SIGNALS: &str = "taskplace_signals";

/// Connections per replica: the request handlers, the running jobs' recorders, and the listener's one.
const MAX_CONNECTIONS: u32 = 16;

/// Notifications buffered for this replica's subscribers; a follower that misses some still polls.
const NOTIFY_BUFFER: usize = 4096;

const JOB_COLUMNS: &str = "seq, id, status, spec, created_at, started_at, finished_at, progress, result, error, \
                           cancel_requested::int4::int8 AS cancel_requested, attempts, owner, idempotency_key, schema_version, \
                           reference";

/// The rows a lease may write: its job, still running, still claimed by this replica for this attempt.
const HELD: &str = "id = $1 AND status = 'running' AND lease_owner = $2 AND attempts = $3";

pub struct PostgresStore {
    pool: PgPool,
    notified: broadcast::Sender<Signal>,
    /// This store's mark on the signals it sends: its own come back to it, and are dropped, since the
    /// job service woke its own waiters already.
    origin: String,
}

fn unavailable(e: sqlx::Error) -> StoreError {
    StoreError::Unavailable(e.to_string())
}

impl PostgresStore {
    pub async fn connect(url: &str) -> Result<PostgresStore, StoreError> {
        Self::connect_with(url, StoreOptions::default()).await
    }

    /// Connect, migrate (under the migrator's advisory lock) and start listening for notifications.
    /// A statement waiting longer than `busy_timeout` for a lock fails (`lock_timeout`), and a session
    /// idle inside a transaction for as long is ended by the server
    /// (`idle_in_transaction_session_timeout`): our transactions never wait on anything but their own
    /// statements, so such a session belongs to a replica that stalled in the middle of one (paused,
    /// cut off). Its row locks would otherwise hide the job from every reaper (`SKIP LOCKED`) for as long
    /// as the stall lasts, and the job would never be taken over.
    pub async fn connect_with(url: &str, opts: StoreOptions) -> Result<PostgresStore, StoreError> {
        let timeout = format!("{}ms", opts.busy_timeout.as_millis().max(1));
        let options = PgConnectOptions::from_str(url)
            .map_err(unavailable)?
            .application_name("taskplace")
            .options([
                ("lock_timeout", timeout.as_str()),
                ("idle_in_transaction_session_timeout", timeout.as_str()),
            ]);
        let pool = PgPoolOptions::new()
            .max_connections(MAX_CONNECTIONS)
            .acquire_timeout(Duration::from_secs(10))
            .connect_with(options)
            .await
            .map_err(unavailable)?;
        sqlx::migrate!("./migrations/postgres")
            .run(&pool)
            .await
            .map_err(|e| StoreError::Unavailable(format!("migrations: {e}")))?;
        let (notified, _) = broadcast::channel(NOTIFY_BUFFER);
        let mut listener = PgListener::connect_with(&pool).await.map_err(unavailable)?;
        listener.listen_all([CHANNEL, SIGNALS]).await.map_err(unavailable)?;
        let origin = uuid::Uuid::new_v4().simple().to_string()[..12].to_string();
        tokio::spawn(listen(listener, notified.clone(), origin.clone()));
        Ok(PostgresStore { pool, notified, origin })
    }
}

/// Forward NOTIFYs as signals until the pool closes. `recv` reconnects (and LISTENs again) by itself
/// after a lost connection; notifications sent meanwhile are lost, which the waiters' polling covers.
async fn listen(mut listener: PgListener, out: broadcast::Sender<Signal>, origin: String) {
    loop {
        match listener.recv().await {
            Ok(n) => {
                if let Some(signal) = parse_signal(n.channel(), n.payload(), &origin) {
                    let _ = out.send(signal);
                }
            }
            Err(sqlx::Error::PoolClosed) => return,
            Err(e) => {
                tracing::warn!(error = %e, "listening for notifications; retrying");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
}

/// The signal a notification carries: `<job id> <seq>` on [`CHANNEL`], `<origin> <what> [<job id>]` on
/// [`SIGNALS`]; `None` for one of this store's own, or one this version does not know (sent by a newer
/// one).
fn parse_signal(channel: &str, payload: &str, own: &str) -> Option<Signal> {
    match channel {
        CHANNEL => {
            let (job_id, seq) = payload.split_once(' ')?;
            Some(Signal::Recorded {
                job_id: job_id.to_string(),
                seq: seq.parse().ok()?,
            })
        }
        SIGNALS => {
            let mut words = payload.splitn(3, ' ');
            let (origin, what) = (words.next()?, words.next()?);
            let job_id = words.next().unwrap_or("").to_string();
            if origin == own {
                return None;
            }
            match what {
                "queued" => Some(Signal::JobQueued),
                "units" => Some(Signal::UnitsQueued),
                "unit" => Some(Signal::UnitEnded { job_id }),
                "cancel" => Some(Signal::CancelRequested { job_id }),
                "ended" => Some(Signal::Ended { job_id }),
                _ => None,
            }
        }
        _ => None,
    }
}

/// Send a signal to every replica when `tx` commits (`NOTIFY` of the same payload twice in one
/// transaction is delivered once).
async fn notify(
    tx: &mut Transaction<'_, Postgres>,
    origin: &str,
    what: &str,
    job_id: Option<&str>,
) -> Result<(), StoreError> {
    let payload = match job_id {
        Some(id) => format!("{origin} {what} {id}"),
        None => format!("{origin} {what}"),
    };
    sqlx::query("SELECT pg_notify($1, $2)")
        .bind(SIGNALS)
        .bind(payload)
        .execute(&mut **tx)
        .await
        .map_err(unavailable)?;
    Ok(())
}

/// The queued jobs in all and the owner's. Where the owner has a cap, its inserts go one at a time from
/// here until the transaction ends, so that its count and the insert are atomic; other owners' inserts do
/// not wait.
async fn queued_counts(
    tx: &mut Transaction<'_, Postgres>,
    owner: &str,
    caps: QueueCaps,
) -> Result<(i64, i64), StoreError> {
    if caps.per_owner != u64::MAX {
        sqlx::query("SELECT pg_advisory_xact_lock($1, hashtext($2))")
            .bind(OWNER_LOCK_CLASS)
            .bind(owner)
            .execute(&mut **tx)
            .await
            .map_err(unavailable)?;
    }
    sqlx::query_as("SELECT COUNT(*), COUNT(*) FILTER (WHERE owner = $1) FROM jobs WHERE status = 'queued'")
        .bind(owner)
        .fetch_one(&mut **tx)
        .await
        .map_err(unavailable)
}

const STUDY_COLUMNS: &str = "seq, id, spec, created_at, owner, idempotency_key, cancel_requested";

async fn keyed_study(tx: &mut Transaction<'_, Postgres>, study: &NewStudy) -> Result<Option<StudyRecord>, StoreError> {
    let Some(key) = &study.idempotency_key else {
        return Ok(None);
    };
    let sql = format!("SELECT {STUDY_COLUMNS} FROM studies WHERE owner = $1 AND idempotency_key = $2");
    let Some(row) = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(&study.owner)
        .bind(key)
        .fetch_optional(&mut **tx)
        .await
        .map_err(unavailable)?
    else {
        return Ok(None);
    };
    let mut rec = rows::study(&row)?;
    rec.jobs = study_jobs(tx, &rec.id).await?;
    Ok(Some(rec))
}

async fn study_jobs(conn: &mut sqlx::PgConnection, study_id: &str) -> Result<Vec<JobRecord>, StoreError> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE study_id = $1 ORDER BY candidate");
    sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(study_id)
        .fetch_all(conn)
        .await
        .map_err(unavailable)?
        .iter()
        .map(rows::job)
        .collect()
}

async fn fetch_study(conn: &mut sqlx::PgConnection, id: &str) -> Result<Option<StudyRecord>, StoreError> {
    let sql = format!("SELECT {STUDY_COLUMNS} FROM studies WHERE id = $1");
    let Some(row) = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(id)
        .fetch_optional(&mut *conn)
        .await
        .map_err(unavailable)?
    else {
        return Ok(None);
    };
    let mut rec = rows::study(&row)?;
    rec.jobs = study_jobs(conn, id).await?;
    Ok(Some(rec))
}

async fn fetch_job(conn: &mut sqlx::PgConnection, id: &str, for_update: bool) -> Result<Option<JobRecord>, StoreError> {
    let lock = if for_update { " FOR UPDATE" } else { "" };
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1{lock}");
    sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(id)
        .fetch_optional(conn)
        .await
        .map_err(unavailable)?
        .map(|r| rows::job(&r))
        .transpose()
}

/// The events recorded under `batch`, checked against `events` (see [`Store::append_events`]); `None`
/// if that batch was never recorded.
async fn recorded(
    tx: &mut Transaction<'_, Postgres>,
    job_id: &str,
    batch: &str,
    events: &[NewEvent],
) -> Result<Option<Vec<StoredEvent>>, StoreError> {
    if events.is_empty() {
        // Nothing to append, nor to have appended before: only the progress is written.
        return Ok(Some(Vec::new()));
    }
    let rows = sqlx::query(
        "SELECT job_id, seq, kind, data, created_at FROM events WHERE job_id = $1 AND batch = $2 ORDER BY seq",
    )
    .bind(job_id)
    .bind(batch)
    .fetch_all(&mut **tx)
    .await
    .map_err(unavailable)?;
    let recorded = rows.iter().map(rows::event).collect::<Result<Vec<_>, _>>()?;
    super::recorded_batch(batch, recorded, events)
}

/// Append events inside a transaction (the job's row locked by the caller), numbering them after the
/// job's last one (one statement for the whole batch), under the caller's `batch` id if any, and notify
/// the listeners at commit; a `k_done` of a k that has one already is left out ([`super::to_append`]).
async fn append(
    tx: &mut Transaction<'_, Postgres>,
    job_id: &str,
    batch: Option<&str>,
    events: &[NewEvent],
) -> Result<Vec<StoredEvent>, StoreError> {
    let ended: Vec<i64> = if events.iter().any(|e| super::k_done_index(e).is_some()) {
        sqlx::query_scalar("SELECT k_index FROM events WHERE job_id = $1 AND k_index IS NOT NULL")
            .bind(job_id)
            .fetch_all(&mut **tx)
            .await
            .map_err(unavailable)?
    } else {
        Vec::new()
    };
    let events = super::to_append(events, &ended);
    if events.is_empty() {
        return Ok(Vec::new());
    }
    let now = now_rfc3339();
    let kinds: Vec<&str> = events.iter().map(|e| e.kind.as_str()).collect();
    let data: Vec<String> = events.iter().map(|e| e.data.to_string()).collect();
    let k_index: Vec<Option<i64>> = events.iter().map(|e| super::k_done_index(e)).collect();
    // One statement: number after the last event, insert, and notify with the last number (a
    // data-modifying WITH runs to completion whether or not the outer query reads it).
    let last: i64 = sqlx::query_scalar(
        "WITH last AS (SELECT COALESCE(MAX(seq), 0)::int8 AS m FROM events WHERE job_id = $1), \
         ins AS (INSERT INTO events (job_id, seq, kind, data, created_at, batch, k_index) \
           SELECT $1, last.m + t.n, t.kind, t.data, $4, $5, t.k_index \
           FROM last, UNNEST($2::text[], $3::text[], $8::int8[]) WITH ORDINALITY AS t(kind, data, k_index, n)) \
         SELECT m FROM last, LATERAL (SELECT pg_notify($6, $1 || ' ' || (m + $7)::text)) AS n",
    )
    .bind(job_id)
    .bind(&kinds)
    .bind(&data)
    .bind(&now)
    .bind(batch)
    .bind(CHANNEL)
    .bind(events.len() as i64)
    .bind(&k_index)
    .fetch_one(&mut **tx)
    .await
    .map_err(unavailable)?;
    Ok(events
        .iter()
        .enumerate()
        .map(|(i, e)| StoredEvent {
            job_id: job_id.to_string(),
            seq: last as u64 + 1 + i as u64,
            kind: e.kind,
            data: e.data.clone(),
            created_at: now.clone(),
        })
        .collect())
}

/// Does `lease` still hold its job? Locks the job's row until the transaction ends, so the answer holds
/// for the writes that follow.
async fn holds(tx: &mut Transaction<'_, Postgres>, lease: &Lease) -> Result<bool, StoreError> {
    let sql = format!("SELECT 1::int8 FROM jobs WHERE {HELD} FOR UPDATE");
    let row: Option<i64> = sqlx::query_scalar(sqlx::AssertSqlSafe(sql))
        .bind(&lease.job_id)
        .bind(&lease.replica)
        .bind(lease.attempt as i64)
        .fetch_optional(&mut **tx)
        .await
        .map_err(unavailable)?;
    Ok(row.is_some())
}

/// Does `lease`, of one k value, still hold it, and is its job still open (not ended)? Locks the job's
/// row (the lock every writer of its log takes first), then the k's.
async fn holds_unit(tx: &mut Transaction<'_, Postgres>, lease: &Lease, k_index: u32) -> Result<bool, StoreError> {
    let open: Option<String> =
        sqlx::query_scalar("SELECT status FROM jobs WHERE id = $1 AND status IN ('queued', 'running') FOR UPDATE")
            .bind(&lease.job_id)
            .fetch_optional(&mut **tx)
            .await
            .map_err(unavailable)?;
    if open.is_none() {
        return Ok(false);
    }
    let row: Option<i64> = sqlx::query_scalar(
        "SELECT 1::int8 FROM job_units WHERE job_id = $1 AND k_index = $2 AND status = 'running' \
         AND lease_owner = $3 AND attempts = $4 FOR UPDATE",
    )
    .bind(&lease.job_id)
    .bind(k_index as i64)
    .bind(&lease.replica)
    .bind(lease.attempt as i64)
    .fetch_optional(&mut **tx)
    .await
    .map_err(unavailable)?;
    Ok(row.is_some())
}

/// End a job whose row `tx` has locked, with its terminal status event.
async fn end_job(
    tx: &mut Transaction<'_, Postgres>,
    origin: &str,
    job_id: &str,
    outcome: &Outcome,
) -> Result<StoredEvent, StoreError> {
    let end = EndColumns::of(outcome);
    sqlx::query(
        "UPDATE jobs SET status = $1, result = $2, error = $3, finished_at = $4, lease_owner = NULL, \
         lease_expires_at = NULL, schema_version = $6 WHERE id = $5",
    )
    .bind(end.status.as_str())
    .bind(end.result)
    .bind(end.error)
    .bind(now_rfc3339())
    .bind(job_id)
    .bind(SCHEMA_VERSION)
    .execute(&mut **tx)
    .await
    .map_err(unavailable)?;
    notify(tx, origin, "ended", Some(job_id)).await?;
    let ev = append(tx, job_id, None, &[NewEvent::status(&end.change)]).await?;
    Ok(ev.into_iter().next().expect("one event"))
}

/// Put a job whose row `tx` has locked back in the queue, with its status event.
async fn requeue_job(
    tx: &mut Transaction<'_, Postgres>,
    origin: &str,
    job_id: &str,
    change: &StatusChange,
) -> Result<StoredEvent, StoreError> {
    sqlx::query(
        "UPDATE jobs SET status = 'queued', started_at = NULL, lease_owner = NULL, lease_expires_at = NULL \
         WHERE id = $1",
    )
    .bind(job_id)
    .execute(&mut **tx)
    .await
    .map_err(unavailable)?;
    notify(tx, origin, "queued", None).await?;
    let ev = append(tx, job_id, None, &[NewEvent::status(change)]).await?;
    Ok(ev.into_iter().next().expect("one event"))
}

fn millis(ttl: Duration) -> f64 {
    ttl.as_secs_f64() * 1e3
}

impl PostgresStore {
    /// A transaction whose commit does not wait for the WAL to reach the disk (`synchronous_commit =
    /// off`), for the writes that a crash of the database may lose without losing anything accepted:
    /// claims and k values (lost, they run again, deterministically), progress and events (a later
    /// attempt records them again). The WAL keeps the order of commits, so such a loss is only of the
    /// last ones (the server flushes within `wal_writer_delay`, 200 ms by default), and a later
    /// synchronous commit — a submission, a job's end, a cancellation — makes every earlier one durable.
    async fn begin_relaxed(&self) -> Result<Transaction<'static, Postgres>, StoreError> {
        self.pool
            .begin_with("BEGIN; SET LOCAL synchronous_commit = off")
            .await
            .map_err(unavailable)
    }

    /// The job the owner submitted with this job's idempotency key, if it has one and there is one.
    async fn keyed_job(
        &self,
        tx: &mut Transaction<'_, Postgres>,
        job: &NewJob,
    ) -> Result<Option<JobRecord>, StoreError> {
        let Some(key) = &job.idempotency_key else {
            return Ok(None);
        };
        let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE owner = $1 AND idempotency_key = $2");
        sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(&job.owner)
            .bind(key)
            .fetch_optional(&mut **tx)
            .await
            .map_err(unavailable)?
            .map(|r| rows::job(&r))
            .transpose()
    }

    /// The k values whose lease expired: each in a transaction of its own that locks its job's row
    /// first (the order every writer of the job's log locks in), then the k's, skipping a k that another
    /// replica is reaping or that was renewed meanwhile.
    async fn reap_expired_units(&self, max_attempts: u32) -> Result<Vec<StoredEvent>, StoreError> {
        let expired: Vec<(String, i64)> = sqlx::query_as(
            "SELECT job_id, k_index FROM job_units WHERE status = 'running' \
             AND (lease_expires_at IS NULL OR lease_expires_at < now()) ORDER BY job_id, k_index",
        )
        .fetch_all(&self.pool)
        .await
        .map_err(unavailable)?;
        let mut out = Vec::new();
        for (job_id, k) in expired {
            let mut tx = self.pool.begin().await.map_err(unavailable)?;
            let job: Option<(String, bool)> =
                sqlx::query_as("SELECT status, cancel_requested FROM jobs WHERE id = $1 FOR UPDATE")
                    .bind(&job_id)
                    .fetch_optional(&mut *tx)
                    .await
                    .map_err(unavailable)?;
            let unit: Option<(i64, Option<String>)> = sqlx::query_as(
                "SELECT attempts, lease_owner FROM job_units WHERE job_id = $1 AND k_index = $2 \
                 AND status = 'running' AND (lease_expires_at IS NULL OR lease_expires_at < now()) \
                 FOR UPDATE SKIP LOCKED",
            )
            .bind(&job_id)
            .bind(k)
            .fetch_optional(&mut *tx)
            .await
            .map_err(unavailable)?;
            let (Some((status, cancel)), Some((attempts, owner))) = (job, unit) else {
                continue;
            };
            sqlx::query(
                "UPDATE job_units SET status = 'queued', lease_owner = NULL, lease_expires_at = NULL \
                 WHERE job_id = $1 AND k_index = $2",
            )
            .bind(&job_id)
            .bind(k)
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?;
            notify(&mut tx, &self.origin, "units", None).await?;
            let open = status == "queued" || status == "running";
            if open
                && !cancel
                && let Some(end) = super::expired_unit(k as u32, attempts as u32, max_attempts, owner.as_deref())
            {
                out.push(end_job(&mut tx, &self.origin, &job_id, &end).await?);
            }
            tx.commit().await.map_err(unavailable)?;
        }
        Ok(out)
    }
}

#[async_trait]
impl Store for PostgresStore {
    async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query("SELECT 1").execute(&self.pool).await.map_err(unavailable)?;
        Ok(())
    }

    async fn insert_job(&self, job: &NewJob, caps: QueueCaps) -> Result<Inserted, StoreError> {
        let mut tx = self.pool.begin().await.map_err(unavailable)?;
        if let Some(existing) = self.keyed_job(&mut tx, job).await? {
            return Ok(Inserted::Existing(existing));
        }
        let (total, mine) = queued_counts(&mut tx, &job.owner, caps).await?;
        if total as u64 >= caps.total {
            return Ok(Inserted::QueueFull);
        }
        if mine as u64 >= caps.per_owner {
            return Ok(Inserted::OwnerQueueFull);
        }
        // A concurrent insert of the same idempotency key: the unique index makes this one wait for it,
        // then insert nothing; its job is the answer.
        let sql = format!(
            "INSERT INTO jobs (id, status, spec, created_at, progress, owner, idempotency_key, schema_version) \
             VALUES ($1, 'queued', $2, $3, $4, $5, $6, $7) \
             ON CONFLICT (owner, idempotency_key) WHERE idempotency_key IS NOT NULL DO NOTHING \
             RETURNING {JOB_COLUMNS}"
        );
        let row = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(&job.id)
            .bind(job.spec.to_string())
            .bind(&job.created_at)
            .bind(super::initial_progress(job.k_total))
            .bind(&job.owner)
            .bind(&job.idempotency_key)
            .bind(SCHEMA_VERSION)
            .fetch_optional(&mut *tx)
            .await
            .map_err(unavailable)?;
        let Some(row) = row else {
            tx.rollback().await.map_err(unavailable)?;
            let mut tx = self.pool.begin().await.map_err(unavailable)?;
            return match self.keyed_job(&mut tx, job).await? {
                Some(existing) => Ok(Inserted::Existing(existing)),
                None => Err(corrupt("job", "an idempotency key conflicted with no job")),
            };
        };
        let rec = rows::job(&row)?;
        let ev = append(
            &mut tx,
            &job.id,
            None,
            &[NewEvent::status(&StatusChange::new(JobStatus::Queued))],
        )
        .await?;
        notify(&mut tx, &self.origin, "queued", None).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Inserted::New(rec, ev.into_iter().next().expect("one event")))
    }

    async fn insert_study(
        &self,
        study: &NewStudy,
        jobs: &[NewJob],
        caps: QueueCaps,
    ) -> Result<StudyInserted, StoreError> {
        let mut tx = self.pool.begin().await.map_err(unavailable)?;
        if let Some(existing) = keyed_study(&mut tx, study).await? {
            return Ok(StudyInserted::Existing(existing));
        }
        let (total, mine) = queued_counts(&mut tx, &study.owner, caps).await?;
        let n = jobs.len() as u64;
        if total as u64 + n > caps.total {
            return Ok(StudyInserted::QueueFull);
        }
        if (mine as u64).saturating_add(n) > caps.per_owner {
            return Ok(StudyInserted::OwnerQueueFull);
        }
        // A concurrent insert of the same key waits on the unique index, then inserts nothing.
        let inserted = sqlx::query(
            "INSERT INTO studies (id, spec, created_at, owner, idempotency_key) VALUES ($1, $2, $3, $4, $5) \
             ON CONFLICT (owner, idempotency_key) WHERE idempotency_key IS NOT NULL DO NOTHING",
        )
        .bind(&study.id)
        .bind(study.spec.to_string())
        .bind(&study.created_at)
        .bind(&study.owner)
        .bind(&study.idempotency_key)
        .execute(&mut *tx)
        .await
        .map_err(unavailable)?
        .rows_affected();
        if inserted == 0 {
            tx.rollback().await.map_err(unavailable)?;
            let mut tx = self.pool.begin().await.map_err(unavailable)?;
            return match keyed_study(&mut tx, study).await? {
                Some(existing) => Ok(StudyInserted::Existing(existing)),
                None => Err(corrupt("study", "an idempotency key conflicted with no study")),
            };
        }
        let mut events = Vec::with_capacity(jobs.len());
        for (i, job) in jobs.iter().enumerate() {
            sqlx::query(
                "INSERT INTO jobs (id, status, spec, created_at, progress, owner, schema_version, study_id, candidate) \
                 VALUES ($1, 'queued', $2, $3, $4, $5, $6, $7, $8)",
            )
            .bind(&job.id)
            .bind(job.spec.to_string())
            .bind(&job.created_at)
            .bind(super::initial_progress(job.k_total))
            .bind(&job.owner)
            .bind(SCHEMA_VERSION)
            .bind(&study.id)
            .bind(i as i64)
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?;
            let ev = append(
                &mut tx,
                &job.id,
                None,
                &[NewEvent::status(&StatusChange::new(JobStatus::Queued))],
            )
            .await?;
            events.extend(ev);
        }
        notify(&mut tx, &self.origin, "queued", None).await?;
        let rec = fetch_study(&mut tx, &study.id)
            .await?
            .ok_or_else(|| corrupt("study", "vanished after insert"))?;
        tx.commit().await.map_err(unavailable)?;
        Ok(StudyInserted::New(rec, events))
    }

    async fn get_study(&self, id: &str) -> Result<Option<StudyRecord>, StoreError> {
        let mut conn = self.pool.acquire().await.map_err(unavailable)?;
        fetch_study(&mut conn, id).await
    }

    async fn list_studies(
        &self,
        owner: Option<&str>,
        before_seq: Option<i64>,
        limit: u32,
    ) -> Result<Vec<StudyRecord>, StoreError> {
        let mut conn = self.pool.acquire().await.map_err(unavailable)?;
        let sql = format!(
            "SELECT {STUDY_COLUMNS} FROM studies WHERE ($1::int8 IS NULL OR seq < $1) \
             AND ($3::text IS NULL OR owner = $3) ORDER BY seq DESC LIMIT $2"
        );
        let found = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(before_seq)
            .bind(limit as i64)
            .bind(owner)
            .fetch_all(&mut *conn)
            .await
            .map_err(unavailable)?;
        let mut out = Vec::with_capacity(found.len());
        for row in &found {
            let mut rec = rows::study(row)?;
            rec.jobs = study_jobs(&mut conn, &rec.id).await?;
            out.push(rec);
        }
        Ok(out)
    }

    async fn request_study_cancel(&self, id: &str) -> Result<bool, StoreError> {
        let done = sqlx::query("UPDATE studies SET cancel_requested = 1 WHERE id = $1")
            .bind(id)
            .execute(&self.pool)
            .await
            .map_err(unavailable)?
            .rows_affected();
        Ok(done == 1)
    }

    async fn get_job(&self, id: &str) -> Result<Option<JobRecord>, StoreError> {
        let mut conn = self.pool.acquire().await.map_err(unavailable)?;
        fetch_job(&mut conn, id, false).await
    }

    async fn list_jobs(&self, filter: &JobFilter) -> Result<Vec<JobRecord>, StoreError> {
        let sql = format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE ($1::text IS NULL OR status = $1) \
             AND ($2::int8 IS NULL OR seq < $2) AND ($4::text IS NULL OR owner = $4) ORDER BY seq DESC LIMIT $3"
        );
        let rows = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(filter.status.map(|s| s.as_str()))
            .bind(filter.before_seq)
            .bind(filter.limit as i64)
            .bind(filter.owner.as_deref())
            .fetch_all(&self.pool)
            .await
            .map_err(unavailable)?;
        rows.iter().map(rows::job).collect()
    }

    async fn claim_next(&self, replica: &str, ttl: Duration) -> Result<Option<Claimed>, StoreError> {
        let mut tx = self.begin_relaxed().await?;
        let sql = format!(
            "UPDATE jobs SET status = 'running', started_at = $1, attempts = attempts + 1, lease_owner = $2, \
             lease_expires_at = now() + $3 * interval '1 millisecond' \
             WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1 FOR UPDATE SKIP LOCKED) \
             RETURNING {JOB_COLUMNS}"
        );
        let row = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(now_rfc3339())
            .bind(replica)
            .bind(millis(ttl))
            .fetch_optional(&mut *tx)
            .await
            .map_err(unavailable)?;
        let Some(row) = row else {
            return Ok(None);
        };
        let job = rows::job(&row)?;
        let ev = append(
            &mut tx,
            &job.id,
            None,
            &[NewEvent::status(&super::running_change(job.attempts))],
        )
        .await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(Claimed {
            lease: Lease::job(&job.id, replica, job.attempts),
            job,
            event: ev.into_iter().next().expect("one event"),
        }))
    }

    async fn renew(&self, lease: &Lease, ttl: Duration) -> Result<bool, StoreError> {
        if let Some(k) = lease.unit {
            let n = sqlx::query(
                "UPDATE job_units SET lease_expires_at = now() + $5 * interval '1 millisecond' WHERE job_id = $1 \
                 AND k_index = $2 AND status = 'running' AND lease_owner = $3 AND attempts = $4",
            )
            .bind(&lease.job_id)
            .bind(k as i64)
            .bind(&lease.replica)
            .bind(lease.attempt as i64)
            .bind(millis(ttl))
            .execute(&self.pool)
            .await
            .map_err(unavailable)?
            .rows_affected();
            return Ok(n == 1);
        }
        let sql = format!("UPDATE jobs SET lease_expires_at = now() + $4 * interval '1 millisecond' WHERE {HELD}");
        let n = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(&lease.job_id)
            .bind(&lease.replica)
            .bind(lease.attempt as i64)
            .bind(millis(ttl))
            .execute(&self.pool)
            .await
            .map_err(unavailable)?
            .rows_affected();
        Ok(n == 1)
    }

    async fn append_events(
        &self,
        lease: &Lease,
        batch: &str,
        events: &[NewEvent],
        progress: &JobProgress,
    ) -> Result<Option<Vec<StoredEvent>>, StoreError> {
        let mut tx = self.begin_relaxed().await?;
        if let Some(k) = lease.unit {
            if !holds_unit(&mut tx, lease, k).await? {
                return Ok(None);
            }
            let out = match recorded(&mut tx, &lease.job_id, batch, events).await? {
                Some(out) => out,
                None => append(&mut tx, &lease.job_id, Some(batch), events).await?,
            };
            tx.commit().await.map_err(unavailable)?;
            return Ok(Some(out));
        }
        let sql = format!("UPDATE jobs SET progress = $4 WHERE {HELD}");
        let n = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(&lease.job_id)
            .bind(&lease.replica)
            .bind(lease.attempt as i64)
            .bind(super::progress_text(progress))
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?
            .rows_affected();
        if n == 0 {
            return Ok(None);
        }
        let out = match recorded(&mut tx, &lease.job_id, batch, events).await? {
            Some(out) => out,
            None => append(&mut tx, &lease.job_id, Some(batch), events).await?,
        };
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(out))
    }

    async fn finish(&self, lease: &Lease, outcome: &Outcome) -> Result<Option<StoredEvent>, StoreError> {
        let mut tx = self.pool.begin().await.map_err(unavailable)?;
        if lease.unit.is_some() || !holds(&mut tx, lease).await? {
            return Ok(None);
        }
        let ev = end_job(&mut tx, &self.origin, &lease.job_id, outcome).await?;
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
        let mut tx = self.begin_relaxed().await?;
        if lease.unit.is_some() || !holds(&mut tx, lease).await? {
            return Ok(None);
        }
        sqlx::query("UPDATE jobs SET reference = COALESCE(reference, $2) WHERE id = $1")
            .bind(&lease.job_id)
            .bind(reference.to_string())
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?;
        sqlx::query(
            "INSERT INTO job_units (job_id, k_index, status, schema_version) \
             SELECT $1, k, 'queued', $3 FROM generate_series(0, $2 - 1) AS k ON CONFLICT DO NOTHING",
        )
        .bind(&lease.job_id)
        .bind(k_total as i64)
        .bind(SCHEMA_VERSION)
        .execute(&mut *tx)
        .await
        .map_err(unavailable)?;
        let mut claimed: Vec<(i64, i64)> = sqlx::query_as(
            "UPDATE job_units SET status = 'running', attempts = attempts + 1, lease_owner = $2, \
             lease_expires_at = now() + $4 * interval '1 millisecond' \
             WHERE job_id = $1 AND k_index IN (SELECT k_index FROM job_units WHERE job_id = $1 AND status = 'queued' \
               ORDER BY k_index LIMIT $3 FOR UPDATE SKIP LOCKED) \
             RETURNING k_index, attempts",
        )
        .bind(&lease.job_id)
        .bind(&lease.replica)
        .bind(claim as i64)
        .bind(millis(ttl))
        .fetch_all(&mut *tx)
        .await
        .map_err(unavailable)?;
        claimed.sort();
        let unclaimed: bool =
            sqlx::query_scalar("SELECT EXISTS (SELECT 1 FROM job_units WHERE job_id = $1 AND status = 'queued')")
                .bind(&lease.job_id)
                .fetch_one(&mut *tx)
                .await
                .map_err(unavailable)?;
        if unclaimed {
            notify(&mut tx, &self.origin, "units", None).await?;
        }
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(super::opened(lease, claimed, unclaimed)))
    }

    async fn claim_unit(&self, replica: &str, ttl: Duration, per_job: u32) -> Result<Option<ClaimedUnit>, StoreError> {
        let mut tx = self.begin_relaxed().await?;
        // SKIP LOCKED: a k another replica is claiming (or whose holder is writing) is left to it.
        let row: Option<(String, i64, i64)> = sqlx::query_as(
            "UPDATE job_units SET status = 'running', attempts = attempts + 1, lease_owner = $1, \
             lease_expires_at = now() + $2 * interval '1 millisecond' \
             WHERE (job_id, k_index) = (SELECT u.job_id, u.k_index FROM job_units u JOIN jobs j ON j.id = u.job_id \
               WHERE u.status = 'queued' AND j.status IN ('queued', 'running') AND NOT j.cancel_requested \
               AND (SELECT COUNT(*) FROM job_units h WHERE h.job_id = u.job_id AND h.status = 'running' \
                    AND h.lease_owner = $1) < $3 \
               ORDER BY j.seq, u.k_index LIMIT 1 FOR UPDATE OF u SKIP LOCKED) \
             RETURNING job_id, k_index, attempts",
        )
        .bind(replica)
        .bind(millis(ttl))
        .bind(per_job as i64)
        .fetch_optional(&mut *tx)
        .await
        .map_err(unavailable)?;
        let Some((job_id, k, attempts)) = row else {
            return Ok(None);
        };
        let job = fetch_job(&mut tx, &job_id, false)
            .await?
            .ok_or_else(|| corrupt("job", "vanished after a claim of its k"))?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(ClaimedUnit {
            job,
            lease: Lease {
                unit: Some(k as u32),
                ..Lease::job(&job_id, replica, attempts as u32)
            },
        }))
    }

    async fn finish_unit(&self, lease: &Lease, outcome: &UnitOutcome) -> Result<bool, StoreError> {
        let Some(k) = lease.unit else {
            return Ok(false);
        };
        let mut tx = self.begin_relaxed().await?;
        if !holds_unit(&mut tx, lease, k).await? {
            return Ok(false);
        }
        let (result, error) = super::unit_columns(outcome);
        sqlx::query(
            "UPDATE job_units SET status = 'done', result = $3, error = $4, lease_owner = NULL, \
             lease_expires_at = NULL, schema_version = $5 WHERE job_id = $1 AND k_index = $2",
        )
        .bind(&lease.job_id)
        .bind(k as i64)
        .bind(result)
        .bind(error)
        .bind(SCHEMA_VERSION)
        .execute(&mut *tx)
        .await
        .map_err(unavailable)?;
        notify(&mut tx, &self.origin, "unit", Some(&lease.job_id)).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(true)
    }

    async fn release_unit(&self, lease: &Lease) -> Result<bool, StoreError> {
        let Some(k) = lease.unit else {
            return Ok(false);
        };
        let mut tx = self.begin_relaxed().await?;
        let n = sqlx::query(
            "UPDATE job_units SET status = 'queued', lease_owner = NULL, lease_expires_at = NULL WHERE job_id = $1 \
             AND k_index = $2 AND status = 'running' AND lease_owner = $3 AND attempts = $4",
        )
        .bind(&lease.job_id)
        .bind(k as i64)
        .bind(&lease.replica)
        .bind(lease.attempt as i64)
        .execute(&mut *tx)
        .await
        .map_err(unavailable)?
        .rows_affected();
        if n == 1 {
            notify(&mut tx, &self.origin, "units", None).await?;
        }
        tx.commit().await.map_err(unavailable)?;
        Ok(n == 1)
    }

    async fn unit_outcomes(&self, job_id: &str) -> Result<Vec<Option<UnitOutcome>>, StoreError> {
        let rows: Vec<(String, Option<String>, Option<String>)> =
            sqlx::query_as("SELECT status, result, error FROM job_units WHERE job_id = $1 ORDER BY k_index")
                .bind(job_id)
                .fetch_all(&self.pool)
                .await
                .map_err(unavailable)?;
        rows.into_iter()
            .map(|(s, r, e)| super::unit_outcome(&s, r, e))
            .collect()
    }

    async fn cancel(&self, job_id: &str) -> Result<CancelOutcome, StoreError> {
        let mut tx = self.pool.begin().await.map_err(unavailable)?;
        let Some(rec) = fetch_job(&mut tx, job_id, true).await? else {
            return Ok(CancelOutcome::NotFound);
        };
        let out = match rec.status {
            JobStatus::Queued => {
                let k_ended: i64 =
                    sqlx::query_scalar("SELECT COUNT(*) FROM events WHERE job_id = $1 AND k_index IS NOT NULL")
                        .bind(job_id)
                        .fetch_one(&mut *tx)
                        .await
                        .map_err(unavailable)?;
                let (change, progress) = super::cancel_queued(&rec, k_ended);
                sqlx::query(
                    "UPDATE jobs SET status = 'cancelled', cancel_requested = TRUE, finished_at = $1, progress = $3 \
                     WHERE id = $2",
                )
                .bind(now_rfc3339())
                .bind(job_id)
                .bind(super::progress_text(&progress))
                .execute(&mut *tx)
                .await
                .map_err(unavailable)?;
                // A job queued again (its holder died) may have k values running elsewhere: they stop.
                notify(&mut tx, &self.origin, "ended", Some(job_id)).await?;
                let ev = append(&mut tx, job_id, None, &[NewEvent::status(&change)]).await?;
                let rec = fetch_job(&mut tx, job_id, false)
                    .await?
                    .ok_or_else(|| corrupt("job", "vanished"))?;
                CancelOutcome::CancelledQueued(rec, ev.into_iter().next().expect("one event"))
            }
            JobStatus::Running => {
                sqlx::query("UPDATE jobs SET cancel_requested = TRUE WHERE id = $1")
                    .bind(job_id)
                    .execute(&mut *tx)
                    .await
                    .map_err(unavailable)?;
                notify(&mut tx, &self.origin, "cancel", Some(job_id)).await?;
                let rec = fetch_job(&mut tx, job_id, false)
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
        let row: Option<(String, bool)> = sqlx::query_as("SELECT status, cancel_requested FROM jobs WHERE id = $1")
            .bind(job_id)
            .fetch_optional(&self.pool)
            .await
            .map_err(unavailable)?;
        row.map(|(status, cancel)| rows::run_state(&status, cancel)).transpose()
    }

    async fn requeue(&self, lease: &Lease, change: &StatusChange) -> Result<Option<StoredEvent>, StoreError> {
        let mut tx = self.pool.begin().await.map_err(unavailable)?;
        if lease.unit.is_some() || !holds(&mut tx, lease).await? {
            return Ok(None);
        }
        let ev = requeue_job(&mut tx, &self.origin, &lease.job_id, change).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(ev))
    }

    async fn reap_expired(&self, max_attempts: u32) -> Result<Vec<StoredEvent>, StoreError> {
        let mut tx = self.pool.begin().await.map_err(unavailable)?;
        // SKIP LOCKED: a job another replica is reaping (or whose holder is writing) is left to it.
        let expired: Vec<(String, i64, bool, Option<String>)> = sqlx::query_as(
            "SELECT id, attempts, cancel_requested, lease_owner FROM jobs WHERE status = 'running' \
             AND (lease_expires_at IS NULL OR lease_expires_at < now()) ORDER BY seq FOR UPDATE SKIP LOCKED",
        )
        .fetch_all(&mut *tx)
        .await
        .map_err(unavailable)?;
        let mut out = Vec::with_capacity(expired.len());
        for (id, attempts, cancel, owner) in expired {
            out.push(
                match expired_lease(attempts as u32, cancel, max_attempts, owner.as_deref()) {
                    Expired::Requeue(change) => requeue_job(&mut tx, &self.origin, &id, &change).await?,
                    Expired::End(outcome) => end_job(&mut tx, &self.origin, &id, &outcome).await?,
                },
            );
        }
        tx.commit().await.map_err(unavailable)?;
        out.extend(self.reap_expired_units(max_attempts).await?);
        Ok(out)
    }

    async fn prune(&self, ended_before: &str, limit: u32) -> Result<u64, StoreError> {
        let mut tx = self.pool.begin().await.map_err(unavailable)?;
        // SKIP LOCKED: a job another replica is pruning is left to it.
        let ids: Vec<String> = sqlx::query_scalar(
            "SELECT id FROM jobs WHERE pruned_at IS NULL AND finished_at IS NOT NULL AND finished_at < $1 \
             AND status IN ('succeeded', 'failed', 'cancelled') ORDER BY finished_at LIMIT $2 FOR UPDATE SKIP LOCKED",
        )
        .bind(ended_before)
        .bind(limit as i64)
        .fetch_all(&mut *tx)
        .await
        .map_err(unavailable)?;
        sqlx::query("UPDATE jobs SET pruned_at = $2 WHERE id = ANY($1)")
            .bind(&ids)
            .bind(now_rfc3339())
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?;
        for table in ["events", "job_units"] {
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "DELETE FROM {table} WHERE job_id = ANY($1)"
            )))
            .bind(&ids)
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?;
        }
        tx.commit().await.map_err(unavailable)?;
        Ok(ids.len() as u64)
    }

    async fn events_after(&self, job_id: &str, after: u64, limit: u32) -> Result<Vec<StoredEvent>, StoreError> {
        let rows = sqlx::query(
            "SELECT job_id, seq, kind, data, created_at FROM events WHERE job_id = $1 AND seq > $2 \
             ORDER BY seq LIMIT $3",
        )
        .bind(job_id)
        .bind(after as i64)
        .bind(limit as i64)
        .fetch_all(&self.pool)
        .await
        .map_err(unavailable)?;
        rows.iter().map(rows::event).collect()
    }

    async fn counts(&self) -> Result<StatusCounts, StoreError> {
        let rows: Vec<(String, i64)> = sqlx::query_as("SELECT status, COUNT(*) FROM jobs GROUP BY status")
            .fetch_all(&self.pool)
            .await
            .map_err(unavailable)?;
        rows::counts(rows)
    }

    fn signals(&self) -> Option<broadcast::Receiver<Signal>> {
        Some(self.notified.subscribe())
    }

    async fn close(&self) {
        self.pool.close().await;
    }
}
