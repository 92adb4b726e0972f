//! The stability view of stored results: one [`DayRecord`] per result, written with it (see
//! `results.rs`), carrying the cached DG forecast with the calibration it applied, and the
//! installation's stability version (migration 0003). A report reads these instead of whole
//! results and documents: 3650 days are a few hundred bytes each, decoded in microseconds.

use sqlx::Row;

use super::dialect::{WritePool, on_backend};
use super::{Store, StoreError};
use crate::adjust::AdjustmentResult;
use crate::stability::{DayRecord, StabilityOptions};

/// The latest result of one flight as the stability analysis sees it, with its row id.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredDayRecord {
    /// `results.id`.
    pub result: i64,
    /// With its cached DG forecast where it has one (`dg_forecast_boresight_rad` set).
    pub record: DayRecord,
}

/// The layout of `day_records.record`: postcard is not self-describing, so any change to
/// [`DayRecord`] or the types inside it must bump this (a test pins the field list); rows of
/// another format are rebuilt from their results at start-up. Format 3 stores the day as a
/// day number instead of its ISO text.
pub const DAY_RECORD_FORMAT: i64 = 3;

/// The [`DayRecord`] of a result as stored, `None` where the boresight was held.
pub fn encode_day_record(result: &AdjustmentResult) -> Result<Option<Vec<u8>>, StoreError> {
    let limit = StabilityOptions::default().correlation_limit;
    DayRecord::from_adjustment(result, limit)
        .map(|r| encode(&r))
        .transpose()
}

/// Writes the day record (as [`encode_day_record`] made it) of result `$result` in the
/// caller's transaction `$tx` (a macro: one text for both backends' connections).
macro_rules! insert_day_record {
    ($tx:expr, $result:expr, $record:expr) => {
        sqlx::query("insert into day_records (result, format, record) values ($1, $2, $3)")
            .bind($result)
            .bind($crate::store::DAY_RECORD_FORMAT)
            .bind($record)
            .execute(&mut *$tx)
    };
}
pub(super) use insert_day_record;

fn encode(record: &DayRecord) -> Result<Vec<u8>, StoreError> {
    postcard::to_stdvec(record).map_err(|e| StoreError::corrupt("day record", e))
}

fn decode(bytes: &[u8]) -> Result<DayRecord, StoreError> {
    postcard::from_bytes(bytes).map_err(|e| StoreError::corrupt("day record", e))
}

/// `records` sorted by their flights' row ids (`flights`, comma-separated in the same order);
/// stable, and one pass where they already are, as SQLite returns them by index.
fn in_flight_order(records: Vec<DayRecord>, flights: &str) -> Result<Vec<DayRecord>, StoreError> {
    let ids: Vec<i64> = flights
        .split(',')
        .filter(|id| !id.is_empty())
        .map(str::parse)
        .collect::<Result<_, _>>()
        .map_err(|e| StoreError::corrupt("day record flight", e))?;
    if ids.len() != records.len() {
        return Err(StoreError::corrupt(
            "day record flight",
            format!("{} flights for {} records", ids.len(), records.len()),
        ));
    }
    if ids.is_sorted() {
        return Ok(records);
    }
    let mut keyed: Vec<(i64, DayRecord)> = ids.into_iter().zip(records).collect();
    keyed.sort_by_key(|(id, _)| *id);
    Ok(keyed.into_iter().map(|(_, r)| r).collect())
}

/// `count` records written back to back; anything short of or beyond them is corruption.
fn decode_concatenated(mut bytes: &[u8], count: i64) -> Result<Vec<DayRecord>, StoreError> {
    let mut records = Vec::with_capacity(usize::try_from(count).unwrap_or_default());
    for _ in 0..count {
        let (record, rest) =
            postcard::take_from_bytes(bytes).map_err(|e| StoreError::corrupt("day record", e))?;
        records.push(record);
        bytes = rest;
    }
    if !bytes.is_empty() {
        return Err(StoreError::corrupt(
            "day record",
            format!("{} bytes after the last of {count} records", bytes.len()),
        ));
    }
    Ok(records)
}

impl Store {
    /// The records of the latest result of every flight of the installation that has a
    /// boresight to monitor, in ingestion order: the report's read.
    pub async fn day_records(&self, installation: &str) -> Result<Vec<DayRecord>, StoreError> {
        on_backend!(self, |pool, sql| {
            // One row holding every record back to back: ten years are one row through sqlx's
            // worker instead of 3650, each with its own channel message and value copies. Both
            // aggregates see the rows in the same order, so the flight ids put the records in
            // ingestion order (an ORDER BY inside the aggregate would sort through a temporary
            // b-tree). postcard knows where a record ends, so no separator is needed.
            let (count, bytes, flights): (i64, Option<Vec<u8>>, Option<String>) =
                sqlx::query_as(sqlx::AssertSqlSafe(format!(
                    "select count(*), {}, {} from current_day_records
                 where installation = $1 and withdrawn = 0 and record is not null and format = $2",
                    sql.concat_bytes("record"),
                    sql.concat_ids("flight")
                )))
                .bind(installation)
                .bind(DAY_RECORD_FORMAT)
                .fetch_one(pool)
                .await?;
            let records = decode_concatenated(bytes.as_deref().unwrap_or_default(), count)?;
            in_flight_order(records, flights.as_deref().unwrap_or_default())
        })
    }

    /// The same records with their result ids (the forecast refresher's read).
    pub async fn day_record_rows(
        &self,
        installation: &str,
    ) -> Result<Vec<StoredDayRecord>, StoreError> {
        on_backend!(self, |pool, sql| {
            // The latest result's record of every flight, kept current by triggers (migration
            // 0007); withdrawn flights are out of every statistic (migration 0005).
            let rows: Vec<(i64, Vec<u8>)> = sqlx::query_as(
                "select result, record from current_day_records
             where installation = $1 and withdrawn = 0 and record is not null and format = $2
             order by flight",
            )
            .bind(installation)
            .bind(DAY_RECORD_FORMAT)
            .fetch_all(pool)
            .await?;
            rows.into_iter()
                .map(|(result, bytes)| {
                    Ok(StoredDayRecord {
                        result,
                        record: decode(&bytes)?,
                    })
                })
                .collect()
        })
    }

    /// The version of everything the installation's stability report depends on (moved by
    /// triggers on every write, migration 0003); 0 before the first.
    pub async fn stability_version(&self, installation: &str) -> Result<i64, StoreError> {
        on_backend!(self, |pool, sql| {
            let version: Option<i64> = sqlx::query_scalar(
                "select version from stability_versions where installation = $1",
            )
            .bind(installation)
            .fetch_optional(pool)
            .await?;
            Ok(version.unwrap_or(0))
        })
    }

    /// The posted documents the given results were computed from, as `(result, document)`.
    pub async fn result_documents(
        &self,
        results: &[i64],
    ) -> Result<Vec<(i64, Vec<u8>)>, StoreError> {
        on_backend!(self, |pool, sql| {
            let mut out = Vec::with_capacity(results.len());
            // One statement per chunk: SQLite caps the bound parameters.
            for chunk in results.chunks(256) {
                let marks: Vec<String> = (1..=chunk.len()).map(|i| format!("${i}")).collect();
                let marks = marks.join(", ");
                let sql = format!(
                    "select r.id, f.document from results r join flights f on f.id = r.flight
                 where r.id in ({marks})"
                );
                let mut query = sqlx::query(sqlx::AssertSqlSafe(sql));
                for id in chunk {
                    query = query.bind(id);
                }
                for row in query.fetch_all(pool).await? {
                    out.push((row.try_get("id")?, row.try_get("document")?));
                }
            }
            Ok(out)
        })
    }

    /// Replaces the records of existing results (the refresher writing forecasts into them), in
    /// one transaction.
    pub async fn update_day_records(&self, rows: &[StoredDayRecord]) -> Result<(), StoreError> {
        on_backend!(self, |pool, sql| {
            let mut tx = pool.begin_write().await?;
            for row in rows {
                sqlx::query("update day_records set record = $1, format = $2 where result = $3")
                    .bind(encode(&row.record)?)
                    .bind(DAY_RECORD_FORMAT)
                    .bind(row.result)
                    .execute(&mut *tx)
                    .await?;
            }
            tx.commit().await?;
            Ok(())
        })
    }

    /// Writes the day record of every result that has none in the current format (results
    /// from before migration 0003, or records of an older [`DAY_RECORD_FORMAT`]: their cached
    /// forecasts go with them, the refresher computes them again). Returns the rows written; a
    /// result that no longer decodes gets a null record and a warning.
    pub async fn backfill_day_records(&self) -> Result<usize, StoreError> {
        on_backend!(self, |pool, sql| {
            sqlx::query("delete from day_records where format <> $1")
                .bind(DAY_RECORD_FORMAT)
                .execute(pool)
                .await?;
            let mut filled = 0;
            loop {
                let rows: Vec<(i64, String)> = sqlx::query_as(
                "select r.id, r.result from results r left join day_records k on k.result = r.id
                 where k.result is null order by r.id limit 200",
            )
            .fetch_all(pool)
            .await?;
                if rows.is_empty() {
                    return Ok(filled);
                }
                let mut tx = pool.begin_write().await?;
                for (id, text) in &rows {
                    let record = match serde_json::from_str::<AdjustmentResult>(text) {
                        Ok(result) => encode_day_record(&result)?,
                        Err(e) => {
                            tracing::warn!(result = id, error = %e, "stored result does not decode; no day record");
                            None
                        }
                    };
                    insert_day_record!(tx, *id, record.as_deref()).await?;
                }
                tx.commit().await?;
                filled += rows.len();
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field of a [`DayRecord`], nested ones included, set.
    fn full_record() -> serde_json::Value {
        serde_json::json!({
            "installation": "rmk-top30", "day": "2001-02-18", "flight_id": "10+11",
            "source": "dgcal", "angle_unit": "gon",
            "boresight_rad": [0.0076, 0.00097, -0.0022],
            "boresight_sigma_rad": [3e-5, 3e-5, 2.6e-5],
            "boresight_covariance_rad2": [[9e-10, 1e-11, 0.0], [1e-11, 9e-10, 0.0], [0.0, 0.0, 7e-10]],
            "eo_std_position_m": [0.197, 0.156, 0.118],
            "eo_std_attitude_rad": [9.1e-5, 5.3e-5, 3.5e-4],
            "eo_dof": 13,
            "eo_apriori_position_m": [0.1, 0.1, 0.1],
            "eo_apriori_attitude_rad": [7.8e-5, 7.8e-5, 7.8e-5],
            "strip_heading_offsets": [{"strip": "1", "w0_rad": 3.3e-4, "sigma_rad": 4e-5}],
            "sigma0": {"sigma0": 1.2, "passed": false, "statistic": 302.8, "threshold": 252.0},
            "position_offset": [{"value": 0.1, "sigma": 0.05, "significant": true}, null,
                                {"value": 0.14, "sigma": 0.035, "significant": true}],
            "high_correlations": [{"a": "brown.dc", "b": "offset.c0", "rho": 0.97}],
            "check_rms_dg_m": [0.07, 0.17, 0.36],
            "check_rms_integrated_m": [0.02, 0.03, 0.05],
            "dg_forecast_rms_m": [0.08, 0.17, 0.37],
            "dg_forecast_boresight_rad": [0.0076, 0.00098, -0.0020],
            "strip_attitude_differences": [
                {"strip": "1", "n": 7, "mean_rad": [1e-5, -2e-5, 3.3e-4], "std_rad": [9e-5, 5e-5, 1.4e-4]}
            ],
            "eo_reference": "control_only_self_calibration"
        })
    }

    /// The encoded size of [`full_record`] in the current format.
    const LAYOUT_BYTES: usize = 544;

    #[test]
    fn the_stored_layout_is_pinned_to_its_format_number() {
        let json = full_record();
        let record: DayRecord = serde_json::from_value(json.clone()).unwrap();
        // A field added to or removed from DayRecord (or a type inside it) shows here: the
        // postcard layout changed, so bump DAY_RECORD_FORMAT and update this fixture.
        assert_eq!(
            serde_json::to_value(&record).unwrap(),
            json,
            "DayRecord changed: bump DAY_RECORD_FORMAT (now {DAY_RECORD_FORMAT})"
        );
        assert_eq!(DAY_RECORD_FORMAT, 3);
        let bytes = encode(&record).unwrap();
        assert_eq!(decode(&bytes).unwrap(), record);
        // The binary layout itself: the strings' lengths and text first, then the day as its
        // number from 0001-01-01 (730,534 for 2001-02-18, a three-byte varint).
        assert_eq!(
            bytes.len(),
            LAYOUT_BYTES,
            "the binary layout changed: bump the format"
        );
        let day = &bytes[1 + "rmk-top30".len()..][..3];
        assert_eq!(postcard::from_bytes::<i32>(day).unwrap(), 730_534);
    }

    /// Migration 0007's table (and the PostgreSQL schema's triggers, where
    /// `POSTGRES_TEST_URL` is set), against what the read used to search for: the latest result's record of each flight, in flight order; an older result's
    /// record written later (the backfill) does not displace it; a record rewritten in place
    /// (the forecast refresher) is read back; a withdrawn flight is left out until restored;
    /// a record of another format (deleted at start-up) is gone.
    #[tokio::test]
    async fn the_current_records_follow_results_rewrites_and_withdrawals() {
        let (store, _dir) = crate::store::testing::temp_store().await;
        let store = &store;
        let exec = |sql: String| async move { store.execute_raw(&sql).await.unwrap() };
        let base: DayRecord = serde_json::from_value(full_record()).unwrap();
        let record = |tag: &str| DayRecord {
            flight_id: Some(tag.into()),
            ..base.clone()
        };
        exec("insert into installations (name) values ('a')".into()).await;
        for f in 1..=3 {
            exec(format!(
                "insert into flights (id, installation, flight_id, day, angle_unit, document, sha256)
                 values ({f}, 'a', 'f{f}', '2001-02-18', 'gon', '{{}}', '')"
            ))
            .await;
        }
        let result = |id: i64, flight: i64| {
            exec(format!(
                "insert into jobs (id, flight, max_attempts) values ({id}, {flight}, 1);
                 insert into results (id, job, flight, angle_unit, converged, iterations, sigma0,
                     redundancy, flagged_observations, result)
                 values ({id}, {id}, {flight}, 'gon', 1, 1, 1.0, 1, 0, '{{}}')"
            ))
        };
        let write = |id: i64, r: DayRecord| async move {
            let bytes = encode(&r).unwrap();
            on_backend!(store, |pool, sql| {
                let mut tx = pool.begin().await.unwrap();
                insert_day_record!(tx, id, Some(&bytes)).await.unwrap();
                tx.commit().await.unwrap();
            })
        };
        // Both reads: with result ids (the refresher's) and in one row (the report's).
        let read = || async {
            let rows: Vec<(i64, String)> = store
                .day_record_rows("a")
                .await
                .unwrap()
                .into_iter()
                .map(|r| (r.result, r.record.flight_id.unwrap().into()))
                .collect();
            let records: Vec<String> = store
                .day_records("a")
                .await
                .unwrap()
                .into_iter()
                .map(|r| r.flight_id.unwrap().into())
                .collect();
            let names: Vec<&String> = rows.iter().map(|(_, n)| n).collect();
            assert_eq!(records.iter().collect::<Vec<_>>(), names);
            rows
        };
        for (id, flight) in [(10, 1), (20, 2), (21, 2), (30, 3)] {
            result(id, flight).await;
        }
        write(10, record("f1")).await;
        write(21, record("f2 latest")).await;
        write(30, record("f3")).await;
        // The backfill writing the older result's record afterwards.
        write(20, record("f2 older")).await;
        let expected = |names: &[(i64, &str)]| {
            names
                .iter()
                .map(|(i, n)| (*i, n.to_string()))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            read().await,
            expected(&[(10, "f1"), (21, "f2 latest"), (30, "f3")])
        );

        let mut rewritten = StoredDayRecord {
            result: 30,
            record: record("f3 forecast"),
        };
        store
            .update_day_records(std::slice::from_ref(&rewritten))
            .await
            .unwrap();
        exec(
            "insert into flight_withdrawals (flight, withdrawn, reason, actor)
             values (1, 1, 'wrong day', 't')"
                .into(),
        )
        .await;
        assert_eq!(
            read().await,
            expected(&[(21, "f2 latest"), (30, "f3 forecast")])
        );
        exec(
            "insert into flight_withdrawals (flight, withdrawn, reason, actor)
             values (1, 0, 'restored', 't')"
                .into(),
        )
        .await;
        rewritten.record = record("f3 again");
        store.update_day_records(&[rewritten]).await.unwrap();
        assert_eq!(
            read().await,
            expected(&[(10, "f1"), (21, "f2 latest"), (30, "f3 again")])
        );
        exec("update day_records set format = 0 where result = 21".into()).await;
        // Result 21's stored JSON does not decode here, so it is rebuilt as a null record:
        // flight 2 then has no record, and the older result's does not stand in for it.
        assert_eq!(store.backfill_day_records().await.unwrap(), 1);
        assert_eq!(read().await, expected(&[(10, "f1"), (30, "f3 again")]));
        assert!(store.day_record_rows("elsewhere").await.unwrap().is_empty());
        assert!(store.day_records("elsewhere").await.unwrap().is_empty());
    }

    /// The one-row read: records back to back, put in flight order whatever order SQLite
    /// aggregated them in; a count that does not match the bytes is corruption.
    #[test]
    fn concatenated_records_come_back_whole_and_in_flight_order() {
        let base: DayRecord = serde_json::from_value(full_record()).unwrap();
        let named = |tag: &str| DayRecord {
            flight_id: Some(tag.into()),
            ..base.clone()
        };
        let bytes: Vec<u8> = ["c", "a", "b"]
            .iter()
            .flat_map(|t| encode(&named(t)).unwrap())
            .collect();
        let records = decode_concatenated(&bytes, 3).unwrap();
        let ordered = in_flight_order(records, "30,10,20").unwrap();
        let tags: Vec<_> = ordered.iter().map(|r| r.flight_id.as_deref()).collect();
        assert_eq!(tags, [Some("a"), Some("b"), Some("c")]);
        assert!(decode_concatenated(&bytes, 2).is_err(), "bytes left over");
        assert!(decode_concatenated(&bytes, 4).is_err(), "a record short");
        assert!(decode_concatenated(&[], 0).unwrap().is_empty());
        let two = decode_concatenated(&bytes, 3).unwrap();
        assert!(
            in_flight_order(two, "1,2").is_err(),
            "ids and records disagree"
        );
    }

    #[test]
    fn a_foreign_layout_is_an_error_not_a_wrong_record() {
        let record: DayRecord = serde_json::from_value(full_record()).unwrap();
        let bytes = encode(&record).unwrap();
        assert!(decode(&bytes[..bytes.len() / 2]).is_err());
    }
}
