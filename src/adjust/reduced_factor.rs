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

impl CameraCofactors {
    /// Q_cc over a point's columns into `out` (column-major, n × n): 6 per exposure of
    /// `exposures` (columns 6e..6e+6), then the active globals `globals` (columns m6 + c).
    ///
    /// On the pattern, one block lookup per pair of the point's exposures instead of a search
    /// per entry: every exposure that sees the point is covisible with every other.
    pub fn gather(&self, m6: usize, exposures: &[usize], globals: &[usize], out: &mut Vec<f64>) {
        let k6 = 6 * exposures.len();
        let n = k6 + globals.len();
        out.clear();
        out.resize(n * n, 0.0);
        let (blocks, values) = match self {
            Self::Dense(m) => {
                let column = |local: usize| {
                    if local < k6 {
                        6 * exposures[local / 6] + local % 6
                    } else {
                        m6 + globals[local - k6]
                    }
                };
                for b in 0..n {
                    for a in 0..n {
                        out[b * n + a] = m[(column(a), column(b))];
                    }
                }
                return;
            }
            Self::Pattern { blocks, values } => (blocks, values),
        };
        // Segments of the point's columns: (block, indices within the block, first local);
        // the active globals are the pattern's last block.
        let six = [0, 1, 2, 3, 4, 5];
        let mut segments: Vec<(usize, &[usize], usize)> = exposures
            .iter()
            .enumerate()
            .map(|(k, &e)| (e, &six[..], 6 * k))
            .collect();
        if !globals.is_empty() {
            segments.push((blocks.block_count() - 1, globals, k6));
        }
        for &(bk, rows, sk) in &segments {
            for &(bl, cols, sl) in &segments {
                // Stored as (larger block, smaller block); read transposed otherwise.
                let (bi, bj, transposed) = if bk >= bl {
                    (bk, bl, false)
                } else {
                    (bl, bk, true)
                };
                let Some(id) = blocks.pair(bi, bj) else {
                    continue;
                };
                let offsets = blocks.column_offsets(id);
                for (y, &c) in cols.iter().enumerate() {
                    for (x, &r) in rows.iter().enumerate() {
                        let (ii, jj) = if transposed { (c, r) } else { (r, c) };
                        out[(sl + y) * n + sk + x] = if bi != bj {
                            values[offsets[jj] + ii]
                        } else if ii >= jj {
                            values[offsets[jj] + ii - jj]
                        } else {
                            values[offsets[ii] + jj - ii]
                        };
                    }
                }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A point's Q_cc gathered by blocks is the matrix entry by entry, on the pattern (both
    /// orientations of a stored pair, a diagonal block's upper triangle, the global block)
    /// and dense.
    #[test]
    fn a_points_cofactors_gathered_by_blocks_are_the_entries() {
        let (n_exp, n_glob) = (4, 3);
        let mut sizes = vec![6; n_exp];
        sizes.push(n_glob);
        let pairs = [
            (1, 0),
            (2, 1),
            (3, 0),
            (3, 1),
            (3, 2),
            (4, 0),
            (4, 1),
            (4, 2),
            (4, 3),
        ];
        let blocks = Arc::new(BlockPattern::new(&sizes, pairs).unwrap());
        let dim = blocks.pattern().dim();
        // A symmetric matrix with distinct entries, zero outside the pattern.
        let mut dense = DMatrix::zeros(dim, dim);
        let mut values = vec![0.0; blocks.pattern().nnz()];
        for col in 0..dim {
            for slot in blocks.pattern().column_slots(col) {
                let row = blocks.pattern().row_idx()[slot];
                let v = 1.0 + (row * dim + col) as f64 / 7.0;
                values[slot] = v;
                dense[(row, col)] = v;
                dense[(col, row)] = v;
            }
        }
        let pattern = CameraCofactors::Pattern { blocks, values };
        let dense = CameraCofactors::Dense(dense);
        let m6 = 6 * n_exp;
        let (exposures, globals) = ([3, 0, 1], [2, 0]);
        let columns: Vec<usize> = exposures
            .iter()
            .flat_map(|e| (0..6).map(move |a| 6 * e + a))
            .chain(globals.iter().map(|c| m6 + c))
            .collect();
        let n = columns.len();
        for q in [&pattern, &dense] {
            let mut out = Vec::new();
            q.gather(m6, &exposures, &globals, &mut out);
            assert_eq!(out.len(), n * n);
            for (b, &cb) in columns.iter().enumerate() {
                for (a, &ca) in columns.iter().enumerate() {
                    assert_eq!(out[b * n + a], q[(ca, cb)], "entry ({ca}, {cb})");
                    assert_ne!(out[b * n + a], 0.0, "({ca}, {cb}) is in the pattern");
                }
            }
        }
    }
}
