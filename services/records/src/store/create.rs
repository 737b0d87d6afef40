//! The one idempotent create that the five create paths (participant, assessment, session,
//! trial, score) share. Each entity says what differs ([`Create`]); [`Store::create`] runs the
//! steps in one order for all:
//!
//! 1. validate the record ([`crate::validate`]), before anything is opened;
//! 2. digest it ([`crate::digest`]);
//! 3. wait for this process's turn and open the write transaction;
//! 4. repeat check on the client-chosen id: same digest, the stored record is returned and
//!    nothing is written (no row, no audit entry, since nothing changed); other digest,
//!    ALREADY_EXISTS;
//! 5. the parent must exist (NOT_FOUND naming it), and any other unique key must be free
//!    (ALREADY_EXISTS naming who holds it);
//! 6. insert, write the audit row, commit; a failure at any step rolls the whole
//!    transaction back, so nothing is half-written.

use dyad_kit::auth::Caller;
use dyad_kit::{Error, Result};
use sqlx::sqlite::SqliteConnection;

use super::rows::{db, exists};
use super::{Store, audit};
use crate::model::Stored;

/// A record that must exist before a child is created under it.
pub(super) struct Parent<'a> {
    /// Its kind, as NOT_FOUND names it ("participant").
    pub kind: &'static str,
    /// `SELECT 1 FROM <its table> WHERE <its id> = ?`.
    pub exists_sql: &'static str,
    pub id: &'a str,
}

/// What one kind of record brings to [`Store::create`].
pub(super) trait Create: Sync {
    /// What the create returns (the stored record, or a reference to it).
    type Record: Send;
    /// The kind, as ALREADY_EXISTS names it ("participant", "assessment").
    const KIND: &'static str;
    /// The audit row's action ("create_participant") and entity ("clinical_assessment").
    const ACTION: &'static str;
    const ENTITY: &'static str;
    /// `SELECT digest FROM <table> WHERE <id> = ?`.
    const DIGEST_SQL: &'static str;

    /// The request checks; INVALID_ARGUMENT naming the field.
    fn validate(&self) -> Result<()>;
    /// The idempotency digest.
    fn digest(&self) -> String;
    /// The client-chosen id.
    fn id(&self) -> &str;
    /// The parent that must exist, if any.
    fn parent(&self) -> Option<Parent<'_>>;

    /// Refuses a record whose other unique key (not the id) is already taken.
    async fn check_unique(&self, _conn: &mut SqliteConnection) -> Result<()> {
        Ok(())
    }
    /// The stored record of an idempotent repeat (same id, same digest).
    async fn repeat(&self, conn: &mut SqliteConnection) -> Result<Self::Record>;
    /// Inserts the record's rows (not the audit row) and returns it as stored.
    async fn insert(&self, conn: &mut SqliteConnection, digest: &str) -> Result<Self::Record>;
    /// The log line of a created record (ids only, never codes or details).
    fn log_created(&self, caller: &Caller);
}

impl Store {
    /// Creates `new`, or returns it as stored when this is an idempotent repeat.
    pub(super) async fn create<T: Create>(
        &self,
        caller: &Caller,
        new: &T,
    ) -> Result<Stored<T::Record>> {
        new.validate()?;
        let digest = new.digest();
        let id = new.id();
        let mut tx = self.begin_write().await?;

        let stored: Option<String> = sqlx::query_scalar(T::DIGEST_SQL)
            .bind(id)
            .fetch_optional(tx.conn())
            .await
            .map_err(db)?;
        match stored {
            Some(d) if d == digest => {
                return Ok(Stored {
                    record: new.repeat(tx.conn()).await?,
                    created: false,
                });
            }
            Some(_) => {
                return Err(Error::AlreadyExists(format!(
                    "{} {id:?} already exists with different content",
                    T::KIND
                )));
            }
            None => {}
        }
        if let Some(parent) = new.parent()
            && !exists(tx.conn(), parent.exists_sql, parent.id).await?
        {
            return Err(Error::not_found(parent.kind, parent.id));
        }
        new.check_unique(tx.conn()).await?;

        let record = new.insert(tx.conn(), &digest).await?;
        audit::write(tx.conn(), caller, T::ACTION, T::ENTITY, id).await?;
        tx.commit().await?;
        new.log_created(caller);
        Ok(Stored {
            record,
            created: true,
        })
    }
}
