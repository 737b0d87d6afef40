//! Training jobs in SQLite (`data_dir/comms.db`): one row per run (settings, state, progress,
//! result), sweeps as named groups of runs. Checkpoints are files beside the database. WAL
//! with `synchronous=FULL` through [`dyad_kit::sqlite::open`]; writes are single statements
//! or `BEGIN IMMEDIATE` transactions.

mod migrations;

use std::path::Path;

use dyad_kit::Error;
use sqlx::Row;
use sqlx::sqlite::{SqlitePool, SqliteRow};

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

/// The job store.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
}

fn db(e: sqlx::Error) -> Error {
    Error::internal(format!("comms store: {e}"))
}

fn now() -> String {
    dyad_kit::time::now_rfc3339()
}

fn row(r: &SqliteRow) -> Result<RunRow, Error> {
    let get_u64 = |name: &str| -> Result<u64, Error> {
        let v: i64 = r.try_get(name).map_err(db)?;
        u64::try_from(v).map_err(Error::internal)
    };
    let stage: i64 = r.try_get("stage").map_err(db)?;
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
    })
}

const COLUMNS: &str = "run_id, sweep_id, spec, config, state, steps_done, steps_total, seconds, stage, metrics, result, error";

impl Store {
    /// Opens (creating) the database at `path`, runs the migrations, and marks runs that
    /// were queued or running when the last process stopped as `interrupted`.
    pub async fn open(path: &Path) -> anyhow::Result<Store> {
        let pool = dyad_kit::sqlite::open(path, "comms", migrations::MIGRATIONS, 4).await?;
        sqlx::query(
            "UPDATE runs SET state = 'interrupted', updated_at = ? WHERE state IN ('queued', 'running')",
        )
        .bind(now())
        .execute(&pool)
        .await?;
        Ok(Store { pool })
    }

    /// Adds a sweep and its runs in one transaction; refuses an id already taken.
    pub async fn insert_sweep(
        &self,
        sweep_id: &str,
        spec: &str,
        runs: &[RunRow],
    ) -> Result<(), Error> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(db)?;
        let taken: Option<String> =
            sqlx::query_scalar("SELECT sweep_id FROM sweeps WHERE sweep_id = ?")
                .bind(sweep_id)
                .fetch_optional(&mut *tx)
                .await
                .map_err(db)?;
        if taken.is_some() {
            return Err(Error::AlreadyExists(format!(
                "sweep {sweep_id:?} already exists"
            )));
        }
        sqlx::query("INSERT INTO sweeps (sweep_id, created_at, spec) VALUES (?, ?, ?)")
            .bind(sweep_id)
            .bind(now())
            .bind(spec)
            .execute(&mut *tx)
            .await
            .map_err(db)?;
        for r in runs {
            insert_run_in(&mut tx, r).await?;
        }
        tx.commit().await.map_err(db)
    }

    /// Adds a run; refuses an id already taken.
    pub async fn insert_run(&self, r: &RunRow) -> Result<(), Error> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(db)?;
        insert_run_in(&mut tx, r).await?;
        tx.commit().await.map_err(db)
    }

    pub async fn get_run(&self, run_id: &str) -> Result<Option<RunRow>, Error> {
        let r = sqlx::query(&format!("SELECT {COLUMNS} FROM runs WHERE run_id = ?"))
            .bind(run_id)
            .fetch_optional(&self.pool)
            .await
            .map_err(db)?;
        r.as_ref().map(row).transpose()
    }

    /// Runs newest first (all, or one sweep's in their order).
    pub async fn list_runs(&self, sweep_id: Option<&str>) -> Result<Vec<RunRow>, Error> {
        let rows = match sweep_id {
            Some(s) => {
                sqlx::query(&format!(
                    "SELECT {COLUMNS} FROM runs WHERE sweep_id = ? ORDER BY created_at, run_id"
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
            "UPDATE runs SET state = ?, steps_done = ?, seconds = ?, stage = ?, \
             metrics = COALESCE(?, metrics), result = COALESCE(?, result), error = ?, updated_at = ? \
             WHERE run_id = ?",
        )
        .bind(p.state)
        .bind(i64::try_from(p.steps_done).map_err(Error::internal)?)
        .bind(p.seconds)
        .bind(i64::from(p.stage))
        .bind(&p.metrics)
        .bind(&p.result)
        .bind(&p.error)
        .bind(now())
        .bind(run_id)
        .execute(&self.pool)
        .await
        .map_err(db)?;
        Ok(())
    }

    /// Sets only the state.
    pub async fn set_state(&self, run_id: &str, state: &str) -> Result<(), Error> {
        sqlx::query("UPDATE runs SET state = ?, updated_at = ? WHERE run_id = ?")
            .bind(state)
            .bind(now())
            .bind(run_id)
            .execute(&self.pool)
            .await
            .map_err(db)?;
        Ok(())
    }
}

async fn insert_run_in(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    r: &RunRow,
) -> Result<(), Error> {
    let taken: Option<String> = sqlx::query_scalar("SELECT run_id FROM runs WHERE run_id = ?")
        .bind(&r.run_id)
        .fetch_optional(&mut **tx)
        .await
        .map_err(db)?;
    if taken.is_some() {
        return Err(Error::AlreadyExists(format!(
            "run {:?} already exists",
            r.run_id
        )));
    }
    let t = now();
    sqlx::query(
        "INSERT INTO runs (run_id, sweep_id, created_at, updated_at, spec, config, state, steps_done, steps_total, seconds, stage) \
         VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, 0, 0)",
    )
    .bind(&r.run_id)
    .bind(&r.sweep_id)
    .bind(&t)
    .bind(&t)
    .bind(&r.spec)
    .bind(&r.config)
    .bind(&r.state)
    .bind(i64::try_from(r.steps_done).map_err(Error::internal)?)
    .bind(i64::try_from(r.steps_total).map_err(Error::internal)?)
    .execute(&mut **tx)
    .await
    .map_err(db)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(id: &str, sweep: Option<&str>) -> RunRow {
        RunRow {
            run_id: id.into(),
            sweep_id: sweep.map(str::to_string),
            spec: "{}".into(),
            config: "{}".into(),
            state: "queued".into(),
            steps_done: 0,
            steps_total: 100,
            seconds: 0.0,
            stage: 0,
            metrics: None,
            result: None,
            error: None,
        }
    }

    #[tokio::test]
    async fn runs_and_sweeps_round_trip_and_interrupted_runs_are_marked() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("comms.db");
        let s = Store::open(&path).await.unwrap();
        s.insert_run(&run("a", None)).await.unwrap();
        let e = s.insert_run(&run("a", None)).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::AlreadyExists);
        s.insert_sweep(
            "sw",
            "{}",
            &[run("sw.0", Some("sw")), run("sw.1", Some("sw"))],
        )
        .await
        .unwrap();
        // A sweep whose run ids collide is refused whole.
        let e = s
            .insert_sweep(
                "sw2",
                "{}",
                &[run("sw2.0", Some("sw2")), run("a", Some("sw2"))],
            )
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::AlreadyExists);
        assert!(s.get_run("sw2.0").await.unwrap().is_none());
        let ids: Vec<String> = s
            .list_runs(Some("sw"))
            .await
            .unwrap()
            .into_iter()
            .map(|r| r.run_id)
            .collect();
        assert_eq!(ids, ["sw.0", "sw.1"]);
        assert_eq!(s.list_runs(None).await.unwrap().len(), 3);
        s.update(
            "sw.0",
            &Progress {
                state: "running",
                steps_done: 40,
                seconds: 1.5,
                stage: 2,
                metrics: Some("{\"m\":1}".into()),
                result: None,
                error: None,
            },
        )
        .await
        .unwrap();
        s.set_state("a", "completed").await.unwrap();
        drop(s);
        // Reopened: the running and queued runs of the dead process are interrupted.
        let s = Store::open(&path).await.unwrap();
        let r = s.get_run("sw.0").await.unwrap().unwrap();
        assert_eq!(
            (
                r.state.as_str(),
                r.steps_done,
                r.stage,
                r.metrics.as_deref()
            ),
            ("interrupted", 40, 2, Some("{\"m\":1}"))
        );
        assert_eq!(
            s.get_run("sw.1").await.unwrap().unwrap().state,
            "interrupted"
        );
        assert_eq!(s.get_run("a").await.unwrap().unwrap().state, "completed");
    }
}
