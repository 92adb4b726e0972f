//! The choices of one conversion, as text: what `dgcal convert`'s flags and the multipart
//! ingest's fields (api-v1.md, "Ingest of native files") both say, turned into the readers'
//! [`ReadOptions`] and the document's [`ConvertOptions`] in one place, so the CLI and the API
//! take the same vocabulary and refuse the same values with the same words.

use super::eo_table::TableOptions;
use super::geoid_grid::GeoidGrid;
use super::ign::{Geoid, IgnHeights};
use super::metashape::ProjectOptions;
use super::patb::ImageUnit;
use super::{ConvertOptions, FormatError, Profile, ReadOptions};
use crate::flight::AngleUnit;

/// An EO table profile: a built-in name, or a profile file's text.
#[derive(Debug, Clone, PartialEq)]
pub enum ProfileSource {
    Named(String),
    File { name: String, text: String },
}

/// Where altitudes are turned into ellipsoidal heights (IGN): a grid's bytes or a constant N.
#[derive(Debug, Clone, PartialEq)]
pub enum GeoidSource {
    Grid { name: String, bytes: Vec<u8> },
    Constant(f64),
}

/// One conversion's choices; each field is named as the CLI flag without its dashes (the
/// multipart field's name uses `_` for `-`).
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertRequest {
    pub installation: String,
    pub flight_id: String,
    pub day: String,
    pub crs: Option<String>,
    pub geoid: Option<GeoidSource>,
    pub profile: Option<ProfileSource>,
    /// `ω,φ,κ` in the profile's unit.
    pub applied_boresight: Option<[f64; 3]>,
    pub pixel_size_um: Option<f64>,
    pub sigma_image_um: Option<f64>,
    /// `x,y,z` m, IMU axes (forward, right, down).
    pub lever_arm: Option<[f64; 3]>,
    /// `um` or `mm`.
    pub patb_unit: Option<String>,
    pub chunk: Option<String>,
    /// `deg`, `gon` or `rad`.
    pub angle_unit: String,
}

impl Default for ConvertRequest {
    /// [`ConvertOptions`]' placeholders, no choices made.
    fn default() -> Self {
        let o = ConvertOptions::default();
        Self {
            installation: o.installation,
            flight_id: o.flight_id,
            day: o.day,
            crs: o.crs,
            geoid: None,
            profile: None,
            applied_boresight: None,
            pixel_size_um: None,
            sigma_image_um: None,
            lever_arm: None,
            patb_unit: None,
            chunk: None,
            angle_unit: o.angle_unit.name().into(),
        }
    }
}

/// `a,b,c` as three numbers; `name` for the message.
pub fn parse_triple(name: &str, text: &str) -> Result<[f64; 3], FormatError> {
    let values: Result<Vec<f64>, _> = text.split(',').map(|v| v.trim().parse::<f64>()).collect();
    match values.as_deref() {
        Ok([a, b, c]) if [a, b, c].iter().all(|v| v.is_finite()) => Ok([*a, *b, *c]),
        _ => Err(FormatError::Usage(format!(
            "{name}: expected three numbers a,b,c; got {text:?}"
        ))),
    }
}

/// One finite number; `name` for the message.
pub fn parse_number(name: &str, text: &str) -> Result<f64, FormatError> {
    text.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| FormatError::Usage(format!("{name}: expected a number; got {text:?}")))
}

impl ConvertRequest {
    /// The readers' and the document's options. Refuses unknown units and unreadable profile or
    /// geoid files, naming the choice.
    pub fn options(&self) -> Result<(ReadOptions, ConvertOptions), FormatError> {
        let geoid = match &self.geoid {
            None => None,
            Some(GeoidSource::Constant(n)) => Some(Geoid::Constant(*n)),
            Some(GeoidSource::Grid { name, bytes }) => {
                Some(Geoid::Grid(GeoidGrid::read(name, bytes)?))
            }
        };
        let profile = match &self.profile {
            None => None,
            Some(ProfileSource::Named(name)) => Some(Profile::built_in(name)?),
            Some(ProfileSource::File { name, text }) => Some(Profile::parse(name, text)?),
        };
        let angle_unit = match self.angle_unit.as_str() {
            "deg" => AngleUnit::Deg,
            "gon" => AngleUnit::Gon,
            "rad" => AngleUnit::Rad,
            other => {
                return Err(FormatError::Usage(format!(
                    "angle-unit {other:?}: expected deg, gon or rad"
                )));
            }
        };
        let patb_unit = match self.patb_unit.as_deref() {
            None => None,
            Some("um" | "micron" | "µm") => Some(ImageUnit::Micron),
            Some("mm") => Some(ImageUnit::Millimetre),
            Some(other) => {
                return Err(FormatError::Usage(format!(
                    "patb-unit {other:?}: expected um or mm"
                )));
            }
        };
        for (name, v) in [
            ("pixel-size-um", self.pixel_size_um),
            ("sigma-image-um", self.sigma_image_um),
        ] {
            if v.is_some_and(|v| !(v.is_finite() && v > 0.0)) {
                return Err(FormatError::Usage(format!(
                    "{name}: must be a positive number"
                )));
            }
        }
        let pixel_mm = self.pixel_size_um.map(|u| u * 1e-3);
        let read = ReadOptions {
            profile,
            table: TableOptions {
                applied_boresight: self.applied_boresight,
                crs: self.crs.clone(),
            },
            project: ProjectOptions {
                chunk: self.chunk.clone(),
                ignore_camera_references: false,
            },
            ign: IgnHeights {
                geoid,
                keep_linear_alteration: false,
            },
            pixel_mm,
            lever_arm_m: self.lever_arm.unwrap_or([0.0; 3]),
            patb_unit,
        };
        let convert = ConvertOptions {
            installation: self.installation.clone(),
            flight_id: self.flight_id.clone(),
            day: self.day.clone(),
            crs: self.crs.clone(),
            angle_unit,
            sigma_image_mm: self.sigma_image_um.map(|u| u * 1e-3),
            pixel_mm,
            ..Default::default()
        };
        Ok((read, convert))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triples_and_numbers_are_refused_by_name() {
        assert_eq!(
            parse_triple("lever-arm", "0.1, -0.2,3").unwrap(),
            [0.1, -0.2, 3.0]
        );
        for bad in ["1,2", "1,2,3,4", "a,b,c", "1,2,inf"] {
            let e = parse_triple("lever-arm", bad).unwrap_err().to_string();
            assert!(e.contains("lever-arm"), "{e}");
        }
        assert_eq!(parse_number("pixel-size-um", " 6 ").unwrap(), 6.0);
        assert!(parse_number("pixel-size-um", "NaN").is_err());
    }

    #[test]
    fn units_and_sizes_are_checked() {
        let mut r = ConvertRequest {
            angle_unit: "grad".into(),
            ..Default::default()
        };
        assert!(r.options().unwrap_err().to_string().contains("angle-unit"));
        r.angle_unit = "gon".into();
        r.patb_unit = Some("inch".into());
        assert!(r.options().unwrap_err().to_string().contains("patb-unit"));
        r.patb_unit = Some("um".into());
        r.pixel_size_um = Some(-6.0);
        assert!(
            r.options()
                .unwrap_err()
                .to_string()
                .contains("pixel-size-um")
        );
        r.pixel_size_um = Some(6.0);
        let (read, convert) = r.options().unwrap();
        assert_eq!(read.pixel_mm, Some(0.006));
        assert_eq!(read.patb_unit, Some(ImageUnit::Micron));
        assert_eq!(convert.angle_unit, AngleUnit::Gon);
    }
}
