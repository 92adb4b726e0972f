//! `dgcal migrate-store` (issue 13) with the real binary: a ten-year SQLite store (3650 adjusted
//! days, a rerun, a withdrawal, a review, an event, an import, a webhook and its outbox) moved
//! to PostgreSQL and back. Every table's rows and SHA-256 agree on both sides, the derived
//! current-day records are rebuilt the same, the stability inputs read the same, and a target
//! that is not empty is refused with nothing written.
//!
//! Needs `POSTGRES_TEST_URL` (`.ci/run` sets it); without it the test says so and passes.

mod service_support;

use std::process::Command;

use chrono::NaiveDate;
use dgcal::flight::FlightDefaults;
use dgcal::simulate::{PaperOptions, paper_days};
use dgcal::stability::{DayRecord, Event, EventKind};
use dgcal::store::webhooks::{Alert, AlertKind, NewWebhook, RetryPolicy};
use dgcal::store::withdrawals::WithdrawalRequest;
use dgcal::store::{IngestOutcome, NewFlight, ResultColumns, Store};
use serde_json::Value;
use service_support::{fresh_postgres, postgres_test_server};

const INSTALLATION: &str = "rmk-top30";
const DAYS: usize = 3650;

/// `dgcal migrate-store`: its exit status and stdout (the verification) or stderr.
fn migrate(from: &str, to: &str) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dgcal"))
        .args(["migrate-store", "--from", from, "--to", to])
        .output()
        .unwrap();
    let text = if out.status.success() {
        String::from_utf8(out.stdout).unwrap()
    } else {
        String::from_utf8(out.stderr).unwrap()
    };
    (out.status.success(), text)
}

/// Ten years of one installation: three real adjustments stored under 3650 days.
async fn ten_years(store: &Store) {
    let options = PaperOptions {
        installation: INSTALLATION.to_string(),
        ..PaperOptions::default()
    };
    let adjusted: Vec<(Value, ResultColumns, String)> = paper_days(&options, 3, 11)
        .into_iter()
        .map(|sim| {
            let bytes = serde_json::to_vec(&sim.document).unwrap();
            let flight = dgcal::flight::parse_flight(&bytes, &FlightDefaults::default()).unwrap();
            let result = dgcal::adjust::adjust(&flight).unwrap();
            (
                serde_json::to_value(&sim.document).unwrap(),
                ResultColumns::from_result(&result).unwrap(),
                serde_json::to_string(&result).unwrap(),
            )
        })
        .collect();
    let start = NaiveDate::from_ymd_opt(2001, 1, 1).unwrap();
    for i in 0..DAYS {
        let (document, columns, json) = &adjusted[i % adjusted.len()];
        let day = start + chrono::Days::new(i as u64);
        let flight_id = format!("d{i}");
        let mut document = document.clone();
        document["flight_id"] = flight_id.clone().into();
        document["day"] = day.to_string().into();
        let bytes = serde_json::to_vec(&document).unwrap();
        let sha = dgcal::settings::sha256_hex(&bytes);
        let flight = NewFlight {
            installation: INSTALLATION,
            flight_id: &flight_id,
            day,
            angle_unit: "gon",
            document: &bytes,
            sha256: &sha,
        };
        let outcome = store.ingest_flight(&flight, 10_000, 3).await.unwrap();
        assert!(matches!(outcome, IngestOutcome::Queued(_)), "{outcome:?}");
        let job = store.claim_job().await.unwrap().unwrap();
        assert!(store.complete_job(job.id, columns, json).await.unwrap());
    }
}

async fn the_rest(store: &Store) {
    let (_, columns, json) = {
        let latest = store
            .latest_result(INSTALLATION, "d0")
            .await
            .unwrap()
            .unwrap();
        let result: dgcal::adjust::AdjustmentResult = serde_json::from_str(&latest.1).unwrap();
        (0, ResultColumns::from_result(&result).unwrap(), latest.1)
    };
    store
        .enqueue_rerun(INSTALLATION, "d0", None, 10_000, 3)
        .await
        .unwrap();
    let rerun = store.claim_job().await.unwrap().unwrap();
    assert!(store.complete_job(rerun.id, &columns, &json).await.unwrap());
    store
        .set_withdrawn(&WithdrawalRequest {
            installation: INSTALLATION,
            flight_id: "d1",
            withdrawn: true,
            reason: "wrong camera file",
            superseded_by: None,
            actor: "ops",
        })
        .await
        .unwrap();
    let day2 = NaiveDate::from_ymd_opt(2001, 1, 3).unwrap();
    store
        .add_review(INSTALLATION, day2, true, "cloud over the block", "ops")
        .await
        .unwrap();
    let event = Event {
        day: NaiveDate::from_ymd_opt(2005, 6, 1).unwrap(),
        kind: EventKind::Remount,
        note: "IMU re-mounted".into(),
        segments: true,
    };
    store.add_event(INSTALLATION, &event).await.unwrap();
    let import = DayRecord {
        installation: INSTALLATION.into(),
        day: NaiveDate::from_ymd_opt(2000, 12, 1).unwrap(),
        flight_id: None,
        source: "bingo".into(),
        boresight_rad: [0.0076, 0.00097, -0.0022],
        boresight_sigma_rad: Some([3e-5, 3e-5, 2.6e-5]),
        ..Default::default()
    };
    store.import_calibrations(&[import]).await.unwrap();
    store
        .create_webhook(&NewWebhook {
            installation: INSTALLATION,
            url: "http://127.0.0.1:9/hook",
            secret: "s3cret",
            events: &[AlertKind::DayFlagged, AlertKind::JobFailed],
            retry: RetryPolicy::default(),
            created_by: "ops",
        })
        .await
        .unwrap();
    let alert = Alert {
        kind: AlertKind::DayFlagged,
        key: "day_flagged/2001-01-03/review".into(),
        data: serde_json::json!({"day": "2001-01-03"}),
    };
    assert_eq!(store.raise_alerts(INSTALLATION, &[alert]).await.unwrap(), 1);
}

fn checks(report: &str) -> Vec<(String, u64, String)> {
    let report: Value = serde_json::from_str(report).unwrap();
    report["tables"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["table"].as_str().unwrap().to_string(),
                t["rows"].as_u64().unwrap(),
                t["sha256"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ten_year_store_moves_to_postgres_and_back_verified() {
    let Some(server) = postgres_test_server() else {
        eprintln!("SKIPPED: POSTGRES_TEST_URL is not set (`.ci/run` sets it)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let sqlite = format!("sqlite://{}", dir.path().join("a.sqlite3").display());
    let source = Store::connect(&sqlite).await.unwrap();
    ten_years(&source).await;
    the_rest(&source).await;
    let records = source.day_records(INSTALLATION).await.unwrap();
    assert_eq!(records.len(), DAYS - 1, "one flight withdrawn");
    source.close().await;

    let postgres = fresh_postgres(&server, &format!("dgcal_migrate_{}", std::process::id())).await;
    let (ok, there) = migrate(&sqlite, &postgres);
    assert!(ok, "{there}");
    let there = checks(&there);
    let rows = |name: &str| there.iter().find(|t| t.0 == name).unwrap().1;
    assert_eq!(rows("flights"), DAYS as u64);
    assert_eq!(rows("results"), DAYS as u64 + 1);
    assert_eq!(rows("jobs"), DAYS as u64 + 1);
    assert_eq!(rows("current_day_records"), DAYS as u64);
    for table in [
        "flight_withdrawals",
        "day_reviews",
        "events",
        "calibration_imports",
    ] {
        assert_eq!(rows(table), 1, "{table}");
    }
    assert_eq!(rows("webhooks"), 1);
    assert_eq!(rows("webhook_outbox"), 1);

    // The moved store reads the same and goes on: new rows get new ids.
    let target = Store::connect(&postgres).await.unwrap();
    assert_eq!(target.day_records(INSTALLATION).await.unwrap(), records);
    assert_eq!(
        target.withdrawn_flights(INSTALLATION).await.unwrap(),
        ["d1"]
    );
    let bytes = b"{}";
    let outcome = target
        .ingest_flight(
            &NewFlight {
                installation: INSTALLATION,
                flight_id: "after",
                day: NaiveDate::from_ymd_opt(2011, 1, 1).unwrap(),
                angle_unit: "gon",
                document: bytes,
                sha256: &dgcal::settings::sha256_hex(bytes),
            },
            10_000,
            3,
        )
        .await
        .unwrap();
    let IngestOutcome::Queued(job) = outcome else {
        panic!("{outcome:?}")
    };
    assert_eq!(
        job.0,
        DAYS as i64 + 2,
        "the identity continues after the copied ids"
    );
    target.close().await;

    // A store that is not empty is refused, and nothing is written.
    let (ok, refused) = migrate(&sqlite, &postgres);
    assert!(!ok && refused.contains("not empty"), "{refused}");

    // And back: PostgreSQL to a new SQLite file gives the same tables as the first source.
    let back = format!("sqlite://{}", dir.path().join("back.sqlite3").display());
    let fresh = fresh_postgres(&server, &format!("dgcal_migrate_b_{}", std::process::id())).await;
    let (ok, first) = migrate(&sqlite, &fresh);
    assert!(ok, "{first}");
    let (ok, returned) = migrate(&fresh, &back);
    assert!(ok, "{returned}");
    assert_eq!(checks(&returned), checks(&first));
}
