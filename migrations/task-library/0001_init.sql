-- The task library's store: tasks with their state space, immutable content-addressed
-- demonstrations, and task definitions versioned by the demonstrations they were built from.

CREATE TABLE tasks (
    task_id     TEXT PRIMARY KEY,
    name        TEXT NOT NULL,
    -- coefficient order K
    order_k     INTEGER NOT NULL CHECK (order_k >= 1),
    -- the dimensions as JSON: [{"name", "unit", "lo", "hi", "wraps"}, ...]
    dimensions  TEXT NOT NULL,
    -- digest of the create request, for idempotent repeats
    digest      TEXT NOT NULL,
    created_at  TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) STRICT;

CREATE TABLE demonstrations (
    -- content address: hex digest of task, label, weight, provenance and samples
    demonstration_id TEXT PRIMARY KEY,
    task_id          TEXT NOT NULL REFERENCES tasks (task_id),
    label            TEXT NOT NULL CHECK (label IN ('positive', 'negative')),
    weight           REAL NOT NULL CHECK (weight > 0),
    demonstrator     TEXT NOT NULL,
    device           TEXT NOT NULL,
    recorded_at      TEXT NOT NULL,
    duration_s       REAL NOT NULL,
    samples          INTEGER NOT NULL,
    -- little-endian f64: the times, the row-major values, and the coefficients c_k
    times            BLOB NOT NULL,
    states           BLOB NOT NULL,
    coefficients     BLOB NOT NULL,
    created_at       TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) STRICT;

CREATE INDEX demonstrations_by_task ON demonstrations (task_id, created_at);

CREATE TABLE definitions (
    task_id       TEXT NOT NULL REFERENCES tasks (task_id),
    version       INTEGER NOT NULL CHECK (version >= 1),
    -- the sorted (demonstration id, weight) pairs and beta this version was built from
    content_key   TEXT NOT NULL,
    kind          TEXT NOT NULL,
    beta          REAL NOT NULL,
    demonstration_ids TEXT NOT NULL,
    weights       TEXT NOT NULL,
    coefficients  BLOB NOT NULL,
    created_at    TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    PRIMARY KEY (task_id, version),
    UNIQUE (task_id, content_key)
) STRICT;

-- Which demonstrations each version used; the foreign key keeps a version traceable.
CREATE TABLE definition_members (
    task_id          TEXT NOT NULL,
    version          INTEGER NOT NULL,
    demonstration_id TEXT NOT NULL REFERENCES demonstrations (demonstration_id),
    PRIMARY KEY (task_id, version, demonstration_id),
    FOREIGN KEY (task_id, version) REFERENCES definitions (task_id, version)
) STRICT;
