//! Linear solver of the reduced camera system `S·δ = b` left after the object points are
//! eliminated by Schur complement (`schur`).
//!
//! `S` is symmetric positive (semi)definite with 6×6 blocks between co-viewing exposures plus g
//! dense rows and columns of the global parameters. Its pattern is built once
//! ([`BlockPattern`]/[`SparsePattern`]), the solver analyses it once ([`SpdSolver::new`]: AMD
//! ordering and symbolic factorisation for the sparse backend) and each Levenberg–Marquardt
//! iteration only refills the values and calls [`SpdSolver::factor`].
//!
//! Internally the matrix is Jacobi-scaled, `S̃ = D·S·D` with `D = diag(S)^(-1/2)`, so the pivots
//! of `S̃ = L·Lᵀ` are the relative pivots `d_j / S_jj = 1 − R_j²` (R_j: multiple correlation of
//! parameter j with those eliminated before it). A pivot below
//! [`SolverOptions::pivot_tolerance`] marks parameter j as undetermined; it is reported by its
//! original index and never produces a NaN.
//!
//! ```
//! use dgcal::adjust::linear_solver::{BlockPattern, SolverOptions, SpdSolver};
//! // Two exposures (6 unknowns each) seeing common points, and 3 global parameters.
//! let blocks = BlockPattern::new(&[6, 6, 3], [(1, 0), (2, 0), (2, 1)])?;
//! let mut solver = SpdSolver::new(blocks.pattern(), SolverOptions::default())?;
//! let mut values = vec![0.0; blocks.pattern().nnz()];
//! // Assembly (the hot loop): add each 6×6 / 6×g / g×g contribution by its pair id.
//! let mut identity = vec![0.0; 36];
//! (0..6).for_each(|i| identity[i * 7] = 2.0);
//! let id = blocks.pair(0, 0).unwrap();
//! blocks.add_block(&mut values, id, &identity);
//! blocks.add_block(&mut values, blocks.pair(1, 1).unwrap(), &identity);
//! for j in 12..15 {
//!     values[blocks.pattern().diagonal_slot(j)] += 4.0;
//! }
//! solver.factor(&values)?;
//! let mut rhs = vec![1.0; 15];
//! solver.solve_in_place(&mut rhs)?;
//! assert!((rhs[0] - 0.5).abs() < 1e-15 && (rhs[14] - 0.25).abs() < 1e-15);
//! // Covariance blocks: the inverse at the slots of the pattern.
//! let mut inverse = vec![0.0; values.len()];
//! solver.inverse_on_pattern(&mut inverse)?;
//! let mut q00 = vec![0.0; 36];
//! blocks.read_block(&inverse, id, &mut q00);
//! assert!((q00[0] - 0.5).abs() < 1e-15);
//! # Ok::<(), dgcal::adjust::linear_solver::LinearSolverError>(())
//! ```

mod dense;
mod pattern;
mod sparse;
#[cfg(test)]
mod tests;

use faer::MatMut;
use faer::linalg::cholesky::llt::factor::LltRegularization;
use thiserror::Error;

pub use pattern::{BlockPairId, BlockPattern, SparsePattern};

pub use dense::DenseSpdSolver;
use sparse::SparseCholesky;

/// Why the reduced system could not be factored or solved.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum LinearSolverError {
    /// The matrix is singular or indefinite: the relative pivot of `column` (original
    /// parameter index) fell below the tolerance, i.e. that parameter is not determined by the
    /// others. `columns` lists every such column (ascending, `column` is the first): one per
    /// independent rank defect; within a set of linearly dependent parameters the one reported
    /// is the last eliminated (natural order for the dense backend, AMD order for the sparse).
    #[error(
        "normal matrix not positive definite: parameter {column} is undetermined (relative pivot ≤ {tolerance:e}; all: {columns:?})"
    )]
    NotPositiveDefinite {
        column: usize,
        columns: Vec<usize>,
        tolerance: f64,
    },
    /// A value of the matrix (in `column`) is NaN or infinite.
    #[error("non-finite value in column {column} of the normal matrix")]
    NonFinite { column: usize },
    /// A slice does not have the length the pattern requires.
    #[error("{what}: length {found}, expected {expected}")]
    DimensionMismatch {
        what: &'static str,
        expected: usize,
        found: usize,
    },
    /// An index passed to a pattern constructor is outside the matrix.
    #[error("entry ({row}, {col}) outside a {dim}×{dim} pattern")]
    IndexOutOfRange { row: usize, col: usize, dim: usize },
    /// A block pair that is not in the pattern.
    #[error("block ({bi}, {bj}) is not in the pattern")]
    BlockNotInPattern { bi: usize, bj: usize },
    /// `solve`/`inverse` called without a successful `factor` of the current values.
    #[error("the matrix has not been factored successfully")]
    NotFactored,
    /// A broken invariant of this module or of faer; a bug, never the data's fault.
    #[error("linear solver internal error: {message}")]
    Internal { message: String },
}

/// Which factorisation backs an [`SpdSolver`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolverKind {
    /// Dense L·Lᵀ, natural ordering: n³/3 flops per factorisation, n² memory.
    Dense,
    /// Supernodal sparse L·Lᵀ with AMD ordering; symbolic analysis once per pattern.
    Sparse,
}

/// How to solve; every default is the one the adjustment uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverOptions {
    /// Largest n factored densely when `kind` is `None`. Default 250: measured crossover on
    /// the 2-strip pattern of `benches/linear_solver.rs` (factor + solve, n = 224: dense and
    /// sparse both 0.31 ms; n = 100: dense 0.048 ms, sparse 0.075 ms; n = 320: dense
    /// 0.72 ms, sparse 0.47 ms).
    pub dense_max_dim: usize,
    /// Force a backend instead of choosing by `dense_max_dim`.
    pub kind: Option<SolverKind>,
    /// Relative pivot `d_j / S_jj` at or below which parameter j is declared undetermined.
    /// Default 1e-12, i.e. a multiple correlation above 1 − 5·10⁻¹³.
    pub pivot_tolerance: f64,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            dense_max_dim: 250,
            kind: None,
            pivot_tolerance: 1e-12,
        }
    }
}

#[derive(Debug)]
enum Backend {
    Dense(DenseSpdSolver),
    Sparse(Box<SparseCholesky>),
}

/// Cholesky solver of a symmetric positive definite matrix on a fixed [`SparsePattern`].
#[derive(Debug)]
pub struct SpdSolver {
    pattern: SparsePattern,
    options: SolverOptions,
    backend: Backend,
    /// Jacobi scale `D_j = S_jj^(-1/2)` of the factored values.
    scale: Vec<f64>,
    scaled: Vec<f64>,
    factored: bool,
}

impl SpdSolver {
    /// Analyses `pattern` once: chooses the backend and, for the sparse one, computes the AMD
    /// ordering and the symbolic factorisation reused by every [`factor`](Self::factor).
    pub fn new(pattern: &SparsePattern, options: SolverOptions) -> Result<Self, LinearSolverError> {
        let kind = options
            .kind
            .unwrap_or(if pattern.dim() <= options.dense_max_dim {
                SolverKind::Dense
            } else {
                SolverKind::Sparse
            });
        let backend = match kind {
            SolverKind::Dense => Backend::Dense(DenseSpdSolver::new(pattern.dim(), options)),
            SolverKind::Sparse if pattern.dim() == 0 => {
                Backend::Dense(DenseSpdSolver::new(0, options))
            }
            SolverKind::Sparse => Backend::Sparse(Box::new(SparseCholesky::new(pattern)?)),
        };
        Ok(Self {
            pattern: pattern.clone(),
            options,
            backend,
            scale: vec![0.0; pattern.dim()],
            scaled: match kind {
                SolverKind::Dense => Vec::new(),
                SolverKind::Sparse => vec![0.0; pattern.nnz()],
            },
            factored: false,
        })
    }

    /// The backend in use.
    pub fn kind(&self) -> SolverKind {
        match self.backend {
            Backend::Dense(_) => SolverKind::Dense,
            Backend::Sparse(_) => SolverKind::Sparse,
        }
    }

    /// Matrix dimension n.
    pub fn dim(&self) -> usize {
        self.pattern.dim()
    }

    /// Numeric Cholesky factorisation of the matrix whose lower triangle is `values` (one per
    /// slot of the pattern). Fails with the original index of the first undetermined parameter
    /// when a relative pivot is at or below the tolerance (see the module documentation).
    pub fn factor(&mut self, values: &[f64]) -> Result<(), LinearSolverError> {
        self.factored = false;
        let nnz = self.pattern.nnz();
        if values.len() != nnz {
            return Err(LinearSolverError::DimensionMismatch {
                what: "values",
                expected: nnz,
                found: values.len(),
            });
        }
        let tolerance = self.options.pivot_tolerance;
        let (col_ptr, row_idx) = (self.pattern.col_ptr(), self.pattern.row_idx());
        let sparse = match &mut self.backend {
            Backend::Dense(dense) => {
                let n = self.pattern.dim();
                let pattern = &self.pattern;
                dense.factor_with(|buffer| {
                    for j in 0..n {
                        for k in pattern.column_slots(j) {
                            buffer[j * n + row_idx[k]] = values[k];
                        }
                    }
                })?;
                self.factored = true;
                return Ok(());
            }
            Backend::Sparse(sparse) => sparse,
        };
        let mut nonpositive = Vec::new();
        for j in 0..self.pattern.dim() {
            let slots = col_ptr[j]..col_ptr[j + 1];
            if values[slots.clone()].iter().any(|v| !v.is_finite()) {
                return Err(LinearSolverError::NonFinite { column: j });
            }
            let diagonal = values[slots.start];
            if diagonal > 0.0 {
                self.scale[j] = diagonal.sqrt().recip();
            } else {
                // A parameter without any observation: decouple it (unit scale, unit pivot
                // below) and report it.
                nonpositive.push(j);
                self.scale[j] = 0.0;
            }
        }
        for j in 0..self.pattern.dim() {
            for k in col_ptr[j]..col_ptr[j + 1] {
                self.scaled[k] = values[k] * self.scale[row_idx[k]] * self.scale[j];
            }
        }
        for &j in &nonpositive {
            self.scaled[col_ptr[j]] = 1.0;
        }
        let failed = sparse.factor(&self.pattern, &self.scaled, tolerance)?;
        pivot_outcome(nonpositive, failed, tolerance)?;
        self.factored = true;
        Ok(())
    }

    /// Solves `S·x = rhs` in place (length n).
    pub fn solve_in_place(&self, rhs: &mut [f64]) -> Result<(), LinearSolverError> {
        self.solve_many_in_place(rhs, 1)
    }

    /// Solves `S·X = RHS` in place for `ncols` right-hand sides stored column-major (n × ncols);
    /// cheaper than `ncols` separate solves because the factor is traversed once.
    pub fn solve_many_in_place(
        &self,
        rhs: &mut [f64],
        ncols: usize,
    ) -> Result<(), LinearSolverError> {
        match &self.backend {
            Backend::Dense(dense) => dense.solve_many_in_place(rhs, ncols),
            Backend::Sparse(sparse) => {
                scaled_solve(rhs, ncols, &self.scale, self.factored, |m| sparse.solve(m))
            }
        }
    }

    /// Writes the entries of `S⁻¹` at the slots of the pattern into `out` (length nnz): every
    /// covariance block that `S` has a block for, in particular each exposure's 6×6 diagonal
    /// block and the g global columns (read them with [`BlockPattern::read_block`]).
    ///
    /// Cost: dense backend, the full inverse (≈ n³ flops; 0.1 s at n = 400); sparse backend,
    /// supernodal selected inversion, of the order of one numeric factorisation.
    pub fn inverse_on_pattern(&self, out: &mut [f64]) -> Result<(), LinearSolverError> {
        let nnz = self.pattern.nnz();
        if out.len() != nnz {
            return Err(LinearSolverError::DimensionMismatch {
                what: "inverse values",
                expected: nnz,
                found: out.len(),
            });
        }
        if !self.factored {
            return Err(LinearSolverError::NotFactored);
        }
        let n = self.dim();
        match &self.backend {
            Backend::Dense(dense) => {
                // Already unscaled.
                let inverse = dense.inverse()?;
                for j in 0..n {
                    for k in self.pattern.column_slots(j) {
                        out[k] = inverse[j * n + self.pattern.row_idx()[k]];
                    }
                }
                return Ok(());
            }
            Backend::Sparse(sparse) => sparse.inverse_on_pattern(&self.pattern, out)?,
        }
        let row_idx = self.pattern.row_idx();
        for j in 0..self.dim() {
            for k in self.pattern.column_slots(j) {
                out[k] *= self.scale[row_idx[k]] * self.scale[j];
            }
        }
        Ok(())
    }

    /// Columns `columns` of `S⁻¹`, column-major n × columns.len(), by solves with unit vectors:
    /// cost 2·nnz(L) flops per column (dense backend: 2n²).
    pub fn inverse_columns(&self, columns: &[usize]) -> Result<Vec<f64>, LinearSolverError> {
        let n = self.dim();
        let mut out = vec![0.0; n * columns.len()];
        for (c, &j) in columns.iter().enumerate() {
            if j >= n {
                return Err(LinearSolverError::IndexOutOfRange {
                    row: j,
                    col: j,
                    dim: n,
                });
            }
            out[c * n + j] = 1.0;
        }
        self.solve_many_in_place(&mut out, columns.len())?;
        Ok(out)
    }

    /// The full dense `S⁻¹` (column-major n×n) for small systems. Dense backend: n³ flops;
    /// sparse backend: n solves, 2·n·nnz(L) flops — use
    /// [`inverse_on_pattern`](Self::inverse_on_pattern) there instead.
    pub fn dense_inverse(&self) -> Result<Vec<f64>, LinearSolverError> {
        let n = self.dim();
        if !self.factored {
            return Err(LinearSolverError::NotFactored);
        }
        match &self.backend {
            Backend::Dense(dense) => dense.inverse(),
            Backend::Sparse(_) => self.inverse_columns(&(0..n).collect::<Vec<_>>()),
        }
    }
}

/// `S·X = RHS` in place (n × `ncols`, column-major) through the Jacobi-scaled factor:
/// X = D·S̃⁻¹·(D·RHS), `solve` applying S̃⁻¹ in place.
fn scaled_solve(
    rhs: &mut [f64],
    ncols: usize,
    scale: &[f64],
    factored: bool,
    solve: impl FnOnce(MatMut<'_, f64>),
) -> Result<(), LinearSolverError> {
    let n = scale.len();
    if rhs.len() != n * ncols {
        return Err(LinearSolverError::DimensionMismatch {
            what: "rhs",
            expected: n * ncols,
            found: rhs.len(),
        });
    }
    if !factored {
        return Err(LinearSolverError::NotFactored);
    }
    if n == 0 {
        return Ok(());
    }
    let apply_scale = |rhs: &mut [f64]| {
        for column in rhs.chunks_exact_mut(n) {
            column.iter_mut().zip(scale).for_each(|(x, d)| *x *= d);
        }
    };
    apply_scale(rhs);
    solve(MatMut::from_column_major_slice_mut(rhs, n, ncols));
    apply_scale(rhs);
    Ok(())
}

/// A factorisation's verdict: the columns without any observation (`nonpositive` diagonal)
/// and those whose pivot failed, together and ascending, or success.
fn pivot_outcome(
    nonpositive: Vec<usize>,
    failed: Vec<usize>,
    tolerance: f64,
) -> Result<(), LinearSolverError> {
    if failed.is_empty() && nonpositive.is_empty() {
        return Ok(());
    }
    let mut columns = nonpositive;
    columns.extend(failed);
    columns.sort_unstable();
    columns.dedup();
    Err(LinearSolverError::NotPositiveDefinite {
        column: columns[0],
        columns,
        tolerance,
    })
}

/// A pivot replaced by faer's dynamic regularisation. Such a column is decoupled from the rest
/// of the factorisation (its off-diagonal entries are divided by √`REGULARIZED_PIVOT` ≈ 10³⁰),
/// so the remaining columns factor as if the parameter were held fixed and every further rank
/// defect is found in the same pass.
const REGULARIZED_PIVOT: f64 = 1e60;

fn pivot_regularization(tolerance: f64) -> LltRegularization<f64> {
    LltRegularization {
        dynamic_regularization_delta: REGULARIZED_PIVOT,
        dynamic_regularization_epsilon: tolerance,
    }
}

/// Whether a diagonal entry of the factor L belongs to a replaced pivot. faer leaves either
/// √δ or `d/√δ` (the original pivot d ≤ tolerance divided by √δ) there; genuine entries are
/// √d with tolerance < d ≤ 1 for the unit-diagonal matrix.
fn regularized(l_jj: f64, tolerance: f64) -> bool {
    !(l_jj * l_jj > 0.25 * tolerance && l_jj < 1e10)
}
