//! Training jobs in SQLite (`data_dir/comms.db`, the default) or PostgreSQL, chosen by the
//! database URL: one row per run (settings, state, progress, lease, result), sweeps as named
//! groups of runs. Checkpoints are files under the data directory (a path every worker
//! reaches). The same queries run on both engines through sqlx's `Any` driver (`$1, $2, ...`
//! placeholders, the same tables and columns in `migrations/comms-trainer/` and
//! `migrations/comms-trainer-postgres/`). SQLite: WAL with `synchronous=FULL` and the busy
//! timeout of [`dyad_kit::sqlite`]; writes are single statements or `BEGIN IMMEDIATE`
//! transactions.
//!
//! Runs for workers ([`leases`]): a worker claims a run with a lease, renews it by heartbeat
//! and records the end with an update conditional on still owning it.

pub mod leases;
mod migrations;
pub mod postgres;

use std::path::Path;

use dyad_kit::Error;
use sqlx::any::AnyRow;
use sqlx::{Any, AnyPool, Row, Transaction};

pub use leases::{CancelOutcome, Lease};

/// Connections in the pool (WAL lets readers run beside the one writer).
const MAX_CONNECTIONS: u32 = 4;

/// The environment variable holding the trainer's database URL.
pub const URL_VAR: &str = "DYAD_COMMS_DATABASE_URL";

/// The database engine a store runs on, chosen by its URL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// One file on this machine (`sqlite://PATH`, or a plain path): workers on this machine.
    Sqlite,
    /// A shared server (`postgres://...`): workers on several machines.
    Postgres,
}

/// Who trains a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Executor {
    /// The jobs service, in its own process.
    Service,
    /// `dyad comms worker` processes, which claim it from the store.
    Workers,
}

impl Executor {
    pub fn name(self) -> &'static str {
        match self {
            Executor::Service => "service",
            Executor::Workers => "workers",
        }
    }
}

/// A run's row.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRow {
    pub run_id: String,
    pub sweep_id: Option<String>,
    /// The RunSpec as JSON.
    pub spec: String,
    /// The resolved trainer Config as JSON.
    pub config: String,
    pub state: String,
    pub steps_done: u64,
    pub steps_total: u64,
    pub seconds: f64,
    pub stage: u32,
    pub metrics: Option<String>,
    pub result: Option<String>,
    pub error: Option<String>,
    /// `service` or `workers` ([`Executor`]).
    pub executor: String,
    /// The worker holding the run's lease, if any.
    pub owner: Option<String>,
    /// How many times a worker claimed the run.
    pub attempts: u64,
    /// Whether CancelRun asked the run's worker to stop.
    pub cancel: bool,
}

impl RunRow {
    /// A queued run, not started, for `executor`.
    pub fn queued(
        run_id: &str,
        sweep_id: Option<&str>,
        spec: String,
        config: String,
        steps_total: u64,
        executor: Executor,
    ) -> RunRow {
        RunRow {
            run_id: run_id.into(),
            sweep_id: sweep_id.map(str::to_string),
            spec,
            config,
            state: "queued".into(),
            steps_done: 0,
            steps_total,
            seconds: 0.0,
            stage: 0,
            metrics: None,
            result: None,
            error: None,
            executor: executor.name().into(),
            owner: None,
            attempts: 0,
            cancel: false,
        }
    }
}

/// Progress of a run as the worker reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct Progress<'a> {
    pub state: &'a str,
    pub steps_done: u64,
    pub seconds: f64,
    pub stage: u32,
    pub metrics: Option<String>,
    pub result: Option<String>,
    pub error: Option<String>,
}

/// The job store. Cheap to clone; clones share the pool.
#[derive(Debug, Clone)]
pub struct Store {
    pool: AnyPool,
    backend: Backend,
}

fn db(e: sqlx::Error) -> Error {
    Error::internal(format!("comms store: {e}"))
}

fn now() -> String {
    dyad_kit::time::now_rfc3339()
}

fn to_i64(v: u64) -> Result<i64, Error> {
    i64::try_from(v).map_err(Error::internal)
}

fn row(r: &AnyRow) -> Result<RunRow, Error> {
    let get_u64 = |name: &str| -> Result<u64, Error> {
        let v: i64 = r.try_get(name).map_err(db)?;
        u64::try_from(v).map_err(Error::internal)
    };
    let stage: i64 = r.try_get("stage").map_err(db)?;
    let cancel: i64 = r.try_get("cancel").map_err(db)?;
    Ok(RunRow {
        run_id: r.try_get("run_id").map_err(db)?,
        sweep_id: r.try_get("sweep_id").map_err(db)?,
        spec: r.try_get("spec").map_err(db)?,
        config: r.try_get("config").map_err(db)?,
        state: r.try_get("state").map_err(db)?,
        steps_done: get_u64("steps_done")?,
        steps_total: get_u64("steps_total")?,
        seconds: r.try_get("seconds").map_err(db)?,
        stage: u32::try_from(stage).map_err(Error::internal)?,
        metrics: r.try_get("metrics").map_err(db)?,
        result: r.try_get("result").map_err(db)?,
        error: r.try_get("error").map_err(db)?,
        executor: r.try_get("executor").map_err(db)?,
        owner: r.try_get("owner").map_err(db)?,
        attempts: get_u64("attempts")?,
        cancel: cancel != 0,
    })
}

const COLUMNS: &str = "run_id, sweep_id, spec, config, state, steps_done, steps_total, seconds, \
                       stage, metrics, result, error, executor, owner, attempts, cancel";

use dyad_kit::db_url::Target;

fn parse_url(url: &str) -> anyhow::Result<Target> {
    dyad_kit::db_url::parse(url, "comms")
}

/// The database URL the trainer uses: the first line of `file` when given, else
/// `DYAD_COMMS_DATABASE_URL`, else the SQLite file `default` (the URL is never a flag: it
/// can hold a password).
pub fn database_url(file: Option<&Path>, default: &Path) -> anyhow::Result<String> {
    dyad_kit::db_url::choose(file, URL_VAR, default, "comms")
}

impl Store {
    /// Opens (creating) the SQLite database at `path`, runs the migrations, and marks the
    /// service's runs that were queued or running when the last process stopped as
    /// `interrupted` ([`Store::interrupt_service_runs`]).
    pub async fn open(path: &Path) -> anyhow::Result<Store> {
        let s = Store::open_sqlite(path).await?;
        s.interrupt_service_runs().await?;
        Ok(s)
    }

    async fn open_sqlite(path: &Path) -> anyhow::Result<Store> {
        let pool =
            dyad_kit::postgres::open_sqlite(path, "comms", migrations::MIGRATIONS, MAX_CONNECTIONS)
                .await?;
        Ok(Store {
            pool,
            backend: Backend::Sqlite,
        })
    }

    /// Opens the database a URL names (`sqlite://PATH` or a plain path, or
    /// `postgres://USER@HOST/DB`) and brings its schema up to date; marks nothing.
    pub async fn connect(url: &str) -> anyhow::Result<Store> {
        match parse_url(url)? {
            Target::Sqlite(path) => Store::open_sqlite(&path).await,
            Target::Postgres(url) => {
                let pool = postgres::open(&url, MAX_CONNECTIONS).await?;
                tracing::info!(url = %postgres::redacted(&url), "comms database open (PostgreSQL)");
                Ok(Store {
                    pool,
                    backend: Backend::Postgres,
                })
            }
        }
    }

    /// The engine this store runs on.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Marks the runs the jobs service trains itself that were queued or running as
    /// `interrupted` (the process that trained them has gone; ResumeRun continues them).
    /// Runs for workers are left alone: their leases say whether their worker lives.
    pub async fn interrupt_service_runs(&self) -> Result<u64, Error> {
        let r = sqlx::query(
            "UPDATE runs SET state = 'interrupted', updated_at = $1 \
             WHERE executor = 'service' AND state IN ('queued', 'running')",
        )
        .bind(now())
        .execute(&self.pool)
        .await
        .map_err(db)?;
        Ok(r.rows_affected())
    }

    async fn begin(&self) -> Result<Transaction<'static, Any>, Error> {
        match self.backend {
            Backend::Sqlite => self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(db),
            Backend::Postgres => self.pool.begin().await.map_err(db),
        }
    }

    /// Adds a sweep and its runs in one transaction; refuses an id already taken.
    pub async fn insert_sweep(
        &self,
        sweep_id: &str,
        spec: &str,
        runs: &[RunRow],
    ) -> Result<(), Error> {
        let mut tx = self.begin().await?;
        let added = sqlx::query(
            "INSERT INTO sweeps (sweep_id, created_at, spec) VALUES ($1, $2, $3) \
             ON CONFLICT (sweep_id) DO NOTHING",
        )
        .bind(sweep_id)
        .bind(now())
        .bind(spec)
        .execute(&mut *tx)
        .await
        .map_err(db)?;
        if added.rows_affected() == 0 {
            return Err(Error::AlreadyExists(format!(
                "sweep {sweep_id:?} already exists"
            )));
        }
        for r in runs {
            insert_run_in(&mut tx, r).await?;
        }
        tx.commit().await.map_err(db)
    }

    /// Adds a run; refuses an id already taken.
    pub async fn insert_run(&self, r: &RunRow) -> Result<(), Error> {
        let mut tx = self.begin().await?;
        insert_run_in(&mut tx, r).await?;
        tx.commit().await.map_err(db)
    }

    pub async fn get_run(&self, run_id: &str) -> Result<Option<RunRow>, Error> {
        let r = sqlx::query(&format!("SELECT {COLUMNS} FROM runs WHERE run_id = $1"))
            .bind(run_id)
            .fetch_optional(&self.pool)
            .await
            .map_err(db)?;
        r.as_ref().map(row).transpose()
    }

    /// Runs newest first (all), or one sweep's in their order.
    pub async fn list_runs(&self, sweep_id: Option<&str>) -> Result<Vec<RunRow>, Error> {
        let rows = match sweep_id {
            Some(s) => {
                sqlx::query(&format!(
                    "SELECT {COLUMNS} FROM runs WHERE sweep_id = $1 ORDER BY created_at, run_id"
                ))
                .bind(s)
                .fetch_all(&self.pool)
                .await
            }
            None => {
                sqlx::query(&format!(
                    "SELECT {COLUMNS} FROM runs ORDER BY created_at DESC, run_id"
                ))
                .fetch_all(&self.pool)
                .await
            }
        }
        .map_err(db)?;
        rows.iter().map(row).collect()
    }

    /// Writes a run's state and progress (and, when given, its result and error).
    pub async fn update(&self, run_id: &str, p: &Progress<'_>) -> Result<(), Error> {
        sqlx::query(
            "UPDATE runs SET state = $1, steps_done = $2, seconds = $3, stage = $4, \
             metrics = COALESCE($5, metrics), result = COALESCE($6, result), error = $7, \
             updated_at = $8 WHERE run_id = $9",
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
        .execute(&self.pool)
        .await
        .map_err(db)?;
        Ok(())
    }

    /// Sets only the state.
    pub async fn set_state(&self, run_id: &str, state: &str) -> Result<(), Error> {
        sqlx::query("UPDATE runs SET state = $1, updated_at = $2 WHERE run_id = $3")
            .bind(state)
            .bind(now())
            .bind(run_id)
            .execute(&self.pool)
            .await
            .map_err(db)?;
        Ok(())
    }

    /// Closes the pool.
    pub async fn close(&self) {
        self.pool.close().await;
    }
}

async fn insert_run_in(tx: &mut Transaction<'static, Any>, r: &RunRow) -> Result<(), Error> {
    let t = now();
    let added = sqlx::query(
        "INSERT INTO runs (run_id, sweep_id, created_at, updated_at, spec, config, state, \
         steps_done, steps_total, seconds, stage, executor) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, 0, 0, $10) ON CONFLICT (run_id) DO NOTHING",
    )
    .bind(&r.run_id)
    .bind(r.sweep_id.clone())
    .bind(&t)
    .bind(&t)
    .bind(&r.spec)
    .bind(&r.config)
    .bind(&r.state)
    .bind(to_i64(r.steps_done)?)
    .bind(to_i64(r.steps_total)?)
    .bind(&r.executor)
    .execute(&mut **tx)
    .await
    .map_err(db)?;
    if added.rows_affected() == 0 {
        return Err(Error::AlreadyExists(format!(
            "run {:?} already exists",
            r.run_id
        )));
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests;
