//! GNSS/INS minus a control-only adjustment of the same flight (seed paper, tables 2 and 3):
//! position X̃0 − X0_AT; attitude (ω̃, φ̃, κ̃) − angles(R_P^L,AT · ΔR_P^Bᵀ) with the estimated
//! boresight (conventions.md, "Check points and EO differences").

use std::collections::BTreeMap;

use nalgebra::Vector3;

use super::control_only;
use super::problem::Problem;
use super::result::{EoDifferenceExposure, EoDifferenceStats, EoDifferences};
use super::rotation::angle_difference;
use super::solver::Solution;
use crate::flight::Flight;

/// Runs the control-only adjustment and compares. `boresight` is the integrated estimate
/// (radians). The control-only adjustment may take `integrated.points` over (see
/// [`control_only::adjust`]): call this after everything else that needs them.
pub fn eo_differences(
    flight: &Flight,
    integrated: &mut Solution,
    integrated_problem: &Problem,
    boresight: [f64; 3],
) -> EoDifferences {
    if !flight
        .exposures
        .iter()
        .any(|e| e.position.is_some() || e.attitude_rad.is_some())
    {
        return unavailable("the flight has no GNSS/INS observations to compare");
    }
    let n_control = flight.points.iter().filter(|p| p.is_control()).count();
    if n_control < 3 {
        return unavailable(&format!(
            "a control-only adjustment needs at least 3 control points; the flight has {n_control}"
        ));
    }
    let mut adjust =
        |keep| control_only::adjust(flight, integrated_problem, integrated, boresight, keep);
    // The reference keeps the flight's self-calibration where control alone determines it;
    // where it does not, the reference without it is used and recorded as such, so that days
    // are compared like with like.
    let mut fallback = None;
    let with_selfcal = if integrated_problem.self_calibration.is_empty() {
        adjust(true).map(|s| (s, "control_only"))
    } else {
        adjust(true)
            .map(|s| (s, "control_only_self_calibration"))
            .or_else(|e| {
                fallback = Some(format!(
                    "the control alone does not determine the self-calibration ({e})"
                ));
                adjust(false).map(|s| (s, "control_only"))
            })
    };
    let (state, reference) = match with_selfcal {
        Ok(s) => s,
        Err(e) => {
            return unavailable(&format!(
                "the control-only adjustment is not determined: {e}"
            ));
        }
    };
    let u = flight.angle_unit.to_rad();
    let mut exposures = Vec::new();
    for (e, exp) in flight.exposures.iter().enumerate() {
        let position_m = exp.position.map(|p| {
            let d = Vector3::from(p) - (state.centres[e] + integrated_problem.origin);
            [d.x, d.y, d.z]
        });
        let attitude = exp.attitude_rad.map(|obs| {
            let body_at = state.body[e];
            [0, 1, 2].map(|k| angle_difference(obs[k], body_at[k]) / u)
        });
        exposures.push(EoDifferenceExposure {
            id: exp.id.clone(),
            strip: exp.strip.clone(),
            time_s: exp.time_s,
            position_m,
            attitude,
        });
    }
    let block = Some(stats(exposures.iter()));
    let mut strips = BTreeMap::new();
    for s in flight.strips() {
        strips.insert(s.clone(), stats(exposures.iter().filter(|x| x.strip == s)));
    }
    EoDifferences {
        available: true,
        reason: fallback,
        reference: Some(reference.to_string()),
        block,
        strips,
        exposures,
    }
}

fn unavailable(reason: &str) -> EoDifferences {
    EoDifferences {
        available: false,
        reason: Some(reason.to_string()),
        ..Default::default()
    }
}

/// Mean and population STD (divide by n) over exposures.
fn stats<'a>(items: impl Iterator<Item = &'a EoDifferenceExposure>) -> EoDifferenceStats {
    let items: Vec<_> = items.collect();
    let pos: Vec<[f64; 3]> = items.iter().filter_map(|x| x.position_m).collect();
    let att: Vec<[f64; 3]> = items.iter().filter_map(|x| x.attitude).collect();
    let (pm, ps) = mean_std(&pos);
    let (am, asd) = mean_std(&att);
    EoDifferenceStats {
        n: items.len(),
        position_mean_m: pm,
        position_std_m: ps,
        attitude_mean: am,
        attitude_std: asd,
    }
}

fn mean_std(v: &[[f64; 3]]) -> (Option<[f64; 3]>, Option<[f64; 3]>) {
    if v.is_empty() {
        return (None, None);
    }
    let n = v.len() as f64;
    let mean = [0, 1, 2].map(|k| v.iter().map(|x| x[k]).sum::<f64>() / n);
    let std =
        [0, 1, 2].map(|k| (v.iter().map(|x| (x[k] - mean[k]).powi(2)).sum::<f64>() / n).sqrt());
    (Some(mean), Some(std))
}
