-- Calibrations as the device measures them, per participant, session and arm; and a details
-- column in the audit log (an erasure's rows per table).
--
-- The first schema's `calibrations` table (one scalar per row) was never written by any RPC,
-- so it is replaced rather than migrated.

DROP TABLE calibrations;

CREATE TABLE calibrations (
    calibration_id        TEXT    NOT NULL PRIMARY KEY,
    participant_id        TEXT    NOT NULL
                          REFERENCES participants (participant_id) ON DELETE CASCADE,
    session_id            TEXT    NOT NULL REFERENCES sessions (session_id) ON DELETE CASCADE,
    arm_role              TEXT    NOT NULL CHECK (arm_role <> 'ARM_ROLE_UNSPECIFIED'),
    arm_weight_n          REAL    NOT NULL CHECK (arm_weight_n BETWEEN 0 AND 500),
    max_abduction_force_n REAL    NOT NULL CHECK (max_abduction_force_n BETWEEN 0 AND 500),
    -- JSON array of the peak z force of each try, N (serde_json writes f64 exactly).
    abduction_tries_json  TEXT    NOT NULL,
    -- dyad.device.v1.Workspace, one column per field; `covered` as a JSON array of indices.
    cell_m                REAL    NOT NULL CHECK (cell_m BETWEEN 0.001 AND 0.1),
    origin_x_m            REAL    NOT NULL,
    origin_y_m            REAL    NOT NULL,
    nx                    INTEGER NOT NULL CHECK (nx BETWEEN 1 AND 100),
    ny                    INTEGER NOT NULL CHECK (ny BETWEEN 1 AND 100),
    covered_json          TEXT    NOT NULL,
    created_at            TEXT    NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    digest                TEXT    NOT NULL
) STRICT;
CREATE INDEX calibrations_by_participant ON calibrations (participant_id);
CREATE INDEX calibrations_by_session ON calibrations (session_id);

ALTER TABLE audit_log ADD COLUMN details_json TEXT NOT NULL DEFAULT '';
