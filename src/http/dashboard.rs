//! The dashboard (issue 4): three static files compiled into the binary, so the service serves
//! it air-gapped, with no CDN and nothing to deploy beside the executable. The page reads the
//! same `/v1` endpoints as every other client.

use axum::Router;
use axum::http::header;
use axum::response::{IntoResponse, Redirect};
use axum::routing::get;

use super::AppState;

const INDEX: &str = include_str!("../../assets/dashboard/index.html");
const APP: &str = include_str!("../../assets/dashboard/app.js");
const STYLE: &str = include_str!("../../assets/dashboard/style.css");
const DEMO: &str = include_str!("../../assets/dashboard/demo.json");

/// `no-cache`: the browser revalidates, so an upgraded service never runs yesterday's script.
fn asset(content_type: &'static str, body: &'static str) -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
}

pub fn router() -> Router<AppState> {
    let index = || async { asset("text/html; charset=utf-8", INDEX) };
    Router::new()
        .route("/", get(index))
        .route(
            "/dashboard",
            get(|| async { Redirect::permanent("/dashboard/") }),
        )
        .route("/dashboard/", get(index))
        .route("/dashboard/index.html", get(index))
        .route(
            "/dashboard/app.js",
            get(|| async { asset("text/javascript; charset=utf-8", APP) }),
        )
        .route(
            "/dashboard/style.css",
            get(|| async { asset("text/css; charset=utf-8", STYLE) }),
        )
        .route(
            "/dashboard/demo.json",
            get(|| async { asset("application/json", DEMO) }),
        )
}
