//! Access: every request that reads or steers an episode carries that episode's token as
//! `Authorization: Bearer <token>` (WebSocket clients may use `?token=`). The configured admin token
//! opens every episode and the listing. Tokens are compared as SHA-256 digests in constant time.

use axum::http::{HeaderMap, header};

use super::AppState;
use super::error::ApiError;
use crate::episode::{Lookup, token_digest};

/// Checks the caller may touch `episode` (or, when `None`, the admin-only listing).
pub fn authorize(
    state: &AppState,
    headers: &HeaderMap,
    query_token: Option<&str>,
    episode: Option<&Lookup>,
) -> Result<(), ApiError> {
    let token = bearer(headers)?
        .or(query_token)
        .ok_or(ApiError::Unauthorized("missing token: send `Authorization: Bearer <token>`"))?;
    let digest = token_digest(token);
    if let Some(admin) = &state.admin_token_sha256
        && same(&digest, admin)
    {
        return Ok(());
    }
    match episode {
        Some(found) if same(&digest, found.token_sha256()) => Ok(()),
        _ => Err(ApiError::Forbidden),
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
