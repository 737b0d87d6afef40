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
use sqlx::AnyConnection;
use sqlx::any::AnyRow;

use super::rows::{ParentKind, db, exists, require_by_key};
use super::{Store, audit};
use crate::model::Stored;

impl ParentKind {
    /// The parent with this id.
    pub fn of(self, id: &str) -> Parent<'_> {
        Parent { kind: self, id }
    }
}

/// A record that must exist before a child is created under it.
pub(super) struct Parent<'a> {
    kind: ParentKind,
    id: &'a str,
}

/// The fixed facts of one kind of record.
pub(super) struct Kind<T> {
    /// As ALREADY_EXISTS names it ("assessment").
    pub name: &'static str,
    /// The audit row's action ("record_assessment") and entity ("clinical_assessment").
    pub action: &'static str,
    pub entity: &'static str,
    /// `SELECT digest FROM <table> WHERE <id> = $1`.
    pub digest_sql: &'static str,
    /// The checks of [`crate::validate`] (INVALID_ARGUMENT naming the field).
    pub validate: fn(&T) -> Result<()>,
    /// The idempotency digest of [`crate::digest`].
    pub digest: fn(&T) -> String,
}

/// What one kind of record brings to [`Store::create`].
pub(super) trait Create: Sync + Sized {
    /// What the create returns (the stored record, or a reference to it).
    type Record: Send;
    const KIND: Kind<Self>;

    /// The client-chosen id, and the parent that must exist (if any).
    fn keys(&self) -> (&str, Option<Parent<'_>>);
    /// Refuses a record whose other unique key (not the id) is already taken.
    async fn check_unique(&self, _conn: &mut AnyConnection) -> Result<()> {
        Ok(())
    }
    /// The stored record of an idempotent repeat (same id, same digest).
    async fn repeat(&self, conn: &mut AnyConnection) -> Result<Self::Record>;
    /// Inserts the record's rows (not the audit row) and returns it as stored.
    async fn insert(&self, conn: &mut AnyConnection, digest: &str) -> Result<Self::Record>;
    /// The log line of a created record (ids only, never codes or details).
    fn log_created(&self, caller: &Caller);
}

/// The stored record `select` (a `SELECT ... WHERE <id> = $1`) finds under `new`'s id: what
/// a repeat of `new` returns.
pub(super) async fn stored<T: Create, R>(
    conn: &mut AnyConnection,
    new: &T,
    select: &str,
    from_row: fn(&AnyRow) -> Result<R>,
) -> Result<R> {
    require_by_key(conn, select, T::KIND.name, new.keys().0, from_row).await
}

impl Store {
    /// Creates `new`, or returns it as stored when this is an idempotent repeat.
    pub(super) async fn create<T: Create>(
        &self,
        caller: &Caller,
        new: &T,
    ) -> Result<Stored<T::Record>> {
        let kind = &T::KIND;
        (kind.validate)(new)?;
        let digest = (kind.digest)(new);
        let (id, parent) = new.keys();
        let mut tx = self.begin_write().await?;

        let stored: Option<String> = sqlx::query_scalar(kind.digest_sql)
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
                    kind.name
                )));
            }
            None => {}
        }
        if let Some(p) = parent
            && !exists(tx.conn(), p.kind.exists_sql, p.id).await?
        {
            return Err(Error::not_found(p.kind.name, p.id));
        }
        new.check_unique(tx.conn()).await?;

        let record = new.insert(tx.conn(), &digest).await?;
        audit::write(tx.conn(), caller, kind.action, kind.entity, id).await?;
        tx.commit().await?;
        new.log_created(caller);
        Ok(Stored {
            record,
            created: true,
        })
    }
}
