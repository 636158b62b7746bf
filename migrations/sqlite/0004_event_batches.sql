-- Idempotent recording (issue 11): the events of one `append_events` call carry the caller's batch id, so
-- that a retry after a commit whose answer was lost (the connection died) finds them instead of recording
-- them twice. Status events, written by the store itself, have none.
ALTER TABLE events ADD COLUMN batch TEXT;
CREATE INDEX events_by_batch ON events (job_id, batch) WHERE batch IS NOT NULL;
