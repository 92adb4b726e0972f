//! Dense Cholesky factorisation of a Jacobi-scaled symmetric matrix that names the first
//! column whose pivot vanishes — how a rank deficiency is traced to a parameter.

use nalgebra::{DMatrix, DVector};

/// Relative pivot below which a column counts as linearly dependent on the earlier ones
/// (the matrix is scaled to unit diagonal first, so pivots are in [0, 1]).
pub const PIVOT_TOLERANCE: f64 = 1e-11;

/// L·Lᵀ of D·A·D with D = diag(1/√a_ii).
#[derive(Debug, Clone)]
pub struct DenseCholesky {
    l: DMatrix<f64>,
    scale: DVector<f64>,
}

impl DenseCholesky {
    /// Factors `a` (full symmetric). `Err(column)` names the first dependent column.
    pub fn factor(a: &DMatrix<f64>) -> Result<Self, usize> {
        let n = a.nrows();
        let mut scale = DVector::zeros(n);
        for i in 0..n {
            let d = a[(i, i)];
            if !(d.is_finite() && d > 0.0) {
                return Err(i);
            }
            scale[i] = 1.0 / d.sqrt();
        }
        let mut l = DMatrix::zeros(n, n);
        for j in 0..n {
            for i in j..n {
                l[(i, j)] = a[(i, j)] * scale[i] * scale[j];
            }
        }
        for j in 0..n {
            let mut d = l[(j, j)];
            for k in 0..j {
                d -= l[(j, k)] * l[(j, k)];
            }
            if !(d.is_finite() && d > PIVOT_TOLERANCE) {
                return Err(j);
            }
            let d = d.sqrt();
            l[(j, j)] = d;
            for i in j + 1..n {
                let mut s = l[(i, j)];
                for k in 0..j {
                    s -= l[(i, k)] * l[(j, k)];
                }
                l[(i, j)] = s / d;
            }
        }
        Ok(Self { l, scale })
    }

    pub fn dimension(&self) -> usize {
        self.scale.len()
    }

    /// Solves A x = b.
    pub fn solve(&self, b: &DVector<f64>) -> DVector<f64> {
        let n = self.dimension();
        let mut y = b.component_mul(&self.scale);
        for i in 0..n {
            let mut s = y[i];
            for k in 0..i {
                s -= self.l[(i, k)] * y[k];
            }
            y[i] = s / self.l[(i, i)];
        }
        for i in (0..n).rev() {
            let mut s = y[i];
            for k in i + 1..n {
                s -= self.l[(k, i)] * y[k];
            }
            y[i] = s / self.l[(i, i)];
        }
        y.component_mul(&self.scale)
    }

    /// A⁻¹ (dense).
    pub fn inverse(&self) -> DMatrix<f64> {
        let n = self.dimension();
        // (D L Lᵀ D)⁻¹... A = D⁻¹ L Lᵀ D⁻¹, so A⁻¹ = D L⁻ᵀ L⁻¹ D.
        let mut linv = DMatrix::<f64>::identity(n, n);
        for c in 0..n {
            for i in c..n {
                let mut s = if i == c { 1.0 } else { 0.0 };
                for k in c..i {
                    s -= self.l[(i, k)] * linv[(k, c)];
                }
                linv[(i, c)] = s / self.l[(i, i)];
            }
        }
        let mut inv = linv.transpose() * &linv;
        for i in 0..n {
            for j in 0..n {
                inv[(i, j)] *= self.scale[i] * self.scale[j];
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
