//! The stability report of ten years of daily calibrations (3650 days), and the series of one
//! parameter from it.

use chrono::{Days, NaiveDate};
use criterion::{Criterion, criterion_group, criterion_main};
use dgcal::stability::{DayRecord, Event, EventKind, StabilityOptions, analyse, series};
use std::hint::black_box;

fn ten_years() -> (Vec<DayRecord>, Vec<Event>) {
    let gon = std::f64::consts::PI / 200.0;
    let start = NaiveDate::from_ymd_opt(2015, 1, 1).expect("valid date");
    let days = (0..3650u64)
        .map(|k| {
            // Deterministic pseudo-noise of a few mgon on each angle.
            let t = k as f64;
            let noise =
                [(t * 0.731).sin(), (t * 1.377).cos(), (t * 2.113).sin()].map(|v| v * 0.004);
            DayRecord {
                installation: "bench".into(),
                day: start + Days::new(k),
                flight_id: Some(format!("f{k}").into()),
                source: "dgcal".into(),
                boresight_rad: [0.4859 + noise[0], 0.0628 + noise[1], -0.1294 + noise[2]]
                    .map(|v| v * gon),
                boresight_sigma_rad: Some([0.002 * gon; 3]),
                eo_std_position_m: Some([0.18 + 0.02 * noise[0], 0.2, 0.12]),
                eo_std_attitude_rad: Some([0.005 * gon, 0.0055 * gon, (0.008 + noise[2]) * gon]),
                dg_forecast_rms_m: Some([0.13, 0.1, 0.42]),
                ..Default::default()
            }
        })
        .collect();
    let events = vec![Event {
        day: start + Days::new(2000),
        kind: EventKind::Remount,
        note: "remount".into(),
        segments: true,
    }];
    (days, events)
}

fn bench(c: &mut Criterion) {
    let (days, events) = ten_years();
    let options = StabilityOptions::default();
    c.bench_function("stability_report_3650_days", |b| {
        b.iter(|| analyse(black_box(&days), &[], black_box(&events), &options))
    });
    let report = analyse(&days, &[], &events, &options);
    c.bench_function("stability_report_3650_days_json", |b| {
        b.iter(|| serde_json::to_vec(black_box(&report)).map(|v| v.len()))
    });
    c.bench_function("series_3650_days", |b| {
        b.iter(|| series(black_box(&report), "boresight.kappa").map(|rows| rows.len()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
