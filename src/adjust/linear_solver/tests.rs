//! Golden tests against nalgebra's dense Cholesky on matrices with the structure of the
//! reduced camera system: strips of exposures, each coupled to its neighbours in the strip
//! and in the adjacent strips, plus g dense global columns.

use nalgebra::{DMatrix, DVector};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use super::*;

/// Block pairs of `strips × per_strip` exposures (±`along` neighbours in the strip, the
/// exposures within ±`across` positions in the adjacent strips) and one global block last.
fn strip_pairs(
    strips: usize,
    per_strip: usize,
    along: usize,
    across: usize,
) -> Vec<(usize, usize)> {
    let index = |s: usize, k: usize| s * per_strip + k;
    let global = strips * per_strip;
    let mut pairs = Vec::new();
    for s in 0..strips {
        for k in 0..per_strip {
            let me = index(s, k);
            pairs.push((global, me));
            for d in 1..=along {
                if k + d < per_strip {
                    pairs.push((index(s, k + d), me));
                }
            }
            if s + 1 < strips {
                for k2 in k.saturating_sub(across)..(k + across + 1).min(per_strip) {
                    pairs.push((index(s + 1, k2), me));
                }
            }
        }
    }
    pairs
}

fn strip_blocks(strips: usize, per_strip: usize, globals: usize) -> BlockPattern {
    let mut sizes = vec![6; strips * per_strip];
    sizes.push(globals);
    BlockPattern::new(&sizes, strip_pairs(strips, per_strip, 3, 2)).unwrap()
}

/// Random SPD values on `pattern`: random off-diagonal entries, a diagonal that dominates
/// (condition grows with `dominance → 1`), then a congruence with a wildly varying diagonal
/// scale so that the solver's Jacobi scaling is exercised.
fn random_spd(pattern: &SparsePattern, rng: &mut StdRng, dominance: f64) -> Vec<f64> {
    let n = pattern.dim();
    let mut values = vec![0.0; pattern.nnz()];
    let mut row_sum = vec![0.0; n];
    for j in 0..n {
        for k in pattern.column_slots(j).skip(1) {
            let v: f64 = rng.random_range(-1.0..1.0);
            values[k] = v;
            row_sum[pattern.row_idx()[k]] += v.abs();
            row_sum[j] += v.abs();
        }
    }
    let scale: Vec<f64> = (0..n)
        .map(|_| 10f64.powf(rng.random_range(-3.0..3.0)))
        .collect();
    for j in 0..n {
        values[pattern.diagonal_slot(j)] = dominance * row_sum[j] + 1e-3;
        for k in pattern.column_slots(j) {
            values[k] *= scale[pattern.row_idx()[k]] * scale[j];
        }
    }
    values
}

fn to_dense(pattern: &SparsePattern, values: &[f64]) -> DMatrix<f64> {
    let n = pattern.dim();
    let mut m = DMatrix::zeros(n, n);
    for j in 0..n {
        for k in pattern.column_slots(j) {
            let i = pattern.row_idx()[k];
            m[(i, j)] = values[k];
            m[(j, i)] = values[k];
        }
    }
    m
}

fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    let diff = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt();
    diff / b.iter().map(|y| y * y).sum::<f64>().sqrt()
}

/// Solve and selected inverse of `solver` agree with nalgebra's dense Cholesky to 1e-9.
#[track_caller]
fn check_against_nalgebra(
    solver: &mut SpdSolver,
    pattern: &SparsePattern,
    values: &[f64],
    rng: &mut StdRng,
) {
    let n = pattern.dim();
    let dense = to_dense(pattern, values);
    let cholesky = dense.clone().cholesky().expect("test matrix is SPD");
    let reference_inverse = cholesky.inverse();

    solver.factor(values).unwrap();
    let b: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut x = b.clone();
    solver.solve_in_place(&mut x).unwrap();
    let x_ref = cholesky.solve(&DVector::from_vec(b.clone()));
    let err = relative_error(&x, x_ref.as_slice());
    assert!(err < 1e-9, "solve: relative error {err:e}");

    // Two right-hand sides at once give the same columns.
    let mut two = [b.clone(), b.iter().map(|v| -2.0 * v).collect()].concat();
    solver.solve_many_in_place(&mut two, 2).unwrap();
    assert!(relative_error(&two[..n], x_ref.as_slice()) < 1e-9);
    assert!(relative_error(&two[n..], (x_ref * -2.0).as_slice()) < 1e-9);

    let mut inverse = vec![0.0; pattern.nnz()];
    solver.inverse_on_pattern(&mut inverse).unwrap();
    for j in 0..n {
        for k in pattern.column_slots(j) {
            let i = pattern.row_idx()[k];
            let (got, want) = (inverse[k], reference_inverse[(i, j)]);
            // Relative to the entry's natural size √(Q_ii·Q_jj).
            let size = (reference_inverse[(i, i)] * reference_inverse[(j, j)]).sqrt();
            assert!(
                (got - want).abs() <= 1e-9 * size,
                "inverse ({i}, {j}): {got:e} vs {want:e}"
            );
        }
    }
}

fn options(kind: SolverKind) -> SolverOptions {
    SolverOptions {
        kind: Some(kind),
        ..SolverOptions::default()
    }
}

#[test]
fn both_backends_match_nalgebra_over_reused_pattern() {
    let blocks = strip_blocks(3, 8, 9);
    let pattern = blocks.pattern();
    assert_eq!(pattern.dim(), 3 * 8 * 6 + 9);
    let mut rng = StdRng::seed_from_u64(7);
    for kind in [SolverKind::Dense, SolverKind::Sparse] {
        let mut solver = SpdSolver::new(pattern, options(kind)).unwrap();
        assert_eq!(solver.kind(), kind);
        // The same analysed pattern refactored with several value sets, one of them badly
        // conditioned (dominance just above 1).
        for dominance in [1.5, 1.01, 3.0, 1.0001] {
            let values = random_spd(pattern, &mut rng, dominance);
            check_against_nalgebra(&mut solver, pattern, &values, &mut rng);
        }
    }
}

#[test]
fn sparse_backend_on_ten_strips_matches_nalgebra() {
    // n = 10·12·6 + 20 = 740: sparse by default, still quick for nalgebra.
    let blocks = strip_blocks(10, 12, 20);
    let mut solver = SpdSolver::new(blocks.pattern(), SolverOptions::default()).unwrap();
    assert_eq!(solver.kind(), SolverKind::Sparse);
    let mut rng = StdRng::seed_from_u64(11);
    let values = random_spd(blocks.pattern(), &mut rng, 1.001);
    check_against_nalgebra(&mut solver, blocks.pattern(), &values, &mut rng);
}

#[test]
fn inverse_columns_and_dense_inverse_match_nalgebra() {
    let blocks = strip_blocks(2, 5, 4);
    let pattern = blocks.pattern();
    let n = pattern.dim();
    let mut rng = StdRng::seed_from_u64(3);
    let values = random_spd(pattern, &mut rng, 1.2);
    let reference = to_dense(pattern, &values).cholesky().unwrap().inverse();
    for kind in [SolverKind::Dense, SolverKind::Sparse] {
        let mut solver = SpdSolver::new(pattern, options(kind)).unwrap();
        solver.factor(&values).unwrap();
        let full = solver.dense_inverse().unwrap();
        assert!(relative_error(&full, reference.as_slice()) < 1e-9);
        let globals: Vec<usize> = blocks.block_range(blocks.block_count() - 1).collect();
        let columns = solver.inverse_columns(&globals).unwrap();
        for (c, &j) in globals.iter().enumerate() {
            assert!(
                relative_error(&columns[c * n..(c + 1) * n], reference.column(j).as_slice()) < 1e-9
            );
        }
    }
}

/// S = Bᵀ·B from a random B whose column `dependent` equals `weight` times column `source`:
/// exactly singular with null vector e_dependent − weight·e_source.
fn rank_deficient(
    pattern: &SparsePattern,
    rng: &mut StdRng,
    pairs: &[(usize, usize, f64)],
) -> Vec<f64> {
    let n = pattern.dim();
    let mut b = DMatrix::<f64>::from_fn(2 * n, n, |_, _| rng.random_range(-1.0..1.0));
    for &(dependent, source, weight) in pairs {
        let column = b.column(source) * weight;
        b.set_column(dependent, &column);
    }
    let s = b.transpose() * b;
    let mut values = vec![0.0; pattern.nnz()];
    for j in 0..n {
        for k in pattern.column_slots(j) {
            values[k] = s[(pattern.row_idx()[k], j)];
        }
    }
    values
}

#[test]
fn exact_rank_defect_names_a_column_of_the_null_vector() {
    // Dense pattern so that Bᵀ·B fits it exactly.
    let n = 40;
    let pattern =
        SparsePattern::from_entries(n, (0..n).flat_map(|j| (j..n).map(move |i| (i, j)))).unwrap();
    let mut rng = StdRng::seed_from_u64(5);
    for kind in [SolverKind::Dense, SolverKind::Sparse] {
        let mut solver = SpdSolver::new(&pattern, options(kind)).unwrap();
        // One defect: column 31 duplicates (scaled) column 4.
        let values = rank_deficient(&pattern, &mut rng, &[(31, 4, -2.5)]);
        match solver.factor(&values) {
            Err(LinearSolverError::NotPositiveDefinite {
                column, columns, ..
            }) => {
                assert_eq!(columns.len(), 1, "{kind:?}: {columns:?}");
                assert!(column == 31 || column == 4, "{kind:?}: {column}");
                if kind == SolverKind::Dense {
                    // Natural order: the later of the pair is the one left without pivot.
                    assert_eq!(column, 31);
                }
            }
            other => panic!("{kind:?}: expected a rank defect, got {other:?}"),
        }
        assert_eq!(
            solver.solve_in_place(&mut vec![0.0; n]),
            Err(LinearSolverError::NotFactored)
        );

        // Two independent defects are both reported, one column from each pair.
        let values = rank_deficient(&pattern, &mut rng, &[(10, 2, 1.0), (38, 20, 0.5)]);
        match solver.factor(&values) {
            Err(LinearSolverError::NotPositiveDefinite { columns, .. }) => {
                assert_eq!(columns.len(), 2, "{kind:?}: {columns:?}");
                assert!(columns[0] == 2 || columns[0] == 10, "{columns:?}");
                assert!(columns[1] == 20 || columns[1] == 38, "{columns:?}");
            }
            other => panic!("{kind:?}: expected two rank defects, got {other:?}"),
        }

        // A well-posed matrix on the same solver factors again afterwards.
        let values = rank_deficient(&pattern, &mut rng, &[]);
        solver.factor(&values).unwrap();
    }
}

#[test]
fn global_parameter_undetermined_in_the_strip_pattern() {
    // A global parameter (last block) whose column is a combination of exposure 5's columns,
    // like a boresight angle that only one exposure could see: rank defect, sparse path.
    let blocks = strip_blocks(3, 10, 6);
    let pattern = blocks.pattern();
    let n = pattern.dim();
    let mut rng = StdRng::seed_from_u64(9);
    let mut values = random_spd(pattern, &mut rng, 1.3);
    let mut dense = to_dense(pattern, &values);
    let g = blocks.block_range(blocks.block_count() - 1).start + 2;
    // Row/column g := column 30 + 0.5·column 31 (both in exposure 5, coupled to g): this is a
    // congruence with a singular transformation, keeping S positive semidefinite.
    let t = {
        let mut t = DMatrix::<f64>::identity(n, n);
        t[(g, g)] = 0.0;
        t[(30, g)] = 1.0;
        t[(31, g)] = 0.5;
        t
    };
    dense = t.transpose() * dense * t;
    for j in 0..n {
        for k in pattern.column_slots(j) {
            values[k] = dense[(pattern.row_idx()[k], j)];
        }
    }
    for kind in [SolverKind::Dense, SolverKind::Sparse] {
        let mut solver = SpdSolver::new(pattern, options(kind)).unwrap();
        match solver.factor(&values) {
            Err(LinearSolverError::NotPositiveDefinite { columns, .. }) => {
                assert_eq!(columns.len(), 1, "{kind:?}: {columns:?}");
                assert!([30, 31, g].contains(&columns[0]), "{kind:?}: {columns:?}");
            }
            other => panic!("{kind:?}: expected a rank defect, got {other:?}"),
        }
    }
}

#[test]
fn nearly_singular_is_detected_and_just_regular_is_not() {
    // [[1, ρ], [ρ, 1]] has relative pivot 1 − ρ²; a tiny third parameter makes it 3×3.
    let pattern = SparsePattern::from_entries(3, [(1, 0), (2, 1)]).unwrap();
    for kind in [SolverKind::Dense, SolverKind::Sparse] {
        let mut solver = SpdSolver::new(&pattern, options(kind)).unwrap();
        let values_for = |one_minus_rho2: f64| {
            let rho = (1.0 - one_minus_rho2).sqrt();
            // Slots: (0,0) (1,0) | (1,1) (2,1) | (2,2); parameter 1 scaled by 1e4.
            vec![1.0, rho * 1e4, 1e8, 0.0, 3.0]
        };
        match solver.factor(&values_for(1e-14)) {
            Err(LinearSolverError::NotPositiveDefinite {
                column, columns, ..
            }) => {
                assert_eq!(columns.len(), 1);
                assert!(column <= 1, "{kind:?}: {column}");
            }
            other => panic!("{kind:?}: expected near-singularity, got {other:?}"),
        }
        solver.factor(&values_for(1e-9)).unwrap();
        let mut x = vec![1.0, 0.0, 0.0];
        solver.solve_in_place(&mut x).unwrap();
        assert!(x.iter().all(|v| v.is_finite()));
        // x₀ = 1/(1 − ρ²) for this right-hand side.
        assert!((x[0] * 1e-9 - 1.0).abs() < 1e-5, "{x:?}");
    }
}

#[test]
fn unobserved_and_non_finite_parameters_are_named() {
    let pattern = SparsePattern::from_entries(3, [(1, 0), (2, 0)]).unwrap();
    for kind in [SolverKind::Dense, SolverKind::Sparse] {
        let mut solver = SpdSolver::new(&pattern, options(kind)).unwrap();
        // Slots: (0,0) (1,0) (2,0) | (1,1) | (2,2).
        match solver.factor(&[2.0, 0.0, 0.1, 0.0, 1.0]) {
            Err(LinearSolverError::NotPositiveDefinite {
                column, columns, ..
            }) => {
                assert_eq!((column, columns), (1, vec![1]));
            }
            other => panic!("{kind:?}: {other:?}"),
        }
        assert_eq!(
            solver.factor(&[2.0, 0.0, f64::NAN, 1.0, 1.0]),
            Err(LinearSolverError::NonFinite { column: 0 })
        );
        // Indefinite: [[1, 2], [2, 1]] block.
        match solver.factor(&[1.0, 2.0, 0.0, 1.0, 1.0]) {
            Err(LinearSolverError::NotPositiveDefinite { column, .. }) => assert!(column <= 1),
            other => panic!("{kind:?}: {other:?}"),
        }
    }
}

#[test]
fn block_pattern_addresses_every_entry_of_every_block() {
    let blocks = BlockPattern::new(&[2, 3, 1], [(0, 1), (2, 0), (1, 0)]).unwrap();
    let pattern = blocks.pattern();
    assert_eq!(pattern.dim(), 6);
    // Lower entries: diag blocks 3 + 6 + 1, (1,0) 6, (2,0) 2; (2,1) absent.
    assert_eq!(pattern.nnz(), 18);
    assert!(blocks.pair(2, 1).is_none() && blocks.pair(0, 1).is_none());
    assert_eq!(
        blocks.add_block_at(&mut [0.0; 18], 2, 1, &[0.0; 3]),
        Err(LinearSolverError::BlockNotInPattern { bi: 2, bj: 1 })
    );

    // Add a full symmetric matrix block by block (the off-diagonal ones in both orientations)
    // and compare slot by slot.
    let full = DMatrix::<f64>::from_fn(6, 6, |i, j| {
        if (i >= 5) != (j >= 5) && i.min(j) >= 2 {
            0.0
        } else {
            (1 + i * 10 + j + j * 10 + i) as f64
        }
    });
    let mut values = vec![0.0; pattern.nnz()];
    for bj in 0..3 {
        for bi in 0..3 {
            let (ri, rj) = (blocks.block_range(bi), blocks.block_range(bj));
            let block = full
                .view((ri.start, rj.start), (ri.len(), rj.len()))
                .clone_owned();
            if bi == bj {
                blocks.add_block(&mut values, blocks.pair(bi, bj).unwrap(), block.as_slice());
            } else if bi == 1 && bj == 0 {
                // (1,0) added as its transpose through (0,1).
                let upper = full
                    .view((rj.start, ri.start), (rj.len(), ri.len()))
                    .clone_owned();
                blocks
                    .add_block_at(&mut values, 0, 1, upper.as_slice())
                    .unwrap();
            } else if bi > bj && blocks.pair(bi, bj).is_some() {
                blocks
                    .add_block_at(&mut values, bi, bj, block.as_slice())
                    .unwrap();
            }
        }
    }
    for j in 0..6 {
        for k in pattern.column_slots(j) {
            let i = pattern.row_idx()[k];
            assert_eq!(values[k], full[(i, j)], "({i}, {j})");
            assert_eq!(pattern.slot(i, j), Some(k));
            assert_eq!(pattern.slot(j, i), Some(k));
        }
    }
    let id = blocks.pair(1, 1).unwrap();
    let mut out = vec![0.0; 9];
    blocks.read_block(&values, id, &mut out);
    assert_eq!(out, full.view((2, 2), (3, 3)).clone_owned().as_slice());
    let id = blocks.pair(2, 0).unwrap();
    let mut out = vec![0.0; 2];
    blocks.read_block(&values, id, &mut out);
    assert_eq!(out, [full[(5, 0)], full[(5, 1)]]);
}

#[test]
fn mismatched_lengths_are_errors_not_panics() {
    let pattern = SparsePattern::from_entries(2, [(0, 1)]).unwrap();
    let mut solver = SpdSolver::new(&pattern, SolverOptions::default()).unwrap();
    assert!(matches!(
        solver.factor(&[1.0]),
        Err(LinearSolverError::DimensionMismatch { .. })
    ));
    solver.factor(&[2.0, 0.5, 2.0]).unwrap();
    assert!(matches!(
        solver.solve_in_place(&mut [1.0]),
        Err(LinearSolverError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        solver.inverse_on_pattern(&mut [0.0; 2]),
        Err(LinearSolverError::DimensionMismatch { .. })
    ));
    assert!(SparsePattern::from_entries(2, [(2, 0)]).is_err());
}

#[test]
fn solver_and_pattern_can_move_to_a_worker_thread() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<SpdSolver>();
    assert_send_sync::<BlockPattern>();
    assert_send_sync::<LinearSolverError>();
}
