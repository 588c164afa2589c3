-- Steps in a rowid table, so that a new step is appended at the table's end instead of being
-- placed, observation and all, among its episode's earlier steps: under many episodes at once the
-- old WITHOUT ROWID table wrote a scattered page, and read it first, for nearly every step. The
-- (episode_id, seq) key is kept by a unique index of its own.
CREATE TABLE steps_appended (
    episode_id       TEXT NOT NULL REFERENCES episodes (id),
    seq              INTEGER NOT NULL,
    t                REAL NOT NULL,
    observation      TEXT NOT NULL,
    guidance_version INTEGER NOT NULL,
    rl_vx            REAL,
    rl_vy            REAL,
    lm_vx            REAL,
    lm_vy            REAL,
    w_rl             REAL,
    w_lm             REAL,
    lm_age_s         REAL,
    vx               REAL NOT NULL,
    vy               REAL NOT NULL,
    safety           TEXT NOT NULL,
    latency_us       INTEGER NOT NULL,
    created_at_ms    INTEGER NOT NULL,
    linear_x         REAL,
    linear_y         REAL,
    angular_z        REAL
);
INSERT INTO steps_appended (episode_id, seq, t, observation, guidance_version, rl_vx, rl_vy, lm_vx,
    lm_vy, w_rl, w_lm, lm_age_s, vx, vy, safety, latency_us, created_at_ms, linear_x, linear_y,
    angular_z)
SELECT episode_id, seq, t, observation, guidance_version, rl_vx, rl_vy, lm_vx, lm_vy, w_rl, w_lm,
    lm_age_s, vx, vy, safety, latency_us, created_at_ms, linear_x, linear_y, angular_z
FROM steps ORDER BY episode_id, seq;
DROP TABLE steps;
ALTER TABLE steps_appended RENAME TO steps;
CREATE UNIQUE INDEX steps_by_episode ON steps (episode_id, seq);
