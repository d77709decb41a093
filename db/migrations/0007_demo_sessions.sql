-- PLBA Console schema, version 7: demo sessions, and every session event names its study.
--
-- A demo session is the one `python -m app` (make run) creates in the demo study so
-- that the participant link it prints works: nobody consented to it and it is no
-- participant's. It is stored like any other session, marked by this flag, and left
-- out of the export's participant data unless asked for (db.export, include_demo).
-- Sessions of this kind made before this version are marked too: the demo study's
-- non-pilot sessions whose participant is labelled 'demo' and never consented.
ALTER TABLE sessions ADD COLUMN demo INTEGER NOT NULL DEFAULT 0 CHECK (demo IN (0, 1));
UPDATE sessions SET demo = 1 WHERE pilot = 0
    AND study_id IN (SELECT id FROM studies WHERE name = 'Demo: flooded town')
    AND participant_id IN (
        SELECT id FROM participants WHERE label = 'demo' AND consent_at IS NULL
    );

-- query_expired and query_withdrawn events were written without their study: they
-- get their session's.
UPDATE events SET study_id = (SELECT s.study_id FROM sessions s WHERE s.id = events.session_id)
    WHERE study_id IS NULL AND session_id IS NOT NULL;
