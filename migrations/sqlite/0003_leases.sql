-- Leases (issue 11): a running job is held by the replica that claimed it until `lease_expires_at`
-- (milliseconds since the Unix epoch); the holder renews it, and any replica requeues the job once it has
-- expired. A job left running by a version without leases has none and counts as expired.
ALTER TABLE jobs ADD COLUMN lease_owner TEXT;
ALTER TABLE jobs ADD COLUMN lease_expires_at INTEGER;
CREATE INDEX jobs_by_lease ON jobs (status, lease_expires_at);
