-- The shape of the JSON documents a row holds (`result`, `error`), so that code reading an older shape names
-- the version it reads. Rows written before versions were recorded are version 1; the service writes the
-- current version (`store::SCHEMA_VERSION`) whenever it writes a row's documents.
ALTER TABLE jobs ADD COLUMN schema_version BIGINT NOT NULL DEFAULT 1;
ALTER TABLE job_units ADD COLUMN schema_version BIGINT NOT NULL DEFAULT 1;
