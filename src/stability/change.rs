//! The sequential change tests, run in time order within each segment against the calibration
//! of the segment's earlier accepted days:
//!
//! - **χ² congruence test** of the whole boresight triple: d = x − x̄_ref,
//!   T = dᵀ (Σ_day + S·(1 + 1/n))⁻¹ d ~ χ²(3), where S = diag of the reference days' sample
//!   variances (the between-day scatter) and S/n the covariance of their mean (the long-term
//!   calibration). A shift split across the three axes adds up here although no single angle
//!   stands out.
//! - **Two-sided CUSUM** per angle on zₜ = (xₜ − x̄_ref)/(s·sqrt(1 + 1/n)), s the robust day-to-day
//!   scatter of the segment (the moving-range scale, which steps and drifts do not inflate); these
//!   recursive residuals are independent N(0, 1) on a stable series (self-starting CUSUM):
//!   C⁺ₜ = max(0, C⁺ₜ₋₁ + zₜ − k), C⁻ₜ = max(0, C⁻ₜ₋₁ − zₜ − k), alarm above h.
//!
//! Days already flagged by the order-independent tests (bad GNSS/INS, σ0, …) and days excluded by
//! a reviewer do not move the CUSUM. A reviewer who accepts an alarmed day resets that angle's
//! sums: the level is then the accepted one. Accepted days join the reference as they come.

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use super::acceptance;
use super::combine::CombinedDay;
use super::explanation::Explanation;
use super::flags::{ANGLES, Flag, FlagKind, fmt_angle};
use super::options::StabilityOptions;
use super::statistics::{Distribution, Moments3, moving_range_scale, quantile};

/// The change-test evidence of one day (angles in the report's unit where they are angles).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChangeStatistics {
    /// Accepted earlier days of the segment the reference rests on.
    pub reference_days: usize,
    /// χ²(3) congruence statistic; `null` while the reference has too few days.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chi2: Option<f64>,
    /// CUSUM sums [ω, φ, κ] after this day (upper and lower), in units of the segment's
    /// `cusum_scale`.
    pub cusum_upper: [f64; 3],
    pub cusum_lower: [f64; 3],
}

/// A day's standing with reviewers: `Some(true)` excluded, `Some(false)` accepted.
pub(crate) type Decision = Option<bool>;

/// The result of the sequential pass.
pub(crate) struct Sequential {
    pub flags: Vec<Vec<Flag>>,
    pub excluded: Vec<bool>,
    pub change: Vec<ChangeStatistics>,
    /// (segment, the robust day-to-day scatter its CUSUM is standardised by, rad).
    pub scales: Vec<(usize, Option<[f64; 3]>)>,
    pub chi2_threshold: f64,
}

/// Runs the change tests and decides each day's `excluded` (api-v1: excluded by a reviewer, or
/// flagged and not accepted by one). `static_flags` are the order-independent flags.
pub(crate) fn sequential(
    days: &[CombinedDay],
    segment: &[usize],
    static_flags: &[Vec<Flag>],
    decisions: &[Decision],
    options: &StabilityOptions,
) -> Sequential {
    let n = days.len();
    let chi2_threshold =
        quantile(Distribution::ChiSquared(3.0), 1.0 - options.alpha).unwrap_or(f64::INFINITY);
    let mut flags: Vec<Vec<Flag>> = static_flags.to_vec();
    let mut excluded = vec![false; n];
    let mut change = Vec::with_capacity(n);
    let mut scales = Vec::new();
    let mut start = 0;
    while start < n {
        let end = (start..n)
            .find(|&k| segment[k] != segment[start])
            .unwrap_or(n);
        // Warnings (a failed σ0 test) do not keep a day out of the CUSUM: only flags that say
        // its boresight is unreliable do.
        let clean =
            |i: usize| decisions[i] != Some(true) && !static_flags[i].iter().any(|f| f.excludes);
        let scale = segment_scale(days, (start..end).filter(|&i| clean(i)));
        scales.push((segment[start], scale));
        let mut reference = Moments3::new(days[start].boresight);
        let (mut upper, mut lower) = ([0.0; 3], [0.0; 3]);
        for i in start..end {
            let day = &days[i];
            let mut stats = ChangeStatistics {
                reference_days: reference.n(),
                chi2: None,
                cusum_upper: upper,
                cusum_lower: lower,
            };
            let ready = reference.n() >= options.change_min_days.max(2);
            if let (true, Some(mean), Some(var)) = (ready, reference.mean(), reference.var_sample())
            {
                let d = Vector3::from(day.boresight) - Vector3::from(mean);
                let chi2 = congruence(day, &d, &var, reference.n());
                stats.chi2 = chi2;
                if let Some(t) = chi2.filter(|&t| t > chi2_threshold) {
                    flags[i].push(change_flag(t, chi2_threshold, &d, reference.n(), options));
                }
                for axis in 0..3 {
                    flags[i].extend(acceptance::boresight_flag(
                        axis,
                        d[axis],
                        reference.n(),
                        &options.acceptance,
                        options.angle_unit,
                    ));
                }
                if let (true, Some(scale)) = (clean(i), scale) {
                    for axis in 0..3 {
                        if scale[axis] <= 0.0 {
                            continue;
                        }
                        // Recursive residuals have variance s²(1 + 1/n): standardised so they
                        // are N(0, 1) whatever the reference size (a self-starting CUSUM).
                        let z = d[axis] / (scale[axis] * (1.0 + 1.0 / reference.n() as f64).sqrt());
                        upper[axis] = f64::max(0.0, upper[axis] + z - options.cusum_k);
                        lower[axis] = f64::max(0.0, lower[axis] - z - options.cusum_k);
                        let sum = upper[axis].max(lower[axis]);
                        if sum > options.cusum_h {
                            flags[i].push(cusum_flag(
                                axis,
                                sum,
                                upper[axis] > lower[axis],
                                options,
                            ));
                        }
                    }
                    stats.cusum_upper = upper;
                    stats.cusum_lower = lower;
                }
            }
            excluded[i] = match decisions[i] {
                Some(decision) => decision,
                None => flags[i].iter().any(|f| f.excludes),
            };
            if decisions[i] == Some(false) {
                // The reviewer accepted this level: restart the sums of the angles that alarmed.
                for f in flags[i].iter().filter(|f| f.kind == FlagKind::Cusum) {
                    if let Some(axis) = ANGLES.iter().position(|a| f.parameter.ends_with(a)) {
                        upper[axis] = 0.0;
                        lower[axis] = 0.0;
                    }
                }
            }
            if !excluded[i] {
                reference.add(&day.boresight);
            }
            change.push(stats);
        }
        start = end;
    }
    Sequential {
        flags,
        excluded,
        change,
        scales,
        chi2_threshold,
    }
}

fn segment_scale(days: &[CombinedDay], clean: impl Iterator<Item = usize>) -> Option<[f64; 3]> {
    let rows: Vec<usize> = clean.collect();
    let axis = |a: usize| {
        let v: Vec<f64> = rows.iter().map(|&i| days[i].boresight[a]).collect();
        moving_range_scale(&v)
    };
    Some([axis(0)?, axis(1)?, axis(2)?])
}

/// dᵀ (Σ_day + S·(1 + 1/n))⁻¹ d; `None` where the covariance is singular.
fn congruence(day: &CombinedDay, d: &Vector3<f64>, var: &[f64; 3], n: usize) -> Option<f64> {
    let sigma_day = day.covariance.unwrap_or_else(|| {
        day.sigma
            .map(|s| Matrix3::from_diagonal(&Vector3::from(s).map(|v| v * v)))
            .unwrap_or_else(Matrix3::zeros)
    });
    let scatter = Matrix3::from_diagonal(&Vector3::from(*var)) * (1.0 + 1.0 / n as f64);
    let inverse = (sigma_day + scatter).try_inverse()?;
    let t = (d.transpose() * inverse * d)[(0, 0)];
    t.is_finite().then_some(t)
}

fn change_flag(
    t: f64,
    threshold: f64,
    d: &Vector3<f64>,
    n: usize,
    options: &StabilityOptions,
) -> Flag {
    let unit = options.angle_unit;
    Flag {
        kind: FlagKind::ChangeTest,
        excludes: FlagKind::ChangeTest.excludes(),
        excess: None,
        unit: None,
        parameter: "boresight".to_string(),
        statistic: t,
        threshold,
        message: {
            let d = [d[0], d[1], d[2]];
            Explanation::new(move |f| {
                write!(
                    f,
                    "The boresight differs from the calibration of the {n} accepted earlier days \
                     by Δω {}, Δφ {}, Δκ {}: χ² = {t:.1} > {threshold:.1} (3 degrees of freedom, \
                     all three angles together). Has the sensor been moved?",
                    fmt_angle(d[0], unit),
                    fmt_angle(d[1], unit),
                    fmt_angle(d[2], unit)
                )
            })
        },
    }
}

fn cusum_flag(axis: usize, sum: f64, up: bool, options: &StabilityOptions) -> Flag {
    Flag {
        kind: FlagKind::Cusum,
        excludes: FlagKind::Cusum.excludes(),
        excess: None,
        unit: None,
        parameter: format!("boresight.{}", ANGLES[axis]),
        statistic: sum,
        threshold: options.cusum_h,
        message: {
            let h = options.cusum_h;
            Explanation::new(move |f| {
                write!(
                    f,
                    "Boresight {} has moved {} the accepted calibration over recent days (CUSUM \
                     {sum:.1} > {h:.1}): a step or a slow drift.",
                    ANGLES[axis],
                    if up { "above" } else { "below" },
                )
            })
        },
    }
}
