-- Records store, first schema (SPEC.md section 2).
--
-- Conventions:
-- * Tables are STRICT so SQLite refuses a value of the wrong type instead of storing it.
-- * Enums are stored as their proto names (e.g. 'SIDE_LEFT', 'TASK_BALL_IN_BOWL') so the
--   database reads on its own (exports, ad-hoc queries) and survives renumbering.
-- * Times are RFC 3339 UTC with milliseconds, written by SQLite itself.
-- * `digest` is the FNV-1a 64 hash (16 hex digits) of the create request with its output-only
--   fields cleared; it decides whether a repeated client-chosen id is an idempotent repeat
--   (same digest) or a conflict (different digest).
-- * Every child row cascades from its participant so that deleting a participant removes all
--   of their health data in one statement. The audit log deliberately has no foreign key: it
--   must outlive what it describes, and it holds only pseudonymous ids.

CREATE TABLE participants (
    participant_id     TEXT    NOT NULL PRIMARY KEY,
    code               TEXT    NOT NULL UNIQUE,
    age                INTEGER NOT NULL CHECK (age BETWEEN 0 AND 120),
    sex                TEXT    NOT NULL CHECK (sex IN ('', 'female', 'male', 'other')),
    dominant_hand      TEXT    NOT NULL,
    affected_side      TEXT    NOT NULL,
    years_since_stroke REAL    NOT NULL,
    grp                TEXT    NOT NULL CHECK (grp <> 'GROUP_UNSPECIFIED'),
    created_at         TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    digest             TEXT    NOT NULL
) STRICT;

CREATE TABLE clinical_assessments (
    assessment_id        TEXT    NOT NULL PRIMARY KEY,
    participant_id       TEXT    NOT NULL
                         REFERENCES participants (participant_id) ON DELETE CASCADE,
    assessed_on          TEXT    NOT NULL,                     -- YYYY-MM-DD
    ue_fma_total         INTEGER NOT NULL CHECK (ue_fma_total BETWEEN 0 AND 66),
    ue_fma_arm           INTEGER NOT NULL CHECK (ue_fma_arm BETWEEN 0 AND 42),
    knee_to_nose_left_s  REAL    NOT NULL,                     -- 0 = not done
    knee_to_nose_right_s REAL    NOT NULL,
    created_at           TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    digest               TEXT    NOT NULL
) STRICT;
CREATE INDEX clinical_assessments_by_participant
    ON clinical_assessments (participant_id, assessed_on);

CREATE TABLE sessions (
    session_id     TEXT NOT NULL PRIMARY KEY,
    participant_id TEXT NOT NULL REFERENCES participants (participant_id) ON DELETE CASCADE,
    protocol       TEXT NOT NULL,
    status         TEXT NOT NULL CHECK (status IN ('open', 'completed', 'aborted')),
    created_at     TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    digest         TEXT NOT NULL
) STRICT;
CREATE INDEX sessions_by_participant ON sessions (participant_id);

-- Arm weight, maximum shoulder abduction, reachable workspace, ... (no RPC writes these yet).
CREATE TABLE calibrations (
    calibration_id TEXT NOT NULL PRIMARY KEY,
    session_id     TEXT NOT NULL REFERENCES sessions (session_id) ON DELETE CASCADE,
    kind           TEXT NOT NULL,
    value          REAL NOT NULL,
    unit           TEXT NOT NULL,
    details_json   TEXT NOT NULL DEFAULT '',
    created_at     TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    digest         TEXT NOT NULL
) STRICT;
CREATE INDEX calibrations_by_session ON calibrations (session_id);

CREATE TABLE trials (
    trial_id         TEXT    NOT NULL PRIMARY KEY,
    session_id       TEXT    NOT NULL REFERENCES sessions (session_id) ON DELETE CASCADE,
    ordinal          INTEGER NOT NULL CHECK (ordinal >= 0),
    -- dyad.common.v1.TrialConditions, one column per field
    task             TEXT    NOT NULL,
    resonance_hz     REAL    NOT NULL,
    haptics          INTEGER NOT NULL CHECK (haptics IN (0, 1)),
    ball             TEXT    NOT NULL,
    side             TEXT    NOT NULL,
    arm_role         TEXT    NOT NULL,
    loading_fraction REAL    NOT NULL,
    duration_s       REAL    NOT NULL,
    -- dyad.common.v1.TimeSeries header; the channels are in trial_channels
    sample_rate_hz   REAL    NOT NULL CHECK (sample_rate_hz > 0),
    start_time_s     REAL    NOT NULL,
    n_samples        INTEGER NOT NULL CHECK (n_samples >= 1),
    status           TEXT    NOT NULL CHECK (status IN ('completed', 'aborted', 'failed')),
    excluded         INTEGER NOT NULL CHECK (excluded IN (0, 1)),
    exclusion_reason TEXT    NOT NULL,
    config_json      TEXT    NOT NULL,
    seed             TEXT    NOT NULL,                         -- u64 in decimal (exceeds INTEGER)
    task_score       INTEGER NOT NULL CHECK (task_score >= 0), -- targets, nails or balls
    created_at       TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    digest           TEXT    NOT NULL,
    UNIQUE (session_id, ordinal)
) STRICT;

-- One row per channel: the samples as little-endian IEEE 754 f64, n_samples * 8 bytes.
CREATE TABLE trial_channels (
    trial_id TEXT    NOT NULL REFERENCES trials (trial_id) ON DELETE CASCADE,
    position INTEGER NOT NULL CHECK (position >= 0),           -- order within the series
    name     TEXT    NOT NULL,
    unit     TEXT    NOT NULL,
    data     BLOB    NOT NULL,
    PRIMARY KEY (trial_id, name),
    UNIQUE (trial_id, position)
) STRICT;

CREATE TABLE scores (
    score_id            TEXT    NOT NULL PRIMARY KEY,
    trial_id            TEXT    NOT NULL REFERENCES trials (trial_id) ON DELETE CASCADE,
    method              TEXT    NOT NULL,
    parameters_json     TEXT    NOT NULL,
    code_version        TEXT    NOT NULL,
    energy_at_resonance REAL    NOT NULL,
    valid_seconds       REAL    NOT NULL,
    excluded            INTEGER NOT NULL CHECK (excluded IN (0, 1)),
    exclusion_reason    TEXT    NOT NULL,
    metrics_json        TEXT    NOT NULL,
    created_at          TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    digest              TEXT    NOT NULL
) STRICT;
CREATE INDEX scores_by_trial ON scores (trial_id);

-- Who wrote what. Only pseudonymous ids: never a name, a code or any participant detail.
CREATE TABLE audit_log (
    id        INTEGER PRIMARY KEY AUTOINCREMENT,
    at        TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    actor     TEXT    NOT NULL,
    role      TEXT    NOT NULL,
    action    TEXT    NOT NULL,
    entity    TEXT    NOT NULL,
    entity_id TEXT    NOT NULL
) STRICT;
