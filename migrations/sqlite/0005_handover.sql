-- What an episode keeps beside its memory so that it is the same episode wherever it runs next: the
-- address that created it (the per-client limit counts the episode on every replica and after a
-- restart), the digest of its read-only watch token (console links), and the protections its last
-- actor left when it stopped (JSON: the latest observation time accepted, the feedback allowance,
-- the counters), which the next actor starts from. A replica's row gains the digest of that
-- process's secret, which it presents when it asks another replica to release an episode.
ALTER TABLE episodes ADD COLUMN client_addr TEXT;
ALTER TABLE episodes ADD COLUMN watch_token_sha256 TEXT;
ALTER TABLE episodes ADD COLUMN protections TEXT;
ALTER TABLE replicas ADD COLUMN secret_sha256 TEXT;
