//! The OpenAPI 3.1 document's fixed parts: title, tags, the bearer security scheme, and the
//! WebSocket frame schemas, the watch stream's included (which no REST handler mentions, so they
//! are listed here). Paths are
//! added by utoipa-axum from the handlers. The committed copy is `openapi/openapi.json`;
//! `tests/it/openapi_drift.rs` fails when it differs (regenerate with
//! `SALM_UPDATE_OPENAPI=1 cargo test --test it openapi_drift`).

use utoipa::Modify;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};

use super::frames::{ClientFrame, ServerFrame, WatchFrame};

#[derive(utoipa::OpenApi)]
#[openapi(
    info(
        title = "SALM",
        description = "Human-in-loop socially-aware navigation. Create an episode, stream observations over \
            the WebSocket and get velocity commands back; send what the user says as feedback. Units follow \
            REP-103 (metres, seconds, m/s, world frame)."
    ),
    components(schemas(ClientFrame, ServerFrame, WatchFrame)),
    modifiers(&BearerAuth),
    tags(
        (name = "episodes", description = "Create, inspect, steer and end episodes"),
        (name = "stream", description = "The episode WebSocket, and the read-only watch stream"),
        (name = "ops", description = "Health, readiness, metrics")
    )
)]
pub struct ApiDoc;

struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        if let Some(components) = openapi.components.as_mut() {
            components.add_security_scheme(
                "bearer",
                SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
            );
        }
    }
}
