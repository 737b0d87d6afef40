//! Calibrations: what was measured for one arm of a participant in one session (arm weight,
//! maximum abduction and its tries, the reachable workspace), idempotent on the calibration
//! id, listed per participant or per session.

use dyad_kit::auth::Caller;
use dyad_kit::{Error, Result};
use sqlx::AnyConnection;
use sqlx::any::AnyRow;
use tracing::info;

use super::create::{Create, Kind, Parent, stored};
use super::rows::{PARTICIPANT, SESSION, db, get, get_u32, require_exists, stored_enum};
use super::{Access, Store};
use crate::model::{ArmRole, Calibration, Stored, Workspace};
use crate::{digest, validate};

/// Which calibrations to list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibrationScope<'a> {
    Participant(&'a str),
    Session(&'a str),
}

macro_rules! calibration_columns {
    () => {
        "calibration_id, participant_id, session_id, arm_role, arm_weight_n, \
         max_abduction_force_n, abduction_tries_json, cell_m, origin_x_m, origin_y_m, nx, ny, \
         covered_json, created_at"
    };
}

/// A JSON column written by [`Calibration::insert`].
fn json_column<T: serde::de::DeserializeOwned>(row: &AnyRow, column: &str) -> Result<T> {
    let text: String = get(row, column)?;
    serde_json::from_str(&text)
        .map_err(|e| Error::internal(format!("stored {column} is not the JSON written: {e}")))
}

fn calibration_from_row(row: &AnyRow) -> Result<Calibration> {
    Ok(Calibration {
        calibration_id: get(row, "calibration_id")?,
        participant_id: get(row, "participant_id")?,
        session_id: get(row, "session_id")?,
        arm_role: stored_enum(row, "arm_role", ArmRole::from_str_name)?,
        arm_weight_n: get(row, "arm_weight_n")?,
        max_abduction_force_n: get(row, "max_abduction_force_n")?,
        abduction_tries_n: json_column(row, "abduction_tries_json")?,
        workspace: Workspace {
            cell_m: get(row, "cell_m")?,
            origin_x_m: get(row, "origin_x_m")?,
            origin_y_m: get(row, "origin_y_m")?,
            nx: get_u32(row, "nx")?,
            ny: get_u32(row, "ny")?,
            covered: json_column(row, "covered_json")?,
        },
        created_at: get(row, "created_at")?,
    })
}

impl Create for Calibration {
    type Record = Calibration;
    const KIND: Kind<Self> = Kind {
        name: "calibration",
        action: "record_calibration",
        entity: "calibration",
        digest_sql: "SELECT digest FROM calibrations WHERE calibration_id = $1",
        validate: validate::calibration,
        digest: digest::calibration,
    };

    fn keys(&self) -> (&str, Option<Parent<'_>>) {
        (&self.calibration_id, Some(SESSION.of(&self.session_id)))
    }

    /// The session must be the participant's: a calibration filed under another
    /// participant's session would be erased with the wrong person.
    async fn check_unique(&self, conn: &mut AnyConnection) -> Result<()> {
        let owner: Option<String> =
            sqlx::query_scalar("SELECT participant_id FROM sessions WHERE session_id = $1")
                .bind(&self.session_id)
                .fetch_optional(conn)
                .await
                .map_err(db)?;
        match owner {
            Some(p) if p == self.participant_id => Ok(()),
            Some(_) => Err(Error::invalid(
                "session_id",
                format!("{:?}", self.session_id),
                &format!("is not a session of participant {:?}", self.participant_id),
            )),
            None => Err(Error::not_found("session", &self.session_id)),
        }
    }

    async fn repeat(&self, conn: &mut AnyConnection) -> Result<Calibration> {
        let select = concat!(
            "SELECT ",
            calibration_columns!(),
            " FROM calibrations WHERE calibration_id = $1"
        );
        stored(conn, self, select, calibration_from_row).await
    }

    async fn insert(&self, conn: &mut AnyConnection, digest: &str) -> Result<Calibration> {
        let w = &self.workspace;
        let tries = serde_json::to_string(&self.abduction_tries_n).map_err(Error::internal)?;
        let covered = serde_json::to_string(&w.covered).map_err(Error::internal)?;
        let created_at: String = sqlx::query_scalar(
            "INSERT INTO calibrations (calibration_id, participant_id, session_id, arm_role,
                 arm_weight_n, max_abduction_force_n, abduction_tries_json, cell_m, origin_x_m,
                 origin_y_m, nx, ny, covered_json, digest)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14) RETURNING created_at",
        )
        .bind(&self.calibration_id)
        .bind(&self.participant_id)
        .bind(&self.session_id)
        .bind(self.arm_role.as_str_name())
        .bind(self.arm_weight_n)
        .bind(self.max_abduction_force_n)
        .bind(tries)
        .bind(w.cell_m)
        .bind(w.origin_x_m)
        .bind(w.origin_y_m)
        .bind(i64::from(w.nx))
        .bind(i64::from(w.ny))
        .bind(covered)
        .bind(digest)
        .fetch_one(conn)
        .await
        .map_err(db)?;
        Ok(Calibration {
            created_at,
            ..self.clone()
        })
    }

    fn log_created(&self, caller: &Caller) {
        info!(calibration_id = %self.calibration_id, session_id = %self.session_id,
            arm_role = self.arm_role.as_str_name(), actor = %caller.actor,
            "calibration recorded");
    }
}

impl Store {
    /// Records a calibration of one arm in a session of the participant.
    pub async fn record_calibration(
        &self,
        caller: &Caller,
        c: &Calibration,
    ) -> Result<Stored<Calibration>> {
        self.create(caller, c).await
    }

    /// A participant's or a session's calibrations, oldest first (audited).
    pub async fn list_calibrations(
        &self,
        caller: &Caller,
        scope: CalibrationScope<'_>,
    ) -> Result<Vec<Calibration>> {
        let (parent, id, column) = match scope {
            CalibrationScope::Participant(id) => (PARTICIPANT, id, "participant_id"),
            CalibrationScope::Session(id) => (SESSION, id, "session_id"),
        };
        dyad_kit::validate::client_id(parent.id_field, id)?;
        self.audit_read(caller, Access::new("list_calibrations", parent.name, id))
            .await?;
        require_exists(&self.pool, parent, id).await?;
        let rows = sqlx::query(&format!(
            concat!(
                "SELECT ",
                calibration_columns!(),
                " FROM calibrations WHERE {} = $1 ORDER BY created_at, rowid"
            ),
            column
        ))
        .bind(id)
        .fetch_all(&self.pool)
        .await
        .map_err(db)?;
        rows.iter().map(calibration_from_row).collect()
    }
}
