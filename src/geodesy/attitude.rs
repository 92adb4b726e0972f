//! Attitude conventions of the geodetic frame (conventions.md, "Geodetic frames"): how the
//! observed angles of an exposure describe the body frame B in the adjustment frame L.
//!
//! - `opk_grid`: `R_B^L = C_L←ENU_i · Rz(γ_i) · R(ω, φ, κ)`
//! - `opk_local`: `R_B^L = C_L←ENU_i · R(ω, φ, κ)`
//! - `rph`: `R_B^L = C_L←ENU_i · C_ENU←NED · Rz(h) · Ry(p) · Rx(r) · M`
//!
//! with `R(ω, φ, κ) = Rx(ω) · Ry(φ) · Rz(κ)` and `C_ENU←NED = [[0,1,0],[1,0,0],[0,0,−1]]`.

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

/// How the observed angles describe the body frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AttitudeConvention {
    /// ω, φ, κ relative to the grid frame G_i at the exposure (Applanix, Metashape exports).
    OpkGrid,
    /// ω, φ, κ relative to the exposure's own east-north-up frame.
    OpkLocal,
    /// Roll, pitch, true heading of the IMU body (x forward, y right, z down) against NED.
    Rph,
}

impl AttitudeConvention {
    pub fn name(self) -> &'static str {
        match self {
            Self::OpkGrid => "opk_grid",
            Self::OpkLocal => "opk_local",
            Self::Rph => "rph",
        }
    }
}

/// The default mounting M: image x along the IMU's forward axis, camera looking down.
pub const DEFAULT_IMU_TO_CAMERA: [[f64; 3]; 3] =
    [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];

/// Rx(a): a right-handed rotation about x.
pub fn rx(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Ry(a): a right-handed rotation about y.
pub fn ry(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Rz(a): a right-handed rotation about z.
pub fn rz(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// R(ω, φ, κ) = Rx(ω) · Ry(φ) · Rz(κ) (conventions.md, "Rotations").
pub fn opk_rotation(a: [f64; 3]) -> Matrix3<f64> {
    rx(a[0]) * ry(a[1]) * rz(a[2])
}

/// (ω, φ, κ) of R = Rx(ω) · Ry(φ) · Rz(κ), φ ∈ [−π/2, π/2].
pub fn opk_angles(r: &Matrix3<f64>) -> [f64; 3] {
    let phi = r[(0, 2)].clamp(-1.0, 1.0).asin();
    let omega = (-r[(1, 2)]).atan2(r[(2, 2)]);
    let kappa = (-r[(0, 1)]).atan2(r[(0, 0)]);
    [omega, phi, kappa]
}

/// C_NED←b = Rz(h) · Ry(p) · Rx(r) of roll r, pitch p, heading h.
pub fn rph_rotation(a: [f64; 3]) -> Matrix3<f64> {
    rz(a[2]) * ry(a[1]) * rx(a[0])
}

/// (roll, pitch, heading) of C = Rz(h) · Ry(p) · Rx(r), pitch ∈ [−π/2, π/2], heading in
/// [0, 2π).
pub fn rph_angles(c: &Matrix3<f64>) -> [f64; 3] {
    let pitch = (-c[(2, 0)]).clamp(-1.0, 1.0).asin();
    let roll = c[(2, 1)].atan2(c[(2, 2)]);
    let heading = c[(1, 0)].atan2(c[(0, 0)]).rem_euclid(std::f64::consts::TAU);
    [roll, pitch, heading]
}

/// C_ENU←NED (its own inverse).
pub fn enu_from_ned() -> Matrix3<f64> {
    Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0)
}

/// Where one exposure sits: C_L←ENU_i and the grid convergence γ_i.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExposureFrame {
    pub l_from_enu: Matrix3<f64>,
    /// γ_i (rad), counter-clockwise about up from true east to grid east; 0 off a projection.
    pub gamma: f64,
}

/// R_B^L of the observed angles (radians) in `convention`.
pub fn body_to_local(
    convention: AttitudeConvention,
    imu_to_camera: &Matrix3<f64>,
    at: &ExposureFrame,
    angles: [f64; 3],
) -> Matrix3<f64> {
    match convention {
        AttitudeConvention::OpkGrid => at.l_from_enu * rz(at.gamma) * opk_rotation(angles),
        AttitudeConvention::OpkLocal => at.l_from_enu * opk_rotation(angles),
        AttitudeConvention::Rph => {
            at.l_from_enu * enu_from_ned() * rph_rotation(angles) * imu_to_camera
        }
    }
}

/// The angles (radians) in `convention` of a rotation R_B^L: the inverse of
/// [`body_to_local`].
pub fn local_to_body_angles(
    convention: AttitudeConvention,
    imu_to_camera: &Matrix3<f64>,
    at: &ExposureFrame,
    r_local: &Matrix3<f64>,
) -> [f64; 3] {
    let enu = at.l_from_enu.transpose() * r_local;
    match convention {
        AttitudeConvention::OpkGrid => opk_angles(&(rz(-at.gamma) * enu)),
        AttitudeConvention::OpkLocal => opk_angles(&enu),
        AttitudeConvention::Rph => rph_angles(&(enu_from_ned() * enu * imu_to_camera.transpose())),
    }
}

/// The observed angles as (ω, φ, κ) in L, with their covariance propagated to first order,
/// `Σ_L = J Σ Jᵀ`, J = ∂(ω, φ, κ)_L / ∂(angles) by central differences (the map is smooth and
/// its inputs carry milli-degree noise; a step of 1e-6 rad leaves a relative error of ~1e-12).
pub fn observation_in_local(
    convention: AttitudeConvention,
    imu_to_camera: &Matrix3<f64>,
    at: &ExposureFrame,
    angles: [f64; 3],
    sigma: [f64; 3],
) -> ([f64; 3], Matrix3<f64>) {
    let local = opk_angles(&body_to_local(convention, imu_to_camera, at, angles));
    let h = 1e-6;
    let mut j = Matrix3::zeros();
    for k in 0..3 {
        let mut plus = angles;
        let mut minus = angles;
        plus[k] += h;
        minus[k] -= h;
        let p = opk_angles(&body_to_local(convention, imu_to_camera, at, plus));
        let m = opk_angles(&body_to_local(convention, imu_to_camera, at, minus));
        for r in 0..3 {
            j[(r, k)] = wrap(p[r] - m[r]) / (2.0 * h);
        }
    }
    let s = Matrix3::from_diagonal(&nalgebra::Vector3::from(sigma).map(|v| v * v));
    (local, j * s * j.transpose())
}

fn wrap(d: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let mut d = d % TAU;
    if d > PI {
        d -= TAU;
    } else if d <= -PI {
        d += TAU;
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    fn level() -> ExposureFrame {
        ExposureFrame {
            l_from_enu: Matrix3::identity(),
            gamma: 0.0,
        }
    }

    #[test]
    fn level_flight_heading_north_is_kappa_100_gon() {
        let m = Matrix3::from(DEFAULT_IMU_TO_CAMERA).transpose();
        let r = body_to_local(AttitudeConvention::Rph, &m, &level(), [0.0, 0.0, 0.0]);
        let a = opk_angles(&r);
        assert!(a[0].abs() < 1e-15 && a[1].abs() < 1e-15);
        assert!((a[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-15, "{a:?}");
        // Heading east: the image x axis points east, κ = 0.
        let r = body_to_local(
            AttitudeConvention::Rph,
            &m,
            &level(),
            [0.0, 0.0, 1.0_f64.atan2(0.0)],
        );
        assert!(opk_angles(&r)[2].abs() < 1e-15);
    }

    #[test]
    fn positive_roll_lowers_the_right_wing() {
        // Roll +r about the forward axis (north) turns body y (right wing = east) downwards:
        // in ENU the east axis gains a negative up component.
        let c = enu_from_ned() * rph_rotation([0.1, 0.0, 0.0]);
        let right_wing = c * nalgebra::Vector3::new(0.0, 1.0, 0.0);
        assert!(right_wing.x > 0.99 && right_wing.z < -0.09);
        // Positive pitch raises the nose: forward (north) gains a positive up component.
        let c = enu_from_ned() * rph_rotation([0.0, 0.1, 0.0]);
        let nose = c * nalgebra::Vector3::new(1.0, 0.0, 0.0);
        assert!(nose.y > 0.99 && nose.z > 0.09);
    }

    #[test]
    fn every_convention_inverts() {
        let m = Matrix3::from(DEFAULT_IMU_TO_CAMERA).transpose();
        let at = ExposureFrame {
            l_from_enu: rx(1e-3) * ry(-2e-3) * rz(4e-4),
            gamma: -0.04,
        };
        for conv in [
            AttitudeConvention::OpkGrid,
            AttitudeConvention::OpkLocal,
            AttitudeConvention::Rph,
        ] {
            for a in [[0.01, -0.02, 1.3], [-0.03, 0.015, 4.0], [0.002, 0.001, 0.2]] {
                let r = body_to_local(conv, &m, &at, a);
                let back = local_to_body_angles(conv, &m, &at, &r);
                let again = body_to_local(conv, &m, &at, back);
                assert!((again - r).norm() < 1e-14, "{conv:?} {a:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn grid_attitude_turns_by_the_convergence() {
        // A camera level and aligned with grid east (κ_grid = 0) at γ = −2.3° faces true
        // east rotated clockwise by 2.3°: κ in ENU is −2.3°.
        let m = Matrix3::identity();
        let gamma = (-2.3_f64).to_radians();
        let at = ExposureFrame {
            l_from_enu: Matrix3::identity(),
            gamma,
        };
        let r = body_to_local(AttitudeConvention::OpkGrid, &m, &at, [0.0, 0.0, 0.0]);
        assert!((opk_angles(&r)[2] - gamma).abs() < 1e-15);
    }

    #[test]
    fn covariance_propagation_matches_a_rotation_of_roll_and_pitch() {
        // Heading north, level: roll is a rotation about north (L's y), pitch about east
        // (−x), so σ_roll lands on φ and σ_pitch on ω.
        let m = Matrix3::from(DEFAULT_IMU_TO_CAMERA).transpose();
        let (_, cov) = observation_in_local(
            AttitudeConvention::Rph,
            &m,
            &level(),
            [0.0, 0.0, 0.0],
            [1e-4, 2e-4, 3e-4],
        );
        assert!((cov[(0, 0)].sqrt() - 2e-4).abs() < 1e-12, "{cov}");
        assert!((cov[(1, 1)].sqrt() - 1e-4).abs() < 1e-12, "{cov}");
        assert!((cov[(2, 2)].sqrt() - 3e-4).abs() < 1e-12, "{cov}");
    }
}
