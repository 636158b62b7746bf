//! The embedded store: one SQLite file in WAL mode, created with its schema on first use. One writer
//! connection serialises writes (no busy upgrades between concurrent transactions); readers use a pool and
//! never wait for the writer.
//!
//! Every operation first checks that the file is still the one that was opened: SQLite keeps writing to
//! a deleted file's inode, which would silently lose every job accepted after the deletion. A missing or
//! read-only file makes every operation [`StoreError::Unavailable`] (→ 503, readiness fails); once the
//! file is back (restored from a backup, permissions fixed), the store reopens it and carries on.

use std::path::PathBuf;
use std::str::FromStr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use async_trait::async_trait;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Sqlite, Transaction};

use super::rows::{self, corrupt};
use super::{
    CancelOutcome, Claimed, ClaimedUnit, EndColumns, Expired, Inserted, JobFilter, Lease, NewJob, NewStudy, Opened,
    QueueCaps, RunState, Store, StoreError, StoreOptions, StudyInserted, StudyRecord, UnitOutcome, expired_lease,
};
use crate::jobs::model::{
    JobProgress, JobRecord, JobStatus, NewEvent, Outcome, SCHEMA_VERSION, StatusChange, StatusCounts, StoredEvent,
    now_rfc3339,
};

struct Pools {
    writer: SqlitePool,
    reader: SqlitePool,
}

pub struct SqliteStore {
    options: SqliteConnectOptions,
    pools: Mutex<Arc<Pools>>,
    /// The database file and its (device, inode) when opened; `None` for an in-memory database.
    file: Option<(PathBuf, Mutex<FileId>)>,
    /// One reopening at a time.
    reopening: tokio::sync::Mutex<()>,
}

type FileId = (u64, u64);

fn unavailable(e: sqlx::Error) -> StoreError {
    StoreError::Unavailable(e.to_string())
}

/// The file path of a `sqlite:` URL, if it names a file.
fn file_path(url: &str) -> Option<std::path::PathBuf> {
    let rest = url.strip_prefix("sqlite://").or_else(|| url.strip_prefix("sqlite:"))?;
    let path = rest.split('?').next().unwrap_or("");
    (!path.is_empty() && path != ":memory:").then(|| std::path::PathBuf::from(path))
}

/// The identity of the database file, or why it cannot be written.
fn file_id(path: &std::path::Path) -> Result<FileId, StoreError> {
    let meta = std::fs::metadata(path).map_err(|e| {
        StoreError::Unavailable(format!(
            "the database file {} cannot be read ({e}); was it deleted? Restore it: writes are refused meanwhile",
            path.display()
        ))
    })?;
    if meta.permissions().readonly() {
        return Err(StoreError::Unavailable(format!(
            "the database file {} is read-only; writes are refused until it is writable again",
            path.display()
        )));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        Ok((meta.dev(), meta.ino()))
    }
    #[cfg(not(unix))]
    {
        Ok((0, 0))
    }
}

const JOB_COLUMNS: &str = "seq, id, status, spec, created_at, started_at, finished_at, progress, result, error, \
                           cancel_requested, attempts, owner, idempotency_key, schema_version, reference";

async fn open_pools(options: &SqliteConnectOptions) -> Result<Pools, StoreError> {
    let writer = SqlitePoolOptions::new()
        .max_connections(1)
        .acquire_timeout(Duration::from_secs(10))
        .connect_with(options.clone())
        .await
        .map_err(unavailable)?;
    sqlx::migrate!("./migrations/sqlite")
        .run(&writer)
        .await
        .map_err(|e| StoreError::Unavailable(format!("migrations: {e}")))?;
    let reader = SqlitePoolOptions::new()
        .max_connections(4)
        .acquire_timeout(Duration::from_secs(10))
        .connect_with(options.clone().read_only(true))
        .await
        .map_err(unavailable)?;
    Ok(Pools { writer, reader })
}

impl SqliteStore {
    /// Open (creating the file and its folder if needed) and migrate.
    pub async fn connect(url: &str) -> Result<SqliteStore, StoreError> {
        Self::connect_with(url, StoreOptions::default()).await
    }

    pub async fn connect_with(url: &str, opts: StoreOptions) -> Result<SqliteStore, StoreError> {
        let path = file_path(url);
        if let Some(path) = &path
            && let Some(dir) = path.parent()
            && !dir.as_os_str().is_empty()
        {
            std::fs::create_dir_all(dir)
                .map_err(|e| StoreError::Unavailable(format!("creating {}: {e}", dir.display())))?;
        }
        let options = SqliteConnectOptions::from_str(url)
            .map_err(unavailable)?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(opts.busy_timeout)
            .foreign_keys(true);
        let pools = open_pools(&options).await?;
        let file = match path {
            Some(p) => {
                let id = file_id(&p)?;
                Some((p, Mutex::new(id)))
            }
            None => None,
        };
        Ok(SqliteStore {
            // A reopened file must exist: recreating a deleted database would lose every job silently.
            options: options.create_if_missing(false),
            pools: Mutex::new(Arc::new(pools)),
            file,
            reopening: tokio::sync::Mutex::new(()),
        })
    }

    /// The pools, after checking that the file is still the one they were opened on (reopening it if it
    /// was replaced, e.g. restored from a backup).
    async fn pools(&self) -> Result<Arc<Pools>, StoreError> {
        let current = self.pools.lock().expect("pools lock").clone();
        let Some((path, opened)) = &self.file else {
            return Ok(current);
        };
        let id = file_id(path)?;
        if id == *opened.lock().expect("file id lock") {
            return Ok(current);
        }
        let _one = self.reopening.lock().await;
        if id == *opened.lock().expect("file id lock") {
            return Ok(self.pools.lock().expect("pools lock").clone());
        }
        tracing::warn!(path = %path.display(), "the database file was replaced; reopening it");
        // Close the old connections first: the last one checkpoints and removes the old file's WAL, which
        // must not be replayed into the new file.
        let old = self.pools.lock().expect("pools lock").clone();
        old.reader.close().await;
        old.writer.close().await;
        let pools = Arc::new(open_pools(&self.options).await?);
        *self.pools.lock().expect("pools lock") = pools.clone();
        *opened.lock().expect("file id lock") = file_id(path)?;
        Ok(pools)
    }

    async fn writer(&self) -> Result<SqlitePool, StoreError> {
        Ok(self.pools().await?.writer.clone())
    }

    /// A write transaction that takes the database's write lock at once (`BEGIN IMMEDIATE`, waiting up
    /// to the busy timeout): a deferred one that reads first could not upgrade while another process
    /// (a second replica on the file) writes, and would fail at once instead of waiting.
    async fn write(&self) -> Result<Transaction<'static, Sqlite>, StoreError> {
        self.writer()
            .await?
            .begin_with("BEGIN IMMEDIATE")
            .await
            .map_err(unavailable)
    }

    async fn reader(&self) -> Result<SqlitePool, StoreError> {
        Ok(self.pools().await?.reader.clone())
    }

    /// Close both pools (waits for connections in use).
    pub async fn close(&self) {
        let p = self.pools.lock().expect("pools lock").clone();
        p.reader.close().await;
        p.writer.close().await;
    }
}

async fn fetch_job(conn: &mut sqlx::SqliteConnection, id: &str) -> Result<Option<JobRecord>, StoreError> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?");
    sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(id)
        .fetch_optional(conn)
        .await
        .map_err(unavailable)?
        .map(|r| rows::job(&r))
        .transpose()
}

/// The queued jobs in all and the owner's (the one writer connection makes the count and the insert after
/// it atomic).
async fn queued_counts(tx: &mut Transaction<'_, Sqlite>, owner: &str) -> Result<(i64, i64), StoreError> {
    sqlx::query_as("SELECT COUNT(*), COALESCE(SUM(owner = ?), 0) FROM jobs WHERE status = 'queued'")
        .bind(owner)
        .fetch_one(&mut **tx)
        .await
        .map_err(unavailable)
}

const STUDY_COLUMNS: &str = "seq, id, spec, created_at, owner, idempotency_key, cancel_requested";

/// Insert a queued job (a study's candidate where `study` names the study and the place) and its first
/// `status` event.
async fn insert_queued(
    tx: &mut Transaction<'_, Sqlite>,
    job: &NewJob,
    study: Option<(&str, i64)>,
) -> Result<(JobRecord, StoredEvent), StoreError> {
    sqlx::query(
        "INSERT INTO jobs (id, status, spec, created_at, progress, owner, idempotency_key, schema_version, \
         study_id, candidate) VALUES (?, 'queued', ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(&job.id)
    .bind(job.spec.to_string())
    .bind(&job.created_at)
    .bind(super::initial_progress(job.k_total))
    .bind(&job.owner)
    .bind(&job.idempotency_key)
    .bind(SCHEMA_VERSION)
    .bind(study.map(|s| s.0))
    .bind(study.map(|s| s.1))
    .execute(&mut **tx)
    .await
    .map_err(unavailable)?;
    let ev = append(
        tx,
        &job.id,
        None,
        &[NewEvent::status(&StatusChange::new(JobStatus::Queued))],
    )
    .await?;
    let rec = fetch_job(tx, &job.id)
        .await?
        .ok_or_else(|| corrupt("job", "vanished after insert"))?;
    Ok((rec, ev.into_iter().next().expect("one event")))
}

async fn study_jobs(conn: &mut sqlx::SqliteConnection, study_id: &str) -> Result<Vec<JobRecord>, StoreError> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE study_id = ? ORDER BY candidate");
    sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(study_id)
        .fetch_all(conn)
        .await
        .map_err(unavailable)?
        .iter()
        .map(rows::job)
        .collect()
}

async fn fetch_study(conn: &mut sqlx::SqliteConnection, id: &str) -> Result<Option<StudyRecord>, StoreError> {
    let sql = format!("SELECT {STUDY_COLUMNS} FROM studies WHERE id = ?");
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

/// The events recorded under `batch`, checked against `events` (see [`Store::append_events`]); `None`
/// if that batch was never recorded.
async fn recorded(
    tx: &mut Transaction<'_, Sqlite>,
    job_id: &str,
    batch: &str,
    events: &[NewEvent],
) -> Result<Option<Vec<StoredEvent>>, StoreError> {
    if events.is_empty() {
        // Nothing to append, nor to have appended before: only the progress is written.
        return Ok(Some(Vec::new()));
    }
    let rows = sqlx::query(
        "SELECT job_id, seq, kind, data, created_at FROM events WHERE job_id = ? AND batch = ? ORDER BY seq",
    )
    .bind(job_id)
    .bind(batch)
    .fetch_all(&mut **tx)
    .await
    .map_err(unavailable)?;
    let recorded = rows.iter().map(rows::event).collect::<Result<Vec<_>, _>>()?;
    super::recorded_batch(batch, recorded, events)
}

/// Append events inside a transaction, numbering them after the job's last one, under the caller's
/// `batch` id if any; a `k_done` of a k that has one already is left out ([`super::to_append`]).
async fn append(
    tx: &mut Transaction<'_, Sqlite>,
    job_id: &str,
    batch: Option<&str>,
    events: &[NewEvent],
) -> Result<Vec<StoredEvent>, StoreError> {
    let ended: Vec<i64> = if events.iter().any(|e| super::k_done_index(e).is_some()) {
        sqlx::query_scalar("SELECT k_index FROM events WHERE job_id = ? AND k_index IS NOT NULL")
            .bind(job_id)
            .fetch_all(&mut **tx)
            .await
            .map_err(unavailable)?
    } else {
        Vec::new()
    };
    let last: i64 = sqlx::query_scalar("SELECT COALESCE(MAX(seq), 0) FROM events WHERE job_id = ?")
        .bind(job_id)
        .fetch_one(&mut **tx)
        .await
        .map_err(unavailable)?;
    let now = now_rfc3339();
    let events = super::to_append(events, &ended);
    let mut out = Vec::with_capacity(events.len());
    for (i, e) in events.into_iter().enumerate() {
        let seq = last + 1 + i as i64;
        sqlx::query(
            "INSERT INTO events (job_id, seq, kind, data, created_at, batch, k_index) VALUES (?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(job_id)
        .bind(seq)
        .bind(e.kind.as_str())
        .bind(e.data.to_string())
        .bind(&now)
        .bind(batch)
        .bind(super::k_done_index(e))
        .execute(&mut **tx)
        .await
        .map_err(unavailable)?;
        out.push(StoredEvent {
            job_id: job_id.to_string(),
            seq: seq as u64,
            kind: e.kind,
            data: e.data.clone(),
            created_at: now.clone(),
        });
    }
    Ok(out)
}

/// Milliseconds since the Unix epoch: lease expiries (one process, one clock).
fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// The rows a lease may write: its job, still running, still claimed by this replica for this attempt.
const HELD: &str = "id = ? AND status = 'running' AND lease_owner = ? AND attempts = ?";

/// Does `lease` still hold its job? Asked inside the write transaction that then writes, so the answer
/// holds until it commits (one writer).
async fn holds(tx: &mut Transaction<'_, Sqlite>, lease: &Lease) -> Result<bool, StoreError> {
    let n: i64 = sqlx::query_scalar(sqlx::AssertSqlSafe(format!("SELECT COUNT(*) FROM jobs WHERE {HELD}")))
        .bind(&lease.job_id)
        .bind(&lease.replica)
        .bind(lease.attempt as i64)
        .fetch_one(&mut **tx)
        .await
        .map_err(unavailable)?;
    Ok(n == 1)
}

/// The rows a lease of one k value may write: its k, still running, claimed by this replica for this
/// attempt.
const UNIT_HELD: &str = "job_id = ? AND k_index = ? AND status = 'running' AND lease_owner = ? AND attempts = ?";

/// Does `lease`, of one k value, still hold it, and is its job still open (not ended)?
async fn holds_unit(tx: &mut Transaction<'_, Sqlite>, lease: &Lease, k_index: u32) -> Result<bool, StoreError> {
    let sql = format!(
        "SELECT COUNT(*) FROM job_units WHERE {UNIT_HELD} \
         AND EXISTS (SELECT 1 FROM jobs WHERE id = job_units.job_id AND status IN ('queued', 'running'))"
    );
    let n: i64 = sqlx::query_scalar(sqlx::AssertSqlSafe(sql))
        .bind(&lease.job_id)
        .bind(k_index as i64)
        .bind(&lease.replica)
        .bind(lease.attempt as i64)
        .fetch_one(&mut **tx)
        .await
        .map_err(unavailable)?;
    Ok(n == 1)
}

/// End a job in `tx` with its terminal status event (`finish`, or the reaper ending one).
async fn end_job(tx: &mut Transaction<'_, Sqlite>, job_id: &str, outcome: &Outcome) -> Result<StoredEvent, StoreError> {
    let end = EndColumns::of(outcome);
    sqlx::query(
        "UPDATE jobs SET status = ?, result = ?, error = ?, finished_at = ?, lease_owner = NULL, \
         lease_expires_at = NULL, schema_version = ? WHERE id = ?",
    )
    .bind(end.status.as_str())
    .bind(end.result)
    .bind(end.error)
    .bind(now_rfc3339())
    .bind(SCHEMA_VERSION)
    .bind(job_id)
    .execute(&mut **tx)
    .await
    .map_err(unavailable)?;
    let ev = append(tx, job_id, None, &[NewEvent::status(&end.change)]).await?;
    Ok(ev.into_iter().next().expect("one event"))
}

/// Put a job back in the queue in `tx` with its status event.
async fn requeue_job(
    tx: &mut Transaction<'_, Sqlite>,
    job_id: &str,
    change: &StatusChange,
) -> Result<StoredEvent, StoreError> {
    sqlx::query(
        "UPDATE jobs SET status = 'queued', started_at = NULL, lease_owner = NULL, lease_expires_at = NULL \
         WHERE id = ?",
    )
    .bind(job_id)
    .execute(&mut **tx)
    .await
    .map_err(unavailable)?;
    let ev = append(tx, job_id, None, &[NewEvent::status(change)]).await?;
    Ok(ev.into_iter().next().expect("one event"))
}

#[async_trait]
impl Store for SqliteStore {
    async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query("SELECT 1")
            .execute(&self.reader().await?)
            .await
            .map_err(unavailable)?;
        Ok(())
    }

    async fn insert_job(&self, job: &NewJob, caps: QueueCaps) -> Result<Inserted, StoreError> {
        // One writer connection: the transaction is the only writer, so the checks and the insert are
        // atomic.
        let mut tx = self.write().await?;
        if let Some(key) = &job.idempotency_key {
            let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE owner = ? AND idempotency_key = ?");
            let existing = sqlx::query(sqlx::AssertSqlSafe(sql))
                .bind(&job.owner)
                .bind(key)
                .fetch_optional(&mut *tx)
                .await
                .map_err(unavailable)?;
            if let Some(row) = existing {
                return Ok(Inserted::Existing(rows::job(&row)?));
            }
        }
        let (total, mine) = queued_counts(&mut tx, &job.owner).await?;
        if total as u64 >= caps.total {
            return Ok(Inserted::QueueFull);
        }
        if mine as u64 >= caps.per_owner {
            return Ok(Inserted::OwnerQueueFull);
        }
        let (rec, ev) = insert_queued(&mut tx, job, None).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Inserted::New(rec, ev))
    }

    async fn insert_study(
        &self,
        study: &NewStudy,
        jobs: &[NewJob],
        caps: QueueCaps,
    ) -> Result<StudyInserted, StoreError> {
        let mut tx = self.write().await?;
        if let Some(key) = &study.idempotency_key {
            let sql = format!("SELECT {STUDY_COLUMNS} FROM studies WHERE owner = ? AND idempotency_key = ?");
            let existing = sqlx::query(sqlx::AssertSqlSafe(sql))
                .bind(&study.owner)
                .bind(key)
                .fetch_optional(&mut *tx)
                .await
                .map_err(unavailable)?;
            if let Some(row) = existing {
                let mut rec = rows::study(&row)?;
                rec.jobs = study_jobs(&mut tx, &rec.id).await?;
                return Ok(StudyInserted::Existing(rec));
            }
        }
        let (total, mine) = queued_counts(&mut tx, &study.owner).await?;
        let n = jobs.len() as u64;
        if total as u64 + n > caps.total {
            return Ok(StudyInserted::QueueFull);
        }
        if (mine as u64).saturating_add(n) > caps.per_owner {
            return Ok(StudyInserted::OwnerQueueFull);
        }
        sqlx::query("INSERT INTO studies (id, spec, created_at, owner, idempotency_key) VALUES (?, ?, ?, ?, ?)")
            .bind(&study.id)
            .bind(study.spec.to_string())
            .bind(&study.created_at)
            .bind(&study.owner)
            .bind(&study.idempotency_key)
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?;
        let mut events = Vec::with_capacity(jobs.len());
        for (i, job) in jobs.iter().enumerate() {
            events.push(insert_queued(&mut tx, job, Some((&study.id, i as i64))).await?.1);
        }
        let rec = fetch_study(&mut tx, &study.id)
            .await?
            .ok_or_else(|| corrupt("study", "vanished after insert"))?;
        tx.commit().await.map_err(unavailable)?;
        Ok(StudyInserted::New(rec, events))
    }

    async fn get_study(&self, id: &str) -> Result<Option<StudyRecord>, StoreError> {
        let mut conn = self.reader().await?.acquire().await.map_err(unavailable)?;
        fetch_study(&mut conn, id).await
    }

    async fn list_studies(
        &self,
        owner: Option<&str>,
        before_seq: Option<i64>,
        limit: u32,
    ) -> Result<Vec<StudyRecord>, StoreError> {
        let mut conn = self.reader().await?.acquire().await.map_err(unavailable)?;
        let sql = format!(
            "SELECT {STUDY_COLUMNS} FROM studies WHERE (?1 IS NULL OR seq < ?1) AND (?3 IS NULL OR owner = ?3) \
             ORDER BY seq DESC LIMIT ?2"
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
        let mut tx = self.write().await?;
        let done = sqlx::query("UPDATE studies SET cancel_requested = 1 WHERE id = ?")
            .bind(id)
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?
            .rows_affected();
        tx.commit().await.map_err(unavailable)?;
        Ok(done == 1)
    }

    async fn get_job(&self, id: &str) -> Result<Option<JobRecord>, StoreError> {
        let mut conn = self.reader().await?.acquire().await.map_err(unavailable)?;
        fetch_job(&mut conn, id).await
    }

    async fn list_jobs(&self, filter: &JobFilter) -> Result<Vec<JobRecord>, StoreError> {
        let sql = format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE (?1 IS NULL OR status = ?1) AND (?2 IS NULL OR seq < ?2) \
             AND (?4 IS NULL OR owner = ?4) ORDER BY seq DESC LIMIT ?3"
        );
        let rows = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(filter.status.map(|s| s.as_str()))
            .bind(filter.before_seq)
            .bind(filter.limit as i64)
            .bind(filter.owner.as_deref())
            .fetch_all(&self.reader().await?)
            .await
            .map_err(unavailable)?;
        rows.iter().map(rows::job).collect()
    }

    async fn claim_next(&self, replica: &str, ttl: Duration) -> Result<Option<Claimed>, StoreError> {
        let mut tx = self.write().await?;
        let id: Option<String> = sqlx::query_scalar(
            "UPDATE jobs SET status = 'running', started_at = ?, attempts = attempts + 1, lease_owner = ?, \
             lease_expires_at = ? \
             WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1) RETURNING id",
        )
        .bind(now_rfc3339())
        .bind(replica)
        .bind(now_ms() + ttl.as_millis() as i64)
        .fetch_optional(&mut *tx)
        .await
        .map_err(unavailable)?;
        let Some(id) = id else {
            return Ok(None);
        };
        let job = fetch_job(&mut tx, &id)
            .await?
            .ok_or_else(|| corrupt("job", "vanished after claim"))?;
        let ev = append(
            &mut tx,
            &id,
            None,
            &[NewEvent::status(&super::running_change(job.attempts))],
        )
        .await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(Claimed {
            lease: Lease::job(&id, replica, job.attempts),
            job,
            event: ev.into_iter().next().expect("one event"),
        }))
    }

    async fn renew(&self, lease: &Lease, ttl: Duration) -> Result<bool, StoreError> {
        if let Some(k) = lease.unit {
            let sql = format!("UPDATE job_units SET lease_expires_at = ? WHERE {UNIT_HELD}");
            let n = sqlx::query(sqlx::AssertSqlSafe(sql))
                .bind(now_ms() + ttl.as_millis() as i64)
                .bind(&lease.job_id)
                .bind(k as i64)
                .bind(&lease.replica)
                .bind(lease.attempt as i64)
                .execute(&self.writer().await?)
                .await
                .map_err(unavailable)?
                .rows_affected();
            return Ok(n == 1);
        }
        let mut tx = self.write().await?;
        if !holds(&mut tx, lease).await? {
            return Ok(false);
        }
        sqlx::query("UPDATE jobs SET lease_expires_at = ? WHERE id = ?")
            .bind(now_ms() + ttl.as_millis() as i64)
            .bind(&lease.job_id)
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?;
        tx.commit().await.map_err(unavailable)?;
        Ok(true)
    }

    async fn append_events(
        &self,
        lease: &Lease,
        batch: &str,
        events: &[NewEvent],
        progress: &JobProgress,
    ) -> Result<Option<Vec<StoredEvent>>, StoreError> {
        let mut tx = self.write().await?;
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
        if !holds(&mut tx, lease).await? {
            return Ok(None);
        }
        sqlx::query("UPDATE jobs SET progress = ? WHERE id = ?")
            .bind(super::progress_text(progress))
            .bind(&lease.job_id)
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?;
        let out = match recorded(&mut tx, &lease.job_id, batch, events).await? {
            Some(out) => out,
            None => append(&mut tx, &lease.job_id, Some(batch), events).await?,
        };
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(out))
    }

    async fn finish(&self, lease: &Lease, outcome: &Outcome) -> Result<Option<StoredEvent>, StoreError> {
        let mut tx = self.write().await?;
        if lease.unit.is_some() || !holds(&mut tx, lease).await? {
            return Ok(None);
        }
        let ev = end_job(&mut tx, &lease.job_id, outcome).await?;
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
        let mut tx = self.write().await?;
        if lease.unit.is_some() || !holds(&mut tx, lease).await? {
            return Ok(None);
        }
        sqlx::query("UPDATE jobs SET reference = COALESCE(reference, ?2) WHERE id = ?1")
            .bind(&lease.job_id)
            .bind(reference.to_string())
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?;
        sqlx::query(
            "WITH RECURSIVE k(i) AS (SELECT 0 WHERE ?2 > 0 UNION ALL SELECT i + 1 FROM k WHERE i + 1 < ?2) \
             INSERT OR IGNORE INTO job_units (job_id, k_index, status, schema_version) \
             SELECT ?1, i, 'queued', ?3 FROM k",
        )
        .bind(&lease.job_id)
        .bind(k_total as i64)
        .bind(SCHEMA_VERSION)
        .execute(&mut *tx)
        .await
        .map_err(unavailable)?;
        let mut claimed: Vec<(i64, i64)> = sqlx::query_as(
            "UPDATE job_units SET status = 'running', attempts = attempts + 1, lease_owner = ?2, lease_expires_at = ?4 \
             WHERE job_id = ?1 AND k_index IN (SELECT k_index FROM job_units WHERE job_id = ?1 AND status = 'queued' \
               ORDER BY k_index LIMIT ?3) \
             RETURNING k_index, attempts",
        )
        .bind(&lease.job_id)
        .bind(&lease.replica)
        .bind(claim as i64)
        .bind(now_ms() + ttl.as_millis() as i64)
        .fetch_all(&mut *tx)
        .await
        .map_err(unavailable)?;
        claimed.sort();
        let unclaimed: bool =
            sqlx::query_scalar("SELECT EXISTS (SELECT 1 FROM job_units WHERE job_id = ? AND status = 'queued')")
                .bind(&lease.job_id)
                .fetch_one(&mut *tx)
                .await
                .map_err(unavailable)?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(super::opened(lease, claimed, unclaimed)))
    }

    async fn claim_unit(&self, replica: &str, ttl: Duration, per_job: u32) -> Result<Option<ClaimedUnit>, StoreError> {
        let mut tx = self.write().await?;
        let row: Option<(String, i64, i64)> = sqlx::query_as(
            "UPDATE job_units SET status = 'running', attempts = attempts + 1, lease_owner = ?1, lease_expires_at = ?2 \
             WHERE (job_id, k_index) = (SELECT u.job_id, u.k_index FROM job_units u JOIN jobs j ON j.id = u.job_id \
               WHERE u.status = 'queued' AND j.status IN ('queued', 'running') AND j.cancel_requested = 0 \
               AND (SELECT COUNT(*) FROM job_units h WHERE h.job_id = u.job_id AND h.status = 'running' \
                    AND h.lease_owner = ?1) < ?3 \
               ORDER BY j.seq, u.k_index LIMIT 1) \
             RETURNING job_id, k_index, attempts",
        )
        .bind(replica)
        .bind(now_ms() + ttl.as_millis() as i64)
        .bind(per_job as i64)
        .fetch_optional(&mut *tx)
        .await
        .map_err(unavailable)?;
        let Some((job_id, k, attempts)) = row else {
            return Ok(None);
        };
        let job = fetch_job(&mut tx, &job_id)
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
        let mut tx = self.write().await?;
        if !holds_unit(&mut tx, lease, k).await? {
            return Ok(false);
        }
        let (result, error) = super::unit_columns(outcome);
        sqlx::query(
            "UPDATE job_units SET status = 'done', result = ?, error = ?, lease_owner = NULL, \
             lease_expires_at = NULL, schema_version = ? WHERE job_id = ? AND k_index = ?",
        )
        .bind(result)
        .bind(error)
        .bind(SCHEMA_VERSION)
        .bind(&lease.job_id)
        .bind(k as i64)
        .execute(&mut *tx)
        .await
        .map_err(unavailable)?;
        tx.commit().await.map_err(unavailable)?;
        Ok(true)
    }

    async fn release_unit(&self, lease: &Lease) -> Result<bool, StoreError> {
        let Some(k) = lease.unit else {
            return Ok(false);
        };
        let sql = format!(
            "UPDATE job_units SET status = 'queued', lease_owner = NULL, lease_expires_at = NULL WHERE {UNIT_HELD}"
        );
        let n = sqlx::query(sqlx::AssertSqlSafe(sql))
            .bind(&lease.job_id)
            .bind(k as i64)
            .bind(&lease.replica)
            .bind(lease.attempt as i64)
            .execute(&self.writer().await?)
            .await
            .map_err(unavailable)?
            .rows_affected();
        Ok(n == 1)
    }

    async fn unit_outcomes(&self, job_id: &str) -> Result<Vec<Option<UnitOutcome>>, StoreError> {
        let rows: Vec<(String, Option<String>, Option<String>)> =
            sqlx::query_as("SELECT status, result, error FROM job_units WHERE job_id = ? ORDER BY k_index")
                .bind(job_id)
                .fetch_all(&self.reader().await?)
                .await
                .map_err(unavailable)?;
        rows.into_iter()
            .map(|(s, r, e)| super::unit_outcome(&s, r, e))
            .collect()
    }

    async fn cancel(&self, job_id: &str) -> Result<CancelOutcome, StoreError> {
        let mut tx = self.write().await?;
        let Some(rec) = fetch_job(&mut tx, job_id).await? else {
            return Ok(CancelOutcome::NotFound);
        };
        let out = match rec.status {
            JobStatus::Queued => {
                let k_ended: i64 =
                    sqlx::query_scalar("SELECT COUNT(*) FROM events WHERE job_id = ? AND k_index IS NOT NULL")
                        .bind(job_id)
                        .fetch_one(&mut *tx)
                        .await
                        .map_err(unavailable)?;
                let (change, progress) = super::cancel_queued(&rec, k_ended);
                sqlx::query(
                    "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, finished_at = ?, progress = ? WHERE id = ?",
                )
                .bind(now_rfc3339())
                .bind(super::progress_text(&progress))
                .bind(job_id)
                .execute(&mut *tx)
                .await
                .map_err(unavailable)?;
                let ev = append(&mut tx, job_id, None, &[NewEvent::status(&change)]).await?;
                let rec = fetch_job(&mut tx, job_id)
                    .await?
                    .ok_or_else(|| corrupt("job", "vanished"))?;
                CancelOutcome::CancelledQueued(rec, ev.into_iter().next().expect("one event"))
            }
            JobStatus::Running => {
                sqlx::query("UPDATE jobs SET cancel_requested = 1 WHERE id = ?")
                    .bind(job_id)
                    .execute(&mut *tx)
                    .await
                    .map_err(unavailable)?;
                let rec = fetch_job(&mut tx, job_id)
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
        let row: Option<(String, i64)> = sqlx::query_as("SELECT status, cancel_requested FROM jobs WHERE id = ?")
            .bind(job_id)
            .fetch_optional(&self.reader().await?)
            .await
            .map_err(unavailable)?;
        row.map(|(status, cancel)| rows::run_state(&status, cancel != 0))
            .transpose()
    }

    async fn requeue(&self, lease: &Lease, change: &StatusChange) -> Result<Option<StoredEvent>, StoreError> {
        let mut tx = self.write().await?;
        if lease.unit.is_some() || !holds(&mut tx, lease).await? {
            return Ok(None);
        }
        let ev = requeue_job(&mut tx, &lease.job_id, change).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some(ev))
    }

    async fn reap_expired(&self, max_attempts: u32) -> Result<Vec<StoredEvent>, StoreError> {
        let mut tx = self.write().await?;
        let expired: Vec<(String, i64, i64, Option<String>)> = sqlx::query_as(
            "SELECT id, attempts, cancel_requested, lease_owner FROM jobs WHERE status = 'running' \
             AND (lease_expires_at IS NULL OR lease_expires_at < ?) ORDER BY seq",
        )
        .bind(now_ms())
        .fetch_all(&mut *tx)
        .await
        .map_err(unavailable)?;
        let mut out = Vec::with_capacity(expired.len());
        for (id, attempts, cancel, owner) in expired {
            out.push(
                match expired_lease(attempts as u32, cancel != 0, max_attempts, owner.as_deref()) {
                    Expired::Requeue(change) => requeue_job(&mut tx, &id, &change).await?,
                    Expired::End(outcome) => end_job(&mut tx, &id, &outcome).await?,
                },
            );
        }
        // The k values whose lease expired (of jobs still open: a k of an ended job is only tidied).
        let units: Vec<(String, i64, i64, Option<String>, String, i64)> = sqlx::query_as(
            "SELECT u.job_id, u.k_index, u.attempts, u.lease_owner, j.status, j.cancel_requested \
             FROM job_units u JOIN jobs j ON j.id = u.job_id \
             WHERE u.status = 'running' AND (u.lease_expires_at IS NULL OR u.lease_expires_at < ?) \
             ORDER BY j.seq, u.k_index",
        )
        .bind(now_ms())
        .fetch_all(&mut *tx)
        .await
        .map_err(unavailable)?;
        let mut ended = std::collections::HashSet::new();
        for (job_id, k, attempts, owner, status, cancel) in units {
            sqlx::query(
                "UPDATE job_units SET status = 'queued', lease_owner = NULL, lease_expires_at = NULL \
                 WHERE job_id = ? AND k_index = ?",
            )
            .bind(&job_id)
            .bind(k)
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?;
            let open = (status == "queued" || status == "running") && !ended.contains(&job_id);
            if open
                && cancel == 0
                && let Some(end) = super::expired_unit(k as u32, attempts as u32, max_attempts, owner.as_deref())
            {
                out.push(end_job(&mut tx, &job_id, &end).await?);
                ended.insert(job_id);
            }
        }
        tx.commit().await.map_err(unavailable)?;
        Ok(out)
    }

    async fn prune(&self, ended_before: &str, limit: u32) -> Result<u64, StoreError> {
        let mut tx = self.write().await?;
        let ids: Vec<String> = sqlx::query_scalar(
            "SELECT id FROM jobs WHERE pruned_at IS NULL AND finished_at IS NOT NULL AND finished_at < ? \
             AND status IN ('succeeded', 'failed', 'cancelled') ORDER BY finished_at LIMIT ?",
        )
        .bind(ended_before)
        .bind(limit as i64)
        .fetch_all(&mut *tx)
        .await
        .map_err(unavailable)?;
        let now = now_rfc3339();
        for id in &ids {
            sqlx::query("UPDATE jobs SET pruned_at = ? WHERE id = ?")
                .bind(&now)
                .bind(id)
                .execute(&mut *tx)
                .await
                .map_err(unavailable)?;
            for table in ["events", "job_units"] {
                sqlx::query(sqlx::AssertSqlSafe(format!("DELETE FROM {table} WHERE job_id = ?")))
                    .bind(id)
                    .execute(&mut *tx)
                    .await
                    .map_err(unavailable)?;
            }
        }
        tx.commit().await.map_err(unavailable)?;
        Ok(ids.len() as u64)
    }

    async fn events_after(&self, job_id: &str, after: u64, limit: u32) -> Result<Vec<StoredEvent>, StoreError> {
        let rows = sqlx::query(
            "SELECT job_id, seq, kind, data, created_at FROM events WHERE job_id = ? AND seq > ? ORDER BY seq LIMIT ?",
        )
        .bind(job_id)
        .bind(after as i64)
        .bind(limit as i64)
        .fetch_all(&self.reader().await?)
        .await
        .map_err(unavailable)?;
        rows.iter().map(rows::event).collect()
    }

    async fn counts(&self) -> Result<StatusCounts, StoreError> {
        let rows: Vec<(String, i64)> = sqlx::query_as("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")
            .fetch_all(&self.reader().await?)
            .await
            .map_err(unavailable)?;
        rows::counts(rows)
    }

    async fn close(&self) {
        SqliteStore::close(self).await
    }
}
