-- One big job across replicas (issue 11): a running job's k values are units of work claimed, leased and
-- ended one by one, by any replica. The job's holder opens them (after computing the reference) and ends
-- the job once every k has ended; `result` is the k's optimum (a KOptimum document), `error` the failure
-- that ends the job. Lease expiries are milliseconds since the Unix epoch, as for jobs.
CREATE TABLE job_units (
    job_id           TEXT    NOT NULL REFERENCES jobs (id),
    k_index          INTEGER NOT NULL,
    status           TEXT    NOT NULL CHECK (status IN ('queued', 'running', 'done')),
    attempts         INTEGER NOT NULL DEFAULT 0,
    lease_owner      TEXT,
    lease_expires_at INTEGER,
    result           TEXT,
    error            TEXT,
    PRIMARY KEY (job_id, k_index)
) WITHOUT ROWID;
CREATE INDEX job_units_by_status ON job_units (status, lease_expires_at);
