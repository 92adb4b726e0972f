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

use nalgebra::{DMatrix, DVector, Matrix3, Matrix6, Matrix6x3, RowVector3, Vector3};
use rayon::prelude::*;

use super::evaluate::{State, frames, prior_rows};
use super::point_elimination::{Context, Partial};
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
pub(super) struct PairSlot {
    pub(super) block: usize,
    /// The pair (a, b) lies in the upper triangle: add the transpose.
    pub(super) transposed: bool,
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

    pub(super) fn point_pairs(&self, j: usize) -> &[PairSlot] {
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

/// What [`assemble`] returns: the reduced system, the per-point blocks and vᵀPv.
type Assembled = (ReducedSystem, Vec<Option<PointBlock>>, f64);

/// Linearises everything at `state`, applies LM damping `lambda` (N_ii·(1+λ)) and eliminates
/// the points. Returns the reduced system, the per-point blocks and vᵀPv at `state`.
pub fn assemble(
    problem: &Problem,
    state: &State,
    pattern: &Arc<Pattern>,
    lambda: f64,
) -> Assembled {
    let chunks = if problem.parallel() { POINT_CHUNKS } else { 1 };
    tracing::debug_span!("assemble")
        .in_scope(|| assemble_in_chunks(problem, state, pattern, lambda, chunks))
}

/// [`assemble`] with the points eliminated in `chunks` chunks (at least one).
pub(super) fn assemble_in_chunks(
    problem: &Problem,
    state: &State,
    pattern: &Arc<Pattern>,
    lambda: f64,
    chunks: usize,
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

    // Image observations point by point, in chunks (see `point_elimination`). Every image row
    // has the same image globals (boresight, self-calibration) in the same order; the active
    // ones are accumulated by slot q (column `img_cols[q]`).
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
    let context = Context {
        problem,
        state,
        frames: &frames,
        pattern,
        lambda,
        img_slots: &img_slots,
        img_cols: &img_cols,
        prior_v: &v,
        prior_bp: &bp,
    };
    let ranges = point_chunks(n_points, chunks);
    // Every point's block written in place by its chunk (disjoint slices of one array).
    let mut blocks: Vec<Option<PointBlock>> = vec![None; n_points];
    let slices = consecutive_parts(&mut blocks, ranges.iter().map(ExactSizeIterator::len));
    let partials: Vec<Partial> = if ranges.len() > 1 {
        ranges
            .into_par_iter()
            .zip(slices)
            .map(|(p, out)| context.chunk(p, out))
            .collect()
    } else {
        ranges
            .into_iter()
            .zip(slices)
            .map(|(p, out)| context.chunk(p, out))
            .collect()
    };
    // Summed in chunk order: the same bits on any number of threads.
    let mut partials = partials.into_iter();
    let Some(mut points) = partials.next() else {
        unreachable!("point_chunks gives at least one chunk");
    };
    partials.for_each(|p| points.absorb(p));

    cost += points.cost;
    for e in 0..n_exp {
        sys.blocks[pattern.diagonal(e)] += points.u_diagonal[e];
    }
    for (r, x) in sys.rhs.iter_mut().zip(&points.rhs) {
        *r += x;
    }
    // Damping on the camera side (the points' is applied before their inversion).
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
    add_lower_symmetric(&mut sys.global, &img_cols, &points.gg);
    if lambda > 0.0 {
        for g in 0..n_glob {
            sys.global[(g, g)] *= 1.0 + lambda;
        }
    }
    // The points' Schur terms.
    for (block, schur) in sys.blocks.iter_mut().zip(&points.schur) {
        *block += schur;
    }
    add_lower_symmetric(&mut sys.global, &img_cols, &points.gq);
    for q in 0..ka {
        sys.rhs[m6 + img_cols[q]] += points.rhs_q[q];
    }
    if ka > 0 {
        let border = sys.border.as_mut_slice();
        for (col, run) in points.border_q.chunks_exact(ka).enumerate() {
            for (q, x) in run.iter().enumerate() {
                border[col * n_glob + img_cols[q]] += x;
            }
        }
    }
    (sys, blocks, cost)
}

/// The points of a [`Problem::parallel`] block are eliminated in this many chunks on rayon's
/// pool, others in one: a fixed number, so that the sums never depend on the thread count.
const POINT_CHUNKS: usize = 4;

/// `slice` cut into consecutive parts of the given lengths, front to back (for chunks that
/// write their share of one array in place, in parallel).
pub(super) fn consecutive_parts<T>(
    slice: &mut [T],
    lengths: impl IntoIterator<Item = usize>,
) -> Vec<&mut [T]> {
    let mut rest = slice;
    lengths
        .into_iter()
        .map(|n| {
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(n);
            rest = tail;
            head
        })
        .collect()
}

/// `chunks` (at least one) consecutive point ranges covering `0..n_points`.
fn point_chunks(n_points: usize, chunks: usize) -> Vec<std::ops::Range<usize>> {
    let chunks = chunks.max(1);
    (0..chunks)
        .map(|c| c * n_points / chunks..(c + 1) * n_points / chunks)
        .collect()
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
