-- Replicas sharing one database, and which of them runs each episode. A replica is one `salm serve`
-- process (a fresh id each start); it renews its row while it lives. An episode's actor runs only
-- on the replica named by `lease_owner`, and another replica takes the episode over only once that
-- replica's row has expired (it died) or the owner gave the episode up at a clean stop (NULL).
CREATE TABLE replicas (
    id             TEXT PRIMARY KEY,
    -- Where the replica can be reached directly, for redirects; NULL when it did not say.
    url            TEXT,
    expires_at_ms  INTEGER NOT NULL
);
ALTER TABLE episodes ADD COLUMN lease_owner TEXT;
CREATE INDEX episodes_by_lease_owner ON episodes (lease_owner) WHERE status = 'active';
