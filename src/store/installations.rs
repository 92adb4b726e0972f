//! Installations: created on first use, configured with `PUT /v1/installations/{name}`.

use serde::{Deserialize, Serialize};
use sqlx::Row;

use super::dialect::{StoreRow, WritePool, on_backend};
use super::{Store, StoreError};
use crate::flight::{
    AdjustmentDocument, AngleUnit, CameraDocument, FlightDefaults, FrameDocument, PriorSigmas,
    merge_adjustment,
};
use crate::stability::{AcceptanceSettings, AcceptanceThresholds, DisplayUnit};

/// What an installation's flights fall back on, and what it is.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InstallationSettings {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Default adjustment options (flight-v1.md `adjustment`), over the service's.
    #[serde(default)]
    #[schema(value_type = Object)]
    pub adjustment: AdjustmentDocument,
    /// Default a priori sigmas, over the service's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub priors: Option<PriorSettings>,
    /// The nominal camera of this mounting, for reference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub camera: Option<CameraDocument>,
    /// The installation this one replaces (re-mounting the IMU starts a new installation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supersedes: Option<String>,
    /// Recommend the mean vertical GNSS offset c0 beside the boresight (issue 4: "where the
    /// user asks"), over the accepted days that resolved it.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub recommend_vertical_offset: bool,
    /// The geodetic `frame` of this installation's flights where a document gives none
    /// (conventions.md, "Geodetic frames"); a flight's own `frame` wins.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub frame: Option<FrameDocument>,
    /// The unit every report, CSV, series and dashboard of this installation shows angles in
    /// (default gon), whatever unit its flights arrive in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub display_angle_unit: Option<DisplayUnit>,
    /// Acceptance thresholds (docs/stability.md, "Acceptance thresholds"); absent: σ0 ≤ 2 only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub acceptance: Option<AcceptanceSettings>,
}

/// A priori sigmas of the GNSS/INS observations where an exposure gives none.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PriorSettings {
    pub sigma_position_m: [f64; 3],
    /// In `angle_unit`.
    pub sigma_attitude: [f64; 3],
    #[schema(value_type = String)]
    pub angle_unit: AngleUnit,
}

impl InstallationSettings {
    /// The installation's settings over the service's defaults, field by field.
    pub fn flight_defaults(&self, service: &FlightDefaults) -> FlightDefaults {
        let priors = self.priors.map_or(service.priors, |p| PriorSigmas {
            position_m: p.sigma_position_m,
            attitude_rad: p.sigma_attitude.map(|s| s * p.angle_unit.to_rad()),
        });
        FlightDefaults {
            priors,
            adjustment: merge_adjustment(&self.adjustment, &service.adjustment),
            frame: self.frame.clone().or_else(|| service.frame.clone()),
        }
    }

    /// The unit its reports show angles in.
    pub fn display_unit(&self) -> DisplayUnit {
        self.display_angle_unit.unwrap_or_default()
    }

    /// Its acceptance thresholds in the analysis' units (the defaults where it sets none).
    pub fn acceptance_thresholds(&self) -> AcceptanceThresholds {
        self.acceptance.as_ref().map_or_else(
            AcceptanceThresholds::default,
            AcceptanceSettings::thresholds,
        )
    }
}

/// An installation as stored.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Installation {
    pub name: String,
    pub settings: InstallationSettings,
    /// Versions of the settings put so far (0: created by a flight, never configured).
    pub settings_revision: i64,
    pub created_at: String,
    pub updated_at: String,
    /// Flights posted for it.
    pub flights: i64,
}

/// One version of an installation's settings, as put.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct SettingsRevision {
    pub revision: i64,
    pub settings: InstallationSettings,
    /// The token's name, or "anonymous" on an open service.
    pub changed_by: String,
    pub changed_at: String,
}

const SELECT: &str = "select name, settings, created_at, updated_at,
        (select count(*) from flights f where f.installation = i.name) as flights,
        (select coalesce(max(revision), 0) from installation_settings_history h
         where h.installation = i.name) as settings_revision
    from installations i";

fn decode(row: &impl StoreRow) -> Result<Installation, StoreError> {
    let settings: String = row.col("settings")?;
    Ok(Installation {
        name: row.col("name")?,
        settings: serde_json::from_str(&settings)
            .map_err(|e| StoreError::corrupt("installation settings", e))?,
        settings_revision: row.col("settings_revision")?,
        created_at: row.col("created_at")?,
        updated_at: row.col("updated_at")?,
        flights: row.col("flights")?,
    })
}

impl Store {
    /// [`Self::put_installation_by`] on the service's own behalf (`changed_by` "dgcal").
    pub async fn put_installation(
        &self,
        name: &str,
        settings: &InstallationSettings,
    ) -> Result<Installation, StoreError> {
        self.put_installation_by(name, settings, "dgcal").await
    }

    /// Creates or replaces the settings of `name`, keeping the new version in its history
    /// with who put it. `supersedes` must name an existing installation other than `name`.
    pub async fn put_installation_by(
        &self,
        name: &str,
        settings: &InstallationSettings,
        changed_by: &str,
    ) -> Result<Installation, StoreError> {
        on_backend!(self, |pool, sql| {
            if settings.supersedes.as_deref() == Some(name) {
                return Err(StoreError::Constraint(
                    "an installation cannot supersede itself".into(),
                ));
            }
            let json = serde_json::to_string(settings)
                .map_err(|e| StoreError::corrupt("installation settings", e))?;
            let mut tx = pool.begin_write().await?;
            if let Some(previous) = &settings.supersedes {
                let exists: Option<i32> =
                    sqlx::query_scalar("select 1 from installations where name = $1")
                        .bind(previous)
                        .fetch_optional(&mut *tx)
                        .await?;
                if exists.is_none() {
                    return Err(StoreError::Constraint(format!(
                        "supersedes: no installation {previous:?}"
                    )));
                }
            }
            sqlx::query(sqlx::AssertSqlSafe(format!(
            "insert into installations (name, description, settings, supersedes) values ($1, $2, $3, $4)
             on conflict (name) do update set description = excluded.description,
                 settings = excluded.settings, supersedes = excluded.supersedes,
                 updated_at = {}",
            sql.now
        )))
        .bind(name)
        .bind(&settings.description)
        .bind(&json)
        .bind(&settings.supersedes)
        .execute(&mut *tx)
        .await?;
            sqlx::query(
            "insert into installation_settings_history (installation, revision, settings, changed_by)
             select $1, coalesce(max(revision), 0) + 1, $2, $3
             from installation_settings_history where installation = $1",
        )
        .bind(name)
        .bind(&json)
        .bind(changed_by)
        .execute(&mut *tx)
        .await?;
            let row = sqlx::query(sqlx::AssertSqlSafe(format!("{SELECT} where name = $1")))
                .bind(name)
                .fetch_one(&mut *tx)
                .await?;
            tx.commit().await?;
            decode(&row)
        })
    }

    pub async fn get_installation(&self, name: &str) -> Result<Option<Installation>, StoreError> {
        on_backend!(self, |pool, sql| {
            let row = sqlx::query(sqlx::AssertSqlSafe(format!("{SELECT} where name = $1")))
                .bind(name)
                .fetch_optional(pool)
                .await?;
            row.as_ref().map(decode).transpose()
        })
    }

    /// Every version of the settings of `name`, oldest first (empty where never put).
    pub async fn settings_history(&self, name: &str) -> Result<Vec<SettingsRevision>, StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query(
            "select revision, settings, changed_by, changed_at from installation_settings_history
             where installation = $1 order by revision",
        )
        .bind(name)
        .fetch_all(pool)
        .await?;
            rows.iter()
                .map(|r| {
                    let settings: String = r.try_get("settings")?;
                    Ok(SettingsRevision {
                        revision: r.try_get("revision")?,
                        settings: serde_json::from_str(&settings)
                            .map_err(|e| StoreError::corrupt("installation settings", e))?,
                        changed_by: r.try_get("changed_by")?,
                        changed_at: r.try_get("changed_at")?,
                    })
                })
                .collect()
        })
    }

    pub async fn list_installations(&self) -> Result<Vec<Installation>, StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query(sqlx::AssertSqlSafe(format!("{SELECT} order by name")))
                .fetch_all(pool)
                .await?;
            rows.iter().map(decode).collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flight::GroupMode;
    use crate::store::testing::temp_store;

    #[tokio::test]
    async fn put_get_list_and_supersede() {
        let (store, _dir) = temp_store().await;
        let top30 = InstallationSettings {
            description: Some("RMK Top30".into()),
            ..Default::default()
        };
        store
            .put_installation_by("top30", &top30, "ops")
            .await
            .unwrap();
        let top15 = InstallationSettings {
            description: Some("RMK Top15, IMU re-mounted".into()),
            supersedes: Some("top30".into()),
            adjustment: AdjustmentDocument {
                position_offsets: Some(GroupMode::Block),
                ..Default::default()
            },
            ..Default::default()
        };
        let stored = store
            .put_installation_by("top15", &top15, "ops")
            .await
            .unwrap();
        assert_eq!(stored.settings, top15);
        assert_eq!(stored.flights, 0);
        assert_eq!(stored.settings_revision, 1);
        let changed = InstallationSettings {
            display_angle_unit: Some(DisplayUnit::Arcsec),
            ..top15.clone()
        };
        let again = store
            .put_installation_by("top15", &changed, "lead")
            .await
            .unwrap();
        assert_eq!(again.settings_revision, 2);
        let history = store.settings_history("top15").await.unwrap();
        assert_eq!(
            history
                .iter()
                .map(|h| (h.revision, h.changed_by.as_str(), &h.settings))
                .collect::<Vec<_>>(),
            [(1, "ops", &top15), (2, "lead", &changed)]
        );
        let all = store.list_installations().await.unwrap();
        assert_eq!(
            all.iter().map(|i| i.name.as_str()).collect::<Vec<_>>(),
            ["top15", "top30"]
        );
        assert!(store.get_installation("nope").await.unwrap().is_none());

        let bad = InstallationSettings {
            supersedes: Some("unknown".into()),
            ..Default::default()
        };
        assert!(matches!(
            store.put_installation_by("x", &bad, "ops").await,
            Err(StoreError::Constraint(_))
        ));
        let own = InstallationSettings {
            supersedes: Some("x".into()),
            ..Default::default()
        };
        assert!(matches!(
            store.put_installation_by("x", &own, "ops").await,
            Err(StoreError::Constraint(_))
        ));
        assert!(store.get_installation("x").await.unwrap().is_none());
        assert!(
            store.settings_history("x").await.unwrap().is_empty(),
            "nothing half-stored"
        );
    }

    #[test]
    fn installation_defaults_win_over_the_service_field_by_field() {
        let service = FlightDefaults {
            priors: PriorSigmas::default(),
            frame: None,
            adjustment: AdjustmentDocument {
                position_offsets: Some(GroupMode::Strip),
                snooping: Some(true),
                ..Default::default()
            },
        };
        let inst = InstallationSettings {
            adjustment: AdjustmentDocument {
                position_offsets: Some(GroupMode::Block),
                ..Default::default()
            },
            priors: Some(PriorSettings {
                sigma_position_m: [0.05, 0.05, 0.1],
                sigma_attitude: [0.001; 3],
                angle_unit: AngleUnit::Deg,
            }),
            ..Default::default()
        };
        let d = inst.flight_defaults(&service);
        assert_eq!(d.adjustment.position_offsets, Some(GroupMode::Block));
        assert_eq!(d.adjustment.snooping, Some(true));
        assert_eq!(d.priors.position_m, [0.05, 0.05, 0.1]);
        assert!((d.priors.attitude_rad[2] - 0.001f64.to_radians()).abs() < 1e-18);
        assert_eq!(
            InstallationSettings::default().flight_defaults(&service),
            service
        );
    }
}
