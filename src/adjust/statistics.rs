//! Adjustment statistics from the undamped normal equations at the solution:
//! σ0 = √(vᵀPv / r); Qxx of camera-side unknowns (S⁻¹) and of points
//! (Q_pp = V⁻¹ + V⁻¹ Wᵀ Q_cc W V⁻¹); redundancy numbers rᵢ = 1 − (J Qxx Jᵀ)ᵢᵢ of the whitened
//! observations; normalized residuals wᵢ = vᵢ / √(rᵢ) (Baarda, a priori σ0 = 1).

use nalgebra::{Matrix3, Vector3};

use super::evaluate::{PriorRow, State, frames, image_row, prior_rows};
use super::problem::{GROUP_IMAGE, Problem};
use super::reduced_factor::CameraCofactors;
use super::schur::PointBlock;
use super::solver::Solution;

/// Covariances (cofactors: multiply by σ0² for variances).
#[derive(Debug, Clone)]
pub struct Cofactors {
    pub camera: CameraCofactors,
    /// Q_pp per point.
    pub points: Vec<Option<Matrix3<f64>>>,
}

/// A whitened residual with its redundancy number.
#[derive(Debug, Clone)]
pub struct ObservationStatistic {
    pub group: usize,
    /// Image observation index, or the exposure / point of a prior.
    pub observation: Option<usize>,
    pub point: Option<usize>,
    /// Whitened residuals v/σ (2 for image, 3 for priors).
    pub v: Vec<f64>,
    pub redundancy: Vec<f64>,
}

impl ObservationStatistic {
    /// Normalized residuals wᵢ = (vᵢ/σᵢ)/√rᵢ.
    pub fn normalized(&self) -> Vec<f64> {
        self.v
            .iter()
            .zip(&self.redundancy)
            .map(|(v, r)| if *r > 1e-10 { v / r.sqrt() } else { 0.0 })
            .collect()
    }
}

/// Rows of observations minus unknowns.
pub fn redundancy(problem: &Problem, solution: &Solution) -> i64 {
    let image = problem.removed.iter().filter(|r| !**r).count() as i64 * 2;
    let priors = prior_rows(problem, &solution.state).len() as i64 * 3;
    let points = solution.points.iter().flatten().count() as i64 * 3;
    image + priors - solution.system.dimension() as i64 - points
}

fn point_columns(block: &PointBlock, m6: usize) -> Vec<(usize, nalgebra::RowVector3<f64>)> {
    // Camera-side columns of W_jᵀ (3 × n_c) as (column, 3-vector) pairs.
    let mut cols = Vec::new();
    for (e, w) in &block.w_exposures {
        for a in 0..6 {
            cols.push((6 * e + a, w.row(a).into_owned()));
        }
    }
    for (c, w) in &block.w_globals {
        cols.push((m6 + c, *w));
    }
    cols
}

/// Cofactor matrices of all unknowns.
pub fn cofactors(solution: &Solution, n_exposures: usize) -> Result<Cofactors, super::AdjustError> {
    let camera = solution
        .factor
        .cofactors()
        .map_err(|e| super::AdjustError::Numerical {
            message: format!("covariance: {e:?}"),
        })?;
    let m6 = 6 * n_exposures;
    let points = solution
        .points
        .iter()
        .map(|b| {
            b.as_ref().map(|b| {
                // Z = Wᵀ Q_cc W, as Σ_a w_aᵀ t_aᵀ with t_a = Σ_b Q[a, b] w_bᵀ.
                let cols = point_columns(b, m6);
                let mut z = Matrix3::zeros();
                for (ca, wa) in &cols {
                    let mut t = Vector3::zeros();
                    for (cb, wb) in &cols {
                        t += wb.transpose() * camera[(*ca, *cb)];
                    }
                    z += wa.transpose() * t.transpose();
                }
                b.v_inv + b.v_inv * z * b.v_inv
            })
        })
        .collect();
    Ok(Cofactors { camera, points })
}

/// Q_pc row block of point j against camera column `col`: −V⁻¹ Σ_b w_bᵀ Q[b, col].
fn q_point_camera(
    block: &PointBlock,
    cols: &[(usize, nalgebra::RowVector3<f64>)],
    q: &CameraCofactors,
    col: usize,
) -> Vector3<f64> {
    let mut s = Vector3::zeros();
    for (cb, wb) in cols {
        s += wb.transpose() * q[(*cb, col)];
    }
    -(block.v_inv * s)
}

/// Redundancy numbers and whitened residuals of every observation at the solution.
pub fn observation_statistics(
    problem: &Problem,
    state: &State,
    solution: &Solution,
    q: &Cofactors,
) -> Vec<ObservationStatistic> {
    let n_exp = problem.flight.exposures.len();
    let m6 = 6 * n_exp;
    let (active, _) = problem.active_columns();
    let qc = &q.camera;
    let frames = frames(problem, state);
    let mut out = Vec::new();
    for (j, block) in solution.points.iter().enumerate() {
        let Some(block) = block else { continue };
        let cols = point_columns(block, m6);
        let qpp = q.points[j].unwrap_or_default();
        // Q_pc of this point against each of its camera-side columns, computed once.
        let qpc: rustc_hash::FxHashMap<usize, Vector3<f64>> = cols
            .iter()
            .map(|(c, _)| (*c, q_point_camera(block, &cols, qc, *c)))
            .collect();
        for &i in &problem.point_observations[j] {
            if problem.removed[i] {
                continue;
            }
            let row = image_row(problem, state, &frames, i);
            let e = problem.flight.observations[i].exposure;
            // Camera-side entries of this row: exposure 6 + active globals.
            let mut jc: Vec<(usize, nalgebra::Vector2<f64>)> = (0..6)
                .map(|a| (6 * e + a, row.j_exposure.column(a).into_owned()))
                .collect();
            for (g, v) in &row.j_globals[..row.n_globals] {
                if let Some(c) = active[*g] {
                    jc.push((m6 + c, *v));
                }
            }
            // J Qxx Jᵀ = Jc Qcc Jcᵀ + 2 sym(Jc Qcp Jpᵀ) + Jp Qpp Jpᵀ.
            let mut m = nalgebra::Matrix2::zeros();
            for (ca, va) in &jc {
                for (cb, vb) in &jc {
                    m += va * vb.transpose() * qc[(*ca, *cb)];
                }
                let q_pa = qpc.get(ca).copied().unwrap_or_else(Vector3::zeros); // Q_p,ca
                let cross = va * (row.j_point * q_pa).transpose();
                m += cross + cross.transpose();
            }
            m += row.j_point * qpp * row.j_point.transpose();
            out.push(ObservationStatistic {
                group: GROUP_IMAGE,
                observation: Some(i),
                point: Some(j),
                v: vec![row.r.x, row.r.y],
                redundancy: vec![1.0 - m[(0, 0)], 1.0 - m[(1, 1)]],
            });
        }
    }
    for row in prior_rows(problem, state) {
        out.push(prior_statistic(&row, problem, q, m6, &active));
    }
    out
}

fn prior_statistic(
    row: &PriorRow,
    problem: &Problem,
    q: &Cofactors,
    m6: usize,
    active: &[Option<usize>],
) -> ObservationStatistic {
    let qc = &q.camera;
    let mut m = Matrix3::zeros();
    if let Some(e) = row.exposure {
        let mut jc: Vec<(usize, Vector3<f64>)> = (0..6)
            .map(|a| (6 * e + a, row.j_exposure.column(a).into_owned()))
            .collect();
        for (g, v) in &row.j_globals {
            if let Some(c) = active[*g] {
                jc.push((m6 + c, *v));
            }
        }
        for (ca, va) in &jc {
            for (cb, vb) in &jc {
                m += va * vb.transpose() * qc[(*ca, *cb)];
            }
        }
    }
    if let Some(j) = row.point {
        let qpp = q.points[j].unwrap_or_default();
        m += row.j_point * qpp * row.j_point.transpose();
    }
    let _ = problem;
    ObservationStatistic {
        group: row.group,
        observation: None,
        point: row.point,
        v: row.r.iter().copied().collect(),
        redundancy: (0..3).map(|a| 1.0 - m[(a, a)]).collect(),
    }
}

/// vᵀPv and Σrᵢ per observation group (Förstner's variance component estimate
/// σ̂²ₖ = vₖᵀPₖvₖ / rₖ).
pub fn group_sums(stats: &[ObservationStatistic]) -> [(usize, f64, f64); 4] {
    let mut out = [(0usize, 0.0, 0.0); 4];
    for s in stats {
        let g = &mut out[s.group];
        g.0 += 1;
        g.1 += s.v.iter().map(|v| v * v).sum::<f64>();
        g.2 += s.redundancy.iter().sum::<f64>();
    }
    out
}
