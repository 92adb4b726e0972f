//! Before adjusting: what of a production flight can take part. A point seen in one image
//! (tie or check point) carries no information; an exposure with fewer than 3 image
//! observations and no full GNSS/INS orientation cannot be oriented. Both are left out —
//! repeatedly, since leaving out an exposure can leave a point with one ray — and each is
//! named in a warning. What remains is refused only where it cannot determine what the
//! request asks for.

use std::borrow::Cow;

use super::AdjustError;
use super::determinability;
use super::problem::{Mode, Problem};
use super::result::Warning;
use crate::flight::{BoresightMode, Flight, LeverArmMode};

/// The flight as it will be adjusted, and what was left out of it.
#[derive(Debug, Clone)]
pub struct Screened<'a> {
    /// The input where nothing was left out; else a copy without the dropped exposures and
    /// observations (points keep their indices; a point without observations is inactive).
    pub flight: Cow<'a, Flight>,
    pub warnings: Vec<Warning>,
}

/// Leaves out what cannot take part (module documentation).
pub fn screen(flight: &Flight) -> Result<Screened<'_>, AdjustError> {
    let n_exp = flight.exposures.len();
    let mut kept_obs = vec![true; flight.observations.len()];
    let mut kept_exp = vec![true; n_exp];
    let mut single_ray: Vec<usize> = Vec::new();
    let mut under_observed: Vec<(usize, usize)> = Vec::new();
    let mut point_obs = vec![Vec::new(); flight.points.len()];
    for (i, o) in flight.observations.iter().enumerate() {
        point_obs[o.point].push(i);
    }
    loop {
        let mut changed = false;
        for (j, list) in point_obs.iter().enumerate() {
            let p = &flight.points[j];
            let kept: Vec<usize> = list.iter().copied().filter(|i| kept_obs[*i]).collect();
            if !p.is_control() && kept.len() == 1 {
                kept_obs[kept[0]] = false;
                single_ray.push(j);
                changed = true;
            }
        }
        let mut per_exposure = vec![0usize; n_exp];
        for (i, o) in flight.observations.iter().enumerate() {
            if kept_obs[i] {
                per_exposure[o.exposure] += 1;
            }
        }
        for (e, exp) in flight.exposures.iter().enumerate() {
            let full_prior = exp.position.is_some() && exp.attitude_rad.is_some();
            if kept_exp[e] && per_exposure[e] < 3 && !full_prior {
                kept_exp[e] = false;
                under_observed.push((e, per_exposure[e]));
                for (i, o) in flight.observations.iter().enumerate() {
                    if o.exposure == e {
                        kept_obs[i] = false;
                    }
                }
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let mut warnings = Vec::new();
    if !single_ray.is_empty() {
        single_ray.sort_unstable();
        single_ray.dedup();
        let ids: Vec<String> = single_ray
            .iter()
            .map(|j| flight.points[*j].id.clone())
            .collect();
        warnings.push(Warning::new(
            "single_ray_point",
            ids.clone(),
            format!(
                "left out: {} seen in one image only (a tie or check point needs two rays): {}",
                plural(ids.len(), "point", "points"),
                ids.join(", ")
            ),
        ));
    }
    if !under_observed.is_empty() {
        let ids: Vec<String> = under_observed
            .iter()
            .map(|(e, _)| flight.exposures[*e].id.clone())
            .collect();
        let detail: Vec<String> = under_observed
            .iter()
            .map(|(e, n)| format!("{} ({n})", flight.exposures[*e].id))
            .collect();
        warnings.push(Warning::new(
            "under_observed_exposure",
            ids,
            format!(
                "left out: {} with fewer than 3 image observations and no full GNSS/INS orientation: {}",
                plural(under_observed.len(), "exposure", "exposures"),
                detail.join(", ")
            ),
        ));
    }
    if warnings.is_empty() {
        return Ok(Screened {
            flight: Cow::Borrowed(flight),
            warnings,
        });
    }
    let mut index = vec![usize::MAX; n_exp];
    let mut exposures = Vec::new();
    for (e, exp) in flight.exposures.iter().enumerate() {
        if kept_exp[e] {
            index[e] = exposures.len();
            exposures.push(exp.clone());
        }
    }
    let observations: Vec<_> = flight
        .observations
        .iter()
        .zip(&kept_obs)
        .filter(|(_, k)| **k)
        .map(|(o, _)| {
            let mut o = *o;
            o.exposure = index[o.exposure];
            o
        })
        .collect();
    if exposures.is_empty() || observations.is_empty() {
        return Err(AdjustError::undetermined(
            Some("/observations"),
            Vec::new(),
            format!(
                "nothing is left to adjust: {}",
                warnings
                    .iter()
                    .map(|w| w.message.as_str())
                    .collect::<Vec<_>>()
                    .join("; ")
            ),
        ));
    }
    let pruned = Flight {
        exposures,
        observations,
        ..flight.clone()
    };
    lost_calibration(flight, &pruned)?;
    Ok(Screened {
        flight: Cow::Owned(pruned),
        warnings,
    })
}

/// Refuses where leaving exposures out took away every observation a requested calibration
/// parameter rests on.
fn lost_calibration(original: &Flight, pruned: &Flight) -> Result<(), AdjustError> {
    let opts = &original.options;
    let any = |f: &Flight, pos: bool| {
        f.exposures.iter().any(|e| {
            if pos {
                e.position.is_some()
            } else {
                e.attitude_rad.is_some()
            }
        })
    };
    if opts.boresight == BoresightMode::Estimate && any(original, false) && !any(pruned, false) {
        return Err(AdjustError::undetermined(
            Some("/adjustment/boresight"),
            ["omega", "phi", "kappa"]
                .map(|a| format!("boresight.{a}"))
                .to_vec(),
            "no exposure with an INS attitude is left once the under-observed exposures are left out: the boresight cannot be determined",
        ));
    }
    if opts.lever_arm == LeverArmMode::Estimate && any(original, true) && !any(pruned, true) {
        return Err(AdjustError::undetermined(
            Some("/adjustment/lever_arm"),
            ["x", "y", "z"].map(|a| format!("lever_arm.{a}")).to_vec(),
            "no exposure with a GNSS position is left once the under-observed exposures are left out: the lever arm cannot be determined",
        ));
    }
    Ok(())
}

fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// The checks of an adjustment that need no solution, for ingest: a flight that cannot be
/// adjusted at all is refused here, with the pointer of what is missing, before it is stored.
/// Returns the warnings the adjustment will carry.
pub fn preflight(flight: &Flight) -> Result<Vec<Warning>, AdjustError> {
    let screened = screen(flight)?;
    let problem = Problem::new(&screened.flight, Mode::Integrated);
    determinability::check(&problem)?;
    Ok(screened.warnings)
}
