//! The stability view of stored results: one [`DayRecord`] per result, written with it (see
//! `results.rs`), carrying the cached DG forecast with the calibration it applied (migration
//! 0003). A report reads these instead of whole results and documents.

use sqlx::Row;

use super::{BEGIN_WRITE, Backend, Store, StoreError};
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

/// The `day_records.record` text of a result: its [`DayRecord`] as JSON, or JSON `null` where
/// the boresight was held.
pub fn day_record_json(result: &AdjustmentResult) -> Result<String, StoreError> {
    let limit = StabilityOptions::default().correlation_limit;
    serde_json::to_string(&DayRecord::from_adjustment(result, limit))
        .map_err(|e| StoreError::corrupt("day record", e))
}

impl Store {
    /// The records of the latest result of every flight of the installation that has a
    /// boresight to monitor, in ingestion order: the report's read. SQLite joins them into one
    /// JSON array, decoded at once (a row per day through the driver costs several times more).
    pub async fn day_records(&self, installation: &str) -> Result<Vec<DayRecord>, StoreError> {
        let Backend::Sqlite(pool) = &self.backend;
        let text: Option<String> = sqlx::query_scalar(
            "select '[' || group_concat(k.record, ',' order by f.id) || ']'
             from flights f
             join day_records k on k.result = (select max(id) from results where flight = f.id)
             where f.installation = ? and k.record <> 'null'",
        )
        .bind(installation)
        .fetch_one(pool)
        .await?;
        match text {
            Some(text) => {
                serde_json::from_str(&text).map_err(|e| StoreError::corrupt("day records", e))
            }
            None => Ok(Vec::new()),
        }
    }

    /// The same records with their result ids (the forecast refresher's read).
    pub async fn day_record_rows(
        &self,
        installation: &str,
    ) -> Result<Vec<StoredDayRecord>, StoreError> {
        let Backend::Sqlite(pool) = &self.backend;
        let rows: Vec<(i64, String)> = sqlx::query_as(
            "select k.result, k.record
             from flights f
             join day_records k on k.result = (select max(id) from results where flight = f.id)
             where f.installation = ? and k.record <> 'null'
             order by f.id",
        )
        .bind(installation)
        .fetch_all(pool)
        .await?;
        rows.into_iter()
            .map(|(result, text)| {
                let record =
                    serde_json::from_str(&text).map_err(|e| StoreError::corrupt("day record", e))?;
                Ok(StoredDayRecord { result, record })
            })
            .collect()
    }

    /// The posted documents the given results were computed from, as `(result, document)`.
    pub async fn result_documents(
        &self,
        results: &[i64],
    ) -> Result<Vec<(i64, Vec<u8>)>, StoreError> {
        let Backend::Sqlite(pool) = &self.backend;
        let mut out = Vec::with_capacity(results.len());
        // One statement per chunk: SQLite caps the bound parameters.
        for chunk in results.chunks(256) {
            let marks = vec!["?"; chunk.len()].join(", ");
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
    }

    /// Replaces the records of existing results (the refresher writing forecasts into them), in
    /// one transaction.
    pub async fn update_day_records(&self, rows: &[StoredDayRecord]) -> Result<(), StoreError> {
        let Backend::Sqlite(pool) = &self.backend;
        let mut tx = pool.begin_with(BEGIN_WRITE).await?;
        for row in rows {
            let json = serde_json::to_string(&row.record)
                .map_err(|e| StoreError::corrupt("day record", e))?;
            sqlx::query("update day_records set record = ? where result = ?")
                .bind(json)
                .bind(row.result)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Writes the day record of every result that predates migration 0003. Returns the number
    /// of rows filled; a result that no longer decodes gets JSON `null` and a warning.
    pub async fn backfill_day_records(&self) -> Result<usize, StoreError> {
        let Backend::Sqlite(pool) = &self.backend;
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
            let mut tx = pool.begin_with(BEGIN_WRITE).await?;
            for (id, text) in &rows {
                let json = match serde_json::from_str::<AdjustmentResult>(text) {
                    Ok(result) => day_record_json(&result)?,
                    Err(e) => {
                        tracing::warn!(result = id, error = %e, "stored result does not decode; no day record");
                        "null".to_string()
                    }
                };
                sqlx::query("insert into day_records (result, record) values (?, ?)")
                    .bind(id)
                    .bind(json)
                    .execute(&mut *tx)
                    .await?;
            }
            tx.commit().await?;
            filled += rows.len();
        }
    }
}
