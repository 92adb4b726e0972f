//! The stability view of stored results: one [`DayRecord`] per result (written with it, see
//! `results.rs`), and the cached DG forecast of each result with the calibration it applied
//! (migration 0003). A report reads these instead of the whole result and document.

use sqlx::Row;

use super::{BEGIN_WRITE, Backend, Store, StoreError, triple};
use crate::adjust::AdjustmentResult;
use crate::stability::{DayRecord, StabilityOptions};

/// The latest result of one flight as the stability analysis sees it. `record` carries the
/// cached DG forecast (`dg_forecast_rms_m`, `dg_forecast_boresight_rad`) where there is one.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredDayRecord {
    /// `results.id`.
    pub result: i64,
    pub record: DayRecord,
    /// Whether a forecast row exists (its RMS may still be null: no ground point intersected).
    pub has_forecast: bool,
}

/// The DG forecast of one result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoredForecast {
    pub result: i64,
    /// The boresight applied (rad).
    pub boresight_rad: [f64; 3],
    /// RMS [X, Y, Z] (m) over the intersected ground points; `None` where there were none.
    pub rms_m: Option<[f64; 3]>,
    pub points: usize,
}

/// The `results.day_record` text of a result: its [`DayRecord`] as JSON, or JSON `null` where
/// the boresight was held.
pub fn day_record_json(result: &AdjustmentResult) -> Result<String, StoreError> {
    let limit = StabilityOptions::default().correlation_limit;
    serde_json::to_string(&DayRecord::from_adjustment(result, limit))
        .map_err(|e| StoreError::corrupt("day record", e))
}

impl Store {
    /// The latest result of every flight of the installation that has a boresight to monitor,
    /// in ingestion order, with its cached forecast.
    pub async fn day_records(
        &self,
        installation: &str,
    ) -> Result<Vec<StoredDayRecord>, StoreError> {
        let Backend::Sqlite(pool) = &self.backend;
        let rows = sqlx::query(
            "select r.id, r.day_record, d.result as forecast,
                    d.boresight_omega_rad, d.boresight_phi_rad, d.boresight_kappa_rad,
                    d.rms_x_m, d.rms_y_m, d.rms_z_m
             from flights f
             join results r on r.id = (select max(id) from results where flight = f.id)
             left join dg_forecasts d on d.result = r.id
             where f.installation = ? and r.day_record is not null and r.day_record <> 'null'
             order by f.id",
        )
        .bind(installation)
        .fetch_all(pool)
        .await?;
        let mut out = Vec::with_capacity(rows.len());
        for r in &rows {
            let text: &str = r.try_get("day_record")?;
            let mut record: DayRecord =
                serde_json::from_str(text).map_err(|e| StoreError::corrupt("day record", e))?;
            let forecast: Option<i64> = r.try_get("forecast")?;
            record.dg_forecast_boresight_rad = triple(
                r,
                [
                    "boresight_omega_rad",
                    "boresight_phi_rad",
                    "boresight_kappa_rad",
                ],
            )?;
            record.dg_forecast_rms_m = triple(r, ["rms_x_m", "rms_y_m", "rms_z_m"])?;
            out.push(StoredDayRecord {
                result: r.try_get("id")?,
                record,
                has_forecast: forecast.is_some(),
            });
        }
        Ok(out)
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

    /// Stores forecasts (replacing earlier ones of the same results) and drops the forecasts of
    /// `cleared` (whose segment has no calibration to apply any more), in one transaction.
    pub async fn put_forecasts(
        &self,
        forecasts: &[StoredForecast],
        cleared: &[i64],
    ) -> Result<(), StoreError> {
        let Backend::Sqlite(pool) = &self.backend;
        let mut tx = pool.begin_with(BEGIN_WRITE).await?;
        for f in forecasts {
            let rms = f.rms_m.map_or([None; 3], |v| v.map(Some));
            sqlx::query(
                "insert into dg_forecasts (result, boresight_omega_rad, boresight_phi_rad,
                     boresight_kappa_rad, rms_x_m, rms_y_m, rms_z_m, points)
                 values (?, ?, ?, ?, ?, ?, ?, ?)
                 on conflict (result) do update set
                     boresight_omega_rad = excluded.boresight_omega_rad,
                     boresight_phi_rad = excluded.boresight_phi_rad,
                     boresight_kappa_rad = excluded.boresight_kappa_rad,
                     rms_x_m = excluded.rms_x_m, rms_y_m = excluded.rms_y_m,
                     rms_z_m = excluded.rms_z_m, points = excluded.points,
                     computed_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now')",
            )
            .bind(f.result)
            .bind(f.boresight_rad[0])
            .bind(f.boresight_rad[1])
            .bind(f.boresight_rad[2])
            .bind(rms[0])
            .bind(rms[1])
            .bind(rms[2])
            .bind(i64::try_from(f.points).unwrap_or(i64::MAX))
            .execute(&mut *tx)
            .await?;
        }
        for id in cleared {
            sqlx::query("delete from dg_forecasts where result = ?")
                .bind(id)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Fills `results.day_record` where a row predates it (migration 0003). Returns the number
    /// of rows filled; a result that no longer decodes gets JSON `null` and a warning.
    pub async fn backfill_day_records(&self) -> Result<usize, StoreError> {
        let Backend::Sqlite(pool) = &self.backend;
        let mut filled = 0;
        loop {
            let rows: Vec<(i64, String)> = sqlx::query_as(
                "select id, result from results where day_record is null order by id limit 200",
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
                sqlx::query("update results set day_record = ? where id = ?")
                    .bind(json)
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
            }
            tx.commit().await?;
            filled += rows.len();
        }
    }
}
