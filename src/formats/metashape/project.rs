//! Metashape / PhotoScan project document `doc.xml` (inside a `.psz` zip, or alone):
//! sensors with calibration, cameras with their adjusted transforms and references, markers
//! with reference coordinates and accuracies, and the markers' image locations.
//!
//! Layout (the SXB project `shared/external/sxb/sxb.psz.doc.xml`, PhotoScan 1.2; DBAT
//! `loadpsz.m`):
//! `document[version]/chunks/chunk/{sensors/sensor, cameras/camera, markers/marker,
//! frames/frame/markers/marker/location, transform, settings}`.
//! - A camera's `<transform>` is 16 numbers, row-major, camera → chunk frame with computer-
//!   vision camera axes (x right, y down, z forward); the chunk `<transform>` (rotation R,
//!   translation t, scale s) maps the chunk frame into the reference frame, `X = s·R·x + t`.
//!   So the perspective centre is `s·R·T[0..3, 3] + t` and `R_P^L = R·T[0..3, 0..3]·diag(1, −1, −1)`.
//! - Marker `<reference x y z sxy sz enabled>`: enabled markers become control points, disabled
//!   ones check points; marker locations `x y` are pixels with the origin at the image's top-left
//!   corner (unverified half-pixel question: module doc of [`super::calibration`]).
//! - Settings `accuracy_projections` is the marker measurement σ in pixels, `accuracy_markers`
//!   the default marker σ (m) (DBAT `loadpsz.m`, `getdefstd`).
//! - The calibration: `class="adjusted"` if present, else `initial`; both conventions.
//!   Measurements are freed of Metashape's distortion (ideal pinhole pixels) because a flight
//!   document carries no distortion model: dgcal then estimates the deviations from it.
//! - Image ids are the camera labels without an image extension (`8811.jpg` → `8811`).

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Vector3};
use roxmltree::{Document, Node};

use super::super::error::FormatError;
use super::super::parts::{
    CameraPart, ExposurePart, FlightParts, GroundPointPart, ImageXy, ObservationPart, Origin,
};
use super::super::xml;
use super::calibration::MetashapeCalibration;
use super::zip;
use crate::adjust::rotation::angles as opk_angles;
use crate::flight::{FrameDocument, PointRole};

/// Choices a project file leaves open.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ProjectOptions {
    /// The chunk label, where the project has several.
    pub chunk: Option<String>,
    /// Use the cameras' `<reference>` positions as GNSS observations (default yes).
    pub ignore_camera_references: bool,
}

/// PhotoScan's own adjusted camera in the reference frame.
#[derive(Debug, Clone, PartialEq)]
pub struct AdjustedCamera {
    pub id: String,
    pub position: [f64; 3],
    /// ω, φ, κ (radians) of R_P^L.
    pub attitude_rad: [f64; 3],
}

/// What a project gives: the flight parts and PhotoScan's adjusted cameras.
#[derive(Debug, Clone, PartialEq)]
pub struct Project {
    pub parts: FlightParts,
    pub adjusted: Vec<AdjustedCamera>,
    pub calibration: MetashapeCalibration,
    pub version: String,
}

const IMAGE_EXTENSIONS: [&str; 8] = [
    ".jpg", ".jpeg", ".tif", ".tiff", ".png", ".JPG", ".TIF", ".JPEG",
];

fn image_id(label: &str) -> String {
    IMAGE_EXTENSIONS
        .iter()
        .find_map(|e| label.strip_suffix(e))
        .unwrap_or(label)
        .to_string()
}

/// Reads a project: `.psz` (zip) or `doc.xml`.
pub fn read_project(
    file: &str,
    bytes: &[u8],
    options: &ProjectOptions,
) -> Result<Project, FormatError> {
    let unzipped;
    let bytes = if zip::is_zip(bytes) {
        unzipped = zip::entry(file, bytes, "doc.xml")?;
        &unzipped[..]
    } else {
        bytes
    };
    let text = super::super::text::as_text(file, bytes)?;
    let doc = xml::parse(file, text)?;
    read_document(file, &doc, options)
}

fn read_document(
    file: &str,
    doc: &Document<'_>,
    options: &ProjectOptions,
) -> Result<Project, FormatError> {
    let root = doc.root_element();
    if root.tag_name().name() != "document" {
        return Err(xml::error(
            file,
            doc,
            root,
            "expected the root element <document> of a Metashape project",
        ));
    }
    let version = root.attribute("version").unwrap_or("").to_string();
    let chunks_el = xml::required(file, doc, root, "chunks")?;
    let chunks: Vec<_> = xml::children(chunks_el, "chunk").collect();
    let chunk = match (&options.chunk, chunks.as_slice()) {
        (None, [one]) => *one,
        (None, []) => return Err(xml::error(file, doc, chunks_el, "expected a <chunk>")),
        (None, _) => {
            return Err(xml::error(
                file,
                doc,
                chunks_el,
                format!("{} chunks: say which one (--chunk LABEL)", chunks.len()),
            ));
        }
        (Some(label), _) => *chunks
            .iter()
            .find(|c| c.attribute("label") == Some(label.as_str()))
            .ok_or_else(|| {
                xml::error(
                    file,
                    doc,
                    chunks_el,
                    format!("expected a chunk labelled {label:?}"),
                )
            })?,
    };
    let settings = settings(chunk);
    let (rc, tc, sc) = chunk_transform(file, doc, chunk)?;

    // Sensor and calibration: one camera per flight.
    let sensors_el = xml::required(file, doc, chunk, "sensors")?;
    let sensors: Vec<_> = xml::children(sensors_el, "sensor").collect();
    let [sensor] = sensors.as_slice() else {
        return Err(xml::error(
            file,
            doc,
            sensors_el,
            format!(
                "expected one sensor (a flight has one camera), found {}",
                sensors.len()
            ),
        ));
    };
    let sensor = *sensor;
    let mut pixel_mm = None;
    for p in xml::children(sensor, "property") {
        if p.attribute("name") == Some("pixel_width") {
            pixel_mm = xml::attr_f64(file, doc, p, "value")?;
        }
    }
    let pixel_mm = pixel_mm.ok_or_else(|| {
        xml::error(
            file,
            doc,
            sensor,
            "expected <property name=\"pixel_width\">: the pixel size (mm)",
        )
    })?;
    let cals: Vec<_> = xml::children(sensor, "calibration").collect();
    let cal_el = cals
        .iter()
        .find(|c| c.attribute("class") == Some("adjusted"))
        .or_else(|| {
            cals.iter()
                .find(|c| c.attribute("class") == Some("initial"))
        })
        .or(cals.first())
        .ok_or_else(|| xml::error(file, doc, sensor, "expected a <calibration>"))?;
    let calibration = MetashapeCalibration::from_element(file, doc, *cal_el)?;
    let sensor_label = sensor.attribute("label").unwrap_or("metashape-sensor");
    let (camera_doc, grid) = calibration.camera(sensor_label, pixel_mm);
    let mut parts = FlightParts {
        camera: Some(CameraPart {
            document: camera_doc,
            pixels: Some(grid),
            origin: origin(file, doc, *cal_el),
        }),
        ..Default::default()
    };
    if calibration.has_distortion() {
        parts.notes.push(format!(
            "{file}: marker locations freed of Metashape's {} calibration (k, p, b1, b2)",
            cal_el.attribute("class").unwrap_or("")
        ));
    }

    // Cameras.
    let mut camera_ids: BTreeMap<String, String> = BTreeMap::new();
    let mut adjusted = Vec::new();
    let cameras_el = xml::required(file, doc, chunk, "cameras")?;
    let accuracy_cameras = settings.get("accuracy_cameras").copied();
    for cam in xml::children(cameras_el, "camera") {
        let key = xml::attr(file, doc, cam, "id")?.to_string();
        let label = xml::attr(file, doc, cam, "label")?;
        let id = image_id(label);
        camera_ids.insert(key, id.clone());
        if cam.attribute("enabled") == Some("false") {
            continue;
        }
        let mut exposure = ExposurePart {
            id: id.clone(),
            origin: origin(file, doc, cam),
            ..Default::default()
        };
        if let Some(t) = xml::child(cam, "transform") {
            let v = xml::numbers(file, doc, t, 16)?;
            let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
            let c = Vector3::new(v[3], v[7], v[11]);
            let world = rc * c * sc + tc;
            let r_world = rc * r * Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
            adjusted.push(AdjustedCamera {
                id: id.clone(),
                position: [world[0], world[1], world[2]],
                attitude_rad: opk_angles(&r_world),
            });
        }
        if let Some(reference) =
            xml::child(cam, "reference").filter(|_| !options.ignore_camera_references)
        {
            if reference.attribute("enabled") != Some("false") {
                let get = |n: &str| xml::attr_f64(file, doc, reference, n);
                if let (Some(x), Some(y), Some(z)) = (get("x")?, get("y")?, get("z")?) {
                    exposure.position = Some([x, y, z]);
                    let sxyz = get("sxyz")?;
                    let s = [
                        get("sx")?.or(sxyz).or(accuracy_cameras),
                        get("sy")?.or(sxyz).or(accuracy_cameras),
                        get("sz")?.or(sxyz).or(accuracy_cameras),
                    ];
                    if let [Some(a), Some(b), Some(c)] = s {
                        exposure.sigma_position_m = Some([a, b, c]);
                    }
                }
            }
        }
        parts.exposures.push(exposure);
    }

    // Markers with references.
    let mut marker_ids: BTreeMap<String, String> = BTreeMap::new();
    let accuracy_markers = settings.get("accuracy_markers").copied();
    if let Some(markers_el) = xml::child(chunk, "markers") {
        for m in xml::children(markers_el, "marker") {
            let key = xml::attr(file, doc, m, "id")?.to_string();
            let label = m.attribute("label").unwrap_or(&key).to_string();
            marker_ids.insert(key, label.clone());
            let Some(r) = xml::child(m, "reference") else {
                continue;
            };
            let get = |n: &str| xml::attr_f64(file, doc, r, n);
            let (Some(x), Some(y), Some(z)) = (get("x")?, get("y")?, get("z")?) else {
                return Err(xml::error(file, doc, r, "expected attributes x, y and z"));
            };
            let sxy = get("sxy")?.or(accuracy_markers);
            let sz = get("sz")?.or(accuracy_markers);
            parts.ground_points.push(GroundPointPart {
                id: label,
                xyz: [x, y, z],
                sigma_m: match (sxy, sz) {
                    (Some(a), Some(b)) => Some([a, a, b]),
                    _ => None,
                },
                role: if r.attribute("enabled") == Some("false") {
                    PointRole::Check
                } else {
                    PointRole::Control
                },
                origin: origin(file, doc, r),
            });
        }
    }

    // Marker image locations (the first frame: frame cameras have one).
    if let Some(frame) = xml::child(chunk, "frames").and_then(|f| xml::child(f, "frame")) {
        if let Some(markers) = xml::child(frame, "markers") {
            for m in xml::children(markers, "marker") {
                let key = xml::attr(file, doc, m, "marker_id")?;
                let point = marker_ids.get(key).cloned().ok_or_else(|| {
                    xml::error(
                        file,
                        doc,
                        m,
                        format!("marker_id {key} is not among the chunk's markers"),
                    )
                })?;
                for loc in xml::children(m, "location") {
                    if loc.attribute("valid") == Some("false") {
                        continue;
                    }
                    let cam = xml::attr(file, doc, loc, "camera_id")?;
                    let exposure = camera_ids.get(cam).cloned().ok_or_else(|| {
                        xml::error(
                            file,
                            doc,
                            loc,
                            format!("camera_id {cam} is not among the chunk's cameras"),
                        )
                    })?;
                    let (Some(u), Some(v)) = (
                        xml::attr_f64(file, doc, loc, "x")?,
                        xml::attr_f64(file, doc, loc, "y")?,
                    ) else {
                        return Err(xml::error(
                            file,
                            doc,
                            loc,
                            "expected attributes x and y (pixels)",
                        ));
                    };
                    let px = if calibration.has_distortion() {
                        calibration.ideal_pixel(u, v)
                    } else {
                        [u, v]
                    };
                    parts.observations.push(ObservationPart {
                        exposure,
                        point: point.clone(),
                        xy: ImageXy::Pixel(px),
                        sigma_mm: None,
                        origin: origin(file, doc, loc),
                    });
                }
            }
        }
    }
    if let Some(px) = settings.get("accuracy_projections") {
        parts.sigma_image_mm = Some(px * pixel_mm);
    }
    if let Some(crs) = chunk_crs(chunk) {
        parts.frame = Some(FrameDocument {
            crs,
            heights: None,
            geoid_undulation_m: None,
            attitude: None,
            imu_to_camera: None,
        });
    }
    Ok(Project {
        parts,
        adjusted,
        calibration,
        version,
    })
}

fn origin(file: &str, doc: &Document<'_>, node: Node<'_, '_>) -> Origin {
    Origin {
        file: format!("{file} ({})", xml::path(node)),
        line: doc.text_pos_at(node.range().start).row as usize,
    }
}

fn settings(chunk: Node<'_, '_>) -> BTreeMap<String, f64> {
    xml::child(chunk, "settings")
        .map(|s| {
            xml::children(s, "property")
                .filter_map(|p| {
                    Some((
                        p.attribute("name")?.to_string(),
                        p.attribute("value")?.parse().ok()?,
                    ))
                })
                .collect()
        })
        .unwrap_or_default()
}

fn chunk_transform(
    file: &str,
    doc: &Document<'_>,
    chunk: Node<'_, '_>,
) -> Result<(Matrix3<f64>, Vector3<f64>, f64), FormatError> {
    let Some(t) = xml::child(chunk, "transform") else {
        return Ok((Matrix3::identity(), Vector3::zeros(), 1.0));
    };
    let r = match xml::child(t, "rotation") {
        Some(n) => Matrix3::from_row_slice(&xml::numbers(file, doc, n, 9)?),
        None => Matrix3::identity(),
    };
    let tr = match xml::child(t, "translation") {
        Some(n) => Vector3::from_row_slice(&xml::numbers(file, doc, n, 3)?),
        None => Vector3::zeros(),
    };
    let s = match xml::child(t, "scale") {
        Some(n) => xml::numbers(file, doc, n, 1)?[0],
        None => 1.0,
    };
    Ok((r, tr, s))
}

/// `EPSG:n` from the chunk's `<reference>` WKT (its last AUTHORITY), where it has one.
fn chunk_crs(chunk: Node<'_, '_>) -> Option<String> {
    let wkt = xml::child(chunk, "reference")?.text()?;
    let at = wkt.rfind("AUTHORITY[\"EPSG\",\"")?;
    let rest = &wkt[at + 18..];
    let code: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    (!code.is_empty()).then(|| format!("EPSG:{code}"))
}
