//! Persistence behind one interface, [`Store`]: installations, flights, jobs, results.
//!
//! The backend is an enum so that a PostgreSQL pool can follow without touching the handlers
//! or the queue: every method opens with `let Backend::Sqlite(pool) = &self.backend;`, which
//! turns into a non-exhaustive-pattern error at each place a second backend must be served.
//! SQL is checked at run time (`sqlx::query`) to keep builds offline; each query is exercised
//! by the tests below on a real SQLite file.
//!
//! SQLite runs in WAL mode with `synchronous=FULL` (an acknowledged write survives power
//! loss), foreign keys on and a busy timeout; writes run in `BEGIN IMMEDIATE` transactions,
//! which take the write lock up front instead of failing on upgrade.
//!
//! The database file is watched as an operator would (issue 11): its identity (device and
//! inode) is recorded at start-up and checked by the readiness probe and before an ingest is
//! acknowledged, so a deleted or replaced file answers 503 instead of swallowing flights; a
//! marker beside it ([`identity`]) keeps a restart from silently creating an empty database.

mod day_records;
pub mod faults;
pub(crate) mod flights;
pub mod identity;
mod installations;
pub mod job_list;
mod jobs;
pub(crate) mod results;
pub mod sources;
pub mod stability;
pub mod webhooks;
pub mod withdrawals;

use std::path::PathBuf;
use std::str::FromStr;
use std::sync::Arc;
use std::time::Duration;

use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

pub use day_records::{DAY_RECORD_FORMAT, StoredDayRecord, encode_day_record};
pub use flights::{FlightSummary, IngestOutcome, NewFlight, StoredFlight, Supersession};
pub use installations::{Installation, InstallationSettings, PriorSettings, SettingsRevision};
pub use jobs::{ClaimedJob, JobId, JobState, JobView, QueueCounts};
pub use results::{ResultColumns, ResultSummary};

/// The migrations in `migrations/`, compiled in.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations");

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

    fn corrupt(what: &'static str, e: impl std::fmt::Display) -> Self {
        Self::Corrupt {
            what,
            message: e.to_string(),
        }
    }
}

#[derive(Debug, Clone)]
enum Backend {
    Sqlite(SqlitePool),
}

/// The one handle to persistence, cheap to clone (a pool inside).
#[derive(Debug, Clone)]
pub struct Store {
    backend: Backend,
    /// The database file as opened (`None` in memory).
    file: Option<Arc<identity::FileIdentity>>,
    faults: Arc<faults::FaultInjector>,
}

/// How [`Store::open`] treats a missing database file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OpenOptions {
    /// `Some(true)`: create it; `Some(false)`: refuse; `None`: create it only on the first
    /// start of a fresh install, i.e. while the data directory holds no identity marker.
    pub create_if_missing: Option<bool>,
}

/// Three nullable REAL columns as one triple: `None` unless all three are set.
fn triple(r: &sqlx::sqlite::SqliteRow, names: [&str; 3]) -> Result<Option<[f64; 3]>, StoreError> {
    use sqlx::Row;
    let [a, b, c] = names.map(|n| r.try_get::<Option<f64>, _>(n));
    Ok(match (a?, b?, c?) {
        (Some(a), Some(b), Some(c)) => Some([a, b, c]),
        _ => None,
    })
}

/// The statement that opens every write transaction.
const BEGIN_WRITE: &str = "BEGIN IMMEDIATE";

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
            .busy_timeout(Duration::from_secs(10));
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
        })
    }

    /// The database's own identity (migration 0004).
    async fn identity(&self) -> Result<String, StoreError> {
        let Backend::Sqlite(pool) = &self.backend;
        Ok(
            sqlx::query_scalar("select uuid from service_identity where id = 1")
                .fetch_one(pool)
                .await?,
        )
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

    /// The SQLite pool, for modules that add their own queries (`store/stability.rs`).
    pub fn sqlite(&self) -> Option<&SqlitePool> {
        let Backend::Sqlite(pool) = &self.backend;
        Some(pool)
    }

    /// Readiness: the database file is the one opened, every embedded migration is applied
    /// and one tiny write commits (a full disk or a read-only file fails it).
    pub async fn ready(&self) -> Result<(), StoreError> {
        let Backend::Sqlite(pool) = &self.backend;
        self.check_file()?;
        let applied: Vec<i64> =
            sqlx::query_scalar("select version from _sqlx_migrations where success = 1")
                .fetch_all(pool)
                .await?;
        for m in MIGRATOR.iter() {
            if !applied.contains(&m.version) {
                return Err(StoreError::Constraint(format!(
                    "migration {} not applied",
                    m.version
                )));
            }
        }
        self.faults.check(faults::FaultPoint::Probe)?;
        let mut tx = pool.begin_with(BEGIN_WRITE).await?;
        sqlx::query(
            "update write_probe set at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') where id = 1",
        )
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    /// Closes the pool, waiting for connections in use.
    pub async fn close(&self) {
        let Backend::Sqlite(pool) = &self.backend;
        pool.close().await;
    }
}

#[cfg(test)]
pub(crate) mod testing {
    use super::Store;

    /// A store on a fresh SQLite file that lives as long as the returned directory.
    pub async fn temp_store() -> (Store, tempfile::TempDir) {
        let dir = tempfile::tempdir().unwrap();
        let url = format!("sqlite://{}", dir.path().join("test.sqlite3").display());
        (Store::connect(&url).await.unwrap(), dir)
    }
}

#[cfg(test)]
mod tests {
    use super::testing::temp_store;

    #[tokio::test]
    async fn connect_applies_migrations_and_sets_the_durability_pragmas() {
        let (store, _dir) = temp_store().await;
        store.ready().await.unwrap();
        let pool = store.sqlite().unwrap();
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
