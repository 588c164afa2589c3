//! Leases: which replica runs each episode when several `salm serve` processes share one database.
//! A replica is one process, with a fresh id each start; it keeps its row in `replicas` alive
//! (`Replica::heartbeat`, every quarter of `lease`), and an episode's actor runs only on the replica
//! its `lease_owner` names. Another replica takes an episode over (`take`) only when that owner gave
//! it up at a clean stop or its row expired: it died, or has not reached the database for a whole
//! `lease`. After each renewal the registry compares what it runs with what the database says it
//! holds, and stops what another replica took (`Registry::give_up_taken`): a replica that was cut
//! off, or whose clock ran behind, learns it within a quarter lease. With one replica (the SQLite
//! default) nothing here ever waits: every lease is its own.
//!
//! Replicas compare their own clocks with the expiry another wrote, so their clocks must agree to
//! well within `lease` (NTP does). How one replica asks another to hand an episode over is the
//! API's business: this layer sees it only as a `Handover`, which the server provides.

use std::sync::Arc;
use std::time::Duration;

use super::EpisodeError;
use crate::memory::{Store, now_ms};
use crate::metric_names;

/// How often a replica waiting for another's lease asks again.
const POLL: Duration = Duration::from_millis(100);

/// How this replica (`from`) asks another, at `url`, to stop episode `id` and give its lease up;
/// whether it did. Provided by the server assembly (over the API).
#[async_trait::async_trait]
pub trait Handover: Send + Sync + std::fmt::Debug {
    async fn ask(&self, url: &str, id: &str, from: &Credentials) -> bool;
}

/// What a replica presents when it asks another: its id and its secret, whose digest its replica
/// row holds (`Store::replica_secret`), so only a live replica of the same database can make
/// another release an episode.
#[derive(Clone)]
pub struct Credentials {
    pub replica: String,
    pub secret: String,
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Credentials").field("replica", &self.replica).finish_non_exhaustive()
    }
}

/// This process as a replica.
#[derive(Debug)]
pub struct Replica {
    /// Unique per process start.
    pub id: String,
    /// Where clients can reach this replica directly (redirects name it); `None` if unsaid.
    pub url: Option<String>,
    /// How long a renewal keeps this replica's episodes its own.
    pub lease: Duration,
    /// How handover requests reach other replicas.
    handover: Arc<dyn Handover>,
    /// Fresh per process start; only its digest is stored.
    secret: String,
}

impl Replica {
    pub fn new(url: Option<String>, lease: Duration, handover: Arc<dyn Handover>) -> Replica {
        let secret = rand::random::<[u8; 32]>().iter().map(|b| format!("{b:02x}")).collect();
        Replica { id: uuid::Uuid::new_v4().to_string(), url, lease, handover, secret }
    }

    /// How often the heartbeat renews: four renewals per lease, so one slow write costs nothing.
    pub fn renew_every(&self) -> Duration {
        (self.lease / 4).max(Duration::from_millis(10))
    }

    /// Renews this replica's row for another `lease`.
    pub async fn heartbeat(&self, store: &Store) -> Result<(), EpisodeError> {
        let expires = now_ms() + self.lease.as_millis() as i64;
        let secret = super::token_digest(&self.secret);
        Ok(store.renew_replica(&self.id, self.url.as_deref(), expires, Some(&secret)).await?)
    }

    /// What this replica presents when it asks another to release an episode.
    pub fn credentials(&self) -> Credentials {
        Credentials { replica: self.id.clone(), secret: self.secret.clone() }
    }

    /// Takes the lease of active episode `id` for this replica (the caller was checked against the
    /// episode). Free, this replica's own, or its owner's row expired: at once. Held by another live
    /// replica: asks it, with this replica's credentials, to hand the episode over (`Handover`: the episode runs where its
    /// calls arrive, as a load balancer hashing the id sends them).
    /// Otherwise waits while that owner might be dead (its row not yet expired and not renewed
    /// since), asking every `POLL`; an owner that renews meanwhile is alive, and the answer is
    /// `Elsewhere` with its address. Waits at most one `lease` and a poll.
    pub async fn take(&self, store: &Store, id: &str) -> Result<(), EpisodeError> {
        if store.acquire_lease(id, &self.id, now_ms()).await? {
            return Ok(());
        }
        // A handover frees the lease before it is answered: the loop's first try then takes it.
        if let Some(holder) = store.lease_holder(id).await?
            && let Some(url) = &holder.url
            && self.handover.ask(url, id, &self.credentials()).await
        {
            metrics::counter!(metric_names::EPISODES_HANDED_OVER).increment(1);
        }
        let deadline = tokio::time::Instant::now() + self.lease + POLL;
        let mut first_seen: Option<i64> = None;
        loop {
            if store.acquire_lease(id, &self.id, now_ms()).await? {
                return Ok(());
            }
            let holder = store.lease_holder(id).await?;
            let renewed = match (&holder, first_seen) {
                (Some(h), Some(seen)) => h.expires_at_ms > seen,
                (Some(h), None) => {
                    first_seen = Some(h.expires_at_ms);
                    false
                }
                // Given up or ended between the two reads: the next try settles it.
                (None, _) => false,
            };
            if renewed || tokio::time::Instant::now() >= deadline {
                return Err(match holder {
                    Some(h) => EpisodeError::Elsewhere { id: id.to_string(), url: h.url },
                    // No holder yet no lease: the episode ended meanwhile.
                    None => EpisodeError::Ended(id.to_string()),
                });
            }
            tokio::time::sleep(POLL).await;
        }
    }
}
