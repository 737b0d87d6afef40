//! Runs for workers: claims with a lease, heartbeats, and an end recorded exactly once.
//!
//! A worker claims the oldest claimable run (queued, or running under a lease that has
//! expired) in one statement: on PostgreSQL the candidate row is picked `FOR UPDATE SKIP
//! LOCKED`, so workers on several machines never wait on each other's candidate; on SQLite
//! the one `UPDATE ... WHERE run_id = (SELECT ...)` runs under the database's write lock, so
//! two processes never both take a run. Lease times are the database's clock (milliseconds
//! since the Unix epoch), never a worker's, so clocks that disagree across machines do not
//! shorten or stretch a lease. Every write a worker makes afterwards (heartbeat, end) is
//! conditional on `owner` still being that worker: once another worker has reclaimed the
//! run, a late write from the presumed-dead one changes nothing and is reported as lost.

use std::time::Duration;

use dyad_kit::Error;
use sqlx::Row;

use super::{Backend, COLUMNS, Progress, RunRow, Store, db, now, row, to_i64};

/// What a worker learns when it renews its lease.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lease {
    /// Still the owner; `cancel` when CancelRun asked it to stop.
    Held { cancel: bool },
    /// Another worker owns the run now (this one's lease expired), or it has ended: stop,
    /// writing nothing.
    Lost,
}

/// What CancelRun did to a run for workers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CancelOutcome {
    /// Nobody held it (queued, or its worker's lease had expired): cancelled now.
    Cancelled,
    /// Its worker was asked to stop (it saves a checkpoint and records `cancelled`).
    Asked,
    /// It is not queued or running.
    NotActive,
}

fn millis(d: Duration) -> Result<i64, Error> {
    i64::try_from(d.as_millis()).map_err(Error::internal)
}

impl Store {
    /// The database's clock in milliseconds since the Unix epoch, as SQL.
    fn now_ms(&self) -> &'static str {
        match self.backend {
            Backend::Sqlite => "CAST((julianday('now') - 2440587.5) * 86400000.0 AS INTEGER)",
            Backend::Postgres => "CAST(EXTRACT(EPOCH FROM clock_timestamp()) * 1000 AS BIGINT)",
        }
    }

    /// Claims the oldest claimable run for `owner` with a lease of `lease`: a queued run, or
    /// a running one whose lease has expired (its worker is presumed dead; the claimer
    /// resumes it from its checkpoint). `None` when there is nothing to claim.
    pub async fn claim(&self, owner: &str, lease: Duration) -> Result<Option<RunRow>, Error> {
        let now_ms = self.now_ms();
        let claimable = format!(
            "executor = 'workers' AND cancel = 0 AND \
             (state = 'queued' OR (state = 'running' AND lease_until < {now_ms}))"
        );
        let lock = match self.backend {
            Backend::Sqlite => "",
            Backend::Postgres => "FOR UPDATE SKIP LOCKED",
        };
        let sql = format!(
            "UPDATE runs SET owner = $1, lease_until = {now_ms} + $2, state = 'running', \
             attempts = attempts + 1, error = NULL, updated_at = $3 \
             WHERE run_id = (SELECT run_id FROM runs WHERE {claimable} \
                             ORDER BY created_at, run_id LIMIT 1 {lock}) \
             AND {claimable} RETURNING {COLUMNS}"
        );
        let r = sqlx::query(&sql)
            .bind(owner)
            .bind(millis(lease)?)
            .bind(now())
            .fetch_optional(&self.pool)
            .await
            .map_err(db)?;
        r.as_ref().map(row).transpose()
    }

    /// Renews `owner`'s lease on `run_id` for another `lease`, storing its progress.
    pub async fn heartbeat(
        &self,
        run_id: &str,
        owner: &str,
        lease: Duration,
        p: &Progress<'_>,
    ) -> Result<Lease, Error> {
        let sql = format!(
            "UPDATE runs SET lease_until = {} + $1, steps_done = $2, seconds = $3, stage = $4, \
             metrics = COALESCE($5, metrics), updated_at = $6 \
             WHERE run_id = $7 AND owner = $8 AND state = 'running' RETURNING cancel",
            self.now_ms()
        );
        let r = sqlx::query(&sql)
            .bind(millis(lease)?)
            .bind(to_i64(p.steps_done)?)
            .bind(p.seconds)
            .bind(i64::from(p.stage))
            .bind(p.metrics.clone())
            .bind(now())
            .bind(run_id)
            .bind(owner)
            .fetch_optional(&self.pool)
            .await
            .map_err(db)?;
        match r {
            None => Ok(Lease::Lost),
            Some(r) => {
                let cancel: i64 = r.try_get("cancel").map_err(db)?;
                Ok(Lease::Held {
                    cancel: cancel != 0,
                })
            }
        }
    }

    /// Records the end of `owner`'s run (`p.state`: completed, cancelled or failed), once:
    /// `false`, writing nothing, when `owner` no longer holds the run.
    pub async fn finish(&self, run_id: &str, owner: &str, p: &Progress<'_>) -> Result<bool, Error> {
        let r = sqlx::query(
            "UPDATE runs SET state = $1, steps_done = $2, seconds = $3, stage = $4, \
             metrics = COALESCE($5, metrics), result = COALESCE($6, result), error = $7, \
             lease_until = NULL, updated_at = $8 \
             WHERE run_id = $9 AND owner = $10 AND state = 'running'",
        )
        .bind(p.state)
        .bind(to_i64(p.steps_done)?)
        .bind(p.seconds)
        .bind(i64::from(p.stage))
        .bind(p.metrics.clone())
        .bind(p.result.clone())
        .bind(p.error.clone())
        .bind(now())
        .bind(run_id)
        .bind(owner)
        .execute(&self.pool)
        .await
        .map_err(db)?;
        Ok(r.rows_affected() == 1)
    }

    /// Gives `owner`'s run back to the queue (a worker shutting down): another worker
    /// resumes it from its checkpoint.
    pub async fn release(&self, run_id: &str, owner: &str) -> Result<bool, Error> {
        let r = sqlx::query(
            "UPDATE runs SET state = 'queued', owner = NULL, lease_until = NULL, updated_at = $1 \
             WHERE run_id = $2 AND owner = $3 AND state = 'running'",
        )
        .bind(now())
        .bind(run_id)
        .bind(owner)
        .execute(&self.pool)
        .await
        .map_err(db)?;
        Ok(r.rows_affected() == 1)
    }

    /// Cancels a run for workers: at once when nobody holds it, else by asking its worker.
    pub async fn cancel_for_workers(&self, run_id: &str) -> Result<CancelOutcome, Error> {
        let sql = format!(
            "UPDATE runs SET state = 'cancelled', lease_until = NULL, updated_at = $1 \
             WHERE run_id = $2 AND executor = 'workers' AND \
             (state = 'queued' OR (state = 'running' AND lease_until < {}))",
            self.now_ms()
        );
        let r = sqlx::query(&sql)
            .bind(now())
            .bind(run_id)
            .execute(&self.pool)
            .await
            .map_err(db)?;
        if r.rows_affected() == 1 {
            return Ok(CancelOutcome::Cancelled);
        }
        let r = sqlx::query(
            "UPDATE runs SET cancel = 1, updated_at = $1 \
             WHERE run_id = $2 AND executor = 'workers' AND state = 'running'",
        )
        .bind(now())
        .bind(run_id)
        .execute(&self.pool)
        .await
        .map_err(db)?;
        Ok(if r.rows_affected() == 1 {
            CancelOutcome::Asked
        } else {
            CancelOutcome::NotActive
        })
    }

    /// Runs whose cancel was asked for and whose worker died before it stopped: cancelled.
    pub async fn reap_cancelled(&self) -> Result<u64, Error> {
        let sql = format!(
            "UPDATE runs SET state = 'cancelled', lease_until = NULL, updated_at = $1 \
             WHERE executor = 'workers' AND cancel = 1 AND state = 'running' \
             AND lease_until < {}",
            self.now_ms()
        );
        let r = sqlx::query(&sql)
            .bind(now())
            .execute(&self.pool)
            .await
            .map_err(db)?;
        Ok(r.rows_affected())
    }

    /// Queues a stopped run (cancelled, failed or interrupted) again for `executor`, to
    /// resume from its checkpoint; `false` when the run is not stopped.
    pub async fn requeue(&self, run_id: &str, executor: super::Executor) -> Result<bool, Error> {
        let r = sqlx::query(
            "UPDATE runs SET state = 'queued', executor = $1, owner = NULL, lease_until = NULL, \
             cancel = 0, error = NULL, updated_at = $2 \
             WHERE run_id = $3 AND state IN ('cancelled', 'failed', 'interrupted')",
        )
        .bind(executor.name())
        .bind(now())
        .bind(run_id)
        .execute(&self.pool)
        .await
        .map_err(db)?;
        Ok(r.rows_affected() == 1)
    }

    /// Lets `run_id`'s lease expire now (tests: a worker presumed dead without waiting).
    #[doc(hidden)]
    pub async fn expire_lease(&self, run_id: &str) -> Result<(), Error> {
        sqlx::query("UPDATE runs SET lease_until = 0 WHERE run_id = $1")
            .bind(run_id)
            .execute(&self.pool)
            .await
            .map_err(db)?;
        Ok(())
    }
}
