-- SQLite's steps move to a rowid table at this version (migrations/sqlite/0008_steps_appended.sql
-- says why). PostgreSQL's tables already append rows to their heap and keep the (episode_id, seq)
-- key in an index of its own, so nothing changes here; the version keeps the two folders in step.
SELECT 1;
