//! The embedded store: the queue's policy ([`super::policy`]) on one SQLite file in WAL mode, created
//! with its schema on first use. One writer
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

use sqlx::pool::PoolConnection;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteConnection, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteRow,
    SqliteSynchronous,
};
use sqlx::{Row as _, Sqlite, Transaction, TypeInfo, ValueRef};
use tokio::sync::broadcast;

use super::dialect::{Arg, Conn, Dialect, Durability, Row, Value, query, row, unavailable, unexpected};
use super::model::NewEvent;
use super::{Signal, SqlStore, StoreError, StoreOptions};

struct Pools {
    writer: SqlitePool,
    reader: SqlitePool,
}

/// The embedded store: the queue's policy on SQLite.
pub type SqliteStore = SqlStore<SqliteDb>;

/// The SQLite database of a store: its file and its connections.
pub struct SqliteDb {
    options: SqliteConnectOptions,
    pools: Mutex<Arc<Pools>>,
    /// The database file and its (device, inode) when opened; `None` for an in-memory database.
    file: Option<(PathBuf, Mutex<FileId>)>,
    /// One reopening at a time.
    reopening: tokio::sync::Mutex<()>,
}

type FileId = (u64, u64);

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

impl SqlStore<SqliteDb> {
    /// Open (creating the file and its folder if needed) and migrate.
    pub async fn connect(url: &str) -> Result<SqliteStore, StoreError> {
        Self::connect_with(url, StoreOptions::default()).await
    }

    pub async fn connect_with(url: &str, opts: StoreOptions) -> Result<SqliteStore, StoreError> {
        Ok(SqlStore {
            db: SqliteDb::open(url, opts).await?,
        })
    }
}

impl SqliteDb {
    async fn open(url: &str, opts: StoreOptions) -> Result<SqliteDb, StoreError> {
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
        Ok(SqliteDb {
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
}

/// A value of a row, not null. SQLite types each value, not each column.
fn value(r: &SqliteRow, i: usize, column: &str) -> Result<Value, StoreError> {
    let raw = r.try_get_raw(i).map_err(unavailable)?;
    match raw.type_info().name() {
        "INTEGER" | "BOOLEAN" => Ok(Value::Int(r.try_get(i).map_err(unavailable)?)),
        "TEXT" => Ok(Value::Text(r.try_get(i).map_err(unavailable)?)),
        other => Err(unexpected(column, other)),
    }
}

impl Conn for SqliteConnection {
    async fn execute(&mut self, sql: &str, args: &[Arg<'_>]) -> Result<u64, StoreError> {
        Ok(query(sql, args)
            .execute(&mut *self)
            .await
            .map_err(unavailable)?
            .rows_affected())
    }

    async fn fetch(&mut self, sql: &str, args: &[Arg<'_>]) -> Result<Vec<Row>, StoreError> {
        query(sql, args)
            .fetch_all(&mut *self)
            .await
            .map_err(unavailable)?
            .iter()
            .map(|r| row(r, value))
            .collect()
    }

    async fn insert_events(
        &mut self,
        job_id: &str,
        batch: Option<&str>,
        events: &[&NewEvent],
        now: &str,
    ) -> Result<i64, StoreError> {
        let last: i64 = sqlx::query_scalar("SELECT COALESCE(MAX(seq), 0) FROM events WHERE job_id = $1")
            .bind(job_id)
            .fetch_one(&mut *self)
            .await
            .map_err(unavailable)?;
        for (i, e) in events.iter().enumerate() {
            let seq = last + 1 + i as i64;
            sqlx::query(
                "INSERT INTO events (job_id, seq, kind, data, created_at, batch, k_index) \
                 VALUES ($1, $2, $3, $4, $5, $6, $7)",
            )
            .bind(job_id)
            .bind(seq)
            .bind(e.kind.as_str())
            .bind(e.data.to_string())
            .bind(now)
            .bind(batch)
            .bind(super::policy::k_done_index(e))
            .execute(&mut *self)
            .await
            .map_err(unavailable)?;
        }
        Ok(last)
    }

    /// One process owns the file: its job service knows of everything as it happens, and polls,
    /// slowly, for a second process on the same file.
    async fn signal(&mut self, _origin: &str, _signal: &Signal) -> Result<(), StoreError> {
        Ok(())
    }
}

/// Milliseconds since the Unix epoch, by SQLite's clock (the lease columns: one machine, one clock).
const NOW_MS: &str = "CAST((julianday('now') - 2440587.5) * 86400000.0 AS INTEGER)";

impl Dialect for SqliteDb {
    type Db = Sqlite;
    type Conn = SqliteConnection;

    // One writer connection: a write transaction is the only writer, and locks everything it reads.
    const FOR_UPDATE: &'static str = "";
    const SKIP_LOCKED: &'static str = "";
    const SKIP_LOCKED_UNITS: &'static str = "";
    const NOW: &'static str = NOW_MS;
    const OWNER_LOCK: Option<&'static str> = None;

    fn lease_end(param: usize) -> String {
        format!("({NOW_MS} + ${param})")
    }

    /// A write transaction that takes the database's write lock at once (`BEGIN IMMEDIATE`, waiting up
    /// to the busy timeout): a deferred one that reads first could not upgrade while another process
    /// (a second replica on the file) writes, and would fail at once instead of waiting. Every commit is
    /// durable as the file's `synchronous` setting makes it.
    async fn begin(&self, _durability: Durability) -> Result<Transaction<'static, Sqlite>, StoreError> {
        self.pools()
            .await?
            .writer
            .begin_with("BEGIN IMMEDIATE")
            .await
            .map_err(unavailable)
    }

    async fn read(&self) -> Result<PoolConnection<Sqlite>, StoreError> {
        self.pools().await?.reader.acquire().await.map_err(unavailable)
    }

    fn origin(&self) -> &str {
        ""
    }

    fn signals(&self) -> Option<broadcast::Receiver<Signal>> {
        None
    }

    /// Close both pools (waits for connections in use).
    async fn close(&self) {
        let p = self.pools.lock().expect("pools lock").clone();
        p.reader.close().await;
        p.writer.close().await;
    }
}
