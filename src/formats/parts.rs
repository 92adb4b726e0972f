//! Parts of a flight document as the format readers deliver them, and their combination into
//! one `dgcal.flight/1` document: EO from one file, measurements from another, the camera from
//! a third. Ambiguities are refused here: duplicate ids, an image measured but without
//! exposure, pixel measurements without a pixel grid, no camera.

use std::collections::{BTreeMap, BTreeSet};

use crate::flight::{
    AngleUnit, CameraDocument, ExposureDocument, FORMAT, FlightDocument, FrameDocument,
    GroundPointDocument, ObservationDocument, PointRole,
};

use super::error::FormatError;

/// Where a piece came from: `file:line` for error messages.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Origin {
    pub file: String,
    pub line: usize,
}

impl std::fmt::Display for Origin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: line {}", self.file, self.line)
    }
}

/// The pixel grid of a digital image: pixel (0, 0)'s corner is the image's top-left corner,
/// columns to the right, rows down; the format centre is at (width/2, height/2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelGrid {
    pub width: f64,
    pub height: f64,
    /// Pixel pitch (mm); square pixels.
    pub pixel_mm: f64,
}

impl PixelGrid {
    /// Image coordinates (mm, origin at the format centre, y up) of a pixel position.
    pub fn to_mm(&self, col_row: [f64; 2]) -> [f64; 2] {
        [
            (col_row[0] - self.width / 2.0) * self.pixel_mm,
            (self.height / 2.0 - col_row[1]) * self.pixel_mm,
        ]
    }

    /// The pixel position of image coordinates (mm).
    pub fn to_pixel(&self, xy_mm: [f64; 2]) -> [f64; 2] {
        [
            xy_mm[0] / self.pixel_mm + self.width / 2.0,
            self.height / 2.0 - xy_mm[1] / self.pixel_mm,
        ]
    }

    pub fn format_mm(&self) -> [f64; 2] {
        [self.width * self.pixel_mm, self.height * self.pixel_mm]
    }
}

/// The camera as a file describes it.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraPart {
    pub document: CameraDocument,
    pub pixels: Option<PixelGrid>,
    pub origin: Origin,
}

/// One exposure; angles in radians with the meaning of the document's `attitude` (the body
/// attitude (ω̃, φ̃, κ̃), or roll/pitch/heading where `frame.attitude` is `rph`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExposurePart {
    pub id: String,
    pub strip: Option<String>,
    pub time_s: Option<f64>,
    pub position: Option<[f64; 3]>,
    pub attitude_rad: Option<[f64; 3]>,
    pub sigma_position_m: Option<[f64; 3]>,
    pub sigma_attitude_rad: Option<[f64; 3]>,
    pub origin: Origin,
}

/// A measured image position: in mm (format centre, y up) or pixels (top-left corner, row down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ImageXy {
    Mm([f64; 2]),
    Pixel([f64; 2]),
}

#[derive(Debug, Clone, PartialEq)]
pub struct ObservationPart {
    pub exposure: String,
    pub point: String,
    pub xy: ImageXy,
    /// A priori σ of this measurement (mm).
    pub sigma_mm: Option<f64>,
    pub origin: Origin,
}

#[derive(Debug, Clone, PartialEq)]
pub struct GroundPointPart {
    pub id: String,
    pub xyz: [f64; 3],
    pub sigma_m: Option<[f64; 3]>,
    pub role: PointRole,
    pub origin: Origin,
}

/// Everything the files of one flight gave.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FlightParts {
    pub camera: Option<CameraPart>,
    pub exposures: Vec<ExposurePart>,
    pub ground_points: Vec<GroundPointPart>,
    pub observations: Vec<ObservationPart>,
    pub frame: Option<FrameDocument>,
    /// The a priori σ of the image measurements the file states (mm).
    pub sigma_image_mm: Option<f64>,
    /// Notes for the user (conventions applied, synthetic values, what was left out).
    pub notes: Vec<String>,
}

/// What the files do not say and the user does.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertOptions {
    pub installation: String,
    pub flight_id: String,
    pub day: String,
    /// The CRS of the coordinates (`frame.crs`), overriding a format's own.
    pub crs: Option<String>,
    pub angle_unit: AngleUnit,
    /// A priori σ of the image measurements (mm); default 1 pixel where the pixel size is known.
    pub sigma_image_mm: Option<f64>,
    /// A priori σ of control points without their own (m); default 0.01, 0.01, 0.02.
    pub control_sigma_m: [f64; 3],
    /// The pixel pitch (mm) for cameras whose file gives it in pixels only (IGN).
    pub pixel_mm: Option<f64>,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        Self {
            installation: "unknown-installation".into(),
            flight_id: "flight".into(),
            day: "1970-01-01".into(),
            crs: None,
            angle_unit: AngleUnit::Deg,
            sigma_image_mm: None,
            control_sigma_m: [0.01, 0.01, 0.02],
            pixel_mm: None,
        }
    }
}

impl FlightParts {
    /// Adds another file's parts; two cameras, two frames or repeated ids are refused.
    pub fn merge(&mut self, other: FlightParts) -> Result<(), FormatError> {
        if let Some(c) = other.camera {
            if let Some(mine) = &self.camera {
                if mine.document != c.document || mine.pixels != c.pixels {
                    return Err(FormatError::Combine(format!(
                        "two different cameras: {} and {}; give one camera file",
                        mine.origin.file, c.origin.file
                    )));
                }
            } else {
                self.camera = Some(c);
            }
        }
        if let Some(f) = other.frame {
            match &self.frame {
                Some(mine) if mine.crs != f.crs => {
                    return Err(FormatError::Combine(format!(
                        "the files state different CRSs: {} and {}",
                        mine.crs, f.crs
                    )));
                }
                Some(_) => {}
                None => self.frame = Some(f),
            }
        }
        self.sigma_image_mm = self.sigma_image_mm.or(other.sigma_image_mm);
        self.exposures.extend(other.exposures);
        self.ground_points.extend(other.ground_points);
        self.observations.extend(other.observations);
        self.notes.extend(other.notes);
        Ok(())
    }

    /// The flight document these parts make, or why they do not make one unambiguously.
    pub fn into_document(self, options: &ConvertOptions) -> Result<FlightDocument, FormatError> {
        let camera = self.camera.ok_or_else(|| {
            FormatError::Combine(
                "no camera: give a file with the camera (Metashape project or calibration XML, \
                 IGN camera .txt, PAT-B .pro with a camera)"
                    .into(),
            )
        })?;
        unique(
            "exposure",
            self.exposures.iter().map(|e| (&e.id, &e.origin)),
        )?;
        unique(
            "ground point",
            self.ground_points.iter().map(|p| (&p.id, &p.origin)),
        )?;
        let exposure_ids: BTreeSet<&str> = self.exposures.iter().map(|e| e.id.as_str()).collect();
        let mut measured = BTreeMap::new();
        for o in &self.observations {
            if !exposure_ids.contains(o.exposure.as_str()) {
                return Err(FormatError::Combine(format!(
                    "{}: image {:?} is measured but has no exposure in the EO",
                    o.origin, o.exposure
                )));
            }
            if let Some(first) = measured.insert((o.exposure.as_str(), o.point.as_str()), &o.origin)
            {
                return Err(FormatError::Combine(format!(
                    "{}: point {:?} measured twice in image {:?} (first at {first})",
                    o.origin, o.point, o.exposure
                )));
            }
        }
        let unit = options.angle_unit;
        let angle = |v: [f64; 3]| v.map(|a| unit.from_rad(a));
        let sigma_image_mm = match (
            options.sigma_image_mm.or(self.sigma_image_mm),
            camera.pixels,
        ) {
            (Some(s), _) => Some(s),
            (None, Some(grid)) => Some(grid.pixel_mm),
            (None, None) if self.observations.iter().all(|o| o.sigma_mm.is_some()) => None,
            (None, None) => {
                return Err(FormatError::Combine(
                    "the image measurements carry no precision and the pixel size is unknown: \
                     give --sigma-image-um"
                        .into(),
                ));
            }
        };
        let mut observations = Vec::with_capacity(self.observations.len());
        for o in &self.observations {
            let xy_mm = match (o.xy, camera.pixels) {
                (ImageXy::Mm(xy), _) => xy,
                (ImageXy::Pixel(px), Some(grid)) => grid.to_mm(px),
                (ImageXy::Pixel(_), None) => {
                    return Err(FormatError::Combine(format!(
                        "{}: measurement in pixels but the camera ({}) has no pixel grid",
                        o.origin, camera.origin.file
                    )));
                }
            };
            observations.push(ObservationDocument {
                exposure: o.exposure.as_str().into(),
                point: o.point.as_str().into(),
                xy_mm,
                sigma_mm: o.sigma_mm,
            });
        }
        let synthetic_time = self.exposures.iter().any(|e| e.time_s.is_none());
        let exposures = self
            .exposures
            .iter()
            .enumerate()
            .map(|(i, e)| ExposureDocument {
                id: e.id.clone(),
                strip: e.strip.clone().unwrap_or_else(|| "1".into()),
                // Without times, the exposure's rank: drifts are then per image, not per second.
                time_s: if synthetic_time {
                    i as f64
                } else {
                    e.time_s.unwrap_or(0.0)
                },
                position: e.position,
                attitude: e.attitude_rad.map(angle),
                sigma_position_m: e.sigma_position_m,
                sigma_attitude: e.sigma_attitude_rad.map(angle),
            })
            .collect();
        let ground_points = self
            .ground_points
            .iter()
            .map(|p| GroundPointDocument {
                id: p.id.clone(),
                xyz: p.xyz,
                sigma_m: Some(p.sigma_m.unwrap_or(options.control_sigma_m)),
                role: p.role,
            })
            .collect();
        let frame = match (self.frame, &options.crs) {
            (Some(mut f), Some(crs)) => {
                f.crs = crs.clone();
                Some(f)
            }
            (Some(f), None) => Some(f),
            (None, Some(crs)) => Some(FrameDocument {
                crs: crs.clone(),
                heights: None,
                geoid_undulation_m: None,
                attitude: None,
                imu_to_camera: None,
            }),
            (None, None) => None,
        };
        Ok(FlightDocument {
            format: FORMAT.to_string(),
            installation: options.installation.clone(),
            flight_id: options.flight_id.clone(),
            day: options.day.clone(),
            angle_unit: unit,
            camera: camera.document,
            exposures,
            ground_points,
            observations,
            sigma_image_mm,
            adjustment: None,
            frame,
            supersedes: None,
        })
    }
}

fn unique<'a>(
    what: &str,
    items: impl Iterator<Item = (&'a String, &'a Origin)>,
) -> Result<(), FormatError> {
    let mut seen: BTreeMap<&str, &Origin> = BTreeMap::new();
    for (id, origin) in items {
        if let Some(first) = seen.insert(id.as_str(), origin) {
            return Err(FormatError::Combine(format!(
                "{origin}: duplicate {what} id {id:?} (first at {first})"
            )));
        }
    }
    Ok(())
}
