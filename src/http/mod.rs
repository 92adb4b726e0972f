//! The HTTP API (api-v1.md): one router per resource, merged in [`app`], the one
//! [`ApiError`], and the layers every request passes: request id, trace span, load shedding
//! and a global concurrency limit, a timeout, a body limit, metrics.
//!
//! To add a resource (the stability routes of issue 4): write `src/http/stability.rs` with
//! `pub fn router() -> Router<AppState>`, declare it below and merge it in [`app`]; its
//! queries go into `src/store/stability.rs` as `impl Store` methods.

pub mod auth;
pub mod body;
pub mod conflict;
pub mod dashboard;
pub mod error;
pub mod flights;
pub mod installations;
pub mod jobs;
pub mod native_ingest;
pub mod ops;
pub mod overview;
pub mod reports;
pub mod server;
pub mod sources;
pub mod stability;
pub mod webhooks;
pub mod withdrawals;

use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::Router;
use axum::error_handling::HandleErrorLayer;
use axum::extract::{DefaultBodyLimit, MatchedPath, Request};
use axum::http::HeaderName;
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use metrics_exporter_prometheus::PrometheusHandle;
use tokio::sync::Notify;
use tower::ServiceBuilder;
use tower::limit::GlobalConcurrencyLimitLayer;
use tower_http::LatencyUnit;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::trace::{DefaultOnResponse, TraceLayer};
use utoipa::OpenApi;

pub use auth::Authenticator;
pub use error::ApiError;

use crate::flight::FlightDefaults;
use crate::monitoring::{ForecastRefresher, ReportCache};
use crate::settings::Settings;
use crate::store::Store;

/// What every handler can reach.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub settings: Arc<Settings>,
    /// The service's fallback sigmas and options (from `settings.defaults`).
    pub defaults: Arc<FlightDefaults>,
    /// Wakes the worker pool after a job was queued.
    pub wake: Arc<Notify>,
    pub auth: Arc<Authenticator>,
    pub metrics: PrometheusHandle,
    /// Keeps DG forecasts and issued recommendations current after writes.
    pub forecasts: ForecastRefresher,
    /// Analysed stability reports, kept while the installation's data stand still.
    pub reports: ReportCache,
    /// The memory budget of request bodies being read, in KiB permits.
    pub body_budget: Arc<tokio::sync::Semaphore>,
}

impl AppState {
    pub fn new(
        store: Store,
        settings: Settings,
        wake: Arc<Notify>,
        forecasts: ForecastRefresher,
        reports: ReportCache,
    ) -> Self {
        Self {
            forecasts,
            reports,
            store,
            defaults: Arc::new(settings.defaults.flight_defaults()),
            auth: Arc::new(Authenticator::new(&settings.auth)),
            body_budget: Arc::new(tokio::sync::Semaphore::new(kib(
                settings.body_memory_budget_bytes
            ))),
            settings: Arc::new(settings),
            wake,
            metrics: ops::metrics_handle(),
        }
    }
}

#[derive(OpenApi)]
#[openapi(
    info(title = "dgcal", description = "GNSS/INS camera system calibration monitoring (api-v1)"),
    paths(
        flights::post_flight, flights::list_flights, flights::get_result, flights::result_history, flights::rerun,
        sources::list_sources, sources::get_source,
        jobs::get_job, jobs::list_jobs,
        installations::put_installation, installations::get_installation, installations::list_installations,
        installations::settings_history, overview::overview,
        withdrawals::withdraw, withdrawals::restore, withdrawals::history,
        webhooks::create_webhook, webhooks::list_webhooks, webhooks::delete_webhook,
        webhooks::deliveries, webhooks::test_webhook,
        reports::flight_report, reports::installation_report,
        ops::healthz, ops::readyz, ops::metrics_text, ops::openapi,
        stability::import_calibrations, stability::put_review, stability::post_event,
        stability::list_events, stability::stability, stability::get_series,
        stability::recommendation,
    ),
    components(schemas(
        flights::Accepted, flights::RerunRequest, jobs::JobStatus,
        crate::store::Installation, crate::store::InstallationSettings, crate::store::PriorSettings,
        crate::store::FlightSummary, crate::store::ResultSummary, crate::store::sources::SourceSummary,
    )),
    modifiers(&BearerAuth),
)]
pub struct ApiDoc;

struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

const REQUEST_ID: HeaderName = HeaderName::from_static("x-request-id");

/// The whole API with its layers. The probes (`/healthz`, `/readyz`) pass outside load
/// shedding, the concurrency limit and the body budget: a busy service is alive and ready.
pub fn app(state: AppState) -> Router {
    let settings = state.settings.clone();
    let routes = Router::new()
        .merge(flights::router())
        .merge(jobs::router())
        .merge(installations::router())
        .merge(ops::router())
        .merge(stability::router())
        .merge(withdrawals::router())
        .merge(sources::router())
        .merge(webhooks::router())
        .merge(reports::router())
        .merge(overview::router())
        .merge(dashboard::router())
        .fallback(|| async { ApiError::NotFound("no such resource".into()) })
        .method_not_allowed_fallback(|| async { ApiError::MethodNotAllowed });
    let overload = ServiceBuilder::new()
        .layer(HandleErrorLayer::new(overloaded))
        .load_shed()
        .layer(GlobalConcurrencyLimitLayer::new(
            settings.max_concurrent_requests,
        ))
        .timeout(settings.request_timeout());
    let on_response = DefaultOnResponse::new()
        .level(tracing::Level::INFO)
        .latency_unit(LatencyUnit::Millis);
    let trace = TraceLayer::new_for_http()
        .on_response(on_response)
        .make_span_with(|request: &Request| {
            // Sanitised before this layer: printable and bounded.
            let id = request
                .headers()
                .get(&REQUEST_ID)
                .and_then(|v| v.to_str().ok())
                .unwrap_or("");
            tracing::info_span!(
                "request",
                request.id = %id,
                method = %method_label(request.method()),
                uri = %request.uri().path(),
                principal = tracing::field::Empty,
            )
        });
    let api = routes
        .layer(middleware::from_fn_with_state(state.clone(), body_budget))
        .layer(middleware::from_fn(track))
        .layer(DefaultBodyLimit::max(settings.body_limit_bytes))
        .layer(overload);
    let probes = ops::probes().layer(middleware::from_fn(track));
    api.merge(probes)
        .layer(PropagateRequestIdLayer::new(REQUEST_ID))
        .layer(trace)
        .layer(SetRequestIdLayer::new(REQUEST_ID, MakeRequestUuid))
        .layer(middleware::map_request(sanitize_request_id))
        .with_state(state)
}

/// KiB permits of the body budget for `bytes` (at least one).
fn kib(bytes: usize) -> usize {
    bytes
        .div_ceil(1024)
        .clamp(1, tokio::sync::Semaphore::MAX_PERMITS)
}

/// Whether `id` is a request id worth keeping: `[A-Za-z0-9._-]{1,64}`.
pub fn acceptable_request_id(id: &[u8]) -> bool {
    (1..=64).contains(&id.len())
        && id
            .iter()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'))
}

/// Drops a client's `x-request-id` that is not a bounded printable token (log forgery), so
/// that one is generated instead.
async fn sanitize_request_id(mut request: Request) -> Request {
    let headers = request.headers_mut();
    let ids: Vec<_> = headers.get_all(&REQUEST_ID).iter().collect();
    if ids.len() > 1
        || ids
            .first()
            .is_some_and(|v| !acceptable_request_id(v.as_bytes()))
    {
        headers.remove(&REQUEST_ID);
    }
    request
}

/// Holds room in the body budget for the request's body while it is handled: its declared
/// length, or the body limit where none is declared. Waits for room (bounded by the request
/// timeout, which answers 503); bodiless requests pass.
async fn body_budget(
    axum::extract::State(state): axum::extract::State<AppState>,
    request: Request,
    next: Next,
) -> Response {
    use axum::http::{Method, header};
    let declared = request
        .headers()
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<usize>().ok());
    let carries_body = declared.is_some_and(|n| n > 0)
        || (declared.is_none()
            && matches!(
                *request.method(),
                Method::POST | Method::PUT | Method::PATCH
            ));
    if !carries_body {
        return next.run(request).await;
    }
    let limit = state.settings.body_limit_bytes;
    let bytes = declared.unwrap_or(limit);
    if bytes > limit {
        return ApiError::PayloadTooLarge { limit }.into_response();
    }
    let permits = u32::try_from(kib(bytes)).unwrap_or(u32::MAX);
    let Ok(_room) = state.body_budget.clone().acquire_many_owned(permits).await else {
        return ApiError::Unavailable("the service is shutting down".into()).into_response();
    };
    next.run(request).await
}

/// The method as a metrics label: the standard methods by name, anything else `other`, so
/// that invented methods cannot create new series.
fn method_label(method: &axum::http::Method) -> &'static str {
    use axum::http::Method;
    match *method {
        Method::GET => "GET",
        Method::POST => "POST",
        Method::PUT => "PUT",
        Method::DELETE => "DELETE",
        Method::PATCH => "PATCH",
        Method::HEAD => "HEAD",
        Method::OPTIONS => "OPTIONS",
        _ => "other",
    }
}
/// Load shed, concurrency limit and timeout answer 503 with Retry-After.
async fn overloaded(error: tower::BoxError) -> Response {
    let error = if error.is::<tower::load_shed::error::Overloaded>() {
        metrics::counter!("dgcal_http_shed_total").increment(1);
        ApiError::Unavailable("the service is overloaded; retry later".into())
    } else if error.is::<tower::timeout::error::Elapsed>() {
        ApiError::Unavailable("the request timed out; retry later".into())
    } else {
        ApiError::Internal(error.to_string())
    };
    error.into_response()
}

/// Counts requests by route and status and records their duration.
async fn track(request: Request, next: Next) -> Response {
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_string(), |p| p.as_str().to_string());
    let method = method_label(request.method());
    let started = Instant::now();
    let response = next.run(request).await;
    let elapsed: Duration = started.elapsed();
    let status = response.status().as_u16().to_string();
    metrics::counter!("dgcal_http_requests_total", "route" => route.clone(), "method" => method, "status" => status)
        .increment(1);
    metrics::histogram!("dgcal_http_request_duration_seconds", "route" => route, "method" => method)
        .record(elapsed.as_secs_f64());
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_ids_are_bounded_printable_tokens() {
        for ok in [
            "a",
            "req-1.2_3",
            &"x".repeat(64),
            "550e8400-e29b-41d4-a716-446655440000",
        ] {
            assert!(acceptable_request_id(ok.as_bytes()), "{ok}");
        }
        for bad in [
            "",
            "a b",
            "a\nlevel=error msg=forged",
            &"x".repeat(65),
            "ü",
            "a\"b",
            "a=b",
        ] {
            assert!(!acceptable_request_id(bad.as_bytes()), "{bad:?}");
        }
    }

    #[test]
    fn invented_methods_share_one_label() {
        use axum::http::Method;
        assert_eq!(method_label(&Method::GET), "GET");
        for m in ["FOO", "BREW", "X1"] {
            assert_eq!(
                method_label(&Method::from_bytes(m.as_bytes()).unwrap()),
                "other"
            );
        }
        assert_eq!(kib(1), 1);
        assert_eq!(kib(0), 1);
        assert_eq!(kib(1025), 2);
    }
}
