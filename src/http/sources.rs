//! The native files a flight was posted as (multipart ingest), for audit: their list and each
//! one byte for byte.

use axum::Json;
use axum::Router;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use super::AppState;
use super::auth::{Authorized, Read};
use super::error::ApiError;
use crate::store::sources::SourceSummary;

pub fn router() -> Router<AppState> {
    Router::new()
        .route(
            "/v1/installations/{installation}/flights/{flight_id}/sources",
            get(list_sources),
        )
        .route(
            "/v1/installations/{installation}/flights/{flight_id}/sources/{position}",
            get(get_source),
        )
}

/// The files a flight was converted from, in posting order (empty for a JSON ingest).
#[utoipa::path(get, path = "/v1/installations/{installation}/flights/{flight_id}/sources", tag = "flights",
    params(("installation" = String, Path), ("flight_id" = String, Path)),
    responses((status = 200, description = "the stored parts", body = [SourceSummary]), (status = 404, description = "no such flight")))]
pub async fn list_sources(
    State(state): State<AppState>,
    Path((installation, flight_id)): Path<(String, String)>,
    _auth: Authorized<Read>,
) -> Result<Json<Vec<SourceSummary>>, ApiError> {
    state
        .store
        .flight_sources(&installation, &flight_id)
        .await?
        .map(Json)
        .ok_or_else(|| {
            ApiError::NotFound(format!(
                "no flight {flight_id:?} in installation {installation:?}"
            ))
        })
}

/// One file as it was posted; its SHA-256 in `x-dgcal-sha256`.
#[utoipa::path(get, path = "/v1/installations/{installation}/flights/{flight_id}/sources/{position}", tag = "flights",
    params(("installation" = String, Path), ("flight_id" = String, Path), ("position" = i64, Path)),
    responses((status = 200, description = "the bytes", content_type = "application/octet-stream"), (status = 404, description = "no such source")))]
pub async fn get_source(
    State(state): State<AppState>,
    Path((installation, flight_id, position)): Path<(String, String, String)>,
    _auth: Authorized<Read>,
) -> Result<Response, ApiError> {
    let not_found = || {
        ApiError::NotFound(format!(
            "no source {position:?} of flight {flight_id:?} in installation {installation:?}"
        ))
    };
    let Ok(n) = position.parse::<i64>() else {
        return Err(not_found());
    };
    let (summary, bytes) = state
        .store
        .flight_source(&installation, &flight_id, n)
        .await?
        .ok_or_else(not_found)?;
    // The stored name has no path or control characters (checked at ingest); quotes escaped.
    let disposition = format!(
        "attachment; filename=\"{}\"",
        summary.file_name.replace(['"', '\\'], "_")
    );
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (header::CONTENT_DISPOSITION, disposition),
            (
                header::HeaderName::from_static("x-dgcal-sha256"),
                summary.sha256,
            ),
        ],
        bytes,
    )
        .into_response())
}
