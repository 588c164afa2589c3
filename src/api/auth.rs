//! Access: every request that reads or steers an episode carries that episode's token as
//! `Authorization: Bearer <token>` (WebSocket clients may use `?token=`). An episode has two: the
//! control token steers and reads it; the watch token, for console links, only reads it (its
//! state, memory and watch stream). The configured admin token
//! opens every episode and the listing. Tokens are compared as SHA-256 digests in constant time.
//! The registry checks a caller against an episode before it revives it from storage. Releasing an
//! episode is a call between replicas: the caller names itself in `Salm-Replica` and presents that
//! replica's secret, whose digest its live replica row holds (or the admin token).

use axum::http::{HeaderMap, header};

use super::AppState;
use super::error::ApiError;
use crate::episode::{Access, Keys, token_digest};

/// Who is calling: the digest of the token they presented, and whether it is the admin's. A
/// request without a token is refused (401) before anything is looked up, so it cannot tell an
/// unknown id from an existing one.
pub struct Caller {
    digest: String,
    admin: bool,
}

/// The header a replica names itself in when it asks another to release an episode.
pub const REPLICA_HEADER: &str = "salm-replica";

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
        Ok(Self { digest, admin })
    }

    /// Whether this caller may steer the episode that `keys` open (send feedback, end it, open
    /// its robot socket) and read it: its control token or the admin's.
    pub fn may(&self, keys: Keys) -> Access {
        if self.admin || same(&self.digest, keys.token_sha256) {
            Access::Granted
        } else if self.watches(keys) {
            Access::ReadOnly
        } else {
            Access::Denied
        }
    }

    /// Whether this caller may read the episode (its state, memory and watch stream): its watch
    /// token too.
    pub fn may_watch(&self, keys: Keys) -> Access {
        match self.may(keys) {
            Access::ReadOnly => Access::Granted,
            other => other,
        }
    }

    fn watches(&self, keys: Keys) -> bool {
        keys.watch_token_sha256.is_some_and(|w| same(&self.digest, w))
    }

    /// Whether this caller may create an episode on a server that requires `create_token`.
    pub fn may_create(&self, state: &AppState) -> bool {
        self.admin || state.create_token_sha256.as_ref().is_some_and(|c| same(&self.digest, c))
    }

    /// Replica-to-replica routes: the admin, or a live replica of this database (named in
    /// `Salm-Replica`) presenting its secret.
    pub async fn require_replica(&self, state: &AppState, headers: &HeaderMap) -> Result<(), ApiError> {
        if self.admin {
            return Ok(());
        }
        let named = headers.get(REPLICA_HEADER).and_then(|v| v.to_str().ok()).map(str::trim);
        let secret = match named.filter(|r| !r.is_empty()) {
            Some(replica) => state.registry.replica_secret(replica).await?,
            None => None,
        };
        if secret.is_some_and(|d| same(&self.digest, &d)) {
            Ok(())
        } else {
            Err(ApiError::Refused(
                "releasing an episode is asked by one replica of another (or by the admin); an episode's token does not open it"
                    .to_string(),
            ))
        }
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
