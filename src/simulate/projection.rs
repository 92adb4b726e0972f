//! The simulator's own imaging geometry (conventions.md, "Rotations", "Collinearity",
//! "Self-calibration"), written independently of `crate::adjust` so that the simulator is a
//! cross-check of the engine rather than a copy of it.

use nalgebra::{Matrix3, Vector3};

/// `R(ω, φ, κ) = Rx(ω) · Ry(φ) · Rz(κ)` (radians): maps frame vectors into the object frame L.
pub fn rotation(angles_rad: [f64; 3]) -> Matrix3<f64> {
    let [omega, phi, kappa] = angles_rad;
    let (so, co) = omega.sin_cos();
    let (sp, cp) = phi.sin_cos();
    let (sk, ck) = kappa.sin_cos();
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, co, -so, 0.0, so, co);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rz = Matrix3::new(ck, -sk, 0.0, sk, ck, 0.0, 0.0, 0.0, 1.0);
    rx * ry * rz
}

/// The angles (ω, φ, κ) of `R = Rx·Ry·Rz`, with κ taken within π of `kappa_near` so that a
/// heading near ±π does not jump by 2π between exposures.
///
/// From the product: r₀₂ = sin φ, r₁₂ = −sin ω cos φ, r₂₂ = cos ω cos φ,
/// r₀₀ = cos φ cos κ, r₀₁ = −cos φ sin κ.
pub fn angles(r: &Matrix3<f64>, kappa_near: f64) -> [f64; 3] {
    let phi = r[(0, 2)].clamp(-1.0, 1.0).asin();
    let omega = (-r[(1, 2)]).atan2(r[(2, 2)]);
    let mut kappa = (-r[(0, 1)]).atan2(r[(0, 0)]);
    let tau = std::f64::consts::TAU;
    kappa += tau * ((kappa_near - kappa) / tau).round();
    [omega, phi, kappa]
}

/// Nominal interior orientation and the planted Ebner (1976) deformation.
#[derive(Debug, Clone, PartialEq)]
pub struct InteriorOrientation {
    pub focal_length_mm: f64,
    pub principal_point_mm: [f64; 2],
    pub format_mm: [f64; 2],
    /// Ebner grid spacing b (mm).
    pub ebner_b_mm: f64,
    /// Ebner b1…b12; all zero for an undistorted camera.
    pub ebner: [f64; 12],
}

impl InteriorOrientation {
    /// Ebner's (Δx, Δy) in mm at image coordinates reduced to the principal point (conventions.md):
    /// q(s) = s² − 2b²/3,
    /// Δx =  b1x̄ + b2ȳ − b3(2x̄² − 4b²/3) + b4x̄ȳ + b5q(ȳ) + b7x̄q(ȳ) + b9ȳq(x̄) + b11q(x̄)q(ȳ),
    /// Δy = −b1ȳ + b2x̄ + b3x̄ȳ − b4(2ȳ² − 4b²/3) + b6q(x̄) + b8ȳq(x̄) + b10x̄q(ȳ) + b12q(x̄)q(ȳ).
    pub fn deformation(&self, xbar: f64, ybar: f64) -> [f64; 2] {
        let p = &self.ebner;
        let b2 = self.ebner_b_mm * self.ebner_b_mm;
        let qx = xbar * xbar - 2.0 * b2 / 3.0;
        let qy = ybar * ybar - 2.0 * b2 / 3.0;
        let dx = p[0] * xbar + p[1] * ybar - p[2] * (2.0 * xbar * xbar - 4.0 * b2 / 3.0)
            + p[3] * xbar * ybar
            + p[4] * qy
            + p[6] * xbar * qy
            + p[8] * ybar * qx
            + p[10] * qx * qy;
        let dy = -p[0] * ybar + p[1] * xbar + p[2] * xbar * ybar
            - p[3] * (2.0 * ybar * ybar - 4.0 * b2 / 3.0)
            + p[5] * qx
            + p[7] * ybar * qx
            + p[9] * xbar * qy
            + p[11] * qx * qy;
        [dx, dy]
    }

    /// Largest |(Δx, Δy)| in µm on an 11 × 11 grid spanning the whole format.
    pub fn deformation_max_um(&self) -> f64 {
        let mut max: f64 = 0.0;
        for i in 0..=10 {
            for j in 0..=10 {
                let x = self.format_mm[0] * (j as f64 / 10.0 - 0.5);
                let y = self.format_mm[1] * (i as f64 / 10.0 - 0.5);
                let [dx, dy] = self.deformation(x, y);
                max = max.max(dx.hypot(dy) * 1000.0);
            }
        }
        max
    }

    /// Whether (x, y) lies inside the format, `margin_mm` away from its edges.
    pub fn inside(&self, xy: [f64; 2], margin_mm: f64) -> bool {
        let hx = 0.5 * self.format_mm[0] - margin_mm;
        let hy = 0.5 * self.format_mm[1] - margin_mm;
        (xy[0] - self.principal_point_mm[0]).abs() <= hx
            && (xy[1] - self.principal_point_mm[1]).abs() <= hy
    }
}

/// Noiseless measured image coordinates (mm) of `point` seen from a camera at `centre` with
/// camera rotation `r_camera` (= R_B^L · ΔR_P^B), or `None` behind the camera.
///
/// Collinearity `x = x0 − c·u/w + Δx`, `(u, v, w) = Rᵀ(X − X0)`, where Δx is evaluated at the
/// *measured* coordinate: x_meas = x_ideal + Δx(x_meas − x0) is solved by fixed-point iteration
/// (a contraction: ∂Δx/∂x̄ is of order 10⁻⁴).
pub fn project(
    io: &InteriorOrientation,
    centre: &Vector3<f64>,
    r_camera: &Matrix3<f64>,
    point: &Vector3<f64>,
) -> Option<[f64; 2]> {
    let uvw = r_camera.transpose() * (point - centre);
    if uvw.z >= 0.0 {
        return None;
    }
    let c = io.focal_length_mm;
    let [x0, y0] = io.principal_point_mm;
    let ideal = [x0 - c * uvw.x / uvw.z, y0 - c * uvw.y / uvw.z];
    let mut xy = ideal;
    for _ in 0..20 {
        let [dx, dy] = io.deformation(xy[0] - x0, xy[1] - y0);
        let next = [ideal[0] + dx, ideal[1] + dy];
        let change = (next[0] - xy[0]).abs().max((next[1] - xy[1]).abs());
        xy = next;
        if change < 1e-13 {
            break;
        }
    }
    Some(xy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adjust::self_calibration::{SelfCalibrationModel, parameter_names};
    use crate::flight::{SelfCalibrationChoice, SelfCalibrationSet};

    fn rmk() -> InteriorOrientation {
        InteriorOrientation {
            focal_length_mm: 305.0,
            principal_point_mm: [0.0, 0.0],
            format_mm: [230.0, 230.0],
            ebner_b_mm: 92.0,
            ebner: [0.0; 12],
        }
    }

    #[test]
    fn nadir_camera_sees_east_at_plus_x_and_north_at_plus_y() {
        let io = rmk();
        let centre = Vector3::new(1000.0, 2000.0, 1700.0);
        let r = rotation([0.0; 3]);
        let east = project(&io, &centre, &r, &Vector3::new(1100.0, 2000.0, 0.0)).unwrap();
        let north = project(&io, &centre, &r, &Vector3::new(1000.0, 2100.0, 0.0)).unwrap();
        assert!(east[0] > 0.0 && east[1].abs() < 1e-12, "{east:?}");
        assert!(north[1] > 0.0 && north[0].abs() < 1e-12, "{north:?}");
        // Scale c/H: 100 m at 1700 m below gives 305 · 100 / 1700 mm.
        assert!((east[0] - 305.0 * 100.0 / 1700.0).abs() < 1e-9);
        // Heading κ = +100 gon turns the camera's x axis to the north.
        let turned = project(
            &io,
            &centre,
            &rotation([0.0, 0.0, 0.5 * std::f64::consts::PI]),
            &Vector3::new(1000.0, 2100.0, 0.0),
        )
        .unwrap();
        assert!(turned[0] > 17.0 && turned[1].abs() < 1e-9, "{turned:?}");
    }

    #[test]
    fn rotation_matches_the_conventions_and_angles_invert_it() {
        // A positive ω turns the y axis towards +Z (Rx's second column is (0, cos ω, sin ω)).
        let r = rotation([0.1, 0.0, 0.0]);
        assert!((r[(2, 1)] - 0.1f64.sin()).abs() < 1e-15);
        // A positive φ turns the x axis towards −Z (Ry's first column is (cos φ, 0, −sin φ)).
        let r = rotation([0.0, 0.1, 0.0]);
        assert!((r[(2, 0)] + 0.1f64.sin()).abs() < 1e-15);
        for a in [[0.01, -0.02, 3.1], [-0.3, 0.2, -3.1], [0.005, 0.001, 1.2]] {
            let back = angles(&rotation(a), a[2]);
            for k in 0..3 {
                assert!((back[k] - a[k]).abs() < 1e-12, "{a:?} → {back:?}");
            }
        }
        assert!(
            (angles(&rotation([0.0, 0.0, -3.1]), 3.1)[2] - (std::f64::consts::TAU - 3.1)).abs()
                < 1e-12
        );
    }

    #[test]
    fn ebner_agrees_with_the_engines_basis() {
        let mut io = rmk();
        for (k, p) in io.ebner.iter_mut().enumerate() {
            *p = 1e-7 * (k as f64 + 1.0) * if k % 2 == 0 { 1.0 } else { -1.0 };
        }
        let names = parameter_names(SelfCalibrationSet::Ebner12)
            .iter()
            .map(|s| s.to_string())
            .collect();
        let model = SelfCalibrationModel::new(
            &[SelfCalibrationChoice {
                set: SelfCalibrationSet::Ebner12,
                parameters: names,
            }],
            305.0,
            92.0,
        );
        for (x, y) in [(10.0, -20.0), (-100.0, 110.0), (92.0, 0.0)] {
            let (ex, ey) = model.correction(x, y, &io.ebner);
            let [dx, dy] = io.deformation(x, y);
            assert!((ex - dx).abs() <= 1e-12 * dx.abs().max(1e-3), "{ex} {dx}");
            assert!((ey - dy).abs() <= 1e-12 * dy.abs().max(1e-3), "{ey} {dy}");
        }
    }

    #[test]
    fn deformation_is_evaluated_at_the_measured_coordinate() {
        let mut io = rmk();
        io.ebner[6] = 1.15e-8; // b7: Δx = b7 · x̄ · q(ȳ), about 10 µm at the corners.
        let centre = Vector3::new(0.0, 0.0, 1677.5);
        let r = rotation([0.002, -0.001, 0.3]);
        let point = Vector3::new(250.0, 260.0, 3.0);
        let xy = project(&io, &centre, &r, &point).unwrap();
        let uvw = r.transpose() * (point - centre);
        let ideal = [-305.0 * uvw.x / uvw.z, -305.0 * uvw.y / uvw.z];
        let [dx, dy] = io.deformation(xy[0], xy[1]);
        assert!((xy[0] - ideal[0] - dx).abs() < 1e-12 && (xy[1] - ideal[1] - dy).abs() < 1e-12);
        // And not at the ideal one: the difference is visible at this precision.
        let [dxi, _] = io.deformation(ideal[0], ideal[1]);
        assert!((dxi - dx).abs() > 1e-10);
        assert!(project(&io, &centre, &r, &Vector3::new(0.0, 0.0, 2000.0)).is_none());
    }
}
