//! The records store: participants, assessments, sessions, trials with their series, scores
//! and the audit log, in one SQLite file, one module per entity; it reads and writes the
//! domain types of [`crate::model`].
//!
//! Every write is one `BEGIN IMMEDIATE` transaction that also writes its audit row, so a
//! record is never stored without its audit entry nor audited without being stored. Every
//! create is idempotent on its client-chosen id (see [`crate::digest`]): a repeat with the
//! same content returns the stored record and writes nothing (no row, no audit entry, since
//! nothing changed); the same id with other content is ALREADY_EXISTS. Requests are
//! validated ([`crate::validate`]) before the transaction opens, so a refused request writes
//! nothing. The five creates share one helper, [`create`].

use std::future::Future;
use std::path::Path;
use std::pin::Pin;

use std::sync::Arc;

use dyad_kit::Result;
use sqlx::{Any, Transaction};
use sqlx::{AnyConnection, AnyPool};
use tokio::sync::{Mutex, OwnedMutexGuard};
use tracing::info;

mod assessments;
mod audit;
mod calibrations;
mod create;
mod erase;
pub mod export;
mod migrations;
mod participants;
mod postgres;
mod rows;
mod scores;
mod sessions;
mod trials;

pub use crate::model::Stored;
pub use audit::{ALL, Access};
pub use calibrations::CalibrationScope;
pub use export::{ExportScope, ExportWhat};
pub use scores::ScoreScope;
pub use sessions::MAX_SESSIONS_PER_READ;

use rows::db;

// A write waits `dyad_kit::sqlite::BUSY_TIMEOUT` for another process's write lock before
// failing UNAVAILABLE; writers inside this process queue on [`Store::write_lock`] instead and
// never hit it.
/// Connections in the pool: WAL lets readers run beside the one writer; the machine has 2 cores.
/// One of them is held by the read-audit worker ([`audit`]), so four serve everything else.
const MAX_CONNECTIONS: u32 = 5;

/// The store's tables (tests check that refused requests write nothing in any of them).
#[cfg(test)]
pub(crate) const TABLES: [&str; 8] = [
    "participants",
    "clinical_assessments",
    "sessions",
    "calibrations",
    "trials",
    "trial_channels",
    "scores",
    "audit_log",
];

/// The database engine a store runs on, chosen by its URL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// One file on this machine (`sqlite://PATH`, or a plain path): a lab workstation.
    Sqlite,
    /// A shared server (`postgres://...`): several records services, a hospital network.
    Postgres,
}

/// The records database. Cheap to clone; clones share the pool and the write queue.
///
/// The same queries run on SQLite and PostgreSQL through sqlx's `Any` driver: placeholders are
/// `$1, $2, ...` (both engines read them), flags are 0/1 integers, times are RFC 3339 text
/// written by the database, and the two schemas (`migrations/records`,
/// `migrations/records-postgres`) have the same tables and columns.
#[derive(Debug, Clone)]
pub struct Store {
    pool: AnyPool,
    backend: Backend,
    /// Serializes this process's writers in arrival order, so they wait in a fair queue
    /// instead of polling SQLite's lock inside the busy timeout (which a burst of large trials
    /// could exhaust). BEGIN IMMEDIATE and the busy timeout still guard against other
    /// processes (an export tool, a second server) opening the same file.
    write_lock: Arc<Mutex<()>>,
    /// Where reads are audited before they are answered ([`audit`]).
    read_audit: audit::ReadAudit,
}

use dyad_kit::db_url::Target;

fn parse_url(url: &str) -> anyhow::Result<Target> {
    dyad_kit::db_url::parse(url, "records")
}

/// Where a transaction can be opened: the pool (a connection is checked out for it and goes
/// back when the transaction ends) or a connection already held (the read-audit worker's).
trait Begin<'c> {
    /// Opens a transaction with `statement` (sqlx's own `BEGIN` when `None`).
    fn begin_tx(
        self,
        statement: Option<&'static str>,
    ) -> Pin<Box<dyn Future<Output = sqlx::Result<Transaction<'c, Any>>> + Send + 'c>>;
}

impl Begin<'static> for &AnyPool {
    fn begin_tx(
        self,
        statement: Option<&'static str>,
    ) -> Pin<Box<dyn Future<Output = sqlx::Result<Transaction<'static, Any>>> + Send + 'static>>
    {
        // A clone shares the pool; the transaction owns its checked-out connection.
        let pool = self.clone();
        Box::pin(async move {
            match statement {
                Some(s) => pool.begin_with(s).await,
                None => pool.begin().await,
            }
        })
    }
}

impl<'c> Begin<'c> for &'c mut AnyConnection {
    fn begin_tx(
        self,
        statement: Option<&'static str>,
    ) -> Pin<Box<dyn Future<Output = sqlx::Result<Transaction<'c, Any>>> + Send + 'c>> {
        use sqlx::Connection as _;
        match statement {
            Some(s) => self.begin_with(s),
            None => self.begin(),
        }
    }
}

/// Opens a write transaction on `on` (the pool or a held connection) that holds the
/// database's write lock from its first statement, so two writers never both read and then
/// both try to write.
///
/// SQLite: BEGIN IMMEDIATE takes the write lock at BEGIN (a deferred transaction that read
/// first and upgraded later could fail with SQLITE_BUSY mid-way, which busy_timeout cannot
/// retry). PostgreSQL: a transaction-scoped advisory lock does the same for every records
/// service sharing the database, so the check-then-insert of an idempotent create never
/// races another replica's; it is released at COMMIT or ROLLBACK.
async fn begin_immediate<'c>(on: impl Begin<'c>, backend: Backend) -> Result<Transaction<'c, Any>> {
    match backend {
        Backend::Sqlite => on.begin_tx(Some("BEGIN IMMEDIATE")).await.map_err(db),
        Backend::Postgres => {
            let mut tx = on.begin_tx(None).await.map_err(db)?;
            sqlx::query("SELECT pg_advisory_xact_lock($1)")
                .bind(postgres::WRITE_LOCK_KEY)
                .execute(&mut *tx)
                .await
                .map_err(db)?;
            Ok(tx)
        }
    }
}

/// One write transaction: rolled back unless committed, including when the request's future
/// is dropped mid-write (client gone, deadline passed). Fields drop in order, so the rollback
/// is issued before the next writer of this process is let in.
struct WriteTx {
    tx: Transaction<'static, Any>,
    _queue: OwnedMutexGuard<()>,
}

impl WriteTx {
    fn conn(&mut self) -> &mut AnyConnection {
        &mut self.tx
    }

    async fn commit(self) -> Result<()> {
        self.tx.commit().await.map_err(db)
    }
}

impl Store {
    /// Opens (creating if missing, parent directory included) the SQLite database at `path`
    /// and brings its schema up to date.
    pub async fn open(path: &Path) -> anyhow::Result<Store> {
        // The platform's one way to open a store's SQLite file: created with its directory,
        // WAL (which stays set in the file), and the migrations of `migrations/records`.
        let pool = dyad_kit::postgres::open_sqlite(
            path,
            "records",
            migrations::MIGRATIONS,
            MAX_CONNECTIONS,
        )
        .await?;
        info!(path = %path.display(), "records database open (SQLite)");
        Ok(Store::with_pool(pool, Backend::Sqlite))
    }

    /// Opens the database a URL names: `sqlite://PATH` (or a plain path) or
    /// `postgres://USER@HOST/DB` (`postgresql://` too; a socket directory as `?host=/dir`).
    /// A PostgreSQL database must exist; its schema is brought up to date.
    pub async fn connect(url: &str) -> anyhow::Result<Store> {
        match parse_url(url)? {
            Target::Sqlite(path) => Store::open(&path).await,
            Target::Postgres(url) => {
                let pool = postgres::open(&url, MAX_CONNECTIONS).await?;
                info!(url = %postgres::redacted(&url), "records database open (PostgreSQL)");
                Ok(Store::with_pool(pool, Backend::Postgres))
            }
        }
    }

    fn with_pool(pool: AnyPool, backend: Backend) -> Store {
        let write_lock = Arc::new(Mutex::new(()));
        Store {
            read_audit: audit::ReadAudit::start(pool.clone(), backend, write_lock.clone()),
            pool,
            backend,
            write_lock,
        }
    }

    /// The engine this store runs on.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Waits for this process's turn to write, then opens the write transaction
    /// ([`begin_immediate`]).
    async fn begin_write(&self) -> Result<WriteTx> {
        let queue = self.write_lock.clone().lock_owned().await;
        let tx = begin_immediate(&self.pool, self.backend).await?;
        Ok(WriteTx { tx, _queue: queue })
    }

    /// Closes the pool, waiting for connections to finish (tests reopen the file after this).
    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// The pool, for tests that inspect the database directly.
    #[cfg(test)]
    pub(crate) fn pool(&self) -> &AnyPool {
        &self.pool
    }

    /// Rows in one of the store's tables (tests check that refused requests write nothing).
    #[cfg(test)]
    pub(crate) async fn count_rows(&self, table: &str) -> i64 {
        assert!(TABLES.contains(&table), "unknown table {table}");
        sqlx::query_scalar(&format!("SELECT count(*) FROM {table}"))
            .fetch_one(&self.pool)
            .await
            .expect("count rows")
    }
}

#[cfg(test)]
mod url_tests {
    use super::*;

    #[test]
    fn urls_choose_the_engine() {
        assert_eq!(
            parse_url("/data/records.db").unwrap(),
            Target::Sqlite("/data/records.db".into())
        );
        assert_eq!(
            parse_url("sqlite:///data/records.db").unwrap(),
            Target::Sqlite("/data/records.db".into())
        );
        assert_eq!(
            parse_url("sqlite:records.db").unwrap(),
            Target::Sqlite("records.db".into())
        );
        for pg in [
            "postgres://u@h/db",
            "postgresql://u:p@h:5432/db?sslmode=disable",
        ] {
            assert_eq!(parse_url(pg).unwrap(), Target::Postgres(pg.into()));
        }
        let e = parse_url("mysql://u:secret@h/db").unwrap_err().to_string();
        assert!(e.contains("\"mysql\"") && !e.contains("secret"), "{e}");
        assert!(parse_url("sqlite://").is_err());
        assert!(parse_url("sqlite://x.db?mode=ro").is_err());
    }
}
