//! Normal equations with the object points eliminated by Schur complement (3×3 blocks).
//!
//! With camera-side unknowns c (exposures, 6 each, then the active globals) and points p:
//! `[U W; Wᵀ V] [δc; δp] = [bc; bp]`, V block diagonal. Eliminating the points gives the
//! reduced system `S δc = bc − W V⁻¹ bp`, `S = U − W V⁻¹ Wᵀ`, and back-substitution
//! `δp_j = V_j⁻¹ (bp_j − W_jᵀ δc)`.
//!
//! The image globals (boresight, self-calibration) are shared by every image row: their
//! contributions are accumulated in compact slot-major buffers (one contiguous run of the
//! active image globals per exposure column) and mapped to the global columns once per
//! assembly, so the hot loops are plain vectorisable axpys.

use std::sync::Arc;

use rustc_hash::FxHashMap;

use nalgebra::{
    DMatrix, DVector, Matrix2x3, Matrix2x6, Matrix3, Matrix6, Matrix6x3, RowVector3, Vector3,
};

use super::evaluate::{MAX_IMAGE_GLOBALS, State, frames, image_row, prior_rows};
use super::problem::Problem;

/// The reduced camera system in block form: 6×6 exposure blocks on the covisibility pattern
/// (lower triangle), a dense global border and a dense global block.
#[derive(Debug, Clone)]
pub struct ReducedSystem {
    pub n_exposures: usize,
    pub n_globals: usize,
    /// Block `k` holds the pair `pattern.pairs()[k]` (rows of e1, columns of e2, e1 ≥ e2).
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

    /// The diagonal of the reduced matrix.
    pub fn diagonal(&self) -> DVector<f64> {
        let mut d = DVector::zeros(self.dimension());
        for e in 0..self.n_exposures {
            let b = &self.blocks[self.pattern.diagonal(e)];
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
    pub w_exposures: Vec<(usize, Matrix6x3<f64>)>,
    /// (active global column, W_gj row 1×3), in the order of the image globals.
    pub w_globals: Vec<(usize, RowVector3<f64>)>,
}

/// Where the contribution of one pair of a point's observations goes in the reduced system.
#[derive(Debug, Clone, Copy)]
struct PairSlot {
    block: usize,
    /// The pair (a, b) lies in the upper triangle: add the transpose.
    transposed: bool,
}

/// The covisibility pattern of one solve: diagonal blocks, every pair of exposures that see one
/// point, and per point its kept observations with the block of each pair of them (built once
/// per solve, so that the assembly needs no lookups).
#[derive(Debug, Clone)]
pub struct Pattern {
    n_exposures: usize,
    /// (e1, e2) with e1 ≥ e2 per block; blocks 0..n_exposures are the diagonals (e, e).
    pairs: Vec<(usize, usize)>,
    obs_ptr: Vec<usize>,
    obs: Vec<usize>,
    /// Per point, the pairs (a, b ≤ a) of its kept observations, row by row.
    pair_ptr: Vec<usize>,
    pair_slots: Vec<PairSlot>,
}

impl Pattern {
    /// Number of blocks.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// (e1, e2), e1 ≥ e2, of every block in block order.
    pub fn pairs(&self) -> &[(usize, usize)] {
        &self.pairs
    }

    /// Block of the diagonal pair (e, e).
    pub fn diagonal(&self, e: usize) -> usize {
        debug_assert!(e < self.n_exposures);
        e
    }

    /// The kept image observations of point `j`.
    pub fn point_observations(&self, j: usize) -> &[usize] {
        &self.obs[self.obs_ptr[j]..self.obs_ptr[j + 1]]
    }

    fn point_pairs(&self, j: usize) -> &[PairSlot] {
        &self.pair_slots[self.pair_ptr[j]..self.pair_ptr[j + 1]]
    }
}

/// The covisibility pattern: diagonal blocks and every pair of exposures that see one point.
pub fn covisibility_pattern(problem: &Problem) -> Arc<Pattern> {
    let n_exp = problem.flight.exposures.len();
    let mut index: FxHashMap<(usize, usize), usize> = FxHashMap::default();
    let mut pairs = Vec::with_capacity(n_exp);
    for e in 0..n_exp {
        index.insert((e, e), e);
        pairs.push((e, e));
    }
    let obs = &problem.flight.observations;
    let mut obs_ptr = vec![0];
    let mut kept_obs = Vec::new();
    let mut pair_ptr = vec![0];
    let mut pair_slots = Vec::new();
    for list in &problem.point_observations {
        let start = kept_obs.len();
        kept_obs.extend(list.iter().copied().filter(|i| !problem.removed[*i]));
        obs_ptr.push(kept_obs.len());
        for a in start..kept_obs.len() {
            let e1 = obs[kept_obs[a]].exposure;
            for b in start..=a {
                let e2 = obs[kept_obs[b]].exposure;
                let key = if e1 >= e2 { (e1, e2) } else { (e2, e1) };
                let next = pairs.len();
                let block = *index.entry(key).or_insert_with(|| {
                    pairs.push(key);
                    next
                });
                pair_slots.push(PairSlot {
                    block,
                    transposed: e1 < e2,
                });
            }
        }
        pair_ptr.push(pair_slots.len());
    }
    Arc::new(Pattern {
        n_exposures: n_exp,
        pairs,
        obs_ptr,
        obs: kept_obs,
        pair_ptr,
        pair_slots,
    })
}

/// `dst[q] += a·x[q] + b·y[q]` over `dst`'s length.
#[inline(always)]
fn axpy2(dst: &mut [f64], a: f64, x: &[f64], b: f64, y: &[f64]) {
    let n = dst.len();
    let (x, y) = (&x[..n], &y[..n]);
    for q in 0..n {
        dst[q] += a * x[q] + b * y[q];
    }
}

/// `dst[q] -= a·x[q] + b·y[q] + c·z[q]` over `dst`'s length.
#[inline(always)]
fn axpy3_sub(dst: &mut [f64], a: f64, x: &[f64], b: f64, y: &[f64], c: f64, z: &[f64]) {
    let n = dst.len();
    let (x, y, z) = (&x[..n], &y[..n], &z[..n]);
    for q in 0..n {
        dst[q] -= a * x[q] + b * y[q] + c * z[q];
    }
}

/// What [`assemble`] returns: the reduced system, the per-point blocks and vᵀPv.
type Assembled = (ReducedSystem, Vec<Option<PointBlock>>, f64);

/// Linearises everything at `state`, applies LM damping `lambda` (N_ii·(1+λ)) and eliminates
/// the points. Returns the reduced system, the per-point blocks and vᵀPv at `state`.
///
/// On x86-64 CPUs with AVX2 the same code runs compiled for 4-wide vectors (no FMA, so the
/// results are bitwise those of the baseline build).
pub fn assemble(
    problem: &Problem,
    state: &State,
    pattern: &Arc<Pattern>,
    lambda: f64,
) -> Assembled {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is available on this CPU (checked just above).
            return unsafe { assemble_avx2(problem, state, pattern, lambda) };
        }
    }
    assemble_generic(problem, state, pattern, lambda)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn assemble_avx2(
    problem: &Problem,
    state: &State,
    pattern: &Arc<Pattern>,
    lambda: f64,
) -> Assembled {
    assemble_generic(problem, state, pattern, lambda)
}

#[inline(always)]
fn assemble_generic(
    problem: &Problem,
    state: &State,
    pattern: &Arc<Pattern>,
    lambda: f64,
) -> Assembled {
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
            sys.blocks[pattern.diagonal(e)] += je.transpose() * je;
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

    // Image observations point by point. Every image row has the same image globals
    // (boresight, self-calibration) in the same order; the active ones are accumulated by slot
    // q (column `img_cols[q]`): `gg` (q×q), `border_q` (per exposure column 6e+a a run of
    // slots) and `rhs_q`.
    let frames = frames(problem, state);
    let mut img_globals: Vec<usize> = problem
        .boresight
        .map(|b| vec![b, b + 1, b + 2])
        .unwrap_or_default();
    img_globals
        .extend((0..problem.self_calibration.len()).map(|t| problem.self_calibration_start + t));
    let (img_slots, img_cols): (Vec<usize>, Vec<usize>) = img_globals
        .iter()
        .enumerate()
        .filter_map(|(s, g)| cols[*g].map(|c| (s, c)))
        .unzip();
    let ka = img_cols.len();
    let mut gg = vec![0.0; ka * ka];
    let mut border_q = vec![0.0; m6 * ka];
    let mut rhs_q = vec![0.0; ka];
    let (mut gx, mut gy) = ([0.0; MAX_IMAGE_GLOBALS], [0.0; MAX_IMAGE_GLOBALS]);
    let mut blocks: Vec<Option<PointBlock>> = vec![None; n_points];
    // The point's rows (exposure, J_e, J_p) and their image-global columns, kept for the
    // border pass below.
    let mut point_rows: Vec<(usize, Matrix2x6<f64>, Matrix2x3<f64>)> = Vec::new();
    let (mut gxs, mut gys) = (Vec::new(), Vec::new());
    for j in 0..n_points {
        let kept = pattern.point_observations(j);
        if kept.is_empty() {
            continue;
        }
        let mut w_exposures = Vec::with_capacity(kept.len());
        // W_gj by slot, one run per point coordinate.
        let mut wg = [[0.0; MAX_IMAGE_GLOBALS]; 3];
        point_rows.clear();
        gxs.clear();
        gys.clear();
        for &i in kept {
            let row = image_row(problem, state, &frames, i);
            cost += row.r.norm_squared();
            let e = problem.flight.observations[i].exposure;
            let jp = &row.j_point;
            let je = &row.j_exposure;
            v[j] += jp.transpose() * jp;
            bp[j] -= jp.transpose() * row.r;
            sys.blocks[pattern.diagonal(e)] += je.transpose() * je;
            let g = je.transpose() * row.r;
            for a in 0..6 {
                sys.rhs[6 * e + a] -= g[a];
            }
            w_exposures.push((e, je.transpose() * jp));
            debug_assert_eq!(row.n_globals, img_globals.len());
            for (q, &s) in img_slots.iter().enumerate() {
                gx[q] = row.j_globals[s].1.x;
                gy[q] = row.j_globals[s].1.y;
            }
            let (gx, gy) = (&gx[..ka], &gy[..ka]);
            // Lower triangle (t ≤ q) only; mirrored when mapped to the columns.
            for q in 0..ka {
                axpy2(&mut gg[q * ka..q * ka + q + 1], gx[q], gx, gy[q], gy);
            }
            axpy2(&mut rhs_q, -row.r.x, gx, -row.r.y, gy);
            for (p, w) in wg.iter_mut().enumerate() {
                axpy2(&mut w[..ka], jp[(0, p)], gx, jp[(1, p)], gy);
            }
            point_rows.push((e, *je, *jp));
            gxs.extend_from_slice(gx);
            gys.extend_from_slice(gy);
        }
        if ka > 0 {
            // Border: each row's own term and its share of the point's elimination together,
            // J_eᵀ J_g − W_e V⁻¹ W_gᵀ = J_eᵀ (J_g − J_p Y_gᵀ) with Y_g = W_g V⁻¹ (damped V).
            let mut vd = v[j];
            for a in 0..3 {
                vd[(a, a)] *= 1.0 + lambda;
            }
            let mut y = [[0.0; MAX_IMAGE_GLOBALS]; 3];
            if let Some(v_inv) = vd.try_inverse() {
                for q in 0..ka {
                    let yq = RowVector3::new(wg[0][q], wg[1][q], wg[2][q]) * v_inv;
                    for p in 0..3 {
                        y[p][q] = yq[p];
                    }
                }
            }
            let (mut hx, mut hy) = ([0.0; MAX_IMAGE_GLOBALS], [0.0; MAX_IMAGE_GLOBALS]);
            for (k, (e, je, jp)) in point_rows.iter().enumerate() {
                let (gx, gy) = (&gxs[k * ka..(k + 1) * ka], &gys[k * ka..(k + 1) * ka]);
                for q in 0..ka {
                    hx[q] = gx[q]
                        - (jp[(0, 0)] * y[0][q] + jp[(0, 1)] * y[1][q] + jp[(0, 2)] * y[2][q]);
                    hy[q] = gy[q]
                        - (jp[(1, 0)] * y[0][q] + jp[(1, 1)] * y[1][q] + jp[(1, 2)] * y[2][q]);
                }
                for a in 0..6 {
                    let run = &mut border_q[(6 * e + a) * ka..(6 * e + a + 1) * ka];
                    axpy2(run, je[(0, a)], &hx, je[(1, a)], &hy);
                }
            }
        }
        let w_globals = (0..ka)
            .map(|q| (img_cols[q], RowVector3::new(wg[0][q], wg[1][q], wg[2][q])))
            .collect();
        blocks[j] = Some(PointBlock {
            v: v[j],
            v_inv: Matrix3::zeros(),
            bp: bp[j],
            w_exposures,
            w_globals,
        });
    }

    // Damping on the camera side (the points' is applied before their inversion below).
    if lambda > 0.0 {
        for e in 0..n_exp {
            let k = pattern.diagonal(e);
            for a in 0..6 {
                let d = sys.blocks[k][(a, a)];
                sys.blocks[k][(a, a)] = d * (1.0 + lambda);
            }
        }
    }
    // The image globals' normal block joins the global block before its damping.
    let mut gq = gg;
    add_lower_symmetric(&mut sys.global, &img_cols, &gq);
    if lambda > 0.0 {
        for g in 0..n_glob {
            sys.global[(g, g)] *= 1.0 + lambda;
        }
    }

    // Elimination of the points; the image globals' part again by slot.
    gq.iter_mut().for_each(|x| *x = 0.0);
    let mut y_exp: Vec<Matrix6x3<f64>> = Vec::new();
    let (mut yg, mut wgs) = ([[0.0; MAX_IMAGE_GLOBALS]; 3], [[0.0; MAX_IMAGE_GLOBALS]; 3]);
    for (j, block) in blocks.iter_mut().enumerate() {
        let Some(block) = block else { continue };
        let mut vd = block.v;
        for a in 0..3 {
            vd[(a, a)] *= 1.0 + lambda;
        }
        let Some(v_inv) = vd.try_inverse() else {
            continue;
        };
        block.v_inv = v_inv;
        y_exp.clear();
        y_exp.extend(block.w_exposures.iter().map(|(_, w)| w * v_inv));
        let mut slots = pattern.point_pairs(j).iter();
        for (a, (e1, y1)) in block
            .w_exposures
            .iter()
            .map(|w| w.0)
            .zip(&y_exp)
            .enumerate()
        {
            for (_, w2) in &block.w_exposures[..=a] {
                let Some(slot) = slots.next() else { break };
                sub_outer(&mut sys.blocks[slot.block], y1, w2, slot.transposed);
            }
            let r = y1 * block.bp;
            for t in 0..6 {
                sys.rhs[6 * e1 + t] -= r[t];
            }
        }
        if ka == 0 {
            continue;
        }
        for (q, (_, w)) in block.w_globals.iter().enumerate() {
            let y = w * v_inv;
            for p in 0..3 {
                yg[p][q] = y[p];
                wgs[p][q] = w[p];
            }
        }
        let (y0, y1, y2) = (&yg[0][..ka], &yg[1][..ka], &yg[2][..ka]);
        let (w0, w1, w2) = (&wgs[0][..ka], &wgs[1][..ka], &wgs[2][..ka]);
        for q in 0..ka {
            let run = &mut gq[q * ka..q * ka + q + 1];
            axpy3_sub(run, y0[q], w0, y1[q], w1, y2[q], w2);
        }
        let (b0, b1, b2) = (block.bp.x, block.bp.y, block.bp.z);
        axpy3_sub(&mut rhs_q, b0, y0, b1, y1, b2, y2);
    }
    add_lower_symmetric(&mut sys.global, &img_cols, &gq);
    for q in 0..ka {
        sys.rhs[m6 + img_cols[q]] += rhs_q[q];
    }
    if ka > 0 {
        let border = sys.border.as_mut_slice();
        for (col, run) in border_q.chunks_exact(ka).enumerate() {
            for (q, x) in run.iter().enumerate() {
                border[col * n_glob + img_cols[q]] += x;
            }
        }
    }
    (sys, blocks, cost)
}

/// `block −= Y·Wᵀ` (or its transpose) for 6×3 `y`, `w`: written out because nalgebra's generic
/// fixed-size product (and its element-wise negation) is far slower in this innermost loop.
#[inline(always)]
fn sub_outer(block: &mut Matrix6<f64>, y: &Matrix6x3<f64>, w: &Matrix6x3<f64>, transposed: bool) {
    let dst = block.as_mut_slice();
    let (y, w) = (y.as_slice(), w.as_slice());
    let (a, b) = if transposed { (w, y) } else { (y, w) };
    // Column c of A·Bᵀ is Σ_p A[:, p]·B[c, p]; stored at column c (or row c if transposed,
    // which is column c of (A·Bᵀ)ᵀ = B·Aᵀ: the same loop with the roles swapped).
    for c in 0..6 {
        let (b0, b1, b2) = (b[c], b[6 + c], b[12 + c]);
        let col = &mut dst[6 * c..6 * c + 6];
        for r in 0..6 {
            col[r] -= a[r] * b0 + a[6 + r] * b1 + a[12 + r] * b2;
        }
    }
}

/// Adds the lower triangle of the slot matrix `m` (ka × ka, row-major) at columns `cols`
/// (ascending) to both triangles of `global`.
fn add_lower_symmetric(global: &mut DMatrix<f64>, cols: &[usize], m: &[f64]) {
    let ka = cols.len();
    for q in 0..ka {
        for t in 0..q {
            let x = m[q * ka + t];
            global[(cols[q], cols[t])] += x;
            global[(cols[t], cols[q])] += x;
        }
        global[(cols[q], cols[q])] += m[q * ka + q];
    }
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
