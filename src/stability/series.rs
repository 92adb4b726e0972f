//! Flat time series for dashboards (Grafana's Infinity data source reads them as they are):
//! one row per day that has the figure, sorted by time, with RFC 3339 timestamps.

use serde::Serialize;

use super::report::{ReportDay, StabilityReport};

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
    pub unit: String,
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

type Extract = fn(&ReportDay, usize) -> Option<(f64, Option<f64>)>;

fn extractor(parameter: &str) -> Option<(Extract, usize)> {
    let (group, member) = parameter.split_once('.').unwrap_or((parameter, ""));
    let angle = ["omega", "phi", "kappa"].iter().position(|a| *a == member);
    let axis = ["x", "y", "z"].iter().position(|a| *a == member);
    let offset = ["a0", "b0", "c0"].iter().position(|a| *a == member);
    let found: (Extract, Option<usize>) = match group {
        "boresight" => (
            |d, i| {
                let a = d.boresight.as_array()[i];
                Some((a.value, a.sigma))
            },
            angle,
        ),
        "eo_std_position" => (|d, i| d.eo_std_position_m.map(|v| (v[i], None)), axis),
        "eo_std_attitude" => (|d, i| d.eo_std_attitude.map(|v| (v[i], None)), angle),
        "sigma0" if member.is_empty() => (|d, _| d.sigma0.map(|s| (s, None)), Some(0)),
        "check_rms" => (|d, i| d.check_rms_dg_m.map(|v| (v[i], None)), axis),
        "check_rms_integrated" => (|d, i| d.check_rms_integrated_m.map(|v| (v[i], None)), axis),
        "dg_forecast" => (|d, i| d.dg_forecast_rms_m.map(|v| (v[i], None)), axis),
        "offset" => (
            |d, i| d.position_offset[i].map(|o| (o.value, Some(o.sigma))),
            offset,
        ),
        // Rolling rows are matched by day in `series`.
        "rolling" => (|_, _| None, angle),
        _ => return None,
    };
    found.1.map(|i| (found.0, i))
}

/// The series of `parameter` over the report's days; unknown names are a typed error listing the
/// valid ones. `rolling.*` is the rolling mean with the rolling sample STD as `sigma`.
pub fn series(report: &StabilityReport, parameter: &str) -> Result<Vec<SeriesRow>, SeriesError> {
    let Some((extract, index)) = extractor(parameter) else {
        return Err(SeriesError::UnknownParameter {
            parameter: parameter.to_string(),
            valid: SERIES_PARAMETERS.to_vec(),
        });
    };
    let rolling = parameter.starts_with("rolling.");
    let unit = match parameter.split('.').next() {
        Some("boresight" | "eo_std_attitude" | "rolling") => report.angle_unit.as_str(),
        Some("sigma0") => "1",
        _ => "m",
    };
    let rows = report
        .days
        .iter()
        .zip(&report.rolling)
        .filter_map(|(day, roll)| {
            let (value, sigma) = if rolling {
                (roll.mean?[index], roll.std_sample.map(|s| s[index]))
            } else {
                extract(day, index)?
            };
            Some(SeriesRow {
                day: format!("{}T00:00:00Z", day.day.format("%Y-%m-%d")),
                value,
                sigma,
                flagged: !day.flags.is_empty(),
                excluded: day.excluded,
                unit: unit.to_string(),
            })
        })
        .collect();
    Ok(rows)
}
