//! Jobs: `GET /v1/jobs/{job}`.

use axum::extract::{Path, State};
use axum::routing::get;
use axum::{Json, Router};
use serde::Serialize;

use super::AppState;
use super::auth::{Authorized, Read};
use super::error::ApiError;
use crate::store::{JobId, JobState};

pub fn router() -> Router<AppState> {
    Router::new().route("/v1/jobs/{job}", get(get_job))
}

/// A job's state (api-v1.md: `id`, `state`, `error`?, `result_url`?).
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct JobStatus {
    pub id: i64,
    pub state: JobState,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Where the result is, once the job succeeded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result_url: Option<String>,
    pub installation: String,
    pub flight_id: String,
    pub attempts: i64,
    /// The adjustment options a rerun asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub options_override: Option<serde_json::Value>,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
}

/// The state of a job.
#[utoipa::path(get, path = "/v1/jobs/{job}", tag = "jobs", params(("job" = i64, Path)),
    responses((status = 200, body = JobStatus), (status = 404)))]
pub async fn get_job(
    State(state): State<AppState>,
    Path(job): Path<String>,
    _auth: Authorized<Read>,
) -> Result<Json<JobStatus>, ApiError> {
    let not_found = || ApiError::NotFound(format!("no job {job:?}"));
    let id = job.parse::<i64>().map(JobId).map_err(|_| not_found())?;
    let view = state.store.get_job(id).await?.ok_or_else(not_found)?;
    let result_url = (view.state == JobState::Succeeded).then(|| {
        format!(
            "/v1/installations/{}/flights/{}/result",
            view.installation, view.flight_id
        )
    });
    Ok(Json(JobStatus {
        id: view.id.0,
        state: view.state,
        error: view.error,
        result_url,
        installation: view.installation,
        flight_id: view.flight_id,
        attempts: view.attempts,
        options_override: view.options_override,
        created_at: view.created_at,
        started_at: view.started_at,
        finished_at: view.finished_at,
    }))
}
