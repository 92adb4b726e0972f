//! Flat time series for dashboards (Grafana's Infinity data source reads them as they are):
//! one row per day that has the figure, sorted by time, with RFC 3339 timestamps.
//!
//! Two sources give the same rows: a finished [`StabilityReport`] ([`series`], what a cached
//! report answers) and the analysis itself ([`series_of`](super::series_of), which builds no
//! report: a dashboard's first question after a change does not pay for the whole report).

use std::fmt::Write as _;

use chrono::{Datelike, NaiveDate};
use serde::Serialize;

use super::Analysis;
use super::combine::CombinedDay;
use super::report::{ReportDay, StabilityReport};
use super::statistics::{rolling, tidy};
use super::units::DisplayUnit;

/// One point of a series. Angles in the report's unit, lengths in metres.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeriesRow {
    /// Midnight UTC of the day, RFC 3339 (`2001-01-29T00:00:00Z`).
    pub day: String,
    pub value: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sigma: Option<f64>,
    /// The day carries at least one automatic flag.
    pub flagged: bool,
    pub excluded: bool,
    /// The unit of `value` and `sigma`: the report's angle unit, `m`, or `1` (σ0).
    pub unit: &'static str,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SeriesError {
    #[error("unknown parameter `{parameter}`; valid: {}", valid.join(", "))]
    UnknownParameter {
        parameter: String,
        valid: Vec<&'static str>,
    },
}

/// The parameters [`series`] knows.
pub const SERIES_PARAMETERS: [&str; 25] = [
    "boresight.omega",
    "boresight.phi",
    "boresight.kappa",
    "eo_std_position.x",
    "eo_std_position.y",
    "eo_std_position.z",
    "eo_std_attitude.omega",
    "eo_std_attitude.phi",
    "eo_std_attitude.kappa",
    "sigma0",
    "check_rms.x",
    "check_rms.y",
    "check_rms.z",
    "check_rms_integrated.x",
    "check_rms_integrated.y",
    "check_rms_integrated.z",
    "dg_forecast.x",
    "dg_forecast.y",
    "dg_forecast.z",
    "offset.a0",
    "offset.b0",
    "offset.c0",
    "rolling.omega",
    "rolling.phi",
    "rolling.kappa",
];

/// The figure a series parameter names (its group; the member is an index 0–2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Figure {
    Boresight,
    EoStdPosition,
    EoStdAttitude,
    Sigma0,
    CheckRms,
    CheckRmsIntegrated,
    DgForecast,
    Offset,
    /// The rolling mean, with the rolling sample STD as `sigma`.
    Rolling,
}

/// A parsed series parameter: which figure, which member.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeriesParameter {
    figure: Figure,
    index: usize,
}

impl SeriesParameter {
    /// Parses one of [`SERIES_PARAMETERS`]; any other name is a typed error listing them.
    pub fn parse(parameter: &str) -> Result<Self, SeriesError> {
        let (group, member) = parameter.split_once('.').unwrap_or((parameter, ""));
        let angle = ["omega", "phi", "kappa"].iter().position(|a| *a == member);
        let axis = ["x", "y", "z"].iter().position(|a| *a == member);
        let offset = ["a0", "b0", "c0"].iter().position(|a| *a == member);
        let (figure, index) = match group {
            "boresight" => (Figure::Boresight, angle),
            "eo_std_position" => (Figure::EoStdPosition, axis),
            "eo_std_attitude" => (Figure::EoStdAttitude, angle),
            "sigma0" if member.is_empty() => (Figure::Sigma0, Some(0)),
            "check_rms" => (Figure::CheckRms, axis),
            "check_rms_integrated" => (Figure::CheckRmsIntegrated, axis),
            "dg_forecast" => (Figure::DgForecast, axis),
            "offset" => (Figure::Offset, offset),
            "rolling" => (Figure::Rolling, angle),
            _ => (Figure::Boresight, None),
        };
        index
            .map(|index| Self { figure, index })
            .ok_or_else(|| SeriesError::UnknownParameter {
                parameter: parameter.to_string(),
                valid: SERIES_PARAMETERS.to_vec(),
            })
    }

    fn is_angle(self) -> bool {
        matches!(
            self.figure,
            Figure::Boresight | Figure::EoStdAttitude | Figure::Rolling
        )
    }

    fn unit(self, angle_unit: &'static str) -> &'static str {
        match self.figure {
            _ if self.is_angle() => angle_unit,
            Figure::Sigma0 => "1",
            _ => "m",
        }
    }

    /// The figure of a report day, as the report states it (rolling rows are matched by day).
    fn of_report(self, d: &ReportDay) -> Option<(f64, Option<f64>)> {
        let i = self.index;
        match self.figure {
            Figure::Boresight => {
                let a = d.boresight.as_array()[i];
                Some((a.value, a.sigma))
            }
            Figure::EoStdAttitude => d.eo_std_attitude.map(|v| (v[i], None)),
            Figure::Sigma0 => d.sigma0.map(|s| (s, None)),
            _ => self.of_lengths(
                d.eo_std_position_m,
                d.check_rms_dg_m,
                d.check_rms_integrated_m,
                d.dg_forecast_rms_m,
                &d.position_offset,
            ),
        }
    }

    /// The figure of an analysed day in radians and metres (rolling rows are matched by day).
    fn of_day(self, d: &CombinedDay) -> Option<(f64, Option<f64>)> {
        let i = self.index;
        match self.figure {
            Figure::Boresight => Some((d.boresight[i], d.sigma.map(|s| s[i]))),
            Figure::EoStdAttitude => d.eo_std_attitude.map(|v| (v[i], None)),
            Figure::Sigma0 => d.sigma0.map(|s| (s.sigma0, None)),
            _ => self.of_lengths(
                d.eo_std_position_m,
                d.check_rms_dg_m,
                d.check_rms_integrated_m,
                d.dg_forecast_rms_m,
                &d.position_offset,
            ),
        }
    }

    /// The figures in metres, which report and analysis hold alike.
    fn of_lengths(
        self,
        eo_std_position_m: Option<[f64; 3]>,
        check_rms_dg_m: Option<[f64; 3]>,
        check_rms_integrated_m: Option<[f64; 3]>,
        dg_forecast_rms_m: Option<[f64; 3]>,
        position_offset: &[Option<super::TestedValue>; 3],
    ) -> Option<(f64, Option<f64>)> {
        let i = self.index;
        let axis = |v: Option<[f64; 3]>| v.map(|v| (v[i], None));
        match self.figure {
            Figure::EoStdPosition => axis(eo_std_position_m),
            Figure::CheckRms => axis(check_rms_dg_m),
            Figure::CheckRmsIntegrated => axis(check_rms_integrated_m),
            Figure::DgForecast => axis(dg_forecast_rms_m),
            Figure::Offset => position_offset[i].map(|o| (o.value, Some(o.sigma))),
            _ => None,
        }
    }
}

/// Which days' rows a series returns (the analysis always judges all days).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RowRange {
    pub from: Option<NaiveDate>,
    pub to: Option<NaiveDate>,
}

impl RowRange {
    fn contains(self, day: NaiveDate) -> bool {
        self.from.is_none_or(|f| day >= f) && self.to.is_none_or(|t| day <= t)
    }
}

/// `2001-01-29T00:00:00Z` (chrono's general formatter costs more than the whole row).
fn midnight_utc(day: NaiveDate) -> String {
    let mut s = String::with_capacity(20);
    let _ = write!(
        s,
        "{:04}-{:02}-{:02}T00:00:00Z",
        day.year(),
        day.month(),
        day.day()
    );
    s
}

/// The series of `parameter` over the report's days; unknown names are a typed error listing the
/// valid ones. `rolling.*` is the rolling mean with the rolling sample STD as `sigma`.
pub fn series(report: &StabilityReport, parameter: &str) -> Result<Vec<SeriesRow>, SeriesError> {
    let parameter = SeriesParameter::parse(parameter)?;
    Ok(series_between(report, parameter, RowRange::default()))
}

/// [`series`] of a parsed parameter, the rows of the days in `rows` only.
pub fn series_between(
    report: &StabilityReport,
    parameter: SeriesParameter,
    rows: RowRange,
) -> Vec<SeriesRow> {
    let unit =
        parameter.unit(DisplayUnit::parse(&report.angle_unit).map_or("rad", DisplayUnit::name));
    report
        .days
        .iter()
        .zip(&report.rolling)
        .filter(|(day, _)| rows.contains(day.day))
        .filter_map(|(day, roll)| {
            let (value, sigma) = if parameter.figure == Figure::Rolling {
                (
                    roll.mean?[parameter.index],
                    roll.std_sample.map(|s| s[parameter.index]),
                )
            } else {
                parameter.of_report(day)?
            };
            Some(SeriesRow {
                day: midnight_utc(day.day),
                value,
                sigma,
                flagged: !day.flags.is_empty(),
                excluded: day.excluded,
                unit,
            })
        })
        .collect()
}

impl Analysis<'_> {
    /// The rows of one parameter straight from the analysed days, converted and tidied as the
    /// report converts them.
    pub(super) fn series(
        &self,
        parameter: SeriesParameter,
        rows: RowRange,
        unit: DisplayUnit,
        window_days: u32,
    ) -> Vec<SeriesRow> {
        let convert = |x: f64| {
            if parameter.is_angle() {
                tidy(unit.from_rad(x))
            } else {
                x
            }
        };
        let rolling = (parameter.figure == Figure::Rolling).then(|| {
            let dates: Vec<NaiveDate> = self.days.iter().map(|d| d.day).collect();
            let values: Vec<[f64; 3]> = self.days.iter().map(|d| d.boresight).collect();
            let include: Vec<bool> = self.excluded.iter().map(|e| !e).collect();
            rolling(&dates, &values, &include, &self.segment, window_days.max(1))
        });
        let row_unit = parameter.unit(unit.name());
        (0..self.days.len())
            .filter(|&k| rows.contains(self.days[k].day))
            .filter_map(|k| {
                let (value, sigma) = match &rolling {
                    Some(points) => {
                        let point = &points[k];
                        (
                            point.mean?[parameter.index],
                            point.std_sample.map(|s| s[parameter.index]),
                        )
                    }
                    None => parameter.of_day(&self.days[k])?,
                };
                Some(SeriesRow {
                    day: midnight_utc(self.days[k].day),
                    value: convert(value),
                    sigma: sigma.map(convert),
                    flagged: !self.flags[k].is_empty(),
                    excluded: self.excluded[k],
                    unit: row_unit,
                })
            })
            .collect()
    }
}
