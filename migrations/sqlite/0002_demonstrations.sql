-- Demonstrations: the paper's memory initialisation. `salm demos record` fills this table with
-- situations from successful episodes of a method and the action it executed there; the LNM's T_H
-- starts from the demonstrations nearest the current situation and is replaced by the episode's own
-- history as it accumulates. Situation columns are in the target frame (x toward the navigation
-- target), metres, radians and m/s.

CREATE TABLE demonstrations (
    id                INTEGER PRIMARY KEY AUTOINCREMENT,
    method            TEXT NOT NULL,
    task              TEXT NOT NULL CHECK (task IN ('p2p', 'hf')),
    seed              INTEGER NOT NULL,
    step              INTEGER NOT NULL,
    target_distance   REAL NOT NULL,
    nearest_gap       REAL NOT NULL,
    nearest_bearing   REAL NOT NULL,
    social_distance   REAL NOT NULL,
    max_speed         REAL NOT NULL,
    norm              TEXT NOT NULL CHECK (norm IN ('pedestrian_first', 'robot_first')),
    forward           REAL NOT NULL,
    lateral           REAL NOT NULL,
    created_at_ms     INTEGER NOT NULL
);
