//! IGN's photogrammetric files as Borea reads and writes them (IGNF/Borea, MIT; the sample
//! block 23FD1305 in `shared/external/borea/`, its README):
//! - `.OPK`: the EO table, read through the built-in `ign-opk` profile ([`super::eo_table`]):
//!   `NOM X Y Z O P K CAMERA`, Lambert-93 (EPSG:2154), ω φ κ in degrees relative to grid axes
//!   at the exposure (`opk_grid`), Z an NGF-IGN69 **altitude corrected for the linear
//!   alteration** of Lambert-93. IGN image names `<block>x<strip>_<number>` give the strip.
//! - camera `.txt`: `key = value` lines `Name`, `PPAx`, `PPAy`, `focal` (pixels), `width`,
//!   `height`; no distortion (UltraCam virtual images). The pixel pitch is not in the file and
//!   must be given (4.0 µm for the UltraCam Eagle M3 of the sample).
//! - `.mes`: `"point" image col row`, pixels from the image's top-left corner, rows down.
//! - `.app`: `"point" code X Y h`, Lambert-93 with **ellipsoidal** heights.
//!
//! Heights: the exposures' Z is freed of the linear alteration,
//! `z = (Z + s·z_ground) / (1 + s)`, `s = k − 1` the Lambert-93 scale error at the exposure
//! ([`lambert93_scale`]) and `z_ground` the mean altitude of the block's ground points (Borea
//! `linear_alteration`), then made ellipsoidal, `h = z + N`, with the geoid undulation N of the
//! RAF20 grid at the exposure ([`super::geoid_grid`]) or a constant the user gives; without a
//! geoid the conversion is refused rather than mixing altitudes with ellipsoidal heights.

use std::collections::BTreeMap;

use super::eo_table::{self, TableOptions};
use super::error::FormatError;
use super::geoid_grid::GeoidGrid;
use super::parts::{
    CameraPart, FlightParts, GroundPointPart, ImageXy, ObservationPart, Origin, PixelGrid,
};
use super::profile::Profile;
use super::text::{self, Delimiter};
use crate::flight::{AttitudeConvention, CameraDocument, FrameDocument, HeightKind, PointRole};

/// GRS80 semi-major axis and first eccentricity squared.
const GRS80_A: f64 = 6_378_137.0;
const GRS80_E2: f64 = 0.006_694_380_022_900_787;

/// Lambert-93 (EPSG:2154): standard parallels 44° and 49° N, origin 46.5° N 3° E,
/// false easting 700 000 m, northing 6 600 000 m.
const L93_PHI1: f64 = 44.0;
const L93_PHI2: f64 = 49.0;
const L93_PHI0: f64 = 46.5;
const L93_E0: f64 = 700_000.0;
const L93_N0: f64 = 6_600_000.0;

fn isometric_t(phi: f64) -> f64 {
    let e = GRS80_E2.sqrt();
    let s = phi.sin();
    (std::f64::consts::FRAC_PI_4 - phi / 2.0).tan() / ((1.0 - e * s) / (1.0 + e * s)).powf(e / 2.0)
}

fn m_of(phi: f64) -> f64 {
    phi.cos() / (1.0 - GRS80_E2 * phi.sin().powi(2)).sqrt()
}

/// The cone constants of Lambert-93: (n, F, ρ0).
fn lambert93_constants() -> (f64, f64, f64) {
    let d = std::f64::consts::PI / 180.0;
    let (p1, p2, p0) = (L93_PHI1 * d, L93_PHI2 * d, L93_PHI0 * d);
    let (m1, m2) = (m_of(p1), m_of(p2));
    let (t1, t2, t0) = (isometric_t(p1), isometric_t(p2), isometric_t(p0));
    let cone = (m1.ln() - m2.ln()) / (t1.ln() - t2.ln());
    let f = m1 / (cone * t1.powf(cone));
    (cone, f, GRS80_A * f * t0.powf(cone))
}

/// Lambert-93 (E, N) of geodetic longitude and latitude (radians, RGF93/GRS80): the Lambert
/// conformal conic with two standard parallels (EPSG Guidance Note 7-2, method 9802).
pub fn lambert93_forward(lon: f64, lat: f64) -> [f64; 2] {
    let (cone, f, rho0) = lambert93_constants();
    let rho = GRS80_A * f * isometric_t(lat).powf(cone);
    let theta = cone * (lon - 3f64.to_radians());
    [
        L93_E0 + rho * theta.sin(),
        L93_N0 + rho0 - rho * theta.cos(),
    ]
}

/// Geodetic longitude and latitude (radians) of Lambert-93 (E, N), and the cone angle
/// θ = n·(λ − λ0) (the grid convergence: true north lies θ counter-clockwise of grid north).
pub fn lambert93_inverse(e: f64, n: f64) -> (f64, f64, f64) {
    let (cone, f, rho0) = lambert93_constants();
    let de = e - L93_E0;
    let dn = rho0 - (n - L93_N0);
    let rho = (de * de + dn * dn).sqrt();
    let theta = de.atan2(dn);
    let t = (rho / (GRS80_A * f)).powf(1.0 / cone);
    let ecc = GRS80_E2.sqrt();
    let mut phi = std::f64::consts::FRAC_PI_2 - 2.0 * t.atan();
    for _ in 0..30 {
        let s = phi.sin();
        phi = std::f64::consts::FRAC_PI_2
            - 2.0 * (t * ((1.0 - ecc * s) / (1.0 + ecc * s)).powf(ecc / 2.0)).atan();
    }
    (3f64.to_radians() + theta / cone, phi, theta)
}

/// The point scale factor k of Lambert-93 at grid coordinates (E, N).
pub fn lambert93_scale(e: f64, n: f64) -> f64 {
    let (cone, f, _) = lambert93_constants();
    let (_, phi, _) = lambert93_inverse(e, n);
    cone * GRS80_A * f * isometric_t(phi).powf(cone) / (GRS80_A * m_of(phi))
}

/// GRS80 geocentric coordinates of geodetic longitude, latitude (radians) and height (m).
pub fn grs80_ecef(lon: f64, lat: f64, h: f64) -> [f64; 3] {
    crate::geodesy::Ellipsoid::GRS80
        .to_ecef(crate::geodesy::Geodetic { lon, lat, h })
        .into()
}

/// The geoid model that turns IGN altitudes into ellipsoidal heights.
#[derive(Debug, Clone, PartialEq)]
pub enum Geoid {
    /// N (m), constant over the block.
    Constant(f64),
    /// A geoid grid (RAF20), N at each exposure.
    Grid(GeoidGrid),
}

impl Geoid {
    fn undulation(&self, e: f64, n: f64) -> Result<f64, FormatError> {
        match self {
            Self::Constant(v) => Ok(*v),
            Self::Grid(g) => {
                let (lon, lat, _) = lambert93_inverse(e, n);
                g.undulation(lon.to_degrees(), lat.to_degrees())
                    .ok_or_else(|| {
                        FormatError::Usage(format!(
                            "geoid grid {}: ({e:.1}, {n:.1}) is outside it",
                            g.name
                        ))
                    })
            }
        }
    }
}

/// How the exposures' heights are to be made ellipsoidal.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct IgnHeights {
    /// The geoid (RAF20 grid or a constant N).
    pub geoid: Option<Geoid>,
    /// Leave the linear alteration in (for the negative test only).
    pub keep_linear_alteration: bool,
}

/// Reads the `.OPK` table.
pub fn read_opk(file: &str, bytes: &[u8]) -> Result<FlightParts, FormatError> {
    let profile = Profile::built_in("ign-opk")?;
    let mut parts = eo_table::read(file, bytes, &profile, &TableOptions::default())?;
    for e in &mut parts.exposures {
        // `23FD1305x00026_01306`: strip 00026.
        if let Some((_, rest)) = e.id.rsplit_once('x') {
            if let Some((strip, _)) = rest.split_once('_') {
                e.strip = Some(strip.trim_start_matches('0').to_string());
            }
        }
    }
    if let Some(f) = &mut parts.frame {
        f.attitude = Some(AttitudeConvention::OpkGrid);
    }
    Ok(parts)
}

/// Turns the `.OPK` exposures' altitudes with linear alteration into ellipsoidal heights,
/// with the ground points' mean height as the terrain altitude (module doc). Call once the
/// ground points are merged in.
pub fn ellipsoidal_exposure_heights(
    parts: &mut FlightParts,
    heights: &IgnHeights,
) -> Result<(), FormatError> {
    let geoid = heights.geoid.as_ref().ok_or_else(|| {
        FormatError::Usage(
            "IGN .OPK heights are NGF-IGN69 altitudes and the points' heights ellipsoidal: give \
             the geoid (--geoid fr_ign_RAF20.tif, or a constant --geoid-undulation-m)"
                .into(),
        )
    })?;
    if parts.ground_points.is_empty() {
        return Err(FormatError::Combine(
            "the linear alteration needs the terrain altitude: give the .app with the ground points"
                .into(),
        ));
    }
    let mut z_ground = 0.0;
    for p in &parts.ground_points {
        z_ground += p.xyz[2] - geoid.undulation(p.xyz[0], p.xyz[1])?;
    }
    z_ground /= parts.ground_points.len() as f64;
    for e in &mut parts.exposures {
        if let Some(p) = &mut e.position {
            let z = if heights.keep_linear_alteration {
                p[2]
            } else {
                let s = lambert93_scale(p[0], p[1]) - 1.0;
                (p[2] + s * z_ground) / (1.0 + s)
            };
            p[2] = z + geoid.undulation(p[0], p[1])?;
        }
    }
    let frame = parts.frame.get_or_insert_with(|| FrameDocument {
        crs: "EPSG:2154".into(),
        heights: None,
        geoid_undulation_m: None,
        attitude: Some(AttitudeConvention::OpkGrid),
        imu_to_camera: None,
    });
    frame.heights = Some(HeightKind::Ellipsoidal);
    parts.notes.push(format!(
        "IGN heights: linear alteration removed with z_ground = {z_ground:.2} m; altitudes made ellipsoidal with {}",
        match geoid {
            Geoid::Constant(n) => format!("N = {n} m"),
            Geoid::Grid(g) => g.name.clone(),
        }
    ));
    Ok(())
}

/// Reads a camera `.txt`; `pixel_mm` is the pixel pitch the file does not give.
pub fn read_camera(
    file: &str,
    bytes: &[u8],
    pixel_mm: Option<f64>,
) -> Result<FlightParts, FormatError> {
    let text = text::as_text(file, bytes)?;
    let mut values: BTreeMap<String, (String, usize, usize)> = BTreeMap::new();
    for line in text::lines(text, Delimiter::Char('='), &['#']) {
        let key = line.tokens[0].text.to_ascii_lowercase();
        let value = line.get(file, 1, "a value after `=`")?;
        values.insert(key, (value.text.to_string(), line.number, value.column));
    }
    let number = |key: &str| -> Result<f64, FormatError> {
        let (v, line, col) = values
            .get(key)
            .ok_or_else(|| FormatError::file(file, format!("expected a line `{key} = …`")))?;
        v.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                FormatError::text(
                    file,
                    *line,
                    *col,
                    format!("expected {key} as a number, found {v:?}"),
                )
            })
    };
    let name = values
        .get("name")
        .map(|v| v.0.clone())
        .ok_or_else(|| FormatError::file(file, "expected a line `Name = …`"))?;
    let (ppax, ppay, focal) = (number("ppax")?, number("ppay")?, number("focal")?);
    let (width, height) = (number("width")?, number("height")?);
    let pixel_mm = pixel_mm.ok_or_else(|| {
        FormatError::Usage(format!(
            "{file}: the camera is in pixels and the file does not give the pixel size: give \
             --pixel-size-um"
        ))
    })?;
    let grid = PixelGrid {
        width,
        height,
        pixel_mm,
    };
    let pp = grid.to_mm([ppax, ppay]);
    Ok(FlightParts {
        camera: Some(CameraPart {
            document: CameraDocument {
                id: name,
                focal_length_mm: focal * pixel_mm,
                principal_point_mm: pp,
                format_mm: grid.format_mm(),
                ebner_b_mm: None,
            },
            pixels: Some(grid),
            origin: Origin {
                file: file.into(),
                line: 1,
            },
        }),
        ..Default::default()
    })
}

/// Reads a `.mes` (control or tie measurements, pixels).
pub fn read_mes(file: &str, bytes: &[u8]) -> Result<FlightParts, FormatError> {
    let text = text::as_text(file, bytes)?;
    let mut parts = FlightParts::default();
    for line in text::lines(text, Delimiter::Whitespace, &['#']) {
        let point = text::unquote(line.tokens[0].text).to_string();
        let image = line.get(file, 1, "the image name")?.text.to_string();
        let col = line.number(file, 2, "the column (pixels)")?;
        let row = line.number(file, 3, "the row (pixels)")?;
        if line.tokens.len() > 4 {
            return Err(line.error(
                file,
                4,
                "expected `point image column row`, found more fields",
            ));
        }
        parts.observations.push(ObservationPart {
            exposure: image,
            point,
            xy: ImageXy::Pixel([col, row]),
            sigma_mm: None,
            origin: Origin {
                file: file.into(),
                line: line.number,
            },
        });
    }
    Ok(parts)
}

/// Reads a `.app` (ground points, ellipsoidal heights) as control points.
pub fn read_app(file: &str, bytes: &[u8]) -> Result<FlightParts, FormatError> {
    let text = text::as_text(file, bytes)?;
    let mut parts = FlightParts::default();
    for line in text::lines(text, Delimiter::Whitespace, &['#']) {
        let id = text::unquote(line.tokens[0].text).to_string();
        let _code = line.get(file, 1, "the point-type code")?;
        parts.ground_points.push(GroundPointPart {
            id,
            xyz: [
                line.number(file, 2, "X")?,
                line.number(file, 3, "Y")?,
                line.number(file, 4, "h")?,
            ],
            sigma_m: None,
            role: PointRole::Control,
            origin: Origin {
                file: file.into(),
                line: line.number,
            },
        });
    }
    Ok(parts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lambert93_scale_is_one_on_the_standard_parallels() {
        // On the central meridian (E = 700 000) at 44° N and 49° N the scale is exactly 1.
        // Their northings (EPSG:2154, from the projection's own formulas): 6 215 577.3 m at
        // 44° is not needed: scan N for the two zeros of k − 1 instead and check their spacing
        // is about 5° of latitude (≈ 556 km).
        let zeros: Vec<f64> = (6_000_000..7_200_000)
            .step_by(1000)
            .map(|n| n as f64)
            .collect::<Vec<_>>()
            .windows(2)
            .filter(|w| {
                (lambert93_scale(L93_E0, w[0]) - 1.0) * (lambert93_scale(L93_E0, w[1]) - 1.0) <= 0.0
            })
            .map(|w| w[0])
            .collect();
        assert_eq!(zeros.len(), 2, "{zeros:?}");
        let spacing = zeros[1] - zeros[0];
        assert!((spacing - 556_000.0).abs() < 3_000.0, "{spacing}");
        // Between the parallels the scale is below 1, at 46.5° N about 1 − 0.00095.
        let k = lambert93_scale(L93_E0, L93_N0);
        assert!((k - 0.999_05).abs() < 5e-5, "{k}");
        // The origin (46.5° N, 3° E) maps to the false origin, and inverse ∘ forward = id.
        let d = std::f64::consts::PI / 180.0;
        let [e, n] = lambert93_forward(3.0 * d, 46.5 * d);
        assert!(
            (e - L93_E0).abs() < 1e-6 && (n - L93_N0).abs() < 1e-6,
            "{e} {n}"
        );
        let [e, n] = lambert93_forward(4.6 * d, 43.55 * d);
        let (lon, lat, _) = lambert93_inverse(e, n);
        assert!((lon / d - 4.6).abs() < 1e-11 && (lat / d - 43.55).abs() < 1e-11);
    }
}
