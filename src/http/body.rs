//! Request bodies: read whole within the configured limit (413 past it), and JSON decoded
//! with the pointer of the offending field (400 for non-JSON, 422 for a wrong shape).

use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, FailedToBufferBody};
use axum::extract::{FromRequest, Request};
use axum::http::header::CONTENT_TYPE;
use serde::de::DeserializeOwned;

use super::AppState;
use super::error::ApiError;

/// The raw body of a JSON request. Rejects a declared non-JSON content type (415) and a body
/// past `body_limit_bytes` (413).
#[derive(Debug)]
pub struct JsonBody(pub Bytes);

impl FromRequest<AppState> for JsonBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        if let Some(kind) = req.headers().get(CONTENT_TYPE) {
            let kind = kind
                .to_str()
                .unwrap_or("")
                .split(';')
                .next()
                .unwrap_or("")
                .trim()
                .to_ascii_lowercase();
            if kind != "application/json" && !kind.ends_with("+json") {
                return Err(ApiError::UnsupportedMediaType);
            }
        }
        let limit = state.settings.body_limit_bytes;
        match Bytes::from_request(req, state).await {
            Ok(bytes) => Ok(Self(bytes)),
            Err(BytesRejection::FailedToBufferBody(FailedToBufferBody::LengthLimitError(_))) => {
                Err(ApiError::PayloadTooLarge { limit })
            }
            Err(e) => Err(ApiError::Unparseable(e.body_text())),
        }
    }
}

/// 400 unless `bytes` is one JSON value.
pub fn ensure_json(bytes: &[u8]) -> Result<(), ApiError> {
    serde_json::from_slice::<serde::de::IgnoredAny>(bytes)
        .map(|_| ())
        .map_err(|e| ApiError::Unparseable(format!("the body is not JSON: {e}")))
}

/// Decodes `bytes` as `T`: 400 for non-JSON, 422 with the field's JSON pointer otherwise.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    ensure_json(bytes)?;
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    serde_path_to_error::deserialize(de).map_err(|e| {
        ApiError::invalid(
            crate::flight::path_to_pointer(e.path()),
            e.inner().to_string(),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[expect(dead_code, reason = "only decoded")]
    struct Body {
        a: Vec<Inner>,
    }

    #[derive(Debug, serde::Deserialize)]
    #[expect(dead_code, reason = "only decoded")]
    struct Inner {
        x: f64,
    }

    #[test]
    fn decode_names_the_field_and_separates_syntax_from_shape() {
        assert!(matches!(
            decode::<Body>(b"{\"a\": ["),
            Err(ApiError::Unparseable(_))
        ));
        match decode::<Body>(br#"{"a": [{"x": 1}, {"x": "one"}]}"#) {
            Err(ApiError::Invalid { pointer, .. }) => assert_eq!(pointer, "/a/1/x"),
            other => panic!("{other:?}"),
        }
        assert!(decode::<Body>(br#"{"a": []}"#).is_ok());
    }
}
