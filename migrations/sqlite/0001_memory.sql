-- SALM memory: what the server must keep across restarts.
-- Episodes, guidance versions and feedback are written in a transaction before the API acknowledges
-- them; steps and LLM calls arrive through the batching writer. Times are Unix milliseconds.
-- JSON columns hold the same structures the API serves. A demonstrations table (the paper's memory
-- initialisation) comes in a later migration.

CREATE TABLE episodes (
    id             TEXT PRIMARY KEY,
    -- SHA-256 (hex) of the episode's bearer token; the token itself is never stored.
    token_sha256   TEXT NOT NULL,
    task           TEXT NOT NULL CHECK (task IN ('p2p', 'hf')),
    method         TEXT NOT NULL,
    mode           TEXT NOT NULL CHECK (mode IN ('realtime', 'lockstep')),
    llm            TEXT NOT NULL,
    landmarks      TEXT NOT NULL,
    status         TEXT NOT NULL CHECK (status IN ('active', 'ended')),
    created_at_ms  INTEGER NOT NULL,
    ended_at_ms    INTEGER
);

CREATE TABLE feedback (
    id               INTEGER PRIMARY KEY AUTOINCREMENT,
    episode_id       TEXT NOT NULL REFERENCES episodes (id),
    -- 'request' (the opening sentence at creation), 'rest' or 'ws'.
    channel          TEXT NOT NULL CHECK (channel IN ('request', 'rest', 'ws')),
    text             TEXT NOT NULL,
    parser           TEXT NOT NULL,
    understood       TEXT NOT NULL,
    changed          TEXT NOT NULL,
    clamped          TEXT NOT NULL,
    -- The guidance version in force after this feedback.
    guidance_version INTEGER NOT NULL,
    -- Set when the parser failed; the guidance then stayed as it was.
    error            TEXT,
    received_at_ms   INTEGER NOT NULL
);
CREATE INDEX feedback_by_episode ON feedback (episode_id, id);

CREATE TABLE guidance_versions (
    episode_id     TEXT NOT NULL REFERENCES episodes (id),
    version        INTEGER NOT NULL,
    guidance       TEXT NOT NULL,
    -- The feedback that produced this version; NULL for version 1.
    feedback_id    INTEGER REFERENCES feedback (id),
    created_at_ms  INTEGER NOT NULL,
    PRIMARY KEY (episode_id, version)
);

CREATE TABLE steps (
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
    PRIMARY KEY (episode_id, seq)
) WITHOUT ROWID;

CREATE TABLE llm_calls (
    id                 INTEGER PRIMARY KEY AUTOINCREMENT,
    role               TEXT NOT NULL,
    model              TEXT NOT NULL,
    started_at_ms      INTEGER NOT NULL,
    latency_ms         INTEGER NOT NULL,
    attempts           INTEGER NOT NULL,
    prompt_tokens      INTEGER,
    completion_tokens  INTEGER,
    outcome            TEXT NOT NULL,
    error              TEXT,
    prompt_sha256      TEXT NOT NULL
);
CREATE INDEX llm_calls_by_time ON llm_calls (started_at_ms);
