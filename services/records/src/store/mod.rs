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

use std::path::Path;
use std::sync::Arc;

use dyad_kit::Result;
use sqlx::sqlite::{SqliteConnection, SqlitePool};
use sqlx::{Sqlite, Transaction};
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
mod rows;
mod scores;
mod sessions;
mod trials;

pub use crate::model::Stored;
pub use audit::{ALL, Access};
pub use calibrations::CalibrationScope;
pub use export::{ExportScope, ExportWhat};
pub use scores::ScoreScope;

use rows::db;

// A write waits `dyad_kit::sqlite::BUSY_TIMEOUT` for another process's write lock before
// failing UNAVAILABLE; writers inside this process queue on [`Store::write_lock`] instead and
// never hit it.
/// Connections in the pool: WAL lets readers run beside the one writer; the machine has 2 cores.
const MAX_CONNECTIONS: u32 = 4;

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

/// The records database. Cheap to clone; clones share the pool and the write queue.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
    /// Serializes this process's writers in arrival order, so they wait in a fair queue
    /// instead of polling SQLite's lock inside the busy timeout (which a burst of large trials
    /// could exhaust). BEGIN IMMEDIATE and the busy timeout still guard against other
    /// processes (an export tool, a second server) opening the same file.
    write_lock: Arc<Mutex<()>>,
    /// Where reads are audited before they are answered ([`audit`]).
    read_audit: audit::ReadAudit,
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
        let pool = dyad_kit::sqlite::open(path, "records", migrations::MIGRATIONS, MAX_CONNECTIONS)
            .await?;
        info!(path = %path.display(), "records database open");
        let write_lock = Arc::new(Mutex::new(()));
        Ok(Store {
            read_audit: audit::ReadAudit::start(pool.clone(), write_lock.clone()),
            pool,
            write_lock,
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

    /// The pool, for tests that inspect the database directly.
    #[cfg(test)]
    pub(crate) fn pool(&self) -> &SqlitePool {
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
