//! Dense Cholesky backend for small reduced systems (n up to a few hundred), where the
//! bookkeeping of a sparse factorisation costs more than the O(n³/3) flops it saves.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Conj, Mat, MatMut, Par};

use super::{LinearSolverError, SparsePattern, pivot_regularization, regularized};

/// L·Lᵀ of the (Jacobi-scaled) matrix in a dense n×n buffer; natural ordering.
pub(super) struct DenseCholesky {
    factor: Mat<f64>,
    stack: MemBuffer,
}

impl std::fmt::Debug for DenseCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DenseCholesky")
            .field("dim", &self.factor.nrows())
            .finish_non_exhaustive()
    }
}

impl DenseCholesky {
    pub(super) fn new(dim: usize) -> Self {
        let req = llt::factor::cholesky_in_place_scratch::<f64>(dim, Par::Seq, Default::default());
        Self {
            factor: Mat::zeros(dim, dim),
            stack: MemBuffer::new(req),
        }
    }

    /// Factors the Jacobi-scaled matrix `values[k]·scale[row]·scale[col]` on `pattern` (unit
    /// diagonal at the `unit_columns`, whose scale is 0). Returns the columns whose pivot fell
    /// below `tolerance` (relative, as the diagonal is 1), in elimination order.
    pub(super) fn factor_scaled(
        &mut self,
        pattern: &SparsePattern,
        values: &[f64],
        scale: &[f64],
        unit_columns: &[usize],
        tolerance: f64,
    ) -> Result<Vec<usize>, LinearSolverError> {
        let n = pattern.dim();
        let row_idx = pattern.row_idx();
        // Only the lower triangle is read by the factorisation: clear and fill it per column.
        for j in 0..n {
            let column = self.factor.col_mut(j).try_as_col_major_mut().ok_or(
                LinearSolverError::Internal {
                    message: "dense factor buffer is not column-major".into(),
                },
            )?;
            let column = column.as_slice_mut();
            column[j..].iter_mut().for_each(|x| *x = 0.0);
            let sj = scale[j];
            for k in pattern.column_slots(j) {
                let i = row_idx[k];
                column[i] = values[k] * scale[i] * sj;
            }
        }
        for &j in unit_columns {
            self.factor[(j, j)] = 1.0;
        }
        llt::factor::cholesky_in_place(
            self.factor.as_mut(),
            pivot_regularization(tolerance),
            Par::Seq,
            MemStack::new(&mut self.stack),
            Default::default(),
        )
        .map_err(|llt::factor::LltError::NonPositivePivot { index }| {
            LinearSolverError::NonFinite { column: index }
        })?;
        Ok((0..n)
            .filter(|&j| regularized(self.factor[(j, j)], tolerance))
            .collect())
    }

    /// Solves in place for the columns of `rhs` (scaled system).
    pub(super) fn solve(&self, rhs: MatMut<'_, f64>) {
        llt::solve::solve_in_place_with_conj(
            self.factor.as_ref(),
            Conj::No,
            rhs,
            Par::Seq,
            MemStack::new(&mut MemBuffer::new(faer::dyn_stack::StackReq::EMPTY)),
        );
    }

    /// Full inverse of the scaled matrix, both triangles: (L·Lᵀ)⁻¹ = L⁻ᵀ·L⁻¹, n³ flops.
    pub(super) fn inverse(&self) -> Mat<f64> {
        let n = self.factor.nrows();
        let mut out = Mat::zeros(n, n);
        let req = llt::inverse::inverse_scratch::<f64>(n, Par::Seq);
        llt::inverse::inverse(
            out.as_mut(),
            self.factor.as_ref(),
            Par::Seq,
            MemStack::new(&mut MemBuffer::new(req)),
        );
        for j in 0..n {
            for i in j + 1..n {
                out[(j, i)] = out[(i, j)];
            }
        }
        out
    }
}
