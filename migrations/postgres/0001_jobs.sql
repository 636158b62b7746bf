-- The Postgres schema: the SQLite one (migrations/sqlite/0001–0003) in one step. JSON documents and
-- timestamps are text, as in SQLite, so that a job reads back exactly as it was stored (jsonb would
-- reorder the keys of a result). The lease expiry is the database's clock, shared by every replica.
CREATE TABLE jobs (
    seq              BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY, -- submission order: FIFO queue, list cursor
    id               TEXT    NOT NULL UNIQUE,
    status           TEXT    NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    spec             TEXT    NOT NULL,
    created_at       TEXT    NOT NULL,
    started_at       TEXT,
    finished_at      TEXT,
    progress         TEXT    NOT NULL,
    result           TEXT,
    error            TEXT,
    cancel_requested BOOLEAN NOT NULL DEFAULT FALSE,
    attempts         BIGINT  NOT NULL DEFAULT 0,
    owner            TEXT    NOT NULL DEFAULT '',
    idempotency_key  TEXT,
    lease_owner      TEXT,
    lease_expires_at TIMESTAMPTZ
);
CREATE INDEX jobs_by_status ON jobs (status, seq);
CREATE UNIQUE INDEX jobs_by_idempotency_key ON jobs (owner, idempotency_key) WHERE idempotency_key IS NOT NULL;
CREATE INDEX jobs_by_owner ON jobs (owner, status, seq);
CREATE INDEX jobs_by_lease ON jobs (lease_expires_at) WHERE status = 'running';

-- Per-job event log with a gap-free sequence starting at 1: SSE ids and WatchJob sequence numbers.
-- Writers of a job's events hold its `jobs` row lock, so MAX(seq) + 1 is never taken twice.
CREATE TABLE events (
    job_id     TEXT   NOT NULL REFERENCES jobs (id),
    seq        BIGINT NOT NULL,
    kind       TEXT   NOT NULL CHECK (kind IN ('iteration', 'k_done', 'status')),
    data       TEXT   NOT NULL,
    created_at TEXT   NOT NULL,
    PRIMARY KEY (job_id, seq)
);
