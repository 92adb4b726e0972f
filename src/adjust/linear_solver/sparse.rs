//! Sparse supernodal Cholesky backend (faer): AMD fill-reducing ordering and symbolic
//! factorisation computed once per pattern, numeric factorisation redone per iteration, and a
//! supernodal selected inversion (Takahashi recurrences) for the covariance blocks.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_inverse::invert_lower_triangular;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::linalg::cholesky::supernodal::{SupernodalLltRef, SymbolicSupernodalCholesky};
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Accum, Conj, Mat, MatMut, MatRef, Par, Side};

use super::{LinearSolverError, SparsePattern, pivot_regularization, regularized};

/// Symbolic analysis of one pattern plus the numeric factor of the latest values.
pub(super) struct SparseCholesky {
    symbolic: SymbolicCholesky<usize>,
    /// Supernode containing each (permuted) column.
    supernode_of: Vec<usize>,
    /// `perm_fwd[p]` is the original index of permuted index `p`; `perm_inv` the converse.
    perm_fwd: Vec<usize>,
    perm_inv: Vec<usize>,
    l_values: Vec<f64>,
    factor_stack: MemBuffer,
}

fn internal(message: &str) -> LinearSolverError {
    LinearSolverError::Internal {
        message: message.into(),
    }
}

impl std::fmt::Debug for SparseCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SparseCholesky")
            .field("dim", &self.perm_fwd.len())
            .field("factor_len", &self.l_values.len())
            .finish_non_exhaustive()
    }
}

impl SparseCholesky {
    /// AMD ordering and supernodal symbolic factorisation of `pattern`: O(nnz(L)), done once.
    pub(super) fn new(pattern: &SparsePattern) -> Result<Self, LinearSolverError> {
        let n = pattern.dim();
        let a = symbolic_view(pattern);
        let symbolic = factorize_symbolic_cholesky(
            a,
            Side::Lower,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            },
        )
        .map_err(|e| LinearSolverError::Internal {
            message: format!("symbolic factorisation: {e:?}"),
        })?;
        let supernodal = supernodal_of(&symbolic)?;
        let mut supernode_of = vec![0; n];
        for s in 0..supernodal.n_supernodes() {
            supernode_of[supernodal.supernode_begin()[s]..supernodal.supernode_end()[s]].fill(s);
        }
        let (perm_fwd, perm_inv) = match symbolic.perm() {
            Some(perm) => {
                let (fwd, inv) = perm.arrays();
                (fwd.to_vec(), inv.to_vec())
            }
            None => ((0..n).collect(), (0..n).collect()),
        };
        let req = symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default());
        let l_values = vec![0.0; symbolic.len_val()];
        Ok(Self {
            symbolic,
            supernode_of,
            perm_fwd,
            perm_inv,
            l_values,
            factor_stack: MemBuffer::new(req),
        })
    }

    /// Numeric factorisation of the scaled matrix. Returns the ORIGINAL indices of the columns
    /// whose pivot fell below `tolerance`, in elimination order.
    ///
    /// On one thread: faer's parallel supernodal factorisation (`Par::rayon`) was measured
    /// slower on two cores at every block size tried — the 1000-image block's system (6006)
    /// 25–37 ms against 11 ms, the 5000-image block's (30006) 200–210 ms against 83–87 ms —
    /// with the same factor to the bit either way.
    pub(super) fn factor(
        &mut self,
        pattern: &SparsePattern,
        values: &[f64],
        tolerance: f64,
    ) -> Result<Vec<usize>, LinearSolverError> {
        let a = SparseColMatRef::new(symbolic_view(pattern), values);
        self.symbolic
            .factorize_numeric_llt(
                &mut self.l_values,
                a,
                Side::Lower,
                pivot_regularization(tolerance),
                Par::Seq,
                MemStack::new(&mut self.factor_stack),
                Default::default(),
            )
            .map_err(|e| match e {
                faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index } => {
                    LinearSolverError::NonFinite {
                        column: self.perm_fwd[index],
                    }
                }
            })?;
        let supernodal = supernodal_of(&self.symbolic)?;
        let llt = SupernodalLltRef::new(supernodal, &self.l_values);
        let mut failed = Vec::new();
        for s in 0..supernodal.n_supernodes() {
            let node = llt.supernode(s);
            let l = node.val();
            for c in 0..l.ncols() {
                if regularized(l[(c, c)], tolerance) {
                    failed.push(self.perm_fwd[node.start() + c]);
                }
            }
        }
        Ok(failed)
    }

    /// Solves in place for the columns of `rhs` (scaled system, original ordering).
    pub(super) fn solve(&self, rhs: MatMut<'_, f64>) {
        let req = self
            .symbolic
            .solve_in_place_scratch::<f64>(rhs.ncols(), Par::Seq);
        LltRef::new(&self.symbolic, &self.l_values).solve_in_place_with_conj(
            Conj::No,
            rhs,
            Par::Seq,
            MemStack::new(&mut MemBuffer::new(req)),
        );
    }

    /// Entries of the inverse of the scaled matrix at every slot of `pattern` (which must be the
    /// analysed one), by supernodal selected inversion.
    ///
    /// Processing supernodes from the root down, with `J` the columns of supernode s, `P` its
    /// off-diagonal rows and `U = L_PJ·L_JJ⁻¹`, the Takahashi recurrences are
    /// `Z_PJ = −Z_PP·U` and `Z_JJ = L_JJ⁻ᵀ·L_JJ⁻¹ − Uᵀ·Z_PJ`; `Z_PP` lies inside the already
    /// computed ancestors' blocks (the pattern of L is chordal). The cost is of the order of one
    /// numeric factorisation.
    pub(super) fn inverse_on_pattern(
        &self,
        pattern: &SparsePattern,
        out: &mut [f64],
    ) -> Result<(), LinearSolverError> {
        let supernodal = supernodal_of(&self.symbolic)?;
        let z = self.selected_inverse(supernodal)?;
        let col_ptr_val = supernodal.col_ptr_for_val();
        for j in 0..pattern.dim() {
            for k in pattern.column_slots(j) {
                let i = pattern.row_idx()[k];
                let (pi, pj) = (self.perm_inv[i], self.perm_inv[j]);
                let (hi, lo) = if pi >= pj { (pi, pj) } else { (pj, pi) };
                let s = self.supernode_of[lo];
                let node = supernodal.supernode(s);
                let (begin, width) = (node.start(), supernodal.supernode_end()[s] - node.start());
                let local_row = if hi < begin + width {
                    hi - begin
                } else {
                    width
                        + node
                            .pattern()
                            .binary_search(&hi)
                            .map_err(|_| internal("entry of the matrix missing from the factor"))?
                };
                let rows = width + node.pattern().len();
                out[k] = z[col_ptr_val[s] + (lo - begin) * rows + local_row];
            }
        }
        Ok(())
    }

    fn selected_inverse(
        &self,
        supernodal: &SymbolicSupernodalCholesky<usize>,
    ) -> Result<Vec<f64>, LinearSolverError> {
        const NONE: usize = usize::MAX;
        let n = self.perm_fwd.len();
        let col_ptr_val = supernodal.col_ptr_for_val();
        let mut z = vec![0.0; self.l_values.len()];
        // Position in the current supernode's pattern of each permuted row, or NONE.
        let mut position = vec![NONE; n];
        // (row inside ancestor K, position in P) for the rows of K that belong to P.
        let mut shared_rows: Vec<(usize, usize)> = Vec::new();

        for s in (0..supernodal.n_supernodes()).rev() {
            let node = supernodal.supernode(s);
            let begin = node.start();
            let width = supernodal.supernode_end()[s] - begin;
            let rows_p = node.pattern();
            let p = rows_p.len();
            let l_s = MatRef::from_column_major_slice(
                &self.l_values[col_ptr_val[s]..col_ptr_val[s + 1]],
                width + p,
                width,
            );
            let (l_jj, l_pj) = l_s.split_at_row(width);

            let mut l_jj_inv = Mat::<f64>::zeros(width, width);
            let mut l_jj_lower = Mat::<f64>::zeros(width, width);
            for c in 0..width {
                for r in c..width {
                    l_jj_lower[(r, c)] = l_jj[(r, c)];
                }
            }
            invert_lower_triangular(l_jj_inv.as_mut(), l_jj_lower.as_ref(), Par::Seq);
            for c in 0..width {
                for r in 0..c {
                    l_jj_inv[(r, c)] = 0.0;
                }
            }

            // Z_PP from the ancestors' finished blocks.
            let mut z_pp = Mat::<f64>::zeros(p, p);
            for (a, &row) in rows_p.iter().enumerate() {
                position[row] = a;
            }
            let mut a = 0;
            while a < p {
                let k = self.supernode_of[rows_p[a]];
                let k_node = supernodal.supernode(k);
                let k_begin = k_node.start();
                let k_end = supernodal.supernode_end()[k];
                let k_width = k_end - k_begin;
                let k_rows = k_width + k_node.pattern().len();
                let run_end = a + rows_p[a..].partition_point(|&r| r < k_end);
                shared_rows.clear();
                for (local, &pos) in position[k_begin..k_end].iter().enumerate() {
                    if pos != NONE {
                        shared_rows.push((local, pos));
                    }
                }
                for (t, &r) in k_node.pattern().iter().enumerate() {
                    if position[r] != NONE {
                        shared_rows.push((k_width + t, position[r]));
                    }
                }
                let z_k = &z[col_ptr_val[k]..col_ptr_val[k + 1]];
                for b in a..run_end {
                    let column = &z_k[(rows_p[b] - k_begin) * k_rows..];
                    for &(k_row, a_pos) in &shared_rows {
                        if a_pos >= b {
                            let v = column[k_row];
                            z_pp[(a_pos, b)] = v;
                            z_pp[(b, a_pos)] = v;
                        }
                    }
                }
                a = run_end;
            }
            for &row in rows_p {
                position[row] = NONE;
            }

            let mut z_s = MatMut::from_column_major_slice_mut(
                &mut z[col_ptr_val[s]..col_ptr_val[s + 1]],
                width + p,
                width,
            );
            let (mut z_jj, mut z_pj) = z_s.rb_mut().split_at_row_mut(width);
            matmul(
                z_jj.rb_mut(),
                Accum::Replace,
                l_jj_inv.transpose(),
                l_jj_inv.as_ref(),
                1.0,
                Par::Seq,
            );
            if p > 0 {
                let mut u = Mat::<f64>::zeros(p, width);
                matmul(
                    u.as_mut(),
                    Accum::Replace,
                    l_pj,
                    l_jj_inv.as_ref(),
                    1.0,
                    Par::Seq,
                );
                matmul(
                    z_pj.rb_mut(),
                    Accum::Replace,
                    z_pp.as_ref(),
                    u.as_ref(),
                    -1.0,
                    Par::Seq,
                );
                matmul(
                    z_jj.rb_mut(),
                    Accum::Add,
                    u.transpose(),
                    z_pj.rb(),
                    -1.0,
                    Par::Seq,
                );
            }
        }
        Ok(z)
    }
}

fn symbolic_view(pattern: &SparsePattern) -> SymbolicSparseColMatRef<'_, usize> {
    // The pattern upholds the CSC invariants (sorted, in range) by construction; the checked
    // constructor re-verifies them in O(nnz), negligible next to a factorisation.
    SymbolicSparseColMatRef::new_checked(
        pattern.dim(),
        pattern.dim(),
        pattern.col_ptr(),
        None,
        pattern.row_idx(),
    )
}

fn supernodal_of(
    symbolic: &SymbolicCholesky<usize>,
) -> Result<&SymbolicSupernodalCholesky<usize>, LinearSolverError> {
    match symbolic.raw() {
        SymbolicCholeskyRaw::Supernodal(s) => Ok(s),
        SymbolicCholeskyRaw::Simplicial(_) => {
            Err(internal("faer chose a simplicial factorisation"))
        }
    }
}
