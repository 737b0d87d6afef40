//! The records store: participants, assessments, sessions, trials with their series, scores
//! and the audit log, in one SQLite file.
//!
//! Every write is one `BEGIN IMMEDIATE` transaction that also writes its audit row, so a
//! record is never stored without its audit entry nor audited without being stored. Every
//! create is idempotent on its client-chosen id (see [`crate::digest`]): a repeat with the
//! same content returns the stored record and writes nothing (no row, no audit entry, since
//! nothing changed); the same id with other content is ALREADY_EXISTS. Requests are
//! validated ([`crate::validate`]) before the transaction opens, so a refused request writes
//! nothing.

use std::borrow::Cow;
use std::future::Future;
use std::path::Path;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use dyad_kit::auth::Caller;
use dyad_kit::{Error, Result};
use dyad_proto::common::v1 as common;
use dyad_proto::records::v1 as pb;
use sqlx::error::BoxDynError;
use sqlx::migrate::{Migration, MigrationSource, MigrationType, Migrator};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteConnection, SqliteJournalMode, SqlitePool, SqlitePoolOptions,
    SqliteRow, SqliteSynchronous,
};
use sqlx::{Row, Sqlite, Transaction};
use tokio::sync::{Mutex, OwnedMutexGuard};
use tracing::info;

use crate::{digest, validate};

/// How long a write waits for another process's write lock before failing UNAVAILABLE.
/// Writers inside this process queue on [`Store::write_lock`] instead and never hit it.
const BUSY_TIMEOUT: Duration = Duration::from_secs(5);
/// Connections in the pool: WAL lets readers run beside the one writer; the machine has 2 cores.
const MAX_CONNECTIONS: u32 = 4;
/// ListAudit's default and largest page (records.proto).
const AUDIT_DEFAULT_LIMIT: u32 = 100;
const AUDIT_MAX_LIMIT: u32 = 10_000;

/// The migrations of `migrations/records/`, embedded in the binary, in version order.
///
/// `sqlx::migrate!` would embed them too, but it lives in sqlx's proc-macro crate, which the
/// workspace keeps out of the build (it would compile SQLite a second time for the host).
/// `Migration::new` computes the same checksums the macro does, so switching later is
/// seamless. The test `embedded_migrations_match_the_directory` keeps this list in step with
/// the files.
const MIGRATIONS: &[(i64, &str, &str)] = &[(
    1,
    "init",
    include_str!("../../../migrations/records/0001_init.sql"),
)];

#[derive(Debug)]
struct EmbeddedMigrations;

impl MigrationSource<'static> for EmbeddedMigrations {
    fn resolve(
        self,
    ) -> Pin<Box<dyn Future<Output = std::result::Result<Vec<Migration>, BoxDynError>> + Send>>
    {
        let migrations = MIGRATIONS
            .iter()
            .map(|&(version, description, sql)| {
                Migration::new(
                    version,
                    Cow::Borrowed(description),
                    MigrationType::Simple,
                    Cow::Borrowed(sql),
                    sql.starts_with("-- no-transaction"),
                )
            })
            .collect();
        Box::pin(async move { Ok(migrations) })
    }
}

/// A record a create call returns, and whether this call stored it.
#[derive(Debug, Clone, PartialEq)]
pub struct Stored<T> {
    pub record: T,
    /// False for an idempotent repeat: the record was already stored with this content.
    pub created: bool,
}

/// Which scores to list.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScoreScope<'a> {
    /// The scores of one trial.
    Trial(&'a str),
    /// The scores of every trial of a session.
    Session(&'a str),
}

/// The records database. Cheap to clone; clones share the pool and the write queue.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
    /// Serializes this process's writers in arrival order, so they wait in a fair queue
    /// instead of polling SQLite's lock inside the busy timeout (which a burst of large trials
    /// could exhaust). BEGIN IMMEDIATE and the busy timeout still guard against other
    /// processes (an export tool, a second server) opening the same file.
    write_lock: Arc<Mutex<()>>,
}

/// One write transaction: rolled back unless committed, including when the request's future
/// is dropped mid-write (client gone, deadline passed). Fields drop in order, so the rollback
/// is issued before the next writer of this process is let in.
struct WriteTx {
    tx: Transaction<'static, Sqlite>,
    _queue: OwnedMutexGuard<()>,
}

impl WriteTx {
    fn conn(&mut self) -> &mut SqliteConnection {
        &mut self.tx
    }

    async fn commit(self) -> Result<()> {
        self.tx.commit().await.map_err(db)
    }
}

impl Store {
    /// Opens (creating if missing, parent directory included) the database at `path` and
    /// brings its schema up to date.
    pub async fn open(path: &Path) -> anyhow::Result<Store> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create directory {}", dir.display()))?;
        }
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            // WAL: readers never block the writer, and a commit is one sequential append.
            .journal_mode(SqliteJournalMode::Wal)
            // FULL, not NORMAL: in WAL mode NORMAL skips the fsync at commit, so a power loss
            // can drop the last transactions even though the caller was told they were stored.
            // This is health data, a trial cannot be re-recorded, and writes are few (about one
            // per trial), so one fsync per commit costs nothing that matters.
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(BUSY_TIMEOUT)
            // Foreign keys are off by default in SQLite; every parent check and the
            // per-participant cascade rely on them.
            .foreign_keys(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(MAX_CONNECTIONS)
            .connect_with(options)
            .await
            .with_context(|| format!("cannot open records database {}", path.display()))?;
        let migrator = Migrator::new(EmbeddedMigrations).await?;
        migrator
            .run(&pool)
            .await
            .with_context(|| format!("cannot migrate records database {}", path.display()))?;
        info!(path = %path.display(), "records database open");
        Ok(Store {
            pool,
            write_lock: Arc::new(Mutex::new(())),
        })
    }

    /// Waits for this process's turn to write, then opens an IMMEDIATE transaction: the write
    /// lock is taken at BEGIN, so two writers never both read, then both try to upgrade and
    /// one fails with SQLITE_BUSY mid-transaction (which busy_timeout cannot retry).
    async fn begin_write(&self) -> Result<WriteTx> {
        let queue = self.write_lock.clone().lock_owned().await;
        let tx = self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(db)?;
        Ok(WriteTx { tx, _queue: queue })
    }

    /// Closes the pool, waiting for connections to finish (tests reopen the file after this).
    pub async fn close(&self) {
        self.pool.close().await;
    }

    // ---- participants ----------------------------------------------------------------------

    /// Enrols a participant.
    pub async fn create_participant(
        &self,
        caller: &Caller,
        p: &pb::Participant,
    ) -> Result<Stored<pb::Participant>> {
        validate::participant(p)?;
        let digest = digest::participant(p);
        let id = p.participant_id.as_str();
        let mut tx = self.begin_write().await?;

        let select = "SELECT digest FROM participants WHERE participant_id = ?";
        if repeat_of(tx.conn(), select, id, &digest, "participant", |_| Ok(()))
            .await?
            .is_some()
        {
            drop(tx);
            return Ok(Stored {
                record: self.get_participant(id).await?,
                created: false,
            });
        }
        let code_taken = sqlx::query("SELECT 1 FROM participants WHERE code = ?")
            .bind(&p.code)
            .fetch_optional(tx.conn())
            .await
            .map_err(db)?;
        if code_taken.is_some() {
            return Err(Error::AlreadyExists(format!(
                "code {:?} is already enrolled under another participant id",
                p.code
            )));
        }

        let created_at: String = sqlx::query_scalar(
            "INSERT INTO participants (participant_id, code, age, sex, dominant_hand,
                 affected_side, years_since_stroke, grp, digest)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING created_at",
        )
        .bind(id)
        .bind(&p.code)
        .bind(i64::from(p.age))
        .bind(&p.sex)
        .bind(side_name(p.dominant_hand)?)
        .bind(side_name(p.affected_side)?)
        .bind(p.years_since_stroke)
        .bind(group_name(p.group)?)
        .bind(&digest)
        .fetch_one(tx.conn())
        .await
        .map_err(db)?;
        audit(tx.conn(), caller, "create_participant", "participant", id).await?;
        tx.commit().await?;

        info!(participant_id = %id, actor = %caller.actor, "participant enrolled");
        Ok(Stored {
            record: pb::Participant {
                created_at,
                ..p.clone()
            },
            created: true,
        })
    }

    /// Reads one participant.
    pub async fn get_participant(&self, id: &str) -> Result<pb::Participant> {
        dyad_kit::validate::client_id("participant_id", id)?;
        let row = sqlx::query(
            "SELECT participant_id, code, age, sex, dominant_hand, affected_side,
                    years_since_stroke, grp, created_at
             FROM participants WHERE participant_id = ?",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await
        .map_err(db)?
        .ok_or_else(|| Error::not_found("participant", id))?;
        Ok(pb::Participant {
            participant_id: get(&row, "participant_id")?,
            code: get(&row, "code")?,
            age: get_u32(&row, "age")?,
            sex: get(&row, "sex")?,
            dominant_hand: stored_enum(&row, "dominant_hand", common::Side::from_str_name)? as i32,
            affected_side: stored_enum(&row, "affected_side", common::Side::from_str_name)? as i32,
            years_since_stroke: get(&row, "years_since_stroke")?,
            group: stored_enum(&row, "grp", common::Group::from_str_name)? as i32,
            created_at: get(&row, "created_at")?,
        })
    }

    async fn require_participant(&self, id: &str) -> Result<()> {
        dyad_kit::validate::client_id("participant_id", id)?;
        exists(
            &self.pool,
            "SELECT 1 FROM participants WHERE participant_id = ?",
            id,
        )
        .await?
        .then_some(())
        .ok_or_else(|| Error::not_found("participant", id))
    }

    // ---- clinical assessments --------------------------------------------------------------

    /// Records a clinical assessment of an enrolled participant.
    pub async fn record_assessment(
        &self,
        caller: &Caller,
        a: &pb::ClinicalAssessment,
    ) -> Result<Stored<pb::ClinicalAssessment>> {
        validate::assessment(a)?;
        let digest = digest::assessment(a);
        let id = a.assessment_id.as_str();
        let mut tx = self.begin_write().await?;

        let select = format!(
            "SELECT {ASSESSMENT_COLUMNS}, digest FROM clinical_assessments WHERE assessment_id = ?"
        );
        if let Some(record) = repeat_of(
            tx.conn(),
            &select,
            id,
            &digest,
            "assessment",
            assessment_from_row,
        )
        .await?
        {
            return Ok(Stored {
                record,
                created: false,
            });
        }
        if !exists(
            tx.conn(),
            "SELECT 1 FROM participants WHERE participant_id = ?",
            &a.participant_id,
        )
        .await?
        {
            return Err(Error::not_found("participant", &a.participant_id));
        }

        sqlx::query(
            "INSERT INTO clinical_assessments (assessment_id, participant_id, assessed_on,
                 ue_fma_total, ue_fma_arm, knee_to_nose_left_s, knee_to_nose_right_s, digest)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(id)
        .bind(&a.participant_id)
        .bind(&a.assessed_on)
        .bind(i64::from(a.ue_fma_total))
        .bind(i64::from(a.ue_fma_arm))
        .bind(a.knee_to_nose_left_s)
        .bind(a.knee_to_nose_right_s)
        .bind(&digest)
        .execute(tx.conn())
        .await
        .map_err(db)?;
        audit(
            tx.conn(),
            caller,
            "record_assessment",
            "clinical_assessment",
            id,
        )
        .await?;
        tx.commit().await?;

        info!(assessment_id = %id, participant_id = %a.participant_id, actor = %caller.actor,
            "clinical assessment recorded");
        Ok(Stored {
            record: a.clone(),
            created: true,
        })
    }

    /// A participant's assessments, oldest first (by date assessed, then by recording order).
    pub async fn list_assessments(
        &self,
        participant_id: &str,
    ) -> Result<Vec<pb::ClinicalAssessment>> {
        self.require_participant(participant_id).await?;
        let rows = sqlx::query(&format!(
            "SELECT {ASSESSMENT_COLUMNS} FROM clinical_assessments WHERE participant_id = ?
             ORDER BY assessed_on, created_at, rowid"
        ))
        .bind(participant_id)
        .fetch_all(&self.pool)
        .await
        .map_err(db)?;
        rows.iter().map(assessment_from_row).collect()
    }

    // ---- sessions --------------------------------------------------------------------------

    /// Opens a session for an enrolled participant (status "open").
    pub async fn create_session(
        &self,
        caller: &Caller,
        s: &pb::Session,
    ) -> Result<Stored<pb::Session>> {
        validate::session(s)?;
        let digest = digest::session(s);
        let id = s.session_id.as_str();
        let mut tx = self.begin_write().await?;

        let select = format!("SELECT {SESSION_COLUMNS}, digest FROM sessions WHERE session_id = ?");
        if let Some(record) =
            repeat_of(tx.conn(), &select, id, &digest, "session", session_from_row).await?
        {
            // The stored status may have moved on since; the repeat returns it as it is.
            return Ok(Stored {
                record,
                created: false,
            });
        }
        if !exists(
            tx.conn(),
            "SELECT 1 FROM participants WHERE participant_id = ?",
            &s.participant_id,
        )
        .await?
        {
            return Err(Error::not_found("participant", &s.participant_id));
        }

        let created_at: String = sqlx::query_scalar(
            "INSERT INTO sessions (session_id, participant_id, protocol, status, digest)
             VALUES (?, ?, ?, 'open', ?) RETURNING created_at",
        )
        .bind(id)
        .bind(&s.participant_id)
        .bind(&s.protocol)
        .bind(&digest)
        .fetch_one(tx.conn())
        .await
        .map_err(db)?;
        audit(tx.conn(), caller, "create_session", "session", id).await?;
        tx.commit().await?;

        info!(session_id = %id, participant_id = %s.participant_id, protocol = %s.protocol,
            actor = %caller.actor, "session opened");
        let record = pb::Session {
            status: "open".into(),
            created_at,
            ..s.clone()
        };
        Ok(Stored {
            record,
            created: true,
        })
    }

    /// Reads one session.
    pub async fn get_session(&self, id: &str) -> Result<pb::Session> {
        dyad_kit::validate::client_id("session_id", id)?;
        let row = sqlx::query(&format!(
            "SELECT {SESSION_COLUMNS} FROM sessions WHERE session_id = ?"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await
        .map_err(db)?
        .ok_or_else(|| Error::not_found("session", id))?;
        session_from_row(&row)
    }

    /// Every session, or those of one participant, oldest first.
    pub async fn list_sessions(&self, participant_id: Option<&str>) -> Result<Vec<pb::Session>> {
        let rows = match participant_id {
            Some(pid) => {
                self.require_participant(pid).await?;
                sqlx::query(&format!(
                    "SELECT {SESSION_COLUMNS} FROM sessions WHERE participant_id = ?
                     ORDER BY created_at, rowid"
                ))
                .bind(pid)
                .fetch_all(&self.pool)
                .await
            }
            None => {
                sqlx::query(&format!(
                    "SELECT {SESSION_COLUMNS} FROM sessions ORDER BY created_at, rowid"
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
        r: &pb::UpdateSessionStatusRequest,
    ) -> Result<pb::Session> {
        validate::session_status(r)?;
        let id = r.session_id.as_str();
        let mut tx = self.begin_write().await?;
        let row = sqlx::query(&format!(
            "SELECT {SESSION_COLUMNS} FROM sessions WHERE session_id = ?"
        ))
        .bind(id)
        .fetch_optional(tx.conn())
        .await
        .map_err(db)?
        .ok_or_else(|| Error::not_found("session", id))?;
        let mut session = session_from_row(&row)?;
        if session.status == r.status {
            return Ok(session);
        }
        sqlx::query("UPDATE sessions SET status = ? WHERE session_id = ?")
            .bind(&r.status)
            .bind(id)
            .execute(tx.conn())
            .await
            .map_err(db)?;
        audit(tx.conn(), caller, "update_session_status", "session", id).await?;
        tx.commit().await?;

        info!(session_id = %id, from = %session.status, to = %r.status, actor = %caller.actor,
            "session status changed");
        session.status.clone_from(&r.status);
        Ok(session)
    }

    // ---- trials ----------------------------------------------------------------------------

    /// Stores a trial and its series in one transaction. `samples` in the answer is the
    /// number of samples per channel.
    pub async fn store_trial(&self, caller: &Caller, t: &pb::Trial) -> Result<pb::TrialRef> {
        let n_samples = validate::trial(t)?;
        // Validation guarantees both are present; the errors below cannot fire.
        let (Some(c), Some(series)) = (t.conditions.as_ref(), t.series.as_ref()) else {
            return Err(Error::internal(
                "validated trial lost its conditions or series",
            ));
        };
        let digest = digest::trial(t);
        let id = t.trial_id.as_str();
        let samples = u64::try_from(n_samples).map_err(Error::internal)?;
        let mut tx = self.begin_write().await?;

        let select = "SELECT digest FROM trials WHERE trial_id = ?";
        if repeat_of(tx.conn(), select, id, &digest, "trial", |_| Ok(()))
            .await?
            .is_some()
        {
            // Equal digests mean an identical series, hence the same sample count.
            return Ok(pb::TrialRef {
                trial_id: id.to_string(),
                samples,
                created: false,
            });
        }
        if !exists(
            tx.conn(),
            "SELECT 1 FROM sessions WHERE session_id = ?",
            &t.session_id,
        )
        .await?
        {
            return Err(Error::not_found("session", &t.session_id));
        }
        let ordinal_holder: Option<String> =
            sqlx::query_scalar("SELECT trial_id FROM trials WHERE session_id = ? AND ordinal = ?")
                .bind(&t.session_id)
                .bind(i64::from(t.ordinal))
                .fetch_optional(tx.conn())
                .await
                .map_err(db)?;
        if let Some(other) = ordinal_holder {
            return Err(Error::AlreadyExists(format!(
                "ordinal {} of session {:?} is already used by trial {other:?}",
                t.ordinal, t.session_id
            )));
        }

        sqlx::query(
            "INSERT INTO trials (trial_id, session_id, ordinal, task, resonance_hz, haptics, ball,
                 side, arm_role, loading_fraction, duration_s, sample_rate_hz, start_time_s,
                 n_samples, status, excluded, exclusion_reason, config_json, seed, task_score, digest)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(id)
        .bind(&t.session_id)
        .bind(i64::from(t.ordinal))
        .bind(task_name(c.task)?)
        .bind(c.resonance_hz)
        .bind(c.haptics)
        .bind(ball_name(c.ball)?)
        .bind(side_name(c.side)?)
        .bind(arm_role_name(c.arm_role)?)
        .bind(c.loading_fraction)
        .bind(c.duration_s)
        .bind(series.sample_rate_hz)
        .bind(series.start_time_s)
        .bind(i64::try_from(n_samples).map_err(Error::internal)?)
        .bind(&t.status)
        .bind(t.excluded)
        .bind(&t.exclusion_reason)
        .bind(&t.config_json)
        .bind(t.seed.to_string())
        .bind(i64::from(t.task_score))
        .bind(&digest)
        .execute(tx.conn())
        .await
        .map_err(db)?;
        for (position, ch) in series.channels.iter().enumerate() {
            sqlx::query(
                "INSERT INTO trial_channels (trial_id, position, name, unit, data)
                 VALUES (?, ?, ?, ?, ?)",
            )
            .bind(id)
            .bind(i64::try_from(position).map_err(Error::internal)?)
            .bind(&ch.name)
            .bind(&ch.unit)
            .bind(encode_values(&ch.values))
            .execute(tx.conn())
            .await
            .map_err(db)?;
        }
        audit(tx.conn(), caller, "store_trial", "trial", id).await?;
        tx.commit().await?;

        info!(trial_id = %id, session_id = %t.session_id, ordinal = t.ordinal, samples,
            channels = series.channels.len(), actor = %caller.actor, "trial stored");
        Ok(pb::TrialRef {
            trial_id: id.to_string(),
            samples,
            created: true,
        })
    }

    /// Reads a trial with its series, channels in the order they were stored.
    pub async fn get_trial(&self, id: &str) -> Result<pb::Trial> {
        dyad_kit::validate::client_id("trial_id", id)?;
        // One read transaction, so the header and the channels are one snapshot.
        let mut tx = self.pool.begin().await.map_err(db)?;
        let row = sqlx::query(&format!(
            "SELECT {TRIAL_COLUMNS} FROM trials WHERE trial_id = ?"
        ))
        .bind(id)
        .fetch_optional(&mut *tx)
        .await
        .map_err(db)?
        .ok_or_else(|| Error::not_found("trial", id))?;
        let n_samples = usize::try_from(get::<i64>(&row, "n_samples")?).map_err(Error::internal)?;
        let channel_rows = sqlx::query(
            "SELECT name, unit, data FROM trial_channels WHERE trial_id = ? ORDER BY position",
        )
        .bind(id)
        .fetch_all(&mut *tx)
        .await
        .map_err(db)?;
        tx.rollback().await.map_err(db)?;

        let channels = channel_rows
            .iter()
            .map(|ch| {
                let name: String = get(ch, "name")?;
                let data: Vec<u8> = get(ch, "data")?;
                let values = decode_values(&data, n_samples).ok_or_else(|| {
                    Error::internal(format!(
                        "trial {id:?} channel {name:?}: {} bytes stored for {n_samples} samples",
                        data.len()
                    ))
                })?;
                Ok(common::Channel {
                    name,
                    unit: get(ch, "unit")?,
                    values,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let mut trial = trial_from_row(&row)?;
        trial.series = Some(common::TimeSeries {
            sample_rate_hz: get(&row, "sample_rate_hz")?,
            start_time_s: get(&row, "start_time_s")?,
            channels,
        });
        Ok(trial)
    }

    /// A session's trials without their series, in ordinal order.
    pub async fn list_trials(&self, session_id: &str) -> Result<Vec<pb::Trial>> {
        self.require_session(session_id).await?;
        let rows = sqlx::query(&format!(
            "SELECT {TRIAL_COLUMNS} FROM trials WHERE session_id = ? ORDER BY ordinal"
        ))
        .bind(session_id)
        .fetch_all(&self.pool)
        .await
        .map_err(db)?;
        rows.iter().map(trial_from_row).collect()
    }

    async fn require_session(&self, id: &str) -> Result<()> {
        dyad_kit::validate::client_id("session_id", id)?;
        exists(
            &self.pool,
            "SELECT 1 FROM sessions WHERE session_id = ?",
            id,
        )
        .await?
        .then_some(())
        .ok_or_else(|| Error::not_found("session", id))
    }

    // ---- scores ----------------------------------------------------------------------------

    /// Stores a score of a stored trial.
    pub async fn store_score(&self, caller: &Caller, s: &pb::Score) -> Result<Stored<pb::Score>> {
        validate::score(s)?;
        let digest = digest::score(s);
        let id = s.score_id.as_str();
        let mut tx = self.begin_write().await?;

        let select = format!("SELECT {SCORE_COLUMNS}, digest FROM scores WHERE score_id = ?");
        if let Some(record) =
            repeat_of(tx.conn(), &select, id, &digest, "score", score_from_row).await?
        {
            return Ok(Stored {
                record,
                created: false,
            });
        }
        if !exists(
            tx.conn(),
            "SELECT 1 FROM trials WHERE trial_id = ?",
            &s.trial_id,
        )
        .await?
        {
            return Err(Error::not_found("trial", &s.trial_id));
        }

        let created_at: String = sqlx::query_scalar(
            "INSERT INTO scores (score_id, trial_id, method, parameters_json, code_version,
                 energy_at_resonance, valid_seconds, excluded, exclusion_reason, metrics_json,
                 digest)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING created_at",
        )
        .bind(id)
        .bind(&s.trial_id)
        .bind(&s.method)
        .bind(&s.parameters_json)
        .bind(&s.code_version)
        .bind(s.energy_at_resonance)
        .bind(s.valid_seconds)
        .bind(s.excluded)
        .bind(&s.exclusion_reason)
        .bind(&s.metrics_json)
        .bind(&digest)
        .fetch_one(tx.conn())
        .await
        .map_err(db)?;
        audit(tx.conn(), caller, "store_score", "score", id).await?;
        tx.commit().await?;

        info!(score_id = %id, trial_id = %s.trial_id, method = %s.method,
            excluded = s.excluded, actor = %caller.actor, "score stored");
        Ok(Stored {
            record: pb::Score {
                created_at,
                ..s.clone()
            },
            created: true,
        })
    }

    /// The scores of a trial, or of every trial of a session (by trial ordinal, then in the
    /// order stored).
    pub async fn list_scores(&self, scope: ScoreScope<'_>) -> Result<Vec<pb::Score>> {
        let rows = match scope {
            ScoreScope::Trial(trial_id) => {
                dyad_kit::validate::client_id("trial_id", trial_id)?;
                if !exists(
                    &self.pool,
                    "SELECT 1 FROM trials WHERE trial_id = ?",
                    trial_id,
                )
                .await?
                {
                    return Err(Error::not_found("trial", trial_id));
                }
                sqlx::query(&format!(
                    "SELECT {SCORE_COLUMNS} FROM scores WHERE trial_id = ?
                     ORDER BY created_at, rowid"
                ))
                .bind(trial_id)
                .fetch_all(&self.pool)
                .await
            }
            ScoreScope::Session(session_id) => {
                self.require_session(session_id).await?;
                let columns = SCORE_COLUMNS
                    .split(", ")
                    .map(|c| format!("s.{c}"))
                    .collect::<Vec<_>>()
                    .join(", ");
                sqlx::query(&format!(
                    "SELECT {columns} FROM scores s JOIN trials t ON t.trial_id = s.trial_id
                     WHERE t.session_id = ? ORDER BY t.ordinal, s.created_at, s.rowid"
                ))
                .bind(session_id)
                .fetch_all(&self.pool)
                .await
            }
        }
        .map_err(db)?;
        rows.iter().map(score_from_row).collect()
    }

    // ---- audit -----------------------------------------------------------------------------

    /// The newest audit entries first; `limit` 0 means 100, and more than 10000 is capped.
    pub async fn list_audit(&self, limit: u32) -> Result<Vec<pb::AuditEntry>> {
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
        rows.iter()
            .map(|r| {
                Ok(pb::AuditEntry {
                    id: get(r, "id")?,
                    at: get(r, "at")?,
                    actor: get(r, "actor")?,
                    role: get(r, "role")?,
                    action: get(r, "action")?,
                    entity: get(r, "entity")?,
                    entity_id: get(r, "entity_id")?,
                })
            })
            .collect()
    }

    /// The pool, for tests that inspect the database directly.
    #[cfg(test)]
    pub(crate) fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    /// Rows in one of the store's tables (tests check that refused requests write nothing).
    #[cfg(test)]
    pub(crate) async fn count_rows(&self, table: &str) -> i64 {
        const TABLES: [&str; 8] = [
            "participants",
            "clinical_assessments",
            "sessions",
            "calibrations",
            "trials",
            "trial_channels",
            "scores",
            "audit_log",
        ];
        assert!(TABLES.contains(&table), "unknown table {table}");
        sqlx::query_scalar(&format!("SELECT count(*) FROM {table}"))
            .fetch_one(&self.pool)
            .await
            .expect("count rows")
    }
}

// ---- helpers -------------------------------------------------------------------------------

const ASSESSMENT_COLUMNS: &str = "assessment_id, participant_id, assessed_on, ue_fma_total, \
     ue_fma_arm, knee_to_nose_left_s, knee_to_nose_right_s";
const SESSION_COLUMNS: &str = "session_id, participant_id, protocol, status, created_at";
const TRIAL_COLUMNS: &str = "trial_id, session_id, ordinal, task, resonance_hz, haptics, ball, \
     side, arm_role, loading_fraction, duration_s, sample_rate_hz, start_time_s, n_samples, \
     status, excluded, exclusion_reason, config_json, seed, task_score, created_at";
const SCORE_COLUMNS: &str = "score_id, trial_id, method, parameters_json, code_version, \
     energy_at_resonance, valid_seconds, excluded, exclusion_reason, metrics_json, created_at";

/// Writes the audit row of a write, inside its transaction. Only pseudonymous ids go here.
async fn audit(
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

/// Whether `sql` (a `SELECT 1 ... WHERE key = ?`) finds a row.
async fn exists<'e, E>(executor: E, sql: &'static str, key: &str) -> Result<bool>
where
    E: sqlx::Executor<'e, Database = Sqlite>,
{
    let row = sqlx::query(sql)
        .bind(key)
        .fetch_optional(executor)
        .await
        .map_err(db)?;
    Ok(row.is_some())
}

/// The idempotency check of a create: `select` (which must return its `digest` and the
/// columns `from_row` reads) finds the stored record with this id. Same digest: the stored
/// record (an idempotent repeat); other digest: ALREADY_EXISTS; no row: `None`, it is new.
async fn repeat_of<T>(
    conn: &mut SqliteConnection,
    select: &str,
    id: &str,
    digest: &str,
    kind: &str,
    from_row: fn(&SqliteRow) -> Result<T>,
) -> Result<Option<T>> {
    let Some(row) = sqlx::query(select)
        .bind(id)
        .fetch_optional(conn)
        .await
        .map_err(db)?
    else {
        return Ok(None);
    };
    if get::<String>(&row, "digest")? == digest {
        from_row(&row).map(Some)
    } else {
        Err(conflict(kind, id))
    }
}

fn conflict(kind: &str, id: &str) -> Error {
    Error::AlreadyExists(format!(
        "{kind} {id:?} already exists with different content"
    ))
}

/// Maps a database failure onto the closed error enum. Lock contention that outlasted the
/// busy timeout is retryable; anything else is a bug or a broken disk, logged in full by
/// the conversion into a status and sent only as "internal error".
fn db(e: sqlx::Error) -> Error {
    let busy = match &e {
        // SQLITE_BUSY is 5; its extended codes keep 5 in the low byte.
        sqlx::Error::Database(d) => d
            .code()
            .and_then(|c| c.parse::<i32>().ok())
            .is_some_and(|c| c & 0xff == 5),
        sqlx::Error::PoolTimedOut => true,
        _ => false,
    };
    if busy {
        tracing::warn!(error = %e, "records database busy");
        Error::Unavailable("the records database is busy; retry".into())
    } else {
        Error::internal(format!("records database: {e}"))
    }
}

fn get<'r, T>(row: &'r SqliteRow, column: &str) -> Result<T>
where
    T: sqlx::Decode<'r, Sqlite> + sqlx::Type<Sqlite>,
{
    row.try_get(column).map_err(db)
}

fn get_u32(row: &SqliteRow, column: &str) -> Result<u32> {
    let v: i64 = get(row, column)?;
    u32::try_from(v).map_err(|_| Error::internal(format!("stored {column} = {v} is out of range")))
}

/// Reads an enum stored by its proto name.
fn stored_enum<E>(row: &SqliteRow, column: &str, parse: fn(&str) -> Option<E>) -> Result<E> {
    let name: String = get(row, column)?;
    parse(&name).ok_or_else(|| Error::internal(format!("stored {column} = {name:?} is not known")))
}

/// Proto names of enum values (validated before they get here, so the errors are bugs).
fn side_name(v: i32) -> Result<&'static str> {
    common::Side::try_from(v)
        .map(|e| e.as_str_name())
        .map_err(Error::internal)
}
fn group_name(v: i32) -> Result<&'static str> {
    common::Group::try_from(v)
        .map(|e| e.as_str_name())
        .map_err(Error::internal)
}
fn task_name(v: i32) -> Result<&'static str> {
    common::Task::try_from(v)
        .map(|e| e.as_str_name())
        .map_err(Error::internal)
}
fn ball_name(v: i32) -> Result<&'static str> {
    common::BallMotion::try_from(v)
        .map(|e| e.as_str_name())
        .map_err(Error::internal)
}
fn arm_role_name(v: i32) -> Result<&'static str> {
    common::ArmRole::try_from(v)
        .map(|e| e.as_str_name())
        .map_err(Error::internal)
}

/// Samples as little-endian IEEE 754 doubles: exact, bit for bit, NaN payloads and -0 included.
fn encode_values(values: &[f64]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(values.len() * 8);
    for v in values {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    bytes
}

/// The inverse of [`encode_values`]; `None` unless `data` holds exactly `n` values.
fn decode_values(data: &[u8], n: usize) -> Option<Vec<f64>> {
    if data.len() != n.checked_mul(8)? {
        return None;
    }
    data.chunks_exact(8)
        .map(|c| <[u8; 8]>::try_from(c).ok().map(f64::from_le_bytes))
        .collect()
}

fn assessment_from_row(row: &SqliteRow) -> Result<pb::ClinicalAssessment> {
    Ok(pb::ClinicalAssessment {
        assessment_id: get(row, "assessment_id")?,
        participant_id: get(row, "participant_id")?,
        assessed_on: get(row, "assessed_on")?,
        ue_fma_total: get_u32(row, "ue_fma_total")?,
        ue_fma_arm: get_u32(row, "ue_fma_arm")?,
        knee_to_nose_left_s: get(row, "knee_to_nose_left_s")?,
        knee_to_nose_right_s: get(row, "knee_to_nose_right_s")?,
    })
}

fn session_from_row(row: &SqliteRow) -> Result<pb::Session> {
    Ok(pb::Session {
        session_id: get(row, "session_id")?,
        participant_id: get(row, "participant_id")?,
        protocol: get(row, "protocol")?,
        status: get(row, "status")?,
        created_at: get(row, "created_at")?,
    })
}

/// A trial's header and conditions; the series is left unset.
fn trial_from_row(row: &SqliteRow) -> Result<pb::Trial> {
    let seed: String = get(row, "seed")?;
    Ok(pb::Trial {
        trial_id: get(row, "trial_id")?,
        session_id: get(row, "session_id")?,
        ordinal: get_u32(row, "ordinal")?,
        conditions: Some(common::TrialConditions {
            task: stored_enum(row, "task", common::Task::from_str_name)? as i32,
            resonance_hz: get(row, "resonance_hz")?,
            haptics: get(row, "haptics")?,
            ball: stored_enum(row, "ball", common::BallMotion::from_str_name)? as i32,
            side: stored_enum(row, "side", common::Side::from_str_name)? as i32,
            arm_role: stored_enum(row, "arm_role", common::ArmRole::from_str_name)? as i32,
            loading_fraction: get(row, "loading_fraction")?,
            duration_s: get(row, "duration_s")?,
        }),
        status: get(row, "status")?,
        excluded: get(row, "excluded")?,
        exclusion_reason: get(row, "exclusion_reason")?,
        series: None,
        config_json: get(row, "config_json")?,
        seed: seed
            .parse()
            .map_err(|_| Error::internal(format!("stored seed {seed:?} is not a u64")))?,
        task_score: get_u32(row, "task_score")?,
        created_at: get(row, "created_at")?,
    })
}

fn score_from_row(row: &SqliteRow) -> Result<pb::Score> {
    Ok(pb::Score {
        score_id: get(row, "score_id")?,
        trial_id: get(row, "trial_id")?,
        method: get(row, "method")?,
        parameters_json: get(row, "parameters_json")?,
        code_version: get(row, "code_version")?,
        energy_at_resonance: get(row, "energy_at_resonance")?,
        valid_seconds: get(row, "valid_seconds")?,
        excluded: get(row, "excluded")?,
        exclusion_reason: get(row, "exclusion_reason")?,
        metrics_json: get(row, "metrics_json")?,
        created_at: get(row, "created_at")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_round_trip_bit_for_bit() {
        let values = [
            0.0,
            -0.0,
            1.5,
            f64::MIN_POSITIVE,
            f64::MAX,
            -1e-300,
            123.456,
        ];
        let back = decode_values(&encode_values(&values), values.len()).expect("decodes");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back), bits(&values));
        assert_eq!(
            decode_values(&encode_values(&values), values.len() + 1),
            None
        );
        assert_eq!(decode_values(&[0u8; 7], 1), None);
    }

    #[test]
    fn embedded_migrations_match_the_directory() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../migrations/records");
        let mut on_disk: Vec<(i64, String, String)> = std::fs::read_dir(&dir)
            .expect("migrations directory")
            .map(|e| e.expect("directory entry").path())
            .filter(|p| p.extension().is_some_and(|x| x == "sql"))
            .map(|p| {
                let stem = p
                    .file_stem()
                    .and_then(|s| s.to_str())
                    .expect("utf-8 name")
                    .to_string();
                let (version, description) = stem.split_once('_').expect("NNNN_name.sql");
                let sql = std::fs::read_to_string(&p).expect("readable migration");
                (
                    version.parse().expect("numeric version"),
                    description.replace('_', " "),
                    sql,
                )
            })
            .collect();
        on_disk.sort();
        let embedded: Vec<(i64, String, String)> = MIGRATIONS
            .iter()
            .map(|&(v, d, sql)| (v, d.to_string(), sql.to_string()))
            .collect();
        assert_eq!(
            embedded, on_disk,
            "add every file of migrations/records to MIGRATIONS"
        );
    }
}
