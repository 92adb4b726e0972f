//! Issue 4's targets against the real SQLite database: the stability report of ten years of
//! daily calibrations (3650 days) under 50 ms, the series query under 10 ms.
//!
//! Set-up (timed once, printed): 3650 simulated paper days (eight table rows, many seeds, one
//! calendar day each from 2015-01-01, a re-mounting after 2000 days) adjusted by the engine on
//! all cores, stored through the store's own ingest/claim/complete path into an SQLite file,
//! the DG forecasts computed by the background refresher's unit of work; then the real server
//! on that file. Measured: the store read; the report and the series without the report cache
//! (what the first read after a change costs); HTTP GETs of the report, its CSV and the series
//! as a dashboard makes them (the server's cache answers while nothing changes, after one
//! query of the installation's stability version).
//!
//! `cargo bench --bench stability_store`; `DGCAL_BENCH_DAYS=365` for a quicker run,
//! `DGCAL_BENCH_DB=FILE` to keep the database (a FILE that exists is measured without seeding),
//! `BENCH_POSTGRES_URL=postgres://…` to measure the same on PostgreSQL (an empty database is
//! seeded, a seeded one measured as it is).

// The service's allocator (src/main.rs), so that the figures are the service's.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::hint::black_box;
use std::time::Instant;

use chrono::{Days, NaiveDate};
use criterion::{Criterion, criterion_group, criterion_main};
use rayon::prelude::*;
use tokio_util::sync::CancellationToken;

use dgcal::app::Application;
use dgcal::flight::FlightDefaults;
use dgcal::monitoring::{ForecastRefresher, load};
use dgcal::queue::runner::run_engine;
use dgcal::settings::{Settings, sha256_hex};
use dgcal::simulate::{PaperOptions, paper_days};
use dgcal::stability::{Event, EventKind, RowRange, SeriesParameter};
use dgcal::store::{IngestOutcome, NewFlight, ResultColumns, Store};

const INSTALLATION: &str = "bench-rmk-top30";

fn days() -> usize {
    std::env::var("DGCAL_BENCH_DAYS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3650)
}

/// The documents of `n` consecutive days.
fn documents(n: usize) -> Vec<(String, String, Vec<u8>)> {
    let options = PaperOptions {
        installation: INSTALLATION.to_string(),
        ..PaperOptions::default()
    };
    let start = NaiveDate::from_ymd_opt(2015, 1, 1).expect("valid date");
    (0..n.div_ceil(8))
        .into_par_iter()
        .flat_map_iter(|seed| {
            let options = options.clone();
            paper_days(&options, 8, seed as u64)
                .into_iter()
                .enumerate()
                .map(move |(k, sim)| (seed * 8 + k, sim))
        })
        .filter(|(i, _)| *i < n)
        .map(|(i, sim)| {
            let mut document = sim.document;
            let day = (start + Days::new(i as u64)).to_string();
            document.flight_id = format!("cal-{day}");
            document.day = day.clone();
            let bytes = serde_json::to_vec(&document).expect("serialisable");
            (document.flight_id, day, bytes)
        })
        .collect()
}

async fn seed(store: &Store, n: usize) {
    let started = Instant::now();
    let docs = documents(n);
    let made = started.elapsed();
    for (flight_id, day, bytes) in &docs {
        let sha = sha256_hex(bytes);
        let flight = NewFlight {
            installation: INSTALLATION,
            flight_id,
            day: day.parse().expect("ISO day"),
            angle_unit: "gon",
            document: bytes,
            sha256: &sha,
        };
        let outcome = store
            .ingest_flight(&flight, u64::MAX, 1)
            .await
            .expect("ingest");
        assert!(matches!(outcome, IngestOutcome::Queued(_)));
    }
    let ingested = started.elapsed();
    let mut jobs = Vec::with_capacity(n);
    while let Some(job) = store.claim_job().await.expect("claim") {
        jobs.push(job);
    }
    let defaults = FlightDefaults::default();
    let results: Vec<_> = jobs
        .par_iter()
        .map(|job| {
            let result = run_engine(job, &defaults).expect("adjusts");
            let columns = ResultColumns::from_result(&result).expect("columns");
            (
                job.id,
                columns,
                serde_json::to_string(&result).expect("json"),
            )
        })
        .collect();
    let adjusted = started.elapsed();
    for (id, columns, json) in &results {
        assert!(store.complete_job(*id, columns, json).await.expect("store"));
    }
    let stored = started.elapsed();
    let start = NaiveDate::from_ymd_opt(2015, 1, 1).expect("valid date");
    store
        .add_event(
            INSTALLATION,
            &Event {
                day: start + Days::new(2000),
                kind: EventKind::Remount,
                note: "IMU re-mounted".into(),
                segments: true,
            },
        )
        .await
        .expect("event");
    let refresher = ForecastRefresher::new(store.clone(), defaults, Default::default());
    let before = Instant::now();
    let outcome = refresher.refresh_now(INSTALLATION).await.expect("refresh");
    let refreshed = before.elapsed();
    let before = Instant::now();
    let again = refresher.refresh_now(INSTALLATION).await.expect("refresh");
    eprintln!(
        "seeded {n} days: documents {:.1} s, ingest {:.1} s, adjust {:.1} s, store {:.1} s; \
         forecasts of all days {:.2} s ({} computed); a refresh with nothing moved {:.1} ms",
        made.as_secs_f64(),
        (ingested - made).as_secs_f64(),
        (adjusted - ingested).as_secs_f64(),
        (stored - adjusted).as_secs_f64(),
        refreshed.as_secs_f64(),
        outcome.computed,
        before.elapsed().as_secs_f64() * 1e3,
    );
    assert_eq!(again.computed, 0);
}

fn bench(c: &mut Criterion) {
    let n = days();
    let dir = tempfile::tempdir().expect("temp dir");
    let mut settings = Settings::defaults();
    settings.listen = "127.0.0.1:0".parse().expect("address");
    // DGCAL_BENCH_DB=FILE keeps the database for inspection (and measures it again next time).
    let file = std::env::var_os("DGCAL_BENCH_DB")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| dir.path().join("bench.sqlite3"));
    settings.database_url = format!("sqlite://{}", file.display());
    // BENCH_POSTGRES_URL=postgres://… measures the same on PostgreSQL (issue 13): an empty
    // database is seeded, a seeded one measured as it is.
    let postgres = std::env::var("BENCH_POSTGRES_URL")
        .ok()
        .filter(|u| !u.is_empty());
    if let Some(url) = &postgres {
        settings.database_url.clone_from(url);
    }
    settings.workers = 1;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("runtime");
    // An existing DGCAL_BENCH_DB is measured as it is (profiling without seeding again).
    let exists = postgres.is_none() && file.exists();
    let store = rt.block_on(async {
        let store = Store::connect(&settings.database_url)
            .await
            .expect("database");
        let reuse = exists || (postgres.is_some() && store.count_flights().await.unwrap_or(0) > 0);
        if reuse {
            // As the server does at start-up: records of an older layout are derived again
            // from their results, and their forecasts computed again.
            let backfilled = store.backfill_day_records().await.expect("backfill");
            let refresher = ForecastRefresher::new(
                store.clone(),
                FlightDefaults::default(),
                Default::default(),
            );
            let refreshed = refresher.refresh_now(INSTALLATION).await.expect("refresh");
            eprintln!(
                "measuring the existing {} ({backfilled} day records derived again, {} forecasts)",
                settings.database_url, refreshed.computed
            );
        } else {
            seed(&store, n).await;
        }
        store
    });
    let defaults = FlightDefaults::default();

    let mut group = c.benchmark_group(format!("stability_{n}_days"));
    group.sample_size(30);
    group.bench_function("store_read", |b| {
        b.iter(|| {
            rt.block_on(store.day_records(INSTALLATION))
                .map(|d| d.len())
        })
    });
    // The parts of a cache miss: the whole read, the analysis of what was read, and the
    // report's serialisation.
    let inputs = rt
        .block_on(load(&store, INSTALLATION, &defaults))
        .expect("read")
        .expect("installation");
    group.bench_function("load", |b| {
        b.iter(|| {
            rt.block_on(load(&store, INSTALLATION, &defaults))
                .map(|i| i.map(|i| i.records.len()))
        })
    });
    let options = inputs.options(None, None, None);
    group.bench_function("analyse", |b| {
        b.iter(|| inputs.report(black_box(&options)).days.len())
    });
    let report = inputs.report(&options);
    eprintln!(
        "the report: {} days, {} flags on {} of them, {} excluded",
        report.days.len(),
        report.days.iter().map(|d| d.flags.len()).sum::<usize>(),
        report.days.iter().filter(|d| !d.flags.is_empty()).count(),
        report.days.iter().filter(|d| d.excluded).count(),
    );
    group.bench_function("serialise_report", |b| {
        b.iter(|| serde_json::to_vec(black_box(&report)).map(|v| v.len()))
    });
    // What a cache miss costs (the first read after a change): read, analyse, serialise.
    let uncached = |series_of: Option<&'static str>| {
        rt.block_on(async {
            let inputs = load(&store, INSTALLATION, &defaults)
                .await
                .expect("read")
                .expect("installation");
            let options = inputs.options(None, None, None);
            match series_of {
                None => serde_json::to_vec(black_box(&inputs.report(&options))),
                // What the server does without the report: the series from the analysis.
                Some(parameter) => serde_json::to_vec(&inputs.series(
                    &options,
                    SeriesParameter::parse(parameter).expect("parameter"),
                    RowRange::default(),
                )),
            }
            .map(|v| v.len())
        })
    };
    group.bench_function("report_uncached", |b| b.iter(|| uncached(None)));
    group.bench_function("series_uncached", |b| {
        b.iter(|| uncached(Some("boresight.kappa")))
    });

    let shutdown = CancellationToken::new();
    let (addr, server) = rt.block_on(async {
        let app = Application::build(settings.clone()).await.expect("app");
        let addr = app.local_addr().expect("address");
        (addr, tokio::spawn(app.run(shutdown.clone())))
    });
    let client = reqwest::Client::new();
    let rt = &rt;
    let get = |path: String, accept: &'static str| {
        let client = client.clone();
        let url = format!("http://{addr}{path}");
        move || {
            rt.block_on(async {
                let response = client
                    .get(&url)
                    .header("accept", accept)
                    .send()
                    .await
                    .expect("request");
                assert!(response.status().is_success(), "{}", response.status());
                response.bytes().await.expect("body").len()
            })
        }
    };
    let base = format!("/v1/installations/{INSTALLATION}");
    let report = get(format!("{base}/stability"), "application/json");
    group.bench_function("http_report_json", |b| b.iter(&report));
    let csv = get(format!("{base}/stability"), "text/csv");
    group.bench_function("http_report_csv", |b| b.iter(&csv));
    let rows = get(
        format!("{base}/series?parameter=boresight.kappa"),
        "application/json",
    );
    group.bench_function("http_series", |b| b.iter(&rows));
    let year = get(
        format!("{base}/series?parameter=boresight.kappa&from=2024-01-01&to=2024-12-31"),
        "application/json",
    );
    group.bench_function("http_series_one_year", |b| b.iter(&year));
    group.finish();
    shutdown.cancel();
    rt.block_on(server)
        .expect("server task")
        .expect("server ran");
}

criterion_group!(benches, bench);
criterion_main!(benches);
