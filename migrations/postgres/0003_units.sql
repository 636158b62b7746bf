-- One big job across replicas (issue 11): a running job's k values are units of work claimed, leased and
-- ended one by one, by any replica. The job's holder opens them (after computing the reference) and ends
-- the job once every k has ended; `result` is the k's optimum (a KOptimum document, text as every JSON
-- document here), `error` the failure that ends the job.
CREATE TABLE job_units (
    job_id           TEXT   NOT NULL REFERENCES jobs (id),
    k_index          BIGINT NOT NULL,
    status           TEXT   NOT NULL CHECK (status IN ('queued', 'running', 'done')),
    attempts         BIGINT NOT NULL DEFAULT 0,
    lease_owner      TEXT,
    lease_expires_at TIMESTAMPTZ,
    result           TEXT,
    error            TEXT,
    PRIMARY KEY (job_id, k_index)
);
CREATE INDEX job_units_by_status ON job_units (status, lease_expires_at);
