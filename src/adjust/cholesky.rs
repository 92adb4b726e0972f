//! Dense Cholesky factorisation of a Jacobi-scaled symmetric matrix that names the first
//! column whose pivot vanishes — how a rank deficiency is traced to a parameter.

use nalgebra::{DMatrix, DVector};

/// Relative pivot below which a column counts as linearly dependent on the earlier ones
/// (the matrix is scaled to unit diagonal first, so pivots are in [0, 1]).
pub const PIVOT_TOLERANCE: f64 = 1e-11;

/// L·Lᵀ of D·A·D with D = diag(1/√a_ii); L stored row-major so that the inner products of
/// the factorisation and the substitutions run over contiguous memory.
#[derive(Debug, Clone)]
pub struct DenseCholesky {
    n: usize,
    l: Vec<f64>,
    scale: Vec<f64>,
}

/// Inner product with four independent accumulators, so the compiler can vectorise it.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0; 4];
    let chunks = n / 4;
    for c in 0..chunks {
        for k in 0..4 {
            acc[k] += a[4 * c + k] * b[4 * c + k];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for k in 4 * chunks..n {
        s += a[k] * b[k];
    }
    s
}

impl DenseCholesky {
    /// Factors `a` (full symmetric). `Err(column)` names the first dependent column.
    pub fn factor(a: &DMatrix<f64>) -> Result<Self, usize> {
        let n = a.nrows();
        let mut scale = vec![0.0; n];
        for i in 0..n {
            let d = a[(i, i)];
            if !(d.is_finite() && d > 0.0) {
                return Err(i);
            }
            scale[i] = 1.0 / d.sqrt();
        }
        let mut l = vec![0.0; n * n];
        for j in 0..n {
            // Row j of the scaled lower triangle (A is symmetric: read column j).
            for k in 0..=j {
                l[j * n + k] = a[(k, j)] * scale[j] * scale[k];
            }
        }
        for i in 0..n {
            for j in 0..i {
                let (ri, rj) = (i * n, j * n);
                let s = l[ri + j] - dot(&l[ri..ri + j], &l[rj..rj + j]);
                l[ri + j] = s / l[rj + j];
            }
            let ri = i * n;
            let d = l[ri + i] - dot(&l[ri..ri + i], &l[ri..ri + i]);
            if !(d.is_finite() && d > PIVOT_TOLERANCE) {
                return Err(i);
            }
            l[ri + i] = d.sqrt();
        }
        Ok(Self { n, l, scale })
    }

    pub fn dimension(&self) -> usize {
        self.n
    }

    /// Solves A x = b.
    pub fn solve(&self, b: &DVector<f64>) -> DVector<f64> {
        let n = self.n;
        let mut y: Vec<f64> = (0..n).map(|i| b[i] * self.scale[i]).collect();
        for i in 0..n {
            let s = y[i] - dot(&self.l[i * n..i * n + i], &y[..i]);
            y[i] = s / self.l[i * n + i];
        }
        for i in (0..n).rev() {
            let yi = y[i] / self.l[i * n + i];
            y[i] = yi;
            for k in 0..i {
                y[k] -= self.l[i * n + k] * yi;
            }
        }
        DVector::from_fn(n, |i, _| y[i] * self.scale[i])
    }

    /// A⁻¹ (dense): A = D⁻¹ L Lᵀ D⁻¹, so A⁻¹ = D L⁻ᵀ L⁻¹ D.
    pub fn inverse(&self) -> DMatrix<f64> {
        let n = self.n;
        // M = L⁻¹, lower triangular, row-major.
        let mut m = vec![0.0; n * n];
        for i in 0..n {
            m[i * n + i] = 1.0 / self.l[i * n + i];
            for c in 0..i {
                let mut s = 0.0;
                for k in c..i {
                    s += self.l[i * n + k] * m[k * n + c];
                }
                m[i * n + c] = -s / self.l[i * n + i];
            }
        }
        // (Mᵀ M)_{ab} = Σ_{k ≥ max(a,b)} M[k][a] M[k][b].
        let mut inv = DMatrix::zeros(n, n);
        for k in 0..n {
            let row = &m[k * n..k * n + k + 1];
            for a in 0..=k {
                let ma = row[a] * self.scale[a];
                if ma == 0.0 {
                    continue;
                }
                for b in 0..=a {
                    inv[(a, b)] += ma * row[b];
                }
            }
        }
        for a in 0..n {
            for b in 0..=a {
                let v = inv[(a, b)] * self.scale[b];
                inv[(a, b)] = v;
                inv[(b, a)] = v;
            }
        }
        inv
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spd(n: usize) -> DMatrix<f64> {
        let m = DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 - 5.0 + if i == j { 10.0 } else { 0.0 });
        &m * m.transpose() + DMatrix::identity(n, n)
    }

    #[test]
    fn solve_and_inverse_match_nalgebra() {
        let a = spd(9);
        let f = DenseCholesky::factor(&a).unwrap();
        let b = DVector::from_fn(9, |i, _| i as f64 - 3.0);
        let x = f.solve(&b);
        assert!((&a * &x - &b).norm() < 1e-9);
        let inv = f.inverse();
        assert!((&a * &inv - DMatrix::identity(9, 9)).norm() < 1e-9);
    }

    #[test]
    fn dependent_column_is_named() {
        let mut a = spd(5);
        // Make column/row 3 a copy of column/row 1 (rank deficient at 3).
        let c1 = a.column(1).into_owned();
        a.set_column(3, &c1);
        let r1 = a.row(1).into_owned();
        a.set_row(3, &r1);
        a[(3, 3)] = a[(1, 1)];
        assert_eq!(DenseCholesky::factor(&a).unwrap_err(), 3);
    }
}
