//! The seed paper's tables 2–5 as imported days: table 4's mean and population STD, the
//! excluded-day STDs, the Feb 18/19 GNSS/INS flags, a clean Feb 21; order independence and
//! idempotent imports; the change tests on synthetic series.

use chrono::{DateTime, Days, NaiveDate, Utc};
use dgcal::flight::AngleUnit;
use dgcal::stability::{
    DayRecord, DisplayUnit, Event, EventKind, FlagKind, Review, StabilityOptions, StabilityReport,
    analyse, recommendation_history, recommended_on, render_csv, series,
};
use rand::{SeedableRng, rngs::StdRng};
use rand_distr::{Distribution, Normal};

const GON: f64 = std::f64::consts::PI / 200.0;

/// The paper's eight days (values from /work/shared/seed/paper-tables.json): day, flights,
/// table 2 (m), table 3 (gon), table 4 (gon), table 5 (m).
type PaperDay = (
    &'static str,
    &'static str,
    [f64; 3],
    [f64; 3],
    [f64; 3],
    [f64; 3],
);

#[rustfmt::skip]
const PAPER: [PaperDay; 8] = [
    ("2001-01-29", "1+2",   [0.183, 0.233, 0.148], [0.0079, 0.0053, 0.0086], [0.4851, 0.0702, -0.1349], [0.174, 0.091, 0.536]),
    ("2001-01-31", "5+6",   [0.151, 0.357, 0.077], [0.0066, 0.0079, 0.0053], [0.4805, 0.0656, -0.1278], [0.211, 0.066, 0.575]),
    ("2001-02-05", "8+9",   [0.274, 0.252, 0.103], [0.0021, 0.0066, 0.0109], [0.4882, 0.0607, -0.1124], [0.194, 0.112, 0.385]),
    ("2001-02-18", "10+11", [0.197, 0.156, 0.118], [0.0058, 0.0034, 0.0226], [0.4880, 0.0617, -0.1431], [0.076, 0.170, 0.365]),
    ("2001-02-19", "12+13", [0.090, 0.130, 0.050], [0.0052, 0.0051, 0.0439], [0.4782, 0.0689, -0.1207], [0.184, 0.167, 0.380]),
    ("2001-02-21", "14+15", [0.226, 0.199, 0.135], [0.0029, 0.0061, 0.0052], [0.4901, 0.0563, -0.1289], [0.072, 0.078, 0.270]),
    ("2001-02-24", "16+17", [0.223, 0.123, 0.184], [0.0029, 0.0059, 0.0069], [0.4870, 0.0629, -0.1328], [0.073, 0.077, 0.463]),
    ("2001-03-12", "18+19", [0.136, 0.183, 0.122], [0.0051, 0.0051, 0.0076], [0.4900, 0.0557, -0.1348], [0.088, 0.094, 0.436]),
];
const RECOMPUTED_MEAN: [f64; 3] = [0.4858875, 0.06275, -0.129425];
const RECOMPUTED_STD: [f64; 3] = [0.0040995, 0.0049759, 0.008847];
const RECOMPUTED_STD_WITHOUT_3_4_5: [f64; 3] = [0.0035612, 0.0055334, 0.0029669];

fn date(s: &str) -> NaiveDate {
    NaiveDate::parse_from_str(s, "%Y-%m-%d").unwrap()
}

fn at(s: &str) -> DateTime<Utc> {
    DateTime::parse_from_rfc3339(s).unwrap().with_timezone(&Utc)
}

fn paper_days() -> Vec<DayRecord> {
    PAPER
        .iter()
        .map(|(day, flights, pos, att, bore, dg)| DayRecord {
            installation: "rmk-top30".into(),
            day: date(day),
            flight_id: Some((*flights).into()),
            source: "cramer-stallmann-2001".into(),
            angle_unit: AngleUnit::Gon,
            boresight_rad: bore.map(|v| v * GON),
            eo_std_position_m: Some(*pos),
            eo_std_attitude_rad: Some(att.map(|v| v * GON)),
            dg_forecast_rms_m: Some(*dg),
            ..Default::default()
        })
        .collect()
}

fn exclude_3_4_5() -> Vec<Review> {
    ["2001-02-05", "2001-02-18", "2001-02-19"]
        .iter()
        .map(|d| Review {
            day: date(d),
            excluded: true,
            reason: "GNSS/INS attitude κ worse than 0.01 gon (paper, section 4.2)".into(),
            reviewer: "mcramer".into(),
            at: at("2001-03-20T09:00:00Z"),
        })
        .collect()
}

#[track_caller]
fn assert_close(got: [f64; 3], want: [f64; 3], tol: f64, what: &str) {
    for i in 0..3 {
        assert!(
            (got[i] - want[i]).abs() <= tol,
            "{what}[{i}]: got {}, want {} ± {tol}",
            got[i],
            want[i]
        );
    }
}

fn day<'a>(report: &'a StabilityReport, d: &str) -> &'a dgcal::stability::ReportDay {
    report.days.iter().find(|x| x.day == date(d)).unwrap()
}

#[test]
fn table_4_mean_and_population_std() {
    let report = analyse(&paper_days(), &[], &[], &StabilityOptions::default());
    assert_eq!(report.angle_unit, "gon");
    let all = &report.summary.all;
    assert_eq!(all.n, 8);
    assert_close(all.mean.unwrap(), RECOMPUTED_MEAN, 1e-6, "mean");
    assert_close(
        all.std_population.unwrap(),
        RECOMPUTED_STD,
        1e-6,
        "std_population",
    );
    // As printed in table 4 (the paper rounds from unrounded per-day values: φ prints 0.0049).
    assert_close(
        all.mean.unwrap(),
        [0.4859, 0.0628, -0.1294],
        5e-5 + 1e-9,
        "printed mean",
    );
    assert_close(
        all.std_population.unwrap(),
        [0.0041, 0.0049, 0.0088],
        1e-4,
        "printed std",
    );
    // The sample STD is the population STD times sqrt(n / (n − 1)).
    let ratio = (8.0f64 / 7.0).sqrt();
    assert_close(
        all.std_sample.unwrap(),
        RECOMPUTED_STD.map(|s| s * ratio),
        1e-6,
        "std_sample",
    );
    // Table 5's mean row.
    // The paper prints 0.106 for Y where the eight values give 0.106875.
    assert_close(
        report.dg_forecast_summary.mean_rms_m.unwrap(),
        [0.134, 0.106, 0.426],
        1e-3,
        "dg",
    );
    assert_eq!(report.dg_forecast.len(), 8);
}

#[test]
fn excluding_days_3_to_5_by_review_reproduces_the_paper() {
    let report = analyse(
        &paper_days(),
        &exclude_3_4_5(),
        &[],
        &StabilityOptions::default(),
    );
    let accepted = &report.summary.accepted;
    assert_eq!(
        accepted.n, 5,
        "only days 3-5 are left out: {:#?}",
        report.days
    );
    let std = accepted.std_population.unwrap();
    assert_close(std, RECOMPUTED_STD_WITHOUT_3_4_5, 1e-6, "std without 3-5");
    assert_close(std, [0.0036, 0.0055, 0.0030], 5e-5, "rounded");
    // The recommendation rests on the same five days; σ = s_sample / √n.
    let rec = &report.recommended;
    assert_eq!(rec.days.len(), 5);
    let b = rec.boresight.unwrap();
    let mean = accepted.mean.unwrap();
    let sample = accepted.std_sample.unwrap();
    for (i, angle) in b.as_array().iter().enumerate() {
        assert!((angle.value - mean[i]).abs() < 1e-12);
        assert!((angle.sigma.unwrap() - sample[i] / 5f64.sqrt()).abs() < 1e-12);
    }
    assert!(day(&report, "2001-02-21").flags.is_empty());
    let reviewed = day(&report, "2001-02-05");
    assert!(reviewed.excluded);
    assert_eq!(reviewed.review.as_ref().unwrap().reviewer, "mcramer");
}

#[test]
fn feb_18_and_19_are_flagged_for_gnss_ins_kappa_and_feb_21_is_clean() {
    let report = analyse(&paper_days(), &[], &[], &StabilityOptions::default());
    for (d, ratio) in [("2001-02-18", 2.8), ("2001-02-19", 5.4)] {
        let flags = &day(&report, d).flags;
        let kappa = flags
            .iter()
            .find(|f| f.kind == FlagKind::GnssInsQuality && f.parameter == "eo_std_attitude.kappa")
            .unwrap_or_else(|| panic!("{d} not flagged for κ: {flags:#?}"));
        assert!(
            (kappa.statistic - ratio).abs() < 0.05,
            "{d}: ratio {}",
            kappa.statistic
        );
        assert!(kappa.threshold < kappa.statistic);
        assert!(kappa.message.contains("0.0081 gon"), "{}", kappa.message);
        assert!(
            day(&report, d).excluded,
            "flagged and not reviewed: excluded"
        );
    }
    let feb21 = day(&report, "2001-02-21");
    assert!(
        feb21.flags.is_empty(),
        "Feb 21 carries flags: {:#?}",
        feb21.flags
    );
    assert!(!feb21.excluded);
    // No other quality flag: the remaining STDs are within the typical scatter.
    for d in &report.days {
        if ![date("2001-02-18"), date("2001-02-19")].contains(&d.day) {
            assert!(
                d.flags.iter().all(|f| f.kind != FlagKind::GnssInsQuality),
                "{}: {:#?}",
                d.day,
                d.flags
            );
        }
    }
}

#[test]
fn eo_statistics_are_compared_with_days_of_the_same_reference_adjustment() {
    // The paper's eight days with self-calibration in the control-only reference, and the same
    // eight a year later against a reference without self-calibration, whose STDs are 3× (the
    // image deformation left in the differences). Compared like with like, the later days are
    // flagged exactly as the paper's: Feb 18 and 19 for κ, with the same ratios; pooled, the
    // whole later year would look 3× worse than "the median day".
    let reference = |r: &str, days: Vec<DayRecord>| -> Vec<DayRecord> {
        days.into_iter()
            .map(|d| DayRecord {
                eo_reference: Some(r.into()),
                ..d
            })
            .collect()
    };
    let first = reference("control_only_self_calibration", paper_days());
    let later: Vec<DayRecord> = reference("control_only", paper_days())
        .into_iter()
        .map(|d| DayRecord {
            day: d.day.checked_add_days(Days::new(365)).unwrap(),
            eo_std_position_m: d.eo_std_position_m.map(|v| v.map(|x| 3.0 * x)),
            eo_std_attitude_rad: d.eo_std_attitude_rad.map(|v| v.map(|x| 3.0 * x)),
            ..d
        })
        .collect();
    let all: Vec<DayRecord> = first.iter().chain(&later).cloned().collect();
    let report = analyse(&all, &[], &[], &StabilityOptions::default());
    let quality = |d: &dgcal::stability::ReportDay| -> Vec<(String, f64)> {
        d.flags
            .iter()
            .filter(|f| f.kind == FlagKind::GnssInsQuality)
            .map(|f| (f.parameter.clone(), (f.statistic * 1e6).round() / 1e6))
            .collect()
    };
    for (a, b) in first.iter().zip(&later) {
        let (da, db) = (
            day(&report, &a.day.to_string()),
            day(&report, &b.day.to_string()),
        );
        assert_eq!(db.eo_reference.as_deref(), Some("control_only"));
        assert_eq!(quality(da), quality(db), "{} vs {}", a.day, b.day);
    }
    let feb19 = day(&report, "2002-02-19");
    assert!(
        quality(feb19)
            .iter()
            .any(|(p, r)| p == "eo_std_attitude.kappa" && (r - 5.4).abs() < 0.05),
        "{:?}",
        feb19.flags
    );
}

#[test]
fn input_order_and_duplicate_imports_change_nothing() {
    let options = StabilityOptions::default();
    let reviews = exclude_3_4_5();
    let reference = serde_json::to_value(analyse(&paper_days(), &reviews, &[], &options)).unwrap();
    let mut reversed = paper_days();
    reversed.reverse();
    let mut shuffled = paper_days();
    shuffled.swap(0, 5);
    shuffled.swap(2, 7);
    shuffled.swap(1, 4);
    let mut twice = paper_days();
    twice.extend(paper_days());
    let mut reviews_reversed = reviews.clone();
    reviews_reversed.reverse();
    for (what, days, reviews) in [
        ("reversed", reversed, &reviews),
        ("shuffled", shuffled, &reviews_reversed),
        ("duplicated", twice, &reviews),
    ] {
        let got = serde_json::to_value(analyse(&days, reviews, &[], &options)).unwrap();
        assert_eq!(got, reference, "{what}");
    }
}

#[test]
fn the_latest_review_wins_and_the_history_is_counted() {
    let mut reviews = exclude_3_4_5();
    reviews.push(Review {
        day: date("2001-02-05"),
        excluded: false,
        reason: "κ STD only 1.3 × the median day: accepted".into(),
        reviewer: "jkremer".into(),
        at: at("2001-03-21T09:00:00Z"),
    });
    // An older review arriving last does not override the newer one.
    reviews.push(Review {
        at: at("2001-03-01T00:00:00Z"),
        ..reviews[1].clone()
    });
    reviews[1].excluded = false;
    let report = analyse(&paper_days(), &reviews, &[], &StabilityOptions::default());
    let feb05 = day(&report, "2001-02-05");
    assert!(!feb05.excluded);
    assert_eq!(feb05.review.as_ref().unwrap().count, 2);
    assert_eq!(feb05.review.as_ref().unwrap().reviewer, "jkremer");
    let feb18 = day(&report, "2001-02-18");
    assert!(
        !feb18.excluded,
        "the review of 03-20 (accept) is newer than the one of 03-01"
    );
    assert_eq!(report.summary.accepted.n, 7);
}

#[test]
fn output_unit_follows_the_options() {
    let options = StabilityOptions {
        angle_unit: DisplayUnit::Deg,
        ..Default::default()
    };
    let report = analyse(&paper_days(), &[], &[], &options);
    assert_eq!(report.angle_unit, "deg");
    let mean = report.summary.all.mean.unwrap();
    assert_close(mean, RECOMPUTED_MEAN.map(|g| g * 0.9), 1e-9, "deg mean");
}

#[test]
fn a_remount_event_segments_the_recommendation() {
    let events = [Event {
        day: date("2001-02-21"),
        kind: EventKind::Remount,
        note: "camera re-mounted after lens service".into(),
        segments: true,
    }];
    let report = analyse(
        &paper_days(),
        &exclude_3_4_5(),
        &events,
        &StabilityOptions::default(),
    );
    assert_eq!(report.segments.len(), 2);
    assert_eq!(report.segments[1].from, Some(date("2001-02-21")));
    assert_eq!(report.recommended.segment, 1);
    let dates: Vec<NaiveDate> = report.recommended.days.clone();
    assert_eq!(
        dates,
        vec![date("2001-02-21"), date("2001-02-24"), date("2001-03-12")]
    );
    let omega = report.recommended.boresight.unwrap().omega.value;
    assert!((omega - (0.4901 + 0.4870 + 0.4900) / 3.0).abs() < 1e-9);

    // The history answers which calibration was recommended on a given date.
    let history = recommendation_history(
        &paper_days(),
        &exclude_3_4_5(),
        &events,
        &StabilityOptions::default(),
    );
    let on = |d: &str| recommended_on(&history, date(d)).unwrap();
    assert!(recommended_on(&history, date("2001-01-01")).is_none());
    assert_eq!(on("2001-01-30").n, 1);
    assert_eq!(
        on("2001-02-20").n,
        2,
        "Jan 29 and Jan 31 (Feb 05-19 excluded)"
    );
    let before = on("2001-02-20").boresight.unwrap().omega.value;
    assert!((before - (0.4851 + 0.4805) / 2.0).abs() < 1e-9);
    assert_eq!(on("2001-02-21").segment, 1);
    assert_eq!(on("2001-03-31").n, 3);
}

#[test]
fn series_rows_and_unknown_parameters() {
    let report = analyse(&paper_days(), &[], &[], &StabilityOptions::default());
    let rows = series(&report, "boresight.kappa").unwrap();
    assert_eq!(rows.len(), 8);
    assert_eq!(rows[0].day, "2001-01-29T00:00:00Z");
    assert!((rows[0].value + 0.1349).abs() < 1e-12);
    assert!(rows[3].flagged && !rows[5].flagged);
    let eo = series(&report, "eo_std_attitude.kappa").unwrap();
    assert!((eo[4].value - 0.0439).abs() < 1e-12);
    assert!(
        series(&report, "sigma0").unwrap().is_empty(),
        "imports carry no σ0"
    );
    let err = series(&report, "boresight.yaw").unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("boresight.yaw") && text.contains("boresight.kappa"),
        "{text}"
    );
}

#[test]
fn csv_has_one_row_per_day() {
    let report = analyse(
        &paper_days(),
        &exclude_3_4_5(),
        &[],
        &StabilityOptions::default(),
    );
    let csv = render_csv(&report);
    let lines: Vec<&str> = csv.split("\r\n").filter(|l| !l.is_empty()).collect();
    assert_eq!(lines.len(), 9);
    assert!(lines[0].starts_with("day,flights,"));
    let columns = split_csv(lines[0]).len();
    let feb18 = split_csv(lines[4]);
    assert_eq!(
        &feb18[..3],
        &["2001-02-18".to_string(), "10+11".into(), "0".into()]
    );
    assert!(
        (feb18[3].parse::<f64>().unwrap() - 0.4880).abs() < 1e-12,
        "{}",
        lines[4]
    );
    assert!(lines[4].contains("gnss_ins_quality:eo_std_attitude.kappa"));
    // The review reason holds a comma: quoted, so every row still has the header's columns.
    assert!(
        lines[3].ends_with(",\"GNSS/INS attitude κ worse than 0.01 gon (paper, section 4.2)\"")
    );
    for line in &lines[1..] {
        assert_eq!(split_csv(line).len(), columns, "{line}");
    }
}

/// Fields of one RFC 4180 line.
fn split_csv(line: &str) -> Vec<String> {
    let (mut fields, mut field, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => fields.push(std::mem::take(&mut field)),
            _ => field.push(c),
        }
    }
    fields.push(field);
    fields
}

// ---------------------------------------------------------------------------------------------
// Change tests on synthetic series.

fn synthetic(
    n: usize,
    noise_gon: f64,
    seed: u64,
    shift: impl Fn(usize) -> [f64; 3],
) -> Vec<DayRecord> {
    let mut rng = StdRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, noise_gon).unwrap();
    let start = date("2020-01-01");
    (0..n)
        .map(|k| {
            let s = shift(k);
            let bore = [0.5, 0.06, -0.13].map(|v| v * GON);
            DayRecord {
                installation: "synthetic".into(),
                day: start + Days::new(k as u64),
                flight_id: Some(format!("f{k}").into()),
                source: "dgcal".into(),
                boresight_rad: std::array::from_fn(|i| {
                    bore[i] + (s[i] + normal.sample(&mut rng)) * GON
                }),
                ..Default::default()
            }
        })
        .collect()
}

#[test]
fn chi2_catches_a_shift_split_across_the_axes() {
    // 20 reference days alternating ±s exactly on each angle, then one day shifted by 2.6 s
    // on every axis: no single angle stands out, the triple does.
    let s = 0.003;
    let mut days = synthetic(21, 0.0, 1, |k| {
        if k == 20 {
            [2.6 * s; 3]
        } else if k % 2 == 0 {
            [s, -s, s]
        } else {
            [-s, s, -s]
        }
    });
    // Keep the CUSUM quiet on the reference: alternating signs sum to zero.
    days.truncate(21);
    let report = analyse(&days, &[], &[], &StabilityOptions::default());
    let last = report.days.last().unwrap();
    let kinds: Vec<FlagKind> = last.flags.iter().map(|f| f.kind).collect();
    assert!(kinds.contains(&FlagKind::ChangeTest), "{:#?}", last.flags);
    assert!(
        !kinds.contains(&FlagKind::BoresightOutlier),
        "{:#?}",
        last.flags
    );
    assert!(!kinds.contains(&FlagKind::Cusum), "{:#?}", last.flags);
    // Each angle alone: |d|/sqrt(S(1 + 1/n)) below the two-sided 0.1 % normal quantile 3.29,
    // while the χ²(3) statistic exceeds its 0.1 % quantile 16.27.
    let n = last.change.reference_days as f64;
    let per_angle = 2.6 * s / (s * (20.0f64 / 19.0).sqrt() * (1.0 + 1.0 / n).sqrt());
    assert!(per_angle < 3.29, "{per_angle}");
    let chi2 = last.change.chi2.unwrap();
    assert!((chi2 - 3.0 * per_angle * per_angle).abs() < 1e-6, "{chi2}");
    assert!(
        chi2 > report.tests.chi2_threshold && (report.tests.chi2_threshold - 16.266).abs() < 1e-2
    );
    // The same day without the shift passes.
    assert!(report.days[19].flags.is_empty());
}

#[test]
fn cusum_detects_a_step_and_an_event_restarts_the_statistics() {
    // A sensor jolted on day 40: κ steps by 1.5 × the day-to-day noise.
    let noise = 0.003;
    let days = synthetic(80, noise, 7, |k| {
        if k >= 40 {
            [0.0, 0.0, 1.5 * noise]
        } else {
            [0.0; 3]
        }
    });
    let report = analyse(&days, &[], &[], &StabilityOptions::default());
    let first_alarm = report.days.iter().position(|d| {
        d.flags
            .iter()
            .any(|f| f.kind == FlagKind::Cusum && f.parameter == "boresight.kappa")
    });
    let first_alarm = first_alarm.expect("the step is detected");
    assert!(
        (40..55).contains(&first_alarm),
        "alarm on day {first_alarm}"
    );
    for d in &report.days[..40] {
        assert!(d.flags.is_empty(), "{}: {:#?}", d.day, d.flags);
    }
    // The shifted days stay flagged, so the recommendation keeps the old calibration.
    let kappa = report.recommended.boresight.unwrap().kappa.value;
    assert!(
        (kappa + 0.13).abs() < 2.0 * noise / 40f64.sqrt() + 0.3 * noise,
        "{kappa}"
    );

    // Posting the jolt as an event opens a new segment: no alarms after it, and the
    // recommendation rests on the new level.
    let events = [Event {
        day: days[40].day,
        kind: EventKind::HardLanding,
        note: "hard landing, camera mount checked".into(),
        segments: true,
    }];
    let report = analyse(&days, &[], &events, &StabilityOptions::default());
    assert!(
        report.days[40..]
            .iter()
            .all(|d| d.flags.iter().all(|f| f.kind != FlagKind::Cusum))
    );
    let kappa = report.recommended.boresight.unwrap().kappa.value;
    assert!(
        (kappa - (-0.13 + 1.5 * noise)).abs() < 4.0 * noise / 40f64.sqrt(),
        "{kappa}"
    );
}

#[test]
fn a_ten_year_report_is_cheap() {
    let days = synthetic(3650, 0.003, 3, |_| [0.0; 3]);
    let options = StabilityOptions::default();
    let started = std::time::Instant::now();
    let report = analyse(&days, &[], &[], &options);
    let elapsed = started.elapsed();
    assert_eq!(report.days.len(), 3650);
    assert_eq!(report.rolling.len(), 3650);
    // Generous for an unoptimised test build on a shared machine; the bench gives the figure.
    assert!(elapsed.as_millis() < 500, "{elapsed:?}");
    // A clean series raises few false alarms at α = 0.001.
    let flagged = report.days.iter().filter(|d| !d.flags.is_empty()).count();
    let mut kinds = std::collections::BTreeMap::new();
    for f in report.days.iter().flat_map(|d| &d.flags) {
        *kinds.entry(format!("{:?}", f.kind)).or_insert(0) += 1;
    }
    assert!(
        flagged < 40,
        "{flagged} of 3650 clean days flagged: {kinds:?}"
    );
}

// ---------------------------------------------------------------------------------------------
// The other flags, combination of flights, filters.

fn with(k: usize, f: impl FnOnce(&mut DayRecord)) -> Vec<DayRecord> {
    let mut days = paper_days();
    f(&mut days[k]);
    days
}

fn kinds_of(report: &StabilityReport, d: &str) -> Vec<(FlagKind, String)> {
    day(report, d)
        .flags
        .iter()
        .map(|f| (f.kind, f.parameter.clone()))
        .collect()
}

#[test]
fn strip_dependent_heading_jump_is_flagged() {
    use dgcal::stability::StripOffset;
    let strips = |w: f64| {
        vec![
            StripOffset {
                strip: "10".into(),
                w0_rad: w * GON,
                sigma_rad: 0.001 * GON,
            },
            StripOffset {
                strip: "11".into(),
                w0_rad: -w * GON,
                sigma_rad: 0.001 * GON,
            },
        ]
    };
    let days = with(5, |d| d.strip_heading_offsets = strips(0.008));
    let report = analyse(&days, &[], &[], &StabilityOptions::default());
    let flag = day(&report, "2001-02-21")
        .flags
        .iter()
        .find(|f| f.kind == FlagKind::StripAttitudeJump);
    let flag = flag.expect("jump flagged");
    assert!((flag.statistic - 8.0).abs() < 1e-9);
    assert!(
        (flag.threshold - 3.48).abs() < 0.01,
        "Bonferroni over two strips: {}",
        flag.threshold
    );
    assert!(
        flag.message.contains("0.0160 gon") && flag.message.contains("strip 10"),
        "{}",
        flag.message
    );
    let days = with(5, |d| d.strip_heading_offsets = strips(0.001));
    let report = analyse(&days, &[], &[], &StabilityOptions::default());
    assert!(day(&report, "2001-02-21").flags.is_empty());
}

#[test]
fn failed_sigma0_test_is_flagged_with_its_evidence() {
    use dgcal::stability::Sigma0Check;
    let check = |passed| Sigma0Check {
        sigma0: 1.6,
        passed,
        statistic: 512.0,
        threshold: 398.0,
    };
    let report = analyse(
        &with(5, |d| d.sigma0 = Some(check(false))),
        &[],
        &[],
        &Default::default(),
    );
    assert_eq!(
        kinds_of(&report, "2001-02-21"),
        vec![(FlagKind::Sigma0Test, "sigma0".into())]
    );
    let f = &day(&report, "2001-02-21").flags[0];
    assert_eq!((f.statistic, f.threshold), (512.0, 398.0));
    // A warning: the weights did not fit, the boresight is not wrong (docs/stability.md).
    assert!(!f.excludes);
    assert!(!day(&report, "2001-02-21").excluded);
    let report = analyse(
        &with(5, |d| d.sigma0 = Some(check(true))),
        &[],
        &[],
        &Default::default(),
    );
    assert!(day(&report, "2001-02-21").flags.is_empty());
    assert_eq!(day(&report, "2001-02-21").sigma0, Some(1.6));
}

#[test]
fn a_significant_offset_unlike_the_other_days_is_flagged() {
    use dgcal::stability::TestedValue;
    let c0 = [0.21, 0.25, 0.18, 0.30, 0.22, 0.27, 0.19, 0.24];
    let make = |odd: TestedValue| {
        let mut days = paper_days();
        for (k, d) in days.iter_mut().enumerate() {
            d.position_offset[2] = Some(TestedValue {
                value: c0[k],
                sigma: 0.02,
                significant: true,
            });
        }
        days[6].position_offset[2] = Some(odd);
        days
    };
    let odd = TestedValue {
        value: 0.9,
        sigma: 0.02,
        significant: true,
    };
    let report = analyse(&make(odd), &[], &[], &Default::default());
    assert_eq!(
        kinds_of(&report, "2001-02-24"),
        vec![(FlagKind::PositionOffset, "offset.c0".into())]
    );
    assert!(kinds_of(&report, "2001-03-12").is_empty());
    // The same value, not significant on its day (σ large): no flag.
    let report = analyse(
        &make(TestedValue {
            significant: false,
            sigma: 0.6,
            ..odd
        }),
        &[],
        &[],
        &Default::default(),
    );
    assert!(kinds_of(&report, "2001-02-24").is_empty());
}

#[test]
fn unresolvable_parameters_stay_out_of_the_long_term_statistics() {
    use dgcal::stability::{Correlation, TestedValue};
    let mut days = paper_days();
    for d in days.iter_mut() {
        d.position_offset[2] = Some(TestedValue {
            value: 0.25,
            sigma: 0.02,
            significant: true,
        });
    }
    // Feb 21: focal length against the vertical offset, ρ = 0.97; its c0 is meaningless.
    days[5].position_offset[2] = Some(TestedValue {
        value: 1.5,
        sigma: 0.3,
        significant: true,
    });
    days[5].high_correlations = vec![Correlation {
        a: "brown.dc".into(),
        b: "c0".into(),
        rho: 0.97,
    }];
    // Mar 12: κ against the strip heading offsets, ρ = −0.95: its boresight is not resolvable.
    days[7].high_correlations = vec![Correlation {
        a: "kappa".into(),
        b: "w0".into(),
        rho: -0.95,
    }];
    let options = StabilityOptions {
        recommend_vertical_offset: true,
        ..Default::default()
    };
    let report = analyse(&days, &exclude_3_4_5(), &[], &options);
    let feb21 = day(&report, "2001-02-21");
    assert_eq!(
        feb21.unresolved,
        vec!["brown.dc".to_string(), "offset.c0".into()]
    );
    assert!(
        feb21.flags.is_empty() && !feb21.excluded,
        "the boresight is still fine"
    );
    let mar12 = day(&report, "2001-03-12");
    assert_eq!(
        kinds_of(&report, "2001-03-12"),
        vec![(FlagKind::Unresolvable, "boresight.kappa".into())]
    );
    assert!(mar12.excluded);
    let offset = report.recommended.vertical_offset_m.unwrap();
    assert_eq!(
        offset.n, 3,
        "Jan 29, Jan 31, Feb 24: Feb 21's c0 is unresolved, Mar 12 excluded"
    );
    assert!((offset.value - 0.25).abs() < 1e-12);
}

#[test]
fn eo_std_against_the_a_priori_precision() {
    let options = StabilityOptions {
        apriori_eo_attitude_rad: Some([0.005 * GON; 3]),
        ..Default::default()
    };
    let set = |d: &mut DayRecord, kappa: f64| {
        d.eo_dof = Some(13);
        d.eo_std_attitude_rad = Some([0.004 * GON, 0.004 * GON, kappa * GON]);
    };
    let report = analyse(&with(5, |d| set(d, 0.0109)), &[], &[], &options);
    let flag = day(&report, "2001-02-21")
        .flags
        .iter()
        .find(|f| f.statistic > 50.0)
        .cloned();
    let flag = flag.expect("χ² flag");
    assert_eq!(
        (flag.kind, flag.parameter.as_str()),
        (FlagKind::GnssInsQuality, "eo_std_attitude.kappa")
    );
    assert!((flag.statistic - 13.0 * (0.0109f64 / 0.005).powi(2)).abs() < 1e-9);
    assert!(
        (flag.threshold - 34.528).abs() < 1e-2,
        "χ²(13) at 0.999: {}",
        flag.threshold
    );
    let report = analyse(&with(5, |d| set(d, 0.006)), &[], &[], &options);
    assert!(day(&report, "2001-02-21").flags.is_empty());
}

#[test]
fn flights_of_one_day_are_combined_by_inverse_variance() {
    let mut days = paper_days();
    let second = DayRecord {
        flight_id: Some("14b".into()),
        boresight_rad: [0.4961 * GON, 0.0563 * GON, -0.1289 * GON],
        boresight_sigma_rad: Some([0.002 * GON; 3]),
        ..days[5].clone()
    };
    days[5].boresight_sigma_rad = Some([0.001 * GON; 3]);
    days.push(second);
    let report = analyse(&days, &[], &[], &StabilityOptions::default());
    let feb21 = day(&report, "2001-02-21");
    assert_eq!(feb21.flights, vec!["14+15".to_string(), "14b".into()]);
    // Weights 1/σ²: 4 : 1.
    let omega = feb21.boresight.omega;
    assert!(
        (omega.value - (4.0 * 0.4901 + 0.4961) / 5.0).abs() < 1e-12,
        "{}",
        omega.value
    );
    assert!((omega.sigma.unwrap() - (1.0f64 / (1e6 + 0.25e6)).sqrt()).abs() < 1e-12);
    // Without σ on one flight: the plain mean, no σ.
    days[5].boresight_sigma_rad = None;
    let report = analyse(&days, &[], &[], &StabilityOptions::default());
    let omega = day(&report, "2001-02-21").boresight.omega;
    assert!((omega.value - (0.4901 + 0.4961) / 2.0).abs() < 1e-12 && omega.sigma.is_none());
    assert_eq!(report.summary.all.n, 8, "days, not flights");
}

#[test]
fn from_and_to_restrict_the_days() {
    let options = StabilityOptions {
        from: Some(date("2001-02-01")),
        to: Some(date("2001-02-28")),
        ..Default::default()
    };
    let report = analyse(&paper_days(), &[], &[], &options);
    let days: Vec<NaiveDate> = report.days.iter().map(|d| d.day).collect();
    assert_eq!(days.len(), 5);
    assert_eq!((days[0], days[4]), (date("2001-02-05"), date("2001-02-24")));
    assert_eq!(report.installation, "rmk-top30");
}

#[test]
fn a_dgcal_adjustment_result_becomes_a_day_record() {
    use dgcal::adjust::result::AdjustmentResult;
    let json = serde_json::json!({
        "format": "dgcal.result/1", "flight_id": "F-10", "installation": "rmk-top30",
        "day": "2001-02-18", "angle_unit": "gon", "converged": true, "iterations": 4,
        "sigma0": 1.8, "redundancy": 300,
        "sigma0_test": {"statistic": 972.0, "lower": 253.0, "upper": 351.0, "level": 0.05, "passed": false},
        "observations": {"image_points": 600, "gnss_positions": 14, "ins_attitudes": 14, "control_points": 21, "unknowns": 120},
        "boresight": {"omega": {"value": 0.4880, "sigma": 0.0020}, "phi": {"value": 0.0617, "sigma": 0.0021},
                      "kappa": {"value": -0.1431, "sigma": 0.0012}},
        "position_offsets": [{"group": "block",
            "c0": {"value": 0.31, "sigma": 0.02, "significant": true, "t": 15.5},
            "a0": {"value": 0.01, "sigma": 0.02, "significant": false, "eliminated": true, "t": 0.5}}],
        "attitude_offsets": [
            {"group": "10", "w0": {"value": 0.0081, "sigma": 0.0009, "significant": true, "t": 9.0}},
            {"group": "11", "w0": {"value": -0.0081, "sigma": 0.0009, "significant": true, "t": -9.0}}],
        "attitude_drifts": [],
        "self_calibration": {"parameters": [], "deformation_grid": {"x_mm": [], "y_mm": [], "dx_um": [], "dy_um": [], "max_um": 0.0}},
        "calibration_correlation": {"names": ["boresight.omega", "c0", "ebner.b1"],
                                    "matrix": [[1.0, 0.2, 0.1], [0.2, 1.0, -0.93], [0.1, -0.93, 1.0]]},
        "check_points": {"direct_georeferencing": {"rms_m": [0.076, 0.17, 0.365], "points": []},
                         "integrated": {"rms_m": null, "points": []}},
        "eo_differences": {"available": true,
            "block": {"n": 14, "position_std_m": [0.197, 0.156, 0.118], "attitude_std": [0.0058, 0.0034, 0.0226]},
            "strips": {
                "10": {"n": 7, "attitude_mean": [0.0010, -0.0020, 0.0208], "attitude_std": [0.0050, 0.0040, 0.0085]},
                "11": {"n": 7, "attitude_mean": [-0.0010, 0.0020, -0.0208], "attitude_std": [0.0060, 0.0030, 0.0090]}},
            "exposures": []},
        "flagged_observations": [], "variance_components": [],
        "reliability": {"control_points": []},
        "exposures": [], "object_points": [],
        "convergence": {"reason": "step", "measured": 1e-9, "threshold": 1e-8, "history": [], "adjustments": 1}
    });
    let result: AdjustmentResult = serde_json::from_value(json).unwrap();
    let record = DayRecord::from_adjustment(&result, 0.9).unwrap();
    assert_eq!(record.day, date("2001-02-18"));
    assert_eq!(record.source, "dgcal");
    assert!((record.boresight_rad[2] - (-0.1431 * GON)).abs() < 1e-15);
    assert!((record.boresight_sigma_rad.unwrap()[2] - 0.0012 * GON).abs() < 1e-15);
    assert!((record.eo_std_attitude_rad.unwrap()[2] - 0.0226 * GON).abs() < 1e-15);
    assert_eq!(record.eo_dof, Some(13));
    assert!(
        record.position_offset[0].is_none(),
        "eliminated offsets are not monitored"
    );
    assert_eq!(record.position_offset[2].unwrap().value, 0.31);
    assert_eq!(record.strip_heading_offsets.len(), 2);
    let strips = &record.strip_attitude_differences;
    assert_eq!(strips.len(), 2);
    assert_eq!((strips[0].strip.as_str(), strips[0].n), ("10", 7));
    assert!((strips[1].mean_rad[2] - (-0.0208 * GON)).abs() < 1e-15);
    assert!((strips[1].std_rad[0] - 0.0060 * GON).abs() < 1e-15);
    assert_eq!(record.high_correlations.len(), 1);
    assert_eq!(
        (
            record.high_correlations[0].a.as_str(),
            record.high_correlations[0].b.as_str()
        ),
        ("c0", "ebner.b1")
    );
    assert!(!record.sigma0.unwrap().passed);
    assert_eq!(record.check_rms_dg_m, Some([0.076, 0.17, 0.365]));

    // In the report: σ0 and strip-jump flags, c0 and b1 unresolved, angles back in gon.
    let mut days = paper_days();
    days[3] = DayRecord {
        installation: "rmk-top30".into(),
        ..record
    };
    let report = analyse(&days, &[], &[], &StabilityOptions::default());
    let feb18 = day(&report, "2001-02-18");
    let kinds: Vec<FlagKind> = feb18.flags.iter().map(|f| f.kind).collect();
    assert!(
        kinds.contains(&FlagKind::Sigma0Test) && kinds.contains(&FlagKind::StripAttitudeJump),
        "{kinds:?}"
    );
    // The κ jump shows in w0ₛ and in the strip means of the EO differences: flagged once, from
    // the estimated w0ₛ.
    let jumps: Vec<&str> = feb18
        .flags
        .iter()
        .filter(|f| f.kind == FlagKind::StripAttitudeJump)
        .map(|f| f.parameter.as_str())
        .collect();
    assert_eq!(jumps, ["attitude_offsets.w0"]);
    assert_eq!(
        feb18.unresolved,
        vec!["ebner.b1".to_string(), "offset.c0".into()]
    );
    assert!((feb18.boresight.kappa.value + 0.1431).abs() < 1e-12);
    assert_eq!(feb18.boresight.kappa.sigma, Some(0.0012));
}

#[test]
fn the_report_carries_the_api_v1_keys() {
    let mut days = paper_days();
    days.push(DayRecord {
        boresight_rad: [f64::NAN, 0.0, 0.0],
        day: date("2001-03-30"),
        ..days[0].clone()
    });
    let report = analyse(&days, &exclude_3_4_5(), &[], &StabilityOptions::default());
    let v = serde_json::to_value(&report).unwrap();
    assert_eq!(v["installation"], "rmk-top30");
    assert_eq!(v["angle_unit"], "gon");
    assert_eq!(
        v["days"].as_array().unwrap().len(),
        8,
        "the non-finite record is ignored"
    );
    let d = &v["days"][3];
    assert_eq!(d["day"], "2001-02-18");
    assert_eq!(d["flights"], serde_json::json!(["10+11"]));
    assert!(d["boresight"]["kappa"]["value"].is_f64());
    assert!(
        d["boresight"]["kappa"].get("sigma").is_none(),
        "σ? is absent where unknown"
    );
    assert!(d["eo_std_position_m"].is_array() && d["eo_std_attitude"].is_array());
    for key in ["kind", "parameter", "statistic", "threshold", "message"] {
        assert!(d["flags"][0].get(key).is_some(), "flag key {key}");
    }
    assert_eq!(d["flags"][0]["kind"], "gnss_ins_quality");
    assert_eq!(d["excluded"], true);
    assert_eq!(d["review"]["excluded"], true);
    for part in ["all", "accepted"] {
        for key in ["n", "mean", "std_sample", "std_population"] {
            assert!(
                v["summary"][part].get(key).is_some(),
                "summary.{part}.{key}"
            );
        }
    }
    assert!(v["recommended"]["boresight"]["omega"]["sigma"].is_f64());
    assert_eq!(v["recommended"]["days"].as_array().unwrap().len(), 5);
    for key in ["day", "n", "mean", "std_sample"] {
        assert!(v["rolling"][0].get(key).is_some(), "rolling.{key}");
    }
    assert_eq!(v["dg_forecast"][0]["day"], "2001-01-29");
    assert_eq!(
        v["dg_forecast"][0]["rms_m"],
        serde_json::json!([0.174, 0.091, 0.536])
    );
}

// ---------------------------------------------------------------------------------------------
// Strip-dependent attitude from the strip means of the EO differences (no w0ₛ estimated).

/// Two strips "1" and "2" of `n` exposures with the given mean and STD (gon) of GNSS/INS minus
/// control-only attitude.
fn two_strips(
    mean_1_gon: [f64; 3],
    mean_2_gon: [f64; 3],
    std_gon: [f64; 3],
    n: u32,
) -> Vec<dgcal::stability::StripAttitudeDifference> {
    [("1", mean_1_gon), ("2", mean_2_gon)]
        .into_iter()
        .map(|(strip, mean)| dgcal::stability::StripAttitudeDifference {
            strip: strip.into(),
            n,
            mean_rad: mean.map(|v| v * GON),
            std_rad: std_gon.map(|v| v * GON),
        })
        .collect()
}

/// The upper 1 − p quantile of Student's t with ν degrees of freedom (F(1, ν) = t²(ν)).
fn t_quantile(p: f64, nu: f64) -> f64 {
    use statrs::distribution::{ContinuousCDF, StudentsT};
    StudentsT::new(0.0, 1.0, nu).unwrap().inverse_cdf(1.0 - p)
}

fn strip_jumps<'a>(report: &'a StabilityReport, d: &str) -> Vec<&'a dgcal::stability::Flag> {
    day(report, d)
        .flags
        .iter()
        .filter(|f| f.kind == FlagKind::StripAttitudeJump)
        .collect()
}

#[test]
fn strip_means_of_the_eo_differences_reveal_a_kappa_jump() {
    let std = [0.005, 0.005, 0.0086];
    let days = with(5, |d| {
        d.strip_attitude_differences =
            two_strips([0.001, 0.0, 0.021], [-0.001, 0.0, -0.021], std, 7)
    });
    let options = StabilityOptions::default();
    let report = analyse(&days, &[], &[], &options);
    let jumps = strip_jumps(&report, "2001-02-21");
    assert_eq!(jumps.len(), 1, "κ only: {jumps:#?}");
    let flag = jumps[0];
    assert_eq!(flag.parameter, "eo_strip_attitude.kappa");
    // Pooled two-sample t: t² = (Δ / (s_p·√(2/7)))², s_p² = 14·s²/12.
    let t = 0.042 / ((14.0 * 0.0086f64.powi(2) / 12.0).sqrt() * (2.0f64 / 7.0).sqrt());
    assert!(
        (flag.statistic / (t * t) - 1.0).abs() < 1e-9,
        "{}",
        flag.statistic
    );
    // Two-sided at α, Bonferroni over the three angles: t²₁₋α/6(12).
    let limit = t_quantile(options.alpha / 6.0, 12.0).powi(2);
    assert!(
        (flag.threshold / limit - 1.0).abs() < 1e-6,
        "{}",
        flag.threshold
    );
    for part in [
        "heading κ differs by 0.0420 gon",
        "between strip 1 and strip 2",
        "14 exposures",
    ] {
        assert!(flag.message.contains(part), "{part}: {}", flag.message);
    }
    let feb21 = day(&report, "2001-02-21");
    assert!(
        feb21.excluded,
        "a strip jump makes the day's κ untrustworthy"
    );
    assert!(!report.recommended.days.contains(&date("2001-02-21")));

    // The other way round: strip 2 is the higher one.
    let days = with(5, |d| {
        d.strip_attitude_differences = two_strips([0.0, 0.0, -0.021], [0.0, 0.0, 0.021], std, 7)
    });
    let report = analyse(&days, &[], &[], &options);
    let jumps = strip_jumps(&report, "2001-02-21");
    assert!(
        jumps[0].message.contains("between strip 2 and strip 1"),
        "{}",
        jumps[0].message
    );

    // An ω jump is told as such.
    let days = with(5, |d| {
        d.strip_attitude_differences = two_strips([0.015, 0.0, 0.0], [-0.015, 0.0, 0.0], std, 7)
    });
    let report = analyse(&days, &[], &[], &options);
    let jumps = strip_jumps(&report, "2001-02-21");
    assert_eq!(jumps.len(), 1);
    assert_eq!(jumps[0].parameter, "eo_strip_attitude.omega");
    assert!(
        jumps[0]
            .message
            .contains("attitude ω differs by 0.0300 gon")
    );
}

#[test]
fn a_noisy_day_without_a_jump_is_not_a_strip_jump() {
    // Feb 19-like: κ scatters by 0.035 gon within each strip, strip means 0.016 gon apart:
    // t ≈ 0.8, nowhere near the limit, whatever the day's EO STD says.
    let days = with(4, |d| {
        d.strip_attitude_differences = two_strips(
            [0.0, 0.0, 0.008],
            [0.0, 0.0, -0.008],
            [0.005, 0.005, 0.035],
            7,
        )
    });
    let report = analyse(&days, &[], &[], &StabilityOptions::default());
    assert!(strip_jumps(&report, "2001-02-19").is_empty());
    // Too few exposures for a within-strip scatter: no test at all.
    let days = with(5, |d| {
        d.strip_attitude_differences =
            two_strips([0.0, 0.0, 0.03], [0.0, 0.0, -0.03], [0.001; 3], 1)
    });
    let report = analyse(&days, &[], &[], &StabilityOptions::default());
    assert!(strip_jumps(&report, "2001-02-21").is_empty());
}

#[test]
fn estimated_heading_offsets_speak_for_kappa_and_flights_are_tested_apart() {
    use dgcal::stability::StripOffset;
    let jump = two_strips(
        [0.0, 0.0, 0.021],
        [0.0, 0.0, -0.021],
        [0.005, 0.005, 0.0086],
        7,
    );
    // w0ₛ estimated and insignificant (the adjustment modelled nothing worth flagging): the EO
    // means are not asked about κ again.
    let days = with(5, |d| {
        d.strip_attitude_differences = jump.clone();
        d.strip_heading_offsets = ["1", "2"]
            .iter()
            .map(|s| StripOffset {
                strip: (*s).into(),
                w0_rad: 0.0005 * GON,
                sigma_rad: 0.001 * GON,
            })
            .collect();
    });
    let report = analyse(&days, &[], &[], &StabilityOptions::default());
    assert!(strip_jumps(&report, "2001-02-21").is_empty());

    // Two flights on one day: each flight's strips against each other, named by flight. A
    // clean flight next to the jumping one must not hide or echo the jump.
    let mut days = with(5, |d| d.strip_attitude_differences = jump.clone());
    let clean = two_strips(
        [0.0, 0.0, 0.001],
        [0.0, 0.0, -0.001],
        [0.005, 0.005, 0.0086],
        7,
    );
    days.push(DayRecord {
        flight_id: Some("14b".into()),
        strip_attitude_differences: clean,
        ..days[5].clone()
    });
    let report = analyse(&days, &[], &[], &StabilityOptions::default());
    let jumps = strip_jumps(&report, "2001-02-21");
    assert_eq!(jumps.len(), 1, "{jumps:#?}");
    assert!(
        jumps[0].message.contains("of flight 14+15"),
        "{}",
        jumps[0].message
    );
}

#[test]
fn records_stored_before_the_strip_figures_still_decode() {
    let mut value = serde_json::to_value(&paper_days()[0]).unwrap();
    value
        .as_object_mut()
        .unwrap()
        .remove("strip_attitude_differences")
        .expect("serialised");
    let record: DayRecord = serde_json::from_value(value).unwrap();
    assert!(record.strip_attitude_differences.is_empty());
}

// ---------------------------------------------------------------------------------------------
// Simulated paper days through the engine: detection and false-alarm rates.

#[test]
fn the_simulated_feb_18_jump_is_flagged_and_ordinary_days_only_at_the_rate_alpha() {
    use dgcal::adjust::adjust;
    use dgcal::flight::validate_document;
    use dgcal::simulate::{PAPER_DAYS, PaperOptions, paper_days as simulate};
    const SEEDS: u64 = 50;
    let feb18 = date(PAPER_DAYS[3].day);
    let strict = StabilityOptions::default();
    let loose = StabilityOptions {
        alpha: 0.05,
        ..Default::default()
    };
    let (mut detected, mut false_strict, mut false_loose, mut ordinary) = (0, 0, 0, 0);
    for seed in 0..SEEDS {
        let records: Vec<DayRecord> = simulate(&PaperOptions::default(), 8, 1000 + seed)
            .iter()
            .map(|sim| {
                let flight = validate_document(&sim.document, &Default::default()).unwrap();
                let result = adjust(&flight).unwrap();
                DayRecord::from_adjustment(&result, 0.9).unwrap()
            })
            .collect();
        for (options, false_alarms) in [(&strict, &mut false_strict), (&loose, &mut false_loose)] {
            let report = analyse(&records, &[], &[], options);
            for d in &report.days {
                let eo_jump = d.flags.iter().any(|f| {
                    f.kind == FlagKind::StripAttitudeJump
                        && f.parameter.starts_with("eo_strip_attitude.")
                });
                if d.day == feb18 {
                    if options.alpha == strict.alpha {
                        let kappa = d
                            .flags
                            .iter()
                            .any(|f| f.parameter == "eo_strip_attitude.kappa");
                        detected += usize::from(kappa);
                    }
                } else {
                    *false_alarms += usize::from(eo_jump);
                }
            }
        }
        ordinary += 7;
        // Order does not matter to these flags.
        let mut reversed = records.clone();
        reversed.reverse();
        let a = analyse(&records, &[], &[], &strict);
        let b = analyse(&reversed, &[], &[], &strict);
        assert_eq!(
            serde_json::to_value(&a).unwrap(),
            serde_json::to_value(&b).unwrap()
        );
    }
    eprintln!(
        "Feb 18 detected {detected}/{SEEDS}; ordinary days flagged {false_strict}/{ordinary} at \
         α = {}, {false_loose}/{ordinary} at α = {}",
        strict.alpha, loose.alpha
    );
    assert!(
        detected >= 49,
        "Feb 18 detected in {detected} of {SEEDS} seeds"
    );
    // α = 0.001: 0.35 expected false days in 350; α = 0.05: 17.5 ± 4.1.
    assert!(
        false_strict <= 2,
        "{false_strict} false alarms at α = 0.001"
    );
    assert!(
        (7..=30).contains(&false_loose),
        "{false_loose} of {ordinary} ordinary days flagged at α = 0.05"
    );
}
