//! The stability inputs of an installation (issue 4): imported calibrations, reviews, events,
//! the latest result of each flight, and the recommendations the service issued. Everything
//! comes back as the pure types of `crate::stability`; the analysis itself lives there.

use chrono::{DateTime, NaiveDate, Utc};
use serde::Serialize;
use sqlx::Row;

use super::dialect::{Column, StoreRow, WritePool, on_backend};
use super::{Store, StoreError, triple};
use crate::flight::AngleUnit;
use crate::stability::DisplayUnit;
use crate::stability::{DayRecord, Event, EventKind, Recommended, Review};

/// A recommendation as the service issued it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IssuedRecommendation {
    pub issued_at: String,
    pub as_of_day: Option<NaiveDate>,
    pub angle_unit: String,
    /// The report's `recommended` object at the time.
    pub recommended: serde_json::Value,
}

/// A stored maintenance event, as listed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StoredEvent {
    pub id: i64,
    pub created_at: String,
    #[serde(flatten)]
    pub event: Event,
}

fn date(text: &str, what: &'static str) -> Result<NaiveDate, StoreError> {
    NaiveDate::parse_from_str(text, "%Y-%m-%d").map_err(|e| StoreError::corrupt(what, e))
}

fn unit(text: &str) -> AngleUnit {
    match text {
        "deg" => AngleUnit::Deg,
        "rad" => AngleUnit::Rad,
        _ => AngleUnit::Gon,
    }
}

impl Store {
    /// Whether the installation exists.
    pub async fn installation_exists(&self, installation: &str) -> Result<bool, StoreError> {
        on_backend!(self, |pool, sql| {
            let found: Option<i32> =
                sqlx::query_scalar("select 1 from installations where name = $1")
                    .bind(installation)
                    .fetch_optional(pool)
                    .await?;
            Ok(found.is_some())
        })
    }

    /// Stores imported calibration days, all or none, creating the installation if needed
    /// (as posting a flight does). A row with the same (day, source, flight_id) as an earlier
    /// import replaces it, so repeating an import changes nothing.
    pub async fn import_calibrations(&self, records: &[DayRecord]) -> Result<(), StoreError> {
        on_backend!(self, |pool, sql| {
            let mut tx = pool.begin_write().await?;
            for r in records {
                sqlx::query(
                    "insert into installations (name) values ($1) on conflict (name) do nothing",
                )
                .bind(r.installation.as_str())
                .execute(&mut *tx)
                .await?;
                let day = r.day.to_string();
                // An identical row stays as it is (and keeps its place in the ingestion order).
                let existing = sqlx::query(
                "select * from calibration_imports
                 where installation = $1 and day = $2 and source = $3 and flight_id is not distinct from $4",
            )
            .bind(r.installation.as_str())
            .bind(&day)
            .bind(r.source.as_str())
            .bind(r.flight_id.as_deref())
            .fetch_optional(&mut *tx)
            .await?;
                if let Some(row) = existing {
                    if import_record(&row)? == *r {
                        continue;
                    }
                    let id: i64 = row.try_get("id")?;
                    sqlx::query("delete from calibration_imports where id = $1")
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                }
                let b = r.boresight_rad;
                let s = r
                    .boresight_sigma_rad
                    .map(|v| v.map(Some))
                    .unwrap_or([None; 3]);
                let p = r
                    .eo_std_position_m
                    .map(|v| v.map(Some))
                    .unwrap_or([None; 3]);
                let a = r
                    .eo_std_attitude_rad
                    .map(|v| v.map(Some))
                    .unwrap_or([None; 3]);
                let c = r.check_rms_dg_m.map(|v| v.map(Some)).unwrap_or([None; 3]);
                let f = r
                    .dg_forecast_rms_m
                    .map(|v| v.map(Some))
                    .unwrap_or([None; 3]);
                sqlx::query(
                "insert into calibration_imports (installation, day, flight_id, source, angle_unit,
                    boresight_omega_rad, boresight_phi_rad, boresight_kappa_rad,
                    boresight_omega_sigma_rad, boresight_phi_sigma_rad, boresight_kappa_sigma_rad,
                    eo_std_x_m, eo_std_y_m, eo_std_z_m, eo_std_omega_rad, eo_std_phi_rad, eo_std_kappa_rad,
                    check_rms_x_m, check_rms_y_m, check_rms_z_m,
                    dg_forecast_x_m, dg_forecast_y_m, dg_forecast_z_m)
                 values ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20, $21, $22, $23)",
            )
            .bind(r.installation.as_str())
            .bind(&day)
            .bind(r.flight_id.as_deref())
            .bind(r.source.as_str())
            .bind(r.angle_unit.name())
            .bind(b[0])
            .bind(b[1])
            .bind(b[2])
            .bind(s[0])
            .bind(s[1])
            .bind(s[2])
            .bind(p[0])
            .bind(p[1])
            .bind(p[2])
            .bind(a[0])
            .bind(a[1])
            .bind(a[2])
            .bind(c[0])
            .bind(c[1])
            .bind(c[2])
            .bind(f[0])
            .bind(f[1])
            .bind(f[2])
            .execute(&mut *tx)
            .await?;
            }
            tx.commit().await?;
            Ok(())
        })
    }

    /// The imported days of an installation in ingestion order.
    pub async fn calibration_imports(
        &self,
        installation: &str,
    ) -> Result<Vec<DayRecord>, StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query(
                "select * from calibration_imports where installation = $1 order by id",
            )
            .bind(installation)
            .fetch_all(pool)
            .await?;
            rows.iter().map(import_record).collect()
        })
    }

    /// Whether the installation has a flight or an imported calibration on `day`.
    pub async fn has_day(&self, installation: &str, day: NaiveDate) -> Result<bool, StoreError> {
        on_backend!(self, |pool, sql| {
            let found: Option<i32> = sqlx::query_scalar(
                "select 1 from flights where installation = $1 and day = $2
             union all select 1 from calibration_imports where installation = $1 and day = $2
             limit 1",
            )
            .bind(installation)
            .bind(day.to_string())
            .fetch_optional(pool)
            .await?;
            Ok(found.is_some())
        })
    }

    /// Appends a reviewer's decision; earlier decisions stay in the history.
    pub async fn add_review(
        &self,
        installation: &str,
        day: NaiveDate,
        excluded: bool,
        reason: &str,
        reviewer: &str,
    ) -> Result<Review, StoreError> {
        on_backend!(self, |pool, sql| {
            let mut tx = pool.begin_write().await?;
            let at: String = sqlx::query_scalar(
                "insert into day_reviews (installation, day, excluded, reason, reviewer)
             values ($1, $2, $3, $4, $5) returning at",
            )
            .bind(installation)
            .bind(day.to_string())
            .bind(i64::from(excluded))
            .bind(reason)
            .bind(reviewer)
            .fetch_one(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(Review {
                day,
                excluded,
                reason: reason.to_string(),
                reviewer: reviewer.to_string(),
                at: timestamp(&at)?,
            })
        })
    }

    /// Every review of the installation, oldest first.
    pub async fn reviews(&self, installation: &str) -> Result<Vec<Review>, StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query("select * from day_reviews where installation = $1 order by id")
                .bind(installation)
                .fetch_all(pool)
                .await?;
            rows.iter()
                .map(|r| {
                    let day: String = r.try_get("day")?;
                    let at: String = r.try_get("at")?;
                    Ok(Review {
                        day: date(&day, "review day")?,
                        excluded: r.try_get::<i64, _>("excluded")? != 0,
                        reason: r.try_get("reason")?,
                        reviewer: r.try_get("reviewer")?,
                        at: timestamp(&at)?,
                    })
                })
                .collect()
        })
    }

    /// Records a maintenance event.
    pub async fn add_event(
        &self,
        installation: &str,
        event: &Event,
    ) -> Result<StoredEvent, StoreError> {
        on_backend!(self, |pool, sql| {
            let kind = serde_json::to_value(event.kind)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_else(|| "other".into());
            let mut tx = pool.begin_write().await?;
            let row = sqlx::query(
                "insert into events (installation, day, kind, note, segments)
             values ($1, $2, $3, $4, $5) returning id, created_at",
            )
            .bind(installation)
            .bind(event.day.to_string())
            .bind(kind)
            .bind(&event.note)
            .bind(i64::from(event.segments))
            .fetch_one(&mut *tx)
            .await?;
            tx.commit().await?;
            Ok(StoredEvent {
                id: row.try_get("id")?,
                created_at: row.try_get("created_at")?,
                event: event.clone(),
            })
        })
    }

    /// The installation's events by day.
    pub async fn events(&self, installation: &str) -> Result<Vec<StoredEvent>, StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query("select * from events where installation = $1 order by day, id")
                .bind(installation)
                .fetch_all(pool)
                .await?;
            rows.iter()
                .map(|r| {
                    let day: String = r.try_get("day")?;
                    let kind: String = r.try_get("kind")?;
                    Ok(StoredEvent {
                        id: r.try_get("id")?,
                        created_at: r.try_get("created_at")?,
                        event: Event {
                            day: date(&day, "event day")?,
                            kind: serde_json::from_value(serde_json::Value::String(kind))
                                .unwrap_or(EventKind::Other),
                            note: r.try_get("note")?,
                            segments: r.try_get::<i64, _>("segments")? != 0,
                        },
                    })
                })
                .collect()
        })
    }

    /// Keeps `recommended` (in `unit`) as issued, unless it equals the last one issued.
    /// Returns whether a row was added.
    pub async fn record_recommendation(
        &self,
        installation: &str,
        recommended: &Recommended,
        unit: DisplayUnit,
    ) -> Result<bool, StoreError> {
        on_backend!(self, |pool, sql| {
            let json = serde_json::to_string(recommended)
                .map_err(|e| StoreError::corrupt("recommendation", e))?;
            let days = serde_json::to_string(&recommended.days)
                .map_err(|e| StoreError::corrupt("recommendation days", e))?;
            let mut tx = pool.begin_write().await?;
            type Last = (String, String, Option<f64>, Option<f64>, Option<f64>);
            let last: Option<Last> = sqlx::query_as(
                "select angle_unit, recommended, boresight_omega_rad, boresight_phi_rad,
                    boresight_kappa_rad
             from recommendations where installation = $1 order by id desc limit 1",
            )
            .bind(installation)
            .fetch_optional(&mut *tx)
            .await?;
            if last
                .as_ref()
                .is_some_and(|(u, r, ..)| u == unit.name() && *r == json)
            {
                return Ok(false);
            }
            let k = unit.to_rad();
            let value = |i: usize| {
                recommended
                    .boresight
                    .as_ref()
                    .map(|b| b.as_array()[i].value * k)
            };
            let sigma = |i: usize| {
                recommended
                    .boresight
                    .as_ref()
                    .and_then(|b| b.as_array()[i].sigma)
                    .map(|s| s * k)
            };
            sqlx::query(
                "insert into recommendations (installation, as_of_day, segment,
                boresight_omega_rad, boresight_phi_rad, boresight_kappa_rad,
                boresight_omega_sigma_rad, boresight_phi_sigma_rad, boresight_kappa_sigma_rad,
                angle_unit, recommended, days)
             values ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12)",
            )
            .bind(installation)
            .bind(recommended.days.iter().max().map(|d| d.to_string()))
            .bind(i64::try_from(recommended.segment).unwrap_or(i64::MAX))
            .bind(value(0))
            .bind(value(1))
            .bind(value(2))
            .bind(sigma(0))
            .bind(sigma(1))
            .bind(sigma(2))
            .bind(unit.name())
            .bind(&json)
            .bind(days)
            .execute(&mut *tx)
            .await?;
            // The alert is written with the recommendation it announces (the durable outbox);
            // a change of the display unit alone announces nothing.
            let previous_rad = last.as_ref().map(|(_, _, o, p, k)| [*o, *p, *k]);
            let current_rad = [value(0), value(1), value(2)];
            let moved = match previous_rad {
                None => current_rad.iter().any(Option::is_some),
                Some(prev) => prev.iter().zip(&current_rad).any(|(a, b)| match (a, b) {
                    (Some(a), Some(b)) => (a - b).abs() > 1e-12,
                    (None, None) => false,
                    _ => true,
                }),
            };
            if moved {
                let data = serde_json::json!({
                    "angle_unit": unit.name(),
                    "recommended": recommended,
                    "previous": last
                        .as_ref()
                        .and_then(|(_, r, ..)| serde_json::from_str::<serde_json::Value>(r).ok()),
                    "previous_angle_unit": last.as_ref().map(|(u, ..)| u.clone()),
                });
                let key = format!(
                    "recommendation/{}",
                    recommended
                        .days
                        .iter()
                        .max()
                        .map_or_else(String::new, |d| d.to_string())
                );
                super::webhooks::enqueue_alert!(
                    tx,
                    sql,
                    installation,
                    super::webhooks::AlertKind::RecommendationChanged,
                    &key,
                    &data,
                )
                .await?;
            }
            tx.commit().await?;
            Ok(true)
        })
    }

    /// The recommendation the service had issued by the end of `day` (UTC), if any.
    pub async fn issued_recommendation(
        &self,
        installation: &str,
        day: NaiveDate,
    ) -> Result<Option<IssuedRecommendation>, StoreError> {
        on_backend!(self, |pool, sql| {
            let row = sqlx::query(
                "select issued_at, as_of_day, angle_unit, recommended from recommendations
             where installation = $1 and substr(issued_at, 1, 10) <= $2 order by id desc limit 1",
            )
            .bind(installation)
            .bind(day.to_string())
            .fetch_optional(pool)
            .await?;
            row.map(|r| {
                let as_of: Option<String> = r.try_get("as_of_day")?;
                let recommended: String = r.try_get("recommended")?;
                Ok(IssuedRecommendation {
                    issued_at: r.try_get("issued_at")?,
                    as_of_day: as_of.map(|d| date(&d, "recommendation day")).transpose()?,
                    angle_unit: r.try_get("angle_unit")?,
                    recommended: serde_json::from_str(&recommended)
                        .map_err(|e| StoreError::corrupt("recommendation", e))?,
                })
            })
            .transpose()
        })
    }
}

fn timestamp(text: &str) -> Result<DateTime<Utc>, StoreError> {
    DateTime::parse_from_rfc3339(text)
        .map(|t| t.with_timezone(&Utc))
        .map_err(|e| StoreError::corrupt("timestamp", e))
}

fn import_record(r: &impl StoreRow) -> Result<DayRecord, StoreError> {
    let day: String = r.col("day")?;
    let angle_unit: String = r.col("angle_unit")?;
    Ok(DayRecord {
        installation: Column::<String>::col(r, "installation")?.into(),
        day: date(&day, "import day")?,
        flight_id: Column::<Option<String>>::col(r, "flight_id")?.map(Into::into),
        source: Column::<String>::col(r, "source")?.into(),
        angle_unit: unit(&angle_unit),
        boresight_rad: triple(
            r,
            [
                "boresight_omega_rad",
                "boresight_phi_rad",
                "boresight_kappa_rad",
            ],
        )?
        .ok_or_else(|| StoreError::corrupt("import", "boresight missing"))?,
        boresight_sigma_rad: triple(
            r,
            [
                "boresight_omega_sigma_rad",
                "boresight_phi_sigma_rad",
                "boresight_kappa_sigma_rad",
            ],
        )?,
        eo_std_position_m: triple(r, ["eo_std_x_m", "eo_std_y_m", "eo_std_z_m"])?,
        eo_std_attitude_rad: triple(
            r,
            ["eo_std_omega_rad", "eo_std_phi_rad", "eo_std_kappa_rad"],
        )?,
        check_rms_dg_m: triple(r, ["check_rms_x_m", "check_rms_y_m", "check_rms_z_m"])?,
        dg_forecast_rms_m: triple(r, ["dg_forecast_x_m", "dg_forecast_y_m", "dg_forecast_z_m"])?,
        ..Default::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::testing::temp_store;

    fn record(day: &str, kappa: f64) -> DayRecord {
        DayRecord {
            installation: "top30".into(),
            day: day.parse().unwrap(),
            source: "archive".into(),
            boresight_rad: [0.1, 0.2, kappa],
            boresight_sigma_rad: Some([1e-5; 3]),
            eo_std_attitude_rad: Some([1e-4, 2e-4, 3e-4]),
            ..Default::default()
        }
    }

    #[tokio::test]
    async fn imports_round_trip_and_a_repeat_replaces_instead_of_adding() {
        let (store, _dir) = temp_store().await;
        let first = [record("2001-01-29", 0.3), record("2001-01-31", 0.4)];
        store.import_calibrations(&first).await.unwrap();
        store.import_calibrations(&first).await.unwrap();
        assert_eq!(store.calibration_imports("top30").await.unwrap(), first);
        // Same key, new value: replaced, and now last in ingestion order.
        let changed = record("2001-01-29", 0.35);
        store
            .import_calibrations(std::slice::from_ref(&changed))
            .await
            .unwrap();
        let stored = store.calibration_imports("top30").await.unwrap();
        assert_eq!(stored, vec![first[1].clone(), changed]);
        assert!(
            store
                .has_day("top30", "2001-01-31".parse().unwrap())
                .await
                .unwrap()
        );
        assert!(
            !store
                .has_day("top30", "2001-02-01".parse().unwrap())
                .await
                .unwrap()
        );
    }

    #[tokio::test]
    async fn reviews_are_a_history_and_events_keep_their_kind() {
        let (store, _dir) = temp_store().await;
        store
            .import_calibrations(&[record("2001-02-18", 0.3)])
            .await
            .unwrap();
        let day = "2001-02-18".parse().unwrap();
        store
            .add_review("top30", day, true, "κ noisy", "ops")
            .await
            .unwrap();
        store
            .add_review("top30", day, false, "re-checked", "ops")
            .await
            .unwrap();
        let reviews = store.reviews("top30").await.unwrap();
        assert_eq!(reviews.len(), 2);
        assert!(reviews[0].excluded && !reviews[1].excluded);
        let event = Event {
            day,
            kind: EventKind::LensExchange,
            note: "new cone".into(),
            segments: true,
        };
        store.add_event("top30", &event).await.unwrap();
        assert_eq!(store.events("top30").await.unwrap()[0].event, event);
    }
}
