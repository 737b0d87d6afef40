-- Communication-trainer jobs (dyad-comms-trainer). One row per training run; a sweep is a
-- named group of runs. A run's networks, optimizer state, curriculum stage and generators
-- live in its checkpoint file (data_dir/comms/<run_id>/checkpoint.json), written atomically;
-- the row holds its settings, state, progress and, once it ends, its result.
CREATE TABLE sweeps (
    sweep_id    TEXT    NOT NULL PRIMARY KEY,
    created_at  TEXT    NOT NULL,
    -- The StartSweepRequest as JSON (what was asked for).
    spec        TEXT    NOT NULL
) STRICT;

CREATE TABLE runs (
    run_id       TEXT    NOT NULL PRIMARY KEY,
    sweep_id     TEXT    REFERENCES sweeps (sweep_id),
    created_at   TEXT    NOT NULL,
    updated_at   TEXT    NOT NULL,
    -- The RunSpec as JSON, and the full trainer Config it resolved to.
    spec         TEXT    NOT NULL,
    config       TEXT    NOT NULL,
    state        TEXT    NOT NULL CHECK (state IN
                     ('queued', 'running', 'completed', 'cancelled', 'failed', 'interrupted')),
    steps_done   INTEGER NOT NULL DEFAULT 0 CHECK (steps_done >= 0),
    steps_total  INTEGER NOT NULL CHECK (steps_total > 0),
    seconds      REAL    NOT NULL DEFAULT 0,
    stage        INTEGER NOT NULL DEFAULT 0,
    -- Metrics over the last episodes (JSON), as of the last progress write.
    metrics      TEXT,
    -- The curve and protocol (JSON) once the run has ended or been stopped.
    result       TEXT,
    error        TEXT
) STRICT;

CREATE INDEX runs_by_sweep ON runs (sweep_id, created_at);
