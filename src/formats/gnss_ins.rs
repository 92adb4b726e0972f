//! The boresight and lever arm as a user enters them in the GNSS/INS post-processing software.
//!
//! dgcal's boresight is `ΔR_P^B = R(Δω, Δφ, Δκ)` from the camera frame P (x along the flight,
//! y left, z up, conventions.md) into the camera-nominal body frame B, and the IMU body b
//! relates to B by the mounting `M` (`imu_to_camera`: b = M·B, default `diag(1, −1, −1)`), so
//! camera vectors map into the IMU body by `C_b←P = M·ΔR_P^B`. The lever arm of a result is in
//! B (m).
//!
//! - **Applanix POSPac** ("Lever arms, boresight and PhotoID": reference-to-camera lever arm
//!   and boresight angles tx, ty, tz): the IMU reference frame's axes x forward, y right,
//!   z down; the camera frame a nominally mounted camera shares them. dgcal writes the lever
//!   arm `M·l` and the angles of `C = M·ΔR·Mᵀ` decomposed as `Rx(tx)·Ry(ty)·Rz(tz)` (camera
//!   axes into IMU axes). With the default mounting that is, to first order,
//!   `(tx, ty, tz) = (Δω, −Δφ, −Δκ)`.
//! - **NovAtel Inertial Explorer** (camera boresight in the IMU body frame): body axes
//!   x right, y forward, z up, camera axes likewise for a nominal mounting. dgcal writes the
//!   lever arm `N·M·l` and the angles of `C = N·M·ΔR·(N·M)ᵀ` decomposed as
//!   `Rx(ex)·Ry(ey)·Rz(ez)`, `N = [[0,1,0],[1,0,0],[0,0,−1]]` (Applanix axes into NovAtel's):
//!   to first order `(ex, ey, ez) = (−Δφ, Δω, Δκ)`.
//!
//! Neither vendor publishes the decomposition order of its boresight angles in the material
//! at hand; these are dgcal's statement of them, which the first-order forms make checkable
//! against a known installation. Re-enter the *total* boresight: dgcal estimates it against
//! the raw IMU attitude (SBET, IE export) or against an EO export freed of the applied one.

use nalgebra::Matrix3;

use super::attitude::{DEFAULT_MOUNT, matrix};
use crate::adjust::rotation::{angles as xyz_angles, rotation};

/// Angles (degrees) and lever arm (m) as one program takes them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssInsEntry {
    pub angles_deg: [f64; 3],
    pub lever_arm_m: Option<[f64; 3]>,
}

const NOVATEL_FROM_APPLANIX: [[f64; 3]; 3] = [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]];

fn entry(
    axes: Matrix3<f64>,
    boresight_rad: [f64; 3],
    lever_arm_b: Option<[f64; 3]>,
) -> GnssInsEntry {
    let c = axes * rotation(boresight_rad) * axes.transpose();
    GnssInsEntry {
        angles_deg: xyz_angles(&c).map(f64::to_degrees),
        lever_arm_m: lever_arm_b.map(|l| {
            let v = axes * nalgebra::Vector3::from(l);
            [v[0], v[1], v[2]]
        }),
    }
}

/// POSPac's boresight angles and lever arm (module doc); `mount` defaults to conventions.md's.
pub fn pospac(
    boresight_rad: [f64; 3],
    lever_arm_b: Option<[f64; 3]>,
    mount: Option<[[f64; 3]; 3]>,
) -> GnssInsEntry {
    entry(
        matrix(mount.unwrap_or(DEFAULT_MOUNT)),
        boresight_rad,
        lever_arm_b,
    )
}

/// Inertial Explorer's boresight angles and lever arm (module doc).
pub fn inertial_explorer(
    boresight_rad: [f64; 3],
    lever_arm_b: Option<[f64; 3]>,
    mount: Option<[[f64; 3]; 3]>,
) -> GnssInsEntry {
    let axes = matrix(NOVATEL_FROM_APPLANIX) * matrix(mount.unwrap_or(DEFAULT_MOUNT));
    entry(axes, boresight_rad, lever_arm_b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_order_forms_hold() {
        // Δω = 0.01°, Δφ = −0.02°, Δκ = 0.03°: POSPac (0.01, 0.02, −0.03), IE (0.02, 0.01, 0.03).
        let b = [0.01f64, -0.02, 0.03].map(f64::to_radians);
        let p = pospac(b, Some([1.0, 2.0, 3.0]), None);
        for (got, want) in p.angles_deg.iter().zip([0.01, 0.02, -0.03]) {
            assert!((got - want).abs() < 1e-4, "{:?}", p.angles_deg);
        }
        // Lever arm 1 m forward, 2 m left, 3 m up (B) is 1 fwd, −2 right, −3 down in POSPac.
        assert_eq!(p.lever_arm_m, Some([1.0, -2.0, -3.0]));
        let n = inertial_explorer(b, Some([1.0, 2.0, 3.0]), None);
        for (got, want) in n.angles_deg.iter().zip([0.02, 0.01, 0.03]) {
            assert!((got - want).abs() < 1e-4, "{:?}", n.angles_deg);
        }
        // IE: x right = −2 left → −2; y forward = 1; z up = 3.
        let l = n.lever_arm_m.unwrap();
        assert!(
            (l[0] + 2.0).abs() < 1e-12 && (l[1] - 1.0).abs() < 1e-12 && (l[2] - 3.0).abs() < 1e-12
        );
    }
}
