//! Erasure of one participant on request: every row that holds their data goes in one
//! transaction, children first so each table's count is exact (the cascades then find nothing
//! left), and the audit log records that the erasure happened and how many rows of each table
//! it removed, never the data. Earlier audit rows stay: they hold only pseudonymous ids, and
//! the log must outlive what it describes.

use dyad_kit::auth::Caller;
use dyad_kit::{Error, Result};
use tracing::info;

use super::rows::{PARTICIPANT, db, exists};
use super::{Store, audit};
use crate::model::Erasure;

/// The participant's trials, through their sessions.
const TRIALS_OF: &str =
    "SELECT t.trial_id FROM trials t JOIN sessions s ON s.session_id = t.session_id
     WHERE s.participant_id = $1";

/// Each table and the statement that removes the participant's rows from it, children first.
fn deletions() -> [(&'static str, String); 7] {
    [
        (
            "trial_channels",
            format!("DELETE FROM trial_channels WHERE trial_id IN ({TRIALS_OF})"),
        ),
        (
            "scores",
            format!("DELETE FROM scores WHERE trial_id IN ({TRIALS_OF})"),
        ),
        (
            "trials",
            format!("DELETE FROM trials WHERE trial_id IN ({TRIALS_OF})"),
        ),
        (
            "calibrations",
            "DELETE FROM calibrations WHERE participant_id = $1".into(),
        ),
        (
            "sessions",
            "DELETE FROM sessions WHERE participant_id = $1".into(),
        ),
        (
            "clinical_assessments",
            "DELETE FROM clinical_assessments WHERE participant_id = $1".into(),
        ),
        (
            "participants",
            "DELETE FROM participants WHERE participant_id = $1".into(),
        ),
    ]
}

impl Store {
    /// Erases every record of one participant. NOT_FOUND for an unknown participant, and for
    /// one already erased (saying when).
    pub async fn erase_participant(
        &self,
        caller: &Caller,
        participant_id: &str,
    ) -> Result<Erasure> {
        dyad_kit::validate::client_id("participant_id", participant_id)?;
        let mut tx = self.begin_write().await?;
        if !exists(tx.conn(), PARTICIPANT.exists_sql, participant_id).await? {
            let erased_at: Option<String> = sqlx::query_scalar(
                "SELECT at FROM audit_log WHERE action = 'erase_participant' AND entity_id = $1
                 ORDER BY id DESC LIMIT 1",
            )
            .bind(participant_id)
            .fetch_optional(tx.conn())
            .await
            .map_err(db)?;
            return Err(match erased_at {
                Some(at) => {
                    Error::NotFound(format!("participant {participant_id:?} was erased at {at}"))
                }
                None => Error::not_found("participant", participant_id),
            });
        }

        let mut rows_erased = Vec::new();
        for (table, sql) in deletions() {
            let done = sqlx::query(&sql)
                .bind(participant_id)
                .execute(tx.conn())
                .await
                .map_err(db)?;
            rows_erased.push((table, done.rows_affected()));
        }
        let details: serde_json::Map<String, serde_json::Value> = rows_erased
            .iter()
            .map(|(t, n)| ((*t).to_string(), serde_json::Value::from(*n)))
            .collect();
        let details = serde_json::Value::Object(details).to_string();
        let erased_at = audit::write_with_details(
            tx.conn(),
            caller,
            "erase_participant",
            "participant",
            participant_id,
            &details,
        )
        .await?;
        tx.commit().await?;
        info!(participant_id = %participant_id, actor = %caller.actor, rows = %details,
            "participant erased");
        Ok(Erasure {
            participant_id: participant_id.to_string(),
            rows_erased,
            erased_at,
        })
    }
}
