//! Operations: `/healthz`, `/readyz`, `/metrics` (Prometheus text), `/openapi.json`.

use std::sync::OnceLock;

use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use metrics_exporter_prometheus::{PrometheusBuilder, PrometheusHandle};
use serde_json::json;
use utoipa::OpenApi;

use super::AppState;
use super::auth::{Authorized, Read};
use super::error::ApiError;

/// Metrics and the OpenAPI document (inside the request limits).
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/metrics", get(metrics_text))
        .route("/openapi.json", get(openapi))
}

/// The liveness and readiness probes, served outside load shedding and the concurrency
/// limit.
pub fn probes() -> Router<AppState> {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
}

/// The process-wide Prometheus recorder, installed on first use (several apps in one test
/// process share it).
pub fn metrics_handle() -> PrometheusHandle {
    static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();
    HANDLE
        .get_or_init(|| {
            let seconds = [
                0.001, 0.005, 0.01, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0,
            ];
            let recorder = PrometheusBuilder::new()
                .set_buckets_for_metric(
                    metrics_exporter_prometheus::Matcher::Suffix("_seconds".into()),
                    &seconds,
                )
                .and_then(|b| {
                    b.set_buckets_for_metric(
                        metrics_exporter_prometheus::Matcher::Full(
                            "dgcal_adjustment_iterations".into(),
                        ),
                        &[1.0, 2.0, 3.0, 5.0, 8.0, 13.0, 20.0, 50.0, 100.0],
                    )
                })
                .expect("bucket lists are non-empty")
                .build_recorder();
            let handle = recorder.handle();
            // Another recorder may be installed already (a host program); then ours stays empty.
            let _ = metrics::set_global_recorder(recorder);
            handle
        })
        .clone()
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", tag = "operations", responses((status = 200)))]
pub async fn healthz() -> Json<serde_json::Value> {
    Json(json!({"status": "ok"}))
}

/// Readiness: the database file is the one opened, every migration is applied and a tiny
/// write commits (a full disk, a read-only or deleted file make it fail).
#[utoipa::path(get, path = "/readyz", tag = "operations", responses((status = 200), (status = 503)))]
pub async fn readyz(State(state): State<AppState>) -> Result<Json<serde_json::Value>, ApiError> {
    // Outside the request timeout: bound the probe itself (a locked database waits).
    match tokio::time::timeout(std::time::Duration::from_secs(5), state.store.ready()).await {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(ApiError::Unavailable(format!("not ready: {e}"))),
        Err(_) => {
            return Err(ApiError::Unavailable(
                "not ready: the database did not answer within 5 s".into(),
            ));
        }
    }
    Ok(Json(json!({"status": "ready"})))
}

/// Prometheus text: requests by route and status, queue depth, job durations, adjustment
/// iterations, failures.
#[utoipa::path(get, path = "/metrics", tag = "operations", responses((status = 200, content_type = "text/plain")))]
pub async fn metrics_text(
    State(state): State<AppState>,
    _auth: Authorized<Read>,
) -> Result<Response, ApiError> {
    let counts = state.store.queue_counts().await?;
    for (label, n) in [
        ("queued", counts.queued),
        ("running", counts.running),
        ("succeeded", counts.succeeded),
        ("failed", counts.failed),
    ] {
        metrics::gauge!("dgcal_jobs", "state" => label).set(n as f64);
    }
    state.metrics.run_upkeep();
    Ok((
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        state.metrics.render(),
    )
        .into_response())
}

/// The OpenAPI description, generated from the handlers.
#[utoipa::path(get, path = "/openapi.json", tag = "operations", responses((status = 200)))]
pub async fn openapi() -> Response {
    match super::ApiDoc::openapi().to_json() {
        Ok(json) => ([(header::CONTENT_TYPE, "application/json")], json).into_response(),
        Err(e) => ApiError::Internal(format!("openapi: {e}")).into_response(),
    }
}
