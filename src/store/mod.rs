//! Persistence behind one interface, [`Store`]: installations, flights, jobs, results.
//!
//! The backend is an enum: SQLite (the embedded default) or PostgreSQL (issue 13: several
//! instances on one database). A method's body is written once and compiled for each pool by
//! [`dialect::on_backend!`]; the little SQL that differs is in [`dialect`]. SQL is checked at run
//! time (`sqlx::query`) to keep builds offline; each query is exercised by the tests on a real
//! SQLite file and, where `POSTGRES_TEST_URL` names a server, on PostgreSQL.
//!
//! SQLite runs in WAL mode with `synchronous=FULL` (an acknowledged write survives power
//! loss), foreign keys on and a busy timeout; writes run in `BEGIN IMMEDIATE` transactions,
//! which take the write lock up front instead of failing on upgrade.
//!
//! The database file is watched as an operator would (issue 11): its identity (device and
//! inode) is recorded at start-up and checked by the readiness probe and before an ingest is
//! acknowledged, so a deleted or replaced file answers 503 instead of swallowing flights; a
//! marker beside it ([`identity`]) keeps a restart from silently creating an empty database.
//!
//! PostgreSQL: migrations `migrations/postgres/`, applied under sqlx's advisory lock (two
//! instances starting together do not race); write transactions serialised by an advisory
//! lock ([`dialect::WritePool`]); jobs claimed with `FOR UPDATE SKIP LOCKED` under a lease.

mod day_records;
pub(crate) mod dialect;
pub mod faults;
pub(crate) mod flights;
pub mod identity;
mod installations;
pub mod job_list;
mod jobs;
pub(crate) mod results;
pub mod sources;
pub mod stability;
pub mod transfer;
pub mod webhooks;
pub mod withdrawals;

use std::path::PathBuf;
use std::str::FromStr;
use std::sync::Arc;
use std::time::Duration;

use sqlx::postgres::{PgConnectOptions, PgDatabaseError, PgPoolOptions};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{PgPool, SqlitePool};

use dialect::{StoreRow, WritePool, on_backend};

pub use day_records::{DAY_RECORD_FORMAT, StoredDayRecord, encode_day_record};
pub use flights::{FlightSummary, IngestOutcome, NewFlight, StoredFlight, Supersession};
pub use installations::{Installation, InstallationSettings, PriorSettings, SettingsRevision};
pub use jobs::{ClaimedJob, JOB_LEASE, JobId, JobState, JobView, QueueCounts};
pub use results::{ResultColumns, ResultSummary};

/// The SQLite migrations, `migrations/sqlite/`, compiled in.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/sqlite");

/// The PostgreSQL migrations, `migrations/postgres/`, compiled in: the same schema, one set
/// per backend because their DDL differs (identity columns, trigger functions).
pub static PG_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/postgres");

/// Why the store failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database: {0}")]
    Database(#[from] sqlx::Error),
    #[error("migrations: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// A stored JSON column no longer decodes (a bug or a hand-edited row).
    #[error("stored {what} does not decode: {message}")]
    Corrupt { what: &'static str, message: String },
    /// A row that a foreign key or a state check needed is missing.
    #[error("{0}")]
    Constraint(String),
    /// The database cannot be used now but may be later (its file was deleted or replaced
    /// under the running service).
    #[error("{0}")]
    Unavailable(String),
    /// Start-up refused: the configuration says the database must exist, or it is not the
    /// one this data directory belongs to.
    #[error("{0}")]
    Refused(String),
}

impl StoreError {
    /// Whether trying again later can help: a busy or locked database, a full disk, a
    /// read-only or vanished file, I/O, an exhausted pool. These are the machine's faults,
    /// not the job's or the client's: ingest answers 503 and jobs wait without using up
    /// attempts. Constraint violations and corrupt rows stay what they are.
    pub fn is_retryable(&self) -> bool {
        match self {
            Self::Database(e) => match e {
                sqlx::Error::Io(_) | sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed => true,
                sqlx::Error::Database(db) => {
                    if let Some(pg) = db.try_downcast_ref::<PgDatabaseError>() {
                        return pg_retryable(pg.code());
                    }
                    // SQLITE_BUSY (5), SQLITE_LOCKED (6), SQLITE_READONLY (8), SQLITE_IOERR
                    // (10), SQLITE_FULL (13), SQLITE_CANTOPEN (14), and their extended codes.
                    let code = db.code().and_then(|c| c.parse::<i32>().ok()).unwrap_or(0);
                    matches!(code & 0xff, 5 | 6 | 8 | 10 | 13 | 14)
                }
                _ => false,
            },
            Self::Unavailable(_) => true,
            _ => false,
        }
    }

    pub(crate) fn corrupt(what: &'static str, e: impl std::fmt::Display) -> Self {
        Self::Corrupt {
            what,
            message: e.to_string(),
        }
    }
}

/// Whether a PostgreSQL error (SQLSTATE) is the server's or the network's passing fault:
/// serialisation failures and deadlocks (class 40), connection loss (08), insufficient
/// resources such as a full disk (53), operator intervention such as a shutdown or a failover
/// (57), a lock not available (55P03), a read-only standby (25006).
fn pg_retryable(sqlstate: &str) -> bool {
    matches!(sqlstate.get(..2), Some("40" | "08" | "53" | "57"))
        || matches!(sqlstate, "55P03" | "25006")
}

#[derive(Debug, Clone)]
pub(crate) enum Backend {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

/// The one handle to persistence, cheap to clone (a pool inside).
#[derive(Debug, Clone)]
pub struct Store {
    backend: Backend,
    /// The database file as opened (`None` in memory).
    file: Option<Arc<identity::FileIdentity>>,
    faults: Arc<faults::FaultInjector>,
    /// This process's name on the job leases it holds (`host:pid:random`), unique per start.
    instance: Arc<str>,
    /// How long a claimed job stays this process's without a renewal.
    lease: Duration,
    /// PostgreSQL: the database's identity (`service_identity.uuid`) as opened. A database
    /// replaced under the running instance (a restore, a failover to the wrong server) no
    /// longer has it: readiness fails and ingest is not acknowledged, as with a replaced
    /// SQLite file.
    identity: Option<Arc<str>>,
}

/// A name for this process's leases: host and pid for the operator reading `jobs`, a random
/// part so that a restarted process with the same pid is another owner.
fn instance_name() -> Arc<str> {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_string())
        .unwrap_or_else(|_| "localhost".into());
    let random = uuid::Uuid::new_v4().simple().to_string();
    format!("{host}:{}:{}", std::process::id(), &random[..8]).into()
}

/// Held while this instance does work that must not run on two instances at once (the
/// forecast refresh of one installation): on PostgreSQL a transaction-scoped advisory lock,
/// released when the guard drops (the transaction rolls back), a crash included; on SQLite,
/// one process per database, nothing.
#[derive(Debug)]
pub struct Exclusive {
    _lock: Option<sqlx::Transaction<'static, sqlx::Postgres>>,
}

/// How [`Store::open`] treats a missing database file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OpenOptions {
    /// `Some(true)`: create it; `Some(false)`: refuse; `None`: create it only on the first
    /// start of a fresh install, i.e. while the data directory holds no identity marker.
    pub create_if_missing: Option<bool>,
}

/// Three nullable REAL columns as one triple: `None` unless all three are set.
fn triple(r: &impl StoreRow, names: [&str; 3]) -> Result<Option<[f64; 3]>, StoreError> {
    use dialect::Column;
    let [a, b, c] = names.map(|n| Column::<Option<f64>>::col(r, n));
    Ok(match (a?, b?, c?) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    })
}

/// The database's identity (migration 0004), read at start-up and checked against later.
const IDENTITY: &str = "select uuid from service_identity where id = 1";

/// Whether `url` names a PostgreSQL server (`postgres://` or `postgresql://`).
pub fn is_postgres_url(url: &str) -> bool {
    url.starts_with("postgres://") || url.starts_with("postgresql://")
}

impl Store {
    /// Opens (creating if missing) the database at `url` and applies pending migrations.
    pub async fn connect(url: &str) -> Result<Self, StoreError> {
        Self::open(
            url,
            OpenOptions {
                create_if_missing: Some(true),
            },
        )
        .await
    }

    /// Opens the database at `url` as `options` allow, applies pending migrations, checks it
    /// against the data directory's identity marker (writing the marker on first start) and
    /// records the file's identity for [`Store::check_file`].
    pub async fn open(url: &str, options: OpenOptions) -> Result<Self, StoreError> {
        if is_postgres_url(url) {
            return Self::connect_postgres(url).await;
        }
        let parsed = SqliteConnectOptions::from_str(url)?;
        let in_memory = url.contains(":memory:") || url.contains("mode=memory");
        let path: Option<PathBuf> = (!in_memory).then(|| parsed.get_filename().to_path_buf());
        let marker = path.as_deref().map(identity::Marker::beside);
        let replace_marker = match (&path, &marker) {
            (Some(path), Some(marker)) => {
                identity::may_open(path, marker, options.create_if_missing)?
            }
            _ => false,
        };
        let store = Self::connect_pool(parsed, in_memory).await?;
        if let (Some(path), Some(marker)) = (path, marker) {
            let uuid = store.identity().await?;
            marker.check_or_write(&uuid, replace_marker)?;
            let file = identity::FileIdentity::of(&path)
                .map_err(|e| StoreError::Unavailable(format!("{}: {e}", path.display())))?;
            return Ok(Self {
                file: Some(Arc::new(file)),
                ..store
            });
        }
        Ok(store)
    }

    async fn connect_pool(
        options: SqliteConnectOptions,
        in_memory: bool,
    ) -> Result<Self, StoreError> {
        let options = options
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10))
            // 16 MiB of page cache per connection (SQLite's default is 2 MB): a ten-year
            // installation's day records alone are about 2 MB, and a report read that misses
            // the cache pays a pread per page. Grown only as pages are used.
            .pragma("cache_size", "-16384");
        // An in-memory database exists once per connection: keep it to one.
        let max = if in_memory { 1 } else { 8 };
        let pool = SqlitePoolOptions::new()
            .max_connections(max)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(options)
            .await?;
        MIGRATOR.run(&pool).await?;
        Ok(Self {
            backend: Backend::Sqlite(pool),
            file: None,
            faults: Arc::default(),
            instance: instance_name(),
            lease: JOB_LEASE,
            identity: None,
        })
    }

    /// A pool on the PostgreSQL server at `url`, its migrations applied under sqlx's advisory
    /// lock (instances starting together apply them once). The database must exist: it is
    /// the operator's, with its own backups and roles; `create_if_missing` does not apply.
    async fn connect_postgres(url: &str) -> Result<Self, StoreError> {
        Self::connect_postgres_with(PgConnectOptions::from_str(url)?).await
    }

    async fn connect_postgres_with(options: PgConnectOptions) -> Result<Self, StoreError> {
        let options = options.application_name("dgcal");
        let pool = PgPoolOptions::new()
            .max_connections(16)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(options)
            .await?;
        PG_MIGRATOR.run(&pool).await?;
        let store = Self {
            backend: Backend::Postgres(pool),
            file: None,
            faults: Arc::default(),
            instance: instance_name(),
            lease: JOB_LEASE,
            identity: None,
        };
        let identity = store.identity().await?;
        Ok(Self {
            identity: Some(identity.into()),
            ..store
        })
    }

    /// The store with job leases of `lease` (default [`JOB_LEASE`]), renewed every third.
    pub fn with_job_lease(mut self, lease: Duration) -> Self {
        self.lease = lease;
        self
    }

    /// How often the worker pool renews its leases: a third of the lease, so that two missed
    /// renewals still keep the job.
    pub fn lease_renewal(&self) -> Duration {
        self.lease / 3
    }

    /// This process's name on the job leases it holds.
    pub fn instance(&self) -> &str {
        &self.instance
    }

    /// Wakes `waker` whenever any instance queues a job, until `cancel` fires: PostgreSQL's
    /// LISTEN/NOTIFY, so that idle workers start at once instead of at their next poll. On
    /// SQLite (one process: ingest wakes its own workers) it returns at once. A lost
    /// connection is re-established by the listener; polling covers the gap.
    pub async fn forward_job_notifications(
        self,
        waker: Arc<tokio::sync::Notify>,
        cancel: tokio_util::sync::CancellationToken,
    ) {
        let Backend::Postgres(pool) = &self.backend else {
            return;
        };
        loop {
            let listening = async {
                let mut listener = sqlx::postgres::PgListener::connect_with(pool).await?;
                listener.listen("dgcal_jobs").await?;
                loop {
                    listener.recv().await?;
                    waker.notify_one();
                }
                #[allow(unreachable_code)]
                Ok::<(), sqlx::Error>(())
            };
            tokio::select! {
                () = cancel.cancelled() => return,
                result = listening => {
                    if let Err(e) = result {
                        tracing::warn!(error = %e, "job notifications lost; polling until they are back");
                    }
                }
            }
            tokio::select! {
                () = cancel.cancelled() => return,
                () = tokio::time::sleep(Duration::from_secs(1)) => {}
            }
        }
    }

    /// Runs statements as written (`;`-separated, no parameters), on either backend (tests
    /// that tamper with rows). Returns the rows they changed.
    #[doc(hidden)]
    pub async fn execute_raw(&self, statements: &str) -> Result<u64, StoreError> {
        on_backend!(self, |pool, sql| Ok(sqlx::raw_sql(sqlx::AssertSqlSafe(
            statements.to_string()
        ))
        .execute(pool)
        .await?
        .rows_affected()))
    }

    /// Waits until no other instance holds `key`, then holds it until the guard drops.
    pub async fn exclusive(&self, key: &str) -> Result<Exclusive, StoreError> {
        match &self.backend {
            Backend::Sqlite(_) => Ok(Exclusive { _lock: None }),
            Backend::Postgres(pool) => {
                let mut tx = pool.begin().await?;
                sqlx::query("select pg_advisory_xact_lock(hashtextextended($1, 0))")
                    .bind(format!("dgcal/{key}"))
                    .execute(&mut *tx)
                    .await?;
                Ok(Exclusive { _lock: Some(tx) })
            }
        }
    }

    /// The backend's name, for logs and metrics: `sqlite` or `postgres`.
    pub fn backend_name(&self) -> &'static str {
        match self.backend {
            Backend::Sqlite(_) => "sqlite",
            Backend::Postgres(_) => "postgres",
        }
    }

    /// The database's own identity (migration 0004).
    pub async fn identity(&self) -> Result<String, StoreError> {
        on_backend!(self, |pool, sql| Ok(sqlx::query_scalar(IDENTITY)
            .fetch_one(pool)
            .await?))
    }

    /// Fails where `found` (the `service_identity.uuid` read now) is not the identity of the
    /// PostgreSQL database opened at start-up.
    pub(crate) fn check_identity(&self, found: &str) -> Result<(), StoreError> {
        match &self.identity {
            Some(opened) if **opened != *found => Err(StoreError::Unavailable(format!(
                "the database is not the one this instance opened (service identity {found}, \
                 opened {opened}): replaced or restored under the running service"
            ))),
            _ => Ok(()),
        }
    }

    /// Fails while the database file is not the one opened at start-up (deleted, moved or
    /// replaced): writes would go to an unlinked inode and be lost at the next restart.
    pub fn check_file(&self) -> Result<(), StoreError> {
        match &self.file {
            Some(file) => file.check(),
            None => Ok(()),
        }
    }

    /// The fault injector of the storage-fault tests (disarmed unless a test arms it).
    #[doc(hidden)]
    pub fn faults(&self) -> &faults::FaultInjector {
        &self.faults
    }

    /// The SQLite pool, where the store is on SQLite (tests that poke at rows).
    pub fn sqlite(&self) -> Option<&SqlitePool> {
        match &self.backend {
            Backend::Sqlite(pool) => Some(pool),
            Backend::Postgres(_) => None,
        }
    }

    /// The PostgreSQL pool, where the store is on PostgreSQL.
    pub fn postgres(&self) -> Option<&PgPool> {
        match &self.backend {
            Backend::Postgres(pool) => Some(pool),
            Backend::Sqlite(_) => None,
        }
    }

    /// Readiness: the database file is the one opened, every embedded migration is applied
    /// and one tiny write commits (a full disk or a read-only file fails it).
    pub async fn ready(&self) -> Result<(), StoreError> {
        self.check_file()?;
        let migrator = match self.backend {
            Backend::Sqlite(_) => &MIGRATOR,
            Backend::Postgres(_) => &PG_MIGRATOR,
        };
        on_backend!(self, |pool, sql| {
            let applied: Vec<i64> =
                sqlx::query_scalar("select version from _sqlx_migrations where success")
                    .fetch_all(pool)
                    .await?;
            for m in migrator.iter() {
                if !applied.contains(&m.version) {
                    return Err(StoreError::Constraint(format!(
                        "migration {} not applied",
                        m.version
                    )));
                }
            }
            self.faults.check(faults::FaultPoint::Probe)?;
            let mut tx = pool.begin_write().await?;
            if self.identity.is_some() {
                let found: String = sqlx::query_scalar(IDENTITY).fetch_one(&mut *tx).await?;
                self.check_identity(&found)?;
            }
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "update write_probe set at = {} where id = 1",
                sql.now
            )))
            .execute(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(())
        })
    }

    /// Closes the pool, waiting for connections in use.
    pub async fn close(&self) {
        on_backend!(self, |pool, sql| pool.close().await)
    }
}

#[cfg(test)]
pub(crate) mod testing {
    use std::str::FromStr;
    use std::sync::atomic::{AtomicU64, Ordering};

    use sqlx::postgres::PgConnectOptions;

    use super::Store;

    /// A store on a fresh SQLite file that lives as long as the returned directory, or, where
    /// `POSTGRES_TEST_URL` names a PostgreSQL server (`.ci/run` starts one), on a fresh
    /// database there: the store and queue suites run on both backends.
    pub async fn temp_store() -> (Store, tempfile::TempDir) {
        let dir = tempfile::tempdir().unwrap();
        if let Some(server) = postgres_server() {
            return (temp_postgres(&server).await, dir);
        }
        let url = format!("sqlite://{}", dir.path().join("test.sqlite3").display());
        (Store::connect(&url).await.unwrap(), dir)
    }

    /// Two handles on one fresh database, as two instances (or two processes) have: each
    /// with its own lease owner.
    pub async fn temp_store_pair() -> (Store, Store, tempfile::TempDir) {
        let dir = tempfile::tempdir().unwrap();
        if let Some(server) = postgres_server() {
            let first = temp_postgres(&server).await;
            let name: String = sqlx::query_scalar("select current_database()")
                .fetch_one(first.postgres().unwrap())
                .await
                .unwrap();
            let options = PgConnectOptions::from_str(&server).unwrap().database(&name);
            let second = Store::connect_postgres_with(options).await.unwrap();
            return (first, second, dir);
        }
        let url = format!("sqlite://{}", dir.path().join("test.sqlite3").display());
        let first = Store::connect(&url).await.unwrap();
        let second = Store::connect(&url).await.unwrap();
        (first, second, dir)
    }

    /// The test PostgreSQL server's URL, where one is configured.
    pub fn postgres_server() -> Option<String> {
        std::env::var("POSTGRES_TEST_URL")
            .ok()
            .filter(|u| !u.is_empty())
    }

    /// A store on a new, empty database of the PostgreSQL server at `server` (the server's
    /// throw-away cluster keeps it; names are unique per process and call).
    pub async fn temp_postgres(server: &str) -> Store {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .subsec_nanos();
        let name = format!(
            "dgcal_test_{}_{}_{nanos}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        );
        let admin = sqlx::PgPool::connect(server).await.unwrap();
        sqlx::query(sqlx::AssertSqlSafe(format!("create database {name}")))
            .execute(&admin)
            .await
            .unwrap();
        admin.close().await;
        let options = PgConnectOptions::from_str(server).unwrap().database(&name);
        Store::connect_postgres_with(options).await.unwrap()
    }
}

#[cfg(test)]
mod tests {
    use super::testing::temp_store;

    #[tokio::test]
    async fn connect_applies_migrations_and_sets_the_durability_pragmas() {
        let (store, _dir) = temp_store().await;
        store.ready().await.unwrap();
        let Some(pool) = store.sqlite() else {
            assert_eq!(store.backend_name(), "postgres");
            return;
        };
        let mode: String = sqlx::query_scalar("pragma journal_mode")
            .fetch_one(pool)
            .await
            .unwrap();
        assert_eq!(mode, "wal");
        let sync: i64 = sqlx::query_scalar("pragma synchronous")
            .fetch_one(pool)
            .await
            .unwrap();
        assert_eq!(sync, 2, "synchronous=FULL");
        let fk: i64 = sqlx::query_scalar("pragma foreign_keys")
            .fetch_one(pool)
            .await
            .unwrap();
        assert_eq!(fk, 1);
    }

    #[tokio::test]
    async fn reopening_the_same_file_keeps_the_data() {
        let dir = tempfile::tempdir().unwrap();
        let url = format!("sqlite://{}", dir.path().join("re.sqlite3").display());
        let store = super::Store::connect(&url).await.unwrap();
        store
            .put_installation("a", &Default::default())
            .await
            .unwrap();
        store.close().await;
        let store = super::Store::connect(&url).await.unwrap();
        assert!(store.get_installation("a").await.unwrap().is_some());
    }
}
