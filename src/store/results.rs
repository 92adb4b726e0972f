//! Results: the columns the reports query, the whole api-v1 document beside them, one row per
//! succeeded job so that reruns keep the history.

use serde::Serialize;
use sqlx::Row;

use super::dialect::{WritePool, on_backend};
use super::jobs::JobId;
use super::{Store, StoreError, triple};
use crate::adjust::AdjustmentResult;
use crate::adjust::result::{Estimate, TestedEstimate};
use crate::flight::AngleUnit;

/// The queried figures of one result. Angles in `angle_unit`; `*_rad` in radians.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ResultColumns {
    pub angle_unit: String,
    pub converged: bool,
    pub iterations: i64,
    pub sigma0: f64,
    pub redundancy: i64,
    /// ω, φ, κ and their σ, `None` where the boresight was held.
    pub boresight: Option<[Estimate; 3]>,
    pub boresight_rad: Option<[Estimate; 3]>,
    /// Block position offsets a0, b0, c0 (m) where estimated.
    pub position_offsets: [Option<Estimate>; 3],
    pub eo_std_position_m: Option<[f64; 3]>,
    pub eo_std_attitude: Option<[f64; 3]>,
    pub dg_rms_m: Option<[f64; 3]>,
    pub integrated_rms_m: Option<[f64; 3]>,
    pub flagged_observations: i64,
    /// The stability analysis's record of the result (`day_records.rs`), encoded.
    pub day_record: Option<Vec<u8>>,
}

fn angle_unit(name: &str) -> Result<AngleUnit, StoreError> {
    match name {
        "gon" => Ok(AngleUnit::Gon),
        "deg" => Ok(AngleUnit::Deg),
        "rad" => Ok(AngleUnit::Rad),
        other => Err(StoreError::corrupt("result angle_unit", other)),
    }
}

fn estimate(t: &Option<TestedEstimate>) -> Option<Estimate> {
    t.as_ref().map(|t| Estimate {
        value: t.value,
        sigma: t.sigma,
    })
}

impl ResultColumns {
    /// Picks the report figures out of a result.
    pub fn from_result(r: &AdjustmentResult) -> Result<Self, StoreError> {
        let to_rad = angle_unit(&r.angle_unit)?.to_rad();
        let boresight = r
            .boresight
            .as_ref()
            .filter(|b| !b.held)
            .map(|b| [b.omega, b.phi, b.kappa]);
        let block = r.position_offsets.iter().find(|g| g.group == "block");
        let eo = r.eo_differences.block.as_ref();
        Ok(Self {
            angle_unit: r.angle_unit.clone(),
            converged: r.converged,
            iterations: i64::from(r.iterations),
            sigma0: r.sigma0,
            redundancy: r.redundancy,
            boresight,
            boresight_rad: boresight.map(|b| {
                b.map(|e| Estimate {
                    value: e.value * to_rad,
                    sigma: e.sigma * to_rad,
                })
            }),
            position_offsets: block.map_or([None; 3], |g| {
                [estimate(&g.a0), estimate(&g.b0), estimate(&g.c0)]
            }),
            eo_std_position_m: eo.and_then(|e| e.position_std_m),
            eo_std_attitude: eo.and_then(|e| e.attitude_std),
            dg_rms_m: r.check_points.direct_georeferencing.rms_m,
            integrated_rms_m: r.check_points.integrated.rms_m,
            flagged_observations: i64::try_from(r.flagged_observations.len()).unwrap_or(i64::MAX),
            day_record: super::day_records::encode_day_record(r)?,
        })
    }
}

/// One stored result, without the document: the history of a flight.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct ResultSummary {
    pub job: i64,
    pub created_at: String,
    pub angle_unit: String,
    pub converged: bool,
    pub sigma0: f64,
    /// [ω, φ, κ] in `angle_unit`, null where held.
    pub boresight: Option<[f64; 3]>,
    pub boresight_sigma: Option<[f64; 3]>,
}

fn value(e: Option<Estimate>) -> Option<f64> {
    e.map(|e| e.value)
}

fn sigma(e: Option<Estimate>) -> Option<f64> {
    e.map(|e| e.sigma)
}

impl Store {
    /// Commits a result and marks its job `succeeded`, in one transaction. Returns false (and
    /// stores nothing) where the job is no longer running: it was re-queued meanwhile and
    /// another run will store it.
    pub async fn complete_job(
        &self,
        id: JobId,
        columns: &ResultColumns,
        result_json: &str,
    ) -> Result<bool, StoreError> {
        on_backend!(self, |pool, sql| {
            self.faults.check(super::faults::FaultPoint::Complete)?;
            let mut tx = pool.begin_write().await?;
            let flight: Option<i64> = sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
                "update jobs set state = 'succeeded', error = null, lease_owner = null,
                 finished_at = {}
             where id = $1 and state = 'running' and lease_owner = $2 returning flight",
                sql.now
            )))
            .bind(id.0)
            .bind(&*self.instance)
            .fetch_optional(&mut *tx)
            .await?;
            let Some(flight) = flight else {
                return Ok(false);
            };
            let b = columns.boresight.map_or([None; 3], |b| b.map(Some));
            let br = columns.boresight_rad.map_or([None; 3], |b| b.map(Some));
            let [a0, b0, c0] = columns.position_offsets;
            let eo_p = columns.eo_std_position_m.map_or([None; 3], |v| v.map(Some));
            let eo_a = columns.eo_std_attitude.map_or([None; 3], |v| v.map(Some));
            let dg = columns.dg_rms_m.map_or([None; 3], |v| v.map(Some));
            let int = columns.integrated_rms_m.map_or([None; 3], |v| v.map(Some));
            let row = sqlx::query(
            "insert into results (job, flight, angle_unit, converged, iterations, sigma0, redundancy,
                 boresight_omega, boresight_phi, boresight_kappa,
                 boresight_omega_sigma, boresight_phi_sigma, boresight_kappa_sigma,
                 boresight_omega_rad, boresight_phi_rad, boresight_kappa_rad,
                 boresight_omega_sigma_rad, boresight_phi_sigma_rad, boresight_kappa_sigma_rad,
                 a0, a0_sigma, b0, b0_sigma, c0, c0_sigma,
                 eo_std_x_m, eo_std_y_m, eo_std_z_m, eo_std_omega, eo_std_phi, eo_std_kappa,
                 dg_rms_x_m, dg_rms_y_m, dg_rms_z_m,
                 integrated_rms_x_m, integrated_rms_y_m, integrated_rms_z_m,
                 flagged_observations, result)
             values ($1, $2, $3, $4, $5, $6, $7,  $8, $9, $10, $11, $12, $13,  $14, $15, $16, $17, $18, $19,  $20, $21, $22, $23, $24, $25,
                     $26, $27, $28, $29, $30, $31,  $32, $33, $34,  $35, $36, $37,  $38, $39)
             returning id",
        )
        .bind(id.0)
        .bind(flight)
        .bind(&columns.angle_unit)
        .bind(i64::from(columns.converged))
        .bind(columns.iterations)
        .bind(columns.sigma0)
        .bind(columns.redundancy)
        .bind(value(b[0]))
        .bind(value(b[1]))
        .bind(value(b[2]))
        .bind(sigma(b[0]))
        .bind(sigma(b[1]))
        .bind(sigma(b[2]))
        .bind(value(br[0]))
        .bind(value(br[1]))
        .bind(value(br[2]))
        .bind(sigma(br[0]))
        .bind(sigma(br[1]))
        .bind(sigma(br[2]))
        .bind(value(a0))
        .bind(sigma(a0))
        .bind(value(b0))
        .bind(sigma(b0))
        .bind(value(c0))
        .bind(sigma(c0))
        .bind(eo_p[0])
        .bind(eo_p[1])
        .bind(eo_p[2])
        .bind(eo_a[0])
        .bind(eo_a[1])
        .bind(eo_a[2])
        .bind(dg[0])
        .bind(dg[1])
        .bind(dg[2])
        .bind(int[0])
        .bind(int[1])
        .bind(int[2])
        .bind(columns.flagged_observations)
        .bind(result_json)
        .fetch_one(&mut *tx)
        .await?;
            let result: i64 = row.try_get("id")?;
            super::day_records::insert_day_record!(tx, result, columns.day_record.as_deref())
                .await?;
            tx.commit().await?;
            Ok(true)
        })
    }

    /// The latest result of a flight (its full api-v1 JSON) and the job that made it.
    pub async fn latest_result(
        &self,
        installation: &str,
        flight_id: &str,
    ) -> Result<Option<(JobId, String)>, StoreError> {
        on_backend!(self, |pool, sql| {
            let row = sqlx::query(
                "select r.job, r.result from results r join flights f on f.id = r.flight
             where f.installation = $1 and f.flight_id = $2 order by r.id desc limit 1",
            )
            .bind(installation)
            .bind(flight_id)
            .fetch_optional(pool)
            .await?;
            row.map(|r| Ok((JobId(r.try_get("job")?), r.try_get("result")?)))
                .transpose()
        })
    }

    /// The result a given job produced.
    pub async fn job_result(&self, job: JobId) -> Result<Option<String>, StoreError> {
        on_backend!(self, |pool, sql| {
            Ok(
                sqlx::query_scalar("select result from results where job = $1")
                    .bind(job.0)
                    .fetch_optional(pool)
                    .await?,
            )
        })
    }

    /// Every result of a flight, oldest first.
    pub async fn result_history(
        &self,
        installation: &str,
        flight_id: &str,
    ) -> Result<Vec<ResultSummary>, StoreError> {
        on_backend!(self, |pool, sql| {
            let rows = sqlx::query(
                "select r.* from results r join flights f on f.id = r.flight
             where f.installation = $1 and f.flight_id = $2 order by r.id",
            )
            .bind(installation)
            .bind(flight_id)
            .fetch_all(pool)
            .await?;
            rows.iter()
                .map(|r| {
                    Ok(ResultSummary {
                        job: r.try_get("job")?,
                        created_at: r.try_get("created_at")?,
                        angle_unit: r.try_get("angle_unit")?,
                        converged: r.try_get::<i64, _>("converged")? != 0,
                        sigma0: r.try_get("sigma0")?,
                        boresight: triple(
                            r,
                            ["boresight_omega", "boresight_phi", "boresight_kappa"],
                        )?,
                        boresight_sigma: triple(
                            r,
                            [
                                "boresight_omega_sigma",
                                "boresight_phi_sigma",
                                "boresight_kappa_sigma",
                            ],
                        )?,
                    })
                })
                .collect()
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::adjust::result::*;
    use crate::store::IngestOutcome;
    use crate::store::flights::tests::new_flight;
    use crate::store::testing::temp_store;

    /// A result with every queried figure set to a distinct value.
    pub fn sample_result(kappa_gon: f64) -> AdjustmentResult {
        let e = |value, sigma| Estimate { value, sigma };
        let t = |value, sigma| TestedEstimate {
            value,
            sigma,
            significant: true,
            eliminated: false,
            t: value / sigma,
            held: false,
        };
        AdjustmentResult {
            format: "dgcal.result/1".into(),
            flight_id: "f1".into(),
            installation: "top30".into(),
            day: "2001-01-29".into(),
            angle_unit: "gon".into(),
            converged: true,
            iterations: 4,
            sigma0: 1.02,
            redundancy: 412,
            sigma0_test: Sigma0Test {
                statistic: 1.0,
                lower: 0.9,
                upper: 1.1,
                level: 0.05,
                passed: true,
            },
            observations: ObservationCounts::default(),
            boresight: Some(Boresight {
                omega: e(0.01, 0.001),
                phi: e(-0.02, 0.002),
                kappa: e(kappa_gon, 0.003),
                held: false,
            }),
            position_offsets: vec![PositionOffsetGroup {
                group: "block".into(),
                c0: Some(t(0.12, 0.02)),
                ..Default::default()
            }],
            attitude_offsets: vec![],
            attitude_drifts: vec![],
            lever_arm: None,
            self_calibration: SelfCalibrationResult::default(),
            calibration_correlation: CalibrationCorrelation::default(),
            check_points: CheckPoints {
                direct_georeferencing: CheckPointSet {
                    rms_m: Some([0.2, 0.3, 0.4]),
                    points: vec![],
                },
                integrated: CheckPointSet {
                    rms_m: Some([0.05, 0.06, 0.07]),
                    points: vec![],
                },
            },
            eo_differences: EoDifferences {
                available: true,
                block: Some(EoDifferenceStats {
                    n: 14,
                    position_mean_m: Some([0.0; 3]),
                    position_std_m: Some([0.1, 0.11, 0.12]),
                    attitude_mean: Some([0.0; 3]),
                    attitude_std: Some([0.004, 0.005, 0.006]),
                }),
                ..Default::default()
            },
            flagged_observations: vec![FlaggedObservation {
                group: "image".into(),
                exposure: Some("1001".into()),
                point: Some("GCP07".into()),
                component: Some("x".into()),
                normalized_residual: 4.5,
                removed: true,
            }],
            warnings: vec![],
            variance_components: vec![],
            reliability: Reliability::default(),
            exposures: vec![],
            object_points: vec![],
            object_points_detail: None,
            object_point_summary: None,
            convergence: Convergence {
                reason: "step".into(),
                measured: 1e-9,
                threshold: 1e-8,
                history: vec![],
                adjustments: 1,
            },
            frame: None,
            robust: None,
        }
    }

    #[test]
    fn columns_convert_the_boresight_to_radians() {
        let c = ResultColumns::from_result(&sample_result(200.0)).unwrap();
        let rad = c.boresight_rad.unwrap();
        // 200 gon = π.
        assert!((rad[2].value - std::f64::consts::PI).abs() < 1e-12);
        assert!((rad[2].sigma - 0.003 * std::f64::consts::PI / 200.0).abs() < 1e-15);
        assert_eq!(c.position_offsets[2].unwrap().value, 0.12);
        assert!(c.position_offsets[0].is_none());
        assert_eq!(c.eo_std_attitude, Some([0.004, 0.005, 0.006]));
        assert_eq!(c.flagged_observations, 1);
    }

    #[tokio::test]
    async fn completion_keeps_history_and_the_latest_wins() {
        let (store, _dir) = temp_store().await;
        let IngestOutcome::Queued(first) = store
            .ingest_flight(&new_flight("f1", "2001-01-29", b"{}", "aa"), 10, 3)
            .await
            .unwrap()
        else {
            panic!()
        };
        assert!(store.latest_result("top30", "f1").await.unwrap().is_none());
        let job = store.claim_job().await.unwrap().unwrap();
        let r1 = sample_result(0.1);
        let json1 = serde_json::to_string(&r1).unwrap();
        assert!(
            store
                .complete_job(job.id, &ResultColumns::from_result(&r1).unwrap(), &json1)
                .await
                .unwrap()
        );
        // Completing twice stores nothing the second time.
        assert!(
            !store
                .complete_job(job.id, &ResultColumns::from_result(&r1).unwrap(), &json1)
                .await
                .unwrap()
        );

        let IngestOutcome::Queued(second) = store
            .enqueue_rerun("top30", "f1", None, 10, 3)
            .await
            .unwrap()
        else {
            panic!()
        };
        let job2 = store.claim_job().await.unwrap().unwrap();
        assert_eq!(job2.id, second);
        let r2 = sample_result(0.2);
        let json2 = serde_json::to_string(&r2).unwrap();
        store
            .complete_job(second, &ResultColumns::from_result(&r2).unwrap(), &json2)
            .await
            .unwrap();

        let (latest_job, latest) = store.latest_result("top30", "f1").await.unwrap().unwrap();
        assert_eq!((latest_job, latest), (second, json2));
        assert_eq!(store.job_result(first).await.unwrap(), Some(json1));
        let history = store.result_history("top30", "f1").await.unwrap();
        assert_eq!(
            history.iter().map(|h| h.job).collect::<Vec<_>>(),
            [first.0, second.0]
        );
        assert_eq!(history[1].boresight, Some([0.01, -0.02, 0.2]));
        assert_eq!(history[0].boresight_sigma, Some([0.001, 0.002, 0.003]));
        let (c0, dg_z, eo_kappa): (f64, f64, f64) = super::on_backend!(store, |pool, sql| {
            sqlx::query_as("select c0, dg_rms_z_m, eo_std_kappa from results where job = $1")
                .bind(first.0)
                .fetch_one(pool)
                .await
                .unwrap()
        });
        assert_eq!((c0, dg_z, eo_kappa), (0.12, 0.4, 0.006));
    }
}
