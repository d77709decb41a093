-- PLBA Console schema, version 8: what a decision was asked to fly and why it flew another.
--
-- What a decision's target asked for and why the swarm flew something else: the
-- formation prototype the target (the prediction or the held answer) asked for, and
-- the reason when safety overrode it (the formation did not fit the free space at the
-- safety distance, no route at the target height), one sentence or several joined by
-- "; "; NULL when what was asked was flown. NULL in both in rows written before this
-- migration.
ALTER TABLE decisions ADD COLUMN formation_wanted TEXT;
ALTER TABLE decisions ADD COLUMN override TEXT;
