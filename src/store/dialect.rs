//! What a database must provide for [`super::policy`] to run the queue on it: connections that run
//! statements with a few argument types and hand back rows of a few value types ([`Conn`]), transactions
//! of two durabilities, the SQL fragments in which the databases differ, and the signals between
//! processes ([`Dialect`]). Everything the queue decides is written once, in the policy; a dialect only
//! says how its database spells it.

use std::future::Future;

use sqlx::pool::PoolConnection;
use sqlx::{Database, Transaction};
use tokio::sync::broadcast;

use super::model::NewEvent;
use super::{Signal, StoreError};

/// An argument of a statement: the store's columns are text and 64-bit integers (flags and lease
/// expiries are written by the statements themselves).
#[derive(Debug, Clone, Copy)]
pub enum Arg<'a> {
    Text(&'a str),
    OptText(Option<&'a str>),
    Int(i64),
    OptInt(Option<i64>),
}

impl<'a> From<&'a str> for Arg<'a> {
    fn from(s: &'a str) -> Self {
        Arg::Text(s)
    }
}

impl<'a> From<&'a String> for Arg<'a> {
    fn from(s: &'a String) -> Self {
        Arg::Text(s)
    }
}

impl<'a> From<Option<&'a str>> for Arg<'a> {
    fn from(s: Option<&'a str>) -> Self {
        Arg::OptText(s)
    }
}

impl<'a> From<&'a Option<String>> for Arg<'a> {
    fn from(s: &'a Option<String>) -> Self {
        Arg::OptText(s.as_deref())
    }
}

impl From<i64> for Arg<'_> {
    fn from(n: i64) -> Self {
        Arg::Int(n)
    }
}

impl From<u32> for Arg<'_> {
    fn from(n: u32) -> Self {
        Arg::Int(n.into())
    }
}

impl From<Option<i64>> for Arg<'_> {
    fn from(n: Option<i64>) -> Self {
        Arg::OptInt(n)
    }
}

/// The arguments of a statement, in the order of its `$1`, `$2`, … (both databases number them so).
macro_rules! args {
    ($($a:expr),* $(,)?) => { &[$($crate::store::dialect::Arg::from($a)),*] };
}
pub(crate) use args;

/// A value of a row: a boolean reads as 0 or 1, a timestamp is never read.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Null,
    Int(i64),
    Text(String),
}

/// A row of a statement's answer, by column name.
#[derive(Debug, Clone, Default)]
pub struct Row {
    columns: Vec<(String, Value)>,
}

impl Row {
    pub fn push(&mut self, name: &str, value: Value) {
        self.columns.push((name.to_string(), value));
    }

    fn get(&self, column: &str) -> Result<&Value, StoreError> {
        self.columns
            .iter()
            .find(|(n, _)| n == column)
            .map(|(_, v)| v)
            .ok_or_else(|| StoreError::Corrupt(format!("no column `{column}` in the answer")))
    }

    fn mismatch(column: &str, want: &str, got: &Value) -> StoreError {
        StoreError::Corrupt(format!("column `{column}`: {want} expected, {got:?} read"))
    }

    pub fn text(&self, column: &str) -> Result<String, StoreError> {
        match self.get(column)? {
            Value::Text(s) => Ok(s.clone()),
            v => Err(Self::mismatch(column, "text", v)),
        }
    }

    pub fn opt_text(&self, column: &str) -> Result<Option<String>, StoreError> {
        match self.get(column)? {
            Value::Text(s) => Ok(Some(s.clone())),
            Value::Null => Ok(None),
            v => Err(Self::mismatch(column, "text or null", v)),
        }
    }

    pub fn int(&self, column: &str) -> Result<i64, StoreError> {
        match self.get(column)? {
            Value::Int(n) => Ok(*n),
            v => Err(Self::mismatch(column, "an integer", v)),
        }
    }

    pub fn flag(&self, column: &str) -> Result<bool, StoreError> {
        Ok(self.int(column)? != 0)
    }
}

/// A connection of one database, in a transaction or not.
pub trait Conn: Send {
    /// Run a statement; the number of rows it wrote.
    fn execute(&mut self, sql: &str, args: &[Arg<'_>]) -> impl Future<Output = Result<u64, StoreError>> + Send;

    /// Run a statement; the rows it answered.
    fn fetch(&mut self, sql: &str, args: &[Arg<'_>]) -> impl Future<Output = Result<Vec<Row>, StoreError>> + Send;

    /// Append `events` to the job's log, numbered after its last one, under `batch` if given, at `now`,
    /// and tell the other processes (as [`Signal::Recorded`]) when the transaction commits: the
    /// dialect's fastest way, one statement where it can. The sequence number of the job's last event
    /// before them (0 for none).
    fn insert_events(
        &mut self,
        job_id: &str,
        batch: Option<&str>,
        events: &[&NewEvent],
        now: &str,
    ) -> impl Future<Output = Result<i64, StoreError>> + Send;

    /// Send `signal` to the other processes on the database when the transaction commits (sent by the
    /// store marked `origin`, which drops its own).
    fn signal(&mut self, origin: &str, signal: &Signal) -> impl Future<Output = Result<(), StoreError>> + Send;
}

/// How much a write transaction's commit must survive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// A crash of the database after the commit keeps it: submissions, ends, cancellations.
    Durable,
    /// A crash of the database may lose the last such commits, and nothing accepted is lost with them:
    /// claims, k values, progress and events run or are recorded again.
    Relaxed,
}

/// One database: its connections, its spelling of what the databases say differently, and its signals.
pub trait Dialect: Send + Sync + 'static {
    type Db: Database<Connection = Self::Conn>;
    type Conn: Conn + sqlx::Connection<Database = Self::Db>;

    /// Lock the rows a `SELECT` read until the transaction ends (`""` where a transaction is the only
    /// writer anyway).
    const FOR_UPDATE: &'static str;
    /// Lock the rows a `SELECT` read, leaving out those another transaction holds.
    const SKIP_LOCKED: &'static str;
    /// [`Dialect::SKIP_LOCKED`] of the rows of the table named `u` in a join.
    const SKIP_LOCKED_UNITS: &'static str;
    /// The present, as the lease columns keep it.
    const NOW: &'static str;
    /// Where a per-owner cap holds across processes only under a lock: the statement that takes the
    /// owner's (`$1`) lock until the transaction ends.
    const OWNER_LOCK: Option<&'static str>;

    /// The end of a lease of `$param` milliseconds from now, as the lease columns keep it.
    fn lease_end(param: usize) -> String;

    /// A write transaction.
    fn begin(
        &self,
        durability: Durability,
    ) -> impl Future<Output = Result<Transaction<'static, Self::Db>, StoreError>> + Send;

    /// A connection for reads outside a transaction.
    fn read(&self) -> impl Future<Output = Result<PoolConnection<Self::Db>, StoreError>> + Send;

    /// The mark of this store on the signals it sends.
    fn origin(&self) -> &str;

    /// Signals of what other processes did ([`super::Store::signals`]).
    fn signals(&self) -> Option<broadcast::Receiver<Signal>>;

    fn close(&self) -> impl Future<Output = ()> + Send;
}

pub(crate) fn unavailable(e: sqlx::Error) -> StoreError {
    StoreError::Unavailable(e.to_string())
}

/// The statement `sql` with `args` bound, for either driver.
pub(crate) fn query<DB>(sql: &str, args: &[Arg<'_>]) -> sqlx::query::Query<'static, DB, DB::Arguments>
where
    DB: Database,
    for<'a> &'a str: sqlx::Encode<'a, DB> + sqlx::Type<DB>,
    for<'a> Option<&'a str>: sqlx::Encode<'a, DB> + sqlx::Type<DB>,
    for<'a> i64: sqlx::Encode<'a, DB> + sqlx::Type<DB>,
    for<'a> Option<i64>: sqlx::Encode<'a, DB> + sqlx::Type<DB>,
{
    args.iter()
        .fold(sqlx::query(sqlx::AssertSqlSafe(sql)), |q, a| match *a {
            Arg::Text(s) => q.bind(s),
            Arg::OptText(s) => q.bind(s),
            Arg::Int(n) => q.bind(n),
            Arg::OptInt(n) => q.bind(n),
        })
}

/// A driver's row as the policy reads it: `value` reads the column of an index whose value is not null.
pub(crate) fn row<R: sqlx::Row>(
    r: &R,
    value: impl Fn(&R, usize, &str) -> Result<Value, StoreError>,
) -> Result<Row, StoreError>
where
    usize: sqlx::ColumnIndex<R>,
{
    use sqlx::{Column, ValueRef};
    let mut out = Row::default();
    for (i, column) in r.columns().iter().enumerate() {
        let null = r.try_get_raw(i).map_err(unavailable)?.is_null();
        let v = if null { Value::Null } else { value(r, i, column.name())? };
        out.push(column.name(), v);
    }
    Ok(out)
}

/// A column of a type the store never writes.
pub(crate) fn unexpected(column: &str, type_name: &str) -> StoreError {
    StoreError::Corrupt(format!("column `{column}`: a value of type {type_name}"))
}
