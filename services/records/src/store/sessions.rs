//! Sessions: opening one for an enrolled participant, reading and listing them, and the
//! status changes (open -> completed / aborted).

use std::collections::HashMap;

use dyad_kit::auth::Caller;
use dyad_kit::{Error, Result};
use sqlx::AnyConnection;
use sqlx::any::AnyRow;
use tracing::info;

use super::create::{Create, Kind, Parent, stored};
use super::rows::{PARTICIPANT, db, get, require_by_key, require_exists};
use super::{ALL, Access, Store, audit};
use crate::model::{Session, Stored};
use crate::{digest, validate};

macro_rules! session_columns {
    () => {
        "session_id, participant_id, protocol, status, created_at"
    };
}
const SELECT_SESSION: &str = concat!(
    "SELECT ",
    session_columns!(),
    " FROM sessions WHERE session_id = $1"
);

/// Most ids one [`Store::get_sessions`] call reads.
pub const MAX_SESSIONS_PER_READ: usize = 1024;

/// Ids bound in one `IN (...)` list (far under SQLite's and PostgreSQL's limits).
const SESSIONS_PER_SELECT: usize = 256;

fn session_from_row(row: &AnyRow) -> Result<Session> {
    Ok(Session {
        session_id: get(row, "session_id")?,
        participant_id: get(row, "participant_id")?,
        protocol: get(row, "protocol")?,
        status: get(row, "status")?,
        created_at: get(row, "created_at")?,
    })
}

/// The sessions of `ids` (distinct) that exist, by id: the read-audit worker's select, in the
/// transaction of the reads' audit rows.
pub(super) async fn select_sessions(
    conn: &mut AnyConnection,
    ids: &[&str],
) -> Result<HashMap<String, Session>> {
    let mut found = HashMap::with_capacity(ids.len());
    for chunk in ids.chunks(SESSIONS_PER_SELECT) {
        let marks: Vec<String> = (1..=chunk.len()).map(|i| format!("${i}")).collect();
        let sql = format!(
            concat!(
                "SELECT ",
                session_columns!(),
                " FROM sessions WHERE session_id IN ({})"
            ),
            marks.join(", ")
        );
        let mut q = sqlx::query(&sql);
        for id in chunk {
            q = q.bind(*id);
        }
        for row in q.fetch_all(&mut *conn).await.map_err(db)? {
            let s = session_from_row(&row)?;
            found.insert(s.session_id.clone(), s);
        }
    }
    Ok(found)
}

impl Create for Session {
    type Record = Session;
    const KIND: Kind<Self> = Kind {
        name: "session",
        action: "create_session",
        entity: "session",
        digest_sql: "SELECT digest FROM sessions WHERE session_id = $1",
        validate: validate::session,
        digest: digest::session,
    };

    fn keys(&self) -> (&str, Option<Parent<'_>>) {
        (&self.session_id, Some(PARTICIPANT.of(&self.participant_id)))
    }

    /// The stored status may have moved on since; the repeat returns it as it is.
    async fn repeat(&self, conn: &mut AnyConnection) -> Result<Session> {
        stored(conn, self, SELECT_SESSION, session_from_row).await
    }

    async fn insert(&self, conn: &mut AnyConnection, digest: &str) -> Result<Session> {
        let created_at: String = sqlx::query_scalar(
            "INSERT INTO sessions (session_id, participant_id, protocol, status, digest)
             VALUES ($1, $2, $3, 'open', $4) RETURNING created_at",
        )
        .bind(&self.session_id)
        .bind(&self.participant_id)
        .bind(&self.protocol)
        .bind(digest)
        .fetch_one(conn)
        .await
        .map_err(db)?;
        Ok(Session {
            status: "open".into(),
            created_at,
            ..self.clone()
        })
    }

    fn log_created(&self, caller: &Caller) {
        info!(session_id = %self.session_id, participant_id = %self.participant_id,
            protocol = %self.protocol, actor = %caller.actor, "session opened");
    }
}

impl Store {
    /// Opens a session for an enrolled participant (status "open").
    pub async fn create_session(&self, caller: &Caller, s: &Session) -> Result<Stored<Session>> {
        self.create(caller, s).await
    }

    /// Reads one session (audited; read in the transaction of its audit row).
    pub async fn get_session(&self, caller: &Caller, id: &str) -> Result<Session> {
        self.audit_session_reads(caller, &[id])
            .await?
            .pop()
            .flatten()
            .ok_or_else(|| Error::not_found("session", id))
    }

    /// Reads several sessions, each id audited as one read (an id given twice is two
    /// reads): the sessions found, each once in the order of its first id, and the ids that
    /// name no session, each once.
    pub async fn get_sessions(
        &self,
        caller: &Caller,
        ids: &[String],
    ) -> Result<(Vec<Session>, Vec<String>)> {
        if ids.is_empty() {
            return Err(Error::invalid(
                "session_ids",
                "[]",
                "must name at least one session",
            ));
        }
        if ids.len() > MAX_SESSIONS_PER_READ {
            return Err(Error::invalid(
                "session_ids",
                format!("{} ids", ids.len()),
                &format!("at most {MAX_SESSIONS_PER_READ} per call"),
            ));
        }
        for id in ids {
            dyad_kit::validate::client_id("session_ids", id)?;
        }
        let ids: Vec<&str> = ids.iter().map(String::as_str).collect();
        let read = self.audit_session_reads(caller, &ids).await?;
        let mut seen = std::collections::HashSet::new();
        let mut sessions = Vec::new();
        let mut missing = Vec::new();
        for (id, session) in ids.into_iter().zip(read) {
            if !seen.insert(id) {
                continue;
            }
            match session {
                Some(s) => sessions.push(s),
                None => missing.push(id.to_string()),
            }
        }
        Ok((sessions, missing))
    }

    /// Every session, or those of one participant, oldest first (audited).
    pub async fn list_sessions(
        &self,
        caller: &Caller,
        participant_id: Option<&str>,
    ) -> Result<Vec<Session>> {
        let access = match participant_id {
            Some(pid) => Access::new("list_sessions", "participant", pid),
            None => Access::new("list_sessions", "session", ALL),
        };
        self.audit_read(caller, access).await?;
        let rows = match participant_id {
            Some(pid) => {
                require_exists(&self.pool, PARTICIPANT, pid).await?;
                sqlx::query(concat!(
                    "SELECT ",
                    session_columns!(),
                    " FROM sessions WHERE participant_id = $1 ORDER BY created_at, rowid"
                ))
                .bind(pid)
                .fetch_all(&self.pool)
                .await
            }
            None => {
                sqlx::query(concat!(
                    "SELECT ",
                    session_columns!(),
                    " FROM sessions ORDER BY created_at, rowid"
                ))
                .fetch_all(&self.pool)
                .await
            }
        }
        .map_err(db)?;
        rows.iter().map(session_from_row).collect()
    }

    /// Sets a session's status. Setting the status it already has writes nothing.
    pub async fn update_session_status(
        &self,
        caller: &Caller,
        session_id: &str,
        status: &str,
    ) -> Result<Session> {
        validate::session_status(session_id, status)?;
        let mut tx = self.begin_write().await?;
        let mut session = require_by_key(
            tx.conn(),
            SELECT_SESSION,
            "session",
            session_id,
            session_from_row,
        )
        .await?;
        if session.status == status {
            return Ok(session);
        }
        sqlx::query("UPDATE sessions SET status = $1 WHERE session_id = $2")
            .bind(status)
            .bind(session_id)
            .execute(tx.conn())
            .await
            .map_err(db)?;
        audit::write(
            tx.conn(),
            caller,
            "update_session_status",
            "session",
            session_id,
        )
        .await?;
        tx.commit().await?;

        info!(session_id = %session_id, from = %session.status, to = %status,
            actor = %caller.actor, "session status changed");
        status.clone_into(&mut session.status);
        Ok(session)
    }
}
