//! What differs between the two backends' SQL, in one place. Everything else is one text for
//! both: `$N` placeholders (SQLite reads them as `?N`), `on conflict`, `returning`,
//! `is not distinct from`, timestamps as `YYYY-MM-DDTHH:MM:SS.sssZ` text (they sort as
//! instants, in both), integers as 64-bit, flags as 0/1 integers.
//!
//! A method's body is written once and compiled once per backend by [`on_backend!`]: each
//! copy sees its own pool type, so every query is checked against its own driver.

use std::future::Future;

use sqlx::{PgPool, Postgres, Sqlite, SqlitePool, Transaction};

/// One backend's spelling of the few things SQL does not share.
#[derive(Debug)]
pub(crate) struct Dialect {
    /// The current UTC instant as the store's timestamp text (the database's clock: several
    /// instances on one PostgreSQL compare leases against one clock).
    pub now: &'static str,
    /// `now + $N seconds`, with `{}` standing for the placeholder of an f64 parameter.
    now_plus: &'static str,
    /// The concatenation of the bytea/blob column `{}` over a group, in one value.
    concat_bytes: &'static str,
    /// The concatenation of the integer column `{}` over a group as comma-separated text.
    concat_ids: &'static str,
    /// Appended to a subquery that picks rows to update: rows another transaction holds are
    /// skipped instead of waited for (several instances leasing from one table).
    pub skip_locked: &'static str,
    /// Tells idle workers of every instance that a job was queued (delivered on commit).
    pub notify_jobs: Option<&'static str>,
    /// Whether `$2` (text) is an element of the JSON array of text in column `{}`.
    json_array_contains: &'static str,
}

impl Dialect {
    /// The timestamp `seconds` from now; `param` is the placeholder of an f64 (`"$2"`).
    pub fn now_plus(&self, param: &str) -> String {
        self.now_plus.replace("{}", param)
    }

    /// The bytes of `column` over a group, back to back, in one value.
    pub fn concat_bytes(&self, column: &str) -> String {
        self.concat_bytes.replace("{}", column)
    }

    /// The integers of `column` over a group as comma-separated text.
    pub fn concat_ids(&self, column: &str) -> String {
        self.concat_ids.replace("{}", column)
    }

    /// Whether text parameter `param` is an element of the JSON array of text in `column`.
    pub fn json_array_contains(&self, column: &str, param: &str) -> String {
        self.json_array_contains
            .replace("{column}", column)
            .replace("{param}", param)
    }
}

pub(crate) const SQLITE: Dialect = Dialect {
    now: "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')",
    now_plus: "strftime('%Y-%m-%dT%H:%M:%fZ', 'now', printf('%+.3f seconds', {}))",
    concat_bytes: "cast(group_concat({}, x'') as blob)",
    concat_ids: "group_concat({})",
    skip_locked: "",
    notify_jobs: None,
    json_array_contains: "exists (select 1 from json_each({column}) e where e.value = {param})",
};

/// `dgcal_now()` and `dgcal_now_plus(seconds)` are the migration's functions (the same text
/// as SQLite's `strftime`).
pub(crate) const POSTGRES: Dialect = Dialect {
    now: "dgcal_now()",
    now_plus: "dgcal_now_plus({})",
    concat_bytes: "string_agg({}, ''::bytea)",
    concat_ids: "string_agg({}::text, ',')",
    skip_locked: " for update skip locked",
    notify_jobs: Some("select pg_notify('dgcal_jobs', '')"),
    json_array_contains: "{column}::jsonb ? {param}",
};

/// The key of the advisory lock every PostgreSQL write transaction takes (ASCII "dgcalwri").
pub(crate) const WRITE_LOCK: i64 = 0x6467_6361_6c77_7269;

/// A pool that opens write transactions the way its backend serialises writers.
pub(crate) trait WritePool {
    type Db: sqlx::Database;

    /// SQLite: `BEGIN IMMEDIATE` (the write lock up front instead of failing on upgrade).
    /// PostgreSQL: `BEGIN` and a transaction-scoped advisory lock, so that writers are
    /// serialised as on SQLite and every read-then-write of a transaction stays right across
    /// instances (the write transactions are short; claims, heartbeats and reads do not
    /// take it).
    fn begin_write(
        &self,
    ) -> impl Future<Output = Result<Transaction<'static, Self::Db>, sqlx::Error>> + Send;
}

impl WritePool for SqlitePool {
    type Db = Sqlite;

    async fn begin_write(&self) -> Result<Transaction<'static, Sqlite>, sqlx::Error> {
        self.begin_with("BEGIN IMMEDIATE").await
    }
}

impl WritePool for PgPool {
    type Db = Postgres;

    async fn begin_write(&self) -> Result<Transaction<'static, Postgres>, sqlx::Error> {
        let mut tx = self.begin().await?;
        sqlx::query("select pg_advisory_xact_lock($1)")
            .bind(WRITE_LOCK)
            .execute(&mut *tx)
            .await?;
        Ok(tx)
    }
}

/// A row of either backend, read by column name into the store's few column types.
pub(crate) trait Column<T> {
    fn col(&self, name: &str) -> Result<T, sqlx::Error>;
}

impl<R, T> Column<T> for R
where
    R: sqlx::Row,
    for<'a> &'a str: sqlx::ColumnIndex<R>,
    T: for<'r> sqlx::Decode<'r, R::Database> + sqlx::Type<R::Database>,
{
    fn col(&self, name: &str) -> Result<T, sqlx::Error> {
        self.try_get(name)
    }
}

/// The column types the store's decoders read, for code written once for both backends.
pub(crate) trait StoreRow:
    Column<i64>
    + Column<Option<i64>>
    + Column<f64>
    + Column<Option<f64>>
    + Column<String>
    + Column<Option<String>>
    + Column<Vec<u8>>
    + Column<Option<Vec<u8>>>
{
}

impl<R> StoreRow for R where
    R: Column<i64>
        + Column<Option<i64>>
        + Column<f64>
        + Column<Option<f64>>
        + Column<String>
        + Column<Option<String>>
        + Column<Vec<u8>>
        + Column<Option<Vec<u8>>>
{
}

/// Runs `$body` on the store's backend: `$pool` is its pool (`&SqlitePool` or `&PgPool`),
/// `$sql` its [`Dialect`]. The body is compiled once per backend.
macro_rules! on_backend {
    ($store:expr, |$pool:ident, $sql:ident| $body:expr) => {
        match &$store.backend {
            $crate::store::Backend::Sqlite($pool) => {
                #[allow(unused_variables)]
                let $sql = &$crate::store::dialect::SQLITE;
                $body
            }
            $crate::store::Backend::Postgres($pool) => {
                #[allow(unused_variables)]
                let $sql = &$crate::store::dialect::POSTGRES;
                $body
            }
        }
    };
}
pub(crate) use on_backend;
