-- The job's reference f1⁰, f2⁰ (a StoredReference document: the reference and the build that computed it),
-- written by the job's holder as it opens the k values, so that every replica normalises with the same
-- numbers.
ALTER TABLE jobs ADD COLUMN reference TEXT;
-- One `k_done` per k in a job's log: each carries its k's index, unique among the job's `k_done` events, so
-- that a k's own end and the holder's report of it as interrupted (a cancel or a timeout racing it) cannot
-- both be recorded. Earlier logs keep their first `k_done` of each k as that k's.
ALTER TABLE events ADD COLUMN k_index INTEGER;
UPDATE events SET k_index = json_extract(data, '$.k_index')
WHERE kind = 'k_done' AND seq = (
    SELECT MIN(e.seq) FROM events AS e
    WHERE e.job_id = events.job_id AND e.kind = 'k_done'
      AND json_extract(e.data, '$.k_index') = json_extract(events.data, '$.k_index'));
CREATE UNIQUE INDEX events_one_k_done ON events (job_id, k_index) WHERE k_index IS NOT NULL;
