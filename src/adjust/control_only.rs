//! The control-only adjustment of a flight — classical aerial triangulation from the image
//! observations and the control points, no GNSS/INS, boresight held — the reference of the EO
//! differences (seed paper, tables 2 and 3).
//!
//! Its first normal equations need no linearisation of their own. At the point where the
//! integrated solution was last linearised, with the boresight held at the value it had there,
//! every image row and every control row is the integrated one (R_P^L = R_B^L·ΔR_P^B is the
//! same rotation), so the control-only reduced system is the integrated one
//! - without the GNSS/INS rows, which touch the camera side only (J_eᵀJ_e, J_eᵀr, and their
//!   calibration columns): S_co = S − Σ J_eᵀJ_e, b_co = b + Σ J_eᵀr, vᵀPv_co = vᵀPv − Σ rᵀr;
//! - restricted to the exposures and the self-calibration columns (dropping a column of S drops
//!   that unknown from the points' elimination too, entry by entry).
//!
//! The body angles so found are relative to that held boresight; they are turned to the
//! estimated one at the end.

use std::sync::Arc;

use nalgebra::DVector;

use super::evaluate::{State, prior_rows};
use super::problem::{GROUP_CONTROL, GROUP_IMAGE, GlobalKind, Mode, Problem};
use super::rotation::{angles, rotation};
use super::schur::ReducedSystem;
use super::solver::{self, Linearised, Solution};
use super::{AdjustError, determinability};
use crate::flight::Flight;

/// Adjusts `flight` with control only, starting from the integrated `solution` of `ip`. The
/// body angles of the returned state are relative to `boresight` (radians, the integrated
/// estimate); `keep_self_calibration` keeps the flight's self-calibration terms.
///
/// Where the integrated normal equations are reused, their point blocks are taken over
/// (`solution.points` is left empty): a mission block's are the largest part of its memory.
pub fn adjust(
    flight: &Flight,
    ip: &Problem,
    solution: &mut Solution,
    boresight: [f64; 3],
    keep_self_calibration: bool,
) -> Result<State, AdjustError> {
    adjust_from(flight, ip, solution, boresight, keep_self_calibration, true)
}

/// The state of a converged solution; a reference that did not converge is no reference.
fn converged(s: Solution) -> Result<State, AdjustError> {
    if s.converged {
        Ok(s.state)
    } else {
        Err(AdjustError::Diverged {
            iterations: s.iterations,
            cost: s.cost,
            message: s.reason,
        })
    }
}

/// [`adjust`], starting from the integrated normal equations where `reuse_integrated` allows
/// and they fit, else from a linearisation of its own.
fn adjust_from(
    flight: &Flight,
    ip: &Problem,
    solution: &mut Solution,
    boresight: [f64; 3],
    keep_self_calibration: bool,
    reuse_integrated: bool,
) -> Result<State, AdjustError> {
    let without_terms;
    let flight = if keep_self_calibration {
        flight
    } else {
        let mut f = flight.clone();
        f.options.self_calibration.clear();
        without_terms = f;
        &without_terms
    };
    let mut problem = Problem::new(flight, Mode::ControlOnly);
    problem.origin = ip.origin;
    problem.removed = ip.removed.clone();
    // Same self-calibration terms as the integrated problem (which passed the full check) or
    // none: only the geometry needs checking.
    determinability::check_geometry(&problem)?;
    let reused = if reuse_integrated {
        from_integrated(ip, &problem, solution)
    } else {
        None
    };
    let state = match reused {
        Some((held, initial, linearised)) => {
            problem.boresight_fixed = held;
            converged(solver::solve_linearised(
                &problem,
                initial,
                Some(linearised),
            )?)?
        }
        None => {
            problem.boresight_fixed = boresight;
            converged(solver::solve(
                &problem,
                from_solution(ip, &problem, &solution.state, boresight),
            )?)?
        }
    };
    if problem.boresight_fixed == boresight {
        return Ok(state);
    }
    let back = rotation(boresight).transpose();
    let body = (0..state.body.len())
        .map(|e| angles(&(state.camera_rotation(&problem, e) * back)))
        .collect();
    Ok(State { body, ..state })
}

/// The integrated state as a control-only one: same points, poses and self-calibration, the
/// calibration unknowns dropped, body angles relative to `boresight`.
fn from_solution(ip: &Problem, cp: &Problem, state: &State, boresight: [f64; 3]) -> State {
    let back = rotation(boresight).transpose();
    State {
        centres: state.centres.clone(),
        body: (0..state.body.len())
            .map(|e| angles(&(state.camera_rotation(ip, e) * back)))
            .collect(),
        points: state.points.clone(),
        globals: control_globals(ip, cp, state),
    }
}

/// The control-only globals (self-calibration only) taken from the integrated ones.
fn control_globals(ip: &Problem, cp: &Problem, state: &State) -> Vec<f64> {
    let mut globals = vec![0.0; cp.globals.len()];
    let k = cp.self_calibration.len();
    if k == ip.self_calibration.len() {
        globals[cp.self_calibration_start..cp.self_calibration_start + k].copy_from_slice(
            &state.globals[ip.self_calibration_start..ip.self_calibration_start + k],
        );
    }
    globals
}

/// The control-only normal equations at the integrated linearisation point (module
/// documentation): the boresight held there, the control-only state there and its
/// linearisation. `None` where they are not the integrated ones restricted: other weights of
/// the image or control observations (variance components), or a self-calibration term that
/// is free in the control-only adjustment but held in the integrated one.
fn from_integrated(
    ip: &Problem,
    cp: &Problem,
    solution: &mut Solution,
) -> Option<([f64; 3], State, Linearised)> {
    for g in [GROUP_IMAGE, GROUP_CONTROL] {
        if ip.variance_factors[g] != cp.variance_factors[g] {
            return None;
        }
    }
    if cp.self_calibration.terms != ip.self_calibration.terms {
        return None;
    }
    let (ip_cols, ip_n) = ip.active_columns();
    let (cp_cols, cp_n) = cp.active_columns();
    // Control-only active column → integrated active column, and back.
    let mut map = vec![usize::MAX; cp_n];
    let mut to_control = vec![None; ip_n];
    for (g, param) in cp.globals.iter().enumerate() {
        let (Some(c), GlobalKind::SelfCalibration { term }) = (cp_cols[g], param.kind) else {
            return None;
        };
        map[c] = ip_cols[ip.self_calibration_start + term]?;
        to_control[map[c]] = Some(c);
    }
    let lin = &solution.linearised_at;
    let held = lin.boresight(ip);
    let initial = State {
        centres: lin.centres.clone(),
        body: lin.body.clone(),
        points: lin.points.clone(),
        globals: control_globals(ip, cp, lin),
    };

    let full = &solution.system;
    let n_exp = full.n_exposures;
    let m6 = 6 * n_exp;
    let rhs = DVector::from_iterator(
        m6 + cp_n,
        (0..m6)
            .map(|i| full.rhs[i])
            .chain(map.iter().map(|ci| full.rhs[m6 + ci])),
    );
    let mut sys = ReducedSystem {
        n_exposures: n_exp,
        n_globals: cp_n,
        pattern: Arc::clone(&full.pattern),
        blocks: full.blocks.clone(),
        border: full.border.select_rows(&map),
        global: full.global.select_rows(&map).select_columns(&map),
        rhs,
    };
    let mut cost = solution.linearised_cost;
    for row in prior_rows(ip, lin) {
        let Some(e) = row.exposure else { continue };
        cost -= row.r.norm_squared();
        let je = &row.j_exposure;
        sys.blocks[full.pattern.diagonal(e)] -= je.transpose() * je;
        let g = je.transpose() * row.r;
        for a in 0..6 {
            sys.rhs[6 * e + a] += g[a];
        }
        // GNSS/INS rows carry offsets, drifts and the lever arm, none of which the
        // control-only adjustment has; a self-calibration column would be a new model.
        if row
            .j_globals
            .iter()
            .any(|(g, _)| ip_cols[*g].is_some_and(|c| to_control[c].is_some()))
        {
            return None;
        }
    }
    // Taken over, not copied: nothing needs the integrated blocks after this.
    let mut points = std::mem::take(&mut solution.points);
    for b in points.iter_mut().flatten() {
        b.w_globals.retain_mut(|(ci, _)| match to_control[*ci] {
            Some(c) => {
                *ci = c;
                true
            }
            None => false,
        });
    }
    Some((held, initial, (sys, points, cost)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adjust::resection;
    use crate::adjust::schur::{assemble, covisibility_pattern};
    use crate::flight::validate_document;
    use crate::simulate::{PaperOptions, paper_days};

    fn close(a: &[f64], b: &[f64], what: &str) {
        let scale = b.iter().fold(0.0_f64, |m, v| m.max(v.abs())).max(1e-300);
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= 1e-12 * scale + 1e-9 * y.abs(),
                "{what}[{k}]: reused {x} vs assembled {y} (scale {scale})"
            );
        }
        assert_eq!(a.len(), b.len(), "{what}: lengths");
    }

    /// The reused normal equations are the control-only ones, assembled from scratch at the
    /// same state with the same held boresight: every block, the border, the global block,
    /// the right-hand side and vᵀPv. (A prior left in or subtracted with the wrong sign shows
    /// here; the solution itself would not show it, as later iterations relinearise.)
    #[test]
    fn reused_normal_equations_equal_the_control_only_assembly() {
        for (day, sim) in paper_days(&PaperOptions::default(), 3, 11)
            .into_iter()
            .enumerate()
        {
            let flight = validate_document(&sim.document, &Default::default()).unwrap();
            let ip = Problem::new(&flight, Mode::Integrated);
            let initial = resection::initial_state(&ip).unwrap();
            let mut solution = solver::solve(&ip, initial).unwrap();
            let mut cp = Problem::new(&flight, Mode::ControlOnly);
            cp.origin = ip.origin;
            let (held, state, (sys, points, cost)) =
                from_integrated(&ip, &cp, &mut solution).expect("reusable");
            cp.boresight_fixed = held;
            let (want, want_points, want_cost) =
                assemble(&cp, &state, &covisibility_pattern(&cp), 0.0);
            assert!(
                (cost - want_cost).abs() <= 1e-9 * want_cost,
                "day {day}: vᵀPv"
            );
            for (k, (a, b)) in sys.blocks.iter().zip(&want.blocks).enumerate() {
                close(a.as_slice(), b.as_slice(), &format!("day {day} block {k}"));
            }
            assert_eq!(sys.blocks.len(), want.blocks.len());
            close(sys.border.as_slice(), want.border.as_slice(), "border");
            close(sys.global.as_slice(), want.global.as_slice(), "global");
            close(sys.rhs.as_slice(), want.rhs.as_slice(), "rhs");
            for (a, b) in points.iter().zip(&want_points) {
                let (a, b) = (a.as_ref().unwrap(), b.as_ref().unwrap());
                assert_eq!(a.w_globals.len(), b.w_globals.len());
                for ((ca, wa), (cb, wb)) in a.w_globals.iter().zip(&b.w_globals) {
                    assert_eq!(ca, cb);
                    close(wa.as_slice(), wb.as_slice(), "w_globals");
                }
            }
        }
    }

    /// Both starts reach the same control-only solution, and it is not the integrated one.
    #[test]
    fn reusing_the_integrated_normal_equations_changes_nothing_but_the_cost() {
        let sim = paper_days(&PaperOptions::default(), 1, 5).pop().unwrap();
        let flight = validate_document(&sim.document, &Default::default()).unwrap();
        let ip = Problem::new(&flight, Mode::Integrated);
        let mut solution = solver::solve(&ip, resection::initial_state(&ip).unwrap()).unwrap();
        let b = solution.state.boresight(&ip);
        let reused = adjust_from(&flight, &ip, &mut solution, b, true, true).unwrap();
        assert!(
            solution.points.is_empty(),
            "the point blocks are taken over"
        );
        let own = adjust_from(&flight, &ip, &mut solution, b, true, false).unwrap();
        let mut moved: f64 = 0.0;
        for e in 0..flight.exposures.len() {
            let dx = (reused.centres[e] - own.centres[e]).norm();
            assert!(dx < 1e-6, "exposure {e}: centres differ by {dx} m");
            for a in 0..3 {
                let d = (reused.body[e][a] - own.body[e][a]).abs();
                assert!(d < 1e-9, "exposure {e} angle {a}: {d} rad");
            }
            moved = moved.max((reused.centres[e] - solution.state.centres[e]).norm());
        }
        assert!(moved > 1e-3, "control-only equals integrated ({moved} m)");
    }
}
