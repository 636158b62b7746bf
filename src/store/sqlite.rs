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
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteRow, SqliteSynchronous,
};
use sqlx::{Row, Sqlite, Transaction};

use super::{CancelOutcome, Inserted, JobFilter, NewJob, QueueCaps, Store, StoreError};
use crate::jobs::model::{
    EventKind, JobFailure, JobProgress, JobRecord, JobStatus, NewEvent, Outcome, StatusChange, StatusCounts,
    StoredEvent, now_rfc3339,
};

/// How the store waits for a locked database.
#[derive(Debug, Clone, Copy)]
pub struct StoreOptions {
    /// How long a statement waits for another process's lock before the store answers `Unavailable`.
    pub busy_timeout: Duration,
}

impl Default for StoreOptions {
    fn default() -> Self {
        Self {
            busy_timeout: Duration::from_secs(5),
        }
    }
}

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

fn corrupt(what: &str, e: impl std::fmt::Display) -> StoreError {
    StoreError::Corrupt(format!("{what}: {e}"))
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
                           cancel_requested, attempts, owner, idempotency_key";

async fn open_pools(options: &SqliteConnectOptions) -> Result<Pools, StoreError> {
    let writer = SqlitePoolOptions::new()
        .max_connections(1)
        .acquire_timeout(Duration::from_secs(10))
        .connect_with(options.clone())
        .await
        .map_err(unavailable)?;
    sqlx::migrate!("./migrations")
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

fn job_from_row(row: &SqliteRow) -> Result<JobRecord, StoreError> {
    let get =
        |c: &str| -> Result<Option<String>, StoreError> { row.try_get::<Option<String>, _>(c).map_err(unavailable) };
    let status: String = row.try_get("status").map_err(unavailable)?;
    let spec: String = row.try_get("spec").map_err(unavailable)?;
    let progress: String = row.try_get("progress").map_err(unavailable)?;
    Ok(JobRecord {
        seq: row.try_get("seq").map_err(unavailable)?,
        id: row.try_get("id").map_err(unavailable)?,
        status: JobStatus::parse(&status).ok_or_else(|| corrupt("status", &status))?,
        spec: serde_json::from_str(&spec).map_err(|e| corrupt("spec", e))?,
        created_at: row.try_get("created_at").map_err(unavailable)?,
        started_at: get("started_at")?,
        finished_at: get("finished_at")?,
        progress: serde_json::from_str(&progress).map_err(|e| corrupt("progress", e))?,
        result: get("result")?
            .map(|s| serde_json::from_str(&s))
            .transpose()
            .map_err(|e| corrupt("result", e))?,
        error: get("error")?
            .map(|s| serde_json::from_str::<JobFailure>(&s))
            .transpose()
            .map_err(|e| corrupt("error", e))?,
        cancel_requested: row.try_get::<i64, _>("cancel_requested").map_err(unavailable)? != 0,
        attempts: row.try_get::<i64, _>("attempts").map_err(unavailable)? as u32,
        owner: row.try_get("owner").map_err(unavailable)?,
        idempotency_key: get("idempotency_key")?,
    })
}

fn event_from_row(row: &SqliteRow) -> Result<StoredEvent, StoreError> {
    let kind: String = row.try_get("kind").map_err(unavailable)?;
    let data: String = row.try_get("data").map_err(unavailable)?;
    Ok(StoredEvent {
        job_id: row.try_get("job_id").map_err(unavailable)?,
        seq: row.try_get::<i64, _>("seq").map_err(unavailable)? as u64,
        kind: EventKind::parse(&kind).ok_or_else(|| corrupt("event kind", &kind))?,
        data: serde_json::from_str(&data).map_err(|e| corrupt("event data", e))?,
        created_at: row.try_get("created_at").map_err(unavailable)?,
    })
}

async fn fetch_job(conn: &mut sqlx::SqliteConnection, id: &str) -> Result<Option<JobRecord>, StoreError> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?");
    sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(id)
        .fetch_optional(conn)
        .await
        .map_err(unavailable)?
        .map(|r| job_from_row(&r))
        .transpose()
}

/// Append events inside a transaction, numbering them after the job's last one.
async fn append(
    tx: &mut Transaction<'_, Sqlite>,
    job_id: &str,
    events: &[NewEvent],
) -> Result<Vec<StoredEvent>, StoreError> {
    let last: i64 = sqlx::query_scalar("SELECT COALESCE(MAX(seq), 0) FROM events WHERE job_id = ?")
        .bind(job_id)
        .fetch_one(&mut **tx)
        .await
        .map_err(unavailable)?;
    let now = now_rfc3339();
    let mut out = Vec::with_capacity(events.len());
    for (i, e) in events.iter().enumerate() {
        let seq = last + 1 + i as i64;
        sqlx::query("INSERT INTO events (job_id, seq, kind, data, created_at) VALUES (?, ?, ?, ?, ?)")
            .bind(job_id)
            .bind(seq)
            .bind(e.kind.as_str())
            .bind(e.data.to_string())
            .bind(&now)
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
        let mut tx = self.writer().await?.begin().await.map_err(unavailable)?;
        if let Some(key) = &job.idempotency_key {
            let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE owner = ? AND idempotency_key = ?");
            let existing = sqlx::query(sqlx::AssertSqlSafe(sql))
                .bind(&job.owner)
                .bind(key)
                .fetch_optional(&mut *tx)
                .await
                .map_err(unavailable)?;
            if let Some(row) = existing {
                return Ok(Inserted::Existing(job_from_row(&row)?));
            }
        }
        let (total, mine): (i64, i64) =
            sqlx::query_as("SELECT COUNT(*), COALESCE(SUM(owner = ?), 0) FROM jobs WHERE status = 'queued'")
                .bind(&job.owner)
                .fetch_one(&mut *tx)
                .await
                .map_err(unavailable)?;
        if total as u64 >= caps.total {
            return Ok(Inserted::QueueFull);
        }
        if mine as u64 >= caps.per_owner {
            return Ok(Inserted::OwnerQueueFull);
        }
        let progress = JobProgress {
            k_total: job.k_total,
            ..Default::default()
        };
        sqlx::query(
            "INSERT INTO jobs (id, status, spec, created_at, progress, owner, idempotency_key) \
             VALUES (?, 'queued', ?, ?, ?, ?, ?)",
        )
        .bind(&job.id)
        .bind(job.spec.to_string())
        .bind(&job.created_at)
        .bind(serde_json::to_string(&progress).expect("progress serialises"))
        .bind(&job.owner)
        .bind(&job.idempotency_key)
        .execute(&mut *tx)
        .await
        .map_err(unavailable)?;
        let ev = append(
            &mut tx,
            &job.id,
            &[NewEvent::status(&StatusChange::new(JobStatus::Queued))],
        )
        .await?;
        let rec = fetch_job(&mut tx, &job.id)
            .await?
            .ok_or_else(|| corrupt("job", "vanished after insert"))?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Inserted::New(rec, ev.into_iter().next().expect("one event")))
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
        rows.iter().map(job_from_row).collect()
    }

    async fn claim_next(&self) -> Result<Option<(JobRecord, StoredEvent)>, StoreError> {
        let mut tx = self.writer().await?.begin().await.map_err(unavailable)?;
        let id: Option<String> = sqlx::query_scalar(
            "UPDATE jobs SET status = 'running', started_at = ?, attempts = attempts + 1 \
             WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1) RETURNING id",
        )
        .bind(now_rfc3339())
        .fetch_optional(&mut *tx)
        .await
        .map_err(unavailable)?;
        let Some(id) = id else {
            return Ok(None);
        };
        let rec = fetch_job(&mut tx, &id)
            .await?
            .ok_or_else(|| corrupt("job", "vanished after claim"))?;
        let mut change = StatusChange::new(JobStatus::Running);
        if rec.attempts > 1 {
            change = change.with_reason(format!("attempt {}", rec.attempts));
        }
        let ev = append(&mut tx, &id, &[NewEvent::status(&change)]).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(Some((rec, ev.into_iter().next().expect("one event"))))
    }

    async fn append_events(
        &self,
        job_id: &str,
        events: &[NewEvent],
        progress: &JobProgress,
    ) -> Result<Vec<StoredEvent>, StoreError> {
        let mut tx = self.writer().await?.begin().await.map_err(unavailable)?;
        let out = append(&mut tx, job_id, events).await?;
        sqlx::query("UPDATE jobs SET progress = ? WHERE id = ?")
            .bind(serde_json::to_string(progress).expect("progress serialises"))
            .bind(job_id)
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?;
        tx.commit().await.map_err(unavailable)?;
        Ok(out)
    }

    async fn finish(&self, job_id: &str, outcome: &Outcome) -> Result<Option<StoredEvent>, StoreError> {
        let (status, result, error) = match outcome {
            Outcome::Succeeded(r) => (JobStatus::Succeeded, Some(r.to_string()), None),
            Outcome::Failed(f) => (JobStatus::Failed, None, Some(f.clone())),
            Outcome::Cancelled => (JobStatus::Cancelled, None, None),
        };
        let mut tx = self.writer().await?.begin().await.map_err(unavailable)?;
        let n = sqlx::query(
            "UPDATE jobs SET status = ?, result = ?, error = ?, finished_at = ? WHERE id = ? AND status = 'running'",
        )
        .bind(status.as_str())
        .bind(result)
        .bind(
            error
                .as_ref()
                .map(|e| serde_json::to_string(e).expect("failure serialises")),
        )
        .bind(now_rfc3339())
        .bind(job_id)
        .execute(&mut *tx)
        .await
        .map_err(unavailable)?
        .rows_affected();
        if n == 0 {
            return Ok(None);
        }
        let change = StatusChange {
            status,
            reason: error.as_ref().map(|e| e.message.clone()),
            error,
        };
        let ev = append(&mut tx, job_id, &[NewEvent::status(&change)]).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(ev.into_iter().next())
    }

    async fn cancel(&self, job_id: &str) -> Result<CancelOutcome, StoreError> {
        let mut tx = self.writer().await?.begin().await.map_err(unavailable)?;
        let Some(rec) = fetch_job(&mut tx, job_id).await? else {
            return Ok(CancelOutcome::NotFound);
        };
        let out = match rec.status {
            JobStatus::Queued => {
                sqlx::query("UPDATE jobs SET status = 'cancelled', cancel_requested = 1, finished_at = ? WHERE id = ?")
                    .bind(now_rfc3339())
                    .bind(job_id)
                    .execute(&mut *tx)
                    .await
                    .map_err(unavailable)?;
                let change = StatusChange::new(JobStatus::Cancelled).with_reason("cancelled before it started");
                let ev = append(&mut tx, job_id, &[NewEvent::status(&change)]).await?;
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

    async fn cancel_requested(&self, job_id: &str) -> Result<bool, StoreError> {
        let v: Option<i64> = sqlx::query_scalar("SELECT cancel_requested FROM jobs WHERE id = ?")
            .bind(job_id)
            .fetch_optional(&self.reader().await?)
            .await
            .map_err(unavailable)?;
        Ok(v.unwrap_or(0) != 0)
    }

    async fn requeue(&self, job_id: &str, change: &StatusChange) -> Result<Option<StoredEvent>, StoreError> {
        let mut tx = self.writer().await?.begin().await.map_err(unavailable)?;
        let n = sqlx::query("UPDATE jobs SET status = 'queued', started_at = NULL WHERE id = ? AND status = 'running'")
            .bind(job_id)
            .execute(&mut *tx)
            .await
            .map_err(unavailable)?
            .rows_affected();
        if n == 0 {
            return Ok(None);
        }
        let ev = append(&mut tx, job_id, &[NewEvent::status(change)]).await?;
        tx.commit().await.map_err(unavailable)?;
        Ok(ev.into_iter().next())
    }

    async fn running_jobs(&self) -> Result<Vec<String>, StoreError> {
        sqlx::query_scalar("SELECT id FROM jobs WHERE status = 'running' ORDER BY seq")
            .fetch_all(&self.reader().await?)
            .await
            .map_err(unavailable)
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
        rows.iter().map(event_from_row).collect()
    }

    async fn counts(&self) -> Result<StatusCounts, StoreError> {
        let rows = sqlx::query("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")
            .fetch_all(&self.reader().await?)
            .await
            .map_err(unavailable)?;
        let mut c = StatusCounts::default();
        for r in rows {
            let s: String = r.try_get("status").map_err(unavailable)?;
            let n = r.try_get::<i64, _>("n").map_err(unavailable)? as u64;
            match JobStatus::parse(&s) {
                Some(JobStatus::Queued) => c.queued = n,
                Some(JobStatus::Running) => c.running = n,
                Some(JobStatus::Succeeded) => c.succeeded = n,
                Some(JobStatus::Failed) => c.failed = n,
                Some(JobStatus::Cancelled) => c.cancelled = n,
                None => return Err(corrupt("status", s)),
            }
        }
        Ok(c)
    }
}
