//! The audit log: one row per write, in the write's own transaction, and one row per read of
//! participant data, holding pseudonymous ids only (never a code or a participant detail).
//!
//! Reads are audited before the data is read and answered only once their audit row is
//! durable: a read that cannot be audited is refused (UNAVAILABLE), never answered unaudited.
//! Read audit rows are group-committed: a worker takes every read waiting at that moment
//! (up to [`READ_BATCH`]) and writes them in one transaction, so a burst of reads shares one
//! disk sync instead of queueing one each behind the writers. The worker keeps one pooled
//! connection for this, and a read of sessions (the clinic's hot read) is also answered from
//! that transaction: the sessions are selected after their audit rows are inserted and handed
//! back once the commit is durable. Such a read takes no connection of its own; each pool
//! checkout and return is a ping to SQLite's worker thread, which cost more than the read.
//!
//! On SQLite the worker's connection never checkpoints the WAL itself. SQLite's automatic
//! checkpoint runs inside the commit that takes the log past 1000 pages, so every few hundred
//! batches one batch's readers waited for the pages to be copied into the database file and
//! that file's sync as well. A checkpointer task on a connection of its own does it instead,
//! at most every [`CHECKPOINT_EVERY`] while reads are audited (a passive checkpoint: it never
//! blocks the worker's commits). A committed row is exactly as durable as before: the commit
//! still syncs the log (`synchronous=FULL`); a checkpoint only moves committed pages from the
//! log into the database file.

use dyad_kit::auth::Caller;
use dyad_kit::{Error, Result};
use std::collections::HashMap;

use sqlx::any::AnyRow;
use sqlx::pool::PoolConnection;
use sqlx::{Any, AnyConnection};
use tokio::sync::{mpsc, oneshot};

use super::rows::{db, get};
use super::{Backend, Store, begin_immediate, sessions};
use crate::model::{AuditEntry, Session};

/// ListAudit's default and largest page (records.proto).
const AUDIT_DEFAULT_LIMIT: u32 = 100;
const AUDIT_MAX_LIMIT: u32 = 10_000;
/// Most read audit rows written in one transaction.
const READ_BATCH: usize = 512;
/// Reads waiting for their audit row before new ones wait for room.
const READ_QUEUE: usize = 4096;
/// Least time between two of the checkpointer's checkpoints (SQLite).
const CHECKPOINT_EVERY: std::time::Duration = std::time::Duration::from_millis(200);

/// The entity id of a read that is not of one record (listing every session).
pub const ALL: &str = "*";

/// What one read touched: the action ("read_trial"), the kind of record and its id.
#[derive(Debug, Clone)]
pub struct Access {
    pub action: &'static str,
    pub entity: &'static str,
    pub entity_id: String,
}

impl Access {
    pub fn new(action: &'static str, entity: &'static str, entity_id: &str) -> Access {
        Access {
            action,
            entity,
            entity_id: entity_id.to_string(),
        }
    }
}

/// What a read takes from the audit batch's transaction besides its audit row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fetch {
    /// Nothing: the caller reads the data itself once the row is durable.
    Nothing,
    /// The session whose id is the access's entity id (`None` when there is no such session).
    Session,
}

/// The sessions selected in one batch's transaction, by id.
type Found = HashMap<String, Session>;

/// A read waiting for its audit row, and where to say it is written (with its session, for
/// a [`Fetch::Session`] found).
struct Pending {
    actor: String,
    role: &'static str,
    access: Access,
    fetch: Fetch,
    done: oneshot::Sender<std::result::Result<Option<Session>, ()>>,
}

/// The queue of reads waiting to be audited. Cheap to clone.
#[derive(Debug, Clone)]
pub(super) struct ReadAudit {
    queue: mpsc::Sender<Pending>,
}

/// Writes the audit row of a write, inside its transaction.
pub(super) async fn write(
    conn: &mut AnyConnection,
    caller: &Caller,
    action: &str,
    entity: &str,
    entity_id: &str,
) -> Result<()> {
    write_with_details(conn, caller, action, entity, entity_id, "")
        .await
        .map(drop)
}

/// [`write`] with extra facts as JSON (an erasure's rows per table); returns the row's time.
pub(super) async fn write_with_details(
    conn: &mut AnyConnection,
    caller: &Caller,
    action: &str,
    entity: &str,
    entity_id: &str,
    details_json: &str,
) -> Result<String> {
    insert(
        conn,
        &caller.actor,
        caller.role.as_str(),
        action,
        entity,
        entity_id,
        details_json,
    )
    .await
}

async fn insert(
    conn: &mut AnyConnection,
    actor: &str,
    role: &str,
    action: &str,
    entity: &str,
    entity_id: &str,
    details_json: &str,
) -> Result<String> {
    // `at` is the column default: RFC 3339 UTC with milliseconds, from the database's clock.
    sqlx::query_scalar(
        "INSERT INTO audit_log (actor, role, action, entity, entity_id, details_json)
         VALUES ($1, $2, $3, $4, $5, $6) RETURNING at",
    )
    .bind(actor)
    .bind(role)
    .bind(action)
    .bind(entity)
    .bind(entity_id)
    .bind(details_json)
    .fetch_one(conn)
    .await
    .map_err(db)
}

fn entry_from_row(r: &AnyRow) -> Result<AuditEntry> {
    Ok(AuditEntry {
        id: get(r, "id")?,
        at: get(r, "at")?,
        actor: get(r, "actor")?,
        role: get(r, "role")?,
        action: get(r, "action")?,
        entity: get(r, "entity")?,
        entity_id: get(r, "entity_id")?,
        details_json: get(r, "details_json")?,
    })
}

impl ReadAudit {
    /// Starts the worker that writes read audit rows into `pool`, taking its turn in
    /// `write_lock` like every writer of the store.
    pub(super) fn start(
        pool: sqlx::AnyPool,
        backend: Backend,
        write_lock: std::sync::Arc<tokio::sync::Mutex<()>>,
    ) -> ReadAudit {
        let (queue, rx) = mpsc::channel(READ_QUEUE);
        let committed = match backend {
            Backend::Sqlite => {
                // One signal waiting is enough: commits while a checkpoint runs ask for one more.
                let (committed, signals) = mpsc::channel(1);
                tokio::spawn(checkpointer(pool.clone(), signals));
                Some(committed)
            }
            Backend::Postgres => None,
        };
        tokio::spawn(run(pool, backend, write_lock, rx, committed));
        ReadAudit { queue }
    }
}

/// SQLite's WAL checkpoints for the audit worker, whose connection does none (module docs):
/// after a batch is committed, a passive checkpoint on a pooled connection, at most one per
/// [`CHECKPOINT_EVERY`]. Ends with the worker or when the pool closes.
async fn checkpointer(pool: sqlx::AnyPool, mut committed: mpsc::Receiver<()>) {
    loop {
        tokio::select! {
            signal = committed.recv() => if signal.is_none() {
                return;
            },
            () = pool.close_event() => return,
        }
        let started = std::time::Instant::now();
        // (busy, frames in the log, frames checkpointed)
        let done: std::result::Result<(i64, i64, i64), _> =
            sqlx::query_as("PRAGMA wal_checkpoint(PASSIVE)")
                .fetch_one(&pool)
                .await;
        match done {
            Ok((busy, log, copied)) => tracing::debug!(
                busy,
                log,
                copied,
                took_us = started.elapsed().as_micros() as u64,
                "WAL checkpoint"
            ),
            // The next commit asks again; SQLite's own limit does not apply to this log's
            // other writers, so a failing checkpoint only lets the log grow meanwhile.
            Err(e) => tracing::warn!(error = %e, "WAL checkpoint failed"),
        }
        tokio::select! {
            () = tokio::time::sleep(CHECKPOINT_EVERY) => {}
            () = pool.close_event() => return,
        }
    }
}

/// The worker: waits for a read, takes every other read already waiting, writes them all in
/// one transaction (in this process's write queue) on its own connection, selects the
/// sessions those reads asked for in the same transaction, commits, then answers each. It
/// ends when the last store clone is dropped. The connection is given back when the pool is
/// closed (so that closing does not wait for it) and replaced after a failed batch.
async fn run(
    pool: sqlx::AnyPool,
    backend: Backend,
    write_lock: std::sync::Arc<tokio::sync::Mutex<()>>,
    mut rx: mpsc::Receiver<Pending>,
    committed: Option<mpsc::Sender<()>>,
) {
    let mut batch = Vec::with_capacity(READ_BATCH);
    let mut conn: Option<PoolConnection<Any>> = None;
    loop {
        let n = if conn.is_some() {
            tokio::select! {
                n = rx.recv_many(&mut batch, READ_BATCH) => n,
                () = pool.close_event() => {
                    conn = None;
                    continue;
                }
            }
        } else {
            rx.recv_many(&mut batch, READ_BATCH).await
        };
        if n == 0 {
            return;
        }
        let mut written = write_batch(&pool, &mut conn, backend, &write_lock, &batch).await;
        // A busy database (a lock held past the busy timeout, a pool that timed out) is
        // retried a few times before the reads are failed: each read's caller would only
        // retry the same write.
        for backoff_ms in READ_RETRY_BACKOFF_MS {
            if !matches!(written, Err(Error::Unavailable(_))) {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(backoff_ms)).await;
            written = write_batch(&pool, &mut conn, backend, &write_lock, &batch).await;
        }
        match &written {
            Err(e) => tracing::error!(error = %e, reads = batch.len(), "could not audit reads"),
            Ok(_) => {
                if let Some(c) = &committed {
                    // Full: a checkpoint is asked for already.
                    let _ = c.try_send(());
                }
            }
        }
        if pool.is_closed() {
            conn = None;
        }
        for p in batch.drain(..) {
            let answer = match &written {
                Ok(found) => Ok(match p.fetch {
                    Fetch::Nothing => None,
                    Fetch::Session => found.get(&p.access.entity_id).cloned(),
                }),
                Err(_) => Err(()),
            };
            // The reader may have gone (deadline, client gone): nothing to answer then.
            let _ = p.done.send(answer);
        }
    }
}

/// Pauses before the retries of a batch whose database was busy (about 1 s in all).
const READ_RETRY_BACKOFF_MS: [u64; 3] = [50, 250, 700];

/// One batch's transaction on the worker's connection (checked out first if it has none):
/// the audit rows, then the sessions asked for. A failed batch closes the connection, which
/// may be broken; the next batch checks out another.
async fn write_batch(
    pool: &sqlx::AnyPool,
    conn: &mut Option<PoolConnection<Any>>,
    backend: Backend,
    write_lock: &tokio::sync::Mutex<()>,
    batch: &[Pending],
) -> Result<Found> {
    let _turn = write_lock.lock().await;
    let c = match conn {
        Some(c) => c,
        None => {
            let mut c = pool.acquire().await.map_err(db)?;
            if backend == Backend::Sqlite {
                // The checkpointer does this connection's checkpoints (module docs).
                sqlx::query("PRAGMA wal_autocheckpoint=0")
                    .execute(&mut *c)
                    .await
                    .map_err(db)?;
            }
            conn.insert(c)
        }
    };
    let written = write_batch_on(c, backend, batch).await;
    if written.is_err() {
        // Not back into the pool: it may be broken, and it does no checkpoints of its own.
        if let Some(c) = conn.take() {
            drop(c.detach());
        }
    }
    written
}

async fn write_batch_on(
    conn: &mut AnyConnection,
    backend: Backend,
    batch: &[Pending],
) -> Result<Found> {
    let mut tx = begin_immediate(conn, backend).await?;
    for rows in batch.chunks(READ_ROWS_PER_INSERT) {
        insert_reads(&mut tx, backend, rows).await?;
    }
    let mut seen = std::collections::HashSet::new();
    let ids: Vec<&str> = batch
        .iter()
        .filter(|p| p.fetch == Fetch::Session)
        .map(|p| p.access.entity_id.as_str())
        .filter(|id| seen.insert(*id))
        .collect();
    let found = if ids.is_empty() {
        Found::new()
    } else {
        sessions::select_sessions(&mut tx, &ids).await?
    };
    tx.commit().await.map_err(db)?;
    Ok(found)
}

/// Read audit rows written by one multi-row INSERT (5 bound values each, far under
/// SQLite's and PostgreSQL's limits on bound values per statement).
const READ_ROWS_PER_INSERT: usize = 128;

/// The audit rows of `rows` in one statement: a statement per row cost the read path most
/// of its time under load (each is a round trip to the database's worker).
///
/// On SQLite the values are anonymous `?` placeholders, bound in order: sqlx asks SQLite
/// for every placeholder's name when it binds, and SQLite finds a name by scanning the
/// statement's list of names, so 640 numbered ones cost a scan each (a profile of the
/// clinic's reads had 2 % of all samples there). PostgreSQL needs `$n`.
async fn insert_reads(conn: &mut AnyConnection, backend: Backend, rows: &[Pending]) -> Result<()> {
    let mut sql = String::from(
        "INSERT INTO audit_log (actor, role, action, entity, entity_id, details_json) VALUES ",
    );
    for i in 0..rows.len() {
        if i > 0 {
            sql.push_str(", ");
        }
        let marks: Vec<String> = (1..=5)
            .map(|k| match backend {
                Backend::Sqlite => "?".to_string(),
                Backend::Postgres => format!("${}", i * 5 + k),
            })
            .collect();
        sql.push_str(&format!("({}, '')", marks.join(", ")));
    }
    let mut q = sqlx::query(&sql);
    for p in rows {
        q = q
            .bind(p.actor.as_str())
            .bind(p.role)
            .bind(p.access.action)
            .bind(p.access.entity)
            .bind(p.access.entity_id.as_str());
    }
    q.execute(conn).await.map(drop).map_err(db)
}

impl Store {
    /// Audits a read of participant data by `caller`, returning once the row is durable.
    /// The entity id must be a client id (or [`ALL`]), so nothing else reaches the log.
    pub async fn audit_read(&self, caller: &Caller, access: Access) -> Result<()> {
        self.audit_reads(caller, vec![access]).await
    }

    /// Audits several reads by `caller` (one row each), returning once every row is
    /// durable. The rows are queued together, so they are written in the same batch.
    pub async fn audit_reads(&self, caller: &Caller, accesses: Vec<Access>) -> Result<()> {
        self.queue_reads(caller, accesses, Fetch::Nothing)
            .await
            .map(drop)
    }

    /// Audits a read of each session in `ids` (one `read_session` row each, an id given twice
    /// is two reads) and reads them in the same transaction: each id's session, `None` for
    /// an id that names none, in the order of `ids`, once every row is durable.
    pub(super) async fn audit_session_reads(
        &self,
        caller: &Caller,
        ids: &[&str],
    ) -> Result<Vec<Option<Session>>> {
        let accesses = ids
            .iter()
            .map(|id| Access::new("read_session", "session", id))
            .collect();
        self.queue_reads(caller, accesses, Fetch::Session).await
    }

    /// Queues one audit row per access for the worker and waits until all are durable.
    async fn queue_reads(
        &self,
        caller: &Caller,
        accesses: Vec<Access>,
        fetch: Fetch,
    ) -> Result<Vec<Option<Session>>> {
        for access in &accesses {
            if access.entity_id != ALL {
                dyad_kit::validate::client_id(&format!("{}_id", access.entity), &access.entity_id)?;
            }
        }
        let unavailable =
            || Error::Unavailable("could not write the audit row of this read; retry".into());
        let mut written = Vec::with_capacity(accesses.len());
        for access in accesses {
            let (done, rx) = oneshot::channel();
            self.read_audit
                .queue
                .send(Pending {
                    actor: caller.actor.clone(),
                    role: caller.role.as_str(),
                    access,
                    fetch,
                    done,
                })
                .await
                .map_err(|_| unavailable())?;
            written.push(rx);
        }
        let mut fetched = Vec::with_capacity(written.len());
        for rx in written {
            match rx.await {
                Ok(Ok(found)) => fetched.push(found),
                _ => return Err(unavailable()),
            }
        }
        Ok(fetched)
    }

    /// The newest audit entries first; `limit` 0 means 100, and more than 10000 is capped.
    /// Reading the log is itself audited.
    pub async fn list_audit(&self, caller: &Caller, limit: u32) -> Result<Vec<AuditEntry>> {
        self.audit_read(caller, Access::new("read_audit", "audit_log", ALL))
            .await?;
        let limit = match limit {
            0 => AUDIT_DEFAULT_LIMIT,
            n => n.min(AUDIT_MAX_LIMIT),
        };
        let rows = sqlx::query(
            "SELECT id, at, actor, role, action, entity, entity_id, details_json FROM audit_log
             ORDER BY id DESC LIMIT $1",
        )
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await
        .map_err(db)?;
        rows.iter().map(entry_from_row).collect()
    }
}
