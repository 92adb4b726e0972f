//! Reports people can file (issue 12): `GET …/flights/{flight_id}/report.html` and `GET
//! /v1/installations/{installation}/report.html`, self-contained HTML (inline SVG, no script)
//! that prints to PDF from the browser as it shows.

mod flight;
mod html;
mod installation;

use axum::Router;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use super::AppState;
use super::auth::{Authorized, Read};
use super::error::ApiError;
use crate::adjust::result::AdjustmentResult;
use crate::monitoring::ReportQuery;
use crate::stability::recommendation_history;
use crate::telemetry::spawn_blocking_in_span;

pub fn router() -> Router<AppState> {
    Router::new()
        .route(
            "/v1/installations/{installation}/flights/{flight_id}/report.html",
            get(flight_report),
        )
        .route(
            "/v1/installations/{installation}/report.html",
            get(installation_report),
        )
}

fn html(body: String) -> Response {
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], body).into_response()
}

/// The per-flight calibration report of the flight's latest result.
#[utoipa::path(get, path = "/v1/installations/{installation}/flights/{flight_id}/report.html",
    tag = "reports", params(("installation" = String, Path), ("flight_id" = String, Path)),
    responses((status = 200, description = "text/html"), (status = 404, description = "no result")))]
pub async fn flight_report(
    State(state): State<AppState>,
    Path((installation, flight_id)): Path<(String, String)>,
    _auth: Authorized<Read>,
) -> Result<Response, ApiError> {
    let (_, json) = state
        .store
        .latest_result(&installation, &flight_id)
        .await?
        .ok_or_else(|| {
            ApiError::NotFound(format!(
                "no result for flight {flight_id:?} of {installation:?} (yet)"
            ))
        })?;
    let result: AdjustmentResult = serde_json::from_str(&json)
        .map_err(|e| ApiError::Internal(format!("stored result does not decode: {e}")))?;
    let report = state
        .reports
        .report(
            &state.store,
            &installation,
            &state.defaults,
            ReportQuery::default(),
        )
        .await?
        .ok_or_else(|| ApiError::NotFound(format!("no installation {installation:?}")))?;
    let unit = crate::stability::DisplayUnit::parse(&report.angle_unit).unwrap_or_default();
    let page = spawn_blocking_in_span(move || {
        let day = report
            .days
            .iter()
            .find(|d| d.flights.contains(&result.flight_id));
        flight::render(&result, unit, day)
    })
    .await
    .map_err(|e| ApiError::Internal(format!("report task: {e}")))?;
    Ok(html(page))
}

/// The long-term report of the installation.
#[utoipa::path(get, path = "/v1/installations/{installation}/report.html", tag = "reports",
    params(("installation" = String, Path)),
    responses((status = 200, description = "text/html"), (status = 404)))]
pub async fn installation_report(
    State(state): State<AppState>,
    Path(installation): Path<String>,
    _auth: Authorized<Read>,
) -> Result<Response, ApiError> {
    let missing = || ApiError::NotFound(format!("no installation {installation:?}"));
    let report = state
        .reports
        .report(
            &state.store,
            &installation,
            &state.defaults,
            ReportQuery::default(),
        )
        .await?
        .ok_or_else(missing)?;
    let (_, inputs) = state
        .reports
        .inputs(&state.store, &installation, &state.defaults)
        .await?
        .ok_or_else(missing)?;
    let page = spawn_blocking_in_span(move || {
        let options = inputs.options(None, None, None);
        let history =
            recommendation_history(&inputs.records, &inputs.reviews, &inputs.events, &options);
        installation::render(&report, &history, options.angle_unit)
    })
    .await
    .map_err(|e| ApiError::Internal(format!("report task: {e}")))?;
    Ok(html(page))
}
