//! CSV export of the trials or scores of a session or of a participant, streamed in chunks
//! from one read snapshot: a header row, then one row per trial or score (RFC 4180: commas,
//! CRLF line ends, a field quoted when it holds a comma, a quote or a line break, quotes
//! doubled). Numbers are written in Rust's shortest round-trip form, so a parser gets back the
//! stored f64 exactly; enums by their platform names ("ball-in-bowl", "paretic").

use dyad_kit::auth::Caller;
use dyad_kit::{Error, Result};
use dyad_proto::names::Named;
use futures_util::TryStreamExt;
use sqlx::any::AnyRow;
use tokio::sync::mpsc;

use super::rows::{PARTICIPANT, SESSION, db, get, get_bool, get_u32, require_exists, stored_enum};
use super::{Access, Store};
use crate::model::{ArmRole, BallMotion, Side, Task};

/// Bytes gathered before a chunk is sent.
const CHUNK_BYTES: usize = 64 * 1024;
/// Chunks in flight before the export waits for the reader.
const CHUNKS_IN_FLIGHT: usize = 4;

/// Whose records to export.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportScope<'a> {
    Session(&'a str),
    Participant(&'a str),
}

/// What to export.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportWhat {
    Trials,
    Scores,
}

impl ExportWhat {
    /// "trials" or "scores", as ExportCsvRequest.what and the CLI spell it.
    pub fn parse(field: &str, s: &str) -> Result<ExportWhat> {
        match s {
            "trials" => Ok(ExportWhat::Trials),
            "scores" => Ok(ExportWhat::Scores),
            _ => Err(Error::invalid(
                field,
                format!("{s:?}"),
                "must be \"trials\" or \"scores\"",
            )),
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            ExportWhat::Trials => "trials",
            ExportWhat::Scores => "scores",
        }
    }
}

/// The trial columns, in the header's order.
pub const TRIAL_HEADER: &[&str] = &[
    "participant_id",
    "session_id",
    "trial_id",
    "ordinal",
    "task",
    "resonance_hz",
    "haptics",
    "ball",
    "side",
    "arm_role",
    "loading_fraction",
    "duration_s",
    "sample_rate_hz",
    "start_time_s",
    "n_samples",
    "status",
    "excluded",
    "exclusion_reason",
    "task_score",
    "seed",
    "config_json",
    "created_at",
];

/// The score columns, in the header's order.
pub const SCORE_HEADER: &[&str] = &[
    "participant_id",
    "session_id",
    "trial_id",
    "ordinal",
    "score_id",
    "method",
    "code_version",
    "energy_at_resonance",
    "valid_seconds",
    "excluded",
    "exclusion_reason",
    "parameters_json",
    "metrics_json",
    "created_at",
];

/// Appends one CSV field, quoted when it must be.
fn push_field(out: &mut String, field: &str) {
    if field.contains([',', '"', '\r', '\n']) {
        out.push('"');
        out.push_str(&field.replace('"', "\"\""));
        out.push('"');
    } else {
        out.push_str(field);
    }
}

/// Appends one CSV record and its CRLF.
fn push_record<S: AsRef<str>>(out: &mut String, fields: &[S]) {
    for (i, f) in fields.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_field(out, f.as_ref());
    }
    out.push_str("\r\n");
}

fn csv_flag(b: bool) -> String {
    if b { "1" } else { "0" }.to_string()
}

/// One trial row. `pseudonymous` blanks the clinician's free-text exclusion reason.
fn trial_record(row: &AnyRow, pseudonymous: bool) -> Result<Vec<String>> {
    let excluded = get_bool(row, "excluded")?;
    let reason: String = if pseudonymous {
        String::new()
    } else {
        get(row, "exclusion_reason")?
    };
    Ok(vec![
        get(row, "participant_id")?,
        get(row, "session_id")?,
        get(row, "trial_id")?,
        get_u32(row, "ordinal")?.to_string(),
        stored_enum(row, "task", Task::from_str_name)?.name().into(),
        get::<f64>(row, "resonance_hz")?.to_string(),
        csv_flag(get_bool(row, "haptics")?),
        stored_enum(row, "ball", BallMotion::from_str_name)?
            .name()
            .into(),
        stored_enum(row, "side", Side::from_str_name)?.name().into(),
        stored_enum(row, "arm_role", ArmRole::from_str_name)?
            .name()
            .into(),
        get::<f64>(row, "loading_fraction")?.to_string(),
        get::<f64>(row, "duration_s")?.to_string(),
        get::<f64>(row, "sample_rate_hz")?.to_string(),
        get::<f64>(row, "start_time_s")?.to_string(),
        get::<i64>(row, "n_samples")?.to_string(),
        get(row, "status")?,
        csv_flag(excluded),
        reason,
        get_u32(row, "task_score")?.to_string(),
        get(row, "seed")?,
        get(row, "config_json")?,
        get(row, "created_at")?,
    ])
}

/// One score row (a score's exclusion reason is the scorer's, not free text: kept).
fn score_record(row: &AnyRow) -> Result<Vec<String>> {
    Ok(vec![
        get(row, "participant_id")?,
        get(row, "session_id")?,
        get(row, "trial_id")?,
        get_u32(row, "ordinal")?.to_string(),
        get(row, "score_id")?,
        get(row, "method")?,
        get(row, "code_version")?,
        get::<f64>(row, "energy_at_resonance")?.to_string(),
        get::<f64>(row, "valid_seconds")?.to_string(),
        csv_flag(get_bool(row, "excluded")?),
        get(row, "exclusion_reason")?,
        get(row, "parameters_json")?,
        get(row, "metrics_json")?,
        get(row, "created_at")?,
    ])
}

/// The query of an export: rows in session order (oldest first), then trial ordinal, then
/// the order scores were stored.
fn export_sql(scope: ExportScope<'_>, what: ExportWhat) -> String {
    let filter = match scope {
        ExportScope::Session(_) => "t.session_id = $1",
        ExportScope::Participant(_) => "s.participant_id = $1",
    };
    match what {
        ExportWhat::Trials => format!(
            "SELECT s.participant_id, t.* FROM trials t
             JOIN sessions s ON s.session_id = t.session_id
             WHERE {filter} ORDER BY s.created_at, s.rowid, t.ordinal"
        ),
        ExportWhat::Scores => format!(
            "SELECT s.participant_id, t.session_id, t.ordinal, c.* FROM scores c
             JOIN trials t ON t.trial_id = c.trial_id
             JOIN sessions s ON s.session_id = t.session_id
             WHERE {filter} ORDER BY s.created_at, s.rowid, t.ordinal, c.created_at, c.rowid"
        ),
    }
}

impl Store {
    /// Starts exporting `what` of `scope` as CSV chunks. The read is audited and the scope
    /// checked (NOT_FOUND) before anything is streamed; an error while streaming ends the
    /// stream with that error. `pseudonymous` gives a researcher's view (see
    /// [`crate::view`]).
    pub async fn export_csv(
        &self,
        caller: &Caller,
        scope: ExportScope<'_>,
        what: ExportWhat,
        pseudonymous: bool,
    ) -> Result<mpsc::Receiver<Result<Vec<u8>>>> {
        let (parent, id) = match scope {
            ExportScope::Session(id) => (SESSION, id),
            ExportScope::Participant(id) => (PARTICIPANT, id),
        };
        dyad_kit::validate::client_id(parent.id_field, id)?;
        let action = match what {
            ExportWhat::Trials => "export_trials_csv",
            ExportWhat::Scores => "export_scores_csv",
        };
        self.audit_read(caller, Access::new(action, parent.name, id))
            .await?;
        require_exists(&self.pool, parent, id).await?;

        let (tx, rx) = mpsc::channel(CHUNKS_IN_FLIGHT);
        let pool = self.pool.clone();
        let sql = export_sql(scope, what);
        let id = id.to_string();
        tokio::spawn(async move {
            if let Err(e) = stream_rows(&pool, &sql, &id, what, pseudonymous, &tx).await {
                // The reader may be gone already; then nobody is left to tell.
                let _ = tx.send(Err(e)).await;
            }
        });
        Ok(rx)
    }
}

/// Runs the export's query in one read transaction (one snapshot) and sends its CSV.
async fn stream_rows(
    pool: &sqlx::AnyPool,
    sql: &str,
    id: &str,
    what: ExportWhat,
    pseudonymous: bool,
    out: &mpsc::Sender<Result<Vec<u8>>>,
) -> Result<()> {
    let gone = || Error::Unavailable("the export's reader went away".into());
    let mut buf = String::with_capacity(CHUNK_BYTES * 2);
    push_record(
        &mut buf,
        match what {
            ExportWhat::Trials => TRIAL_HEADER,
            ExportWhat::Scores => SCORE_HEADER,
        },
    );
    let mut snapshot = pool.begin().await.map_err(db)?;
    {
        let mut rows = sqlx::query(sql).bind(id).fetch(&mut *snapshot);
        while let Some(row) = rows.try_next().await.map_err(db)? {
            let record = match what {
                ExportWhat::Trials => trial_record(&row, pseudonymous)?,
                ExportWhat::Scores => score_record(&row)?,
            };
            push_record(&mut buf, &record);
            if buf.len() >= CHUNK_BYTES {
                let chunk = std::mem::take(&mut buf).into_bytes();
                out.send(Ok(chunk)).await.map_err(|_| gone())?;
            }
        }
    }
    snapshot.rollback().await.map_err(db)?;
    if !buf.is_empty() {
        out.send(Ok(buf.into_bytes())).await.map_err(|_| gone())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_are_quoted_only_when_they_must_be() {
        let mut out = String::new();
        push_record(&mut out, &["a", "b,c", "say \"hi\"", "two\nlines", ""]);
        assert_eq!(out, "a,\"b,c\",\"say \"\"hi\"\"\",\"two\nlines\",\r\n");
    }
}
