-- Gait segmentation models (dyad-gait) on PostgreSQL: the same table, columns and key as
-- migrations/gait/0001_init.sql, so one store code runs on both engines. Integers are BIGINT
-- (what the store reads as i64), the model bytes BYTEA, created_at the same text (seconds
-- since the Unix epoch, written by the store).
CREATE TABLE models (
    name        TEXT    NOT NULL,
    version     BIGINT  NOT NULL CHECK (version >= 1),
    created_at  TEXT    NOT NULL,
    channels    BIGINT  NOT NULL,
    mode_count  BIGINT  NOT NULL,
    basis       TEXT    NOT NULL,
    bytes       BYTEA   NOT NULL,
    PRIMARY KEY (name, version)
);
