//! Statistical tests and reliability (Baarda): the global test of σ0, the parameters'
//! t-tests, the w-tests of every observation group, redundancy numbers and minimal detectable
//! blunders.

use statrs::distribution::{ChiSquared, ContinuousCDF, StudentsT};

use super::problem::{ObservationGroup, Problem};
use super::result::*;
use super::statistics::ObservationStatistic;
use super::summary::Adjusted;

/// δ0 of Baarda's B-method: α0 = 0.1 % two-sided, power 80 %.
pub const DELTA0: f64 = 4.13;
/// Critical normalized residual (α0 = 0.1 %).
pub const CRITICAL_W: f64 = 3.29;

/// Two-sided Student t quantile t(1 − α/2, r) for the parameter tests (r at least 1).
pub fn t_quantile(level: f64, redundancy: i64) -> f64 {
    let dof = redundancy.max(1) as f64;
    StudentsT::new(0.0, 1.0, dof)
        .map(|t| t.inverse_cdf(1.0 - level / 2.0))
        .unwrap_or(1.96)
}

/// The global test of the a posteriori variance factor at level `level`.
pub fn sigma0_test(sigma0: f64, redundancy: i64, level: f64) -> Sigma0Test {
    let r = redundancy.max(1) as f64;
    let chi = ChiSquared::new(r).ok();
    let lower = chi
        .as_ref()
        .map(|c| c.inverse_cdf(level / 2.0))
        .unwrap_or(0.0);
    let upper = chi
        .as_ref()
        .map(|c| c.inverse_cdf(1.0 - level / 2.0))
        .unwrap_or(f64::INFINITY);
    let statistic = r * sigma0 * sigma0;
    Sigma0Test {
        statistic,
        lower,
        upper,
        level,
        passed: redundancy > 0 && statistic >= lower && statistic <= upper,
    }
}

/// Internal reliability from the redundancy numbers: MDB ∇ᵢ = σᵢ·δ0/√rᵢ.
pub fn reliability(a: &Adjusted) -> Reliability {
    let p = a.problem;
    let flight = p.flight;
    let mut control_points = Vec::new();
    let mut min_r: Option<f64> = None;
    let mut max_mdb: Option<f64> = None;
    for s in a.stats {
        match (s.group, s.observation, s.point) {
            (ObservationGroup::Image, Some(i), _) => {
                let sigma = flight.observations[i].sigma_mm
                    * p.variance_factors[ObservationGroup::Image].sqrt();
                for r in &s.redundancy {
                    min_r = Some(min_r.map_or(*r, |m| m.min(*r)));
                    if *r > 1e-9 {
                        let mdb = sigma * DELTA0 / r.sqrt();
                        max_mdb = Some(max_mdb.map_or(mdb, |m| m.max(mdb)));
                    }
                }
            }
            (ObservationGroup::Control, _, Some(j)) => {
                let pt = &flight.points[j];
                let sigma = pt.sigma_m.unwrap_or([0.0; 3]);
                let vf = p.variance_factors[ObservationGroup::Control].sqrt();
                let r: [f64; 3] = [s.redundancy[0], s.redundancy[1], s.redundancy[2]];
                let mdb = [0, 1, 2].map(|k| {
                    if r[k] > 1e-9 {
                        sigma[k] * vf * DELTA0 / r[k].sqrt()
                    } else {
                        f64::INFINITY
                    }
                });
                control_points.push(ReliabilityEntry {
                    kind: "control".into(),
                    exposure: None,
                    point: Some(pt.id.clone()),
                    redundancy_number: r,
                    mdb: mdb.map(|m| if m.is_finite() { m } else { -1.0 }),
                });
            }
            _ => {}
        }
    }
    control_points.sort_by(|x, y| {
        let mx = x
            .redundancy_number
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min);
        let my = y
            .redundancy_number
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min);
        mx.total_cmp(&my)
    });
    Reliability {
        control_points,
        min_image_redundancy_number: min_r,
        max_image_mdb_mm: max_mdb,
    }
}

/// The component of largest |w| of one observation, and that w.
pub fn largest_w(s: &ObservationStatistic) -> (usize, f64) {
    s.normalized()
        .into_iter()
        .enumerate()
        .fold(
            (0, 0.0),
            |best, (k, w)| {
                if w.abs() > best.1.abs() { (k, w) } else { best }
            },
        )
}

/// The flagged-observation record of component `component` of `s` (api-v1.md).
pub fn flagged(
    problem: &Problem,
    s: &ObservationStatistic,
    component: usize,
    w: f64,
    removed: bool,
) -> FlaggedObservation {
    let flight = problem.flight;
    let (exposure, point) = match (s.group, s.observation) {
        (ObservationGroup::Image, Some(i)) => {
            let o = &flight.observations[i];
            (Some(o.exposure), Some(o.point))
        }
        _ => (s.exposure, s.point),
    };
    FlaggedObservation {
        group: s.group.name().into(),
        exposure: exposure.map(|e| flight.exposures[e].id.clone()),
        point: point.map(|j| flight.points[j].id.clone()),
        component: s.group.components().get(component).map(|c| c.to_string()),
        normalized_residual: w,
        removed,
    }
}

/// Every observation, of every group, whose w-test fails (|w| > [`CRITICAL_W`]), largest |w|
/// first; reported, not removed.
pub fn failed_w_tests(
    problem: &Problem,
    stats: &[ObservationStatistic],
) -> Vec<FlaggedObservation> {
    let mut out: Vec<FlaggedObservation> = stats
        .iter()
        .filter_map(|s| {
            let (k, w) = largest_w(s);
            (w.abs() > CRITICAL_W).then(|| flagged(problem, s, k, w, false))
        })
        .collect();
    out.sort_by(|a, b| {
        b.normalized_residual
            .abs()
            .total_cmp(&a.normalized_residual.abs())
    });
    out
}
