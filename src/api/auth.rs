//! Access: every request that reads or steers an episode carries that episode's token as
//! `Authorization: Bearer <token>` (WebSocket clients may use `?token=`). The configured admin token
//! opens every episode and the listing. Tokens are compared as SHA-256 digests in constant time.
//! The registry checks a caller against an episode before it revives it from storage.

use axum::http::{HeaderMap, header};

use super::AppState;
use super::error::ApiError;
use crate::episode::token_digest;

/// Who is calling: the digest of the token they presented, and whether it is the admin's. A
/// request without a token is refused (401) before anything is looked up, so it cannot tell an
/// unknown id from an existing one.
pub struct Caller {
    digest: String,
    admin: bool,
    /// Forwarded only to another replica of this server, asking it to hand an episode over.
    token: String,
}

impl Caller {
    pub fn from_request(
        state: &AppState,
        headers: &HeaderMap,
        query_token: Option<&str>,
    ) -> Result<Self, ApiError> {
        // An empty `?token=` is no token: it never opens anything.
        let query_token = query_token.map(str::trim).filter(|t| !t.is_empty());
        let token = bearer(headers)?
            .or(query_token)
            .ok_or(ApiError::Unauthorized("missing token: send `Authorization: Bearer <token>`"))?;
        let digest = token_digest(token);
        let admin = state.admin_token_sha256.as_ref().is_some_and(|a| same(&digest, a));
        Ok(Self { digest, admin, token: token.to_string() })
    }

    /// Whether this caller may use the episode whose token digest is `episode_token_sha256`.
    pub fn may(&self, episode_token_sha256: &str) -> bool {
        self.admin || same(&self.digest, episode_token_sha256)
    }

    /// Whether this caller may create an episode on a server that requires `create_token`.
    pub fn may_create(&self, state: &AppState) -> bool {
        self.admin || state.create_token_sha256.as_ref().is_some_and(|c| same(&self.digest, c))
    }

    /// The token presented, for a handover request to another replica (never logged).
    pub fn token(&self) -> &str {
        &self.token
    }

    /// Admin-only routes.
    pub fn require_admin(&self) -> Result<(), ApiError> {
        if self.admin { Ok(()) } else { Err(ApiError::Forbidden) }
    }
}

fn bearer(headers: &HeaderMap) -> Result<Option<&str>, ApiError> {
    let Some(value) = headers.get(header::AUTHORIZATION) else { return Ok(None) };
    let value = value.to_str().map_err(|_| ApiError::Unauthorized("malformed Authorization header"))?;
    match value.split_once(' ') {
        Some((scheme, token)) if scheme.eq_ignore_ascii_case("bearer") && !token.trim().is_empty() => {
            Ok(Some(token.trim()))
        }
        _ => Err(ApiError::Unauthorized("expected `Authorization: Bearer <token>`")),
    }
}

/// Equality that takes the same time wherever the strings differ.
fn same(a: &str, b: &str) -> bool {
    a.len() == b.len() && a.bytes().zip(b.bytes()).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
