//! The browser console at `/console`: a page that watches an episode live (the watch stream), lets
//! the person talk to it (the feedback endpoint) and replays a finished one (its memory pages).
//! The files under `console/` are plain HTML, CSS and JavaScript embedded in the binary, so the
//! console needs no CDN, no network beyond this server and no build step. This module only serves
//! them; everything the page shows comes from the documented API.

use axum::Router;
use axum::http::header::{CACHE_CONTROL, CONTENT_SECURITY_POLICY, CONTENT_TYPE, X_CONTENT_TYPE_OPTIONS};
use axum::response::IntoResponse;
use axum::routing::get;

const INDEX_HTML: &str = include_str!("../../console/index.html");
const CONSOLE_JS: &str = include_str!("../../console/console.js");
const CONSOLE_CSS: &str = include_str!("../../console/console.css");

/// Everything the page loads comes from this server; the episode token lives in the page only.
const POLICY: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; \
    connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

/// The console's routes; they need no state.
pub fn router<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new()
        .route("/console", get(|| async { file("text/html; charset=utf-8", INDEX_HTML) }))
        .route("/console/", get(|| async { file("text/html; charset=utf-8", INDEX_HTML) }))
        .route("/console/console.js", get(|| async { file("text/javascript; charset=utf-8", CONSOLE_JS) }))
        .route("/console/console.css", get(|| async { file("text/css; charset=utf-8", CONSOLE_CSS) }))
}

/// The page's total weight, bytes (what a first visit downloads).
pub fn page_bytes() -> usize {
    INDEX_HTML.len() + CONSOLE_JS.len() + CONSOLE_CSS.len()
}

fn file(content_type: &'static str, body: &'static str) -> impl IntoResponse {
    (
        [
            (CONTENT_TYPE, content_type),
            // The files change only with the binary; a restart with a new one must not serve stale ones.
            (CACHE_CONTROL, "no-cache"),
            (CONTENT_SECURITY_POLICY, POLICY),
            (X_CONTENT_TYPE_OPTIONS, "nosniff"),
        ],
        body,
    )
}

#[cfg(test)]
mod tests {
    /// The console's stated budget: a first visit downloads under 300 KiB.
    #[test]
    fn the_console_weighs_under_300_kib() {
        assert!(super::page_bytes() < 300 * 1024, "{} bytes", super::page_bytes());
    }
}
