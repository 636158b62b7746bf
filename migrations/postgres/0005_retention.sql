-- Retention: the events and k values of a job that ended long enough ago are deleted (`--retention`), the
-- job's record, document and result kept. `pruned_at` says when, so that pruning never looks at a job twice;
-- the partial index holds only the ended jobs not yet pruned.
ALTER TABLE jobs ADD COLUMN pruned_at TEXT;
CREATE INDEX jobs_to_prune ON jobs (finished_at) WHERE pruned_at IS NULL AND finished_at IS NOT NULL;
