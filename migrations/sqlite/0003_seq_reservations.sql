-- Step numbers an episode may have issued: every `seq` below `seq_reserved` may have reached a
-- robot, stored or not. The episode reserves numbers in blocks before it issues them, so a server
-- killed with unflushed steps never issues one of those numbers again after the restart; a clean
-- shutdown sets it back to the next unissued number.
ALTER TABLE episodes ADD COLUMN seq_reserved INTEGER NOT NULL DEFAULT 0;
