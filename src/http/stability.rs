//! Stability (api-v1 "Stability", issue 4): imports of external calibrations, reviews, events,
//! the long-term report (JSON or CSV), dashboard series and the recommended calibration.
//!
//! The days are read and analysed by [`crate::monitoring`]: reads never write and never parse
//! a document. Writes (imports, reviews, events) hold a change guard while they commit, keep
//! the recommendation as issued, and leave the DG forecasts (seed paper table 5) to the
//! background [`ForecastRefresher`](crate::monitoring::ForecastRefresher), which also runs after
//! every new result; a report says `dg_forecast_summary.refreshing` until it is done.

use std::collections::HashMap;
use std::sync::Arc;

use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use axum::{Json, Router};
use chrono::{NaiveDate, Utc};
use serde::{Deserialize, Serialize};

use super::AppState;
use super::auth::{Admin, Authorized, ImportCalibrations, Principal, Read, scope_name};
use super::body::{JsonBody, decode};
use super::error::ApiError;
use crate::flight::{AngleUnit, DAY_RULE, SAFE_ID_RULE, parse_day, safe_id};
use crate::monitoring::{self, Inputs, ReportQuery};
use crate::settings::Scope;
use crate::stability::{
    DayRecord, Event, EventKind, RecommendationEntry, Review, RowRange, SeriesParameter,
    StabilityReport, recommendation_history, recommended_on, render_csv,
};
use crate::store::stability::{IssuedRecommendation, StoredEvent};
use crate::telemetry::spawn_blocking_in_span;

pub fn router() -> Router<AppState> {
    Router::new()
        .route(
            "/v1/installations/{installation}/calibrations",
            post(import_calibrations),
        )
        .route(
            "/v1/installations/{installation}/days/{day}/review",
            put(put_review),
        )
        .route(
            "/v1/installations/{installation}/events",
            get(list_events).post(post_event),
        )
        .route("/v1/installations/{installation}/stability", get(stability))
        .route("/v1/installations/{installation}/series", get(get_series))
        .route(
            "/v1/installations/{installation}/recommendation",
            get(recommendation),
        )
}

// ---------------------------------------------------------------------------------------------
// Loading and analysing

/// 404 unless the installation exists.
async fn require_installation(state: &AppState, installation: &str) -> Result<(), ApiError> {
    if state.store.installation_exists(installation).await? {
        Ok(())
    } else {
        Err(ApiError::NotFound(format!(
            "no installation {installation:?}"
        )))
    }
}

async fn load(state: &AppState, installation: &str) -> Result<Inputs, ApiError> {
    monitoring::load(&state.store, installation, &state.defaults)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no installation {installation:?}")))
}

async fn blocking<R: Send + 'static>(
    work: impl FnOnce() -> R + Send + 'static,
) -> Result<R, ApiError> {
    spawn_blocking_in_span(work)
        .await
        .map_err(|e| ApiError::Internal(format!("stability task: {e}")))
}

/// After a write (inside its [`ChangeGuard`](crate::monitoring::ChangeGuard)): keep the
/// recommendation as issued if it changed. The DG forecasts follow in the background.
pub(super) async fn refresh_recommendation(
    state: &AppState,
    installation: &str,
) -> Result<(), ApiError> {
    let inputs = load(state, installation).await?;
    let unit = inputs.unit;
    let report = blocking(move || inputs.report(&inputs.options(None, None, None))).await?;
    state
        .store
        .record_recommendation(installation, &report.recommended, unit)
        .await?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Query parameters

fn query_day(query: &HashMap<String, String>, name: &str) -> Result<Option<NaiveDate>, ApiError> {
    super::flights::query_day(query.get(name).map(String::as_str), name)
}

fn check_query(query: &HashMap<String, String>, allowed: &[&str]) -> Result<(), ApiError> {
    match query.keys().find(|k| !allowed.contains(&k.as_str())) {
        Some(k) => Err(ApiError::Unparseable(format!(
            "unknown query parameter {k:?}; allowed: {}",
            allowed.join(", ")
        ))),
        None => Ok(()),
    }
}

fn range(
    query: &HashMap<String, String>,
) -> Result<(Option<NaiveDate>, Option<NaiveDate>), ApiError> {
    let (from, to) = (query_day(query, "from")?, query_day(query, "to")?);
    if let (Some(f), Some(t)) = (from, to)
        && f > t
    {
        return Err(ApiError::Unparseable(format!(
            "query: from {f} is after to {t}"
        )));
    }
    Ok((from, to))
}

// ---------------------------------------------------------------------------------------------
// Imports

/// `POST …/calibrations`: per-day calibrations computed elsewhere.
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct ImportBody {
    angle_unit: AngleUnit,
    source: String,
    days: Vec<ImportDay>,
}

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct ImportDay {
    day: String,
    flight_id: Option<String>,
    boresight: [f64; 3],
    boresight_sigma: Option<[f64; 3]>,
    eo_std_position_m: Option<[f64; 3]>,
    eo_std_attitude: Option<[f64; 3]>,
    /// Check-point RMS of DG with the day's own calibration.
    check_rms_m: Option<[f64; 3]>,
    /// Check-point RMS of DG with the long-term calibration (the paper's table 5).
    dg_forecast_rms_m: Option<[f64; 3]>,
}

#[derive(Debug, Serialize)]
pub struct Imported {
    installation: String,
    source: String,
    imported: usize,
}

fn check_triple(
    values: Option<&[f64; 3]>,
    pointer: String,
    positive: bool,
) -> Result<(), ApiError> {
    let Some(values) = values else { return Ok(()) };
    if let Some(i) = values
        .iter()
        .position(|v| !v.is_finite() || (positive && *v < 0.0))
    {
        let rule = if positive {
            "a finite number ≥ 0"
        } else {
            "a finite number"
        };
        return Err(ApiError::invalid(
            format!("{pointer}/{i}"),
            format!("must be {rule}"),
        ));
    }
    Ok(())
}

fn import_records(installation: &str, body: ImportBody) -> Result<Vec<DayRecord>, ApiError> {
    let source = body.source.trim();
    if source.is_empty() || source == "dgcal" {
        return Err(ApiError::invalid(
            "/source",
            "source must name the software or archive (not empty, not \"dgcal\")",
        ));
    }
    if body.days.is_empty() {
        return Err(ApiError::invalid("/days", "at least one day is required"));
    }
    let k = body.angle_unit.to_rad();
    let mut seen = std::collections::HashSet::new();
    let mut records = Vec::with_capacity(body.days.len());
    for (i, d) in body.days.into_iter().enumerate() {
        let at = |field: &str| format!("/days/{i}/{field}");
        let day = parse_day(&d.day)
            .ok_or_else(|| ApiError::invalid(at("day"), format!("not {DAY_RULE}")))?;
        if let Some(id) = &d.flight_id
            && !safe_id(id)
        {
            return Err(ApiError::invalid(at("flight_id"), SAFE_ID_RULE));
        }
        if !seen.insert((day, d.flight_id.clone())) {
            return Err(ApiError::invalid(
                at("day"),
                "this day and flight_id occur twice in the import",
            ));
        }
        check_triple(Some(&d.boresight), at("boresight"), false)?;
        check_triple(d.boresight_sigma.as_ref(), at("boresight_sigma"), true)?;
        if let Some(s) = d.boresight_sigma
            && let Some(j) = s.iter().position(|v| *v <= 0.0)
        {
            return Err(ApiError::invalid(
                format!("{}/{j}", at("boresight_sigma")),
                "a sigma must be > 0",
            ));
        }
        check_triple(d.eo_std_position_m.as_ref(), at("eo_std_position_m"), true)?;
        check_triple(d.eo_std_attitude.as_ref(), at("eo_std_attitude"), true)?;
        check_triple(d.check_rms_m.as_ref(), at("check_rms_m"), true)?;
        check_triple(d.dg_forecast_rms_m.as_ref(), at("dg_forecast_rms_m"), true)?;
        records.push(DayRecord {
            installation: installation.into(),
            day,
            flight_id: d.flight_id.map(Into::into),
            source: source.into(),
            angle_unit: body.angle_unit,
            boresight_rad: d.boresight.map(|v| v * k),
            boresight_sigma_rad: d.boresight_sigma.map(|v| v.map(|x| x * k)),
            eo_std_position_m: d.eo_std_position_m,
            eo_std_attitude_rad: d.eo_std_attitude.map(|v| v.map(|x| x * k)),
            check_rms_dg_m: d.check_rms_m,
            dg_forecast_rms_m: d.dg_forecast_rms_m,
            ..Default::default()
        });
    }
    Ok(records)
}

/// Imports per-day calibrations computed by other software (monitored like dgcal's own days).
#[utoipa::path(post, path = "/v1/installations/{installation}/calibrations", tag = "stability",
    params(("installation" = String, Path, description = "installation name")),
    request_body(content = ImportBody, content_type = "application/json",
        description = "per-day calibrations in `angle_unit`, from `source`"),
    responses((status = 200, description = "imported (a repeat changes nothing)"),
        (status = 403, description = "the token may not create the installation"),
        (status = 404, description = "not an installation name"),
        (status = 422, description = "invalid, with a JSON pointer")))]
pub async fn import_calibrations(
    State(state): State<AppState>,
    Path(installation): Path<String>,
    auth: Authorized<ImportCalibrations>,
    JsonBody(body): JsonBody,
) -> Result<Json<Imported>, ApiError> {
    if !safe_id(&installation) {
        return Err(ApiError::NotFound(format!(
            "{installation:?} is not an installation name"
        )));
    }
    // An import into an installation that does not exist creates it: the same right of its
    // own as a first flight needs.
    if !auth.allows(Scope::CreateInstallations)
        && !state.store.installation_exists(&installation).await?
    {
        return Err(ApiError::Forbidden(scope_name(Scope::CreateInstallations)));
    }
    let body: ImportBody = decode(&body)?;
    let source = body.source.trim().to_string();
    let records = import_records(&installation, body)?;
    let _change = state.forecasts.change(&installation);
    state.store.import_calibrations(&records).await?;
    tracing::info!(installation = %installation, source = %source, days = records.len(), "calibrations imported");
    refresh_recommendation(&state, &installation).await?;
    Ok(Json(Imported {
        installation,
        source,
        imported: records.len(),
    }))
}

// ---------------------------------------------------------------------------------------------
// Reviews and events

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct ReviewBody {
    excluded: bool,
    reason: String,
}

/// Who did it, for the audit trails: the token's name, or "anonymous".
pub(super) fn reviewer(principal: &Principal) -> String {
    match principal {
        Principal::Token(name) => name.clone(),
        Principal::Open | Principal::Anonymous => "anonymous".to_string(),
    }
}

/// A reviewer excludes or accepts a day, with a reason; earlier reviews are kept.
#[utoipa::path(put, path = "/v1/installations/{installation}/days/{day}/review", tag = "stability",
    params(("installation" = String, Path), ("day" = String, Path, description = "YYYY-MM-DD")),
    request_body(content = ReviewBody, content_type = "application/json"),
    responses((status = 200, description = "the review as kept"), (status = 400, description = "not a day"),
        (status = 404, description = "no such day"), (status = 422, description = "invalid, with a JSON pointer")))]
pub async fn put_review(
    State(state): State<AppState>,
    Path((installation, day)): Path<(String, String)>,
    auth: Authorized<Admin>,
    JsonBody(body): JsonBody,
) -> Result<Json<Review>, ApiError> {
    let day = parse_day(&day)
        .ok_or_else(|| ApiError::Unparseable(format!("{day:?} is not {DAY_RULE}")))?;
    let body: ReviewBody = decode(&body)?;
    let reason = body.reason.trim();
    if reason.is_empty() {
        return Err(ApiError::invalid(
            "/reason",
            "a review needs a reason a colleague can follow",
        ));
    }
    require_installation(&state, &installation).await?;
    if !state.store.has_day(&installation, day).await? {
        return Err(ApiError::NotFound(format!(
            "{installation:?} has no flight or calibration on {day}"
        )));
    }
    let who = reviewer(&auth.0);
    let _change = state.forecasts.change(&installation);
    let review = state
        .store
        .add_review(&installation, day, body.excluded, reason, &who)
        .await?;
    tracing::info!(installation = %installation, %day, excluded = body.excluded, reviewer = %who, "day reviewed");
    refresh_recommendation(&state, &installation).await?;
    Ok(Json(review))
}

#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
struct EventBody {
    day: String,
    kind: EventKind,
    note: String,
    #[serde(default)]
    segments: bool,
}

/// Records a maintenance event; `segments: true` starts a new calibration segment on its day.
#[utoipa::path(post, path = "/v1/installations/{installation}/events", tag = "stability",
    params(("installation" = String, Path)),
    request_body(content = EventBody, content_type = "application/json"),
    responses((status = 201, description = "recorded"), (status = 404, description = "no such installation"),
        (status = 422, description = "invalid, with a JSON pointer")))]
pub async fn post_event(
    State(state): State<AppState>,
    Path(installation): Path<String>,
    _auth: Authorized<Admin>,
    JsonBody(body): JsonBody,
) -> Result<(StatusCode, Json<StoredEvent>), ApiError> {
    let body: EventBody = decode(&body)?;
    let day =
        parse_day(&body.day).ok_or_else(|| ApiError::invalid("/day", format!("not {DAY_RULE}")))?;
    let note = body.note.trim();
    if note.is_empty() {
        return Err(ApiError::invalid("/note", "say what happened"));
    }
    require_installation(&state, &installation).await?;
    let event = Event {
        day,
        kind: body.kind,
        note: note.to_string(),
        segments: body.segments,
    };
    let _change = state.forecasts.change(&installation);
    let stored = state.store.add_event(&installation, &event).await?;
    tracing::info!(installation = %installation, %day, kind = ?event.kind, segments = event.segments, "event recorded");
    refresh_recommendation(&state, &installation).await?;
    Ok((StatusCode::CREATED, Json(stored)))
}

/// The installation's maintenance events.
#[utoipa::path(get, path = "/v1/installations/{installation}/events", tag = "stability",
    params(("installation" = String, Path)),
    responses((status = 200, description = "events, oldest first"), (status = 404, description = "no such installation")))]
pub async fn list_events(
    State(state): State<AppState>,
    Path(installation): Path<String>,
    _auth: Authorized<Read>,
) -> Result<Json<Vec<StoredEvent>>, ApiError> {
    require_installation(&state, &installation).await?;
    Ok(Json(state.store.events(&installation).await?))
}

// ---------------------------------------------------------------------------------------------
// Reports

fn wants_csv(headers: &HeaderMap) -> bool {
    headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.contains("text/csv"))
}

/// The report query of a request: its range and rolling window.
fn report_query(query: &HashMap<String, String>) -> Result<ReportQuery, ApiError> {
    let (from, to) = range(query)?;
    let window = query
        .get("window_days")
        .map(|v| {
            v.parse::<u32>()
                .ok()
                .filter(|w| (1..=3660).contains(w))
                .ok_or_else(|| {
                    ApiError::Unparseable(format!(
                        "query window_days: {v:?} is not a whole number of days in 1..=3660"
                    ))
                })
        })
        .transpose()?;
    Ok(ReportQuery {
        from,
        to,
        window_days: window,
    })
}

/// The report for the query, from the cache while nothing changed.
async fn report_for(
    state: &AppState,
    installation: &str,
    query: &HashMap<String, String>,
) -> Result<Arc<StabilityReport>, ApiError> {
    let query = report_query(query)?;
    state
        .reports
        .report(&state.store, installation, &state.defaults, query)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no installation {installation:?}")))
}

/// The long-term stability report (seed paper section 4: tables 2–5, figure 7), JSON or CSV.
#[utoipa::path(get, path = "/v1/installations/{installation}/stability", tag = "stability",
    params(("installation" = String, Path),
        ("from" = Option<String>, Query, description = "first day, YYYY-MM-DD"),
        ("to" = Option<String>, Query, description = "last day, YYYY-MM-DD"),
        ("window_days" = Option<u32>, Query, description = "rolling window, 1–3660 days")),
    responses((status = 200, description = "the report (api-v1 \"Stability\"); text/csv with Accept: text/csv"),
        (status = 400, description = "bad query"), (status = 404, description = "no such installation")))]
pub async fn stability(
    State(state): State<AppState>,
    Path(installation): Path<String>,
    _auth: Authorized<Read>,
    headers: HeaderMap,
    query: Result<Query<HashMap<String, String>>, QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(query) = query.map_err(|e| ApiError::Unparseable(e.body_text()))?;
    check_query(&query, &["from", "to", "window_days"])?;
    let report = report_for(&state, &installation, &query).await?;
    if wants_csv(&headers) {
        let csv = render_csv(&report);
        return Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], csv).into_response());
    }
    let mut report = StabilityReport::clone(&report);
    report.dg_forecast_summary.refreshing = state.forecasts.is_refreshing(&installation);
    Ok(Json(report).into_response())
}

/// One parameter as flat rows sorted by time (RFC 3339), for dashboards (Grafana Infinity).
#[utoipa::path(get, path = "/v1/installations/{installation}/series", tag = "stability",
    params(("installation" = String, Path),
        ("parameter" = String, Query, description = "e.g. boresight.kappa, eo_std_attitude.kappa, dg_forecast.z"),
        ("from" = Option<String>, Query), ("to" = Option<String>, Query), ("window_days" = Option<u32>, Query)),
    responses((status = 200, description = "rows"), (status = 400, description = "unknown parameter or bad query"),
        (status = 404, description = "no such installation")))]
pub async fn get_series(
    State(state): State<AppState>,
    Path(installation): Path<String>,
    _auth: Authorized<Read>,
    query: Result<Query<HashMap<String, String>>, QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(query) = query.map_err(|e| ApiError::Unparseable(e.body_text()))?;
    check_query(&query, &["parameter", "from", "to", "window_days"])?;
    // Refuse an unknown name before any work.
    let parameter = SeriesParameter::parse(query.get("parameter").map_or("", String::as_str))
        .map_err(|e| ApiError::Unparseable(e.to_string()))?;
    // Flags and rolling statistics are judged over all days, so that zooming a dashboard
    // does not change them; `from`/`to` only select the rows.
    let (from, to) = range(&query)?;
    let all = ReportQuery {
        from: None,
        to: None,
        ..report_query(&query)?
    };
    let rows = state
        .reports
        .series(
            &state.store,
            &installation,
            &state.defaults,
            all,
            parameter,
            RowRange { from, to },
        )
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no installation {installation:?}")))?;
    Ok(Json(rows).into_response())
}

#[derive(Debug, Serialize)]
pub struct RecommendationAnswer {
    installation: String,
    on: NaiveDate,
    angle_unit: String,
    /// The recommendation in force on `on`, judged with today's flags and reviews.
    recommended: Option<RecommendationEntry>,
    /// What the service had actually issued by the end of `on` (UTC), if it had.
    issued: Option<IssuedRecommendation>,
}

/// The calibration recommended on a date: as judged today, and as the service issued it then.
#[utoipa::path(get, path = "/v1/installations/{installation}/recommendation", tag = "stability",
    params(("installation" = String, Path), ("on" = Option<String>, Query, description = "YYYY-MM-DD, default today")),
    responses((status = 200, description = "recommended and issued"), (status = 400, description = "bad query"),
        (status = 404, description = "no such installation")))]
pub async fn recommendation(
    State(state): State<AppState>,
    Path(installation): Path<String>,
    _auth: Authorized<Read>,
    query: Result<Query<HashMap<String, String>>, QueryRejection>,
) -> Result<Json<RecommendationAnswer>, ApiError> {
    let Query(query) = query.map_err(|e| ApiError::Unparseable(e.body_text()))?;
    check_query(&query, &["on"])?;
    let on = query_day(&query, "on")?.unwrap_or_else(|| Utc::now().date_naive());
    let (_, inputs) = state
        .reports
        .inputs(&state.store, &installation, &state.defaults)
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no installation {installation:?}")))?;
    let unit = inputs.unit;
    let history = blocking(move || {
        let options = inputs.options(None, None, None);
        recommendation_history(&inputs.records, &inputs.reviews, &inputs.events, &options)
    })
    .await?;
    Ok(Json(RecommendationAnswer {
        recommended: recommended_on(&history, on).cloned(),
        issued: state.store.issued_recommendation(&installation, on).await?,
        installation,
        on,
        angle_unit: unit.name().to_string(),
    }))
}
