//! Attitude conventions of the geodetic frame (conventions.md, "Geodetic frames"): how the
//! observed angles of an exposure describe the body frame B in the adjustment frame L.
//!
//! - `opk_grid`: `R_B^L = C_L←ENU_i · Rz(γ_i) · R(ω, φ, κ)`
//! - `opk_local`: `R_B^L = C_L←ENU_i · R(ω, φ, κ)`
//! - `rph`: `R_B^L = C_L←ENU_i · C_ENU←NED · Rz(h) · Ry(p) · Rx(r) · M`
//!
//! with `R(ω, φ, κ) = Rx(ω) · Ry(φ) · Rz(κ)` and `C_ENU←NED = [[0,1,0],[1,0,0],[0,0,−1]]`.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// How the observed angles describe the body frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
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

impl AttitudeConvention {
    /// The angles are referred to grid north, so converting them needs the grid convergence γ
    /// ([`body_to_local`]); roll/pitch/heading and local ω, φ, κ do not.
    pub fn uses_grid_convergence(self) -> bool {
        self == AttitudeConvention::OpkGrid
    }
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
/// `Σ_L = J Σ Jᵀ`, J = ∂(ω, φ, κ)_L / ∂(angles) analytically: R_B^L = P · C(a) · Q
/// ([`body_to_local`]), ∂C/∂aₖ from R′(t) = [e]× R(t) of each elementary rotation, and the
/// differentials of φ = asin R₀₂, ω = atan2(−R₁₂, R₂₂), κ = atan2(−R₀₁, R₀₀).
pub fn observation_in_local(
    convention: AttitudeConvention,
    imu_to_camera: &Matrix3<f64>,
    at: &ExposureFrame,
    angles: [f64; 3],
    sigma: [f64; 3],
) -> ([f64; 3], Matrix3<f64>) {
    let r = body_to_local(convention, imu_to_camera, at, angles);
    let local = opk_angles(&r);
    let j = local_angle_jacobian(convention, imu_to_camera, at, angles, &r);
    let s = Matrix3::from_diagonal(&Vector3::from(sigma).map(|v| v * v));
    (local, j * s * j.transpose())
}

/// [u]×, the cross-product matrix of u.
fn cross(u: Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -u.z, u.y, u.z, 0.0, -u.x, -u.y, u.x, 0.0)
}

/// ∂(ω, φ, κ)_L / ∂(angles) at R_B^L = `r`.
fn local_angle_jacobian(
    convention: AttitudeConvention,
    imu_to_camera: &Matrix3<f64>,
    at: &ExposureFrame,
    a: [f64; 3],
    r: &Matrix3<f64>,
) -> Matrix3<f64> {
    // R = P · C · Q. Each ∂R/∂aₖ is [u]× R or R [v]×, because an elementary rotation
    // commutes with the cross matrix of its own axis and P [e]× Pᵀ = [P e]×:
    //   ω φ κ, C = Rx Ry Rz, Q = I: ∂ω → [P x]× R, ∂φ → [P Rx y]× R, ∂κ → R [z]×;
    //   r p h, C = Rz Ry Rx:        ∂r → R [Qᵀ x]×, ∂p → [P Rz y]× R, ∂h → [P z]× R.
    let partials = match convention {
        AttitudeConvention::OpkGrid | AttitudeConvention::OpkLocal => {
            let p = if convention == AttitudeConvention::OpkGrid {
                at.l_from_enu * rz(at.gamma)
            } else {
                at.l_from_enu
            };
            let (s, c) = a[0].sin_cos();
            [
                cross(p.column(0).into()) * r,
                cross(p * Vector3::new(0.0, c, s)) * r,
                r * cross(Vector3::z()),
            ]
        }
        AttitudeConvention::Rph => {
            let p = at.l_from_enu * enu_from_ned();
            let (s, c) = a[2].sin_cos();
            [
                r * cross(imu_to_camera.row(0).transpose()),
                cross(p * Vector3::new(-s, c, 0.0)) * r,
                cross(p.column(2).into()) * r,
            ]
        }
    };
    let mut j = Matrix3::zeros();
    for (k, d) in partials.iter().enumerate() {
        j[(0, k)] = (r[(1, 2)] * d[(2, 2)] - r[(2, 2)] * d[(1, 2)])
            / (r[(1, 2)].powi(2) + r[(2, 2)].powi(2));
        j[(1, k)] = d[(0, 2)] / (1.0 - r[(0, 2)].powi(2)).sqrt();
        j[(2, k)] = (r[(0, 1)] * d[(0, 0)] - r[(0, 0)] * d[(0, 1)])
            / (r[(0, 1)].powi(2) + r[(0, 0)].powi(2));
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The analytic Jacobian against central differences of the angle conversion itself, for
    /// every convention, tilted attitudes and a grid convergence.
    #[test]
    fn local_angle_jacobian_matches_central_differences() {
        fn wrap(d: f64) -> f64 {
            use std::f64::consts::{PI, TAU};
            let d = d.rem_euclid(TAU);
            if d > PI { d - TAU } else { d }
        }
        let m = Matrix3::from(DEFAULT_IMU_TO_CAMERA).transpose();
        let at = ExposureFrame {
            l_from_enu: rx(0.01) * ry(-0.02) * rz(0.03),
            gamma: 0.021,
        };
        for convention in [
            AttitudeConvention::OpkGrid,
            AttitudeConvention::OpkLocal,
            AttitudeConvention::Rph,
        ] {
            for angles in [[0.02, -0.03, 1.2], [0.1, 0.2, -2.9], [-0.05, 0.01, 4.0]] {
                let r = body_to_local(convention, &m, &at, angles);
                let j = local_angle_jacobian(convention, &m, &at, angles, &r);
                let h = 1e-6;
                for k in 0..3 {
                    let (mut plus, mut minus) = (angles, angles);
                    plus[k] += h;
                    minus[k] -= h;
                    let p = opk_angles(&body_to_local(convention, &m, &at, plus));
                    let q = opk_angles(&body_to_local(convention, &m, &at, minus));
                    for row in 0..3 {
                        let numeric = wrap(p[row] - q[row]) / (2.0 * h);
                        assert!(
                            (j[(row, k)] - numeric).abs() < 1e-8,
                            "{convention:?} {angles:?}: ∂{row}/∂{k} {} against {numeric}",
                            j[(row, k)]
                        );
                    }
                }
            }
        }
    }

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
        let right_wing = c * Vector3::new(0.0, 1.0, 0.0);
        assert!(right_wing.x > 0.99 && right_wing.z < -0.09);
        // Positive pitch raises the nose: forward (north) gains a positive up component.
        let c = enu_from_ned() * rph_rotation([0.0, 0.1, 0.0]);
        let nose = c * Vector3::new(1.0, 0.0, 0.0);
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
