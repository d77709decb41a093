-- PLBA Console schema, version 3: every preferred behaviour in feedback is checked
-- against its range (sim.behaviour.BEHAVIOUR_RANGES), as the ratings already were, so
-- no path (REST, the 3D view, a bug) can store an answer no model can learn from.
-- SQLite cannot add a CHECK to a column: the table is rebuilt and its rows copied.
-- Answers stored before this version that are out of range (the 3D view did not check
-- them) are moved, unchanged, to feedback_out_of_range: kept for the record, never
-- trained on; their queries stay answered.

CREATE TABLE feedback_out_of_range AS SELECT * FROM feedback WHERE NOT (
    pref_inner BETWEEN 2.0 AND 25.0 AND pref_height BETWEEN 5.0 AND 80.0
    AND pref_speed BETWEEN 0.5 AND 12.0 AND pref_safety BETWEEN 1.0 AND 15.0
    AND pref_formation BETWEEN 0.0 AND 1.0
);

CREATE TABLE feedback_checked (
    id INTEGER PRIMARY KEY,
    query_id TEXT NOT NULL UNIQUE REFERENCES queries(id),
    session_id TEXT NOT NULL REFERENCES sessions(id),
    quality INTEGER NOT NULL CHECK (quality BETWEEN 1 AND 7),
    progress INTEGER NOT NULL CHECK (progress BETWEEN 1 AND 7),
    safety INTEGER NOT NULL CHECK (safety BETWEEN 1 AND 7),
    pref_inner REAL NOT NULL CHECK (pref_inner BETWEEN 2.0 AND 25.0),
    pref_height REAL NOT NULL CHECK (pref_height BETWEEN 5.0 AND 80.0),
    pref_speed REAL NOT NULL CHECK (pref_speed BETWEEN 0.5 AND 12.0),
    pref_safety REAL NOT NULL CHECK (pref_safety BETWEEN 1.0 AND 15.0),
    pref_formation REAL NOT NULL CHECK (pref_formation BETWEEN 0.0 AND 1.0),
    response_time_s REAL NOT NULL,
    source TEXT NOT NULL,            -- rest | viewer
    created_at TEXT NOT NULL
);

INSERT INTO feedback_checked SELECT * FROM feedback
    WHERE id NOT IN (SELECT id FROM feedback_out_of_range);
DROP TABLE feedback;
ALTER TABLE feedback_checked RENAME TO feedback;
