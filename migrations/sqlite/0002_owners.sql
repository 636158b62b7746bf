-- Per-key ownership and idempotent submission (issue 5). `owner` is the name of the API key that
-- submitted the job ('' when the server runs without keys). An idempotency key is unique per owner.
ALTER TABLE jobs ADD COLUMN owner TEXT NOT NULL DEFAULT '';
ALTER TABLE jobs ADD COLUMN idempotency_key TEXT;
CREATE UNIQUE INDEX jobs_by_idempotency_key ON jobs (owner, idempotency_key) WHERE idempotency_key IS NOT NULL;
CREATE INDEX jobs_by_owner ON jobs (owner, status, seq);
