-- The task library's store on PostgreSQL: the same tables, columns and constraints as
-- migrations/task-library/0001_init.sql, so one store code runs on both engines. Integers are
-- BIGINT and reals DOUBLE PRECISION (what the store reads as i64 and f64), blobs BYTEA, and
-- created_at the same UTC text as SQLite's strftime('%Y-%m-%dT%H:%M:%fZ', 'now').

CREATE TABLE tasks (
    task_id     TEXT PRIMARY KEY,
    name        TEXT NOT NULL,
    -- coefficient order K
    order_k     BIGINT NOT NULL CHECK (order_k >= 1),
    -- the dimensions as JSON: [{"name", "unit", "lo", "hi", "wraps"}, ...]
    dimensions  TEXT NOT NULL,
    -- digest of the create request, for idempotent repeats
    digest      TEXT NOT NULL,
    created_at  TEXT NOT NULL
        DEFAULT (to_char(clock_timestamp() AT TIME ZONE 'UTC', 'YYYY-MM-DD"T"HH24:MI:SS.MS"Z"'))
);

CREATE TABLE demonstrations (
    -- content address: hex digest of task, label, weight, provenance and samples
    demonstration_id TEXT PRIMARY KEY,
    task_id          TEXT NOT NULL REFERENCES tasks (task_id),
    label            TEXT NOT NULL CHECK (label IN ('positive', 'negative')),
    weight           DOUBLE PRECISION NOT NULL CHECK (weight > 0),
    demonstrator     TEXT NOT NULL,
    device           TEXT NOT NULL,
    recorded_at      TEXT NOT NULL,
    duration_s       DOUBLE PRECISION NOT NULL,
    samples          BIGINT NOT NULL,
    -- little-endian f64: the times, the row-major values, and the coefficients c_k
    times            BYTEA NOT NULL,
    states           BYTEA NOT NULL,
    coefficients     BYTEA NOT NULL,
    created_at       TEXT NOT NULL
        DEFAULT (to_char(clock_timestamp() AT TIME ZONE 'UTC', 'YYYY-MM-DD"T"HH24:MI:SS.MS"Z"'))
);

CREATE INDEX demonstrations_by_task ON demonstrations (task_id, created_at);

CREATE TABLE definitions (
    task_id       TEXT NOT NULL REFERENCES tasks (task_id),
    version       BIGINT NOT NULL CHECK (version >= 1),
    -- the sorted (demonstration id, weight) pairs and beta this version was built from
    content_key   TEXT NOT NULL,
    kind          TEXT NOT NULL,
    beta          DOUBLE PRECISION NOT NULL,
    demonstration_ids TEXT NOT NULL,
    weights       TEXT NOT NULL,
    coefficients  BYTEA NOT NULL,
    created_at    TEXT NOT NULL
        DEFAULT (to_char(clock_timestamp() AT TIME ZONE 'UTC', 'YYYY-MM-DD"T"HH24:MI:SS.MS"Z"')),
    PRIMARY KEY (task_id, version),
    UNIQUE (task_id, content_key)
);

-- Which demonstrations each version used; the foreign key keeps a version traceable.
CREATE TABLE definition_members (
    task_id          TEXT NOT NULL,
    version          BIGINT NOT NULL,
    demonstration_id TEXT NOT NULL REFERENCES demonstrations (demonstration_id),
    PRIMARY KEY (task_id, version, demonstration_id),
    FOREIGN KEY (task_id, version) REFERENCES definitions (task_id, version)
);
