//! The one HTTP error: every refusal leaves as `application/problem+json` (RFC 9457) with
//! `type`, `title`, `status`, `detail` and, where the input is at fault, a JSON `pointer`.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::flight::FlightError;
use crate::store::StoreError;

/// Seconds a client is told to wait after a 503.
pub const RETRY_AFTER_SECONDS: u64 = 5;

/// Every way a request can fail, each variant with its status.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// 400: the body is not JSON at all.
    #[error("{0}")]
    Unparseable(String),
    /// 422: JSON, but not a valid document or request; `pointer` names the field.
    #[error("{message}")]
    Invalid { pointer: String, message: String },
    /// 401: no token, or an unknown one.
    #[error("a valid bearer token is required")]
    Unauthorized,
    /// 403: the token lacks the scope.
    #[error("this token lacks the '{0}' scope")]
    Forbidden(&'static str),
    /// 403: the token is limited to other installations.
    #[error("this token may not act on installation {0:?}")]
    ForbiddenInstallation(String),
    /// 404.
    #[error("{0}")]
    NotFound(String),
    /// 405.
    #[error("method not allowed")]
    MethodNotAllowed,
    /// 409: same flight_id, other content.
    #[error("{0}")]
    Conflict(String),
    /// 413.
    #[error("the body exceeds the limit of {limit} bytes")]
    PayloadTooLarge { limit: usize },
    /// 415.
    #[error("expected Content-Type application/json")]
    UnsupportedMediaType,
    /// 503 with Retry-After: queue full, overloaded, timed out, database unavailable.
    #[error("{0}")]
    Unavailable(String),
    /// 500: logged in full, answered without detail.
    #[error("internal error: {0}")]
    Internal(String),
}

#[derive(Serialize)]
struct Problem<'a> {
    #[serde(rename = "type")]
    kind: String,
    title: &'a str,
    status: u16,
    detail: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pointer: Option<&'a str>,
}

impl ApiError {
    pub fn status(&self) -> StatusCode {
        match self {
            Self::Unparseable(_) => StatusCode::BAD_REQUEST,
            Self::Invalid { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            Self::Unauthorized => StatusCode::UNAUTHORIZED,
            Self::Forbidden(_) | Self::ForbiddenInstallation(_) => StatusCode::FORBIDDEN,
            Self::NotFound(_) => StatusCode::NOT_FOUND,
            Self::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            Self::Conflict(_) => StatusCode::CONFLICT,
            Self::PayloadTooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            Self::UnsupportedMediaType => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            Self::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
            Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The last part of the problem `type` URI.
    fn slug(&self) -> &'static str {
        match self {
            Self::Unparseable(_) => "unparseable",
            Self::Invalid { .. } => "invalid",
            Self::Unauthorized => "unauthorized",
            Self::Forbidden(_) | Self::ForbiddenInstallation(_) => "forbidden",
            Self::NotFound(_) => "not-found",
            Self::MethodNotAllowed => "method-not-allowed",
            Self::Conflict(_) => "conflict",
            Self::PayloadTooLarge { .. } => "too-large",
            Self::UnsupportedMediaType => "unsupported-media-type",
            Self::Unavailable(_) => "unavailable",
            Self::Internal(_) => "internal",
        }
    }

    pub fn invalid(pointer: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid {
            pointer: pointer.into(),
            message: message.into(),
        }
    }
}

impl From<FlightError> for ApiError {
    fn from(e: FlightError) -> Self {
        Self::invalid(e.pointer(), e.message())
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::Constraint(message) => Self::Invalid {
                pointer: String::new(),
                message,
            },
            e if e.is_retryable() => Self::Unavailable(format!("the database is busy: {e}")),
            e => Self::Internal(e.to_string()),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        let detail = match &self {
            // Internals are for the log (inside the request span), not for the client.
            Self::Internal(message) => {
                tracing::error!(error = %message, "request failed");
                "an internal error occurred; it has been logged".to_string()
            }
            other => other.to_string(),
        };
        let pointer = match &self {
            Self::Invalid { pointer, .. } => Some(pointer.as_str()),
            _ => None,
        };
        let problem = Problem {
            kind: format!("https://dgcal.dev/problems/{}", self.slug()),
            title: status.canonical_reason().unwrap_or("error"),
            status: status.as_u16(),
            detail,
            pointer,
        };
        let body = serde_json::to_vec(&problem).unwrap_or_default();
        let mut response = (status, body).into_response();
        let headers = response.headers_mut();
        headers.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        if status == StatusCode::SERVICE_UNAVAILABLE {
            headers.insert(header::RETRY_AFTER, HeaderValue::from(RETRY_AFTER_SECONDS));
        }
        if status == StatusCode::UNAUTHORIZED {
            headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        response
    }
}
