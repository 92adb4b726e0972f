//! Sparsity pattern of the reduced camera system: lower triangle in compressed sparse column
//! (CSC) form, built once per set of observations and reused for every iteration.

use std::ops::Range;

use super::LinearSolverError;

/// Lower-triangular CSC pattern of a symmetric n×n matrix.
///
/// Row indices are sorted within each column and every diagonal entry is present, so the
/// diagonal of column `j` is always the first slot of that column. The numerical values live
/// outside, in a `values: Vec<f64>` of length [`nnz`](Self::nnz) indexed by slot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SparsePattern {
    dim: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
}

impl SparsePattern {
    /// Builds the pattern from nonzero positions `(row, col)`. Positions in the upper triangle
    /// are mirrored into the lower one, duplicates merged, and the diagonal always included.
    pub fn from_entries(
        dim: usize,
        entries: impl IntoIterator<Item = (usize, usize)>,
    ) -> Result<Self, LinearSolverError> {
        let mut columns: Vec<Vec<usize>> = (0..dim).map(|j| vec![j]).collect();
        for (row, col) in entries {
            if row >= dim || col >= dim {
                return Err(LinearSolverError::IndexOutOfRange { row, col, dim });
            }
            let (row, col) = if row >= col { (row, col) } else { (col, row) };
            columns[col].push(row);
        }
        let mut col_ptr = Vec::with_capacity(dim + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for mut rows in columns {
            rows.sort_unstable();
            rows.dedup();
            row_idx.extend_from_slice(&rows);
            col_ptr.push(row_idx.len());
        }
        Ok(Self {
            dim,
            col_ptr,
            row_idx,
        })
    }

    /// Matrix dimension n.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of stored entries of the lower triangle (the length of a values vector).
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// CSC column pointers, length n + 1.
    pub fn col_ptr(&self) -> &[usize] {
        &self.col_ptr
    }

    /// CSC row indices (sorted per column, each ≥ its column).
    pub fn row_idx(&self) -> &[usize] {
        &self.row_idx
    }

    /// Slot range of column `col`.
    pub fn column_slots(&self, col: usize) -> Range<usize> {
        self.col_ptr[col]..self.col_ptr[col + 1]
    }

    /// Slot of the diagonal entry `(j, j)`; the place to add Levenberg–Marquardt damping.
    pub fn diagonal_slot(&self, j: usize) -> usize {
        self.col_ptr[j]
    }

    /// Slot of entry `(row, col)` (either triangle), if it is in the pattern.
    pub fn slot(&self, row: usize, col: usize) -> Option<usize> {
        let (row, col) = if row >= col { (row, col) } else { (col, row) };
        if col >= self.dim {
            return None;
        }
        let range = self.column_slots(col);
        self.row_idx[range.clone()]
            .binary_search(&row)
            .ok()
            .map(|k| range.start + k)
    }

    /// Fraction of the full symmetric matrix that is stored (both triangles counted).
    pub fn density(&self) -> f64 {
        if self.dim == 0 {
            return 0.0;
        }
        let full = 2 * self.nnz() - self.dim;
        full as f64 / (self.dim as f64 * self.dim as f64)
    }
}

/// Identifies one stored block pair `(block_i, block_j)` with `block_i ≥ block_j`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BlockPairId(usize);

/// A [`SparsePattern`] expanded from dense blocks (6 per exposure, one block of the g global
/// parameters), with the slot offsets needed to add a whole block into the values quickly.
///
/// For a block pair `(bi, bj)` all rows of block `bi` are stored contiguously in every column of
/// block `bj`, so adding a block is, per column, one slice addition at a precomputed base slot.
#[derive(Debug, Clone)]
pub struct BlockPattern {
    pattern: SparsePattern,
    block_start: Vec<usize>,
    /// Block-level CSC of the lower triangle: block rows of block column `bj` are
    /// `pair_block_row[pair_ptr[bj]..pair_ptr[bj + 1]]`, sorted; their index is the pair id.
    pair_ptr: Vec<usize>,
    pair_block_row: Vec<usize>,
    pair_block_col: Vec<usize>,
    /// Base slot of each column of each pair: `col_base[col_base_ptr[k] + jj]`.
    col_base_ptr: Vec<usize>,
    col_base: Vec<usize>,
}

impl BlockPattern {
    /// Builds the pattern from block sizes and the co-occurring block pairs (either order;
    /// duplicates merged; diagonal blocks always included).
    pub fn new(
        block_sizes: &[usize],
        pairs: impl IntoIterator<Item = (usize, usize)>,
    ) -> Result<Self, LinearSolverError> {
        let n_blocks = block_sizes.len();
        let mut block_start = Vec::with_capacity(n_blocks + 1);
        block_start.push(0);
        for &size in block_sizes {
            block_start.push(block_start.last().copied().unwrap_or(0) + size);
        }
        let dim = block_start[n_blocks];

        let mut block_columns: Vec<Vec<usize>> = (0..n_blocks).map(|b| vec![b]).collect();
        for (bi, bj) in pairs {
            if bi >= n_blocks || bj >= n_blocks {
                return Err(LinearSolverError::IndexOutOfRange {
                    row: bi,
                    col: bj,
                    dim: n_blocks,
                });
            }
            let (bi, bj) = if bi >= bj { (bi, bj) } else { (bj, bi) };
            block_columns[bj].push(bi);
        }
        let mut pair_ptr = vec![0];
        let mut pair_block_row = Vec::new();
        let mut pair_block_col = Vec::new();
        for (bj, mut rows) in block_columns.into_iter().enumerate() {
            rows.sort_unstable();
            rows.dedup();
            pair_block_col.extend(std::iter::repeat_n(bj, rows.len()));
            pair_block_row.extend_from_slice(&rows);
            pair_ptr.push(pair_block_row.len());
        }

        // Scalar CSC straight from the block structure: rows come out sorted because block
        // rows are sorted and blocks are contiguous index ranges. The base slot of each column
        // of each pair is where its rows start, recorded on the way.
        let mut col_base_ptr = Vec::with_capacity(pair_block_row.len() + 1);
        col_base_ptr.push(0);
        for &bj in &pair_block_col {
            let last = col_base_ptr.last().copied().unwrap_or(0);
            col_base_ptr.push(last + block_start[bj + 1] - block_start[bj]);
        }
        let mut col_base = vec![0; col_base_ptr.last().copied().unwrap_or(0)];
        let mut col_ptr = Vec::with_capacity(dim + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for bj in 0..n_blocks {
            for (jj, col) in (block_start[bj]..block_start[bj + 1]).enumerate() {
                for k in pair_ptr[bj]..pair_ptr[bj + 1] {
                    let bi = pair_block_row[k];
                    // For a diagonal block the column starts at its diagonal entry.
                    let first = if bi == bj { col } else { block_start[bi] };
                    col_base[col_base_ptr[k] + jj] = row_idx.len();
                    row_idx.extend(first..block_start[bi + 1]);
                }
                col_ptr.push(row_idx.len());
            }
        }
        let pattern = SparsePattern {
            dim,
            col_ptr,
            row_idx,
        };

        Ok(Self {
            pattern,
            block_start,
            pair_ptr,
            pair_block_row,
            pair_block_col,
            col_base_ptr,
            col_base,
        })
    }

    /// The scalar pattern, to create the [`SpdSolver`](super::SpdSolver) from.
    pub fn pattern(&self) -> &SparsePattern {
        &self.pattern
    }

    /// Number of blocks.
    pub fn block_count(&self) -> usize {
        self.block_start.len() - 1
    }

    /// Scalar index range of block `b`.
    pub fn block_range(&self, b: usize) -> Range<usize> {
        self.block_start[b]..self.block_start[b + 1]
    }

    /// Number of stored block pairs (diagonal blocks included).
    pub fn pair_count(&self) -> usize {
        self.pair_block_row.len()
    }

    /// Id of the stored pair `(bi, bj)`; `None` unless `bi ≥ bj` and the pair is in the pattern.
    pub fn pair(&self, bi: usize, bj: usize) -> Option<BlockPairId> {
        if bi < bj || bj >= self.block_count() {
            return None;
        }
        let range = self.pair_ptr[bj]..self.pair_ptr[bj + 1];
        self.pair_block_row[range.clone()]
            .binary_search(&bi)
            .ok()
            .map(|k| BlockPairId(range.start + k))
    }

    /// Block indices `(bi, bj)` of a pair id.
    pub fn pair_blocks(&self, id: BlockPairId) -> (usize, usize) {
        (self.pair_block_row[id.0], self.pair_block_col[id.0])
    }

    /// Base slot of each column of the pair: entry `(row_block_start + ii, col_block_start + jj)`
    /// is at `offsets[jj] + ii`, or at `offsets[jj] + ii - jj` (with `ii ≥ jj`) for a diagonal
    /// block.
    pub fn column_offsets(&self, id: BlockPairId) -> &[usize] {
        &self.col_base[self.col_base_ptr[id.0]..self.col_base_ptr[id.0 + 1]]
    }

    /// Adds the column-major block `block` (rows of `bi` × columns of `bj`) of the symmetric
    /// matrix into `values`. For a diagonal block only its lower triangle is read.
    ///
    /// The hot loop of the reduced-system assembly: one contiguous slice addition per column.
    ///
    /// # Panics
    /// If `block` is shorter than rows × columns of the pair (a caller bug; blocks are
    /// fixed-size), or `values` is not a values vector of this pattern.
    #[inline]
    pub fn add_block(&self, values: &mut [f64], id: BlockPairId, block: &[f64]) {
        let (bi, bj) = self.pair_blocks(id);
        let rows = self.block_start[bi + 1] - self.block_start[bi];
        let offsets = self.column_offsets(id);
        debug_assert_eq!(block.len(), rows * offsets.len());
        if bi == bj {
            for (jj, &base) in offsets.iter().enumerate() {
                let src = &block[jj * rows + jj..(jj + 1) * rows];
                for (dst, s) in values[base..base + src.len()].iter_mut().zip(src) {
                    *dst += s;
                }
            }
        } else {
            for (jj, &base) in offsets.iter().enumerate() {
                let src = &block[jj * rows..(jj + 1) * rows];
                for (dst, s) in values[base..base + rows].iter_mut().zip(src) {
                    *dst += s;
                }
            }
        }
    }

    /// Adds block `(bi, bj)` in either orientation (transposing when `bi < bj`). Errors when the
    /// pair is not in the pattern.
    pub fn add_block_at(
        &self,
        values: &mut [f64],
        bi: usize,
        bj: usize,
        block: &[f64],
    ) -> Result<(), LinearSolverError> {
        let missing = || LinearSolverError::BlockNotInPattern { bi, bj };
        if bi >= bj {
            let id = self.pair(bi, bj).ok_or_else(missing)?;
            self.add_block(values, id, block);
        } else {
            let id = self.pair(bj, bi).ok_or_else(missing)?;
            let (rows, cols) = (self.block_range(bi).len(), self.block_range(bj).len());
            for (jj, &base) in self.column_offsets(id).iter().enumerate() {
                // Column jj of the stored block is row jj of `block`.
                for (ii, dst) in values[base..base + cols].iter_mut().enumerate() {
                    *dst += block[jj + ii * rows];
                }
            }
        }
        Ok(())
    }

    /// Copies the stored block `id` out of `values` into a column-major `out` (rows of `bi` ×
    /// columns of `bj`); a diagonal block is completed symmetrically. Reads covariance blocks
    /// from [`SpdSolver::inverse_on_pattern`](super::SpdSolver::inverse_on_pattern).
    pub fn read_block(&self, values: &[f64], id: BlockPairId, out: &mut [f64]) {
        let (bi, bj) = self.pair_blocks(id);
        let rows = self.block_start[bi + 1] - self.block_start[bi];
        let offsets = self.column_offsets(id);
        debug_assert_eq!(out.len(), rows * offsets.len());
        for (jj, &base) in offsets.iter().enumerate() {
            if bi == bj {
                for ii in jj..rows {
                    let v = values[base + ii - jj];
                    out[jj * rows + ii] = v;
                    out[ii * rows + jj] = v;
                }
            } else {
                out[jj * rows..(jj + 1) * rows].copy_from_slice(&values[base..base + rows]);
            }
        }
    }
}
