-- A running session's mission state, replaced at every decision point in the same
-- transaction as that decision's row, so that a mission started again (after a crash,
-- a restart or a pause) continues where it stood instead of from t = 0. One row per
-- session; deleted with its session.
CREATE TABLE mission_states (
    session_id TEXT PRIMARY KEY REFERENCES sessions(id) ON DELETE CASCADE,
    decisions INTEGER NOT NULL CHECK (decisions >= 0),  -- decision points run: the next idx
    sim_time_s REAL NOT NULL CHECK (sim_time_s >= 0),   -- simulated time of the state
    progress REAL NOT NULL,                             -- share of the site covered, 0 … 1
    state BLOB NOT NULL,                                -- sim.mission_state.MissionState.to_bytes()
    saved_at TEXT NOT NULL
);

-- One trajectory sample per session, simulated time and drone: a mission that flies a
-- stretch again after a restart must not store it twice (writes ignore a duplicate).
-- Duplicates stored before this version keep their first row.
DELETE FROM trajectories WHERE id NOT IN (
    SELECT MIN(id) FROM trajectories GROUP BY session_id, sim_time_s, drone
);
DROP INDEX trajectories_session;
CREATE UNIQUE INDEX trajectories_sample ON trajectories(session_id, sim_time_s, drone);
