-- Step numbers an episode may have issued: every `seq` below `seq_reserved` may have reached a
-- robot, stored or not (migrations/sqlite/0003_seq_reservations.sql says why).
ALTER TABLE episodes ADD COLUMN seq_reserved BIGINT NOT NULL DEFAULT 0;
