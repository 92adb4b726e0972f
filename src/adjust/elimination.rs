//! Elimination of insignificant parameters (conventions.md, "significant"): the testable
//! parameter with the smallest |t| below the critical value is held at zero and the flight
//! adjusted again, until every remaining one is significant.

use super::AdjustError;
use super::problem::Problem;
use super::solver::{self, Solution};
use super::statistical_tests::t_quantile;
use super::statistics::{self, Cofactors, ObservationStatistic, camera_cofactors};
use super::summary::Adjusted;

/// A parameter eliminated: global index, and its value, σ and t when it was eliminated.
pub type Eliminated = (usize, f64, f64, f64);

/// Eliminates one parameter at a time (module documentation). `cached` holds the statistics
/// of `solution` where they are known; they are replaced by those of the final solution.
pub fn run(
    problem: &mut Problem,
    solution: &mut Solution,
    cached: &mut Option<(Cofactors, Vec<ObservationStatistic>)>,
    adjustments: &mut u32,
) -> Result<Vec<Eliminated>, AdjustError> {
    let mut eliminated: Vec<Eliminated> = Vec::new();
    loop {
        // The parameter tests need Q_cc only; the points' cofactors follow at the end.
        let q = Cofactors {
            camera: camera_cofactors(solution)?,
            points: Vec::new(),
        };
        let r = statistics::redundancy(problem, solution);
        let sigma0 = (solution.cost / r.max(1) as f64).sqrt();
        let view = Adjusted {
            problem,
            state: &solution.state,
            q: &q,
            stats: &[],
            sigma0,
            eliminated: &eliminated,
            t_crit: t_quantile(problem.flight.options.significance_level, r),
        };
        let crit = view.t_critical();
        let weakest = (0..problem.globals.len())
            .filter(|g| !problem.held[*g] && problem.globals[*g].kind.is_testable())
            .filter_map(|g| {
                view.global_sigma(g)
                    .map(|s| (g, solution.state.globals[g], s))
            })
            .map(|(g, v, s)| (g, v, s, if s > 0.0 { v / s } else { 0.0 }))
            .filter(|(_, _, _, t)| t.abs() <= crit)
            .min_by(|a, b| a.3.abs().total_cmp(&b.3.abs()));
        let Some((g, v, s, t)) = weakest else {
            if cached.is_none() {
                *cached = Some(statistics::point_statistics(
                    problem,
                    &solution.state,
                    solution,
                    q.camera,
                ));
            }
            return Ok(eliminated);
        };
        *cached = None;
        eliminated.push((g, v, s, t));
        problem.held[g] = true;
        let mut state = solution.state.clone();
        state.globals[g] = 0.0;
        *solution = solver::solve(problem, state)?;
        *adjustments += 1;
    }
}
