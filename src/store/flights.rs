//! Flights: the document as posted and the job that adjusts it, stored in one transaction.

use chrono::NaiveDate;
use serde::Serialize;
use sqlx::Row;

use super::dialect::{WritePool, on_backend};
use super::jobs::JobId;
use super::{Store, StoreError};
use crate::flight::AdjustmentDocument;

/// A validated flight ready to store.
#[derive(Debug, Clone)]
pub struct NewFlight<'a> {
    pub installation: &'a str,
    pub flight_id: &'a str,
    pub day: NaiveDate,
    pub angle_unit: &'a str,
    /// The body exactly as received.
    pub document: &'a [u8],
    /// Lower-case hex SHA-256 of `document`.
    pub sha256: &'a str,
}

/// What an ingest (or a rerun request) came to.
#[derive(Debug, Clone, PartialEq)]
pub enum IngestOutcome {
    /// Stored and queued now.
    Queued(JobId),
    /// The same document was posted before: its latest job.
    Repeat(JobId),
    /// The flight_id exists with another document (its digest).
    Conflict { existing_sha256: String },
    /// The queue holds `queued` jobs already, at or past its bound.
    QueueFull { queued: i64 },
    /// Rerun of a flight that does not exist.
    UnknownFlight,
    /// The document supersedes a flight the installation does not have.
    UnknownSuperseded,
    /// The document supersedes a flight that is withdrawn already (by `superseded_by`, where
    /// another correction replaced it).
    SupersededWithdrawn { superseded_by: Option<String> },
}

/// A corrected document's `supersedes`: the earlier flight it replaces, and who posted it.
#[derive(Debug, Clone, Copy)]
pub struct Supersession<'a> {
    pub flight_id: &'a str,
    pub actor: &'a str,
}

/// One row of a flight listing, with its latest job.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct FlightSummary {
    pub flight_id: String,
    pub day: String,
    pub angle_unit: String,
    pub sha256: String,
    pub received_at: String,
    pub latest_job: Option<i64>,
    pub latest_state: Option<String>,
    /// Jobs that ran or will run on it (ingest plus reruns).
    pub jobs: i64,
}

/// A flight's stored document, for a worker.
#[derive(Debug, Clone)]
pub struct StoredFlight {
    pub row_id: i64,
    pub installation: String,
    pub flight_id: String,
    pub document: Vec<u8>,
}

/// The jobs waiting in the queue, read in the caller's transaction `$conn`.
macro_rules! queued_count {
    ($conn:expr) => {
        sqlx::query_scalar::<_, i64>("select count(*) from jobs where state = 'queued'")
            .fetch_one(&mut *$conn)
    };
}

/// Queues a job for flight row `$flight` in the caller's transaction `$conn`; its id.
macro_rules! insert_job {
    ($conn:expr, $flight:expr, $max_attempts:expr, $options_override:expr) => {
        async {
            let id: i64 = sqlx::query_scalar(
                "insert into jobs (flight, max_attempts, options_override)
                 values ($1, $2, $3) returning id",
            )
            .bind($flight)
            .bind(i64::from($max_attempts))
            .bind($options_override)
            .fetch_one(&mut *$conn)
            .await?;
            Ok::<_, StoreError>(JobId(id))
        }
    };
}

/// A document's canonical form for idempotency: parsed, object keys sorted, numbers as
/// parsed, no insignificant white space. `None` for bytes that are not JSON.
pub fn canonical_json(bytes: &[u8]) -> Option<Vec<u8>> {
    fn write(value: &serde_json::Value, out: &mut Vec<u8>) {
        match value {
            serde_json::Value::Object(map) => {
                let mut entries: Vec<_> = map.iter().collect();
                entries.sort_by(|a, b| a.0.cmp(b.0));
                out.push(b'{');
                for (i, (key, value)) in entries.into_iter().enumerate() {
                    if i > 0 {
                        out.push(b',');
                    }
                    // Serialising a string cannot fail.
                    let _ = serde_json::to_writer(&mut *out, key);
                    out.push(b':');
                    write(value, out);
                }
                out.push(b'}');
            }
            serde_json::Value::Array(items) => {
                out.push(b'[');
                for (i, item) in items.iter().enumerate() {
                    if i > 0 {
                        out.push(b',');
                    }
                    write(item, out);
                }
                out.push(b']');
            }
            scalar => {
                let _ = serde_json::to_writer(&mut *out, scalar);
            }
        }
    }
    let value: serde_json::Value = serde_json::from_slice(bytes).ok()?;
    let mut out = Vec::with_capacity(bytes.len());
    write(&value, &mut out);
    Some(out)
}

impl Store {
    /// Stores `flight` and a queued job for it in one `BEGIN IMMEDIATE` transaction; the
    /// installation is created on first use. Idempotent on (installation, flight_id): the
    /// same document again, byte for byte or in another layout ([`canonical_json`]), is a
    /// repeat. Refused with a transient error while the database file is not the one opened.
    pub async fn ingest_flight(
        &self,
        flight: &NewFlight<'_>,
        queue_bound: u64,
        max_attempts: u32,
    ) -> Result<IngestOutcome, StoreError> {
        self.ingest_flight_with_sources(flight, &[], None, queue_bound, max_attempts)
            .await
    }

    /// [`Self::ingest_flight`] with the native files the document was converted from, stored
    /// in the same transaction (only with a new flight: a repeat keeps the first sources),
    /// and with the earlier flight the document `supersedes` withdrawn in that transaction
    /// too (`superseded_by` the new flight): both land, or neither.
    pub async fn ingest_flight_with_sources(
        &self,
        flight: &NewFlight<'_>,
        sources: &[super::sources::SourceFile],
        supersedes: Option<Supersession<'_>>,
        queue_bound: u64,
        max_attempts: u32,
    ) -> Result<IngestOutcome, StoreError> {
        on_backend!(self, |pool, sql| {
            let mut tx = pool.begin_write().await?;
            let existing = sqlx::query(
                "select f.sha256, (select max(j.id) from jobs j where j.flight = f.id) as job
             from flights f where f.installation = $1 and f.flight_id = $2",
            )
            .bind(flight.installation)
            .bind(flight.flight_id)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some(row) = existing {
                let sha: String = row.try_get("sha256")?;
                let job: i64 = row.try_get("job")?;
                if sha == flight.sha256 {
                    return Ok(IngestOutcome::Repeat(JobId(job)));
                }
                // Other bytes: the same document re-indented or with its keys reordered is still
                // a repeat. Only this rare path reads the stored document back.
                let stored: Vec<u8> = sqlx::query_scalar(
                    "select document from flights where installation = $1 and flight_id = $2",
                )
                .bind(flight.installation)
                .bind(flight.flight_id)
                .fetch_one(&mut *tx)
                .await?;
                drop(tx);
                let posted = flight.document.to_vec();
                let same = tokio::task::spawn_blocking(move || {
                    canonical_json(&stored).is_some_and(|c| Some(c) == canonical_json(&posted))
                })
                .await
                .unwrap_or(false);
                if same {
                    return Ok(IngestOutcome::Repeat(JobId(job)));
                }
                return Ok(IngestOutcome::Conflict {
                    existing_sha256: sha,
                });
            }
            let queued = queued_count!(tx).await?;
            if queued >= i64::try_from(queue_bound).unwrap_or(i64::MAX) {
                return Ok(IngestOutcome::QueueFull { queued });
            }
            sqlx::query(
                "insert into installations (name) values ($1) on conflict (name) do nothing",
            )
            .bind(flight.installation)
            .execute(&mut *tx)
            .await?;
            let row_id: i64 = sqlx::query_scalar(
                "insert into flights (installation, flight_id, day, angle_unit, document, sha256)
             values ($1, $2, $3, $4, $5, $6) returning id",
            )
            .bind(flight.installation)
            .bind(flight.flight_id)
            .bind(flight.day.to_string())
            .bind(flight.angle_unit)
            .bind(flight.document)
            .bind(flight.sha256)
            .fetch_one(&mut *tx)
            .await?;
            super::sources::insert_sources!(tx, row_id, sources).await?;
            if let Some(earlier) = supersedes {
                use super::withdrawals::{record_withdrawal, standing};
                let Some(old) = standing!(tx, flight.installation, earlier.flight_id).await? else {
                    return Ok(IngestOutcome::UnknownSuperseded);
                };
                if old.withdrawn {
                    return Ok(IngestOutcome::SupersededWithdrawn {
                        superseded_by: old.superseded_by,
                    });
                }
                let reason = format!(
                    "superseded by flight {} (a corrected document posted with supersedes)",
                    flight.flight_id
                );
                record_withdrawal!(
                    tx,
                    old.flight,
                    true,
                    &reason,
                    Some(flight.flight_id),
                    earlier.actor,
                )
                .await?;
            }
            let job = insert_job!(tx, row_id, max_attempts, None::<&str>).await?;
            if let Some(notify) = sql.notify_jobs {
                sqlx::query(notify).execute(&mut *tx).await?;
            }
            // Acknowledge only what lands in the file a restart opens (or, on PostgreSQL, in
            // the database this instance opened).
            self.check_file()?;
            if self.identity.is_some() {
                let found: String = sqlx::query_scalar(super::IDENTITY)
                    .fetch_one(&mut *tx)
                    .await?;
                self.check_identity(&found)?;
            }
            self.faults.check(super::faults::FaultPoint::Ingest)?;
            tx.commit().await?;
            Ok(IngestOutcome::Queued(job))
        })
    }

    /// Queues another adjustment of a stored flight, `options` winning over the document's
    /// own `adjustment`. Earlier results stay.
    pub async fn enqueue_rerun(
        &self,
        installation: &str,
        flight_id: &str,
        options: Option<&AdjustmentDocument>,
        queue_bound: u64,
        max_attempts: u32,
    ) -> Result<IngestOutcome, StoreError> {
        on_backend!(self, |pool, sql| {
            let options = options
                .map(serde_json::to_string)
                .transpose()
                .map_err(|e| StoreError::corrupt("rerun options", e))?;
            let mut tx = pool.begin_write().await?;
            let row_id: Option<i64> = sqlx::query_scalar(
                "select id from flights where installation = $1 and flight_id = $2",
            )
            .bind(installation)
            .bind(flight_id)
            .fetch_optional(&mut *tx)
            .await?;
            let Some(row_id) = row_id else {
                return Ok(IngestOutcome::UnknownFlight);
            };
            let queued = queued_count!(tx).await?;
            if queued >= i64::try_from(queue_bound).unwrap_or(i64::MAX) {
                return Ok(IngestOutcome::QueueFull { queued });
            }
            let job = insert_job!(tx, row_id, max_attempts, options.as_deref()).await?;
            if let Some(notify) = sql.notify_jobs {
                sqlx::query(notify).execute(&mut *tx).await?;
            }
            tx.commit().await?;
            Ok(IngestOutcome::Queued(job))
        })
    }

    /// Flights of `installation` with `from <= day <= to` (either bound optional), by day.
    pub async fn list_flights(
        &self,
        installation: &str,
        from: Option<NaiveDate>,
        to: Option<NaiveDate>,
    ) -> Result<Vec<FlightSummary>, StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query(
                "select f.flight_id, f.day, f.angle_unit, f.sha256, f.received_at,
                    j.id as latest_job, j.state as latest_state,
                    (select count(*) from jobs c where c.flight = f.id) as jobs
             from flights f
             left join jobs j on j.id = (select max(id) from jobs where flight = f.id)
             where f.installation = $1
               and ($2 is null or f.day >= $2) and ($3 is null or f.day <= $3)
             order by f.day, f.flight_id",
            )
            .bind(installation)
            .bind(from.map(|d| d.to_string()))
            .bind(to.map(|d| d.to_string()))
            .fetch_all(pool)
            .await?;
            rows.iter()
                .map(|r| {
                    Ok(FlightSummary {
                        flight_id: r.try_get("flight_id")?,
                        day: r.try_get("day")?,
                        angle_unit: r.try_get("angle_unit")?,
                        sha256: r.try_get("sha256")?,
                        received_at: r.try_get("received_at")?,
                        latest_job: r.try_get("latest_job")?,
                        latest_state: r.try_get("latest_state")?,
                        jobs: r.try_get("jobs")?,
                    })
                })
                .collect()
        })
    }

    /// The document of a stored flight, byte for byte.
    pub async fn flight_document(
        &self,
        installation: &str,
        flight_id: &str,
    ) -> Result<Option<Vec<u8>>, StoreError> {
        on_backend!(self, |pool, sql| {
            Ok(sqlx::query_scalar(
                "select document from flights where installation = $1 and flight_id = $2",
            )
            .bind(installation)
            .bind(flight_id)
            .fetch_optional(pool)
            .await?)
        })
    }

    /// Total flights stored (all installations).
    pub async fn count_flights(&self) -> Result<i64, StoreError> {
        on_backend!(self, |pool, sql| {
            Ok(sqlx::query_scalar("select count(*) from flights")
                .fetch_one(pool)
                .await?)
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::store::testing::temp_store;

    pub fn new_flight<'a>(
        flight_id: &'a str,
        day: &str,
        document: &'a [u8],
        sha: &'a str,
    ) -> NewFlight<'a> {
        NewFlight {
            installation: "top30",
            flight_id,
            day: day.parse().unwrap(),
            angle_unit: "gon",
            document,
            sha256: sha,
        }
    }

    #[tokio::test]
    async fn ingest_is_idempotent_and_detects_conflicts() {
        let (store, _dir) = temp_store().await;
        let a = store
            .ingest_flight(&new_flight("f1", "2001-01-29", b"{}", "aa"), 10, 3)
            .await
            .unwrap();
        let IngestOutcome::Queued(job) = a else {
            panic!("{a:?}")
        };
        let again = store
            .ingest_flight(&new_flight("f1", "2001-01-29", b"{}", "aa"), 10, 3)
            .await
            .unwrap();
        assert_eq!(again, IngestOutcome::Repeat(job));
        // Re-indented: still the same document.
        let spaced = store
            .ingest_flight(&new_flight("f1", "2001-01-29", b" {\n }", "cc"), 10, 3)
            .await
            .unwrap();
        assert_eq!(spaced, IngestOutcome::Repeat(job));
        let other = store
            .ingest_flight(&new_flight("f1", "2001-01-29", b"{\"a\": 1}", "bb"), 10, 3)
            .await
            .unwrap();
        assert_eq!(
            other,
            IngestOutcome::Conflict {
                existing_sha256: "aa".into()
            }
        );
        assert_eq!(store.count_flights().await.unwrap(), 1);
        assert_eq!(
            store
                .flight_document("top30", "f1")
                .await
                .unwrap()
                .as_deref(),
            Some(&b"{}"[..])
        );
        assert!(
            store
                .flight_document("top30", "f2")
                .await
                .unwrap()
                .is_none()
        );
        assert_eq!(store.queue_counts().await.unwrap().queued, 1);
        // Created on first use.
        assert_eq!(
            store
                .get_installation("top30")
                .await
                .unwrap()
                .unwrap()
                .flights,
            1
        );
    }

    #[test]
    fn the_canonical_form_ignores_layout_and_key_order_only() {
        let a = canonical_json(br#"{"b": [1, 2.50, {"y": null, "x": "s"}], "a": true}"#);
        let b = canonical_json(b"{\"a\":true,\n  \"b\":[1,2.5,{\"x\":\"s\",\"y\":null}]}");
        assert_eq!(a, b);
        assert_eq!(
            a.as_deref(),
            Some(&br#"{"a":true,"b":[1,2.5,{"x":"s","y":null}]}"#[..])
        );
        // Values, array order and number kinds matter.
        assert_ne!(canonical_json(b"[1, 2]"), canonical_json(b"[2, 1]"));
        assert_ne!(
            canonical_json(b"{\"a\": 1}"),
            canonical_json(b"{\"a\": 1.0}")
        );
        assert_ne!(
            canonical_json(b"{\"a\": \"1\"}"),
            canonical_json(b"{\"a\": 1}")
        );
        assert_eq!(canonical_json(b"{"), None);
    }

    #[tokio::test]
    async fn an_ingest_into_a_deleted_database_is_refused_and_not_acknowledged() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db.sqlite3");
        let store = Store::connect(&format!("sqlite://{}", path.display()))
            .await
            .unwrap();
        std::fs::remove_file(&path).unwrap();
        let e = store
            .ingest_flight(&new_flight("f1", "2001-01-29", b"{}", "aa"), 10, 3)
            .await
            .unwrap_err();
        assert!(e.is_retryable() && e.to_string().contains("deleted"), "{e}");
        // Nothing landed: the handle's connection sees no flight, and a connection the pool
        // opens afresh finds a new, empty file (no tables).
        match store.count_flights().await {
            Ok(n) => assert_eq!(n, 0, "rolled back"),
            Err(e) => assert!(e.to_string().contains("no such table"), "{e}"),
        }
        assert!(store.ready().await.is_err());
    }

    /// PostgreSQL's counterpart of the deleted file: a database whose identity is no longer
    /// the one opened (restored or replaced under the instance) fails readiness and refuses
    /// ingest as transient, storing nothing. On SQLite the file identity covers it.
    #[tokio::test]
    async fn an_ingest_into_a_replaced_postgres_database_is_refused() {
        let (store, _dir) = temp_store().await;
        if store.postgres().is_none() {
            return;
        }
        store.ready().await.unwrap();
        store
            .execute_raw("update service_identity set uuid = 'restored-elsewhere'")
            .await
            .unwrap();
        let e = store
            .ingest_flight(&new_flight("f1", "2001-01-29", b"{}", "aa"), 10, 3)
            .await
            .unwrap_err();
        assert!(
            e.is_retryable() && e.to_string().contains("not the one"),
            "{e}"
        );
        assert_eq!(store.count_flights().await.unwrap(), 0, "rolled back");
        assert!(store.ready().await.is_err());
    }

    #[tokio::test]
    async fn a_full_disk_at_ingest_is_transient_and_stores_nothing() {
        let (store, _dir) = temp_store().await;
        store
            .faults()
            .fail(crate::store::faults::FaultPoint::Ingest, 13, 1);
        let e = store
            .ingest_flight(&new_flight("f1", "2001-01-29", b"{}", "aa"), 10, 3)
            .await
            .unwrap_err();
        assert!(e.is_retryable(), "{e}");
        assert_eq!(store.count_flights().await.unwrap(), 0);
        assert!(matches!(
            store
                .ingest_flight(&new_flight("f1", "2001-01-29", b"{}", "aa"), 10, 3)
                .await
                .unwrap(),
            IngestOutcome::Queued(_)
        ));
    }

    #[tokio::test]
    async fn a_full_queue_refuses_and_stores_nothing() {
        let (store, _dir) = temp_store().await;
        store
            .ingest_flight(&new_flight("f1", "2001-01-29", b"1", "a1"), 2, 3)
            .await
            .unwrap();
        store
            .ingest_flight(&new_flight("f2", "2001-01-30", b"2", "a2"), 2, 3)
            .await
            .unwrap();
        let full = store
            .ingest_flight(&new_flight("f3", "2001-01-31", b"3", "a3"), 2, 3)
            .await
            .unwrap();
        assert_eq!(full, IngestOutcome::QueueFull { queued: 2 });
        assert_eq!(store.count_flights().await.unwrap(), 2);
        // A repeat is still answered while full: it adds nothing.
        let repeat = store
            .ingest_flight(&new_flight("f1", "2001-01-29", b"1", "a1"), 2, 3)
            .await
            .unwrap();
        assert!(matches!(repeat, IngestOutcome::Repeat(_)));
    }

    #[tokio::test]
    async fn list_filters_by_day_and_shows_the_latest_job() {
        let (store, _dir) = temp_store().await;
        for (id, day) in [
            ("a", "2001-01-29"),
            ("b", "2001-02-05"),
            ("c", "2001-03-01"),
        ] {
            store
                .ingest_flight(&new_flight(id, day, id.as_bytes(), id), 10, 3)
                .await
                .unwrap();
        }
        let rerun = store
            .enqueue_rerun("top30", "b", None, 10, 3)
            .await
            .unwrap();
        let IngestOutcome::Queued(rerun) = rerun else {
            panic!()
        };
        let some = store
            .list_flights(
                "top30",
                Some("2001-02-01".parse().unwrap()),
                Some("2001-03-01".parse().unwrap()),
            )
            .await
            .unwrap();
        assert_eq!(
            some.iter()
                .map(|f| f.flight_id.as_str())
                .collect::<Vec<_>>(),
            ["b", "c"]
        );
        assert_eq!(some[0].latest_job, Some(rerun.0));
        assert_eq!(some[0].jobs, 2);
        assert_eq!(
            store.list_flights("top30", None, None).await.unwrap().len(),
            3
        );
        assert!(
            store
                .list_flights("other", None, None)
                .await
                .unwrap()
                .is_empty()
        );
        assert_eq!(
            store
                .enqueue_rerun("top30", "zz", None, 10, 3)
                .await
                .unwrap(),
            IngestOutcome::UnknownFlight
        );
    }
}
