//! `dgcal migrate-store`: a whole store copied into an empty one of either backend (issue 13:
//! SQLite to PostgreSQL), row ids kept, in one target transaction, then verified table by
//! table: row counts and a SHA-256 over every value, read back from both sides.
//!
//! Derived tables are not copied: the target's triggers rebuild `current_day_records` (which
//! is then verified like the rest) and `stability_versions` (a counter whose value only has to
//! move). The database's identity and write probe stay the target's own.

use sha2::{Digest, Sha256};
use sqlx::Row;

use super::dialect::on_backend;
use super::{Backend, Store, StoreError};

/// Rows read at once: a page of flights with their documents stays some megabytes.
const PAGE: usize = 256;

/// The copied tables in foreign-key order, each with the order its rows are compared in.
const TABLES: &[(&str, &str)] = &[
    ("installations", "name"),
    ("installation_settings_history", "installation, revision"),
    ("flights", "id"),
    ("flight_sources", "flight, position"),
    ("jobs", "id"),
    ("results", "id"),
    ("day_records", "result"),
    ("flight_withdrawals", "id"),
    ("calibration_imports", "id"),
    ("day_reviews", "id"),
    ("events", "id"),
    ("recommendations", "id"),
    ("webhooks", "id"),
    ("webhook_outbox", "id"),
    ("webhook_attempts", "id"),
    ("alerts_raised", "installation, key"),
];

/// Rebuilt by the target's triggers from the copied rows, and verified.
const DERIVED: &[(&str, &str)] = &[("current_day_records", "flight")];

/// A column's storage class, the same on both backends (`dialect` conventions).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Int,
    Real,
    Text,
    Blob,
}

#[derive(Debug, Clone, PartialEq)]
enum Value {
    Int(Option<i64>),
    Real(Option<f64>),
    Text(Option<String>),
    Blob(Option<Vec<u8>>),
}

impl Value {
    /// Fed to the table's digest: a tag, then the value's bytes (lengths included).
    fn digest(&self, hash: &mut Sha256) {
        match self {
            Self::Int(None) | Self::Real(None) | Self::Text(None) | Self::Blob(None) => {
                hash.update([0]);
            }
            Self::Int(Some(v)) => {
                hash.update([1]);
                hash.update(v.to_le_bytes());
            }
            Self::Real(Some(v)) => {
                hash.update([2]);
                hash.update(v.to_bits().to_le_bytes());
            }
            Self::Text(Some(v)) => {
                hash.update([3]);
                hash.update((v.len() as u64).to_le_bytes());
                hash.update(v.as_bytes());
            }
            Self::Blob(Some(v)) => {
                hash.update([4]);
                hash.update((v.len() as u64).to_le_bytes());
                hash.update(v);
            }
        }
    }
}

/// One table as verified: rows and the SHA-256 over their values in key order.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct TableCheck {
    pub table: String,
    pub rows: u64,
    pub sha256: String,
}

/// What a transfer copied and found equal on both sides.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TransferReport {
    pub tables: Vec<TableCheck>,
}

/// Why a transfer was refused or failed verification.
#[derive(Debug, thiserror::Error)]
pub enum TransferError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("the target store is not empty ({0} installations, flights or imports): refused")]
    TargetNotEmpty(i64),
    #[error(
        "verification failed on {table}: source {source_rows} rows {source_sha256}, \
         target {target_rows} rows {target_sha256}"
    )]
    Mismatch {
        table: String,
        source_rows: u64,
        source_sha256: String,
        target_rows: u64,
        target_sha256: String,
    },
}

impl From<sqlx::Error> for TransferError {
    fn from(e: sqlx::Error) -> Self {
        Self::Store(e.into())
    }
}

fn kind_of(declared: &str) -> Kind {
    let t = declared.to_ascii_lowercase();
    if t.contains("int") {
        Kind::Int
    } else if t.contains("real") || t.contains("double") || t.contains("float") {
        Kind::Real
    } else if t.contains("blob") || t.contains("bytea") {
        Kind::Blob
    } else {
        Kind::Text
    }
}

impl Store {
    /// The columns of `table` with their kinds, as this store's schema declares them.
    async fn columns(&self, table: &str) -> Result<Vec<(String, Kind)>, StoreError> {
        let rows: Vec<(String, String)> = match &self.backend {
            Backend::Sqlite(pool) => {
                sqlx::query_as("select name, type from pragma_table_info($1) order by cid")
                    .bind(table)
                    .fetch_all(pool)
                    .await?
            }
            Backend::Postgres(pool) => {
                sqlx::query_as(
                    "select column_name::text, data_type::text from information_schema.columns
                     where table_schema = current_schema() and table_name = $1
                     order by ordinal_position",
                )
                .bind(table)
                .fetch_all(pool)
                .await?
            }
        };
        Ok(rows.into_iter().map(|(n, t)| (n, kind_of(&t))).collect())
    }

    /// One page of the rows of `table` (the named columns, by `order`): at most [`PAGE`]
    /// rows from `offset`, values typed by `columns`. Stores are copied and checked page by
    /// page, so memory stays bounded whatever the store's size.
    async fn rows(
        &self,
        table: &str,
        order: &str,
        columns: &[(String, Kind)],
        offset: usize,
    ) -> Result<Vec<Vec<Value>>, StoreError> {
        let names: Vec<&str> = columns.iter().map(|(n, _)| n.as_str()).collect();
        let select = format!(
            "select {} from {table} order by {order} limit $1 offset $2",
            names.join(", ")
        );
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query(sqlx::AssertSqlSafe(select))
                .bind(PAGE as i64)
                .bind(offset as i64)
                .fetch_all(pool)
                .await?;
            rows.iter()
                .map(|r| {
                    columns
                        .iter()
                        .enumerate()
                        .map(|(i, (_, kind))| {
                            Ok(match kind {
                                Kind::Int => Value::Int(r.try_get(i)?),
                                Kind::Real => Value::Real(r.try_get(i)?),
                                Kind::Text => Value::Text(r.try_get(i)?),
                                Kind::Blob => Value::Blob(r.try_get(i)?),
                            })
                        })
                        .collect::<Result<Vec<_>, StoreError>>()
                })
                .collect()
        })
    }

    async fn check(
        &self,
        table: &str,
        order: &str,
        columns: &[(String, Kind)],
    ) -> Result<TableCheck, StoreError> {
        let mut hash = Sha256::new();
        let mut count = 0;
        loop {
            let rows = self.rows(table, order, columns, count).await?;
            if rows.is_empty() {
                break;
            }
            for row in &rows {
                for value in row {
                    value.digest(&mut hash);
                }
            }
            count += rows.len();
        }
        Ok(TableCheck {
            table: table.to_string(),
            rows: count as u64,
            sha256: hex::encode(hash.finalize()),
        })
    }

    /// Rows in installations, flights and imports (a target must have none).
    async fn content_rows(&self) -> Result<i64, StoreError> {
        on_backend!(self, |pool, sql| Ok(sqlx::query_scalar(
            "select (select count(*) from installations) + (select count(*) from flights)
                  + (select count(*) from calibration_imports)"
        )
        .fetch_one(pool)
        .await?))
    }

    /// Copies every row of `source` into this store, which must be empty, in one transaction,
    /// then verifies each table (and the rebuilt `current_day_records`) by row count and
    /// SHA-256 on both sides. Nothing is written where the copy fails.
    pub async fn copy_from(&self, source: &Store) -> Result<TransferReport, TransferError> {
        let present = self.content_rows().await?;
        if present > 0 {
            return Err(TransferError::TargetNotEmpty(present));
        }
        let postgres = matches!(self.backend, Backend::Postgres(_));
        on_backend!(self, |pool, sql| {
            use super::dialect::WritePool;
            let mut tx = pool.begin_write().await?;
            for (table, order) in TABLES {
                let columns = source.columns(table).await?;
                let names: Vec<&str> = columns.iter().map(|(n, _)| n.as_str()).collect();
                // Self-references go in after every row is there.
                let deferred = (*table == "installations")
                    .then(|| names.iter().position(|n| *n == "supersedes"))
                    .flatten();
                let mut supersessions = Vec::new();
                // Bound parameters per statement stay under SQLite's 32766.
                let per_statement = (30_000 / names.len().max(1)).max(1);
                let mut copied = 0;
                loop {
                    let rows = source.rows(table, order, &columns, copied).await?;
                    if rows.is_empty() {
                        break;
                    }
                    copied += rows.len();
                    if let Some(column) = deferred {
                        for row in &rows {
                            if let (Value::Text(Some(name)), Value::Text(Some(previous))) =
                                (&row[0], &row[column])
                            {
                                supersessions.push((name.clone(), previous.clone()));
                            }
                        }
                    }
                    for chunk in rows.chunks(per_statement) {
                        let mut insert = sqlx::QueryBuilder::new(format!(
                            "insert into {table} ({}) ",
                            names.join(", ")
                        ));
                        insert.push_values(chunk, |mut b, row| {
                            for (i, value) in row.iter().enumerate() {
                                if Some(i) == deferred {
                                    b.push_bind(None::<String>);
                                    continue;
                                }
                                match value {
                                    Value::Int(v) => b.push_bind(*v),
                                    Value::Real(v) => b.push_bind(*v),
                                    Value::Text(v) => b.push_bind(v.clone()),
                                    Value::Blob(v) => b.push_bind(v.clone()),
                                };
                            }
                        });
                        insert.build().execute(&mut *tx).await?;
                    }
                }
                for (name, previous) in &supersessions {
                    sqlx::query("update installations set supersedes = $1 where name = $2")
                        .bind(previous)
                        .bind(name)
                        .execute(&mut *tx)
                        .await?;
                }
                // Identity columns continue after the copied ids.
                if postgres && names.first() == Some(&"id") {
                    sqlx::query(sqlx::AssertSqlSafe(format!(
                        "select setval(pg_get_serial_sequence('{table}', 'id'), max(id))
                         from {table} having max(id) is not null"
                    )))
                    .execute(&mut *tx)
                    .await?;
                }
            }
            tx.commit().await?;
            Ok::<(), TransferError>(())
        })?;
        let mut tables = Vec::new();
        for (table, order) in TABLES.iter().chain(DERIVED) {
            let columns = source.columns(table).await?;
            let expected = source.check(table, order, &columns).await?;
            let found = self.check(table, order, &columns).await?;
            if expected != found {
                return Err(TransferError::Mismatch {
                    table: table.to_string(),
                    source_rows: expected.rows,
                    source_sha256: expected.sha256,
                    target_rows: found.rows,
                    target_sha256: found.sha256,
                });
            }
            tables.push(found);
        }
        Ok(TransferReport { tables })
    }
}
