//! Participants: enrolment (idempotent on the participant id; the code is unique too) and
//! reading one back.

use dyad_kit::auth::Caller;
use dyad_kit::{Error, Result};
use sqlx::AnyConnection;
use sqlx::any::AnyRow;
use tracing::info;

use super::create::{Create, Kind, Parent, stored};
use super::rows::{db, exists, get, get_u32, require_by_key, stored_enum};
use super::{Access, Store};
use crate::model::{Group, Participant, Side, Stored};
use crate::{digest, validate};

const SELECT_PARTICIPANT: &str = "SELECT participant_id, code, age, sex, dominant_hand, \
     affected_side, years_since_stroke, grp, created_at FROM participants WHERE participant_id = $1";

fn participant_from_row(row: &AnyRow) -> Result<Participant> {
    Ok(Participant {
        participant_id: get(row, "participant_id")?,
        code: get(row, "code")?,
        age: get_u32(row, "age")?,
        sex: get(row, "sex")?,
        dominant_hand: stored_enum(row, "dominant_hand", Side::from_str_name)?,
        affected_side: stored_enum(row, "affected_side", Side::from_str_name)?,
        years_since_stroke: get(row, "years_since_stroke")?,
        group: stored_enum(row, "grp", Group::from_str_name)?,
        created_at: get(row, "created_at")?,
    })
}

impl Create for Participant {
    type Record = Participant;
    const KIND: Kind<Self> = Kind {
        name: "participant",
        action: "create_participant",
        entity: "participant",
        digest_sql: "SELECT digest FROM participants WHERE participant_id = $1",
        validate: validate::participant,
        digest: digest::participant,
    };

    fn keys(&self) -> (&str, Option<Parent<'_>>) {
        (&self.participant_id, None)
    }

    async fn check_unique(&self, conn: &mut AnyConnection) -> Result<()> {
        if exists(
            conn,
            "SELECT 1 FROM participants WHERE code = $1",
            &self.code,
        )
        .await?
        {
            return Err(Error::AlreadyExists(format!(
                "code {:?} is already enrolled under another participant id",
                self.code
            )));
        }
        Ok(())
    }

    async fn repeat(&self, conn: &mut AnyConnection) -> Result<Participant> {
        stored(conn, self, SELECT_PARTICIPANT, participant_from_row).await
    }

    async fn insert(&self, conn: &mut AnyConnection, digest: &str) -> Result<Participant> {
        let created_at: String = sqlx::query_scalar(
            "INSERT INTO participants (participant_id, code, age, sex, dominant_hand,
                 affected_side, years_since_stroke, grp, digest)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9) RETURNING created_at",
        )
        .bind(&self.participant_id)
        .bind(&self.code)
        .bind(i64::from(self.age))
        .bind(&self.sex)
        .bind(self.dominant_hand.as_str_name())
        .bind(self.affected_side.as_str_name())
        .bind(self.years_since_stroke)
        .bind(self.group.as_str_name())
        .bind(digest)
        .fetch_one(conn)
        .await
        .map_err(db)?;
        Ok(Participant {
            created_at,
            ..self.clone()
        })
    }

    fn log_created(&self, caller: &Caller) {
        info!(participant_id = %self.participant_id, actor = %caller.actor,
            "participant enrolled");
    }
}

impl Store {
    /// Enrols a participant.
    pub async fn create_participant(
        &self,
        caller: &Caller,
        p: &Participant,
    ) -> Result<Stored<Participant>> {
        self.create(caller, p).await
    }

    /// Reads one participant (audited).
    pub async fn get_participant(&self, caller: &Caller, id: &str) -> Result<Participant> {
        self.audit_read(caller, Access::new("read_participant", "participant", id))
            .await?;
        require_by_key(
            &self.pool,
            SELECT_PARTICIPANT,
            "participant",
            id,
            participant_from_row,
        )
        .await
    }
}
