//! Dense Cholesky backend for small reduced systems (n up to a few hundred), where the
//! bookkeeping of a sparse factorisation costs more than the O(n³/3) flops it saves.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Conj, Mat, MatMut, MatRef, Par};

use super::{
    LinearSolverError, SolverOptions, pivot_outcome, pivot_regularization, regularized,
    scaled_solve,
};

/// L·Lᵀ of the (Jacobi-scaled) matrix in a dense n×n buffer (column-major, contiguous);
/// natural ordering.
struct DenseCholesky {
    n: usize,
    factor: Vec<f64>,
    stack: MemBuffer,
}

impl std::fmt::Debug for DenseCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DenseCholesky")
            .field("dim", &self.n)
            .finish_non_exhaustive()
    }
}

impl DenseCholesky {
    fn new(dim: usize) -> Self {
        let req = llt::factor::cholesky_in_place_scratch::<f64>(dim, Par::Seq, Default::default());
        Self {
            n: dim,
            factor: vec![0.0; dim * dim],
            stack: MemBuffer::new(req),
        }
    }

    /// Factors the Jacobi-scaled matrix in the buffer (lower triangle; unit diagonal at the
    /// `unit_columns`). Returns the columns whose pivot fell below `tolerance` (relative, as
    /// the diagonal is 1), in elimination order.
    fn factor_in_place(
        &mut self,
        unit_columns: &[usize],
        tolerance: f64,
    ) -> Result<Vec<usize>, LinearSolverError> {
        let n = self.n;
        for &j in unit_columns {
            self.factor[j * n + j] = 1.0;
        }
        llt::factor::cholesky_in_place(
            MatMut::from_column_major_slice_mut(&mut self.factor, n, n),
            pivot_regularization(tolerance),
            Par::Seq,
            MemStack::new(&mut self.stack),
            Default::default(),
        )
        .map_err(|llt::factor::LltError::NonPositivePivot { index }| {
            LinearSolverError::NonFinite { column: index }
        })?;
        Ok((0..n)
            .filter(|&j| regularized(self.factor[j * n + j], tolerance))
            .collect())
    }

    /// Solves in place for the columns of `rhs` (scaled system).
    fn solve(&self, rhs: MatMut<'_, f64>) {
        llt::solve::solve_in_place_with_conj(
            MatRef::from_column_major_slice(&self.factor, self.n, self.n),
            Conj::No,
            rhs,
            Par::Seq,
            MemStack::new(&mut MemBuffer::new(faer::dyn_stack::StackReq::EMPTY)),
        );
    }

    /// Full inverse of the scaled matrix, both triangles: (L·Lᵀ)⁻¹ = L⁻ᵀ·L⁻¹, n³ flops.
    fn inverse(&self) -> Mat<f64> {
        let n = self.n;
        let mut out = Mat::zeros(n, n);
        let req = llt::inverse::inverse_scratch::<f64>(n, Par::Seq);
        llt::inverse::inverse(
            out.as_mut(),
            MatRef::from_column_major_slice(&self.factor, n, n),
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

/// A dense symmetric positive (semi)definite solver with the module's Jacobi scaling and pivot
/// test (module documentation of `linear_solver`): the dense backend of
/// [`SpdSolver`](super::SpdSolver), and usable on its own where the caller assembles the matrix
/// densely (no sparse pattern to build or fill).
pub struct DenseSpdSolver {
    cholesky: DenseCholesky,
    /// Jacobi scale `D_j = S_jj^(-1/2)` of the factored matrix.
    scale: Vec<f64>,
    tolerance: f64,
    factored: bool,
}

impl std::fmt::Debug for DenseSpdSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DenseSpdSolver")
            .field("dim", &self.scale.len())
            .field("factored", &self.factored)
            .finish_non_exhaustive()
    }
}

impl DenseSpdSolver {
    /// A solver of n×n matrices (`options.pivot_tolerance` is the pivot test; the backend
    /// choice does not apply).
    pub fn new(dim: usize, options: SolverOptions) -> Self {
        Self {
            cholesky: DenseCholesky::new(dim),
            scale: vec![0.0; dim],
            tolerance: options.pivot_tolerance,
            factored: false,
        }
    }

    /// Matrix dimension n.
    pub fn dim(&self) -> usize {
        self.scale.len()
    }

    /// Factors the matrix whose lower triangle `fill` writes into the column-major n×n buffer
    /// it is given (lower triangle zeroed beforehand; the upper one is never read). Errors as
    /// [`SpdSolver::factor`](super::SpdSolver::factor).
    pub fn factor_with(&mut self, fill: impl FnOnce(&mut [f64])) -> Result<(), LinearSolverError> {
        self.factored = false;
        let n = self.dim();
        let buffer = &mut self.cholesky.factor;
        for j in 0..n {
            buffer[j * n + j..(j + 1) * n]
                .iter_mut()
                .for_each(|x| *x = 0.0);
        }
        fill(buffer);
        let mut nonpositive = Vec::new();
        for j in 0..n {
            let column = &buffer[j * n + j..(j + 1) * n];
            // Without short-circuit, so that the test vectorises.
            if column.iter().fold(false, |bad, v| bad | !v.is_finite()) {
                return Err(LinearSolverError::NonFinite { column: j });
            }
            if column[0] > 0.0 {
                self.scale[j] = column[0].sqrt().recip();
            } else {
                // A parameter without any observation: decouple it (unit scale, unit pivot)
                // and report it.
                nonpositive.push(j);
                self.scale[j] = 0.0;
            }
        }
        for j in 0..n {
            let sj = self.scale[j];
            let column = &mut buffer[j * n + j..(j + 1) * n];
            for (x, si) in column.iter_mut().zip(&self.scale[j..]) {
                *x = *x * si * sj;
            }
        }
        let failed = self
            .cholesky
            .factor_in_place(&nonpositive, self.tolerance)?;
        pivot_outcome(nonpositive, failed, self.tolerance)?;
        self.factored = true;
        Ok(())
    }

    /// Solves `S·X = RHS` in place for `ncols` right-hand sides stored column-major.
    pub fn solve_many_in_place(
        &self,
        rhs: &mut [f64],
        ncols: usize,
    ) -> Result<(), LinearSolverError> {
        scaled_solve(rhs, ncols, &self.scale, self.factored, |m| {
            self.cholesky.solve(m)
        })
    }

    /// The full `S⁻¹`, column-major n×n, both triangles (n³ flops).
    pub fn inverse(&self) -> Result<Vec<f64>, LinearSolverError> {
        if !self.factored {
            return Err(LinearSolverError::NotFactored);
        }
        let n = self.dim();
        let inverse = self.cholesky.inverse();
        let mut out = vec![0.0; n * n];
        for j in 0..n {
            for i in 0..n {
                out[j * n + i] = inverse[(i, j)] * self.scale[i] * self.scale[j];
            }
        }
        Ok(out)
    }
}
