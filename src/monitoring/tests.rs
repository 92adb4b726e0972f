//! The forecast cache on a real SQLite file, with real adjustments of simulated paper days.

use std::time::Duration;

use chrono::NaiveDate;
use tokio_util::sync::CancellationToken;

use super::{ForecastRefresher, load};
use crate::adjust::{Calibration, PointSelection, direct_georeferencing};
use crate::flight::{FlightDefaults, parse_flight};
use crate::queue::runner::run_engine;
use crate::simulate::{GnssInsNoise, PaperOptions, paper_days};
use crate::stability::{Event, EventKind, forecast_calibrations};
use crate::store::testing::temp_store;
use crate::store::{IngestOutcome, NewFlight, ResultColumns, Store};

const INSTALLATION: &str = "rmk-top30";

/// Posts, adjusts and stores `n` simulated paper days; returns their days in order.
async fn store_days(store: &Store, n: usize) -> Vec<NaiveDate> {
    let options = PaperOptions {
        installation: INSTALLATION.to_string(),
        // Every day as good as its documents say, so that no flag excludes one.
        gnss_ins_noise: GnssInsNoise::Fixed {
            position_m: [0.05; 3],
            attitude_gon: [0.003; 3],
        },
        kappa_jump: false,
        ..PaperOptions::default()
    };
    let mut days = Vec::new();
    for sim in paper_days(&options, n, 7) {
        let document = serde_json::to_vec(&sim.document).unwrap();
        let sha = crate::settings::sha256_hex(&document);
        let day: NaiveDate = sim.document.day.parse().unwrap();
        let flight = NewFlight {
            installation: INSTALLATION,
            flight_id: &sim.document.flight_id,
            day,
            angle_unit: "gon",
            document: &document,
            sha256: &sha,
        };
        let IngestOutcome::Queued(_) = store.ingest_flight(&flight, 1000, 1).await.unwrap() else {
            panic!("not queued")
        };
        let job = store.claim_job().await.unwrap().unwrap();
        let result = run_engine(&job, &FlightDefaults::default()).unwrap();
        let columns = ResultColumns::from_result(&result).unwrap();
        let json = serde_json::to_string(&result).unwrap();
        assert!(store.complete_job(job.id, &columns, &json).await.unwrap());
        days.push(day);
    }
    days
}

/// The boresight each stored day's forecast applied, by day.
async fn applied(store: &Store) -> Vec<(NaiveDate, Option<[f64; 3]>, Option<[f64; 3]>)> {
    let inputs = load(store, INSTALLATION, &FlightDefaults::default())
        .await
        .unwrap()
        .unwrap();
    inputs
        .records
        .iter()
        .map(|r| (r.day, r.dg_forecast_boresight_rad, r.dg_forecast_rms_m))
        .collect()
}

#[tokio::test]
async fn forecasts_apply_each_segments_calibration_and_are_computed_once() {
    let (store, _dir) = temp_store().await;
    let days = store_days(&store, 6).await;
    let refresher =
        ForecastRefresher::new(store.clone(), FlightDefaults::default(), Default::default());

    let first = refresher.refresh_now(INSTALLATION).await.unwrap();
    assert_eq!(first.computed, 6);
    assert!(first.recommendation_issued);
    let inputs = load(&store, INSTALLATION, &FlightDefaults::default())
        .await
        .unwrap()
        .unwrap();
    let (report, calibrations) = forecast_calibrations(
        &inputs.records,
        &inputs.reviews,
        &inputs.events,
        &inputs.options(None, None, None),
    );
    let mean = calibrations.for_day(days[0]).unwrap();
    // The calibration applied is the recommendation (report unit gon, rounded to 12 digits).
    let recommended = report.recommended.boresight.as_ref().unwrap().as_array();
    for (i, r) in recommended.iter().enumerate() {
        assert!((r.value * inputs.unit.to_rad() - mean[i]).abs() < 1e-12);
    }
    // Each RMS is that of an independent intersection with the same calibration.
    let calibration = Calibration {
        boresight_rad: mean,
        ..Default::default()
    };
    let rows = store.day_record_rows(INSTALLATION).await.unwrap();
    let ids: Vec<i64> = rows.iter().map(|r| r.result).collect();
    let documents = store.result_documents(&ids).await.unwrap();
    assert_eq!(documents.len(), 6);
    assert_eq!(
        rows.iter().map(|r| r.record.clone()).collect::<Vec<_>>(),
        inputs.records
    );
    for row in &rows {
        let record = &row.record;
        assert_eq!(record.dg_forecast_boresight_rad, Some(mean));
        let (_, document) = documents.iter().find(|(id, _)| *id == row.result).unwrap();
        let flight = parse_flight(document, &FlightDefaults::default()).unwrap();
        let direct =
            direct_georeferencing(&flight, &calibration, PointSelection::AllGroundPoints).rms_m;
        assert_eq!(record.dg_forecast_rms_m, direct, "{}", record.day);
        assert!(direct.is_some());
    }

    // Nothing moved: nothing to compute, nothing to issue.
    let again = refresher.refresh_now(INSTALLATION).await.unwrap();
    assert_eq!(again.computed, 0);
    assert!(!again.recommendation_issued);

    // A re-mounting on the fourth day: the days before keep the first segment's calibration,
    // the days from it on get the new segment's.
    store
        .add_event(
            INSTALLATION,
            &Event {
                day: days[3],
                kind: EventKind::Remount,
                note: "IMU re-mounted".into(),
                segments: true,
            },
        )
        .await
        .unwrap();
    let segmented = refresher.refresh_now(INSTALLATION).await.unwrap();
    assert_eq!(segmented.computed, 6);
    assert!(segmented.recommendation_issued);
    let rows = applied(&store).await;
    let before = rows[0].1.unwrap();
    let after = rows[3].1.unwrap();
    assert!(rows[..3].iter().all(|r| r.1 == Some(before)));
    assert!(rows[3..].iter().all(|r| r.1 == Some(after)));
    assert!(
        before.iter().zip(&after).any(|(a, b)| (a - b).abs() > 1e-7),
        "{before:?} {after:?}"
    );

    // The new segment's days all excluded: no calibration to apply there, forecasts dropped.
    for day in &days[3..] {
        store
            .add_review(INSTALLATION, *day, true, "test", "reviewer")
            .await
            .unwrap();
    }
    let excluded = refresher.refresh_now(INSTALLATION).await.unwrap();
    assert_eq!(excluded.cleared, 3);
    assert_eq!(excluded.computed, 0, "the first segment did not move");
    let rows = applied(&store).await;
    assert!(rows[3..].iter().all(|r| r.1.is_none() && r.2.is_none()));
    assert!(rows[..3].iter().all(|r| r.1 == Some(before)));
}

#[tokio::test]
async fn the_background_task_runs_after_a_change_and_reports_while_it_is_due() {
    let (store, _dir) = temp_store().await;
    store_days(&store, 2).await;
    let reports = super::ReportCache::default();
    let refresher =
        ForecastRefresher::new(store.clone(), FlightDefaults::default(), reports.clone());
    let guard = refresher.change(INSTALLATION);
    assert!(refresher.is_refreshing(INSTALLATION));
    assert!(!refresher.is_refreshing("another"));
    let cancel = CancellationToken::new();
    let task = tokio::spawn(refresher.clone().run(cancel.clone()));
    // Held guard: the change is not committed yet, nothing runs.
    tokio::time::sleep(Duration::from_millis(50)).await;
    assert!(applied(&store).await.iter().all(|r| r.1.is_none()));
    drop(guard);
    for _ in 0..500 {
        if !refresher.is_refreshing(INSTALLATION) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(!refresher.is_refreshing(INSTALLATION));
    assert!(applied(&store).await.iter().all(|r| r.1.is_some()));
    // The whole-history report of the new version is ready before anyone asks.
    let version = store.stability_version(INSTALLATION).await.unwrap();
    for _ in 0..500 {
        if reports.holds(INSTALLATION, version, Default::default()) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert!(reports.holds(INSTALLATION, version, Default::default()));
    cancel.cancel();
    tokio::time::timeout(Duration::from_secs(5), task)
        .await
        .unwrap()
        .unwrap();
}

#[tokio::test]
async fn results_from_before_the_day_records_are_filled_in_at_start() {
    let (store, _dir) = temp_store().await;
    store_days(&store, 3).await;
    let before = applied(&store).await;
    store.execute_raw("delete from day_records").await.unwrap();
    assert!(applied(&store).await.is_empty());
    assert_eq!(store.backfill_day_records().await.unwrap(), 3);
    assert_eq!(store.backfill_day_records().await.unwrap(), 0);
    assert_eq!(applied(&store).await, before);
    // Records of another layout are not decoded as this one: rebuilt from their results.
    store
        .execute_raw("update day_records set format = format + 1")
        .await
        .unwrap();
    assert!(applied(&store).await.is_empty());
    assert_eq!(store.backfill_day_records().await.unwrap(), 3);
    assert_eq!(applied(&store).await, before);
}

#[tokio::test]
async fn the_report_cache_follows_every_write_through_the_stability_version() {
    use super::{ReportCache, ReportQuery};
    use std::sync::Arc;

    let (store, _dir) = temp_store().await;
    let days = store_days(&store, 3).await;
    let defaults = FlightDefaults::default();
    let cache = ReportCache::default();
    let all = ReportQuery {
        from: None,
        to: None,
        window_days: None,
    };
    let report = |cache: ReportCache, query: ReportQuery| {
        let store = store.clone();
        let defaults = defaults.clone();
        async move {
            cache
                .report(&store, INSTALLATION, &defaults, query)
                .await
                .unwrap()
                .unwrap()
        }
    };
    let version = std::cell::Cell::new(store.stability_version(INSTALLATION).await.unwrap());
    assert!(version.get() > 0, "results move it");
    let first = report(cache.clone(), all).await;
    assert!(Arc::ptr_eq(&first, &report(cache.clone(), all).await));
    let ranged = ReportQuery {
        from: Some(days[1]),
        ..all
    };
    assert_eq!(report(cache.clone(), ranged).await.days.len(), 2);
    assert!(Arc::ptr_eq(&first, &report(cache.clone(), all).await));

    let moved = async |what: &str| {
        let now = store.stability_version(INSTALLATION).await.unwrap();
        assert!(now > version.get(), "{what} did not move the version");
        version.set(now);
    };
    store
        .add_review(INSTALLATION, days[0], true, "cloud shadow", "reviewer")
        .await
        .unwrap();
    moved("a review").await;
    let reviewed = report(cache.clone(), all).await;
    assert!(!Arc::ptr_eq(&first, &reviewed));
    assert!(reviewed.days[0].excluded);
    assert!(reviewed.days[0].review.is_some());

    store
        .add_event(
            INSTALLATION,
            &Event {
                day: days[2],
                kind: EventKind::Firmware,
                note: "INS firmware 2.1".into(),
                segments: false,
            },
        )
        .await
        .unwrap();
    moved("an event").await;
    assert_eq!(report(cache.clone(), all).await.events.len(), 1);

    let import = crate::stability::DayRecord {
        installation: INSTALLATION.into(),
        day: "2001-04-02".parse().unwrap(),
        source: "archive".into(),
        boresight_rad: [0.0076, 0.001, -0.002],
        ..Default::default()
    };
    store
        .import_calibrations(std::slice::from_ref(&import))
        .await
        .unwrap();
    moved("an import").await;
    // The same import again writes nothing: the cached report stays valid.
    store.import_calibrations(&[import]).await.unwrap();
    assert_eq!(
        store.stability_version(INSTALLATION).await.unwrap(),
        version.get()
    );
    assert_eq!(report(cache.clone(), all).await.days.len(), 4);

    let refresher = ForecastRefresher::new(store.clone(), defaults.clone(), Default::default());
    refresher.refresh_now(INSTALLATION).await.unwrap();
    moved("the forecasts").await;
    assert!(
        report(cache.clone(), all)
            .await
            .days
            .iter()
            .any(|d| d.dg_forecast_rms_m.is_some())
    );
}

#[tokio::test]
async fn an_installation_that_asks_gets_the_mean_vertical_offset_recommended() {
    use super::{ReportCache, ReportQuery};

    let (store, _dir) = temp_store().await;
    store_days(&store, 4).await;
    let defaults = FlightDefaults::default();
    let cache = ReportCache::default();
    let report = async || {
        cache
            .report(&store, INSTALLATION, &defaults, ReportQuery::default())
            .await
            .unwrap()
            .unwrap()
    };
    assert!(report().await.recommended.vertical_offset_m.is_none());
    let mut settings = store
        .get_installation(INSTALLATION)
        .await
        .unwrap()
        .unwrap()
        .settings;
    settings.recommend_vertical_offset = true;
    store
        .put_installation(INSTALLATION, &settings)
        .await
        .unwrap();
    // The settings change moves the version: the cached report is not served again.
    let recommended = report().await.recommended.clone();
    let c0 = recommended.vertical_offset_m.expect("asked for");
    assert_eq!(c0.n, recommended.days.len());
    // The simulator plants c0 of 12–40 cm; the mean of the days is in that range.
    assert!((0.1..0.45).contains(&c0.value), "{c0:?}");
}
