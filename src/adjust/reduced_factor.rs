//! The reduced camera system handed to the linear solver: the block pattern (exposures 6 each,
//! the active globals as one dense block coupled to every exposure), refilled from the
//! assembled [`ReducedSystem`] each iteration and factored with the symbolic analysis reused.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use super::linear_solver::{
    BlockPairId, BlockPattern, DenseSpdSolver, LinearSolverError, SolverOptions, SpdSolver,
};
use super::schur::{Pattern, ReducedSystem};

/// Factorisation of S on a fixed pattern.
#[derive(Debug)]
pub struct ReducedFactor {
    storage: Storage,
    n_exposures: usize,
    n_globals: usize,
}

#[derive(Debug)]
enum Storage {
    /// Up to [`SolverOptions::dense_max_dim`] unknowns: S written straight into the dense
    /// factor's buffer (no sparse pattern to build, clear and fill).
    Dense(DenseSpdSolver),
    Pattern(Box<PatternStorage>),
}

#[derive(Debug)]
struct PatternStorage {
    blocks: Arc<BlockPattern>,
    solver: SpdSolver,
    values: Vec<f64>,
    /// Pair id of each block of the reduced system, then of each exposure's border block.
    ids: Vec<BlockPairId>,
    global_id: Option<BlockPairId>,
}

/// Q_cc = S⁻¹ over exposures (6 each) and active globals: dense for small blocks, or only on
/// the covisibility pattern (selected inversion) — all that points, observations and reports
/// need, since a point or an observation only couples exposures that see common points.
#[derive(Debug, Clone)]
pub enum CameraCofactors {
    Dense(DMatrix<f64>),
    Pattern {
        blocks: Arc<BlockPattern>,
        values: Vec<f64>,
    },
}

const ZERO: f64 = 0.0;

impl std::ops::Index<(usize, usize)> for CameraCofactors {
    type Output = f64;

    fn index(&self, (i, j): (usize, usize)) -> &f64 {
        match self {
            Self::Dense(m) => &m[(i, j)],
            Self::Pattern { blocks, values } => {
                let (r, c) = if i >= j { (i, j) } else { (j, i) };
                blocks.pattern().slot(r, c).map_or(&ZERO, |s| &values[s])
            }
        }
    }
}

/// Why a factorisation failed: the first undetermined column, or a numerical failure.
#[derive(Debug, Clone, PartialEq)]
pub enum FactorError {
    Undetermined(usize),
    Numerical(String),
}

impl From<LinearSolverError> for FactorError {
    fn from(e: LinearSolverError) -> Self {
        match e {
            LinearSolverError::NotPositiveDefinite { column, .. }
            | LinearSolverError::NonFinite { column } => Self::Undetermined(column),
            other => Self::Numerical(other.to_string()),
        }
    }
}

impl ReducedFactor {
    /// Analyses the pattern of exposure pairs plus the dense global border.
    pub fn new(
        pattern: &Pattern,
        n_exposures: usize,
        n_globals: usize,
    ) -> Result<Self, FactorError> {
        let options = SolverOptions::default();
        let dim = 6 * n_exposures + n_globals;
        let storage = if dim <= options.dense_max_dim {
            Storage::Dense(DenseSpdSolver::new(dim, options))
        } else {
            Storage::Pattern(Box::new(PatternStorage::new(
                pattern,
                n_exposures,
                n_globals,
                options,
            )?))
        };
        Ok(Self {
            storage,
            n_exposures,
            n_globals,
        })
    }

    /// Copies S into the solver's storage and factors it.
    pub fn factor(&mut self, sys: &ReducedSystem) -> Result<(), FactorError> {
        if sys.n_exposures != self.n_exposures || sys.n_globals != self.n_globals {
            return Err(FactorError::Numerical(
                "the reduced system does not match the analysed pattern".into(),
            ));
        }
        match &mut self.storage {
            Storage::Dense(dense) => dense.factor_with(|buffer| fill_dense(sys, buffer))?,
            Storage::Pattern(p) => p.factor(sys)?,
        }
        Ok(())
    }

    /// S⁻¹ b.
    pub fn solve(&self, b: &DVector<f64>) -> Result<DVector<f64>, FactorError> {
        let mut x: Vec<f64> = b.iter().copied().collect();
        match &self.storage {
            Storage::Dense(dense) => dense.solve_many_in_place(&mut x, 1)?,
            Storage::Pattern(p) => p.solver.solve_in_place(&mut x)?,
        }
        Ok(DVector::from_vec(x))
    }

    /// The cofactors Q_cc = S⁻¹ the statistics need.
    pub fn cofactors(&self) -> Result<CameraCofactors, FactorError> {
        match &self.storage {
            Storage::Dense(dense) => Ok(CameraCofactors::Dense(DMatrix::from_vec(
                dense.dim(),
                dense.dim(),
                dense.inverse()?,
            ))),
            // Selected inversion (the pattern is only used past the dense size).
            Storage::Pattern(p) => {
                let mut values = vec![0.0; p.values.len()];
                p.solver.inverse_on_pattern(&mut values)?;
                Ok(CameraCofactors::Pattern {
                    blocks: Arc::clone(&p.blocks),
                    values,
                })
            }
        }
    }
}

/// The lower triangle of S into a column-major n×n buffer: exposure blocks (rows of e1 ≥
/// columns of e2), the global border below them and the global block.
fn fill_dense(sys: &ReducedSystem, buffer: &mut [f64]) {
    let n = sys.dimension();
    let m6 = 6 * sys.n_exposures;
    for (block, &(e1, e2)) in sys.blocks.iter().zip(sys.pattern.pairs()) {
        for c in 0..6 {
            let column = &mut buffer[(6 * e2 + c) * n..(6 * e2 + c + 1) * n];
            // A diagonal block contributes its lower triangle only.
            let first = if e1 == e2 { c } else { 0 };
            for r in first..6 {
                column[6 * e1 + r] = block[(r, c)];
            }
        }
    }
    let g = sys.n_globals;
    let border = sys.border.as_slice();
    for col in 0..m6 {
        buffer[col * n + m6..(col + 1) * n].copy_from_slice(&border[col * g..(col + 1) * g]);
    }
    let global = sys.global.as_slice();
    for c in 0..g {
        buffer[(m6 + c) * n + m6 + c..(m6 + c + 1) * n]
            .copy_from_slice(&global[c * g + c..(c + 1) * g]);
    }
}

impl PatternStorage {
    fn new(
        pattern: &Pattern,
        n_exposures: usize,
        n_globals: usize,
        options: SolverOptions,
    ) -> Result<Self, FactorError> {
        let mut sizes = vec![6; n_exposures];
        let mut pairs: Vec<(usize, usize)> = pattern.pairs().to_vec();
        if n_globals > 0 {
            sizes.push(n_globals);
            pairs.extend((0..n_exposures).map(|e| (n_exposures, e)));
        }
        let blocks = BlockPattern::new(&sizes, pairs.iter().copied())?;
        let ids = pairs
            .iter()
            .map(|&(bi, bj)| {
                blocks.pair(bi, bj).ok_or_else(|| {
                    FactorError::Numerical(format!("block ({bi}, {bj}) missing from the pattern"))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let global_id = if n_globals > 0 {
            blocks.pair(n_exposures, n_exposures)
        } else {
            None
        };
        let solver = SpdSolver::new(blocks.pattern(), options)?;
        let values = vec![0.0; blocks.pattern().nnz()];
        Ok(Self {
            blocks: Arc::new(blocks),
            solver,
            values,
            ids,
            global_id,
        })
    }

    fn factor(&mut self, sys: &ReducedSystem) -> Result<(), FactorError> {
        self.values.iter_mut().for_each(|v| *v = 0.0);
        let n_blocks = sys.blocks.len();
        let n_border = if sys.n_globals > 0 {
            sys.n_exposures
        } else {
            0
        };
        if n_blocks + n_border != self.ids.len() {
            return Err(FactorError::Numerical(
                "the reduced system does not match the analysed pattern".into(),
            ));
        }
        for (block, id) in sys.blocks.iter().zip(&self.ids) {
            self.blocks
                .add_block(&mut self.values, *id, block.as_slice());
        }
        let g = sys.n_globals;
        if let Some(global_id) = self.global_id {
            // The border's column-major storage (g × 6m) holds each exposure's g × 6 block
            // contiguously, as `add_block` wants it.
            let border = sys.border.as_slice();
            for (e, id) in self.ids[n_blocks..].iter().enumerate() {
                self.blocks
                    .add_block(&mut self.values, *id, &border[6 * e * g..6 * (e + 1) * g]);
            }
            self.blocks
                .add_block(&mut self.values, global_id, sys.global.as_slice());
        }
        self.solver.factor(&self.values)?;
        Ok(())
    }
}
