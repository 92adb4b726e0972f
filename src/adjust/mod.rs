//! The photogrammetric core: integrated GNSS/INS sensor orientation with self-calibration
//! (seed paper, equations 1–4). Pure and synchronous: no tokio, no SQL, no HTTP.
//!
//! Reading order: `rotation` → `collinearity` → `self_calibration` → `problem` (the unknowns)
//! → `evaluate` (residuals and Jacobians) → `schur` (point elimination) → `linear_solver`,
//! `reduced_factor` → `solver` (Levenberg–Marquardt) → `statistics` (cofactors, redundancy
//! numbers). [`adjust`] drives the policies: `screen` (what of the flight can take part),
//! `geometry` (points the solution cannot stand behind), `variance_components`, `snooping`,
//! `elimination`; then the product: `summary` (estimates), `statistical_tests` (tests and
//! reliability), `dg_check` (check points), `control_only` and `eo_differences`.

pub mod collinearity;
mod conditioning;
mod control_only;
mod deformation_grid;
mod determinability;
mod dg_check;
mod elimination;
mod eo_differences;
mod error;
pub mod evaluate;
pub mod forward_intersection;
mod frame_report;
mod geometry;
pub mod linear_solver;
mod point_elimination;
pub mod points_detail;
pub mod problem;
mod reduced_factor;
mod resection;
pub mod result;
pub mod robust;
pub mod rotation;
mod schur;
mod screen;
pub mod self_calibration;
mod snooping;
mod solver;
mod statistical_tests;
mod statistics;
mod summary;
mod variance_components;

pub use error::AdjustError;
pub use forward_intersection::{Calibration, PointSelection, direct_georeferencing};
pub use result::{AdjustmentResult, Warning};
pub use screen::preflight;

use problem::{Mode, ObservationGroup, Problem};
use result::{Convergence, ObservationCounts};
use statistics::cofactors_and_statistics;
use summary::Adjusted;

use crate::flight::{Flight, RobustMethod};

/// At most this many times are points behind a camera or undetermined left out and the flight
/// adjusted again.
const MAX_POINT_PASSES: usize = 3;

/// Adjusts one flight and computes its whole product (api-v1.md, "Adjustment result"): what
/// cannot take part left out with a warning, the integrated adjustment, optional variance
/// components, data snooping and elimination of insignificant parameters, statistics, the
/// control-only comparison and the check points.
pub fn adjust(flight: &Flight) -> Result<AdjustmentResult, AdjustError> {
    let screened = tracing::debug_span!("screen").in_scope(|| screen::screen(flight))?;
    let mut warnings = screened.warnings;
    let flight: &Flight = &screened.flight;
    let opts = &flight.options;
    let mut problem =
        tracing::debug_span!("problem").in_scope(|| Problem::new(flight, Mode::Integrated));
    determinability::check(&problem)?;
    let initial =
        tracing::debug_span!("initial_values").in_scope(|| resection::initial_state(&problem))?;
    let mut solution =
        tracing::debug_span!("solve").in_scope(|| solver::solve(&problem, initial))?;
    let mut adjustments = 1;
    for _ in 0..MAX_POINT_PASSES {
        if !geometry::drop_unsound_points(&mut problem, &solution, &mut warnings)? {
            break;
        }
        solution = tracing::debug_span!("solve_again")
            .in_scope(|| solver::solve(&problem, solution.state.clone()))?;
        adjustments += 1;
    }

    // Robust re-weighting first: variance components and snooping then work on its weights.
    let robust = match opts.robust {
        RobustMethod::None => None,
        RobustMethod::Huber => Some(robust::run(
            &mut problem,
            &mut solution,
            &mut adjustments,
            &mut warnings,
        )?),
    };

    let variance_converged = if opts.variance_components {
        Some(variance_components::estimate(
            &mut problem,
            &mut solution,
            &mut adjustments,
            &mut warnings,
        )?)
    } else {
        None
    };

    let mut flagged = Vec::new();
    // Cofactors and observation statistics of the current solution, kept while it holds.
    let mut cached = None;
    if opts.snooping {
        let snooped = tracing::debug_span!("snooping").in_scope(|| {
            snooping::run(&mut problem, &mut solution, &mut adjustments, &mut warnings)
        })?;
        flagged = snooped.flagged;
        cached = Some(snooped.statistics);
    }

    let eliminated = if opts.eliminate_insignificant {
        elimination::run(&mut problem, &mut solution, &mut cached, &mut adjustments)?
    } else {
        Vec::new()
    };

    // The statistics, then the control-only adjustment behind the EO differences: one after
    // the other, each on all cores. The control-only adjustment takes the integrated point
    // blocks over once the statistics are done with them (its first normal equations are
    // derived from them), so that one set of point blocks is alive at a time.
    let (q, stats) = match cached {
        Some(c) => c,
        None => tracing::debug_span!("statistics")
            .in_scope(|| cofactors_and_statistics(&problem, &solution.state, &solution))?,
    };
    let redundancy = statistics::redundancy(&problem, &solution);
    let unknowns = solution.system.dimension() + 3 * solution.points.iter().flatten().count();
    let boresight_rad = solution.state.boresight(&problem);
    let eo_differences = tracing::debug_span!("eo_differences").in_scope(|| {
        eo_differences::eo_differences(flight, &mut solution, &problem, boresight_rad)
    });
    if redundancy <= 0 {
        return Err(AdjustError::undetermined(
            None,
            Vec::new(),
            format!("the adjustment has no redundancy (r = {redundancy})"),
        ));
    }
    let sigma0 = (solution.cost / redundancy as f64).sqrt();
    if !sigma0.is_finite() || solution.state.globals.iter().any(|v| !v.is_finite()) {
        return Err(AdjustError::Numerical {
            message: "the solution is not finite".into(),
        });
    }
    // Every group's failing w-tests not already flagged by snooping (GNSS, INS and control
    // observations are tested, not removed).
    for f in statistical_tests::failed_w_tests(&problem, &stats) {
        let known = flagged
            .iter()
            .any(|g| g.group == f.group && g.exposure == f.exposure && g.point == f.point);
        if !known {
            flagged.push(f);
        }
    }
    if !solution.converged {
        warnings.push(Warning::new(
            "not_converged",
            Vec::new(),
            format!(
                "the adjustment did not converge ({}; last scaled step {:.3e}, tolerance {:.1e}): the figures are those of the last iteration",
                solution.reason, solution.measured, solution.threshold
            ),
        ));
    }
    // The result's sections, to the end of the function.
    let _summary = tracing::debug_span!("summary").entered();
    let view = Adjusted {
        problem: &problem,
        state: &solution.state,
        q: &q,
        stats: &stats,
        sigma0,
        eliminated: &eliminated,
        t_crit: statistical_tests::t_quantile(opts.significance_level, redundancy),
    };
    let calibration_correlation = summary::calibration_correlation(&view);
    warnings.extend(conditioning::near_singular(&calibration_correlation)?);
    let count = |g: ObservationGroup| stats.iter().filter(|s| s.group == g).count();
    let counts = ObservationCounts {
        image_points: problem.removed.iter().filter(|r| !**r).count(),
        gnss_positions: count(ObservationGroup::GnssPosition),
        ins_attitudes: count(ObservationGroup::InsAttitude),
        control_points: count(ObservationGroup::Control),
        unknowns,
    };
    if let (true, Some(reason)) = (
        eo_differences.reference.as_deref() == Some("control_only"),
        eo_differences.reason.as_ref(),
    ) {
        warnings.push(Warning::new(
            "eo_differences_model",
            Vec::new(),
            format!("EO differences against a control-only adjustment without self-calibration: {reason}"),
        ));
    }
    let mut result = AdjustmentResult {
        format: "dgcal.result/1".into(),
        flight_id: flight.flight_id.clone(),
        installation: flight.installation.clone(),
        day: flight.day.to_string(),
        angle_unit: flight.angle_unit.name().into(),
        converged: solution.converged,
        iterations: solution.iterations,
        sigma0,
        redundancy,
        sigma0_test: statistical_tests::sigma0_test(sigma0, redundancy, opts.significance_level),
        observations: counts,
        boresight: summary::boresight(&view),
        position_offsets: summary::position_offsets(&view),
        attitude_offsets: summary::attitude_offsets(&view),
        attitude_drifts: summary::attitude_drifts(&view),
        lever_arm: summary::lever_arm(&view),
        self_calibration: summary::self_calibration(&view),
        calibration_correlation,
        check_points: dg_check::check_points(&view),
        eo_differences,
        flagged_observations: flagged,
        warnings,
        variance_components: variance_components::report(&problem, &stats, variance_converged),
        reliability: statistical_tests::reliability(&view),
        exposures: summary::exposures(&view),
        object_points: summary::object_points(&view),
        object_points_detail: None,
        object_point_summary: None,
        convergence: Convergence {
            reason: solution.reason.clone(),
            measured: solution.measured,
            threshold: solution.threshold,
            history: solution.history.clone(),
            adjustments,
        },
        frame: None,
        robust,
    };
    if let Some(frame) = &flight.frame {
        frame_report::report(frame, flight.angle_unit, &mut result)?;
    }
    Ok(result)
}

/// What [`solve_only`] reports: the adjustment to convergence without the statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveSummary {
    pub iterations: u32,
    pub sigma0: f64,
    pub redundancy: i64,
    pub unknowns: usize,
    pub history: Vec<result::IterationRecord>,
}

/// The integrated adjustment to convergence only — initial values, Gauss–Newton/LM — without
/// covariances, snooping or the comparison adjustments: the figure the 1000-image benchmark
/// compares with Ceres' SPARSE_SCHUR.
pub fn solve_only(flight: &Flight) -> Result<SolveSummary, AdjustError> {
    let problem = Problem::new(flight, Mode::Integrated);
    determinability::check(&problem)?;
    let initial = resection::initial_state(&problem)?;
    let solution = solver::solve(&problem, initial)?;
    let redundancy = statistics::redundancy(&problem, &solution);
    Ok(SolveSummary {
        iterations: solution.iterations,
        sigma0: (solution.cost / redundancy.max(1) as f64).sqrt(),
        redundancy,
        unknowns: solution.system.dimension() + 3 * solution.points.iter().flatten().count(),
        history: solution.history,
    })
}

#[cfg(test)]
mod jacobian_tests;
#[cfg(test)]
mod statistics_tests;
