//! Scores of stored trials, listed by trial or by session.

use dyad_kit::Result;
use dyad_kit::auth::Caller;
use sqlx::AnyConnection;
use sqlx::any::AnyRow;
use tracing::info;

use super::create::{Create, Kind, Parent, stored};
use super::rows::{SESSION, TRIAL, db, flag, get, get_bool, require_exists};
use super::{Access, Store};
use crate::model::{Score, Stored};
use crate::{digest, validate};

/// Which scores to list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScoreScope<'a> {
    /// The scores of one trial.
    Trial(&'a str),
    /// The scores of every trial of a session.
    Session(&'a str),
}

/// The columns of a score, each prefixed with `$p` (a table alias, or nothing).
macro_rules! score_columns {
    ($p:literal) => {
        concat!(
            $p,
            "score_id, ",
            $p,
            "trial_id, ",
            $p,
            "method, ",
            $p,
            "parameters_json, ",
            $p,
            "code_version, ",
            $p,
            "energy_at_resonance, ",
            $p,
            "valid_seconds, ",
            $p,
            "excluded, ",
            $p,
            "exclusion_reason, ",
            $p,
            "metrics_json, ",
            $p,
            "created_at"
        )
    };
}

fn score_from_row(row: &AnyRow) -> Result<Score> {
    Ok(Score {
        score_id: get(row, "score_id")?,
        trial_id: get(row, "trial_id")?,
        method: get(row, "method")?,
        parameters_json: get(row, "parameters_json")?,
        code_version: get(row, "code_version")?,
        energy_at_resonance: get(row, "energy_at_resonance")?,
        valid_seconds: get(row, "valid_seconds")?,
        excluded: get_bool(row, "excluded")?,
        exclusion_reason: get(row, "exclusion_reason")?,
        metrics_json: get(row, "metrics_json")?,
        created_at: get(row, "created_at")?,
    })
}

impl Create for Score {
    type Record = Score;
    const KIND: Kind<Self> = Kind {
        name: "score",
        action: "store_score",
        entity: "score",
        digest_sql: "SELECT digest FROM scores WHERE score_id = $1",
        validate: validate::score,
        digest: digest::score,
    };

    fn keys(&self) -> (&str, Option<Parent<'_>>) {
        (&self.score_id, Some(TRIAL.of(&self.trial_id)))
    }

    async fn repeat(&self, conn: &mut AnyConnection) -> Result<Score> {
        let select = concat!(
            "SELECT ",
            score_columns!(""),
            " FROM scores WHERE score_id = $1"
        );
        stored(conn, self, select, score_from_row).await
    }

    async fn insert(&self, conn: &mut AnyConnection, digest: &str) -> Result<Score> {
        let created_at: String = sqlx::query_scalar(
            "INSERT INTO scores (score_id, trial_id, method, parameters_json, code_version,
                 energy_at_resonance, valid_seconds, excluded, exclusion_reason, metrics_json,
                 digest)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11) RETURNING created_at",
        )
        .bind(&self.score_id)
        .bind(&self.trial_id)
        .bind(&self.method)
        .bind(&self.parameters_json)
        .bind(&self.code_version)
        .bind(self.energy_at_resonance)
        .bind(self.valid_seconds)
        .bind(flag(self.excluded))
        .bind(&self.exclusion_reason)
        .bind(&self.metrics_json)
        .bind(digest)
        .fetch_one(conn)
        .await
        .map_err(db)?;
        Ok(Score {
            created_at,
            ..self.clone()
        })
    }

    fn log_created(&self, caller: &Caller) {
        info!(score_id = %self.score_id, trial_id = %self.trial_id, method = %self.method,
            excluded = self.excluded, actor = %caller.actor, "score stored");
    }
}

impl Store {
    /// Stores a score of a stored trial.
    pub async fn store_score(&self, caller: &Caller, s: &Score) -> Result<Stored<Score>> {
        self.create(caller, s).await
    }

    /// The scores of a trial, or of every trial of a session (by trial ordinal, then in the
    /// order stored).
    /// Audited.
    pub async fn list_scores(&self, caller: &Caller, scope: ScoreScope<'_>) -> Result<Vec<Score>> {
        let access = match scope {
            ScoreScope::Trial(id) => {
                dyad_kit::validate::client_id("trial_id", id)?;
                Access::new("list_scores", "trial", id)
            }
            ScoreScope::Session(id) => {
                dyad_kit::validate::client_id("session_id", id)?;
                Access::new("list_scores", "session", id)
            }
        };
        self.audit_read(caller, access).await?;
        let rows = match scope {
            ScoreScope::Trial(trial_id) => {
                require_exists(&self.pool, TRIAL, trial_id).await?;
                sqlx::query(concat!(
                    "SELECT ",
                    score_columns!(""),
                    " FROM scores WHERE trial_id = $1 ORDER BY created_at, rowid"
                ))
                .bind(trial_id)
                .fetch_all(&self.pool)
                .await
            }
            ScoreScope::Session(session_id) => {
                require_exists(&self.pool, SESSION, session_id).await?;
                sqlx::query(concat!(
                    "SELECT ",
                    score_columns!("s."),
                    " FROM scores s JOIN trials t ON t.trial_id = s.trial_id
                     WHERE t.session_id = $1 ORDER BY t.ordinal, s.created_at, s.rowid"
                ))
                .bind(session_id)
                .fetch_all(&self.pool)
                .await
            }
        }
        .map_err(db)?;
        rows.iter().map(score_from_row).collect()
    }
}
