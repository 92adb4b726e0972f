//! Long-term stability of a system calibration (seed paper, section 4): daily boresights and
//! GNSS/INS quality, rolling statistics, automatic flags with their evidence, reviews, events
//! and segments, the recommended calibration and its history, dashboard series and CSV.
//!
//! Pure and store-agnostic: the store reads [`DayRecord`]s, [`Review`]s and [`Event`]s, calls
//! [`analyse`], and serves the [`StabilityReport`] (or [`series`] / [`render_csv`] of it).
//!
//! The pipeline of [`analyse`]:
//! 1. records of the installation in [from, to], duplicates dropped, flights of a day combined
//!    (`combine.rs` says how);
//! 2. segments from the events that changed the calibration;
//! 3. the order-independent flags (`flags.rs`), then the sequential change tests in time order
//!    (`change.rs`), which also decide `excluded`;
//! 4. summary (all / accepted), rolling statistics, recommended calibration, DG forecast.
//!
//! Days are sorted internally, so the report does not depend on the order of the input.
//!
//! Wiring (store and HTTP):
//! - a finished adjustment: [`DayRecord::from_adjustment`]`(&result, options.correlation_limit)`;
//!   an import (`POST …/calibrations`): one `DayRecord` per row, angles converted to radians,
//!   `source` from the body, `check_rms_m` into `check_rms_dg_m` (or `dg_forecast_rms_m` where
//!   the import states the long-term calibration was applied, as the seed paper's table 5);
//! - pass records in ingestion order: a re-import of the same (day, source, flight id)
//!   supersedes the earlier one;
//! - `GET …/stability?from&to&window_days` → [`analyse`] with those options, JSON as is, or
//!   [`render_csv`] for `Accept: text/csv`; `GET …/series?parameter` → [`series`] of the report,
//!   [`SeriesError`] as a 400 (it lists the valid names);
//! - "which calibration was recommended on date D": [`recommendation_history`] and
//!   [`recommended_on`] (judged with today's reviews; the store may also keep each issued
//!   `recommended` it served).
//!
//! [`DayRecord`]: crate::stability::DayRecord
//! [`DayRecord::from_adjustment`]: crate::stability::DayRecord::from_adjustment
//! [`Review`]: crate::stability::Review
//! [`Event`]: crate::stability::Event
//! [`analyse`]: crate::stability::analyse
//! [`StabilityReport`]: crate::stability::StabilityReport
//! [`series`]: crate::stability::series
//! [`render_csv`]: crate::stability::render_csv
//! [`SeriesError`]: crate::stability::SeriesError
//! [`recommendation_history`]: crate::stability::recommendation_history
//! [`recommended_on`]: crate::stability::recommended_on

mod acceptance;
mod change;
mod combine;
mod csv;
mod day;
mod explanation;
mod flags;
mod options;
mod recommend;
mod report;
mod series;
pub mod statistics;
mod units;

use std::collections::BTreeMap;

use chrono::NaiveDate;

pub use acceptance::{
    AcceptanceError, AcceptanceSettings, AcceptanceThresholds, AngleTolerances, DEFAULT_SIGMA0_MAX,
};
pub use change::ChangeStatistics;
pub use csv::render_csv;
pub use day::{
    Correlation, DayRecord, Event, EventKind, Review, Sigma0Check, StripAttitudeDifference,
    StripOffset, TestedValue, canonical_parameter,
};
pub use explanation::Explanation;
pub use flags::{Flag, FlagKind};
pub use options::StabilityOptions;
pub use recommend::{RecommendationEntry, recommended_on};
pub use report::{
    AngleValue, BoresightValues, DgForecastRow, DgForecastSummary, EventReport, LengthValue,
    Recommended, ReportDay, ReviewReport, RollingRow, SegmentReport, StabilityReport, Summary,
    SummaryStats, TestSettings,
};
pub use series::{
    RowRange, SERIES_PARAMETERS, SeriesError, SeriesParameter, SeriesRow, series, series_between,
};
pub use units::DisplayUnit;

use combine::{CombinedDay, combine_days};
use recommend::Judged;
use statistics::{Summary3, rolling, summarise, tidy};

/// The long-term stability report of one installation (api-v1 "Stability").
pub fn analyse(
    days: &[DayRecord],
    reviews: &[Review],
    events: &[Event],
    options: &StabilityOptions,
) -> StabilityReport {
    let analysis = Analysis::run(days, reviews, events, options);
    analysis.report(events, options)
}

/// The calibration the DG forecast (seed paper table 5) applies to each day: the mean boresight
/// (rad) of the accepted days of the day's segment — the recommendation of that segment, so
/// that days before a calibration-changing event are forecast with their own segment's.
#[derive(Debug, Clone, PartialEq)]
pub struct ForecastCalibrations {
    /// Segment k + 1 starts at `starts[k]`.
    starts: Vec<NaiveDate>,
    boresight_rad: Vec<Option<[f64; 3]>>,
}

impl ForecastCalibrations {
    /// The boresight to apply to `day`; `None` where its segment has no accepted day.
    pub fn for_day(&self, day: NaiveDate) -> Option<[f64; 3]> {
        let k = self.starts.partition_point(|&s| s <= day);
        self.boresight_rad.get(k).copied().flatten()
    }
}

/// The long-term report (over all days, `options.from`/`to` ignored) and the calibrations the
/// DG forecast applies, from one analysis.
pub fn forecast_calibrations(
    days: &[DayRecord],
    reviews: &[Review],
    events: &[Event],
    options: &StabilityOptions,
) -> (StabilityReport, ForecastCalibrations) {
    let options = StabilityOptions {
        from: None,
        to: None,
        ..options.clone()
    };
    let analysis = Analysis::run(days, reviews, events, &options);
    let calibrations = ForecastCalibrations {
        starts: analysis.segment_starts.clone(),
        boresight_rad: recommend::segment_means(&analysis.judged()),
    };
    (analysis.report(events, &options), calibrations)
}

/// The recommended calibration as it stands after each change, judged with today's flags and
/// reviews (the store keeps what was actually issued at the time). Look a date up with
/// [`recommended_on`].
pub fn recommendation_history(
    days: &[DayRecord],
    reviews: &[Review],
    events: &[Event],
    options: &StabilityOptions,
) -> Vec<RecommendationEntry> {
    let analysis = Analysis::run(days, reviews, events, options);
    recommend::history(&analysis.judged(), options.angle_unit)
}

/// The series of one parameter straight from the records, without building the report: the
/// same rows as [`series`] of [`analyse`] with the same options (the analysis judges the days in
/// `options.from`/`to` as `analyse` does; `rows` only selects the rows returned).
pub fn series_of(
    days: &[DayRecord],
    reviews: &[Review],
    events: &[Event],
    options: &StabilityOptions,
    parameter: SeriesParameter,
    rows: RowRange,
) -> Vec<SeriesRow> {
    let analysis = Analysis::run(days, reviews, events, options);
    analysis.series(parameter, rows, options.angle_unit, options.window_days)
}

/// The analysed days in radians, before conversion to the report.
struct Analysis<'r> {
    installation: String,
    days: Vec<CombinedDay>,
    segment: Vec<usize>,
    segment_starts: Vec<NaiveDate>,
    reviews: Vec<Vec<&'r Review>>,
    flags: Vec<Vec<Flag>>,
    excluded: Vec<bool>,
    unresolved: Vec<Vec<String>>,
    change: Vec<ChangeStatistics>,
    scales: Vec<(usize, Option<[f64; 3]>)>,
    chi2_threshold: f64,
}

impl<'r> Analysis<'r> {
    fn run(
        records: &[DayRecord],
        reviews: &'r [Review],
        events: &[Event],
        options: &StabilityOptions,
    ) -> Self {
        let installation = options.installation.clone().unwrap_or_else(|| {
            records
                .iter()
                .map(|r| r.installation.to_string())
                .min()
                .unwrap_or_default()
        });
        let in_range = |day: NaiveDate| {
            options.from.is_none_or(|f| day >= f) && options.to.is_none_or(|t| day <= t)
        };
        let selected: Vec<&DayRecord> = records
            .iter()
            .filter(|r| r.installation == installation && in_range(r.day))
            .filter(|r| {
                // A non-finite boresight would poison every statistic; callers validate, this
                // is the last guard.
                let finite = r.boresight_rad.iter().all(|v| v.is_finite());
                if !finite {
                    tracing::warn!(stability.day = %r.day, stability.source = %r.source, "non-finite boresight ignored");
                }
                finite
            })
            .collect();
        let days = combine_days(&selected);

        let mut segment_starts: Vec<NaiveDate> = events
            .iter()
            .filter(|e| e.segments)
            .map(|e| e.day)
            .collect();
        segment_starts.sort();
        segment_starts.dedup();
        let segment: Vec<usize> = days
            .iter()
            .map(|d| segment_starts.partition_point(|&s| s <= d.day))
            .collect();

        // Reviews per day, oldest first: the last decides (ties by input order, stable sort).
        let mut by_day: BTreeMap<NaiveDate, Vec<&Review>> = BTreeMap::new();
        for r in reviews {
            by_day.entry(r.day).or_default().push(r);
        }
        let reviews: Vec<Vec<&Review>> = days
            .iter()
            .map(|d| {
                let mut list = by_day.remove(&d.day).unwrap_or_default();
                list.sort_by_key(|r| r.at);
                list
            })
            .collect();
        let decisions: Vec<Option<bool>> = reviews
            .iter()
            .map(|list| list.last().map(|r| r.excluded))
            .collect();
        let review_excluded: Vec<bool> = decisions.iter().map(|d| *d == Some(true)).collect();

        let fixed = flags::static_flags(&days, &segment, &review_excluded, options);
        let seq = change::sequential(&days, &segment, &fixed.flags, &decisions, options);
        Self {
            installation,
            days,
            segment,
            segment_starts,
            reviews,
            flags: seq.flags,
            excluded: seq.excluded,
            unresolved: fixed.unresolved,
            change: seq.change,
            scales: seq.scales,
            chi2_threshold: seq.chi2_threshold,
        }
    }

    fn judged(&self) -> Judged<'_> {
        Judged {
            days: &self.days,
            segment: &self.segment,
            excluded: &self.excluded,
            unresolved: &self.unresolved,
            segment_starts: &self.segment_starts,
        }
    }

    fn report(self, events: &[Event], options: &StabilityOptions) -> StabilityReport {
        let unit = options.angle_unit;
        let stats = |s: Summary3| SummaryStats {
            n: s.n,
            mean: s.mean.map(|v| v.map(|x| tidy(unit.from_rad(x)))),
            std_sample: s.std_sample.map(|v| v.map(|x| tidy(unit.from_rad(x)))),
            std_population: s.std_population.map(|v| v.map(|x| tidy(unit.from_rad(x)))),
        };
        let values: Vec<[f64; 3]> = self.days.iter().map(|d| d.boresight).collect();
        let accepted: Vec<[f64; 3]> = (0..self.days.len())
            .filter(|&i| !self.excluded[i])
            .map(|i| values[i])
            .collect();
        let summary = Summary {
            all: stats(summarise(&values)),
            accepted: stats(summarise(&accepted)),
        };

        let dates: Vec<NaiveDate> = self.days.iter().map(|d| d.day).collect();
        let include: Vec<bool> = self.excluded.iter().map(|e| !e).collect();
        let rolling = rolling(
            &dates,
            &values,
            &include,
            &self.segment,
            options.window_days.max(1),
        )
        .into_iter()
        .map(|p| RollingRow {
            day: p.day,
            n: p.n,
            mean: p.mean.map(|v| v.map(|x| tidy(unit.from_rad(x)))),
            std_sample: p.std_sample.map(|v| v.map(|x| tidy(unit.from_rad(x)))),
            std_population: p.std_population.map(|v| v.map(|x| tidy(unit.from_rad(x)))),
        })
        .collect();

        let recommended =
            recommend::recommended(&self.judged(), unit, options.recommend_vertical_offset);

        let dg_forecast: Vec<DgForecastRow> = self
            .days
            .iter()
            .filter_map(|d| {
                d.dg_forecast_rms_m.map(|rms_m| DgForecastRow {
                    day: d.day,
                    rms_m,
                    boresight: d
                        .dg_forecast_boresight_rad
                        .map(|b| b.map(|x| tidy(unit.from_rad(x)))),
                })
            })
            .collect();
        let dg_rows: Vec<[f64; 3]> = dg_forecast.iter().map(|r| r.rms_m).collect();
        let dg_forecast_summary = DgForecastSummary {
            n: dg_rows.len(),
            mean_rms_m: summarise(&dg_rows).mean,
            refreshing: false,
        };

        let mut event_reports: Vec<EventReport> = events
            .iter()
            .map(|e| EventReport {
                day: e.day,
                kind: e.kind,
                note: e.note.clone(),
                segments: e.segments,
            })
            .collect();
        event_reports.sort_by(|a, b| a.day.cmp(&b.day).then_with(|| a.note.cmp(&b.note)));

        let segments = (0..=self.segment_starts.len())
            .map(|k| {
                let members: Vec<[f64; 3]> = (0..self.days.len())
                    .filter(|&i| self.segment[i] == k && !self.excluded[i])
                    .map(|i| values[i])
                    .collect();
                let from = k.checked_sub(1).map(|j| self.segment_starts[j]);
                SegmentReport {
                    index: k,
                    from,
                    event: from.and_then(|f| {
                        events
                            .iter()
                            .filter(|e| e.segments && e.day == f)
                            .map(|e| e.kind)
                            .next()
                    }),
                    days: self.segment.iter().filter(|&&s| s == k).count(),
                    accepted: stats(summarise(&members)),
                    cusum_scale: self
                        .scales
                        .iter()
                        .find(|(s, _)| *s == k)
                        .and_then(|(_, scale)| *scale)
                        .map(|v| v.map(|x| tidy(unit.from_rad(x)))),
                }
            })
            .collect();

        let days = self
            .days
            .into_iter()
            .zip(self.flags)
            .zip(self.excluded)
            .zip(self.unresolved)
            .zip(self.change)
            .zip(self.reviews)
            .zip(self.segment)
            .map(
                |((((((day, flags), excluded), unresolved), change), reviews), segment)| {
                    report_day(
                        day, flags, excluded, unresolved, change, &reviews, segment, unit,
                    )
                },
            )
            .collect();

        StabilityReport {
            installation: self.installation,
            angle_unit: unit.name().to_string(),
            window_days: options.window_days,
            days,
            summary,
            recommended,
            rolling,
            dg_forecast,
            dg_forecast_summary,
            events: event_reports,
            segments,
            tests: TestSettings {
                alpha: options.alpha,
                chi2_threshold: self.chi2_threshold,
                cusum_k: options.cusum_k,
                cusum_h: options.cusum_h,
                correlation_limit: options.correlation_limit,
            },
        }
    }
}

#[expect(
    clippy::too_many_arguments,
    reason = "one row of the zipped per-day columns"
)]
fn report_day(
    day: CombinedDay,
    flags: Vec<Flag>,
    excluded: bool,
    unresolved: Vec<String>,
    change: ChangeStatistics,
    reviews: &[&Review],
    segment: usize,
    unit: DisplayUnit,
) -> ReportDay {
    ReportDay {
        day: day.day,
        flights: day.flights.into_iter().map(String::from).collect(),
        sources: day.sources.into_iter().map(String::from).collect(),
        segment,
        boresight: recommend::boresight_values(day.boresight, day.sigma, unit),
        eo_std_position_m: day.eo_std_position_m,
        eo_reference: day.eo_reference.as_deref().map(str::to_string),
        eo_std_attitude: day
            .eo_std_attitude
            .map(|v| v.map(|x| tidy(unit.from_rad(x)))),
        flags,
        excluded,
        review: reviews.last().map(|r| ReviewReport {
            excluded: r.excluded,
            reason: r.reason.clone(),
            reviewer: r.reviewer.clone(),
            at: r.at,
            count: reviews.len(),
        }),
        unresolved,
        change,
        sigma0: day.sigma0.map(|s| s.sigma0),
        position_offset: day.position_offset,
        check_rms_dg_m: day.check_rms_dg_m,
        check_rms_integrated_m: day.check_rms_integrated_m,
        dg_forecast_rms_m: day.dg_forecast_rms_m,
    }
}
