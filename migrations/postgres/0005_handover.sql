-- What an episode keeps beside its memory so that it is the same episode wherever it runs next
-- (migrations/sqlite/0005_handover.sql says what each column is for).
ALTER TABLE episodes ADD COLUMN client_addr TEXT;
ALTER TABLE episodes ADD COLUMN watch_token_sha256 TEXT;
ALTER TABLE episodes ADD COLUMN protections TEXT;
ALTER TABLE replicas ADD COLUMN secret_sha256 TEXT;
