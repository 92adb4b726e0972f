//! Days are the unit: duplicate records are dropped and the flights of one day combined.
//!
//! How a day is combined from its k flights:
//! - boresight: where every flight has a full covariance, the generalised inverse-variance mean
//!   x = (Σ Σᵢ⁻¹)⁻¹ Σ Σᵢ⁻¹ xᵢ with covariance (Σ Σᵢ⁻¹)⁻¹; else where every flight has σ, the
//!   per-angle inverse-variance mean with σ = (Σ 1/σᵢ²)^-½; else the plain mean, without σ;
//! - EO STDs, check-point RMS and σ0: the pooled root mean square sqrt(Σ sᵢ² / k) (equal weight
//!   per flight: a calibration flight has a similar number of exposures each time), with the
//!   degrees of freedom added;
//! - σ0 test: the day fails where any flight failed (the worst statistic/threshold is kept);
//! - position offsets: inverse-variance mean, significant where any flight found it so;
//! - strip offsets and high correlations: all of them (strip ids prefixed by the flight where a
//!   day has several flights);
//! - per-strip attitude EO differences: kept per flight, as strips are only comparable within
//!   the flight that flew them.

use chrono::NaiveDate;
use compact_str::{CompactString, format_compact};
use nalgebra::{Matrix3, Vector3};

use super::day::{
    Correlation, DayRecord, Sigma0Check, StripAttitudeDifference, StripOffset, TestedValue,
};

/// One flight's per-strip attitude EO differences.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightStrips {
    /// The flight's name where the day has several flights, for the messages.
    pub flight: Option<CompactString>,
    /// Whether that flight's adjustment estimated heading offsets w0ₛ (which then speak for κ).
    pub heading_offsets_estimated: bool,
    pub strips: Vec<StripAttitudeDifference>,
}

/// One calendar day of one installation, combined from its flights (radians).
#[derive(Debug, Clone, PartialEq)]
pub struct CombinedDay {
    pub day: NaiveDate,
    pub flights: Vec<CompactString>,
    pub sources: Vec<CompactString>,
    pub boresight: [f64; 3],
    pub sigma: Option<[f64; 3]>,
    pub covariance: Option<Matrix3<f64>>,
    pub eo_std_position_m: Option<[f64; 3]>,
    pub eo_std_attitude: Option<[f64; 3]>,
    pub eo_dof: Option<u32>,
    pub eo_apriori_position_m: Option<[f64; 3]>,
    pub eo_apriori_attitude: Option<[f64; 3]>,
    pub strip_offsets: Vec<StripOffset>,
    pub sigma0: Option<Sigma0Check>,
    pub position_offset: [Option<TestedValue>; 3],
    pub correlations: Vec<Correlation>,
    pub check_rms_dg_m: Option<[f64; 3]>,
    pub check_rms_integrated_m: Option<[f64; 3]>,
    pub dg_forecast_rms_m: Option<[f64; 3]>,
    /// The boresight the forecast applied (rad): the first flight's that states one.
    pub dg_forecast_boresight_rad: Option<[f64; 3]>,
    /// Flights with per-strip attitude EO differences, in flight order.
    pub strip_attitude: Vec<FlightStrips>,
    /// The EO differences' reference adjustment (`DayRecord::eo_reference`) of the flights
    /// with EO statistics; `mixed` where they differ.
    pub eo_reference: Option<CompactString>,
}

/// The identity of a record: day, source and flight id.
fn record_key(r: &DayRecord) -> (NaiveDate, &str, &str) {
    (
        r.day,
        r.source.as_str(),
        r.flight_id.as_deref().unwrap_or(""),
    )
}

/// Drops duplicates (same day, source and flight id: the later record in input order wins, as a
/// re-import supersedes the earlier one) and combines the flights of each day, sorted by day.
pub fn combine_days(records: &[&DayRecord]) -> Vec<CombinedDay> {
    // A stable sort keeps duplicates in input order: the last of each run of equal keys wins.
    // Flights arrive in day order as a rule, so one linear check first spares the sort's
    // key comparisons (tens of thousands of string compares for ten years).
    let mut sorted: Vec<&DayRecord> = records.to_vec();
    if !sorted.is_sorted_by(|a, b| record_key(a) <= record_key(b)) {
        sorted.sort_by(|a, b| record_key(a).cmp(&record_key(b)));
    }
    let mut unique: Vec<&DayRecord> = Vec::with_capacity(sorted.len());
    for r in sorted {
        match unique.last_mut() {
            Some(last) if record_key(last) == record_key(r) => *last = r,
            _ => unique.push(r),
        }
    }
    unique
        .chunk_by(|a, b| a.day == b.day)
        .map(|flights| combine(flights[0].day, flights))
        .collect()
}

/// The common reference of the flights that have EO statistics (`mixed` where they differ).
fn eo_reference(flights: &[&DayRecord]) -> Option<CompactString> {
    let mut refs = flights
        .iter()
        .filter(|r| r.eo_std_position_m.is_some() || r.eo_std_attitude_rad.is_some())
        .map(|r| r.eo_reference.as_deref());
    let first = refs.next()?;
    if refs.all(|r| r == first) {
        first.map(CompactString::from)
    } else {
        Some("mixed".into())
    }
}

fn flight_name(r: &DayRecord) -> CompactString {
    r.flight_id.clone().unwrap_or_else(|| r.source.clone())
}

fn combine(day: NaiveDate, flights: &[&DayRecord]) -> CombinedDay {
    let (boresight, sigma, covariance) = combine_boresight(flights);
    let several = flights.len() > 1;
    let mut sources: Vec<CompactString> = flights.iter().map(|r| r.source.clone()).collect();
    sources.dedup();
    CombinedDay {
        day,
        flights: flights.iter().map(|r| flight_name(r)).collect(),
        sources,
        boresight,
        sigma,
        covariance,
        eo_reference: eo_reference(flights),
        eo_std_position_m: pooled(flights.iter().map(|r| r.eo_std_position_m)),
        eo_std_attitude: pooled(flights.iter().map(|r| r.eo_std_attitude_rad)),
        eo_dof: flights.iter().map(|r| r.eo_dof).sum(),
        eo_apriori_position_m: flights
            .iter()
            .find_map(|r| r.eo_apriori_position_m.as_deref().copied()),
        eo_apriori_attitude: flights
            .iter()
            .find_map(|r| r.eo_apriori_attitude_rad.as_deref().copied()),
        strip_offsets: flights
            .iter()
            .flat_map(|r| {
                r.strip_heading_offsets.iter().map(move |s| StripOffset {
                    strip: if several {
                        format_compact!("{}/{}", flight_name(r), s.strip)
                    } else {
                        s.strip.clone()
                    },
                    ..s.clone()
                })
            })
            .collect(),
        sigma0: combine_sigma0(flights),
        position_offset: std::array::from_fn(|axis| {
            combine_tested(flights.iter().filter_map(|r| r.position_offset[axis]))
        }),
        correlations: flights
            .iter()
            .flat_map(|r| r.high_correlations.iter().cloned())
            .collect(),
        check_rms_dg_m: pooled(flights.iter().map(|r| r.check_rms_dg_m)),
        check_rms_integrated_m: pooled(flights.iter().map(|r| r.check_rms_integrated_m)),
        dg_forecast_rms_m: pooled(flights.iter().map(|r| r.dg_forecast_rms_m)),
        dg_forecast_boresight_rad: flights.iter().find_map(|r| r.dg_forecast_boresight_rad),
        strip_attitude: flights
            .iter()
            .filter(|r| !r.strip_attitude_differences.is_empty())
            .map(|r| FlightStrips {
                flight: several.then(|| flight_name(r)),
                heading_offsets_estimated: !r.strip_heading_offsets.is_empty(),
                strips: r.strip_attitude_differences.clone(),
            })
            .collect(),
    }
}

type CombinedBoresight = ([f64; 3], Option<[f64; 3]>, Option<Matrix3<f64>>);

fn combine_boresight(flights: &[&DayRecord]) -> CombinedBoresight {
    let k = flights.len() as f64;
    let covariance = |r: &DayRecord| {
        r.boresight_covariance_rad2
            .as_deref()
            .map(|c| Matrix3::from_fn(|i, j| c[i][j]))
            .or_else(|| {
                r.boresight_sigma_rad
                    .map(|s| Matrix3::from_diagonal(&Vector3::from(s).map(|v| v * v)))
            })
    };
    let full = flights
        .iter()
        .all(|r| r.boresight_covariance_rad2.is_some());
    // Σ Σᵢ⁻¹ and Σ Σᵢ⁻¹ xᵢ in flight order; a missing or singular covariance falls through to
    // the plain mean.
    let weighted = flights.iter().try_fold(
        (Matrix3::zeros(), Vector3::zeros()),
        |(total, rhs): (Matrix3<f64>, Vector3<f64>), r| {
            let w = covariance(r)?.try_inverse()?;
            Some((total + w, rhs + w * Vector3::from(r.boresight_rad)))
        },
    );
    if let Some((total, rhs)) = weighted
        && let Some(cov) = total.try_inverse()
    {
        let x = cov * rhs;
        let sigma = [0, 1, 2].map(|i| cov[(i, i)].sqrt());
        return ([x[0], x[1], x[2]], Some(sigma), full.then_some(cov));
    }
    let mean = [0, 1, 2].map(|i| flights.iter().map(|r| r.boresight_rad[i]).sum::<f64>() / k);
    (mean, None, None)
}

/// sqrt(mean of squares) per axis over the flights that have the figure.
fn pooled(values: impl Iterator<Item = Option<[f64; 3]>>) -> Option<[f64; 3]> {
    let (n, sum) = values.flatten().fold((0usize, [0.0; 3]), |(n, s), v| {
        (n + 1, [0, 1, 2].map(|i| s[i] + v[i] * v[i]))
    });
    (n > 0).then(|| sum.map(|s| (s / n as f64).sqrt()))
}

fn combine_sigma0(flights: &[&DayRecord]) -> Option<Sigma0Check> {
    let checks = || flights.iter().filter_map(|r| r.sigma0);
    let n = checks().count() as f64;
    if n == 0.0 {
        return None;
    }
    let sigma0 = (checks().map(|c| c.sigma0 * c.sigma0).sum::<f64>() / n).sqrt();
    // The worst flight (largest statistic relative to its bound) speaks for the day.
    let worst = checks().max_by(|a, b| {
        let ra = a.statistic / a.threshold;
        let rb = b.statistic / b.threshold;
        ra.total_cmp(&rb)
    })?;
    Some(Sigma0Check {
        sigma0,
        passed: checks().all(|c| c.passed),
        ..worst
    })
}

fn combine_tested(values: impl Iterator<Item = TestedValue> + Clone) -> Option<TestedValue> {
    let n = values.clone().count() as f64;
    if n == 0.0 {
        return None;
    }
    let weight = |v: &TestedValue| 1.0 / (v.sigma * v.sigma);
    let total: f64 = values.clone().map(|v| weight(&v)).sum();
    let significant = values.clone().any(|v| v.significant);
    if !total.is_finite() || total <= 0.0 {
        return Some(TestedValue {
            value: values.clone().map(|v| v.value).sum::<f64>() / n,
            sigma: values.map(|v| v.sigma).fold(0.0, f64::max),
            significant,
        });
    }
    let value = values.map(|v| v.value * weight(&v)).sum::<f64>() / total;
    Some(TestedValue {
        value,
        sigma: total.sqrt().recip(),
        significant,
    })
}
