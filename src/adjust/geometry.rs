//! After a solution: object points the adjustment cannot stand behind. A point whose normal
//! block cannot be inverted (rays from coincident centres, parallel rays) is not determined;
//! a point behind a camera that sees it is a mirror solution. Both are left out — every
//! observation of the point removed, so the redundancy stays exact — and named in a warning;
//! the caller adjusts again.

use super::AdjustError;
use super::determinability;
use super::evaluate::frames;
use super::problem::Problem;
use super::result::Warning;
use super::solver::Solution;

/// Smallest reciprocal condition (λmin / λmax) of a point's normal block still counted as
/// determined.
const MIN_POINT_CONDITION: f64 = 1e-12;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Soundness {
    Sound,
    Undetermined,
    Behind,
}

/// Removes the observations of undetermined points and of points behind a camera. Returns
/// whether anything was removed (then the problem must be adjusted again).
pub fn drop_unsound_points(
    problem: &mut Problem,
    solution: &Solution,
    warnings: &mut Vec<Warning>,
) -> Result<bool, AdjustError> {
    let flight = problem.flight;
    let frames = frames(problem, &solution.state);
    let problem_ref: &Problem = problem;
    // Each point on its own, in parallel; the lists come out in point order.
    let soundness: Vec<Soundness> = problem_ref.map_points(|j| {
        if !problem_ref.point_active(j) {
            return Soundness::Sound;
        }
        let determined = solution
            .points
            .get(j)
            .and_then(Option::as_ref)
            .is_some_and(|b| {
                let eig = b.v.symmetric_eigenvalues();
                let (lo, hi) = (eig.min(), eig.max());
                hi > 0.0 && lo / hi > MIN_POINT_CONDITION && b.v_inv.iter().any(|v| *v != 0.0)
            });
        if !determined {
            return Soundness::Undetermined;
        }
        let x = solution.state.points[j];
        let in_front = problem_ref.point_observations[j]
            .iter()
            .filter(|i| !problem_ref.removed[**i])
            .all(|i| {
                let e = flight.observations[*i].exposure;
                let uvw = frames[e].rotation.tr_mul(&(x - solution.state.centres[e]));
                // The camera looks along its −z axis: a point in front has w < 0.
                uvw.z < 0.0
            });
        if in_front {
            Soundness::Sound
        } else {
            Soundness::Behind
        }
    });
    let of = |kind: Soundness| -> Vec<usize> {
        (0..soundness.len())
            .filter(|&j| soundness[j] == kind)
            .collect()
    };
    let (undetermined, behind) = (of(Soundness::Undetermined), of(Soundness::Behind));
    for (list, kind, why) in [
        (
            &undetermined,
            "point_not_determined",
            "its rays do not intersect (normal block not invertible)",
        ),
        (
            &behind,
            "point_behind_camera",
            "it lies behind a camera that sees it (a mirror solution)",
        ),
    ] {
        if list.is_empty() {
            continue;
        }
        let ids: Vec<String> = list.iter().map(|j| flight.points[*j].id.clone()).collect();
        for j in list {
            for i in problem.point_observations[*j].clone() {
                problem.removed[i] = true;
            }
        }
        warnings.push(Warning::new(
            kind,
            ids.clone(),
            format!("left out: {} — {why}", ids.join(", ")),
        ));
    }
    if undetermined.is_empty() && behind.is_empty() {
        return Ok(false);
    }
    determinability::check_geometry(problem)?;
    Ok(true)
}
