//! Clinical assessments (UE-FMA, knee-to-nose) of enrolled participants.

use dyad_kit::Result;
use dyad_kit::auth::Caller;
use sqlx::AnyConnection;
use sqlx::any::AnyRow;
use tracing::info;

use super::create::{Create, Kind, Parent, stored};
use super::rows::{PARTICIPANT, db, get, get_u32, require_exists};
use super::{Access, Store};
use crate::model::{Assessment, Stored};
use crate::{digest, validate};

macro_rules! assessment_columns {
    () => {
        "assessment_id, participant_id, assessed_on, ue_fma_total, ue_fma_arm, \
         knee_to_nose_left_s, knee_to_nose_right_s"
    };
}

fn assessment_from_row(row: &AnyRow) -> Result<Assessment> {
    Ok(Assessment {
        assessment_id: get(row, "assessment_id")?,
        participant_id: get(row, "participant_id")?,
        assessed_on: get(row, "assessed_on")?,
        ue_fma_total: get_u32(row, "ue_fma_total")?,
        ue_fma_arm: get_u32(row, "ue_fma_arm")?,
        knee_to_nose_left_s: get(row, "knee_to_nose_left_s")?,
        knee_to_nose_right_s: get(row, "knee_to_nose_right_s")?,
    })
}

impl Create for Assessment {
    type Record = Assessment;
    const KIND: Kind<Self> = Kind {
        name: "assessment",
        action: "record_assessment",
        entity: "clinical_assessment",
        digest_sql: "SELECT digest FROM clinical_assessments WHERE assessment_id = $1",
        validate: validate::assessment,
        digest: digest::assessment,
    };

    fn keys(&self) -> (&str, Option<Parent<'_>>) {
        (
            &self.assessment_id,
            Some(PARTICIPANT.of(&self.participant_id)),
        )
    }

    async fn repeat(&self, conn: &mut AnyConnection) -> Result<Assessment> {
        let select = concat!(
            "SELECT ",
            assessment_columns!(),
            " FROM clinical_assessments WHERE assessment_id = $1"
        );
        stored(conn, self, select, assessment_from_row).await
    }

    async fn insert(&self, conn: &mut AnyConnection, digest: &str) -> Result<Assessment> {
        sqlx::query(concat!(
            "INSERT INTO clinical_assessments (",
            assessment_columns!(),
            ", digest) VALUES ($1, $2, $3, $4, $5, $6, $7, $8)"
        ))
        .bind(&self.assessment_id)
        .bind(&self.participant_id)
        .bind(&self.assessed_on)
        .bind(i64::from(self.ue_fma_total))
        .bind(i64::from(self.ue_fma_arm))
        .bind(self.knee_to_nose_left_s)
        .bind(self.knee_to_nose_right_s)
        .bind(digest)
        .execute(conn)
        .await
        .map_err(db)?;
        // The message has no output-only fields: stored as given.
        Ok(self.clone())
    }

    fn log_created(&self, caller: &Caller) {
        info!(assessment_id = %self.assessment_id, participant_id = %self.participant_id,
            actor = %caller.actor, "clinical assessment recorded");
    }
}

impl Store {
    /// Records a clinical assessment of an enrolled participant.
    pub async fn record_assessment(
        &self,
        caller: &Caller,
        a: &Assessment,
    ) -> Result<Stored<Assessment>> {
        self.create(caller, a).await
    }

    /// A participant's assessments, oldest first (by date assessed, then by recording order).
    /// Audited.
    pub async fn list_assessments(
        &self,
        caller: &Caller,
        participant_id: &str,
    ) -> Result<Vec<Assessment>> {
        dyad_kit::validate::client_id("participant_id", participant_id)?;
        self.audit_read(
            caller,
            Access::new("list_assessments", "participant", participant_id),
        )
        .await?;
        require_exists(&self.pool, PARTICIPANT, participant_id).await?;
        let rows = sqlx::query(concat!(
            "SELECT ",
            assessment_columns!(),
            " FROM clinical_assessments WHERE participant_id = $1
             ORDER BY assessed_on, created_at, rowid"
        ))
        .bind(participant_id)
        .fetch_all(&self.pool)
        .await
        .map_err(db)?;
        rows.iter().map(assessment_from_row).collect()
    }
}
