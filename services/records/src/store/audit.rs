//! The audit log: one row per write, in the write's own transaction, holding pseudonymous
//! ids only (never a code or a participant detail).

use dyad_kit::Result;
use dyad_kit::auth::Caller;
use sqlx::sqlite::{SqliteConnection, SqliteRow};

use super::Store;
use super::rows::{db, get};
use crate::model::AuditEntry;

/// ListAudit's default and largest page (records.proto).
const AUDIT_DEFAULT_LIMIT: u32 = 100;
const AUDIT_MAX_LIMIT: u32 = 10_000;

/// Writes the audit row of a write, inside its transaction.
pub(super) async fn write(
    conn: &mut SqliteConnection,
    caller: &Caller,
    action: &str,
    entity: &str,
    entity_id: &str,
) -> Result<()> {
    // `at` is the column default: RFC 3339 UTC with milliseconds, from SQLite's clock.
    sqlx::query(
        "INSERT INTO audit_log (actor, role, action, entity, entity_id) VALUES (?, ?, ?, ?, ?)",
    )
    .bind(&caller.actor)
    .bind(caller.role.as_str())
    .bind(action)
    .bind(entity)
    .bind(entity_id)
    .execute(conn)
    .await
    .map_err(db)?;
    Ok(())
}

fn entry_from_row(r: &SqliteRow) -> Result<AuditEntry> {
    Ok(AuditEntry {
        id: get(r, "id")?,
        at: get(r, "at")?,
        actor: get(r, "actor")?,
        role: get(r, "role")?,
        action: get(r, "action")?,
        entity: get(r, "entity")?,
        entity_id: get(r, "entity_id")?,
    })
}

impl Store {
    /// The newest audit entries first; `limit` 0 means 100, and more than 10000 is capped.
    pub async fn list_audit(&self, limit: u32) -> Result<Vec<AuditEntry>> {
        let limit = match limit {
            0 => AUDIT_DEFAULT_LIMIT,
            n => n.min(AUDIT_MAX_LIMIT),
        };
        let rows = sqlx::query(
            "SELECT id, at, actor, role, action, entity, entity_id FROM audit_log
             ORDER BY id DESC LIMIT ?",
        )
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await
        .map_err(db)?;
        rows.iter().map(entry_from_row).collect()
    }
}
