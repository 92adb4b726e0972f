//! Gauss–Newton with Levenberg–Marquardt damping on the reduced camera system.
//!
//! Starts undamped (photogrammetric problems with GNSS/INS or resection initial values are
//! close to linear); a step that raises vᵀPv is retried with damping N_ii·(1+λ), λ growing
//! tenfold per failure and shrinking tenfold per success. Converged when every update is below
//! `STEP_TOLERANCE` of its parameter's scale 1/√N_ii, or vᵀPv stops changing.

use std::sync::Arc;

use nalgebra::DVector;

use super::AdjustError;
use super::evaluate::{State, cost};
use super::problem::Problem;
use super::reduced_factor::{FactorError, ReducedFactor};
use super::result::IterationRecord;
use super::schur::{PointBlock, ReducedSystem, assemble, back_substitute, covisibility_pattern};

/// Largest update, in units of 1/√N_ii, still counted as converged.
pub const STEP_TOLERANCE: f64 = 5e-3;
/// Relative change of vᵀPv still counted as converged.
pub const COST_TOLERANCE: f64 = 1e-10;

/// The converged adjustment with the undamped normal equations at the solution.
#[derive(Debug)]
pub struct Solution {
    pub state: State,
    pub cost: f64,
    pub iterations: u32,
    pub converged: bool,
    pub reason: String,
    pub measured: f64,
    pub threshold: f64,
    pub history: Vec<IterationRecord>,
    pub system: ReducedSystem,
    pub points: Vec<Option<PointBlock>>,
    pub factor: ReducedFactor,
    /// Where `system` and `points` were linearised (the state before the last, negligible
    /// step, or `state` itself), and vᵀPv there.
    pub linearised_at: State,
    pub linearised_cost: f64,
}

/// Human name of reduced-system column `col`.
pub fn column_name(problem: &Problem, col: usize) -> String {
    let n_exp = problem.flight.exposures.len();
    if col < 6 * n_exp {
        let e = col / 6;
        let what = ["X0", "Y0", "Z0", "omega", "phi", "kappa"][col % 6];
        return format!("exposure {} {}", problem.flight.exposures[e].id, what);
    }
    let g = col - 6 * n_exp;
    let (cols, _) = problem.active_columns();
    let index = cols.iter().position(|c| *c == Some(g)).unwrap_or(0);
    problem.globals[index].name.clone()
}

fn factor(
    problem: &Problem,
    fac: &mut ReducedFactor,
    sys: &ReducedSystem,
) -> Result<(), AdjustError> {
    tracing::debug_span!("factor")
        .in_scope(|| fac.factor(sys))
        .map_err(|e| factor_error(problem, e))
}

fn factor_error(problem: &Problem, e: FactorError) -> AdjustError {
    match e {
        FactorError::Undetermined(col) => {
            let name = column_name(problem, col);
            AdjustError::undetermined(
                None,
                vec![name.clone()],
                format!(
                    "the normal equations are singular at {name}: the data cannot separate it from the other unknowns"
                ),
            )
        }
        FactorError::Numerical(message) => AdjustError::Numerical { message },
    }
}

fn apply(
    problem: &Problem,
    state: &State,
    dc: &DVector<f64>,
    dp: &[nalgebra::Vector3<f64>],
) -> State {
    let mut next = state.clone();
    let n_exp = problem.flight.exposures.len();
    for e in 0..n_exp {
        for a in 0..3 {
            next.centres[e][a] += dc[6 * e + a];
            next.body[e][a] += dc[6 * e + 3 + a];
        }
    }
    let (cols, _) = problem.active_columns();
    for (g, c) in cols.iter().enumerate() {
        if let Some(c) = c {
            next.globals[g] += dc[6 * n_exp + c];
        }
    }
    for (j, d) in dp.iter().enumerate() {
        next.points[j] += d;
    }
    next
}

fn scaled_step(
    sys: &ReducedSystem,
    points: &[Option<PointBlock>],
    dc: &DVector<f64>,
    dp: &[nalgebra::Vector3<f64>],
) -> f64 {
    let diag = sys.diagonal();
    let mut m: f64 = 0.0;
    for i in 0..dc.len() {
        m = m.max(dc[i].abs() * diag[i].max(0.0).sqrt());
    }
    for (b, d) in points.iter().zip(dp) {
        if let Some(b) = b {
            for a in 0..3 {
                m = m.max(d[a].abs() * b.v[(a, a)].max(0.0).sqrt());
            }
        }
    }
    m
}

/// Runs the LM iteration from `initial`.
pub fn solve(problem: &Problem, initial: State) -> Result<Solution, AdjustError> {
    solve_linearised(problem, initial, None)
}

/// The undamped normal equations at a state: reduced system, point blocks and vᵀPv.
pub type Linearised = (ReducedSystem, Vec<Option<PointBlock>>, f64);

/// Runs the LM iteration from `initial`, whose undamped normal equations are `linearised`
/// where the caller has them already (on `initial`'s covisibility pattern).
pub fn solve_linearised(
    problem: &Problem,
    initial: State,
    linearised: Option<Linearised>,
) -> Result<Solution, AdjustError> {
    let max_iterations = problem.flight.options.max_iterations;
    let mut state = initial;
    let mut lambda: f64 = 0.0;
    let mut history = Vec::new();
    let mut iterations = 0;
    let (mut sys, mut points, mut current) = match linearised {
        Some(l) => l,
        None => assemble(problem, &state, &covisibility_pattern(problem), 0.0),
    };
    let pattern = Arc::clone(&sys.pattern);
    // Where `sys` was linearised: `state`, or (`previous`) the state before an accepted step.
    let mut previous: Option<State> = None;
    let mut linearised_cost = current;
    if !current.is_finite() {
        return Err(AdjustError::Numerical {
            message: "the residuals at the initial values are not finite".into(),
        });
    }
    // Undamped first factorisation: a singular system is a refusal, not something to damp away.
    let mut fac = ReducedFactor::new(&pattern, sys.n_exposures, sys.n_globals)
        .map_err(|e| factor_error(problem, e))?;
    factor(problem, &mut fac, &sys)?;
    let mut reason = String::from("iteration limit");
    let mut measured = f64::NAN;
    let mut threshold = f64::NAN;
    let mut converged = false;
    while iterations < max_iterations {
        iterations += 1;
        let dc = tracing::debug_span!("reduced_solve")
            .in_scope(|| fac.solve(&sys.rhs))
            .map_err(|e| factor_error(problem, e))?;
        let dp = tracing::debug_span!("back_substitute")
            .in_scope(|| back_substitute(&points, &dc, problem.flight.exposures.len()));
        let step = scaled_step(&sys, &points, &dc, &dp);
        let candidate = apply(problem, &state, &dc, &dp);
        // A step that cannot converge by size needs the normal equations at the candidate if it
        // is accepted: linearise there right away (with the damping an acceptance leads to)
        // and take vᵀPv from that assembly instead of evaluating the residuals twice. The
        // system at `state` is not needed after such a step (a rejected one re-linearises at
        // `state` with more damping, below): it is freed first, so that one assembly is alive
        // at a time (`fresh`: `sys` and `points` are the candidate's).
        let fresh = step >= STEP_TOLERANCE;
        let new_cost = if fresh {
            let lambda_accepted = if lambda > 0.0 {
                (lambda / 10.0).max(1e-9)
            } else {
                0.0
            };
            drop(std::mem::take(&mut points));
            let (s, p, c) = assemble(problem, &candidate, &pattern, lambda_accepted);
            (sys, points) = (s, p);
            c
        } else {
            cost(problem, &candidate)
        };
        let accepted = new_cost.is_finite() && new_cost <= current * (1.0 + 1e-12);
        history.push(IterationRecord {
            iteration: iterations,
            cost: if accepted { new_cost } else { current },
            damping: lambda,
            max_scaled_step: step,
            accepted,
        });
        if accepted {
            let change = (current - new_cost).abs() / current.max(f64::MIN_POSITIVE);
            previous = Some(std::mem::replace(&mut state, candidate));
            current = new_cost;
            lambda = if lambda > 0.0 {
                (lambda / 10.0).max(1e-9)
            } else {
                0.0
            };
            if step < STEP_TOLERANCE {
                (reason, measured, threshold, converged) =
                    ("step below tolerance".into(), step, STEP_TOLERANCE, true);
            } else if change < COST_TOLERANCE {
                (reason, measured, threshold, converged) = (
                    "cost change below tolerance".into(),
                    change,
                    COST_TOLERANCE,
                    true,
                );
            }
        } else {
            lambda = if lambda == 0.0 { 1e-4 } else { lambda * 10.0 };
            if lambda > 1e12 {
                return Err(AdjustError::Diverged {
                    iterations,
                    cost: current,
                    message: "no step reduces vᵀPv even with strong damping".into(),
                });
            }
        }
        if converged && history.last().is_some_and(|h| h.damping == 0.0) {
            // The last step was undamped and negligible (or vᵀPv stopped changing): its normal
            // equations serve the statistics — linearised a negligible step earlier, or at
            // `state` itself where the step was assembled; vᵀPv is the one at `state`.
            if fresh {
                previous = None;
                linearised_cost = new_cost;
            }
            break;
        }
        if fresh && accepted && !converged {
            // `sys` is the candidate's, now `state`, damped as the next step needs.
            linearised_cost = new_cost;
        } else {
            drop(std::mem::take(&mut points));
            let (s, p, c) = assemble(
                problem,
                &state,
                &pattern,
                if converged { 0.0 } else { lambda },
            );
            (sys, points) = (s, p);
            linearised_cost = c;
            if !converged {
                current = c;
            }
        }
        previous = None;
        factor(problem, &mut fac, &sys)?;
        if converged {
            break;
        }
    }
    if !converged {
        // The last state is reported as it is, with the undamped normal equations there for
        // its statistics; the result says it did not converge and why.
        reason = format!("iteration limit: not converged within {max_iterations} iterations");
        measured = history.last().map_or(0.0, |h| h.max_scaled_step);
        threshold = STEP_TOLERANCE;
        drop(std::mem::take(&mut points));
        let (s, p, c) = assemble(problem, &state, &pattern, 0.0);
        (sys, points) = (s, p);
        factor(problem, &mut fac, &sys)?;
        previous = None;
        current = c;
        linearised_cost = c;
    }
    let linearised_at = previous.unwrap_or_else(|| state.clone());
    Ok(Solution {
        state,
        cost: current,
        iterations,
        converged,
        reason,
        measured,
        threshold,
        history,
        system: sys,
        points,
        factor: fac,
        linearised_at,
        linearised_cost,
    })
}
