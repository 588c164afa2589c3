//! The HTTP surface: REST under `/v1`, the episode WebSocket and its read-only watch stream,
//! health, metrics, `/openapi.json`, `/docs` and the browser console at `/console`. Routes are
//! collected with utoipa-axum so the served OpenAPI document is generated from the very handlers
//! that answer. The API layer knows episodes only through `episode::Registry`
//! and `EpisodeHandle`; it holds no episode state of its own.

pub mod auth;
pub mod console;
pub mod error;
pub mod frames;
pub mod handover;
pub mod listener;
pub mod openapi;
pub mod rest;
pub mod socket;
pub mod viewer;
pub mod ws;

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use axum::Router;
use axum::http::{HeaderName, HeaderValue, StatusCode};
use metrics_exporter_prometheus::PrometheusHandle;
use tokio::sync::watch;
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::timeout::TimeoutLayer;
use tower_http::trace::TraceLayer;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;
use utoipa_swagger_ui::SwaggerUi;

use crate::config::Settings;
use crate::episode::Registry;
use ws::FrameLimits;

/// What every handler can reach. Cloned per request; everything in it is shared or small.
#[derive(Clone)]
pub struct AppState {
    pub registry: Arc<Registry>,
    pub metrics: PrometheusHandle,
    pub frame_limits: FrameLimits,
    pub public_url: Option<String>,
    pub admin_token_sha256: Option<String>,
    /// When set, creating an episode needs this token (or the admin's).
    pub create_token_sha256: Option<String>,
    /// Flips to true at shutdown; WebSockets close on it.
    pub shutdown: watch::Receiver<bool>,
    /// False once shutdown has begun (`/readyz` answers 503).
    pub ready: Arc<AtomicBool>,
}

fn api_routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(openapi::ApiDoc::openapi())
        .routes(routes!(rest::create_episode, rest::list_episodes))
        .routes(routes!(rest::get_episode, rest::delete_episode))
        .routes(routes!(rest::post_feedback))
        .routes(routes!(rest::release_episode))
        .routes(routes!(rest::get_memory))
        .routes(routes!(rest::get_recording))
        .routes(routes!(rest::open_stream))
        .routes(routes!(rest::watch_episode))
        .routes(routes!(rest::healthz))
        .routes(routes!(rest::readyz))
        .routes(routes!(rest::metrics))
}

/// The OpenAPI document the server serves at `/openapi.json`.
pub fn openapi() -> utoipa::openapi::OpenApi {
    api_routes().split_for_parts().1
}

/// The whole application with its middleware.
pub fn router(state: AppState, settings: &Settings) -> Router {
    let (routes, spec) = api_routes().with_state(state).split_for_parts();
    let request_id = HeaderName::from_static("x-request-id");
    let cors = settings.cors_allow_origin.as_deref().map(|origin| {
        let allow = match origin {
            "*" => AllowOrigin::any(),
            o => AllowOrigin::exact(HeaderValue::from_str(o).unwrap_or(HeaderValue::from_static("null"))),
        };
        CorsLayer::new()
            .allow_origin(allow)
            .allow_headers(tower_http::cors::Any)
            .allow_methods(tower_http::cors::Any)
    });
    let app = routes
        .merge(SwaggerUi::new("/docs").url("/openapi.json", spec))
        .merge(console::router())
        .layer(RequestBodyLimitLayer::new(settings.body_limit_bytes))
        .layer(TimeoutLayer::with_status_code(
            StatusCode::REQUEST_TIMEOUT,
            Duration::from_millis(settings.request_timeout_ms),
        ))
        .layer(axum::middleware::map_response(error::json_errors))
        .layer(axum::middleware::from_fn(error::locate_redirects))
        .layer(PropagateRequestIdLayer::new(request_id.clone()))
        // The span names the path, never the query: a WebSocket may carry its token as `?token=`.
        .layer(TraceLayer::new_for_http().make_span_with(|req: &axum::http::Request<axum::body::Body>| {
            let id = req.headers().get("x-request-id").and_then(|v| v.to_str().ok()).unwrap_or("-");
            tracing::debug_span!("request", method = %req.method(), path = %req.uri().path(), request_id = %id)
        }))
        .layer(SetRequestIdLayer::new(request_id, MakeRequestUuid));
    match cors {
        Some(cors) => app.layer(cors),
        None => app,
    }
}
