//! Robust re-weighting of the image observations (option `robust: huber`): Huber's
//! M-estimator (Huber 1964, *Robust estimation of a location parameter*; Huber 1981, *Robust
//! Statistics*, §7.8) by iteratively re-weighted least squares, for mission blocks where too
//! many observations are bad for data snooping's one-at-a-time removal.
//!
//! Each image observation's standardised residual is v̄ᵢ = |vᵢ|∞ / σᵢ (the larger of its x and
//! y residuals over the a priori σ, the image variance factor included); its weight factor is
//! Huber's ψ(v̄)/v̄:
//!
//!   wᵢ = 1 for v̄ᵢ ≤ k,   wᵢ = k / v̄ᵢ beyond,   k = [`HUBER_K`],
//!
//! so an observation is weighted wᵢ/σᵢ² and its influence grows no further than k·σᵢ. The
//! adjustment is repeated with the new weights until no weight changes by more than
//! [`TOLERANCE`]. Huber's estimate does not reject: a blunder keeps a small weight (k/v̄) and
//! still adds k·v̄ to vᵀPv, so σ0 stays above 1 on a day with blunders; every statistic is that
//! of the re-weighted adjustment, and the result says so (`robust`). With `snooping` as well,
//! snooping runs on the re-weighted adjustment and removes what Huber pointed at
//! (`tests/engine_robust.rs`: σ0 then within 0.15 of the day without its blunders).

use super::AdjustError;
use super::evaluate::image_residual;
use super::problem::Problem;
use super::result::{RobustObservation, RobustReport, Warning};
use super::solver::{self, Solution};

/// Huber's constant on the standardised residual (k = 2: a clean observation beyond 2σ is
/// down-weighted only slightly, about 5 % of them at all).
pub const HUBER_K: f64 = 2.0;
/// At most this many re-weighted adjustments.
const MAX_PASSES: usize = 30;
/// A pass changing no weight factor by more than this has converged.
const TOLERANCE: f64 = 1e-3;
/// Observations down-weighted below this factor are listed by name in the result.
pub const LISTED_BELOW: f64 = 0.5;

/// Standardised residual v̄ᵢ of every active image observation at the solution, without its
/// robust weight.
fn standardised(problem: &Problem, solution: &Solution) -> Vec<Option<f64>> {
    let state = &solution.state;
    let r_cam: Vec<_> = (0..state.centres.len())
        .map(|e| state.camera_rotation(problem, e))
        .collect();
    (0..problem.flight.observations.len())
        .map(|i| {
            (!problem.removed[i]).then(|| {
                let v = image_residual(problem, state, i, &r_cam) / problem.image_weight_roots[i];
                v.x.abs().max(v.y.abs())
            })
        })
        .collect()
}

/// Huber's weight factor ψ(v̄)/v̄ for a standardised residual.
pub fn huber_weight(v: f64) -> f64 {
    if v <= HUBER_K { 1.0 } else { HUBER_K / v }
}

/// Re-weights `problem`'s image observations and re-adjusts until the weights settle.
pub fn run(
    problem: &mut Problem,
    solution: &mut Solution,
    adjustments: &mut u32,
    warnings: &mut Vec<Warning>,
) -> Result<RobustReport, AdjustError> {
    let mut passes = 0;
    // The residuals of the last solution stay: the listing below needs them too.
    let (v, converged) = loop {
        let v = standardised(problem, solution);
        if passes == MAX_PASSES {
            break (v, false);
        }
        let mut change: f64 = 0.0;
        for (i, v) in v.iter().enumerate() {
            if let Some(v) = v {
                let w = huber_weight(*v);
                let root = &mut problem.image_weight_roots[i];
                change = change.max((w - *root * *root).abs());
                *root = w.sqrt();
            }
        }
        if change <= TOLERANCE {
            break (v, true);
        }
        *solution = solver::solve(problem, solution.state.clone())?;
        *adjustments += 1;
        passes += 1;
    };
    let flight = problem.flight;
    let weight = |i: usize| problem.image_weight_roots[i].powi(2);
    let mut listed: Vec<RobustObservation> = v
        .iter()
        .enumerate()
        .filter_map(|(i, v)| {
            let w = weight(i);
            v.filter(|_| w < LISTED_BELOW).map(|v| {
                let o = &flight.observations[i];
                RobustObservation {
                    exposure: flight.exposures[o.exposure].id.clone(),
                    point: flight.points[o.point].id.clone(),
                    weight: w,
                    standardised_residual: v,
                }
            })
        })
        .collect();
    listed.sort_by(|a, b| a.weight.total_cmp(&b.weight));
    let downweighted = problem
        .image_weight_roots
        .iter()
        .zip(&problem.removed)
        .filter(|(root, removed)| !**removed && **root < 1.0)
        .count();
    if !listed.is_empty() {
        warnings.push(Warning::new(
            "robust_downweighted",
            listed
                .iter()
                .map(|o| format!("{}/{}", o.exposure, o.point))
                .collect(),
            format!(
                "{} image observations carry less than half their weight after Huber re-weighting (residuals beyond {:.0}σ): likely blunders",
                listed.len(),
                HUBER_K / LISTED_BELOW
            ),
        ));
    }
    if !converged {
        warnings.push(Warning::new(
            "robust",
            Vec::new(),
            format!(
                "the robust weights did not settle within {MAX_PASSES} re-weighted adjustments; the last pass's are used"
            ),
        ));
    }
    Ok(RobustReport {
        method: "huber".into(),
        k: HUBER_K,
        passes: passes as u32,
        converged,
        downweighted,
        observations: listed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huber_weights_bound_the_influence_at_k_sigma() {
        assert_eq!(huber_weight(0.0), 1.0);
        assert_eq!(huber_weight(HUBER_K), 1.0);
        for v in [2.5, 4.0, 10.0, 100.0] {
            let w = huber_weight(v);
            // The weighted residual √w·v̄ grows as √(k·v̄), its influence w·v̄ stays at k.
            assert!((w * v - HUBER_K).abs() < 1e-12, "{v}: {w}");
        }
    }
}
