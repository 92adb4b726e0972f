//! The collinearity equations (conventions.md, "Collinearity"; seed paper, equation 1):
//! with (u, v, w) = Rᵀ (X − X0), x = x0 − c·u/w + Δx, y = y0 − c·v/w + Δy.

use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};

/// The ideal image point (without Δx, Δy) of `point` seen from a camera at `centre` with
/// rotation `r` = R_P^L. `None` behind the camera (w ≥ 0).
pub fn project(
    r: &Matrix3<f64>,
    centre: &Vector3<f64>,
    point: &Vector3<f64>,
    c: f64,
    pp: [f64; 2],
) -> Option<Vector2<f64>> {
    let uvw = r.transpose() * (point - centre);
    if uvw.z >= 0.0 {
        return None;
    }
    Some(Vector2::new(
        pp[0] - c * uvw.x / uvw.z,
        pp[1] - c * uvw.y / uvw.z,
    ))
}

/// ∂(x, y)/∂(u, v, w): 2×3.
pub fn d_xy_d_uvw(uvw: &Vector3<f64>, c: f64) -> Matrix2x3<f64> {
    let w = uvw.z;
    Matrix2x3::new(
        -c / w,
        0.0,
        c * uvw.x / (w * w),
        0.0,
        -c / w,
        c * uvw.y / (w * w),
    )
}

/// The camera-frame ray of a measured image point: p = (x − x0, y − y0, −c) (conventions.md).
pub fn image_ray(xy_mm: [f64; 2], c: f64, pp: [f64; 2]) -> Vector3<f64> {
    Vector3::new(xy_mm[0] - pp[0], xy_mm[1] - pp[1], -c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nadir_camera_sees_east_at_positive_x_and_north_at_positive_y() {
        let r = Matrix3::identity();
        let centre = Vector3::new(0.0, 0.0, 1000.0);
        let east = project(
            &r,
            &centre,
            &Vector3::new(100.0, 0.0, 0.0),
            100.0,
            [0.0, 0.0],
        )
        .unwrap();
        let north = project(
            &r,
            &centre,
            &Vector3::new(0.0, 100.0, 0.0),
            100.0,
            [0.0, 0.0],
        )
        .unwrap();
        assert!(east.x > 0.0 && east.y.abs() < 1e-12);
        assert!(north.y > 0.0 && north.x.abs() < 1e-12);
        assert!((east.x - 10.0).abs() < 1e-12);
    }

    #[test]
    fn point_behind_camera_is_refused() {
        let r = Matrix3::identity();
        assert!(
            project(
                &r,
                &Vector3::zeros(),
                &Vector3::new(0.0, 0.0, 10.0),
                100.0,
                [0.0; 2]
            )
            .is_none()
        );
    }
}
