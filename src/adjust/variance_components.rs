//! Variance components per observation group (Förstner): iterated re-weighting until every
//! group's σ̂²ₖ = vₖᵀPₖvₖ / rₖ is 1, and the report of the factors found.

use super::AdjustError;
use super::problem::{ObservationGroup, Problem};
use super::result::{VarianceComponent, Warning};
use super::solver::{self, Solution};
use super::statistics::{ObservationStatistic, cofactors_and_statistics, group_sums};

/// At most this many re-weighted adjustments.
const MAX_PASSES: usize = 10;
/// A pass changing no factor by more than this (relative) has converged.
const TOLERANCE: f64 = 0.01;
/// Below this redundancy a group's factor is not estimated (it would rest on nothing).
const MIN_REDUNDANCY: f64 = 1.0;
/// Accumulated factors are kept within [1/LIMIT, LIMIT]: a group whose vᵀPv goes to zero
/// (or explodes) must not take the others' weight to infinity.
const LIMIT: f64 = 1e4;

/// Re-weights `problem` group by group and re-adjusts. Returns whether the estimate converged
/// (a warning says so where it did not).
pub fn estimate(
    problem: &mut Problem,
    solution: &mut Solution,
    adjustments: &mut u32,
    warnings: &mut Vec<Warning>,
) -> Result<bool, AdjustError> {
    let mut clamped: Vec<&'static str> = Vec::new();
    for _ in 0..MAX_PASSES {
        let (_, stats) = cofactors_and_statistics(problem, &solution.state, solution)?;
        let sums = group_sums(&stats);
        let mut done = true;
        for g in ObservationGroup::ALL {
            let (n, vpv, r) = sums[g];
            if n == 0 || r <= MIN_REDUNDANCY || !vpv.is_finite() {
                continue;
            }
            let s2 = vpv / r;
            if (s2 - 1.0).abs() > TOLERANCE {
                done = false;
            }
            let next = problem.variance_factors[g] * s2;
            let bounded = next.clamp(1.0 / LIMIT, LIMIT);
            if bounded != next && !clamped.contains(&g.name()) {
                clamped.push(g.name());
            }
            problem.variance_factors[g] = bounded;
        }
        if done {
            return Ok(true);
        }
        *solution = solver::solve(problem, solution.state.clone())?;
        *adjustments += 1;
    }
    let mut message = format!(
        "variance components did not settle within {MAX_PASSES} re-weighted adjustments; the factors reported are the last pass's"
    );
    if !clamped.is_empty() {
        message.push_str(&format!(
            "; the factors of {} were held at the limit 10^±4",
            clamped.join(", ")
        ));
    }
    warnings.push(Warning::new(
        "variance_components",
        clamped.iter().map(|s| s.to_string()).collect(),
        message,
    ));
    Ok(false)
}

/// The factor of every group that has observations: sqrt(vᵀPv / r) times the factor applied,
/// `None` (never NaN) where the redundancy is too small to estimate it.
pub fn report(
    problem: &Problem,
    stats: &[ObservationStatistic],
    converged: Option<bool>,
) -> Vec<VarianceComponent> {
    let sums = group_sums(stats);
    let flight = problem.flight;
    let u = flight.angle_unit.to_rad();
    let mut out = Vec::new();
    for g in ObservationGroup::ALL {
        let (n, vpv, r) = sums[g];
        if n == 0 {
            continue;
        }
        let factor = (r > 1e-9 && vpv.is_finite())
            .then(|| (vpv / r).sqrt() * problem.variance_factors[g].sqrt())
            .filter(|f| f.is_finite());
        let mean = |v: Vec<[f64; 3]>| -> Option<[f64; 3]> {
            (!v.is_empty())
                .then(|| [0, 1, 2].map(|a| v.iter().map(|x| x[a]).sum::<f64>() / v.len() as f64))
        };
        let (sigma, unit) = match g {
            ObservationGroup::Image => {
                let m = flight.observations.iter().map(|o| o.sigma_mm).sum::<f64>()
                    / flight.observations.len().max(1) as f64;
                (Some([m; 3]), "mm".to_string())
            }
            ObservationGroup::GnssPosition => (
                mean(
                    flight
                        .exposures
                        .iter()
                        .filter(|e| e.position.is_some())
                        .map(|e| e.sigma_position_m)
                        .collect(),
                ),
                "m".to_string(),
            ),
            ObservationGroup::InsAttitude => (
                mean(
                    flight
                        .exposures
                        .iter()
                        .filter(|e| e.attitude_rad.is_some())
                        .map(|e| e.sigma_attitude_rad.map(|s| s / u))
                        .collect(),
                ),
                flight.angle_unit.name().to_string(),
            ),
            ObservationGroup::Control => (
                mean(
                    flight
                        .points
                        .iter()
                        .filter(|p| p.is_control())
                        .filter_map(|p| p.sigma_m)
                        .collect(),
                ),
                "m".to_string(),
            ),
        };
        out.push(VarianceComponent {
            group: g.name().into(),
            n,
            redundancy: r,
            factor,
            converged,
            sigma_estimated: factor.and_then(|f| sigma.map(|s| s.map(|v| v * f))),
            unit,
        });
    }
    out
}
