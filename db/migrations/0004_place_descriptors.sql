-- The preference model's inputs are place descriptors (sim.descriptors), which do not
-- depend on the swarm; the swarm-state features stay in `features` for analysis.
-- NULL in rows written before this migration: such rows are not training rows.
ALTER TABLE decisions ADD COLUMN descriptors TEXT;
ALTER TABLE decisions ADD COLUMN target_held INTEGER NOT NULL DEFAULT 0;
-- The running number of the scene segment: a yoked session replays the segments
-- its plba partner was asked in.
ALTER TABLE decisions ADD COLUMN segment_idx INTEGER;
ALTER TABLE queries ADD COLUMN descriptors TEXT;
