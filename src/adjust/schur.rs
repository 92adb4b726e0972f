//! Normal equations with the object points eliminated by Schur complement (3×3 blocks).
//!
//! With camera-side unknowns c (exposures, 6 each, then the active globals) and points p:
//! `[U W; Wᵀ V] [δc; δp] = [bc; bp]`, V block diagonal. Eliminating the points gives the
//! reduced system `S δc = bc − W V⁻¹ bp`, `S = U − W V⁻¹ Wᵀ`, and back-substitution
//! `δp_j = V_j⁻¹ (bp_j − W_jᵀ δc)`.

use std::sync::Arc;

use rustc_hash::FxHashMap;

use nalgebra::{DMatrix, DVector, Matrix3, Matrix6, Vector3};

use super::evaluate::{State, frames, image_row, prior_rows};
use super::problem::Problem;

/// The reduced camera system in block form: 6×6 exposure blocks on the covisibility pattern
/// (lower triangle), a dense global border and a dense global block.
#[derive(Debug, Clone)]
pub struct ReducedSystem {
    pub n_exposures: usize,
    pub n_globals: usize,
    /// (e1, e2) with e1 ≥ e2 → index into `blocks`.
    pub pattern: Arc<Pattern>,
    pub blocks: Vec<Matrix6<f64>>,
    /// Row g (active global column), columns 6e..6e+6.
    pub border: DMatrix<f64>,
    /// Lower triangle used; kept symmetric.
    pub global: DMatrix<f64>,
    pub rhs: DVector<f64>,
}

impl ReducedSystem {
    pub fn dimension(&self) -> usize {
        6 * self.n_exposures + self.n_globals
    }

    fn new(pattern: &Arc<Pattern>, n_exposures: usize, n_globals: usize) -> Self {
        Self {
            n_exposures,
            n_globals,
            pattern: Arc::clone(pattern),
            blocks: vec![Matrix6::zeros(); pattern.len()],
            border: DMatrix::zeros(n_globals, 6 * n_exposures),
            global: DMatrix::zeros(n_globals, n_globals),
            rhs: DVector::zeros(6 * n_exposures + n_globals),
        }
    }

    /// Adds `m` (rows of e1, columns of e2) into the lower triangle.
    fn add_exposure_block(&mut self, e1: usize, e2: usize, m: &Matrix6<f64>) {
        if e1 >= e2 {
            let k = self.pattern[&(e1, e2)];
            self.blocks[k] += m;
        } else {
            let k = self.pattern[&(e2, e1)];
            self.blocks[k] += m.transpose();
        }
    }

    /// The diagonal of the reduced matrix.
    pub fn diagonal(&self) -> DVector<f64> {
        let mut d = DVector::zeros(self.dimension());
        for e in 0..self.n_exposures {
            let b = &self.blocks[self.pattern[&(e, e)]];
            for i in 0..6 {
                d[6 * e + i] = b[(i, i)];
            }
        }
        for g in 0..self.n_globals {
            d[6 * self.n_exposures + g] = self.global[(g, g)];
        }
        d
    }
}

/// Per point: what back-substitution and the statistics need.
#[derive(Debug, Clone)]
pub struct PointBlock {
    /// V_j (undamped) and its damped inverse.
    pub v: Matrix3<f64>,
    pub v_inv: Matrix3<f64>,
    pub bp: Vector3<f64>,
    /// (exposure, W_ej = J_eᵀ J_p: 6×3) per kept observation.
    pub w_exposures: Vec<(usize, nalgebra::Matrix6x3<f64>)>,
    /// (active global column, W_gj row 1×3).
    pub w_globals: Vec<(usize, nalgebra::RowVector3<f64>)>,
}

/// The covisibility pattern: diagonal blocks and every pair of exposures that see one point.
pub fn covisibility_pattern(problem: &Problem) -> Arc<Pattern> {
    let mut pattern = Pattern::default();
    let n_exp = problem.flight.exposures.len();
    for e in 0..n_exp {
        let k = pattern.len();
        pattern.insert((e, e), k);
    }
    let obs = &problem.flight.observations;
    for list in &problem.point_observations {
        let exps: Vec<usize> = list
            .iter()
            .filter(|i| !problem.removed[**i])
            .map(|i| obs[*i].exposure)
            .collect();
        for (a, &e1) in exps.iter().enumerate() {
            for &e2 in &exps[..a] {
                let key = if e1 >= e2 { (e1, e2) } else { (e2, e1) };
                let k = pattern.len();
                pattern.entry(key).or_insert(k);
            }
        }
    }
    Arc::new(pattern)
}

/// Exposure pairs (e1 ≥ e2) of the reduced system → block index.
pub type Pattern = FxHashMap<(usize, usize), usize>;

/// Linearises everything at `state`, applies LM damping `lambda` (N_ii·(1+λ)) and eliminates
/// the points. Returns the reduced system, the per-point blocks and vᵀPv at `state`.
pub fn assemble(
    problem: &Problem,
    state: &State,
    pattern: &Arc<Pattern>,
    lambda: f64,
) -> (ReducedSystem, Vec<Option<PointBlock>>, f64) {
    let n_exp = problem.flight.exposures.len();
    let (cols, n_glob) = problem.active_columns();
    let m6 = 6 * n_exp;
    let mut sys = ReducedSystem::new(pattern, n_exp, n_glob);
    let mut cost = 0.0;
    let n_points = problem.flight.points.len();
    let mut v = vec![Matrix3::zeros(); n_points];
    let mut bp = vec![Vector3::zeros(); n_points];

    // Priors: GNSS and INS (camera side), control (point side).
    for row in prior_rows(problem, state) {
        cost += row.r.norm_squared();
        if let Some(j) = row.point {
            v[j] += row.j_point.transpose() * row.j_point;
            bp[j] -= row.j_point.transpose() * row.r;
        }
        if let Some(e) = row.exposure {
            let je = &row.j_exposure;
            sys.add_exposure_block(e, e, &(je.transpose() * je));
            let g = je.transpose() * row.r;
            for a in 0..6 {
                sys.rhs[6 * e + a] -= g[a];
            }
            for (gi, jg) in &row.j_globals {
                let Some(c) = cols[*gi] else { continue };
                let cross = jg.transpose() * je; // 1×6
                for a in 0..6 {
                    sys.border[(c, 6 * e + a)] += cross[a];
                }
                sys.rhs[m6 + c] -= jg.dot(&row.r);
                for (gk, jk) in &row.j_globals {
                    let Some(ck) = cols[*gk] else { continue };
                    sys.global[(c, ck)] += jg.dot(jk);
                }
            }
        }
    }

    // Image observations point by point, eliminating each point as soon as it is complete.
    // Every image row has the same image globals (boresight, self-calibration) in the same
    // order: accumulate their normal block by slot and map it to columns once at the end.
    let frames = frames(problem, state);
    let mut img_globals: Vec<usize> = problem
        .boresight
        .map(|b| vec![b, b + 1, b + 2])
        .unwrap_or_default();
    img_globals
        .extend((0..problem.self_calibration.len()).map(|t| problem.self_calibration_start + t));
    let img_cols: Vec<Option<usize>> = img_globals.iter().map(|g| cols[*g]).collect();
    let k = img_globals.len();
    let mut gg = vec![0.0; k * k];
    let mut blocks: Vec<Option<PointBlock>> = vec![None; n_points];
    for j in 0..n_points {
        if !problem.point_active(j) {
            continue;
        }
        let mut w_exposures = Vec::new();
        let mut wg_acc = [nalgebra::RowVector3::zeros(); super::evaluate::MAX_IMAGE_GLOBALS];
        for &i in &problem.point_observations[j] {
            if problem.removed[i] {
                continue;
            }
            let row = image_row(problem, state, &frames, i);
            cost += row.r.norm_squared();
            let e = problem.flight.observations[i].exposure;
            let jp = &row.j_point;
            let je = &row.j_exposure;
            v[j] += jp.transpose() * jp;
            bp[j] -= jp.transpose() * row.r;
            sys.add_exposure_block(e, e, &(je.transpose() * je));
            let g = je.transpose() * row.r;
            for a in 0..6 {
                sys.rhs[6 * e + a] -= g[a];
            }
            w_exposures.push((e, je.transpose() * jp));
            debug_assert_eq!(row.n_globals, k);
            for s in 0..k {
                let jg = &row.j_globals[s].1;
                for t in 0..=s {
                    gg[s * k + t] += jg.dot(&row.j_globals[t].1);
                }
                let Some(c) = img_cols[s] else { continue };
                let cross = jg.transpose() * je;
                for a in 0..6 {
                    sys.border[(c, 6 * e + a)] += cross[a];
                }
                sys.rhs[m6 + c] -= jg.dot(&row.r);
                wg_acc[s] += jg.transpose() * jp;
            }
        }
        let w_glob = (0..k)
            .filter_map(|s| img_cols[s].map(|c| (c, wg_acc[s])))
            .collect();
        blocks[j] = Some(PointBlock {
            v: v[j],
            v_inv: Matrix3::zeros(),
            bp: bp[j],
            w_exposures,
            w_globals: w_glob,
        });
    }
    for s in 0..k {
        for t in 0..=s {
            if let (Some(cs), Some(ct)) = (img_cols[s], img_cols[t]) {
                sys.global[(cs, ct)] += gg[s * k + t];
                if s != t {
                    sys.global[(ct, cs)] += gg[s * k + t];
                }
            }
        }
    }

    // Damping on the camera side (the points' is applied before their inversion below).
    if lambda > 0.0 {
        for e in 0..n_exp {
            let k = pattern[&(e, e)];
            for a in 0..6 {
                let d = sys.blocks[k][(a, a)];
                sys.blocks[k][(a, a)] = d * (1.0 + lambda);
            }
        }
        for g in 0..n_glob {
            sys.global[(g, g)] *= 1.0 + lambda;
        }
    }

    for block in blocks.iter_mut().flatten() {
        let mut vd = block.v;
        for a in 0..3 {
            vd[(a, a)] *= 1.0 + lambda;
        }
        let Some(v_inv) = vd.try_inverse() else {
            continue;
        };
        block.v_inv = v_inv;
        let y_exp: Vec<(usize, nalgebra::Matrix6x3<f64>)> = block
            .w_exposures
            .iter()
            .map(|(e, w)| (*e, w * v_inv))
            .collect();
        let y_glob: Vec<(usize, nalgebra::RowVector3<f64>)> = block
            .w_globals
            .iter()
            .map(|(c, w)| (*c, w * v_inv))
            .collect();
        let vb = v_inv * block.bp;
        for (a, (e1, y1)) in y_exp.iter().enumerate() {
            for (e2, w2) in &block.w_exposures[..=a] {
                sys.add_exposure_block(*e1, *e2, &(-(y1 * w2.transpose())));
            }
            let r = y1 * block.bp;
            for t in 0..6 {
                sys.rhs[6 * e1 + t] -= r[t];
            }
        }
        for (c, yg) in &y_glob {
            for (e, w) in &block.w_exposures {
                let cross = yg * w.transpose(); // 1×6
                for t in 0..6 {
                    sys.border[(*c, 6 * e + t)] -= cross[t];
                }
            }
            for (ck, wk) in &block.w_globals {
                sys.global[(*c, *ck)] -= yg.dot(wk);
            }
            sys.rhs[m6 + c] -= yg.dot(&block.bp.transpose());
        }
        let _ = vb;
    }
    (sys, blocks, cost)
}

/// δp_j = V_j⁻¹ (bp_j − W_jᵀ δc) for every point.
pub fn back_substitute(
    blocks: &[Option<PointBlock>],
    delta_c: &DVector<f64>,
    n_exposures: usize,
) -> Vec<Vector3<f64>> {
    let m6 = 6 * n_exposures;
    blocks
        .iter()
        .map(|b| match b {
            None => Vector3::zeros(),
            Some(b) => {
                let mut rhs = b.bp;
                for (e, w) in &b.w_exposures {
                    rhs -= w.transpose() * delta_c.rows(6 * e, 6);
                }
                for (c, w) in &b.w_globals {
                    rhs -= w.transpose() * delta_c[m6 + c];
                }
                b.v_inv * rhs
            }
        })
        .collect()
}
