//! Handover between replicas over the API: a replica that got a call for an episode another live
//! replica runs asks that one to release it (`POST /v1/episodes/{id}/release`,
//! `rest::release_episode`), naming itself and presenting its secret
//! (`auth::Caller::require_replica`). The episode layer sees this only as its `Handover`
//! interface; the route's path is known here, beside the handler that answers it.

use std::time::Duration;

use super::auth::REPLICA_HEADER;
use crate::episode::{Credentials, Handover};

/// The release route, as `rest::release_episode` serves it.
pub const RELEASE_PATH: &str = "/v1/episodes/{id}/release";

/// How long a replica waits for another to answer a handover request.
const HANDOVER_TIMEOUT: Duration = Duration::from_secs(2);

/// Handover requests sent over HTTP to the other replica's API.
#[derive(Debug)]
pub struct HttpHandover {
    http: reqwest::Client,
}

impl HttpHandover {
    pub fn new() -> HttpHandover {
        let http = reqwest::Client::builder().timeout(HANDOVER_TIMEOUT).build().unwrap_or_default();
        HttpHandover { http }
    }
}

impl Default for HttpHandover {
    fn default() -> Self {
        Self::new()
    }
}

#[async_trait::async_trait]
impl Handover for HttpHandover {
    async fn ask(&self, url: &str, id: &str, from: &Credentials) -> bool {
        let target = format!("{}{}", url.trim_end_matches('/'), RELEASE_PATH.replace("{id}", id));
        let request = self.http.post(&target).bearer_auth(&from.secret).header(REPLICA_HEADER, &from.replica);
        match request.send().await {
            Ok(resp) if resp.status().is_success() => true,
            Ok(resp) => {
                tracing::info!(episode = %id, owner = %url, status = %resp.status(), "the owner kept the episode");
                false
            }
            Err(e) => {
                tracing::info!(episode = %id, owner = %url, error = %e, "the owner did not answer a handover");
                false
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_release_path_is_a_route_the_api_serves() {
        let doc = crate::api::openapi();
        let item = doc.paths.paths.get(RELEASE_PATH).expect("the release route is in the OpenAPI document");
        assert!(item.post.is_some(), "the release route answers POST");
    }
}
