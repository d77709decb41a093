-- PLBA Console schema, version 2: pilot sessions.
-- A pilot session is one of the experimenter's scripted participants (app.bot started
-- by a pilot run). Its rows are kept and exported, marked by this flag, but it counts
-- in no condition assignment and trains no model. Sessions from before this version
-- were not pilots.

ALTER TABLE sessions ADD COLUMN pilot INTEGER NOT NULL DEFAULT 0 CHECK (pilot IN (0, 1));
CREATE INDEX sessions_study_pilot ON sessions(study_id, pilot);
