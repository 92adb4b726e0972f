//! Adjustment statistics from the undamped normal equations at the solution:
//! σ0 = √(vᵀPv / r); Qxx of camera-side unknowns (S⁻¹) and of points
//! (Q_pp = V⁻¹ + V⁻¹ Wᵀ Q_cc W V⁻¹); redundancy numbers rᵢ = 1 − (J Qxx Jᵀ)ᵢᵢ of the whitened
//! observations; normalized residuals wᵢ = vᵢ / √(rᵢ) (Baarda, a priori σ0 = 1).

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use super::evaluate::{PriorRow, State, frames, image_row, prior_count, prior_rows};
use super::problem::{GROUP_IMAGE, ObservationGroup, PerGroup, Problem};
use super::reduced_factor::CameraCofactors;
use super::schur::{PointBlock, consecutive_parts};
use super::solver::Solution;

/// Covariances (cofactors: multiply by σ0² for variances).
#[derive(Debug, Clone)]
pub struct Cofactors {
    pub camera: CameraCofactors,
    /// Q_pp per point.
    pub points: Vec<Option<Matrix3<f64>>>,
}

/// The up to three rows of one observation (2 for image, 3 for priors), stored inline.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Rows {
    len: usize,
    x: [f64; 3],
}

impl Rows {
    /// The first `values.len()` (at most 3) rows.
    pub fn new(values: &[f64]) -> Self {
        let mut x = [0.0; 3];
        let len = values.len().min(3);
        x[..len].copy_from_slice(&values[..len]);
        Self { len, x }
    }
}

impl std::ops::Deref for Rows {
    type Target = [f64];

    fn deref(&self) -> &[f64] {
        &self.x[..self.len]
    }
}

impl<'a> IntoIterator for &'a Rows {
    type Item = &'a f64;
    type IntoIter = std::slice::Iter<'a, f64>;

    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl IntoIterator for Rows {
    type Item = f64;
    type IntoIter = std::iter::Take<std::array::IntoIter<f64, 3>>;

    fn into_iter(self) -> Self::IntoIter {
        self.x.into_iter().take(self.len)
    }
}

/// A whitened residual with its redundancy number.
#[derive(Debug, Clone)]
pub struct ObservationStatistic {
    pub group: ObservationGroup,
    /// Image observation index (image group only).
    pub observation: Option<usize>,
    /// The exposure of a GNSS or INS observation.
    pub exposure: Option<usize>,
    /// The point of an image or control observation.
    pub point: Option<usize>,
    /// Whitened residuals v/σ (2 for image, 3 for priors).
    pub v: Rows,
    pub redundancy: Rows,
}

impl ObservationStatistic {
    /// Normalized residuals wᵢ = (vᵢ/σᵢ)/√rᵢ.
    pub fn normalized(&self) -> Rows {
        let mut w = [0.0; 3];
        for (k, (v, r)) in self.v.iter().zip(self.redundancy.iter()).enumerate() {
            w[k] = if *r > 1e-10 { v / r.sqrt() } else { 0.0 };
        }
        Rows::new(&w[..self.v.len()])
    }
}

/// Rows of observations minus unknowns.
pub fn redundancy(problem: &Problem, solution: &Solution) -> i64 {
    let image = problem.removed.iter().filter(|r| !**r).count() as i64 * 2;
    debug_assert_eq!(
        prior_count(problem),
        prior_rows(problem, &solution.state).len()
    );
    let priors = prior_count(problem) as i64 * 3;
    let points = solution.points.iter().flatten().count() as i64 * 3;
    image + priors - solution.system.dimension() as i64 - points
}

fn point_columns(block: &PointBlock, m6: usize) -> Vec<(usize, nalgebra::RowVector3<f64>)> {
    // Camera-side columns of W_jᵀ (3 × n_c) as (column, 3-vector) pairs.
    let mut cols = Vec::with_capacity(6 * block.w_exposures.len() + block.w_globals.len());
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

/// Q_cc = S⁻¹ of the camera-side unknowns at the solution.
pub fn camera_cofactors(solution: &Solution) -> Result<CameraCofactors, super::AdjustError> {
    solution
        .factor
        .cofactors()
        .map_err(|e| super::AdjustError::Numerical {
            message: format!("covariance: {e:?}"),
        })
}

/// Cofactors of all unknowns and the statistics of every observation at the solution.
pub fn cofactors_and_statistics(
    problem: &Problem,
    state: &State,
    solution: &Solution,
) -> Result<(Cofactors, Vec<ObservationStatistic>), super::AdjustError> {
    let camera =
        tracing::debug_span!("camera_cofactors").in_scope(|| camera_cofactors(solution))?;
    Ok(tracing::debug_span!("point_statistics")
        .in_scope(|| point_statistics(problem, state, solution, camera)))
}

/// Given Q_cc: the points' cofactors Q_pp = V⁻¹ + V⁻¹ Wᵀ Q_cc W V⁻¹, and the redundancy
/// numbers and whitened residuals of every observation (image rows from J Qxx Jᵀ =
/// Jc Qcc Jcᵀ + 2 sym(Jc Qcp Jpᵀ) + Jp Qpp Jpᵀ with Qcp = −Q_cc W V⁻¹).
///
/// Per point, T = Wᵀ Q_cc (3 × its camera columns) serves both Q_pp = V⁻¹ + V⁻¹ T W V⁻¹ and
/// Q_pc = −V⁻¹ T; per exposure, the block of Q_cc over its 6 columns and the image globals is
/// gathered once for the Jc Qcc Jcᵀ of all its rows.
///
/// Points are independent: they are taken in fixed chunks (on rayon's pool where the block
/// is [`Problem::parallel`]), each writing its rows in place in point order, so every figure is
/// the same to the bit on any number of threads.
pub fn point_statistics(
    problem: &Problem,
    state: &State,
    solution: &Solution,
    camera: CameraCofactors,
) -> (Cofactors, Vec<ObservationStatistic>) {
    let n_exp = problem.flight.exposures.len();
    let m6 = 6 * n_exp;
    // The active image globals (boresight, self-calibration), in the order of every image
    // row's and every point's global entries.
    let img_globals: Vec<usize> = solution
        .points
        .iter()
        .flatten()
        .next()
        .map(|b| b.w_globals.iter().map(|(c, _)| *c).collect())
        .unwrap_or_default();
    let ne = 6 + img_globals.len();
    // Q_cc over (6 columns of e, image globals), column-major ne × ne, for every exposure.
    let q_exposure: Vec<Vec<f64>> = (0..n_exp)
        .map(|e| {
            let mut m = Vec::new();
            camera.gather(m6, &[e], &img_globals, &mut m);
            m
        })
        .collect();
    let context = PointContext {
        problem,
        state,
        frames: frames(problem, state),
        camera: &camera,
        q_exposure,
        ne,
        m6,
    };
    // Every chunk writes its points' Q_pp and its rows (one per kept observation) in place,
    // into disjoint parts of the two arrays: no chunk's list is copied into another.
    let rows_per_chunk: Vec<usize> = solution
        .points
        .chunks(POINT_CHUNK)
        .map(|c| c.iter().flatten().map(|b| b.w_exposures.len()).sum())
        .collect();
    let mut points: Vec<Option<Matrix3<f64>>> = vec![None; solution.points.len()];
    let n_rows: usize = rows_per_chunk.iter().sum();
    let mut out = Vec::with_capacity(n_rows + prior_count(problem));
    out.resize(n_rows, UNWRITTEN);
    let row_slices = consecutive_parts(&mut out, rows_per_chunk);
    let chunk = |(c, ((blocks, q), rows)): (usize, PointChunk<'_>)| {
        context.chunk(c * POINT_CHUNK, blocks, q, rows);
    };
    if problem.parallel() {
        solution
            .points
            .par_chunks(POINT_CHUNK)
            .zip(points.par_chunks_mut(POINT_CHUNK))
            .zip(row_slices)
            .enumerate()
            .for_each(chunk);
    } else {
        solution
            .points
            .chunks(POINT_CHUNK)
            .zip(points.chunks_mut(POINT_CHUNK))
            .zip(row_slices)
            .enumerate()
            .for_each(chunk);
    }
    let q = Cofactors { camera, points };
    let active = problem.active_columns().0;
    for row in prior_rows(problem, state) {
        out.push(prior_statistic(&row, problem, &q, m6, &active));
    }
    (q, out)
}

/// A chunk's point blocks, where its Q_pp go and where its image rows' statistics go.
type PointChunk<'a> = (
    (&'a [Option<PointBlock>], &'a mut [Option<Matrix3<f64>>]),
    &'a mut [ObservationStatistic],
);

/// What a row of [`point_statistics`]' array holds until its chunk writes it.
const UNWRITTEN: ObservationStatistic = ObservationStatistic {
    group: GROUP_IMAGE,
    observation: None,
    exposure: None,
    point: None,
    v: Rows {
        len: 0,
        x: [0.0; 3],
    },
    redundancy: Rows {
        len: 0,
        x: [0.0; 3],
    },
};

/// Points per unit of parallel work in [`point_statistics`]: a fixed size, so that the split
/// does not depend on the thread count.
const POINT_CHUNK: usize = 2048;

/// What every point's statistics read: the state's frames and the gathered Q_cc blocks.
struct PointContext<'a> {
    problem: &'a Problem<'a>,
    state: &'a State,
    frames: Vec<super::evaluate::Frame>,
    camera: &'a CameraCofactors,
    q_exposure: Vec<Vec<f64>>,
    ne: usize,
    m6: usize,
}

impl PointContext<'_> {
    /// Q_pp (into `points`) and the image rows' statistics (into `out`, one per kept
    /// observation) of the points `first..first + blocks.len()`.
    fn chunk(
        &self,
        first: usize,
        blocks: &[Option<PointBlock>],
        points: &mut [Option<Matrix3<f64>>],
        out: &mut [ObservationStatistic],
    ) {
        let (problem, state, ne, m6) = (self.problem, self.state, self.ne, self.m6);
        let (active, _) = problem.active_columns();
        let qc = self.camera;
        let mut written = 0;
        let mut t = Vec::new();
        let mut qpc: Vec<Vector3<f64>> = Vec::new();
        let mut jc = vec![[0.0; 2]; ne];
        let mut local = vec![0usize; ne];
        let (mut exposures, mut globals, mut q_local) = (Vec::new(), Vec::new(), Vec::new());
        for (offset, block) in blocks.iter().enumerate() {
            let Some(block) = block else { continue };
            let j = first + offset;
            let cols = point_columns(block, m6);
            // Q_cc over the point's columns, then T = Wᵀ Q_cc restricted to them (3 × nc).
            exposures.clear();
            exposures.extend(block.w_exposures.iter().map(|(e, _)| *e));
            globals.clear();
            globals.extend(block.w_globals.iter().map(|(c, _)| *c));
            qc.gather(m6, &exposures, &globals, &mut q_local);
            let nc = cols.len();
            t.clear();
            t.extend(q_local.chunks_exact(nc).map(|column| {
                let mut s = Vector3::zeros();
                for ((_, wa), q) in cols.iter().zip(column) {
                    s += wa.transpose() * *q;
                }
                s
            }));
            let mut z = Matrix3::zeros();
            for (tb, (_, wb)) in t.iter().zip(&cols) {
                z += wb.transpose() * tb.transpose();
            }
            let qpp = block.v_inv + block.v_inv * z * block.v_inv;
            points[offset] = Some(qpp);
            qpc.clear();
            qpc.extend(t.iter().map(|tb| -(block.v_inv * tb)));

            let n_obs = block.w_exposures.len();
            let kept = problem.point_observations[j]
                .iter()
                .copied()
                .filter(|i| !problem.removed[*i]);
            for (k, i) in kept.enumerate() {
                let row = image_row(problem, state, &self.frames, i);
                let e = problem.flight.observations[i].exposure;
                debug_assert_eq!(block.w_exposures[k].0, e);
                // Camera-side entries of this row (exposure 6 + active image globals) and
                // their local columns in the point's list.
                for a in 0..6 {
                    jc[a] = [row.j_exposure[(0, a)], row.j_exposure[(1, a)]];
                    local[a] = 6 * k + a;
                }
                let mut q = 6;
                for (g, v) in &row.j_globals[..row.n_globals] {
                    if active[*g].is_some() {
                        jc[q] = [v.x, v.y];
                        local[q] = 6 * n_obs + (q - 6);
                        q += 1;
                    }
                }
                debug_assert_eq!(q, ne);
                let qe = &self.q_exposure[e];
                let mut d = [0.0; 2];
                for (b, jb) in jc.iter().enumerate() {
                    let column = &qe[b * ne..(b + 1) * ne];
                    // Both rows in one pass (each sum in the same order as a separate one).
                    let mut u = [0.0; 2];
                    for (ja, q) in jc.iter().zip(column) {
                        u[0] += ja[0] * q;
                        u[1] += ja[1] * q;
                    }
                    for r in 0..2 {
                        d[r] += u[r] * jb[r];
                    }
                    // Cross term Jc Qcp Jpᵀ, twice (both triangles of the symmetric product).
                    let q_pb = qpc[local[b]];
                    for r in 0..2 {
                        d[r] += 2.0 * jb[r] * row.j_point.row(r).dot(&q_pb.transpose());
                    }
                }
                for r in 0..2 {
                    let jp = row.j_point.row(r);
                    d[r] += (jp * qpp).dot(&jp);
                }
                out[written] = ObservationStatistic {
                    group: GROUP_IMAGE,
                    observation: Some(i),
                    exposure: None,
                    point: Some(j),
                    v: Rows::new(&[row.r.x, row.r.y]),
                    redundancy: Rows::new(&[1.0 - d[0], 1.0 - d[1]]),
                };
                written += 1;
            }
        }
        debug_assert_eq!(written, out.len(), "one row per kept observation");
    }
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
        exposure: row.exposure,
        point: row.point,
        v: Rows::new(row.r.as_slice()),
        redundancy: Rows::new(&[0, 1, 2].map(|a| 1.0 - m[(a, a)])),
    }
}

/// Per observation group: the number of observations, vᵀPv and Σrᵢ (Förstner's variance
/// component estimate σ̂²ₖ = vₖᵀPₖvₖ / rₖ).
pub fn group_sums(stats: &[ObservationStatistic]) -> PerGroup<(usize, f64, f64)> {
    let mut out = PerGroup([(0usize, 0.0, 0.0); 4]);
    for s in stats {
        let g = &mut out[s.group];
        g.0 += 1;
        g.1 += s.v.iter().map(|v| v * v).sum::<f64>();
        g.2 += s.redundancy.iter().sum::<f64>();
    }
    out
}
