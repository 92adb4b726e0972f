//! The image observations of a run of object points linearised and the points eliminated: the
//! part of [`super::schur::assemble`] that grows with the observations, in chunks that run in
//! parallel and are summed in chunk order afterwards.
//!
//! Per point j with kept rows i: V_j = Σ J_pᵀJ_p (plus its control prior), b_pj, the rows'
//! U_e = Σ J_eᵀJ_e and −J_eᵀr, then the Schur terms −W_e V_j⁻¹ W_fᵀ of every pair of its
//! exposures and −W V⁻¹ b_p (V damped by 1 + λ). The image globals (boresight,
//! self-calibration) are accumulated by slot, as in `schur`.

use nalgebra::{Matrix2x3, Matrix2x6, Matrix3, Matrix6, Matrix6x3, RowVector3, Vector3};

use super::evaluate::{Frame, MAX_IMAGE_GLOBALS, State, image_row};
use super::problem::Problem;
use super::schur::{Pattern, PointBlock};

/// What the points' chunks share: the state's frames and the image globals' slots.
pub(super) struct Context<'a> {
    pub problem: &'a Problem<'a>,
    pub state: &'a State,
    pub frames: &'a [Frame],
    pub pattern: &'a Pattern,
    pub lambda: f64,
    /// Slot of each active image global in an image row's global entries, and its column.
    pub img_slots: &'a [usize],
    pub img_cols: &'a [usize],
    /// V_j and b_pj of the control priors, per point.
    pub prior_v: &'a [Matrix3<f64>],
    pub prior_bp: &'a [Vector3<f64>],
}

/// One chunk's sums, kept apart by what the damping applies to.
pub(super) struct Partial {
    pub cost: f64,
    /// Σ J_eᵀJ_e per exposure (damped with the priors' part before the Schur terms join).
    pub u_diagonal: Vec<Matrix6<f64>>,
    /// The Schur terms, per block of the pattern.
    pub schur: Vec<Matrix6<f64>>,
    /// Right-hand side of the exposures: −J_eᵀr − W V⁻¹ b_p.
    pub rhs: Vec<f64>,
    /// The image globals' normal block by slot (lower triangle, row-major ka × ka): the
    /// rows' own part (damped with the global block) and the Schur part.
    pub gg: Vec<f64>,
    pub gq: Vec<f64>,
    /// Per exposure column 6e + a a run of ka slots: J_eᵀ(J_g − J_p Y_gᵀ).
    pub border_q: Vec<f64>,
    pub rhs_q: Vec<f64>,
}

impl Partial {
    fn new(n_exposures: usize, n_blocks: usize, ka: usize) -> Self {
        Self {
            cost: 0.0,
            u_diagonal: vec![Matrix6::zeros(); n_exposures],
            schur: vec![Matrix6::zeros(); n_blocks],
            rhs: vec![0.0; 6 * n_exposures],
            gg: vec![0.0; ka * ka],
            gq: vec![0.0; ka * ka],
            border_q: vec![0.0; 6 * n_exposures * ka],
            rhs_q: vec![0.0; ka],
        }
    }

    /// Adds `other` (a later chunk) into `self`.
    pub fn absorb(&mut self, other: Partial) {
        self.cost += other.cost;
        for (a, b) in self.u_diagonal.iter_mut().zip(&other.u_diagonal) {
            *a += b;
        }
        for (a, b) in self.schur.iter_mut().zip(&other.schur) {
            *a += b;
        }
        let pairs = [
            (&mut self.rhs, &other.rhs),
            (&mut self.gg, &other.gg),
            (&mut self.gq, &other.gq),
            (&mut self.border_q, &other.border_q),
            (&mut self.rhs_q, &other.rhs_q),
        ];
        for (a, b) in pairs {
            a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
        }
    }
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

impl Context<'_> {
    /// The points `points` (a range of point indices) linearised and eliminated; their blocks
    /// are written to `blocks` (one per point of the range, in the caller's array of all
    /// points, so that no chunk's list is copied into another).
    ///
    /// On x86-64 CPUs with AVX2 the same code runs compiled for 4-wide vectors (no FMA, so the
    /// results are bitwise those of the baseline build).
    pub fn chunk(
        &self,
        points: std::ops::Range<usize>,
        blocks: &mut [Option<PointBlock>],
    ) -> Partial {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: AVX2 is available on this CPU (checked just above).
                return unsafe { self.chunk_avx2(points, blocks) };
            }
        }
        self.chunk_generic(points, blocks)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn chunk_avx2(
        &self,
        points: std::ops::Range<usize>,
        blocks: &mut [Option<PointBlock>],
    ) -> Partial {
        self.chunk_generic(points, blocks)
    }

    #[inline(always)]
    fn chunk_generic(
        &self,
        points: std::ops::Range<usize>,
        blocks: &mut [Option<PointBlock>],
    ) -> Partial {
        let (problem, state, pattern, lambda) =
            (self.problem, self.state, self.pattern, self.lambda);
        let n_exp = problem.flight.exposures.len();
        let ka = self.img_cols.len();
        let first = points.start;
        debug_assert_eq!(blocks.len(), points.len());
        let mut out = Partial::new(n_exp, pattern.len(), ka);
        let (mut gx, mut gy) = ([0.0; MAX_IMAGE_GLOBALS], [0.0; MAX_IMAGE_GLOBALS]);
        // The point's rows (exposure, J_e, J_p) and their image-global columns, kept for the
        // border pass.
        let mut point_rows: Vec<(usize, Matrix2x6<f64>, Matrix2x3<f64>)> = Vec::new();
        let (mut gxs, mut gys) = (Vec::new(), Vec::new());
        let mut y_exp: Vec<Matrix6x3<f64>> = Vec::new();
        for j in points {
            let kept = pattern.point_observations(j);
            if kept.is_empty() {
                continue;
            }
            let mut v = self.prior_v[j];
            let mut bp = self.prior_bp[j];
            let mut w_exposures = Vec::with_capacity(kept.len());
            // W_gj by slot, one run per point coordinate.
            let mut wg = [[0.0; MAX_IMAGE_GLOBALS]; 3];
            point_rows.clear();
            gxs.clear();
            gys.clear();
            for &i in kept {
                let row = image_row(problem, state, self.frames, i);
                out.cost += row.r.norm_squared();
                let e = problem.flight.observations[i].exposure;
                let jp = &row.j_point;
                let je = &row.j_exposure;
                v += jp.transpose() * jp;
                bp -= jp.transpose() * row.r;
                out.u_diagonal[e] += je.transpose() * je;
                let g = je.transpose() * row.r;
                for a in 0..6 {
                    out.rhs[6 * e + a] -= g[a];
                }
                w_exposures.push((e, je.transpose() * jp));
                for (q, &s) in self.img_slots.iter().enumerate() {
                    gx[q] = row.j_globals[s].1.x;
                    gy[q] = row.j_globals[s].1.y;
                }
                let (gx, gy) = (&gx[..ka], &gy[..ka]);
                // Lower triangle (t ≤ q) only; mirrored when mapped to the columns.
                for q in 0..ka {
                    axpy2(&mut out.gg[q * ka..q * ka + q + 1], gx[q], gx, gy[q], gy);
                }
                axpy2(&mut out.rhs_q, -row.r.x, gx, -row.r.y, gy);
                for (p, w) in wg.iter_mut().enumerate() {
                    axpy2(&mut w[..ka], jp[(0, p)], gx, jp[(1, p)], gy);
                }
                point_rows.push((e, *je, *jp));
                gxs.extend_from_slice(gx);
                gys.extend_from_slice(gy);
            }
            let mut vd = v;
            for a in 0..3 {
                vd[(a, a)] *= 1.0 + lambda;
            }
            let v_inv = vd.try_inverse();
            if ka > 0 {
                // Border: each row's own term and its share of the point's elimination
                // together, J_eᵀ J_g − W_e V⁻¹ W_gᵀ = J_eᵀ (J_g − J_p Y_gᵀ), Y_g = W_g V⁻¹.
                let mut y = [[0.0; MAX_IMAGE_GLOBALS]; 3];
                if let Some(v_inv) = v_inv {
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
                        let run = &mut out.border_q[(6 * e + a) * ka..(6 * e + a + 1) * ka];
                        axpy2(run, je[(0, a)], &hx, je[(1, a)], &hy);
                    }
                }
            }
            let w_globals: Vec<(usize, RowVector3<f64>)> = (0..ka)
                .map(|q| {
                    (
                        self.img_cols[q],
                        RowVector3::new(wg[0][q], wg[1][q], wg[2][q]),
                    )
                })
                .collect();

            // The point's elimination; the image globals' part by slot.
            if let Some(v_inv) = v_inv {
                y_exp.clear();
                y_exp.extend(w_exposures.iter().map(|(_, w)| w * v_inv));
                let mut slots = pattern.point_pairs(j).iter();
                for (a, (e1, y1)) in w_exposures.iter().map(|w| w.0).zip(&y_exp).enumerate() {
                    for (_, w2) in &w_exposures[..=a] {
                        let Some(slot) = slots.next() else { break };
                        sub_outer(&mut out.schur[slot.block], y1, w2, slot.transposed);
                    }
                    let r = y1 * bp;
                    for t in 0..6 {
                        out.rhs[6 * e1 + t] -= r[t];
                    }
                }
                if ka > 0 {
                    let (mut yg, mut wgs) =
                        ([[0.0; MAX_IMAGE_GLOBALS]; 3], [[0.0; MAX_IMAGE_GLOBALS]; 3]);
                    for (q, (_, w)) in w_globals.iter().enumerate() {
                        let y = w * v_inv;
                        for p in 0..3 {
                            yg[p][q] = y[p];
                            wgs[p][q] = w[p];
                        }
                    }
                    let (y0, y1, y2) = (&yg[0][..ka], &yg[1][..ka], &yg[2][..ka]);
                    let (w0, w1, w2) = (&wgs[0][..ka], &wgs[1][..ka], &wgs[2][..ka]);
                    for q in 0..ka {
                        let run = &mut out.gq[q * ka..q * ka + q + 1];
                        axpy3_sub(run, y0[q], w0, y1[q], w1, y2[q], w2);
                    }
                    axpy3_sub(&mut out.rhs_q, bp.x, y0, bp.y, y1, bp.z, y2);
                }
            }
            blocks[j - first] = Some(PointBlock {
                v,
                v_inv: v_inv.unwrap_or_else(Matrix3::zeros),
                bp,
                w_exposures,
                w_globals,
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use rayon::ThreadPoolBuilder;

    use super::super::problem::{Mode, Problem};
    use super::super::resection;
    use super::super::schur::{ReducedSystem, assemble_in_chunks, covisibility_pattern};
    use crate::flight::validate_document;
    use crate::simulate::{BlockOptions, block};

    /// Largest |a − b| relative to the largest |a| of two systems' every entry.
    fn relative_difference(a: &ReducedSystem, b: &ReducedSystem) -> f64 {
        let entries = |s: &ReducedSystem| -> Vec<f64> {
            let blocks = s.blocks.iter().flat_map(|m| m.iter().copied());
            blocks
                .chain(s.border.iter().copied())
                .chain(s.global.iter().copied())
                .chain(s.rhs.iter().copied())
                .collect()
        };
        let (x, y) = (entries(a), entries(b));
        assert_eq!(x.len(), y.len());
        let scale = x.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        x.iter()
            .zip(&y)
            .fold(0.0_f64, |m, (p, q)| m.max((p - q).abs()))
            / scale
    }

    /// The chunks' sums are the one-pass system (every term once: a lost or doubled chunk
    /// would differ by a whole point's share, not by rounding), and the result is the same to
    /// the bit on one thread or two.
    #[test]
    fn chunks_sum_to_the_one_pass_system_on_any_number_of_threads() {
        let options = BlockOptions {
            strips: 2,
            images_per_strip: 12,
            ..Default::default()
        };
        let sim = block(&options, 3);
        let flight = validate_document(&sim.document, &Default::default()).unwrap();
        let problem = Problem::new(&flight, Mode::Integrated);
        let state = resection::initial_state(&problem).unwrap();
        let pattern = covisibility_pattern(&problem);
        let lambda = 1e-3;
        let (one, one_points, one_cost) = assemble_in_chunks(&problem, &state, &pattern, lambda, 1);
        let on = |threads: usize| {
            let pool = ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| assemble_in_chunks(&problem, &state, &pattern, lambda, 5))
        };
        let (a, a_points, a_cost) = on(1);
        let (b, b_points, b_cost) = on(2);

        assert_eq!(a_cost.to_bits(), b_cost.to_bits());
        assert_eq!(a.blocks, b.blocks);
        assert_eq!(
            (&a.border, &a.global, &a.rhs),
            (&b.border, &b.global, &b.rhs)
        );
        assert!(
            relative_difference(&one, &a) < 1e-12,
            "{}",
            relative_difference(&one, &a)
        );
        assert!(((one_cost - a_cost) / one_cost).abs() < 1e-12);
        // A point's own blocks do not depend on the split at all.
        assert!(one_points.len() > 1000, "{} points", one_points.len());
        for (p, q) in one_points
            .iter()
            .zip(&a_points)
            .chain(a_points.iter().zip(&b_points))
        {
            let (p, q) = (p.as_ref().unwrap(), q.as_ref().unwrap());
            assert_eq!((p.v, p.v_inv, p.bp), (q.v, q.v_inv, q.bp));
            assert_eq!(p.w_exposures, q.w_exposures);
            assert_eq!(p.w_globals, q.w_globals);
        }
        assert!(!a.global.is_empty(), "the boresight is in the system");
    }
}
