//! From bytes to a validated [`Flight`]: every refusal names its JSON pointer.

use foldhash::{HashMap, HashMapExt};

use chrono::NaiveDate;
use serde::{Deserialize, Serialize};

use super::document::{AdjustmentDocument, FlightDocument, FrameDocument, SelfCalibrationSpec};
use super::error::FlightError;
use super::model::{
    Camera, Exposure, Flight, GroundPoint, ImageObservation, PointRole, PriorSigmas,
};
use super::options::{AdjustmentOptions, BoresightMode, SelfCalibrationChoice, SelfCalibrationSet};
use crate::parameters::self_calibration_names as parameter_names;

/// The one format string this parser accepts.
pub const FORMAT: &str = "dgcal.flight/1";

/// What a flight falls back on where it is silent: the installation's settings, then the
/// service's configuration.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FlightDefaults {
    pub priors: PriorSigmas,
    pub adjustment: AdjustmentDocument,
    /// The installation's default `frame`; a document's own wins.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<FrameDocument>,
}

/// Parses the wire format; a syntax or type error names the pointer where it occurred.
pub fn parse_document(bytes: &[u8]) -> Result<FlightDocument, FlightError> {
    tracing::debug_span!("shape").in_scope(|| super::shape::objects_only(bytes))?;
    // Without path tracking first (a 1000-image block's 400k observations parse in little over
    // half the time); only a refused document is parsed again to say where.
    let mut de = serde_json::Deserializer::from_slice(bytes);
    if let Ok(doc) = FlightDocument::deserialize(&mut de) {
        return Ok(doc);
    }
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    let doc: FlightDocument = serde_path_to_error::deserialize(de).map_err(|e| {
        let pointer = path_to_pointer(e.path());
        FlightError::Malformed {
            pointer,
            message: e.inner().to_string(),
        }
    })?;
    Ok(doc)
}

/// The first observation (in document order) that repeats an earlier one's exposure and
/// point. The observations are grouped by point (a counting sort) and each point's few
/// exposures sorted: linear in the observations, where a hash set of all pairs costs a cache
/// miss per observation of a mission block.
fn first_repeated_pair(observations: &[ImageObservation], n_points: usize) -> Option<usize> {
    let mut start = vec![0usize; n_points + 1];
    for o in observations {
        start[o.point + 1] += 1;
    }
    for p in 0..n_points {
        start[p + 1] += start[p];
    }
    let mut next = start.clone();
    let mut by_point = vec![0usize; observations.len()];
    for (i, o) in observations.iter().enumerate() {
        by_point[next[o.point]] = i;
        next[o.point] += 1;
    }
    let mut first: Option<usize> = None;
    let mut pairs: Vec<(usize, usize)> = Vec::new();
    for p in 0..n_points {
        pairs.clear();
        pairs.extend(
            by_point[start[p]..start[p + 1]]
                .iter()
                .map(|&i| (observations[i].exposure, i)),
        );
        pairs.sort_unstable();
        // Within a run of one exposure the second entry is its first repeat.
        for w in pairs.windows(2) {
            if w[0].0 == w[1].0 && first.is_none_or(|f| w[1].1 < f) {
                first = Some(w[1].1);
            }
        }
    }
    first
}

/// Parses and validates in one step.
pub fn parse_flight(bytes: &[u8], defaults: &FlightDefaults) -> Result<Flight, FlightError> {
    validate_document(&parse_document(bytes)?, defaults)
}

/// RFC 6901 pointer of a serde path (`exposures[3].position` → `/exposures/3/position`).
pub fn path_to_pointer(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut out = String::new();
    for seg in path.iter() {
        match seg {
            Segment::Seq { index } => out.push_str(&format!("/{index}")),
            Segment::Map { key } => {
                out.push('/');
                out.push_str(&key.replace('~', "~0").replace('/', "~1"));
            }
            Segment::Enum { .. } | Segment::Unknown => {}
        }
    }
    out
}

/// What [`safe_id`] accepts, for messages.
pub const SAFE_ID_RULE: &str =
    "1–128 characters of A–Z, a–z, 0–9, '-', '_', '.', '+', starting with a letter or digit";

/// What [`parse_day`] accepts, for messages.
pub const DAY_RULE: &str = "a day YYYY-MM-DD with a year in 1900–2999";

/// An id that is safe as a file name and a path segment everywhere (exports, `--out DIR`):
/// 1–128 of `A–Z a–z 0–9 - _ . +`, starting with a letter or digit (so never `.`, `..`, a
/// hidden file or an option).
pub fn safe_id(value: &str) -> bool {
    value.len() <= 128
        && value
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphanumeric())
        && value
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.+".contains(c))
}

/// A day as flight-v1.md writes it: exactly `YYYY-MM-DD`, year 1900–2999 (days are also
/// sorted as text, which only this fixed form keeps in order).
pub fn parse_day(text: &str) -> Option<NaiveDate> {
    let b = text.as_bytes();
    let digits = |r: std::ops::Range<usize>| b[r].iter().all(u8::is_ascii_digit);
    if b.len() != 10
        || b[4] != b'-'
        || b[7] != b'-'
        || !digits(0..4)
        || !digits(5..7)
        || !digits(8..10)
    {
        return None;
    }
    let day = NaiveDate::parse_from_str(text, "%Y-%m-%d").ok()?;
    (1900..=2999)
        .contains(&chrono::Datelike::year(&day))
        .then_some(day)
}

// The pointers are built only for an error: a flight has thousands of values.
fn finite<const N: usize>(
    v: &[f64; N],
    pointer: impl FnOnce() -> String,
) -> Result<(), FlightError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(FlightError::invalid(pointer(), "must be finite numbers"))
    }
}

fn positive<const N: usize>(
    v: &[f64; N],
    pointer: impl FnOnce() -> String,
) -> Result<(), FlightError> {
    if v.iter().all(|x| x.is_finite() && *x > 0.0) {
        Ok(())
    } else {
        Err(FlightError::invalid(
            pointer(),
            "every sigma must be a finite number > 0",
        ))
    }
}

/// Applies the rules of flight-v1.md and converts to radians and indices.
pub fn validate_document(
    doc: &FlightDocument,
    defaults: &FlightDefaults,
) -> Result<Flight, FlightError> {
    if doc.format != FORMAT {
        return Err(FlightError::invalid(
            "/format",
            format!("must be \"{FORMAT}\""),
        ));
    }
    super::plausibility::check(doc)?;
    for (value, pointer) in [
        (&doc.installation, "/installation"),
        (&doc.flight_id, "/flight_id"),
    ] {
        if !safe_id(value) {
            return Err(FlightError::invalid(
                pointer,
                format!("must be {SAFE_ID_RULE} (it names files and paths)"),
            ));
        }
    }
    if let Some(earlier) = &doc.supersedes {
        if !safe_id(earlier) {
            return Err(FlightError::invalid(
                "/supersedes",
                format!("must be the flight_id of an earlier flight: {SAFE_ID_RULE}"),
            ));
        }
        if *earlier == doc.flight_id {
            return Err(FlightError::invalid(
                "/supersedes",
                "names this flight itself: a corrected document goes under a new flight_id",
            ));
        }
    }
    let day = parse_day(&doc.day)
        .ok_or_else(|| FlightError::invalid("/day", format!("must be {DAY_RULE}")))?;
    let to_rad = doc.angle_unit.to_rad();

    let cam = &doc.camera;
    if !(cam.focal_length_mm.is_finite() && cam.focal_length_mm > 0.0) {
        return Err(FlightError::invalid(
            "/camera/focal_length_mm",
            "must be > 0",
        ));
    }
    finite(&cam.principal_point_mm, || {
        "/camera/principal_point_mm".into()
    })?;
    positive(&cam.format_mm, || "/camera/format_mm".into())
        .map_err(|_| FlightError::invalid("/camera/format_mm", "both extents must be > 0"))?;
    let ebner_b_mm = match cam.ebner_b_mm {
        Some(b) if b.is_finite() && b > 0.0 => b,
        Some(_) => return Err(FlightError::invalid("/camera/ebner_b_mm", "must be > 0")),
        None => 0.4 * cam.format_mm[0].max(cam.format_mm[1]),
    };
    let camera = Camera {
        id: cam.id.clone(),
        focal_length_mm: cam.focal_length_mm,
        principal_point_mm: cam.principal_point_mm,
        format_mm: cam.format_mm,
        ebner_b_mm,
    };

    if doc.exposures.is_empty() {
        return Err(FlightError::invalid(
            "/exposures",
            "needs at least one exposure",
        ));
    }
    // Randomly seeded (foldhash), not Fx: the ids are the poster's choice, and colliding ones
    // must not make a document's validation quadratic. Keyed by the document's own strings,
    // no copy per row.
    let mut exposure_index = HashMap::with_capacity(doc.exposures.len());
    let mut exposures = Vec::with_capacity(doc.exposures.len());
    for (i, e) in doc.exposures.iter().enumerate() {
        let p = |field: &str| format!("/exposures/{i}{field}");
        if e.id.is_empty() {
            return Err(FlightError::invalid(p("/id"), "must not be empty"));
        }
        if exposure_index.insert(e.id.as_str(), i).is_some() {
            return Err(FlightError::invalid(
                p("/id"),
                format!("duplicate exposure id {:?}", e.id),
            ));
        }
        if !e.time_s.is_finite() {
            return Err(FlightError::invalid(p("/time_s"), "must be finite"));
        }
        if let Some(pos) = &e.position {
            finite(pos, || p("/position"))?;
        }
        if let Some(att) = &e.attitude {
            finite(att, || p("/attitude"))?;
        }
        let sigma_position_m = e.sigma_position_m.unwrap_or(defaults.priors.position_m);
        positive(&sigma_position_m, || p("/sigma_position_m"))?;
        let sigma_attitude_rad = match e.sigma_attitude {
            Some(s) => {
                positive(&s, || p("/sigma_attitude"))?;
                s.map(|v| v * to_rad)
            }
            None => defaults.priors.attitude_rad,
        };
        exposures.push(Exposure {
            id: e.id.clone(),
            strip: e.strip.clone(),
            time_s: e.time_s,
            position: e.position,
            attitude_rad: e.attitude.map(|a| a.map(|v| v * to_rad)),
            sigma_position_m,
            sigma_attitude_rad,
            position_covariance: None,
            attitude_covariance: None,
        });
    }

    let mut point_index: HashMap<&str, usize> = HashMap::new();
    let mut points = Vec::new();
    for (i, g) in doc.ground_points.iter().enumerate() {
        let p = |field: &str| format!("/ground_points/{i}{field}");
        if g.id.is_empty() {
            return Err(FlightError::invalid(p("/id"), "must not be empty"));
        }
        if point_index.insert(g.id.as_str(), points.len()).is_some() {
            return Err(FlightError::invalid(
                p("/id"),
                format!("duplicate ground point id {:?}", g.id),
            ));
        }
        finite(&g.xyz, || p("/xyz"))?;
        match (g.role, g.sigma_m) {
            (PointRole::Control, None) => {
                return Err(FlightError::invalid(
                    p("/sigma_m"),
                    "a control point needs sigma_m",
                ));
            }
            (_, Some(s)) => positive(&s, || p("/sigma_m"))?,
            (PointRole::Check, None) => {}
        }
        points.push(GroundPoint {
            id: g.id.clone(),
            role: Some(g.role),
            xyz: Some(g.xyz),
            sigma_m: g.sigma_m,
            covariance_m2: None,
            xyz_document: None,
        });
    }

    if doc.observations.is_empty() {
        return Err(FlightError::invalid(
            "/observations",
            "needs image observations",
        ));
    }
    if let Some(s) = doc.sigma_image_mm {
        if !(s.is_finite() && s > 0.0) {
            return Err(FlightError::invalid("/sigma_image_mm", "must be > 0"));
        }
    }
    let mut observations = Vec::with_capacity(doc.observations.len());
    for (i, o) in doc.observations.iter().enumerate() {
        let p = |field: &str| format!("/observations/{i}{field}");
        let Some(&exposure) = exposure_index.get(o.exposure.as_str()) else {
            return Err(FlightError::invalid(
                p("/exposure"),
                format!("no exposure {:?} in /exposures", o.exposure),
            ));
        };
        if o.point.is_empty() {
            return Err(FlightError::invalid(p("/point"), "must not be empty"));
        }
        let point = *point_index.entry(o.point.as_str()).or_insert_with(|| {
            points.push(GroundPoint {
                id: o.point.to_string(),
                role: None,
                xyz: None,
                sigma_m: None,
                covariance_m2: None,
                xyz_document: None,
            });
            points.len() - 1
        });
        finite(&o.xy_mm, || p("/xy_mm"))?;
        let sigma_mm = match (o.sigma_mm, doc.sigma_image_mm) {
            (Some(s), _) if s.is_finite() && s > 0.0 => s,
            (Some(_), _) => {
                return Err(FlightError::invalid(p("/sigma_mm"), "must be > 0"));
            }
            (None, Some(s)) => s,
            (None, None) => {
                return Err(FlightError::invalid(
                    "/sigma_image_mm",
                    format!("required: observation {i} has no sigma_mm of its own"),
                ));
            }
        };
        observations.push(ImageObservation {
            exposure,
            point,
            xy_mm: o.xy_mm,
            sigma_mm,
        });
    }

    if let Some(i) = first_repeated_pair(&observations, points.len()) {
        let o = &doc.observations[i];
        return Err(FlightError::invalid(
            format!("/observations/{i}/point"),
            format!(
                "point {:?} is measured twice in exposure {:?}",
                o.point, o.exposure
            ),
        ));
    }

    let options = resolve_options(doc, defaults, to_rad)?;
    let mut flight = Flight {
        installation: doc.installation.clone(),
        flight_id: doc.flight_id.clone(),
        day,
        angle_unit: doc.angle_unit,
        camera,
        exposures,
        points,
        observations,
        options,
        frame: None,
    };
    if let Some(frame) = doc.frame.as_ref().or(defaults.frame.as_ref()) {
        super::frame::apply(doc, frame, &mut flight)?;
    }
    Ok(flight)
}

/// Merges the document's `adjustment` over the defaults, field by field.
pub fn merge_adjustment(
    doc: &AdjustmentDocument,
    fallback: &AdjustmentDocument,
) -> AdjustmentDocument {
    AdjustmentDocument {
        self_calibration: doc
            .self_calibration
            .clone()
            .or_else(|| fallback.self_calibration.clone()),
        position_offsets: doc.position_offsets.or(fallback.position_offsets),
        position_drift: doc.position_drift.or(fallback.position_drift),
        attitude_drift: doc.attitude_drift.or(fallback.attitude_drift),
        attitude_offsets: doc.attitude_offsets.or(fallback.attitude_offsets),
        boresight: doc.boresight.or(fallback.boresight),
        boresight_value: doc.boresight_value.or(fallback.boresight_value),
        lever_arm: doc.lever_arm.or(fallback.lever_arm),
        snooping: doc.snooping.or(fallback.snooping),
        robust: doc.robust.or(fallback.robust),
        significance_level: doc.significance_level.or(fallback.significance_level),
        eliminate_insignificant: doc
            .eliminate_insignificant
            .or(fallback.eliminate_insignificant),
        variance_components: doc.variance_components.or(fallback.variance_components),
        max_iterations: doc.max_iterations.or(fallback.max_iterations),
    }
}

fn resolve_options(
    doc: &FlightDocument,
    defaults: &FlightDefaults,
    to_rad: f64,
) -> Result<AdjustmentOptions, FlightError> {
    let empty = AdjustmentDocument::default();
    let a = merge_adjustment(
        doc.adjustment.as_ref().unwrap_or(&empty),
        &defaults.adjustment,
    );
    let base = AdjustmentOptions::default();
    let any_attitude = doc.exposures.iter().any(|e| e.attitude.is_some());

    let mut self_calibration: Vec<SelfCalibrationChoice> = Vec::new();
    for (i, spec) in a.self_calibration.iter().flatten().enumerate() {
        let p = format!("/adjustment/self_calibration/{i}");
        let (name, subset) = match spec {
            SelfCalibrationSpec::Set(name) => (name.as_str(), None),
            SelfCalibrationSpec::Subset { set, parameters } => (set.as_str(), Some(parameters)),
        };
        // `["none"]` says no self-calibration, as `--self-calibration none` does (one
        // vocabulary for the CLI and the API); beside a set it is a contradiction.
        if name == SelfCalibrationSet::NONE && subset.is_none() {
            if a.self_calibration
                .as_ref()
                .is_some_and(|list| list.len() > 1)
            {
                return Err(FlightError::invalid(
                    p,
                    "\"none\" cannot be combined with a self-calibration set",
                ));
            }
            continue;
        }
        let Some(set) = SelfCalibrationSet::from_name(name) else {
            return Err(FlightError::invalid(
                if subset.is_some() {
                    format!("{p}/set")
                } else {
                    p
                },
                format!("unknown self-calibration set {name:?} (ebner12, brown, or none)"),
            ));
        };
        if set == SelfCalibrationSet::Gruen44 {
            return Err(FlightError::invalid(
                p,
                "the Grün 44-parameter set is not offered by this version (no published \
                 statement of its basis functions could be verified to implement it from); use \
                 ebner12 or brown",
            ));
        }
        if self_calibration.iter().any(|c| c.set == set) {
            return Err(FlightError::invalid(
                p,
                format!("set {name} requested twice"),
            ));
        }
        let all = parameter_names(set);
        let parameters = match subset {
            None => all.iter().map(|s| s.to_string()).collect(),
            Some(list) => {
                if list.is_empty() {
                    return Err(FlightError::invalid(
                        format!("{p}/parameters"),
                        "must name at least one parameter",
                    ));
                }
                for (j, n) in list.iter().enumerate() {
                    if !all.contains(&n.as_str()) {
                        return Err(FlightError::invalid(
                            format!("{p}/parameters/{j}"),
                            format!("{name} has no parameter {n:?} (it has {})", all.join(", ")),
                        ));
                    }
                    if list[..j].contains(n) {
                        return Err(FlightError::invalid(
                            format!("{p}/parameters/{j}"),
                            format!("{n:?} listed twice"),
                        ));
                    }
                }
                list.clone()
            }
        };
        self_calibration.push(SelfCalibrationChoice { set, parameters });
    }

    let boresight = a.boresight.unwrap_or(if any_attitude {
        BoresightMode::Estimate
    } else {
        BoresightMode::None
    });
    if boresight == BoresightMode::Estimate && !any_attitude {
        return Err(FlightError::invalid(
            "/adjustment/boresight",
            "boresight 'estimate' needs exposures with an attitude; use 'none'",
        ));
    }
    let boresight_value_rad = match a.boresight_value {
        Some(v) => {
            finite(&v, || "/adjustment/boresight_value".into())?;
            v.map(|x| x * to_rad)
        }
        None => [0.0; 3],
    };
    let significance_level = a.significance_level.unwrap_or(base.significance_level);
    if !(significance_level > 0.0 && significance_level < 0.5) {
        return Err(FlightError::invalid(
            "/adjustment/significance_level",
            "must lie in (0, 0.5)",
        ));
    }
    let max_iterations = a.max_iterations.unwrap_or(base.max_iterations);
    if max_iterations == 0 || max_iterations > 1000 {
        return Err(FlightError::invalid(
            "/adjustment/max_iterations",
            "must lie in 1..=1000",
        ));
    }
    Ok(AdjustmentOptions {
        self_calibration,
        position_offsets: a.position_offsets.unwrap_or_default(),
        position_drift: a.position_drift.unwrap_or_default(),
        attitude_drift: a.attitude_drift.unwrap_or_default(),
        attitude_offsets: a.attitude_offsets.unwrap_or_default(),
        boresight,
        boresight_value_rad,
        lever_arm: a.lever_arm.unwrap_or_default(),
        snooping: a.snooping.unwrap_or(base.snooping),
        robust: a.robust.unwrap_or(base.robust),
        significance_level,
        eliminate_insignificant: a
            .eliminate_insignificant
            .unwrap_or(base.eliminate_insignificant),
        variance_components: a.variance_components.unwrap_or(base.variance_components),
        max_iterations,
    })
}
