-- The model that served each decision and query: the id of the model_versions row
-- whose model made the prediction; NULL for the prior (no learned model yet), for the
-- conditions without a model (fixed, last_answer) and in rows written before this
-- migration. Model versions are never deleted (a withdrawal drops their parameters,
-- not the rows), so the id always names a row of the export's model_versions.
ALTER TABLE decisions ADD COLUMN model_version INTEGER REFERENCES model_versions(id);
ALTER TABLE queries ADD COLUMN model_version INTEGER REFERENCES model_versions(id);

-- The condition whose model a saved version is, and how many population answers it
-- was fitted on: a learner restarts from the newest version of its own condition whose
-- answers are all still there. NULL in rows written before this migration.
ALTER TABLE model_versions ADD COLUMN condition TEXT;
ALTER TABLE model_versions ADD COLUMN population_rows INTEGER;

-- A withdrawn participant's condition assignment, kept so that the condition turn
-- still counts it (withdrawal deletes the sessions): the study, the condition, whether
-- it was a pilot session and when it was assigned and withdrawn. Nothing that names or
-- links to the participant.
CREATE TABLE assignment_tombstones (
    id INTEGER PRIMARY KEY,
    study_id TEXT NOT NULL REFERENCES studies(id),
    condition TEXT NOT NULL,
    pilot INTEGER NOT NULL CHECK (pilot IN (0, 1)),
    assigned_at TEXT NOT NULL,
    withdrawn_at TEXT NOT NULL
);
CREATE INDEX assignment_tombstones_study_pilot ON assignment_tombstones(study_id, pilot);
