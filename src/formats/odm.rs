//! OpenDroneMap / OpenSfM `gcp_list.txt` (OpenDroneMap docs `source/gcp.rst`; OpenSfM
//! `opensfm/io.py`): line 1 the projection (`EPSG:xxxx`, a PROJ string, `WGS84 UTM 32N`,
//! `WGS84` / `WGS84 longlat`), then `geo_x geo_y geo_z im_x im_y image_name [gcp_name]
//! [extras…]`, tab- or space-separated, `#` comments. Pixels on the original image with integer
//! coordinates at pixel centres (OpenSfM normalises `(x + 0.5 − w/2)/max(w, h)`), so dgcal's
//! corner-origin pixel is `im_x + 0.5`. A geographic header's coordinates are lon, lat; a file
//! whose first coordinate is in [−90, 90] everywhere and second outside it has been seen
//! (ODM's `copr` sample writes latitude first under `WGS84 longlat`) and is refused as
//! ambiguous with the line that shows it, not silently swapped.

use std::collections::BTreeMap;

use super::error::FormatError;
use super::parts::{FlightParts, GroundPointPart, ImageXy, ObservationPart, Origin};
use super::text::{self, Delimiter};
use crate::flight::{FrameDocument, PointRole};

/// The CRS a `gcp_list.txt` header names, as `frame.crs` takes it.
pub fn header_crs(file: &str, header: &str) -> Result<String, FormatError> {
    let h = header.trim();
    if h.starts_with("EPSG:") || h.starts_with('+') {
        return Ok(h.to_string());
    }
    let words: Vec<&str> = h.split_whitespace().collect();
    match words.as_slice() {
        ["WGS84"] | ["WGS84", "longlat"] | ["WGS84", "lonlat"] => Ok("EPSG:4326".into()),
        ["WGS84", "UTM", zone] => {
            let (number, hemisphere) = zone.split_at(zone.len().saturating_sub(1));
            let z: u32 = number.parse().map_err(|_| bad_header(file, h))?;
            match (hemisphere, z) {
                ("N" | "n", 1..=60) => Ok(format!("EPSG:{}", 32600 + z)),
                ("S" | "s", 1..=60) => Ok(format!("EPSG:{}", 32700 + z)),
                _ => Err(bad_header(file, h)),
            }
        }
        _ => Err(bad_header(file, h)),
    }
}

fn bad_header(file: &str, h: &str) -> FormatError {
    FormatError::text(
        file,
        1,
        1,
        format!(
            "expected a projection (EPSG:n, a PROJ string, `WGS84 UTM 32N`, `WGS84`), found {h:?}"
        ),
    )
}

/// Reads a `gcp_list.txt`: control points (one per `gcp_name`, or per coordinate triple where
/// names are missing) and their pixel measurements.
pub fn read(file: &str, bytes: &[u8]) -> Result<FlightParts, FormatError> {
    let text = text::as_text(file, bytes)?;
    let lines = text::lines(text, Delimiter::Whitespace, &['#']);
    let Some(header) = lines.first() else {
        return Err(FormatError::file(
            file,
            "expected a projection line, found an empty file",
        ));
    };
    let crs = header_crs(file, header.text)?;
    let geographic = crs == "EPSG:4326";
    let mut parts = FlightParts::default();
    let mut points: BTreeMap<String, (usize, [f64; 3])> = BTreeMap::new();
    for line in &lines[1..] {
        let xyz = [
            line.number(file, 0, "geo_x")?,
            line.number(file, 1, "geo_y")?,
            match line.get(file, 2, "geo_z")?.text {
                "NaN" | "nan" => {
                    return Err(line.error(
                        file,
                        2,
                        "geo_z is NaN: a control point needs its height",
                    ));
                }
                _ => line.number(file, 2, "geo_z")?,
            },
        ];
        if geographic && xyz[0].abs() <= 90.0 && xyz[1].abs() > 90.0 {
            return Err(line.error(
                file,
                0,
                "a geographic header takes longitude first, but this looks like latitude, \
                 longitude: refused as ambiguous; fix the header or the column order",
            ));
        }
        let col = line.number(file, 3, "im_x (pixels)")?;
        let row = line.number(file, 4, "im_y (pixels)")?;
        let image = line.get(file, 5, "the image name")?.text.to_string();
        let name = match line.tokens.get(6) {
            Some(t) => t.text.to_string(),
            None => format!("{:.3}_{:.3}_{:.3}", xyz[0], xyz[1], xyz[2]),
        };
        match points.get(&name) {
            Some((first, known)) if known != &xyz => {
                return Err(line.error(
                    file,
                    6,
                    format!("point {name:?} has other coordinates on line {first}"),
                ));
            }
            Some(_) => {}
            None => {
                points.insert(name.clone(), (line.number, xyz));
                parts.ground_points.push(GroundPointPart {
                    id: name.clone(),
                    xyz,
                    sigma_m: None,
                    role: PointRole::Control,
                    origin: Origin {
                        file: file.into(),
                        line: line.number,
                    },
                });
            }
        }
        parts.observations.push(ObservationPart {
            exposure: image,
            point: name,
            // Pixel-centre integers → corner origin.
            xy: ImageXy::Pixel([col + 0.5, row + 0.5]),
            sigma_mm: None,
            origin: Origin {
                file: file.into(),
                line: line.number,
            },
        });
    }
    parts.frame = Some(FrameDocument {
        crs,
        heights: None,
        geoid_undulation_m: None,
        attitude: None,
        imu_to_camera: None,
    });
    Ok(parts)
}

/// Writes the control points and their measurements of `doc` as a `gcp_list.txt` with the
/// header `crs`; pixels through `grid` (centre-integer convention), 3 decimals.
pub fn write(
    doc: &crate::flight::FlightDocument,
    crs: &str,
    grid: &super::parts::PixelGrid,
) -> String {
    let mut out = format!("{crs}\n");
    let points: BTreeMap<&str, &crate::flight::GroundPointDocument> = doc
        .ground_points
        .iter()
        .filter(|p| p.role == PointRole::Control)
        .map(|p| (p.id.as_str(), p))
        .collect();
    for o in &doc.observations {
        let Some(p) = points.get(o.point.as_str()) else {
            continue;
        };
        let px = grid.to_pixel(o.xy_mm);
        out.push_str(&format!(
            "{:.4} {:.4} {:.4} {:.3} {:.3} {} {}\n",
            p.xyz[0],
            p.xyz[1],
            p.xyz[2],
            px[0] - 0.5,
            px[1] - 0.5,
            o.exposure,
            p.id
        ));
    }
    out
}
