//! Ingest of native files (issue 9; api-v1.md, "Ingest of native files"): a
//! `multipart/form-data` post whose file parts are named by role and whose text fields are
//! `dgcal convert`'s choices. The files are converted by the formats layer into the flight/1
//! document that JSON ingest would have received; from there the path is the same
//! (validation, pre-check, idempotency, one transaction), with the raw parts stored beside the
//! document for audit.
//!
//! Problems name the part: `pointer` is `/parts/{name}` for a part or field (an unknown part, a
//! malformed file, a bad option); a refusal of the converted document keeps the document's own
//! pointer (`/exposures/3/position`), the document being what `dgcal convert` would write.

use axum::extract::Multipart;
use axum::extract::multipart::MultipartError;

use super::body::decode;
use super::error::ApiError;
use crate::flight::{AdjustmentDocument, merge_adjustment};
use crate::formats::request::{
    ConvertRequest, GeoidSource, ProfileSource, parse_number, parse_triple,
};
use crate::formats::{self, FormatError, InputFile};
use crate::store::sources::SourceFile;
use crate::telemetry::spawn_blocking_in_span;

/// File parts of a flight, by role.
pub const FILE_ROLES: [&str; 5] = ["eo", "measurements", "control", "camera", "project"];

/// Text fields: `dgcal convert`'s flags (`_` for `-`), the flight's identity, `adjustment`
/// (a JSON object over the converted document's own) and `supersedes` (the document's field:
/// the flight this one corrects).
pub const FIELDS: [&str; 15] = [
    "format",
    "flight_id",
    "day",
    "crs",
    "profile",
    "geoid_undulation_m",
    "applied_boresight",
    "pixel_size_um",
    "sigma_image_um",
    "lever_arm",
    "patb_unit",
    "chunk",
    "angle_unit",
    "adjustment",
    "supersedes",
];

/// The document made of the parts, and the parts themselves.
pub struct Converted {
    /// The flight/1 document, JSON.
    pub document: Vec<u8>,
    pub sources: Vec<SourceFile>,
}

fn part(name: &str, message: impl Into<String>) -> ApiError {
    ApiError::invalid(format!("/parts/{name}"), message)
}

fn multipart_error(e: MultipartError, limit: usize) -> ApiError {
    if e.status() == axum::http::StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::PayloadTooLarge { limit }
    } else {
        ApiError::Unparseable(format!(
            "the multipart body is malformed: {}",
            e.body_text()
        ))
    }
}

/// Whether the request is `multipart/form-data`.
pub fn is_multipart(headers: &axum::http::HeaderMap) -> bool {
    headers
        .get(axum::http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|v| v.trim().eq_ignore_ascii_case("multipart/form-data"))
}

/// Reads every part, converts, and returns the document for `installation`.
pub async fn convert(
    mut multipart: Multipart,
    installation: &str,
    body_limit: usize,
) -> Result<Converted, ApiError> {
    // The flight's files and their roles, side by side (the readers take the files alone).
    let mut roles: Vec<String> = Vec::new();
    let mut files: Vec<InputFile> = Vec::new();
    // The profile and geoid files: kept with the flight, not read as flight parts.
    let mut profile_file: Option<(String, String)> = None;
    let mut geoid_file: Option<(String, Vec<u8>)> = None;
    let mut fields: Vec<(String, String)> = Vec::new();
    let error = |e| multipart_error(e, body_limit);
    while let Some(field) = multipart.next_field().await.map_err(error)? {
        let Some(name) = field.name().map(str::to_string) else {
            return Err(ApiError::invalid("/parts", "a part without a name"));
        };
        let file_name = field.file_name().map(str::to_string);
        if FILE_ROLES.contains(&name.as_str())
            || name == "geoid"
            || (name == "profile" && file_name.is_some())
        {
            let file_name = file_name.unwrap_or_else(|| name.clone());
            if file_name.contains(['/', '\\']) || file_name.chars().any(char::is_control) {
                return Err(part(
                    &name,
                    format!("file name {file_name:?}: no paths or control characters"),
                ));
            }
            let bytes = field.bytes().await.map_err(error)?.to_vec();
            match name.as_str() {
                "profile" if profile_file.is_some() => return Err(part(&name, "given twice")),
                "geoid" if geoid_file.is_some() => return Err(part(&name, "given twice")),
                "profile" => {
                    let text = String::from_utf8(bytes)
                        .map_err(|_| part(&name, "a profile is TOML text (UTF-8)"))?;
                    profile_file = Some((file_name, text));
                }
                "geoid" => geoid_file = Some((file_name, bytes)),
                _ => {
                    roles.push(name);
                    files.push(InputFile {
                        name: file_name,
                        bytes,
                        format: None,
                    });
                }
            }
        } else if FIELDS.contains(&name.as_str()) {
            let text = field.text().await.map_err(error)?;
            if fields.iter().any(|(n, _)| n == &name) {
                return Err(part(&name, "given twice"));
            }
            fields.push((name, text));
        } else {
            return Err(part(
                &name,
                format!(
                    "unknown part {name:?}: files are named by role ({}, geoid, profile), fields are {}",
                    FILE_ROLES.join(", "),
                    FIELDS.join(", ")
                ),
            ));
        }
    }
    let field = |n: &str| {
        fields
            .iter()
            .find(|(k, _)| k == n)
            .map(|(_, v)| v.trim().to_string())
    };
    let required = |n: &str| {
        field(n)
            .filter(|v| !v.is_empty())
            .ok_or_else(|| part(n, format!("{n} is required")))
    };
    let format = required("format")?;
    if !formats::FORMATS.iter().any(|(f, _)| *f == format) {
        return Err(part(
            "format",
            format!(
                "unknown format {format:?}; formats: {}",
                formats::FORMATS.map(|f| f.0).join(", ")
            ),
        ));
    }
    if files.is_empty() {
        return Err(ApiError::invalid(
            "/parts",
            format!(
                "no files: name each by its role ({})",
                FILE_ROLES.join(", ")
            ),
        ));
    }
    let usage = |n: &'static str| move |e: FormatError| part(n, e.to_string());
    let geoid = match (geoid_file, field("geoid_undulation_m")) {
        (Some(_), Some(_)) => {
            return Err(part(
                "geoid",
                "give a geoid grid or geoid_undulation_m, not both",
            ));
        }
        (Some((name, bytes)), None) => Some(GeoidSource::Grid { name, bytes }),
        (None, Some(n)) => Some(GeoidSource::Constant(
            parse_number("geoid_undulation_m", &n).map_err(usage("geoid_undulation_m"))?,
        )),
        (None, None) => None,
    };
    let profile = match (profile_file, field("profile")) {
        (Some((name, text)), _) => Some(ProfileSource::File { name, text }),
        (None, Some(n)) => Some(ProfileSource::Named(n)),
        (None, None) => None,
    };
    let number = |n: &'static str| -> Result<Option<f64>, ApiError> {
        field(n)
            .map(|v| parse_number(n, &v).map_err(usage(n)))
            .transpose()
    };
    let triple = |n: &'static str| -> Result<Option<[f64; 3]>, ApiError> {
        field(n)
            .map(|v| parse_triple(n, &v).map_err(usage(n)))
            .transpose()
    };
    let request = ConvertRequest {
        installation: installation.to_string(),
        flight_id: required("flight_id")?,
        day: required("day")?,
        crs: field("crs"),
        geoid,
        profile,
        applied_boresight: triple("applied_boresight")?,
        pixel_size_um: number("pixel_size_um")?,
        sigma_image_um: number("sigma_image_um")?,
        lever_arm: triple("lever_arm")?,
        patb_unit: field("patb_unit"),
        chunk: field("chunk"),
        angle_unit: field("angle_unit").unwrap_or_else(|| "deg".into()),
    };
    let adjustment: Option<AdjustmentDocument> = match field("adjustment") {
        None => None,
        Some(text) => Some(decode(text.as_bytes()).map_err(|e| match e {
            ApiError::Invalid { pointer, message } => {
                ApiError::invalid(format!("/parts/adjustment{pointer}"), message)
            }
            other => part("adjustment", other.to_string()),
        })?),
    };
    let supersedes = field("supersedes");
    spawn_blocking_in_span(move || -> Result<Converted, ApiError> {
        let (read, options) = request
            .options()
            .map_err(|e| ApiError::invalid("/parts", e.to_string()))?;
        let (mut document, notes) =
            formats::convert(&format, &files, &read, &options).map_err(|e| {
                // A malformed file is named by its part.
                let role = match &e {
                    FormatError::Parse { file, .. } => files
                        .iter()
                        .position(|f| &f.name == file)
                        .map(|k| roles[k].as_str()),
                    _ => None,
                };
                match role {
                    Some(role) => part(role, e.to_string()),
                    None => ApiError::invalid("/parts", e.to_string()),
                }
            })?;
        if let Some(posted) = &adjustment {
            let own = document.adjustment.take().unwrap_or_default();
            document.adjustment = Some(merge_adjustment(posted, &own));
        }
        document.supersedes = supersedes;
        let document = serde_json::to_vec_pretty(&document)
            .map_err(|e| ApiError::Internal(format!("the converted document: {e}")))?;
        // The flight's files, then the profile and the geoid grid, moved out of the request.
        let profile = match request.profile {
            Some(ProfileSource::File { name, text }) => Some(SourceFile {
                role: "profile".into(),
                file_name: name,
                format: "profile".into(),
                bytes: text.into_bytes(),
            }),
            _ => None,
        };
        let geoid = match request.geoid {
            Some(GeoidSource::Grid { name, bytes }) => Some(SourceFile {
                role: "geoid".into(),
                file_name: name,
                format: "geoid-grid".into(),
                bytes,
            }),
            _ => None,
        };
        // What the readers said (heights reduced, a calibration refitted and its residual, …),
        // kept with the files so that a conversion's own error is never read as drift.
        let notes = (!notes.is_empty()).then(|| SourceFile {
            role: "notes".into(),
            file_name: "conversion-notes.txt".into(),
            format: "dgcal-convert".into(),
            bytes: (notes.join("\n") + "\n").into_bytes(),
        });
        let sources = roles
            .into_iter()
            .zip(files)
            .map(|(role, f)| SourceFile {
                role,
                file_name: f.name,
                format: format.clone(),
                bytes: f.bytes,
            })
            .chain(profile)
            .chain(geoid)
            .chain(notes)
            .collect();
        Ok(Converted { document, sources })
    })
    .await
    .map_err(|e| ApiError::Internal(format!("conversion task: {e}")))?
}
