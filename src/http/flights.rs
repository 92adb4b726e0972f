//! Flights: ingest, listing, results, reruns (api-v1.md, "Ingest").

use axum::Json;
use axum::extract::rejection::QueryRejection;
use axum::extract::{FromRequest, Multipart, Path, Query, Request, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Router, http::header};
use chrono::NaiveDate;
use serde::{Deserialize, Serialize};

use super::AppState;
use super::auth::{Authorized, Ingest, Read, scope_name};
use super::body::{JsonBody, decode, ensure_json};
use super::error::ApiError;
use super::native_ingest;
use crate::adjust::points_detail::{self, PointsDetail};
use crate::flight::{
    AdjustmentDocument, DAY_RULE, FlightDefaults, merge_adjustment, parse_day, parse_document,
    validate_document,
};
use crate::settings::Scope;
use crate::settings::sha256_hex;
use crate::store::{FlightSummary, IngestOutcome, JobId, NewFlight, ResultSummary, Supersession};
use crate::telemetry::spawn_blocking_in_span;

pub fn router() -> Router<AppState> {
    Router::new()
        .route(
            "/v1/installations/{installation}/flights",
            post(post_flight).get(list_flights),
        )
        .route(
            "/v1/installations/{installation}/flights/{flight_id}/result",
            get(get_result),
        )
        .route(
            "/v1/installations/{installation}/flights/{flight_id}/results",
            get(result_history),
        )
        .route(
            "/v1/installations/{installation}/flights/{flight_id}/rerun",
            post(rerun),
        )
}

/// The answer to an accepted post or rerun.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct Accepted {
    pub job: i64,
    pub status_url: String,
}

fn accepted(status: StatusCode, job: JobId) -> Response {
    let url = format!("/v1/jobs/{job}");
    (
        status,
        [(header::LOCATION, url.clone())],
        Json(Accepted {
            job: job.0,
            status_url: url,
        }),
    )
        .into_response()
}

fn queue_full(queued: i64) -> ApiError {
    metrics::counter!("dgcal_ingest_refused_total", "reason" => "queue_full").increment(1);
    ApiError::Unavailable(format!(
        "the job queue is full ({queued} queued); retry later"
    ))
}

/// What ingest checked and derived off the async threads.
struct Checked {
    flight_id: String,
    day: NaiveDate,
    angle_unit: &'static str,
    sha256: String,
    supersedes: Option<String>,
}

/// Parses and validates with the installation's defaults, off the runtime (a mission block can
/// be tens of MB).
async fn check(
    body: axum::body::Bytes,
    installation: String,
    defaults: FlightDefaults,
) -> Result<Checked, ApiError> {
    spawn_blocking_in_span(move || {
        ensure_json(&body)?;
        let document = parse_document(&body)?;
        if document.installation != installation {
            return Err(ApiError::invalid(
                "/installation",
                format!(
                    "the document is for {:?}, the path for {installation:?}",
                    document.installation
                ),
            ));
        }
        let flight = validate_document(&document, &defaults)?;
        // A flight the engine cannot adjust at all is refused now, not by a failed job.
        crate::adjust::preflight(&flight)
            .map_err(|e| ApiError::invalid(e.pointer().unwrap_or(""), e.to_string()))?;
        Ok(Checked {
            flight_id: document.flight_id,
            day: flight.day,
            angle_unit: document.angle_unit.name(),
            sha256: sha256_hex(&body),
            supersedes: document.supersedes,
        })
    })
    .await
    .map_err(|e| ApiError::Internal(format!("validation task: {e}")))?
}

/// The installation's defaults over the service's; `None` where it does not exist yet.
async fn installation_defaults(
    state: &AppState,
    installation: &str,
) -> Result<Option<FlightDefaults>, ApiError> {
    Ok(state
        .store
        .get_installation(installation)
        .await?
        .map(|i| i.settings.flight_defaults(&state.defaults)))
}

/// Stores a flight document and queues its adjustment.
#[utoipa::path(post, path = "/v1/installations/{installation}/flights", tag = "flights",
    params(("installation" = String, Path, description = "installation name")),
    request_body(content = crate::flight::FlightDocument, description = "a dgcal.flight/1 document; or multipart/form-data with the native files named by role (eo, measurements, control, camera, project; geoid, profile) and the fields of `dgcal convert` (format, flight_id, day, crs, …; api-v1.md, \"Ingest of native files\")", content_type = "application/json"),
    responses(
        (status = 202, description = "stored and queued", body = Accepted),
        (status = 200, description = "the same document again: its job", body = Accepted),
        (status = 400, description = "not JSON"),
        (status = 403, description = "the token lacks create_installations for a new installation, or admin for `supersedes`"),
        (status = 409, description = "same flight_id, other content; or `supersedes` names a flight withdrawn already"),
        (status = 413, description = "too large"), (status = 422, description = "invalid, with a JSON pointer"),
        (status = 503, description = "queue full; Retry-After"),
    ))]
pub async fn post_flight(
    State(state): State<AppState>,
    Path(installation): Path<String>,
    auth: Authorized<Ingest>,
    request: Request,
) -> Result<Response, ApiError> {
    let defaults = match installation_defaults(&state, &installation).await? {
        Some(defaults) => defaults,
        // The first flight creates the installation: a right of its own.
        None if auth.allows(Scope::CreateInstallations) => FlightDefaults::clone(&state.defaults),
        None => return Err(ApiError::Forbidden(scope_name(Scope::CreateInstallations))),
    };
    // Native files (multipart) become the document JSON ingest would have received.
    let (body, sources) = if native_ingest::is_multipart(request.headers()) {
        let multipart = Multipart::from_request(request, &state)
            .await
            .map_err(|e| ApiError::Unparseable(e.body_text()))?;
        let converted =
            native_ingest::convert(multipart, &installation, state.settings.body_limit_bytes)
                .await?;
        (
            axum::body::Bytes::from(converted.document),
            converted.sources,
        )
    } else {
        let JsonBody(body) = JsonBody::from_request(request, &state).await?;
        (body, Vec::new())
    };
    let bytes = body.len();
    let checked = check(body.clone(), installation.clone(), defaults).await?;
    let flight = NewFlight {
        installation: &installation,
        flight_id: &checked.flight_id,
        day: checked.day,
        angle_unit: checked.angle_unit,
        document: &body,
        sha256: &checked.sha256,
    };
    // Superseding withdraws the earlier flight: the right to withdraw.
    if checked.supersedes.is_some() && !auth.allows(Scope::Admin) {
        return Err(ApiError::Forbidden(scope_name(Scope::Admin)));
    }
    let actor = super::stability::reviewer(&auth.0);
    let supersedes = checked.supersedes.as_deref().map(|flight_id| Supersession {
        flight_id,
        actor: &actor,
    });
    // Withdrawing the superseded flight changes the installation's statistics now.
    let _change = supersedes.map(|_| state.forecasts.change(&installation));
    let outcome = state
        .store
        .ingest_flight_with_sources(
            &flight,
            &sources,
            supersedes,
            state.settings.queue_bound,
            state.settings.max_attempts,
        )
        .await?;
    match outcome {
        IngestOutcome::Queued(job) => {
            state.wake.notify_one();
            metrics::counter!("dgcal_flights_ingested_total").increment(1);
            tracing::info!(job.id = %job, flight_id = %checked.flight_id, bytes,
                supersedes = ?checked.supersedes, "flight queued");
            if checked.supersedes.is_some() {
                super::stability::refresh_recommendation(&state, &installation).await?;
            }
            Ok(accepted(StatusCode::ACCEPTED, job))
        }
        IngestOutcome::Repeat(job) => Ok(accepted(StatusCode::OK, job)),
        IngestOutcome::Conflict { existing_sha256 } => Err(super::conflict::changed_document(
            &state,
            &installation,
            &checked.flight_id,
            &body,
            &existing_sha256,
            &checked.sha256,
        )
        .await),
        IngestOutcome::QueueFull { queued } => Err(queue_full(queued)),
        IngestOutcome::UnknownFlight => Err(ApiError::Internal(
            "ingest reported an unknown flight".into(),
        )),
        IngestOutcome::UnknownSuperseded => Err(ApiError::invalid(
            "/supersedes",
            format!(
                "{installation:?} has no flight {:?} to supersede",
                checked.supersedes.unwrap_or_default()
            ),
        )),
        IngestOutcome::SupersededWithdrawn { superseded_by } => {
            let earlier = checked.supersedes.unwrap_or_default();
            Err(ApiError::Conflict(match superseded_by {
                Some(next) => format!(
                    "flight {earlier:?} is withdrawn already, superseded by {next:?}: restore it \
                     first, or supersede {next:?}"
                ),
                None => format!(
                    "flight {earlier:?} is withdrawn already: restore it first, or supersede the \
                     flight that replaced it"
                ),
            }))
        }
    }
}

/// Optional body of a rerun.
#[derive(Debug, Default, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RerunRequest {
    /// Adjustment options winning over the document's (flight-v1.md `adjustment`).
    #[serde(default)]
    pub adjustment: Option<AdjustmentDocument>,
}

/// Queues another adjustment of a stored flight; earlier results are kept. The options are
/// checked as an ingest is: validated, then the engine's pre-check (422 with a pointer).
#[utoipa::path(post, path = "/v1/installations/{installation}/flights/{flight_id}/rerun", tag = "flights",
    params(("installation" = String, Path), ("flight_id" = String, Path)),
    request_body(content = RerunRequest, description = "optional", content_type = "application/json"),
    responses((status = 202, body = Accepted), (status = 404), (status = 422), (status = 503)))]
pub async fn rerun(
    State(state): State<AppState>,
    Path((installation, flight_id)): Path<(String, String)>,
    _auth: Authorized<Ingest>,
    JsonBody(body): JsonBody,
) -> Result<Response, ApiError> {
    let request: RerunRequest = if body.iter().all(u8::is_ascii_whitespace) {
        RerunRequest::default()
    } else {
        decode(&body)?
    };
    let document = state
        .store
        .flight_document(&installation, &flight_id)
        .await?
        .ok_or_else(|| {
            ApiError::NotFound(format!(
                "no flight {flight_id:?} in installation {installation:?}"
            ))
        })?;
    // Refuse options the document cannot be adjusted with now, not in a failed job later.
    let defaults = installation_defaults(&state, &installation)
        .await?
        .unwrap_or_else(|| FlightDefaults::clone(&state.defaults));
    let options = request.adjustment.clone();
    spawn_blocking_in_span(move || -> Result<(), ApiError> {
        let mut doc = parse_document(&document)?;
        if let Some(options) = &options {
            doc.adjustment = Some(merge_adjustment(
                options,
                &doc.adjustment.take().unwrap_or_default(),
            ));
        }
        // The merged document's `/adjustment/…` pointers are the request's own.
        let flight = validate_document(&doc, &defaults).map_err(ApiError::from)?;
        // Options the engine cannot adjust with at all (undeterminable or dependent
        // parameters) are refused now, as at ingest, not by a failed job.
        crate::adjust::preflight(&flight)
            .map(|_| ())
            .map_err(|e| ApiError::invalid(e.pointer().unwrap_or(""), e.to_string()))
    })
    .await
    .map_err(|e| ApiError::Internal(format!("validation task: {e}")))??;
    let outcome = state
        .store
        .enqueue_rerun(
            &installation,
            &flight_id,
            request.adjustment.as_ref(),
            state.settings.queue_bound,
            state.settings.max_attempts,
        )
        .await?;
    match outcome {
        IngestOutcome::Queued(job) => {
            state.wake.notify_one();
            tracing::info!(job.id = %job, %flight_id, "rerun queued");
            Ok(accepted(StatusCode::ACCEPTED, job))
        }
        IngestOutcome::QueueFull { queued } => Err(queue_full(queued)),
        IngestOutcome::UnknownFlight => Err(ApiError::NotFound(format!("no flight {flight_id:?}"))),
        IngestOutcome::UnknownSuperseded | IngestOutcome::SupersededWithdrawn { .. } => {
            Err(ApiError::Internal("a rerun supersedes nothing".into()))
        }
        other => Err(ApiError::Internal(format!("rerun: unexpected {other:?}"))),
    }
}

/// `?format=` of a result: an export instead of the JSON document (docs/formats.md).
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
pub struct ResultQuery {
    /// An export: metashape-calibration, patb-ori, eo-table, pospac, inertial-explorer.
    pub format: Option<String>,
    /// Pixel pitch (µm) for `metashape-calibration`.
    pub pixel_size_um: Option<f64>,
    /// A built-in EO table profile for `eo-table`.
    pub profile: Option<String>,
    /// The per-point section of the JSON result: `all` (as stored, the default), `summary`
    /// (counts, σ statistics, the least precise points) or `none`.
    pub points: Option<String>,
}

/// The export an `Accept` header asks for by its media type (`formats::export::EXPORTS`).
fn accepted_export(headers: &axum::http::HeaderMap) -> Option<&'static str> {
    let accept = headers.get(header::ACCEPT)?.to_str().ok()?;
    accept.split(',').find_map(|item| {
        let media = item.split(';').next().unwrap_or("").trim();
        crate::formats::export::EXPORTS
            .iter()
            .find(|(_, _, m)| m.eq_ignore_ascii_case(media))
            .map(|(name, _, _)| *name)
    })
}

/// The latest adjustment result of a flight (api-v1.md, "Adjustment result"); with
/// `?format=NAME` (or an `Accept` of the export's media type) the result in that program's
/// form, made from the stored result and flight document as `dgcal export` makes it.
#[utoipa::path(get, path = "/v1/installations/{installation}/flights/{flight_id}/result", tag = "flights",
    params(("installation" = String, Path), ("flight_id" = String, Path), ResultQuery),
    responses((status = 200, description = "the result document, or the export asked for", body = Object),
        (status = 404, description = "no result yet"), (status = 422, description = "an export that cannot be made, with the parameter")))]
pub async fn get_result(
    State(state): State<AppState>,
    Path((installation, flight_id)): Path<(String, String)>,
    query: Result<Query<ResultQuery>, QueryRejection>,
    headers: axum::http::HeaderMap,
    _auth: Authorized<Read>,
) -> Result<Response, ApiError> {
    let Query(query) = query.map_err(|e| ApiError::invalid("/query", e.body_text()))?;
    let (job, json) = state
        .store
        .latest_result(&installation, &flight_id)
        .await?
        .ok_or_else(|| {
            ApiError::NotFound(format!(
                "no result for flight {flight_id:?} of {installation:?} (yet)"
            ))
        })?;
    let job = job.to_string();
    let export = match query.format.as_deref() {
        Some("json") => None,
        Some(name) => Some(name.to_string()),
        None => accepted_export(&headers).map(str::to_string),
    };
    let Some(format) = export else {
        let detail = match query.points.as_deref() {
            None => PointsDetail::All,
            Some(name) => PointsDetail::parse(name).ok_or_else(|| {
                ApiError::invalid(
                    "/query/points",
                    format!(
                        "unknown points detail {name:?}; one of {}",
                        PointsDetail::NAMES.join(", ")
                    ),
                )
            })?,
        };
        let json = if detail == PointsDetail::All {
            json
        } else {
            spawn_blocking_in_span(move || points_detail::apply_to_json(&json, detail))
                .await
                .map_err(|e| ApiError::Internal(format!("result task: {e}")))?
                .map_err(|e| ApiError::Internal(format!("stored result: {e}")))?
        };
        return Ok((
            [
                (header::CONTENT_TYPE, "application/json"),
                (header::HeaderName::from_static("x-dgcal-job"), job.as_str()),
            ],
            json,
        )
            .into_response());
    };
    let Some((_, _, media)) = crate::formats::export::EXPORTS
        .iter()
        .find(|(name, _, _)| *name == format)
    else {
        return Err(ApiError::invalid(
            "/query/format",
            format!(
                "unknown export {format:?}; exports: json, {}",
                crate::formats::export::EXPORTS.map(|e| e.0).join(", ")
            ),
        ));
    };
    let document = state
        .store
        .flight_document(&installation, &flight_id)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no flight {flight_id:?}")))?;
    let text = spawn_blocking_in_span(move || -> Result<String, ApiError> {
        let result: crate::adjust::AdjustmentResult = serde_json::from_str(&json)
            .map_err(|e| ApiError::Internal(format!("stored result: {e}")))?;
        let flight = parse_document(&document)?;
        let profile = query
            .profile
            .as_deref()
            .map(crate::formats::Profile::built_in)
            .transpose()
            .map_err(|e| ApiError::invalid("/query/profile", e.to_string()))?;
        let pointer = match format.as_str() {
            "metashape-calibration" => "/query/pixel_size_um",
            "eo-table" => "/query/profile",
            _ => "/query/format",
        };
        crate::formats::export::export(
            &format,
            &result,
            Some(&flight),
            query.pixel_size_um,
            profile.as_ref(),
        )
        .map_err(|e| ApiError::invalid(pointer, e))
    })
    .await
    .map_err(|e| ApiError::Internal(format!("export task: {e}")))??;
    Ok((
        [
            (header::CONTENT_TYPE, *media),
            (header::HeaderName::from_static("x-dgcal-job"), job.as_str()),
        ],
        text,
    )
        .into_response())
}

/// Every result of a flight, oldest first: how reruns changed it.
#[utoipa::path(get, path = "/v1/installations/{installation}/flights/{flight_id}/results", tag = "flights",
    params(("installation" = String, Path), ("flight_id" = String, Path)),
    responses((status = 200, body = Vec<ResultSummary>)))]
pub async fn result_history(
    State(state): State<AppState>,
    Path((installation, flight_id)): Path<(String, String)>,
    _auth: Authorized<Read>,
) -> Result<Json<Vec<ResultSummary>>, ApiError> {
    Ok(Json(
        state
            .store
            .result_history(&installation, &flight_id)
            .await?,
    ))
}

/// Day range of a listing.
#[derive(Debug, Deserialize, utoipa::IntoParams)]
#[serde(deny_unknown_fields)]
pub struct DayRange {
    /// First day (ISO 8601), inclusive.
    pub from: Option<String>,
    /// Last day (ISO 8601), inclusive.
    pub to: Option<String>,
}

/// The day of query parameter `name`, if given; 400 where it is not one.
pub(super) fn query_day(value: Option<&str>, name: &str) -> Result<Option<NaiveDate>, ApiError> {
    value
        .map(|v| {
            parse_day(v).ok_or_else(|| {
                ApiError::Unparseable(format!("query {name}: {v:?} is not {DAY_RULE}"))
            })
        })
        .transpose()
}

/// Flights of an installation by day.
#[utoipa::path(get, path = "/v1/installations/{installation}/flights", tag = "flights",
    params(("installation" = String, Path), DayRange),
    responses((status = 200, body = Vec<FlightSummary>), (status = 404)))]
pub async fn list_flights(
    State(state): State<AppState>,
    Path(installation): Path<String>,
    _auth: Authorized<Read>,
    range: Result<Query<DayRange>, QueryRejection>,
) -> Result<Json<Vec<FlightSummary>>, ApiError> {
    let Query(range) = range.map_err(|e| ApiError::Unparseable(e.body_text()))?;
    let (from, to) = (
        query_day(range.from.as_deref(), "from")?,
        query_day(range.to.as_deref(), "to")?,
    );
    if state.store.get_installation(&installation).await?.is_none() {
        return Err(ApiError::NotFound(format!(
            "no installation {installation:?}"
        )));
    }
    Ok(Json(
        state.store.list_flights(&installation, from, to).await?,
    ))
}
