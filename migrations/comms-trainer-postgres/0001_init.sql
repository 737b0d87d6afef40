-- Communication-trainer jobs (dyad-comms-trainer) on PostgreSQL: the same tables and columns
-- as migrations/comms-trainer/ (0001 and 0002 together), so one store code runs on both.
-- A run's networks, optimizer state, curriculum stage and generators live in its checkpoint
-- file (DATA_DIR/comms/<run_id>/checkpoint.json, on a path every worker reaches); the row
-- holds its settings, state, progress, lease and, once it ends, its result.
CREATE TABLE sweeps (
    sweep_id    TEXT    NOT NULL PRIMARY KEY,
    created_at  TEXT    NOT NULL,
    -- The StartSweepRequest as JSON (what was asked for).
    spec        TEXT    NOT NULL
);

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
    steps_done   BIGINT  NOT NULL DEFAULT 0 CHECK (steps_done >= 0),
    steps_total  BIGINT  NOT NULL CHECK (steps_total > 0),
    seconds      DOUBLE PRECISION NOT NULL DEFAULT 0,
    stage        BIGINT  NOT NULL DEFAULT 0,
    -- Metrics over the last episodes (JSON), as of the last progress write.
    metrics      TEXT,
    -- The curve and protocol (JSON) once the run has ended or been stopped.
    result       TEXT,
    error        TEXT,
    -- 'service': the jobs service trains it; 'workers': `dyad comms worker` processes claim it.
    executor     TEXT    NOT NULL DEFAULT 'service' CHECK (executor IN ('service', 'workers')),
    -- The worker holding the run and until when (ms since the Unix epoch, database clock).
    owner        TEXT,
    lease_until  BIGINT,
    attempts     BIGINT  NOT NULL DEFAULT 0 CHECK (attempts >= 0),
    cancel       BIGINT  NOT NULL DEFAULT 0 CHECK (cancel IN (0, 1))
);

CREATE INDEX runs_by_sweep ON runs (sweep_id, created_at);
CREATE INDEX runs_for_workers ON runs (executor, state, created_at);
