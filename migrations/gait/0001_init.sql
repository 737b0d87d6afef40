-- Gait segmentation models (dyad-gait). One row per fitted version of a named model; the
-- model itself is the versioned binary layout of services/gait/src/codec.rs, stored as
-- written so a reload is byte for byte.
CREATE TABLE models (
    name        TEXT    NOT NULL,
    version     INTEGER NOT NULL CHECK (version >= 1),
    created_at  TEXT    NOT NULL,
    channels    INTEGER NOT NULL,
    mode_count  INTEGER NOT NULL,
    basis       TEXT    NOT NULL,
    bytes       BLOB    NOT NULL,
    PRIMARY KEY (name, version)
) STRICT;
