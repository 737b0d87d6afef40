-- Records store on PostgreSQL: the same tables, columns and checks as the SQLite schema after
-- migrations/records/0002 (SPEC.md section 2), so one set of queries runs on both.
--
-- Conventions (shared with the SQLite schema, which says why):
-- * Enums are stored as their proto names ('SIDE_LEFT', 'TASK_BALL_IN_BOWL').
-- * Flags are 0/1 BIGINT, not BOOLEAN, and every integer is BIGINT: the store's queries bind
--   and read them as i64 on both engines.
-- * Times are RFC 3339 UTC text with milliseconds, written by the database.
-- * `rowid` is an explicit sequence here (SQLite has an implicit one): it orders rows stored
--   in the same millisecond in the order they were stored.
-- * Every child row cascades from its participant; the audit log has no foreign key.

CREATE FUNCTION records_now() RETURNS TEXT LANGUAGE SQL VOLATILE AS $$
    SELECT to_char(clock_timestamp() AT TIME ZONE 'UTC', 'YYYY-MM-DD"T"HH24:MI:SS.MS"Z"')
$$;

CREATE TABLE participants (
    participant_id     TEXT             NOT NULL PRIMARY KEY,
    code               TEXT             NOT NULL UNIQUE,
    age                BIGINT           NOT NULL CHECK (age BETWEEN 0 AND 120),
    sex                TEXT             NOT NULL CHECK (sex IN ('', 'female', 'male', 'other')),
    dominant_hand      TEXT             NOT NULL,
    affected_side      TEXT             NOT NULL,
    years_since_stroke DOUBLE PRECISION NOT NULL,
    grp                TEXT             NOT NULL CHECK (grp <> 'GROUP_UNSPECIFIED'),
    created_at         TEXT             NOT NULL DEFAULT records_now(),
    digest             TEXT             NOT NULL,
    rowid              BIGSERIAL        NOT NULL
);

CREATE TABLE clinical_assessments (
    assessment_id        TEXT             NOT NULL PRIMARY KEY,
    participant_id       TEXT             NOT NULL
                         REFERENCES participants (participant_id) ON DELETE CASCADE,
    assessed_on          TEXT             NOT NULL,
    ue_fma_total         BIGINT           NOT NULL CHECK (ue_fma_total BETWEEN 0 AND 66),
    ue_fma_arm           BIGINT           NOT NULL CHECK (ue_fma_arm BETWEEN 0 AND 42),
    knee_to_nose_left_s  DOUBLE PRECISION NOT NULL,
    knee_to_nose_right_s DOUBLE PRECISION NOT NULL,
    created_at           TEXT             NOT NULL DEFAULT records_now(),
    digest               TEXT             NOT NULL,
    rowid                BIGSERIAL        NOT NULL
);
CREATE INDEX clinical_assessments_by_participant
    ON clinical_assessments (participant_id, assessed_on);

CREATE TABLE sessions (
    session_id     TEXT      NOT NULL PRIMARY KEY,
    participant_id TEXT      NOT NULL REFERENCES participants (participant_id) ON DELETE CASCADE,
    protocol       TEXT      NOT NULL,
    status         TEXT      NOT NULL CHECK (status IN ('open', 'completed', 'aborted')),
    created_at     TEXT      NOT NULL DEFAULT records_now(),
    digest         TEXT      NOT NULL,
    rowid          BIGSERIAL NOT NULL
);
CREATE INDEX sessions_by_participant ON sessions (participant_id);

CREATE TABLE calibrations (
    calibration_id        TEXT             NOT NULL PRIMARY KEY,
    participant_id        TEXT             NOT NULL
                          REFERENCES participants (participant_id) ON DELETE CASCADE,
    session_id            TEXT             NOT NULL
                          REFERENCES sessions (session_id) ON DELETE CASCADE,
    arm_role              TEXT             NOT NULL CHECK (arm_role <> 'ARM_ROLE_UNSPECIFIED'),
    arm_weight_n          DOUBLE PRECISION NOT NULL CHECK (arm_weight_n BETWEEN 0 AND 500),
    max_abduction_force_n DOUBLE PRECISION NOT NULL
                          CHECK (max_abduction_force_n BETWEEN 0 AND 500),
    abduction_tries_json  TEXT             NOT NULL,
    cell_m                DOUBLE PRECISION NOT NULL CHECK (cell_m BETWEEN 0.001 AND 0.1),
    origin_x_m            DOUBLE PRECISION NOT NULL,
    origin_y_m            DOUBLE PRECISION NOT NULL,
    nx                    BIGINT           NOT NULL CHECK (nx BETWEEN 1 AND 100),
    ny                    BIGINT           NOT NULL CHECK (ny BETWEEN 1 AND 100),
    covered_json          TEXT             NOT NULL,
    created_at            TEXT             NOT NULL DEFAULT records_now(),
    digest                TEXT             NOT NULL,
    rowid                 BIGSERIAL        NOT NULL
);
CREATE INDEX calibrations_by_participant ON calibrations (participant_id);
CREATE INDEX calibrations_by_session ON calibrations (session_id);

CREATE TABLE trials (
    trial_id         TEXT             NOT NULL PRIMARY KEY,
    session_id       TEXT             NOT NULL REFERENCES sessions (session_id) ON DELETE CASCADE,
    ordinal          BIGINT           NOT NULL CHECK (ordinal >= 0),
    task             TEXT             NOT NULL,
    resonance_hz     DOUBLE PRECISION NOT NULL,
    haptics          BIGINT           NOT NULL CHECK (haptics IN (0, 1)),
    ball             TEXT             NOT NULL,
    side             TEXT             NOT NULL,
    arm_role         TEXT             NOT NULL,
    loading_fraction DOUBLE PRECISION NOT NULL,
    duration_s       DOUBLE PRECISION NOT NULL,
    sample_rate_hz   DOUBLE PRECISION NOT NULL CHECK (sample_rate_hz > 0),
    start_time_s     DOUBLE PRECISION NOT NULL,
    n_samples        BIGINT           NOT NULL CHECK (n_samples >= 1),
    status           TEXT             NOT NULL CHECK (status IN ('completed', 'aborted', 'failed')),
    excluded         BIGINT           NOT NULL CHECK (excluded IN (0, 1)),
    exclusion_reason TEXT             NOT NULL,
    config_json      TEXT             NOT NULL,
    seed             TEXT             NOT NULL,  -- u64 in decimal (exceeds BIGINT)
    task_score       BIGINT           NOT NULL CHECK (task_score >= 0),
    created_at       TEXT             NOT NULL DEFAULT records_now(),
    digest           TEXT             NOT NULL,
    UNIQUE (session_id, ordinal)
);

-- One row per channel: the samples as little-endian IEEE 754 f64, n_samples * 8 bytes.
CREATE TABLE trial_channels (
    trial_id TEXT   NOT NULL REFERENCES trials (trial_id) ON DELETE CASCADE,
    position BIGINT NOT NULL CHECK (position >= 0),
    name     TEXT   NOT NULL,
    unit     TEXT   NOT NULL,
    data     BYTEA  NOT NULL,
    PRIMARY KEY (trial_id, name),
    UNIQUE (trial_id, position)
);

CREATE TABLE scores (
    score_id            TEXT             NOT NULL PRIMARY KEY,
    trial_id            TEXT             NOT NULL REFERENCES trials (trial_id) ON DELETE CASCADE,
    method              TEXT             NOT NULL,
    parameters_json     TEXT             NOT NULL,
    code_version        TEXT             NOT NULL,
    energy_at_resonance DOUBLE PRECISION NOT NULL,
    valid_seconds       DOUBLE PRECISION NOT NULL,
    excluded            BIGINT           NOT NULL CHECK (excluded IN (0, 1)),
    exclusion_reason    TEXT             NOT NULL,
    metrics_json        TEXT             NOT NULL,
    created_at          TEXT             NOT NULL DEFAULT records_now(),
    digest              TEXT             NOT NULL,
    rowid               BIGSERIAL        NOT NULL
);
CREATE INDEX scores_by_trial ON scores (trial_id);

-- Who wrote or read what. Only pseudonymous ids: never a name, a code or any detail.
CREATE TABLE audit_log (
    id           BIGSERIAL PRIMARY KEY,
    at           TEXT      NOT NULL DEFAULT records_now(),
    actor        TEXT      NOT NULL,
    role         TEXT      NOT NULL,
    action       TEXT      NOT NULL,
    entity       TEXT      NOT NULL,
    entity_id    TEXT      NOT NULL,
    details_json TEXT      NOT NULL DEFAULT ''
);
