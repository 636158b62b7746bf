//! The shared store: the queue's policy ([`super::policy`]) on one PostgreSQL database, for any number of
//! replicas. What must not happen twice across replicas is decided by the database, in the statements of
//! the policy and this dialect's fragments:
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
//! the waiters' slow polls cover that. The migrations (`migrations/postgres/`) run under sqlx's session
//! advisory lock, so replicas starting at once apply them once.

use std::str::FromStr;
use std::time::Duration;

use sqlx::pool::PoolConnection;
use sqlx::postgres::{PgConnectOptions, PgConnection, PgListener, PgPool, PgPoolOptions, PgRow};
use sqlx::{Column, Postgres, Row as _, Transaction, TypeInfo};
use tokio::sync::broadcast;

use super::dialect::{Arg, Conn, Dialect, Durability, Row, Value, args, query, row, unavailable, unexpected};
use super::model::NewEvent;
use super::{Signal, SqlStore, StoreError, StoreOptions};

/// The NOTIFY channel of recorded events.
const CHANNEL: &str = "taskplace_events";

/// The NOTIFY channel of the other [`Signal`]s.
const SIGNALS: &str = "taskplace_signals";

/// Connections per replica: the request handlers, the running jobs' recorders, and the listener's one.
const MAX_CONNECTIONS: u32 = 16;

/// Notifications buffered for this replica's subscribers; a follower that misses some still polls.
const NOTIFY_BUFFER: usize = 4096;

/// The shared store: the queue's policy on PostgreSQL.
pub type PostgresStore = SqlStore<PgDb>;

/// The PostgreSQL database of a store: its pool and the listener's signals.
pub struct PgDb {
    pool: PgPool,
    notified: broadcast::Sender<Signal>,
    /// This store's mark on the signals it sends: its own come back to it, and are dropped, since the
    /// job service woke its own waiters already.
    origin: String,
}

impl SqlStore<PgDb> {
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
        Ok(SqlStore {
            db: PgDb { pool, notified, origin },
        })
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

/// A value of a row, not null, by its column's type.
fn value(r: &PgRow, i: usize, column: &str) -> Result<Value, StoreError> {
    let get = unavailable;
    Ok(match r.columns()[i].type_info().name() {
        "INT8" => Value::Int(r.try_get::<i64, _>(i).map_err(get)?),
        "INT4" => Value::Int(r.try_get::<i32, _>(i).map_err(get)?.into()),
        "INT2" => Value::Int(r.try_get::<i16, _>(i).map_err(get)?.into()),
        "BOOL" => Value::Int(r.try_get::<bool, _>(i).map_err(get)?.into()),
        "TEXT" | "VARCHAR" => Value::Text(r.try_get(i).map_err(get)?),
        other => return Err(unexpected(column, other)),
    })
}

impl Conn for PgConnection {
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

    /// One statement for the whole batch: number after the last event, insert, and notify with the last
    /// number (a data-modifying WITH runs to completion whether or not the outer query reads it).
    async fn insert_events(
        &mut self,
        job_id: &str,
        batch: Option<&str>,
        events: &[&NewEvent],
        now: &str,
    ) -> Result<i64, StoreError> {
        let kinds: Vec<&str> = events.iter().map(|e| e.kind.as_str()).collect();
        let data: Vec<String> = events.iter().map(|e| e.data.to_string()).collect();
        let k_index: Vec<Option<i64>> = events.iter().map(|e| super::policy::k_done_index(e)).collect();
        sqlx::query_scalar(
            "WITH last AS (SELECT COALESCE(MAX(seq), 0)::int8 AS m FROM events WHERE job_id = $1), \
             ins AS (INSERT INTO events (job_id, seq, kind, data, created_at, batch, k_index) \
               SELECT $1, last.m + t.n, t.kind, t.data, $4, $5, t.k_index \
               FROM last, UNNEST($2::text[], $3::text[], $8::int8[]) WITH ORDINALITY AS t(kind, data, k_index, n)) \
             SELECT m FROM last, LATERAL (SELECT pg_notify($6, $1 || ' ' || (m + $7)::text)) AS n",
        )
        .bind(job_id)
        .bind(&kinds)
        .bind(&data)
        .bind(now)
        .bind(batch)
        .bind(CHANNEL)
        .bind(events.len() as i64)
        .bind(&k_index)
        .fetch_one(&mut *self)
        .await
        .map_err(unavailable)
    }

    async fn signal(&mut self, origin: &str, signal: &Signal) -> Result<(), StoreError> {
        let payload = match signal {
            Signal::Recorded { job_id, seq } => {
                self.execute(
                    "SELECT pg_notify($1, $2)",
                    args![CHANNEL, format!("{job_id} {seq}").as_str()],
                )
                .await?;
                return Ok(());
            }
            Signal::JobQueued => format!("{origin} queued"),
            Signal::UnitsQueued => format!("{origin} units"),
            Signal::UnitEnded { job_id } => format!("{origin} unit {job_id}"),
            Signal::CancelRequested { job_id } => format!("{origin} cancel {job_id}"),
            Signal::Ended { job_id } => format!("{origin} ended {job_id}"),
        };
        // NOTIFY of the same payload twice in one transaction is delivered once.
        self.execute("SELECT pg_notify($1, $2)", args![SIGNALS, payload.as_str()])
            .await?;
        Ok(())
    }
}

/// The per-owner advisory lock (`pg_advisory_xact_lock(int4, int4)`): the first key is the class
/// 1953524849, the bytes of "tplq" (an arbitrary class that other applications on the database are
/// unlikely to use), the second the owner's hash.
const OWNER_LOCK: &str = "SELECT pg_advisory_xact_lock(1953524849, hashtext($1))";

impl Dialect for PgDb {
    type Db = Postgres;
    type Conn = PgConnection;

    const FOR_UPDATE: &'static str = " FOR UPDATE";
    const SKIP_LOCKED: &'static str = " FOR UPDATE SKIP LOCKED";
    const SKIP_LOCKED_UNITS: &'static str = " FOR UPDATE OF u SKIP LOCKED";
    /// The database's clock, the same for every replica.
    const NOW: &'static str = "now()";
    const OWNER_LOCK: Option<&'static str> = Some(OWNER_LOCK);

    fn lease_end(param: usize) -> String {
        format!("(now() + ${param} * interval '1 millisecond')")
    }

    /// A durable transaction, or one whose commit does not wait for the WAL to reach the disk
    /// (`synchronous_commit = off`) for [`Durability::Relaxed`] writes. The WAL keeps the order of
    /// commits, so such a loss is only of the last ones (the server flushes within `wal_writer_delay`,
    /// 200 ms by default), and a later durable commit makes every earlier one durable.
    async fn begin(&self, durability: Durability) -> Result<Transaction<'static, Postgres>, StoreError> {
        match durability {
            Durability::Durable => self.pool.begin().await,
            Durability::Relaxed => self.pool.begin_with("BEGIN; SET LOCAL synchronous_commit = off").await,
        }
        .map_err(unavailable)
    }

    async fn read(&self) -> Result<PoolConnection<Postgres>, StoreError> {
        self.pool.acquire().await.map_err(unavailable)
    }

    fn origin(&self) -> &str {
        &self.origin
    }

    fn signals(&self) -> Option<broadcast::Receiver<Signal>> {
        Some(self.notified.subscribe())
    }

    async fn close(&self) {
        self.pool.close().await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_owner_lock_class_is_the_bytes_of_tplq() {
        let class = i32::from_be_bytes(*b"tplq");
        assert!(OWNER_LOCK.contains(&format!("pg_advisory_xact_lock({class}, ")));
    }

    #[test]
    fn a_signal_sent_by_another_store_is_read_back_and_its_own_is_dropped() {
        assert_eq!(
            parse_signal(SIGNALS, "abc ended j1", "xyz"),
            Some(Signal::Ended { job_id: "j1".into() })
        );
        assert_eq!(parse_signal(SIGNALS, "xyz ended j1", "xyz"), None);
        assert_eq!(
            parse_signal(CHANNEL, "j1 7", "xyz"),
            Some(Signal::Recorded {
                job_id: "j1".into(),
                seq: 7
            })
        );
        assert_eq!(parse_signal(SIGNALS, "abc later-kind j1", "xyz"), None);
    }
}
