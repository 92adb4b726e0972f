//! PAT-B, the measurement exchange format of MATCH-AT, Photomod, PCI OrthoEngine and Metashape's
//! PAT-B export: `.im` image coordinates, `.con` control points, `.ori` exterior orientations,
//! `.pro` project header. Read and written.
//!
//! Layouts (free-format ASCII, whitespace-separated; PCI "Using Pat-B in OrthoEngine", Agisoft
//! "Export cameras in PAT-B format"; the `.im`/`.con` details are the widely described form,
//! not a published specification):
//! - `.im`: per photo a header record `photo_id [camera_constant]`, then `point_id x y`
//!   records, image-centre origin, x right, y up, in the unit the `.pro` states (µm or mm);
//!   `-99` closes each photo block.
//! - `.con`: `point_id X Y Z` records, `-99` at the end.
//! - `.ori`: three records per photo: `photo_id X0 Y0 Z0` (`I16,16x,3F16.5`), then the
//!   rotation matrix a11 a12 a13 a21 a22 (`5F16.12`) and a23 a31 a32 a33 (`4F16.12`),
//!   camera → object for PAT-B's camera axes (x right, y up, z back), i.e. R_P^L of
//!   conventions.md row by row. The transpose question is settled by the round-trip
//!   reprojection test, not by a published statement.
//! - `.pro`: a project header; dgcal reads the image unit from a line naming `MICRON`/`UM`
//!   or `MM`/`MILLIMET`, and the camera from `CAMERA_ID`, `FOCAL_LENGTH_MM`,
//!   `PRINCIPAL_POINT_MM`, `FORMAT_MM` lines, which it also writes. A `.im` without a
//!   `.pro` stating its unit is refused (µm and mm differ by 1000).

use std::collections::BTreeMap;

use nalgebra::Matrix3;

use super::error::FormatError;
use super::parts::{
    CameraPart, ExposurePart, FlightParts, GroundPointPart, ImageXy, ObservationPart, Origin,
};
use super::text::{self, Delimiter, Line};
use crate::adjust::rotation::{angles as opk_angles, rotation as opk_rotation};
use crate::flight::{CameraDocument, FlightDocument, PointRole};

/// The unit of `.im` image coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageUnit {
    Micron,
    Millimetre,
}

impl ImageUnit {
    fn to_mm(self) -> f64 {
        match self {
            Self::Micron => 1e-3,
            Self::Millimetre => 1.0,
        }
    }
}

/// What a `.pro` says.
#[derive(Debug, Clone, PartialEq)]
pub struct Project {
    pub unit: Option<ImageUnit>,
    pub camera: Option<CameraPart>,
}

fn is_end(t: &str) -> bool {
    t == "-99" || t == "-99.0" || t == "-99."
}

/// Reads a `.pro` project header.
pub fn read_pro(file: &str, bytes: &[u8]) -> Result<Project, FormatError> {
    let text = text::as_text(file, bytes)?;
    let mut unit = None;
    let mut id = None;
    let mut focal = None;
    let mut pp = None;
    let mut format = None;
    let mut first_camera_line = 0;
    for line in text::lines(text, Delimiter::Whitespace, &['#', '!']) {
        let key = line.tokens[0].text.to_ascii_uppercase();
        let upper = line.text.to_ascii_uppercase();
        match key.as_str() {
            "CAMERA_ID" => {
                id = Some(line.get(file, 1, "the camera id")?.text.to_string());
                first_camera_line = line.number;
            }
            "FOCAL_LENGTH_MM" => focal = Some(line.number(file, 1, "the focal length (mm)")?),
            "PRINCIPAL_POINT_MM" => {
                pp = Some([
                    line.number(file, 1, "x0 (mm)")?,
                    line.number(file, 2, "y0 (mm)")?,
                ])
            }
            "FORMAT_MM" => {
                format = Some([
                    line.number(file, 1, "the format along x (mm)")?,
                    line.number(file, 2, "the format along y (mm)")?,
                ])
            }
            _ if upper.contains("MICRON") || upper.contains(" UM") || upper.contains("µM") => {
                unit = Some(ImageUnit::Micron)
            }
            _ if upper.contains("MILLIMET") || upper.contains(" MM") => {
                unit = Some(ImageUnit::Millimetre)
            }
            _ => {}
        }
    }
    let camera = match (id, focal, format) {
        (Some(id), Some(f), Some(format_mm)) => Some(CameraPart {
            document: CameraDocument {
                id,
                focal_length_mm: f,
                principal_point_mm: pp.unwrap_or([0.0, 0.0]),
                format_mm,
                ebner_b_mm: None,
            },
            pixels: None,
            origin: Origin {
                file: file.into(),
                line: first_camera_line,
            },
        }),
        (None, None, None) => None,
        _ => {
            return Err(FormatError::file(
                file,
                "a camera needs CAMERA_ID, FOCAL_LENGTH_MM and FORMAT_MM lines",
            ));
        }
    };
    Ok(Project { unit, camera })
}

/// Reads a `.im` file; `unit` from the `.pro`.
pub fn read_im(file: &str, bytes: &[u8], unit: ImageUnit) -> Result<FlightParts, FormatError> {
    let text = text::as_text(file, bytes)?;
    let mut parts = FlightParts::default();
    let mut photo: Option<String> = None;
    let mut seen: BTreeMap<(String, String), usize> = BTreeMap::new();
    for line in text::lines(text, Delimiter::Whitespace, &['#', '!']) {
        let first = line.tokens[0].text;
        if is_end(first) {
            photo = None;
            continue;
        }
        let Some(p) = &photo else {
            if line.tokens.len() > 2 {
                return Err(line.error(
                    file,
                    2,
                    "expected a photo header `photo_id [camera_constant]` (the previous block \
                     ends with -99)",
                ));
            }
            photo = Some(first.to_string());
            continue;
        };
        let x = line.number(file, 1, "the image x")?;
        let y = line.number(file, 2, "the image y")?;
        if line.tokens.len() > 3 {
            return Err(line.error(file, 3, "expected `point_id x y`, found more fields"));
        }
        if let Some(prev) = seen.insert((p.clone(), first.to_string()), line.number) {
            return Err(line.error(
                file,
                0,
                format!("point {first:?} measured twice in photo {p:?} (first on line {prev})"),
            ));
        }
        parts.observations.push(ObservationPart {
            exposure: p.clone(),
            point: first.to_string(),
            xy: ImageXy::Mm([x * unit.to_mm(), y * unit.to_mm()]),
            sigma_mm: None,
            origin: origin(file, &line),
        });
    }
    if photo.is_some() {
        parts
            .notes
            .push(format!("{file}: the last photo block has no closing -99"));
    }
    Ok(parts)
}

/// Reads a `.con` file as control points.
pub fn read_con(file: &str, bytes: &[u8]) -> Result<FlightParts, FormatError> {
    let text = text::as_text(file, bytes)?;
    let mut parts = FlightParts::default();
    for line in text::lines(text, Delimiter::Whitespace, &['#', '!']) {
        if is_end(line.tokens[0].text) {
            break;
        }
        parts.ground_points.push(GroundPointPart {
            id: line.tokens[0].text.to_string(),
            xyz: [
                line.number(file, 1, "X")?,
                line.number(file, 2, "Y")?,
                line.number(file, 3, "Z")?,
            ],
            sigma_m: None,
            role: PointRole::Control,
            origin: origin(file, &line),
        });
    }
    Ok(parts)
}

/// Reads a `.ori` file as exposures with positions and attitudes.
pub fn read_ori(file: &str, bytes: &[u8]) -> Result<FlightParts, FormatError> {
    let text = text::as_text(file, bytes)?;
    let lines: Vec<Line<'_>> = text::lines(text, Delimiter::Whitespace, &['#', '!'])
        .into_iter()
        .filter(|l| !is_end(l.tokens[0].text))
        .collect();
    let mut parts = FlightParts::default();
    for rec in lines.chunks(3) {
        let head = &rec[0];
        let (Some(r2), Some(r3)) = (rec.get(1), rec.get(2)) else {
            return Err(FormatError::text(
                file,
                head.number,
                head.text.chars().count() + 1,
                "expected two more records with the rotation matrix (a11 a12 a13 a21 a22 / a23 a31 a32 a33)",
            ));
        };
        let position = [
            head.number(file, 1, "X0")?,
            head.number(file, 2, "Y0")?,
            head.number(file, 3, "Z0")?,
        ];
        let mut a = [0.0; 9];
        for k in 0..5 {
            a[k] = r2.number(file, k, &format!("a{}{}", k / 3 + 1, k % 3 + 1))?;
        }
        for k in 0..4 {
            let j = k + 5;
            a[j] = r3.number(file, k, &format!("a{}{}", j / 3 + 1, j % 3 + 1))?;
        }
        let r = Matrix3::from_row_slice(&a);
        let orthogonality = (r * r.transpose() - Matrix3::identity()).abs().max();
        if orthogonality > 1e-6 || r.determinant() < 0.0 {
            return Err(FormatError::text(
                file,
                r2.number,
                1,
                format!("expected a rotation matrix; RRᵀ − I reaches {orthogonality:.1e}"),
            ));
        }
        parts.exposures.push(ExposurePart {
            id: head.tokens[0].text.to_string(),
            position: Some(position),
            attitude_rad: Some(opk_angles(&r)),
            origin: origin(file, head),
            ..Default::default()
        });
    }
    Ok(parts)
}

fn origin(file: &str, line: &Line<'_>) -> Origin {
    Origin {
        file: file.to_string(),
        line: line.number,
    }
}

/// The four PAT-B files of a document: (`.pro`, `.im`, `.con`, `.ori`). Image coordinates in
/// µm with 3 decimals, coordinates to 0.1 mm, matrices to 12 decimals. Photo ids must be
/// integers (the `.ori` writes them as `I16`).
pub struct PatbFiles {
    pub pro: String,
    pub im: String,
    pub con: String,
    pub ori: String,
}

/// Writes a document as PAT-B (`.ori` from the exposures' positions and attitudes).
pub fn write(doc: &FlightDocument) -> Result<PatbFiles, FormatError> {
    let c = &doc.camera;
    let pro = format!(
        "PROJECT {}\nIMAGE_UNITS MICRONS\nCAMERA_ID {}\nFOCAL_LENGTH_MM {}\nPRINCIPAL_POINT_MM {} {}\nFORMAT_MM {} {}\n",
        doc.flight_id,
        c.id,
        c.focal_length_mm,
        c.principal_point_mm[0],
        c.principal_point_mm[1],
        c.format_mm[0],
        c.format_mm[1]
    );
    let mut im = String::new();
    for e in &doc.exposures {
        let obs: Vec<_> = doc
            .observations
            .iter()
            .filter(|o| o.exposure == e.id)
            .collect();
        if obs.is_empty() {
            continue;
        }
        im.push_str(&format!("{:>16}{:>16.4}\n", e.id, c.focal_length_mm));
        for o in obs {
            im.push_str(&format!(
                "{:>16}{:>16.3}{:>16.3}\n",
                o.point,
                o.xy_mm[0] * 1e3,
                o.xy_mm[1] * 1e3
            ));
        }
        im.push_str(&format!("{:>16}\n", -99));
    }
    let mut con = String::new();
    for p in doc
        .ground_points
        .iter()
        .filter(|p| p.role == PointRole::Control)
    {
        con.push_str(&format!(
            "{:>16}{:>16.4}{:>16.4}{:>16.4}\n",
            p.id, p.xyz[0], p.xyz[1], p.xyz[2]
        ));
    }
    con.push_str(&format!("{:>16}\n", -99));
    let unit = doc.angle_unit.to_rad();
    let eo: Vec<_> = doc
        .exposures
        .iter()
        .filter_map(|e| Some((e.id.as_str(), e.position?, e.attitude?.map(|a| a * unit))))
        .collect();
    let ori = write_ori(&eo)?;
    Ok(PatbFiles { pro, im, con, ori })
}

/// A `.ori` of (photo id, X0, ω φ κ in radians) triples.
pub fn write_ori(eo: &[(&str, [f64; 3], [f64; 3])]) -> Result<String, FormatError> {
    let mut ori = String::new();
    for (id, x0, angles) in eo {
        if id.parse::<i64>().is_err() {
            return Err(FormatError::Usage(format!(
                "PAT-B .ori photo numbers are integers (I16): image id {id:?} is not"
            )));
        }
        let r = opk_rotation(*angles);
        ori.push_str(&format!(
            "{:>16}{:16}{:>16.5}{:>16.5}{:>16.5}\n",
            id, "", x0[0], x0[1], x0[2]
        ));
        ori.push_str(&format!(
            "{:>16.12}{:>16.12}{:>16.12}{:>16.12}{:>16.12}\n",
            r[(0, 0)],
            r[(0, 1)],
            r[(0, 2)],
            r[(1, 0)],
            r[(1, 1)]
        ));
        ori.push_str(&format!(
            "{:>16.12}{:>16.12}{:>16.12}{:>16.12}\n",
            r[(1, 2)],
            r[(2, 0)],
            r[(2, 1)],
            r[(2, 2)]
        ));
    }
    ori.push_str(&format!("{:>16}\n", -99));
    Ok(ori)
}
