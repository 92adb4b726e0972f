//! Reduced camera system solver: factor + solve on realistic block patterns.
//!
//! `cargo bench --bench linear_solver` (sample size 10, a few seconds per case).
//! Pattern: `strips × per_strip` exposures (6 unknowns each), each coupled with its ±3
//! neighbours in the strip and 5 exposures in each adjacent strip, plus g global parameters
//! coupled with everything.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use dgcal::adjust::linear_solver::{
    BlockPattern, SolverKind, SolverOptions, SparsePattern, SpdSolver,
};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

fn strip_blocks(strips: usize, per_strip: usize, globals: usize) -> BlockPattern {
    let index = |s: usize, k: usize| s * per_strip + k;
    let global = strips * per_strip;
    let mut pairs = Vec::new();
    for s in 0..strips {
        for k in 0..per_strip {
            let me = index(s, k);
            pairs.push((global, me));
            for d in 1..=3 {
                if k + d < per_strip {
                    pairs.push((index(s, k + d), me));
                }
            }
            if s + 1 < strips {
                for k2 in k.saturating_sub(2)..(k + 3).min(per_strip) {
                    pairs.push((index(s + 1, k2), me));
                }
            }
        }
    }
    let mut sizes = vec![6; global];
    sizes.push(globals);
    BlockPattern::new(&sizes, pairs).expect("valid block pattern")
}

/// Diagonally dominant random SPD values on the pattern.
fn random_spd(pattern: &SparsePattern, seed: u64) -> Vec<f64> {
    let mut rng = StdRng::seed_from_u64(seed);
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
    for j in 0..n {
        values[pattern.diagonal_slot(j)] = 1.01 * row_sum[j] + 1e-3;
    }
    values
}

fn bench_case(c: &mut Criterion, name: &str, blocks: &BlockPattern, kinds: &[SolverKind]) {
    let pattern = blocks.pattern();
    let values = random_spd(pattern, 1);
    let rhs: Vec<f64> = (0..pattern.dim()).map(|i| (i as f64).sin()).collect();
    let mut group = c.benchmark_group(name);
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    for &kind in kinds {
        let options = SolverOptions {
            kind: Some(kind),
            ..SolverOptions::default()
        };
        let label = format!("{kind:?}");
        group.bench_function(BenchmarkId::new("analyse", &label), |b| {
            b.iter(|| SpdSolver::new(black_box(pattern), options).expect("analysis"))
        });
        let mut solver = SpdSolver::new(pattern, options).expect("analysis");
        group.bench_function(BenchmarkId::new("factor", &label), |b| {
            b.iter(|| solver.factor(black_box(&values)).expect("SPD"))
        });
        group.bench_function(BenchmarkId::new("factor_solve", &label), |b| {
            b.iter(|| {
                solver.factor(black_box(&values)).expect("SPD");
                let mut x = rhs.clone();
                solver.solve_in_place(&mut x).expect("factored");
                x
            })
        });
        let mut inverse = vec![0.0; pattern.nnz()];
        group.bench_function(BenchmarkId::new("inverse_on_pattern", &label), |b| {
            b.iter(|| {
                solver
                    .inverse_on_pattern(black_box(&mut inverse))
                    .expect("factored")
            })
        });
    }
    group.finish();
}

fn reduced_system(c: &mut Criterion) {
    // 1000 images in 10 strips, g = 20: n = 6020.
    bench_case(
        c,
        "n6020_10x100_strips",
        &strip_blocks(10, 100, 20),
        &[SolverKind::Sparse],
    );
    // 14 images (2 strips × 7), g = 16: n = 100.
    bench_case(
        c,
        "n100_2x7_strips",
        &strip_blocks(2, 7, 16),
        &[SolverKind::Dense, SolverKind::Sparse],
    );
    // Crossover between the backends.
    for per_strip in [10, 17, 25, 34] {
        let blocks = strip_blocks(2, per_strip, 20);
        let name = format!("n{}_2x{per_strip}_strips", blocks.pattern().dim());
        bench_case(c, &name, &blocks, &[SolverKind::Dense, SolverKind::Sparse]);
    }
}

criterion_group!(benches, reduced_system);
criterion_main!(benches);
