//! The gateway's own SQLite store (`DATA_DIR/gateway.db`): sessions, their plans and their
//! done steps. Opened the one way every Dyad store is (`dyad_kit::sqlite`: WAL,
//! `synchronous=FULL` so a step reported done survives a power cut, busy timeout, foreign
//! keys, embedded migrations from `migrations/gateway/`).

use std::path::Path;

use dyad_kit::Error;
use dyad_proto::clinic::v1 as pb;
use prost::Message;
use sqlx::{Row, SqlitePool};

use crate::protocol::plan::Step;

/// The store's migrations, embedded (kept in step with `migrations/gateway/` by a test).
pub const MIGRATIONS: dyad_kit::sqlite::Migrations = &[(
    1,
    "init",
    include_str!("../../../migrations/gateway/0001_init.sql"),
)];

/// The database's file name in the data directory.
pub const DB_FILE: &str = "gateway.db";

/// The states of a session (thesis 2.2.5 and 3.4.3 give the steps; the rest is the clinic's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum State {
    Scheduled,
    Calibrating,
    Training,
    Running,
    Paused,
    OnBreak,
    Finished,
    Aborted,
}

impl State {
    pub const ALL: [State; 8] = [
        State::Scheduled,
        State::Calibrating,
        State::Training,
        State::Running,
        State::Paused,
        State::OnBreak,
        State::Finished,
        State::Aborted,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            State::Scheduled => "scheduled",
            State::Calibrating => "calibrating",
            State::Training => "training",
            State::Running => "running",
            State::Paused => "paused",
            State::OnBreak => "on_break",
            State::Finished => "finished",
            State::Aborted => "aborted",
        }
    }

    pub fn parse(s: &str) -> Option<State> {
        State::ALL.into_iter().find(|x| x.as_str() == s)
    }

    /// A runner is working through the plan (the device is in use).
    pub fn is_active(self) -> bool {
        matches!(
            self,
            State::Calibrating | State::Training | State::Running | State::OnBreak
        )
    }

    /// Nothing more will happen.
    pub fn is_terminal(self) -> bool {
        matches!(self, State::Finished | State::Aborted)
    }

    /// The session's status as records keeps it.
    pub fn records_status(self) -> &'static str {
        match self {
            State::Finished => "completed",
            State::Aborted => "aborted",
            _ => "open",
        }
    }
}

/// A stored session.
#[derive(Debug, Clone)]
pub struct SessionRow {
    pub session_id: String,
    pub participant_id: String,
    pub protocol: String,
    pub protocol_toml: String,
    pub visit: u32,
    pub seed: u64,
    pub device_id: String,
    pub wait_breaks: bool,
    pub window_hz: f64,
    pub deadline_s: f64,
    pub actor: String,
    pub role: String,
    pub group: i32,
    pub ue_fma: u32,
    pub plan: Vec<Step>,
    pub state: State,
    pub reason: String,
}

/// A done step.
#[derive(Debug, Clone)]
pub struct StepRow {
    pub step: u32,
    pub trial_row: Option<pb::TrialRow>,
    pub result_json: String,
}

#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
}

fn db(e: sqlx::Error) -> Error {
    Error::internal(format!("gateway store: {e}"))
}

impl Store {
    pub async fn open(path: &Path) -> anyhow::Result<Store> {
        let pool = dyad_kit::sqlite::open(path, "gateway", MIGRATIONS, 4).await?;
        Ok(Store { pool })
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// Stores a new session; false when one with this id already exists (left unchanged).
    pub async fn insert_session(&self, s: &SessionRow) -> Result<bool, Error> {
        let plan = serde_json::to_string(&s.plan).map_err(Error::internal)?;
        let r = sqlx::query(
            "INSERT INTO sessions (session_id, participant_id, protocol, protocol_toml, visit,
                 seed, device_id, wait_breaks, window_hz, deadline_s, actor, role,
                 participant_group, ue_fma, plan_json, state, reason)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)
             ON CONFLICT (session_id) DO NOTHING",
        )
        .bind(&s.session_id)
        .bind(&s.participant_id)
        .bind(&s.protocol)
        .bind(&s.protocol_toml)
        .bind(i64::from(s.visit))
        .bind(s.seed as i64)
        .bind(&s.device_id)
        .bind(s.wait_breaks)
        .bind(s.window_hz)
        .bind(s.deadline_s)
        .bind(&s.actor)
        .bind(&s.role)
        .bind(s.group)
        .bind(i64::from(s.ue_fma))
        .bind(plan)
        .bind(s.state.as_str())
        .bind(&s.reason)
        .execute(&self.pool)
        .await
        .map_err(db)?;
        Ok(r.rows_affected() == 1)
    }

    /// Deletes every session of `participant_id` with its steps, in one transaction;
    /// returns (sessions, steps) deleted.
    pub async fn delete_participant(&self, participant_id: &str) -> Result<(u64, u64), Error> {
        let mut tx = self.pool.begin().await.map_err(db)?;
        let steps = sqlx::query(
            "DELETE FROM session_steps WHERE session_id IN
                 (SELECT session_id FROM sessions WHERE participant_id = ?)",
        )
        .bind(participant_id)
        .execute(&mut *tx)
        .await
        .map_err(db)?
        .rows_affected();
        let sessions = sqlx::query("DELETE FROM sessions WHERE participant_id = ?")
            .bind(participant_id)
            .execute(&mut *tx)
            .await
            .map_err(db)?
            .rows_affected();
        tx.commit().await.map_err(db)?;
        Ok((sessions, steps))
    }

    /// Every stored session, oldest first.
    pub async fn sessions(&self) -> Result<Vec<SessionRow>, Error> {
        let rows = sqlx::query(
            "SELECT session_id, participant_id, protocol, protocol_toml, visit, seed, device_id,
                 wait_breaks, window_hz, deadline_s, actor, role, participant_group, ue_fma,
                 plan_json, state, reason
             FROM sessions ORDER BY created_at, session_id",
        )
        .fetch_all(&self.pool)
        .await
        .map_err(db)?;
        rows.iter().map(session_of).collect()
    }

    pub async fn set_state(&self, id: &str, state: State, reason: &str) -> Result<(), Error> {
        sqlx::query(
            "UPDATE sessions SET state = ?, reason = ?,
                 updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now')
             WHERE session_id = ?",
        )
        .bind(state.as_str())
        .bind(reason)
        .bind(id)
        .execute(&self.pool)
        .await
        .map_err(db)?;
        Ok(())
    }

    /// Marks a step done (a repeat of a done step changes nothing).
    pub async fn step_done(
        &self,
        id: &str,
        step: u32,
        kind: &str,
        row: Option<&pb::TrialRow>,
        result_json: &str,
    ) -> Result<(), Error> {
        sqlx::query(
            "INSERT INTO session_steps (session_id, step, kind, trial_id, trial_row, result_json)
             VALUES (?, ?, ?, ?, ?, ?)
             ON CONFLICT (session_id, step) DO NOTHING",
        )
        .bind(id)
        .bind(i64::from(step))
        .bind(kind)
        .bind(row.map(|r| r.trial_id.clone()))
        .bind(row.map(Message::encode_to_vec))
        .bind(result_json)
        .execute(&self.pool)
        .await
        .map_err(db)?;
        Ok(())
    }

    /// A session's done steps, in step order.
    pub async fn steps(&self, id: &str) -> Result<Vec<StepRow>, Error> {
        let rows = sqlx::query(
            "SELECT step, trial_row, result_json FROM session_steps
             WHERE session_id = ? ORDER BY step",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await
        .map_err(db)?;
        rows.iter()
            .map(|r| {
                let blob: Option<Vec<u8>> = r.try_get("trial_row").map_err(db)?;
                let trial_row = blob
                    .map(|b| pb::TrialRow::decode(b.as_slice()))
                    .transpose()
                    .map_err(Error::internal)?;
                Ok(StepRow {
                    step: r.try_get::<i64, _>("step").map_err(db)? as u32,
                    trial_row,
                    result_json: r.try_get("result_json").map_err(db)?,
                })
            })
            .collect()
    }
}

fn session_of(r: &sqlx::sqlite::SqliteRow) -> Result<SessionRow, Error> {
    let plan: String = r.try_get("plan_json").map_err(db)?;
    let state: String = r.try_get("state").map_err(db)?;
    Ok(SessionRow {
        session_id: r.try_get("session_id").map_err(db)?,
        participant_id: r.try_get("participant_id").map_err(db)?,
        protocol: r.try_get("protocol").map_err(db)?,
        protocol_toml: r.try_get("protocol_toml").map_err(db)?,
        visit: r.try_get::<i64, _>("visit").map_err(db)? as u32,
        seed: r.try_get::<i64, _>("seed").map_err(db)? as u64,
        device_id: r.try_get("device_id").map_err(db)?,
        wait_breaks: r.try_get("wait_breaks").map_err(db)?,
        window_hz: r.try_get("window_hz").map_err(db)?,
        deadline_s: r.try_get("deadline_s").map_err(db)?,
        actor: r.try_get("actor").map_err(db)?,
        role: r.try_get("role").map_err(db)?,
        group: r.try_get("participant_group").map_err(db)?,
        ue_fma: r.try_get::<i64, _>("ue_fma").map_err(db)? as u32,
        plan: serde_json::from_str(&plan).map_err(Error::internal)?,
        state: State::parse(&state)
            .ok_or_else(|| Error::internal(format!("gateway store: unknown state {state:?}")))?,
        reason: r.try_get("reason").map_err(db)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_migrations_match_the_directory() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../migrations/gateway");
        dyad_kit::sqlite::check_directory(&dir, MIGRATIONS).unwrap();
    }

    #[test]
    fn states_round_trip_their_names() {
        for s in State::ALL {
            assert_eq!(State::parse(s.as_str()), Some(s));
        }
        assert!(State::parse("sleeping").is_none());
    }
}
