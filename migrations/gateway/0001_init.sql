-- The gateway's own store: the sessions it orchestrates, the plan each one runs (stored, so
-- its seeded order can be read back and reproduced) and which steps are done. Trials, their
-- samples and scores live in records; a done trial step keeps its table row for summaries.
CREATE TABLE sessions (
    session_id     TEXT    PRIMARY KEY,
    participant_id TEXT    NOT NULL,
    protocol       TEXT    NOT NULL,
    -- The protocol file's text as loaded; empty for the built-in demo block.
    protocol_toml  TEXT    NOT NULL,
    visit          INTEGER NOT NULL CHECK (visit >= 1),
    -- u64 seed stored as its i64 bit pattern.
    seed           INTEGER NOT NULL,
    device_id      TEXT    NOT NULL,
    wait_breaks    INTEGER NOT NULL CHECK (wait_breaks IN (0, 1)),
    window_hz      REAL    NOT NULL,
    -- Time limit of each run, s.
    deadline_s     REAL    NOT NULL,
    -- Who started the session: downstream calls after a restart act as them.
    actor          TEXT    NOT NULL,
    role           TEXT    NOT NULL,
    -- The simulated participant's model (group, UE-FMA) as enrolled.
    participant_group INTEGER NOT NULL,
    ue_fma         INTEGER NOT NULL,
    -- JSON array of plan steps (gateway::protocol::plan::Step).
    plan_json      TEXT    NOT NULL,
    state          TEXT    NOT NULL CHECK (state IN ('scheduled', 'calibrating', 'training',
                       'running', 'paused', 'on_break', 'finished', 'aborted')),
    reason         TEXT    NOT NULL DEFAULT '',
    created_at     TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    updated_at     TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

CREATE INDEX sessions_by_device ON sessions (device_id, state);

CREATE TABLE session_steps (
    session_id  TEXT    NOT NULL REFERENCES sessions (session_id) ON DELETE CASCADE,
    step        INTEGER NOT NULL CHECK (step >= 0),
    kind        TEXT    NOT NULL,
    -- A recorded trial's id and its table row (dyad.clinic.v1.TrialRow, protobuf).
    trial_id    TEXT,
    trial_row   BLOB,
    -- What a calibration measured, a training attempt's score.
    result_json TEXT    NOT NULL DEFAULT '{}',
    done_at     TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    PRIMARY KEY (session_id, step)
);
