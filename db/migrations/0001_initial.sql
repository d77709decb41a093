-- PLBA Console schema, version 1 (DESIGN §4).
-- Behaviour columns follow the order inner, height, speed, safety, formation.

CREATE TABLE studies (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    config TEXT NOT NULL,            -- JSON: the study configuration
    created_at TEXT NOT NULL
);

CREATE TABLE participants (
    id TEXT PRIMARY KEY,
    study_id TEXT NOT NULL REFERENCES studies(id),
    label TEXT,                      -- pseudonymous label (e.g. a Prolific id)
    consent_at TEXT,
    declined_at TEXT,
    withdrawn INTEGER NOT NULL DEFAULT 0,
    created_at TEXT NOT NULL
);
CREATE INDEX participants_study ON participants(study_id, label);

CREATE TABLE sessions (
    id TEXT PRIMARY KEY,
    study_id TEXT NOT NULL REFERENCES studies(id),
    participant_id TEXT NOT NULL REFERENCES participants(id),
    condition TEXT NOT NULL,
    seed INTEGER NOT NULL,
    token_hash TEXT NOT NULL UNIQUE,
    state TEXT NOT NULL,             -- created | running | mission_complete | finished | aborted
    sim_time_s REAL NOT NULL DEFAULT 0,
    completion_code TEXT,
    created_at TEXT NOT NULL,
    started_at TEXT,
    finished_at TEXT
);
CREATE INDEX sessions_study ON sessions(study_id);

CREATE TABLE decisions (
    id INTEGER PRIMARY KEY,
    session_id TEXT NOT NULL REFERENCES sessions(id),
    idx INTEGER NOT NULL,
    sim_time_s REAL NOT NULL,
    scene TEXT NOT NULL,
    features TEXT NOT NULL,          -- JSON list, in the order of the sim's feature names
    pred_inner REAL, pred_height REAL, pred_speed REAL, pred_safety REAL, pred_formation REAL,
    var_inner REAL, var_height REAL, var_speed REAL, var_safety REAL, var_formation REAL,
    var_norm_max REAL NOT NULL,
    asked INTEGER NOT NULL,
    adj_inner REAL, adj_height REAL, adj_speed REAL, adj_safety REAL, adj_formation REAL,
    formation TEXT NOT NULL,
    loss REAL,
    region_area_m2 REAL NOT NULL,
    created_at TEXT NOT NULL,
    UNIQUE (session_id, idx)
);

CREATE TABLE queries (
    id TEXT PRIMARY KEY,
    session_id TEXT NOT NULL REFERENCES sessions(id),
    decision_idx INTEGER NOT NULL,
    state TEXT NOT NULL,             -- pending | answered | expired
    scene TEXT NOT NULL,
    features TEXT NOT NULL,          -- JSON list
    cur_inner REAL, cur_height REAL, cur_speed REAL, cur_safety REAL, cur_formation REAL,
    pred_inner REAL, pred_height REAL, pred_speed REAL, pred_safety REAL, pred_formation REAL,
    var_inner REAL, var_height REAL, var_speed REAL, var_safety REAL, var_formation REAL,
    asked_at TEXT NOT NULL,
    deadline_at TEXT NOT NULL,
    answered_at TEXT,
    expired_at TEXT,
    sim_time_s REAL NOT NULL
);
CREATE INDEX queries_session ON queries(session_id, state);

CREATE TABLE feedback (
    id INTEGER PRIMARY KEY,
    query_id TEXT NOT NULL UNIQUE REFERENCES queries(id),
    session_id TEXT NOT NULL REFERENCES sessions(id),
    quality INTEGER NOT NULL CHECK (quality BETWEEN 1 AND 7),
    progress INTEGER NOT NULL CHECK (progress BETWEEN 1 AND 7),
    safety INTEGER NOT NULL CHECK (safety BETWEEN 1 AND 7),
    pref_inner REAL NOT NULL, pref_height REAL NOT NULL, pref_speed REAL NOT NULL,
    pref_safety REAL NOT NULL, pref_formation REAL NOT NULL,
    response_time_s REAL NOT NULL,
    source TEXT NOT NULL,            -- rest | viewer
    created_at TEXT NOT NULL
);

CREATE TABLE trajectories (
    id INTEGER PRIMARY KEY,
    session_id TEXT NOT NULL REFERENCES sessions(id),
    sim_time_s REAL NOT NULL,
    drone INTEGER NOT NULL,
    x_m REAL NOT NULL, y_m REAL NOT NULL, z_m REAL NOT NULL,
    vx_mps REAL NOT NULL, vy_mps REAL NOT NULL, vz_mps REAL NOT NULL
);
CREATE INDEX trajectories_session ON trajectories(session_id, sim_time_s);

CREATE TABLE model_versions (
    id INTEGER PRIMARY KEY,
    study_id TEXT NOT NULL REFERENCES studies(id),
    version INTEGER NOT NULL,
    kind TEXT NOT NULL,              -- fit | update
    num_data INTEGER NOT NULL,
    metrics TEXT NOT NULL,           -- JSON
    params BLOB,                     -- the saved model
    created_at TEXT NOT NULL,
    UNIQUE (study_id, version)
);

CREATE TABLE events (
    id INTEGER PRIMARY KEY,
    at TEXT NOT NULL,
    study_id TEXT,
    session_id TEXT,
    kind TEXT NOT NULL,
    payload TEXT NOT NULL            -- JSON
);
CREATE INDEX events_session ON events(session_id);
