//! Issue 12 on the pure analysis: the defaults policy (a failed σ0 test warns, a gross σ0 and
//! the boresight's reliability exclude), acceptance thresholds in any angle unit with the excess
//! they were passed by, and reports in the installation's display unit.

use chrono::{Days, NaiveDate};
use dgcal::stability::{
    AcceptanceSettings, AcceptanceThresholds, DayRecord, DisplayUnit, FlagKind, RowRange,
    SERIES_PARAMETERS, SeriesParameter, Sigma0Check, StabilityOptions, StabilityReport,
    TestedValue, analyse, render_csv, series, series_between, series_of,
};

const GON: f64 = std::f64::consts::PI / 200.0;
const ARCSEC: f64 = std::f64::consts::PI / 648_000.0;
/// The boresight of every synthetic day (gon), and the day-to-day noise pattern added to it.
const BORESIGHT_GON: [f64; 3] = [0.4859, 0.0628, -0.1294];
const NOISE_GON: [f64; 5] = [0.002, -0.001, 0.0015, -0.002, 0.0005];

fn sigma0(value: f64, passed: bool) -> Sigma0Check {
    Sigma0Check {
        sigma0: value,
        passed,
        statistic: 300.0 * value * value,
        threshold: 341.4,
    }
}

/// `n` days of one installation, all passing, with a small deterministic scatter.
fn days(n: usize) -> Vec<DayRecord> {
    let start = NaiveDate::from_ymd_opt(2026, 11, 1).unwrap();
    (0..n)
        .map(|k| DayRecord {
            installation: "top30".into(),
            day: start + Days::new(k as u64),
            flight_id: Some(format!("f{k}").into()),
            source: "dgcal".into(),
            boresight_rad: std::array::from_fn(|i| {
                (BORESIGHT_GON[i] + NOISE_GON[(k + i) % 5]) * GON
            }),
            boresight_sigma_rad: Some([0.001 * GON; 3]),
            eo_std_position_m: Some([0.10, 0.11, 0.09]),
            eo_std_attitude_rad: Some([0.004 * GON; 3]),
            sigma0: Some(sigma0(1.0, true)),
            dg_forecast_rms_m: Some([0.15, 0.15, 0.3]),
            ..Default::default()
        })
        .collect()
}

fn report(days: &[DayRecord], options: &StabilityOptions) -> StabilityReport {
    analyse(days, &[], &[], options)
}

fn kinds(report: &StabilityReport, k: usize) -> Vec<(FlagKind, String)> {
    report.days[k]
        .flags
        .iter()
        .map(|f| (f.kind, f.parameter.clone()))
        .collect()
}

#[test]
fn failed_sigma0_tests_of_production_days_warn_and_do_not_exclude() {
    // The picture: most days fail the global test at σ0 1.13–1.58.
    let mut days = days(15);
    for (k, d) in days.iter_mut().enumerate() {
        if k % 4 != 0 {
            d.sigma0 = Some(sigma0(1.13 + 0.04 * k as f64, false));
        }
    }
    let r = report(&days, &StabilityOptions::default());
    let warned = r
        .days
        .iter()
        .filter(|d| d.flags.iter().any(|f| f.kind == FlagKind::Sigma0Test))
        .count();
    assert_eq!(warned, 11);
    for d in &r.days {
        for f in &d.flags {
            assert_eq!(f.kind, FlagKind::Sigma0Test, "{}: {:?}", d.day, f);
            assert!(!f.excludes && f.message.contains("warning"), "{f:?}");
        }
        assert!(!d.excluded, "{} excluded by a failed σ0 test alone", d.day);
    }
    assert_eq!(r.summary.accepted.n, 15);
    assert_eq!(r.recommended.days.len(), 15);
}

#[test]
fn a_grossly_failing_sigma0_excludes_the_day_by_the_acceptance_threshold() {
    let mut days = days(10);
    days[7].sigma0 = Some(sigma0(2.4, false));
    let r = report(&days, &StabilityOptions::default());
    assert_eq!(
        kinds(&r, 7),
        [
            (FlagKind::Sigma0Test, "sigma0".into()),
            (FlagKind::AcceptanceThreshold, "sigma0".into())
        ]
    );
    let gross = &r.days[7].flags[1];
    assert!(gross.excludes);
    assert_eq!((gross.statistic, gross.threshold), (2.4, 2.0));
    assert!((gross.excess.unwrap() - 0.4).abs() < 1e-12);
    assert!(gross.message.contains("by 0.4000"), "{}", gross.message);
    assert!(r.days[7].excluded);
    assert_eq!(r.summary.accepted.n, 9);

    // The installation's own limit wins; null turns the check off.
    let lenient = StabilityOptions {
        acceptance: AcceptanceThresholds {
            sigma0_max: Some(2.5),
            ..Default::default()
        },
        ..Default::default()
    };
    assert!(!report(&days, &lenient).days[7].excluded);
    let strict = StabilityOptions {
        acceptance: AcceptanceThresholds {
            sigma0_max: Some(1.5),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut slightly = days.clone();
    slightly[7].sigma0 = Some(sigma0(1.6, false));
    assert!(report(&slightly, &strict).days[7].excluded);
    assert!(!report(&slightly, &StabilityOptions::default()).days[7].excluded);
}

#[test]
fn a_warning_does_not_keep_a_day_out_of_the_cusum() {
    // κ steps by 0.004 gon (about twice the day-to-day scatter) from day 10 on, and every day
    // after the step fails its σ0 test. Too small for the outlier and χ² tests, it is the
    // CUSUM's to find; before issue 12 any flag, a warning too, kept a day out of the CUSUM.
    // (A step of one scatter is absorbed by the self-starting reference, which takes in each
    // accepted day, before the sum reaches h = 7.)
    let mut days = days(50);
    for d in days.iter_mut().skip(10) {
        d.boresight_rad[2] += 0.004 * GON;
        d.sigma0 = Some(sigma0(1.3, false));
    }
    let r = report(&days, &StabilityOptions::default());
    let first = r
        .days
        .iter()
        .position(|d| {
            d.flags
                .iter()
                .any(|f| f.kind == FlagKind::Cusum && f.parameter == "boresight.kappa")
        })
        .expect("the step went unseen");
    assert!(first >= 10, "alarm before the step, on day {first}");
    assert!(r.days[first].excluded);
}

fn thresholds(json: serde_json::Value) -> AcceptanceThresholds {
    let settings: AcceptanceSettings = serde_json::from_value(json).unwrap();
    settings.validate().unwrap();
    settings.thresholds()
}

#[test]
fn boresight_tolerance_in_arc_seconds_names_the_angle_and_the_excess() {
    let mut days = days(12);
    // Day 9: κ 60″ off the calibration of the earlier days (their mean is within 1″ of the
    // nominal), ω and φ as usual.
    days[9].boresight_rad[2] = BORESIGHT_GON[2] * GON + 60.0 * ARCSEC;
    let options = StabilityOptions {
        angle_unit: DisplayUnit::Arcsec,
        acceptance: thresholds(serde_json::json!({
            "boresight": {"tolerance": [30, 30, 40], "unit": "arcsec"}
        })),
        ..Default::default()
    };
    let r = report(&days, &options);
    let flag = r.days[9]
        .flags
        .iter()
        .find(|f| f.kind == FlagKind::AcceptanceThreshold)
        .expect("κ beyond its tolerance");
    assert_eq!(flag.parameter, "boresight.kappa");
    assert_eq!(flag.unit, Some("arcsec"));
    assert!((flag.threshold - 40.0).abs() < 1e-9, "{}", flag.threshold);
    // The deviation from the mean of the 9 earlier days, in arc seconds.
    let reference: f64 = (0..9)
        .map(|k| BORESIGHT_GON[2] + NOISE_GON[(k + 2) % 5])
        .sum::<f64>()
        / 9.0;
    let deviation = (days[9].boresight_rad[2] - reference * GON) / ARCSEC;
    assert!(
        (flag.statistic - deviation).abs() < 1e-6,
        "{} vs {deviation}",
        flag.statistic
    );
    assert!((flag.excess.unwrap() - (deviation - 40.0)).abs() < 1e-6);
    assert!(flag.message.contains("arcsec"), "{}", flag.message);
    assert!(flag.excludes && r.days[9].excluded);
    // No other day is beyond 30″ / 40″ (the noise is ±0.002 gon = ±6.5″).
    for (k, d) in r.days.iter().enumerate().filter(|(k, _)| *k != 9) {
        assert!(
            !d.flags
                .iter()
                .any(|f| f.kind == FlagKind::AcceptanceThreshold),
            "day {k}: {:?}",
            d.flags
        );
    }
    // The same tolerance given in mgon (40″ = 12.345… mgon) decides the same.
    let in_mgon = StabilityOptions {
        acceptance: thresholds(serde_json::json!({
            "boresight": {"tolerance": [null, null, 40.0 / 3.24], "unit": "mgon"}
        })),
        ..options.clone()
    };
    assert!(report(&days, &in_mgon).days[9].excluded);
    // Without tolerances the 60″ step on one day is within the statistical tests' reach only
    // through χ²/outlier tests: whatever they say, no acceptance flag appears.
    let r = report(&days, &StabilityOptions::default());
    assert!(
        !r.days[9]
            .flags
            .iter()
            .any(|f| f.kind == FlagKind::AcceptanceThreshold)
    );
}

#[test]
fn gnss_ins_and_dg_forecast_thresholds_per_axis() {
    let mut days = days(8);
    days[3].eo_std_position_m = Some([0.10, 0.31, 0.09]);
    days[4].eo_std_attitude_rad = Some([0.004 * GON, 0.004 * GON, 0.012 * GON]);
    days[5].dg_forecast_rms_m = Some([0.15, 0.15, 0.62]);
    let options = StabilityOptions {
        angle_unit: DisplayUnit::Mgon,
        acceptance: thresholds(serde_json::json!({
            "eo_std_position_m": [0.3, 0.3, 0.3],
            "eo_std_attitude": {"tolerance": [10, 10, 10], "unit": "mgon"},
            "dg_forecast_rms_m": [null, null, 0.5]
        })),
        ..Default::default()
    };
    let r = report(&days, &options);
    let only = |k: usize| {
        let f: Vec<_> = r.days[k]
            .flags
            .iter()
            .filter(|f| f.kind == FlagKind::AcceptanceThreshold)
            .collect();
        assert_eq!(f.len(), 1, "day {k}: {f:?}");
        f[0].clone()
    };
    let f = only(3);
    assert_eq!(
        (f.parameter.as_str(), f.unit),
        ("eo_std_position.y", Some("m"))
    );
    assert!((f.excess.unwrap() - 0.01).abs() < 1e-12);
    let f = only(4);
    assert_eq!(
        (f.parameter.as_str(), f.unit),
        ("eo_std_attitude.kappa", Some("mgon"))
    );
    assert!((f.statistic - 12.0).abs() < 1e-9 && (f.excess.unwrap() - 2.0).abs() < 1e-9);
    let f = only(5);
    assert_eq!((f.parameter.as_str(), f.unit), ("dg_forecast.z", Some("m")));
    assert!((f.excess.unwrap() - 0.12).abs() < 1e-12);
    for k in [3, 4, 5] {
        assert!(r.days[k].excluded, "day {k}");
    }
    for k in [0, 1, 2, 6, 7] {
        assert!(r.days[k].flags.is_empty(), "day {k}: {:?}", r.days[k].flags);
    }
}

#[test]
fn every_output_carries_the_display_unit() {
    let days = days(6);
    let options = StabilityOptions {
        angle_unit: DisplayUnit::Arcsec,
        ..Default::default()
    };
    let r = report(&days, &options);
    assert_eq!(r.angle_unit, "arcsec");
    // 0.4859 gon + noise in arc seconds: 3240″ per gon.
    let omega = r.days[0].boresight.as_array()[0].value;
    assert!(
        (omega - (BORESIGHT_GON[0] + NOISE_GON[0]) * 3240.0).abs() < 1e-6,
        "{omega}"
    );
    let csv = render_csv(&r);
    let header = csv.lines().next().unwrap();
    for column in [
        "omega_arcsec",
        "omega_sigma_arcsec",
        "kappa_sigma_arcsec",
        "eo_std_kappa_arcsec",
        "eo_std_x_m",
    ] {
        assert!(
            header.split(',').any(|c| c == column),
            "{column} missing in {header}"
        );
    }
    for (parameter, unit) in [
        ("boresight.kappa", "arcsec"),
        ("rolling.omega", "arcsec"),
        ("eo_std_attitude.phi", "arcsec"),
        ("eo_std_position.z", "m"),
        ("sigma0", "1"),
    ] {
        let rows = series(&r, parameter).unwrap();
        assert!(!rows.is_empty(), "{parameter}");
        assert!(
            rows.iter().all(|row| row.unit == unit),
            "{parameter}: {:?}",
            rows[0]
        );
    }
    let mgon = report(
        &days,
        &StabilityOptions {
            angle_unit: DisplayUnit::Mgon,
            ..Default::default()
        },
    );
    let kappa = mgon.days[0].boresight.as_array()[2].value;
    assert!(
        (kappa - (BORESIGHT_GON[2] + NOISE_GON[2]) * 1000.0).abs() < 1e-6,
        "{kappa}"
    );
    assert!(render_csv(&mgon).starts_with("day,flights,segment,omega_mgon,"));
}

/// The series a dashboard asks for without a cached report (`series_of`, no report built) are
/// the report's series row for row, for every parameter, unit, row range and flagged day.
#[test]
fn series_straight_from_the_analysis_match_the_reports() {
    let mut days = days(40);
    // Figures of every kind, flags (a gross σ0, a κ outlier) and offsets on some days.
    for (k, day) in days.iter_mut().enumerate() {
        day.check_rms_dg_m = Some([0.05, 0.06, 0.1 + 0.001 * k as f64]);
        day.check_rms_integrated_m = (k % 3 == 0).then_some([0.03, 0.04, 0.07]);
        for (axis, offset) in day.position_offset.iter_mut().enumerate() {
            *offset = ((k + axis) % 2 == 0).then_some(TestedValue {
                value: 0.05 + 0.01 * (k % 5) as f64,
                sigma: 0.01,
                significant: k % 4 == axis,
            });
        }
    }
    days[7].sigma0 = Some(sigma0(2.4, false));
    days[12].boresight_rad[2] += 0.05 * GON;
    for unit in [DisplayUnit::Gon, DisplayUnit::Arcsec, DisplayUnit::Rad] {
        let options = StabilityOptions {
            angle_unit: unit,
            window_days: 10,
            ..Default::default()
        };
        let r = report(&days, &options);
        assert!(r.days.iter().any(|d| !d.flags.is_empty()));
        let from = NaiveDate::from_ymd_opt(2026, 11, 5);
        let to = NaiveDate::from_ymd_opt(2026, 11, 30);
        for parameter in SERIES_PARAMETERS {
            let parsed = SeriesParameter::parse(parameter).unwrap();
            for rows in [RowRange::default(), RowRange { from, to }] {
                let direct = series_of(&days, &[], &[], &options, parsed, rows);
                let of_report = series_between(&r, parsed, rows);
                assert_eq!(direct, of_report, "{parameter} in {unit:?}, rows {rows:?}");
            }
            let all = series(&r, parameter).unwrap();
            assert!(!all.is_empty(), "{parameter}: no rows");
            let dates: Vec<&str> = all.iter().map(|row| &row.day[..10]).collect();
            assert!(dates.windows(2).all(|w| w[0] < w[1]), "{parameter} sorted");
        }
    }
}
