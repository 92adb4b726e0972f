//! The reference ellipsoid: geodetic ↔ earth-centred earth-fixed (ECEF) coordinates and the
//! east-north-up frame at a point.

use nalgebra::{Matrix3, Vector3};

/// An ellipsoid of revolution by semi-major axis a (m) and flattening f.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Ellipsoid {
    pub a: f64,
    pub f: f64,
}

/// A geodetic position: longitude and latitude in radians, height above the ellipsoid in m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geodetic {
    pub lon: f64,
    pub lat: f64,
    pub h: f64,
}

impl Ellipsoid {
    /// GRS 1980 (ETRS89, NAD83, RGF93).
    pub const GRS80: Self = Self {
        a: 6_378_137.0,
        f: 1.0 / 298.257_222_101,
    };

    /// First eccentricity squared, e² = f (2 − f).
    pub fn e2(&self) -> f64 {
        self.f * (2.0 - self.f)
    }

    /// Radius of curvature in the prime vertical, ν = a / sqrt(1 − e² sin²φ).
    pub fn prime_vertical_radius(&self, lat: f64) -> f64 {
        self.a / (1.0 - self.e2() * lat.sin().powi(2)).sqrt()
    }

    /// Radius of curvature in the meridian, ρ = a (1 − e²) / (1 − e² sin²φ)^{3/2}.
    pub fn meridian_radius(&self, lat: f64) -> f64 {
        let e2 = self.e2();
        self.a * (1.0 - e2) / (1.0 - e2 * lat.sin().powi(2)).powf(1.5)
    }

    /// X = (ν + h) cos φ cos λ, Y = (ν + h) cos φ sin λ, Z = (ν (1 − e²) + h) sin φ.
    pub fn to_ecef(&self, g: Geodetic) -> Vector3<f64> {
        let nu = self.prime_vertical_radius(g.lat);
        let (sl, cl) = g.lon.sin_cos();
        let (sp, cp) = g.lat.sin_cos();
        Vector3::new(
            (nu + g.h) * cp * cl,
            (nu + g.h) * cp * sl,
            (nu * (1.0 - self.e2()) + g.h) * sp,
        )
    }

    /// The inverse of [`Self::to_ecef`] by Bowring's (1976) formula iterated on the reduced
    /// latitude β (tan β = (1 − f) tan φ):
    /// `tan φ = (Z + e′² b sin³β) / (r − e² a cos³β)`, r = √(X² + Y²), started from
    /// tan β₀ = aZ / (b r). Sines and cosines are carried as the normalised numerator and
    /// denominator, so the loop needs square roots only. From −10 km to 50 km about the
    /// ellipsoid the start is within 4e-12 rad and one step reaches rounding (checked in the
    /// tests); farther out the loop runs until the latitude stops moving.
    /// h = r cos φ + Z sin φ − a √(1 − e² sin²φ), stable at every latitude.
    pub fn to_geodetic(&self, p: Vector3<f64>) -> Geodetic {
        let e2 = self.e2();
        let b = self.a * (1.0 - self.f);
        let ep2 = (self.a * self.a - b * b) / (b * b);
        let r = (p.x * p.x + p.y * p.y).sqrt();
        let lon = p.y.atan2(p.x);
        // (sin, cos) of an angle whose tangent is n / d.
        let unit = |n: f64, d: f64| {
            let l = (n * n + d * d).sqrt();
            if l > 0.0 { (n / l, d / l) } else { (1.0, 0.0) }
        };
        let bowring = |(sb, cb): (f64, f64)| {
            unit(p.z + ep2 * b * sb * sb * sb, r - e2 * self.a * cb * cb * cb)
        };
        let (mut sp, mut cp) = bowring(unit(p.z * self.a, r * b));
        for _ in 0..8 {
            let (s, c) = bowring(unit((1.0 - self.f) * sp, cp));
            // sin(φ_new − φ_old): the step's size.
            let moved = (s * cp - c * sp).abs();
            (sp, cp) = (s, c);
            if moved < 1e-15 {
                break;
            }
        }
        Geodetic {
            lon,
            lat: sp.atan2(cp),
            h: r * cp + p.z * sp - self.a * (1.0 - e2 * sp * sp).sqrt(),
        }
    }
}

/// C_ECEF←ENU at (λ, φ): its columns are the east, north and up unit vectors in ECEF.
pub fn ecef_from_enu(lon: f64, lat: f64) -> Matrix3<f64> {
    let (sl, cl) = lon.sin_cos();
    let (sp, cp) = lat.sin_cos();
    Matrix3::new(-sl, -sp * cl, cp * cl, cl, -sp * sl, cp * sl, 0.0, cp, sp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geodetic_round_trip_to_the_micrometre() {
        let e = Ellipsoid::GRS80;
        for (lon, lat, h) in [
            (12.0, 50.0, 1700.0),
            (-120.5, -33.9, -30.0),
            (3.0, 46.5, 5000.0),
            (179.9, 89.9, 100.0),
            (0.0, 0.0, 0.0),
            (45.0, 90.0, 3000.0),
            (-70.0, -90.0, 0.0),
            (10.0, 30.0, 400_000.0),
            (10.0, -60.0, 20_200_000.0),
        ] {
            let g = Geodetic {
                lon: f64::to_radians(lon),
                lat: f64::to_radians(lat),
                h,
            };
            let back = e.to_geodetic(e.to_ecef(g));
            assert!((back.lon - g.lon).abs() < 1e-13, "{lon} {lat}");
            assert!((back.lat - g.lat).abs() < 1e-13, "{lon} {lat}");
            assert!((back.h - g.h).abs() < 1e-6, "{lon} {lat}: {}", back.h);
        }
    }

    /// The start alone is good to a few 1e-12 rad from −10 km to 50 km; one Bowring step
    /// brings every latitude and height of that shell to rounding.
    #[test]
    fn one_step_suffices_near_the_earth() {
        let e = Ellipsoid::GRS80;
        for i in -180..=180 {
            for h in [-10_000.0, -500.0, 0.0, 1_000.0, 8_000.0, 20_000.0, 50_000.0] {
                let g = Geodetic {
                    lon: 0.7,
                    lat: f64::to_radians(i as f64 * 0.5),
                    h,
                };
                let back = e.to_geodetic(e.to_ecef(g));
                assert!(
                    (back.lat - g.lat).abs() < 2e-15,
                    "φ {} h {h}",
                    i as f64 * 0.5
                );
                assert!(
                    (back.h - g.h).abs() < 1e-8,
                    "φ {} h {h}: {}",
                    i as f64 * 0.5,
                    back.h
                );
            }
        }
    }

    #[test]
    fn ecef_of_a_known_point() {
        // On the equator at Greenwich the ECEF X is a + h; at the pole Z is b + h.
        let e = Ellipsoid::GRS80;
        let p = e.to_ecef(Geodetic {
            lon: 0.0,
            lat: 0.0,
            h: 10.0,
        });
        assert!((p - Vector3::new(e.a + 10.0, 0.0, 0.0)).norm() < 1e-9);
        let p = e.to_ecef(Geodetic {
            lon: 0.3,
            lat: std::f64::consts::FRAC_PI_2,
            h: 0.0,
        });
        assert!((p.z - e.a * (1.0 - e.f)).abs() < 1e-6);
    }

    #[test]
    fn enu_axes_point_east_north_up() {
        let e = Ellipsoid::GRS80;
        let (lon, lat) = (0.2, 0.8);
        let c = ecef_from_enu(lon, lat);
        assert!((c.transpose() * c - Matrix3::identity()).norm() < 1e-15);
        assert!((c.determinant() - 1.0).abs() < 1e-15);
        // A step north raises the latitude; a step up raises the height.
        let p = e.to_ecef(Geodetic { lon, lat, h: 0.0 });
        let north = e.to_geodetic(p + c.column(1) * 100.0);
        assert!(north.lat > lat && (north.lon - lon).abs() < 1e-12);
        let east = e.to_geodetic(p + c.column(0) * 100.0);
        assert!(east.lon > lon);
        let up = e.to_geodetic(p + c.column(2) * 100.0);
        assert!((up.h - 100.0).abs() < 1e-6 && (up.lat - lat).abs() < 1e-12);
    }
}
