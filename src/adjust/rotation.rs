//! Rotations R(ω, φ, κ) = Rx(ω) · Ry(φ) · Rz(κ) mapping frame vectors into the object frame
//! (conventions.md, "Rotations").

use nalgebra::Matrix3;

/// Rx(ω) · Ry(φ) · Rz(κ).
pub fn rotation(angles: [f64; 3]) -> Matrix3<f64> {
    let [o, p, k] = angles;
    let (so, co) = o.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sk, ck) = k.sin_cos();
    Matrix3::new(
        cp * ck,
        -cp * sk,
        sp,
        so * sp * ck + co * sk,
        -so * sp * sk + co * ck,
        -so * cp,
        -co * sp * ck + so * sk,
        co * sp * sk + so * ck,
        co * cp,
    )
}

/// ∂R/∂ω, ∂R/∂φ, ∂R/∂κ of [`rotation`].
pub fn rotation_partials(angles: [f64; 3]) -> [Matrix3<f64>; 3] {
    let [o, p, k] = angles;
    let (so, co) = o.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sk, ck) = k.sin_cos();
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, co, -so, 0.0, so, co);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rz = Matrix3::new(ck, -sk, 0.0, sk, ck, 0.0, 0.0, 0.0, 1.0);
    let drx = Matrix3::new(0.0, 0.0, 0.0, 0.0, -so, -co, 0.0, co, -so);
    let dry = Matrix3::new(-sp, 0.0, cp, 0.0, 0.0, 0.0, -cp, 0.0, -sp);
    let drz = Matrix3::new(-sk, -ck, 0.0, ck, -sk, 0.0, 0.0, 0.0, 0.0);
    [drx * ry * rz, rx * dry * rz, rx * ry * drz]
}

/// The angles (ω, φ, κ) of a rotation matrix, φ ∈ [−π/2, π/2]: the inverse of [`rotation`]
/// away from φ = ±π/2 (never reached by an aerial camera).
pub fn angles(r: &Matrix3<f64>) -> [f64; 3] {
    let phi = r[(0, 2)].clamp(-1.0, 1.0).asin();
    let omega = (-r[(1, 2)]).atan2(r[(2, 2)]);
    let kappa = (-r[(0, 1)]).atan2(r[(0, 0)]);
    [omega, phi, kappa]
}

/// `a − b` wrapped into (−π, π].
pub fn angle_difference(a: f64, b: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut d = (a - b) % two_pi;
    if d > std::f64::consts::PI {
        d -= two_pi;
    } else if d <= -std::f64::consts::PI {
        d += two_pi;
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_invert_rotation() {
        for a in [[0.1, -0.2, 2.9], [-0.01, 0.03, -1.57], [0.3, 0.2, 0.1]] {
            let back = angles(&rotation(a));
            for i in 0..3 {
                assert!((back[i] - a[i]).abs() < 1e-12, "{a:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn elementary_rotations_follow_the_conventions() {
        // Rz(κ) with κ = 90° maps the x axis onto the y axis (counter-clockwise).
        let r = rotation([0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        let v = r * nalgebra::Vector3::new(1.0, 0.0, 0.0);
        assert!((v - nalgebra::Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        // Rx(ω) with ω = 90° maps y onto z.
        let r = rotation([std::f64::consts::FRAC_PI_2, 0.0, 0.0]);
        let v = r * nalgebra::Vector3::new(0.0, 1.0, 0.0);
        assert!((v - nalgebra::Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn partials_match_finite_differences() {
        let a = [0.2, -0.1, 1.3];
        let d = rotation_partials(a);
        for i in 0..3 {
            let h = 1e-6;
            let mut ap = a;
            let mut am = a;
            ap[i] += h;
            am[i] -= h;
            let fd = (rotation(ap) - rotation(am)) / (2.0 * h);
            assert!((fd - d[i]).norm() < 1e-9, "axis {i}");
        }
    }

    #[test]
    fn wrapped_difference() {
        let pi = std::f64::consts::PI;
        assert!((angle_difference(pi - 0.01, -pi + 0.01) + 0.02).abs() < 1e-12);
        assert!((angle_difference(0.3, 0.1) - 0.2).abs() < 1e-12);
    }
}
