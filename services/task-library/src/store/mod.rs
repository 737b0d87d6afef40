//! The task library's store: one SQLite file (`data_dir/tasks.db`, the default) or a
//! PostgreSQL database, chosen by the database URL, through sqlx's `Any` driver (the same
//! queries with `$1, $2, ...` placeholders, the same tables and columns in
//! `migrations/task-library/` and `migrations/task-library-postgres/`).
//!
//! SQLite: WAL (readers never block the one writer), `synchronous = FULL` (demonstrations come
//! from people and cannot be recorded again, writes are few, so an fsync per commit is cheap
//! insurance), a busy timeout and foreign keys on. Every write is one transaction (SQLite's
//! `BEGIN IMMEDIATE`; on PostgreSQL one holding a transaction-scoped advisory lock, so writers
//! in several processes queue as they do on one file) opened only after the request is
//! validated and its coefficients computed, so a refused request writes nothing and a failure
//! mid-way leaves nothing half-stored.

pub mod postgres;

use std::path::Path;
use std::sync::Arc;

use dyad_kit::{Error, Result};
use sqlx::any::AnyRow;
use sqlx::{Any, AnyPool, Row, Transaction};
use tokio::sync::{Mutex, OwnedMutexGuard};
use tracing::info;

use crate::basis::{Basis, Domain};
use crate::coefficients::{Trajectory, check_fits, trajectory_coefficients};
use crate::definition::{Label, Summary, combine};

const MAX_CONNECTIONS: u32 = 4;
/// Largest demonstration: 2^22 values (32 MiB of f64), e.g. 10 minutes at 1 kHz in 6-D.
pub const MAX_VALUES: usize = 1 << 22;

/// The environment variable holding the task library's database URL.
pub const URL_VAR: &str = "DYAD_TASKS_DATABASE_URL";

/// The advisory lock key PostgreSQL writers take for their transaction ("dyadtask").
const PG_WRITE_LOCK: i64 = 0x6479_6164_7461_736b;

/// The migrations of `migrations/task-library/`, embedded and applied by
/// [`dyad_kit::sqlite::open`].
const MIGRATIONS: dyad_kit::sqlite::Migrations = &[(
    1,
    "init",
    include_str!("../../../../migrations/task-library/0001_init.sql"),
)];

/// One dimension of a task's state space.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Dimension {
    pub name: String,
    pub unit: String,
    pub lo: f64,
    pub hi: f64,
    pub wraps: bool,
}

/// A task as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    pub task_id: String,
    pub name: String,
    pub dimensions: Vec<Dimension>,
    pub order: usize,
    /// Empty before storing.
    pub created_at: String,
}

impl Task {
    /// Checks the task and builds its basis.
    pub fn basis(&self) -> Result<Basis> {
        dyad_kit::validate::client_id("task_id", &self.task_id)?;
        for (i, d) in self.dimensions.iter().enumerate() {
            if d.name.is_empty() || d.name == "t" || d.name.contains(',') {
                return Err(Error::invalid(
                    &format!("dimensions[{i}].name"),
                    format!("{:?}", d.name),
                    "must be non-empty, not \"t\", without commas",
                ));
            }
            if self.dimensions[..i].iter().any(|o| o.name == d.name) {
                return Err(Error::invalid(
                    &format!("dimensions[{i}].name"),
                    format!("{:?}", d.name),
                    "names must be unique",
                ));
            }
        }
        let domain = Domain::new(
            self.dimensions.iter().map(|d| d.lo).collect(),
            self.dimensions.iter().map(|d| d.hi).collect(),
            self.dimensions.iter().map(|d| d.wraps).collect(),
        )?;
        Basis::new(domain, self.order)
    }

    pub fn names(&self) -> Vec<String> {
        self.dimensions.iter().map(|d| d.name.clone()).collect()
    }
}

/// A demonstration to store.
#[derive(Debug, Clone, PartialEq)]
pub struct NewDemonstration {
    pub task_id: String,
    pub label: Label,
    pub weight: f64,
    pub demonstrator: String,
    pub device: String,
    pub recorded_at: String,
    pub trajectory: Trajectory,
}

/// A stored demonstration.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    pub demonstration_id: String,
    pub task_id: String,
    pub label: Label,
    pub weight: f64,
    pub demonstrator: String,
    pub device: String,
    pub recorded_at: String,
    pub duration_s: f64,
    pub samples: usize,
    /// None in listings.
    pub trajectory: Option<Trajectory>,
    pub coefficients: Vec<f64>,
    pub created_at: String,
}

/// A stored task definition version.
#[derive(Debug, Clone, PartialEq)]
pub struct Definition {
    pub task_id: String,
    pub version: u32,
    pub kind: String,
    pub beta: f64,
    pub demonstration_ids: Vec<String>,
    pub weights: Vec<f64>,
    pub coefficients: Vec<f64>,
    pub created_at: String,
}

/// A create call's record and whether this call stored it.
#[derive(Debug, Clone, PartialEq)]
pub struct Stored<T> {
    pub record: T,
    pub created: bool,
}

/// The database engine a store runs on, chosen by its URL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// One file on this machine (`sqlite://PATH`, or a plain path).
    Sqlite,
    /// A shared server (`postgres://...`).
    Postgres,
}

#[derive(Debug, Clone)]
pub struct Store {
    pool: AnyPool,
    backend: Backend,
    write_lock: Arc<Mutex<()>>,
}

struct WriteTx {
    tx: Transaction<'static, Any>,
    _queue: OwnedMutexGuard<()>,
}

fn db(e: sqlx::Error) -> Error {
    match &e {
        sqlx::Error::Database(d) if d.message().contains("database is locked") => {
            Error::Unavailable("the task store is busy; retry".into())
        }
        _ => Error::internal(e),
    }
}

fn to_blob(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn from_blob(b: &[u8]) -> Vec<f64> {
    b.chunks_exact(8)
        .map(|c| {
            let mut a = [0u8; 8];
            a.copy_from_slice(c);
            f64::from_le_bytes(a)
        })
        .collect()
}

/// A 128-bit content digest as hex: two FNV-1a 64 passes with different offset bases. Not
/// cryptographic; it names content, it does not authenticate it.
pub fn digest(parts: &[&[u8]]) -> String {
    let mut h = [0xcbf2_9ce4_8422_2325u64, 0x6c62_272e_07bb_0142u64];
    for p in parts {
        for (i, hv) in h.iter_mut().enumerate() {
            // Length prefix, so part boundaries matter.
            for b in (p.len() as u64).to_le_bytes().iter().chain(p.iter()) {
                *hv ^= u64::from(*b ^ (i as u8));
                *hv = hv.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    format!("{:016x}{:016x}", h[0], h[1])
}

use dyad_kit::db_url::Target;

fn parse_url(url: &str) -> anyhow::Result<Target> {
    dyad_kit::db_url::parse(url, "task")
}

/// The database URL the task library uses: the first line of `file` when given, else
/// `DYAD_TASKS_DATABASE_URL`, else the SQLite file `default` (the URL is never a flag: it
/// can hold a password).
pub fn database_url(file: Option<&Path>, default: &Path) -> anyhow::Result<String> {
    dyad_kit::db_url::choose(file, URL_VAR, default, "task")
}

impl Store {
    /// Opens (creating if missing) the SQLite database at `path` and migrates it.
    pub async fn open(path: &Path) -> anyhow::Result<Store> {
        // The kit's opener creates the file, sets WAL (kept by the file) and migrates.
        let pool =
            dyad_kit::postgres::open_sqlite(path, "task", MIGRATIONS, MAX_CONNECTIONS).await?;
        info!(path = %path.display(), "task database open");
        Ok(Store {
            pool,
            backend: Backend::Sqlite,
            write_lock: Arc::new(Mutex::new(())),
        })
    }

    /// Opens the database a URL names (`sqlite://PATH` or a plain path, or
    /// `postgres://USER@HOST/DB`) and brings its schema up to date.
    pub async fn connect(url: &str) -> anyhow::Result<Store> {
        match parse_url(url)? {
            Target::Sqlite(path) => Store::open(&path).await,
            Target::Postgres(url) => {
                let pool = postgres::open(&url, MAX_CONNECTIONS).await?;
                info!(url = %postgres::redacted(&url), "task database open (PostgreSQL)");
                Ok(Store {
                    pool,
                    backend: Backend::Postgres,
                    write_lock: Arc::new(Mutex::new(())),
                })
            }
        }
    }

    /// The engine this store runs on.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }

    async fn begin_write(&self) -> Result<WriteTx> {
        let queue = self.write_lock.clone().lock_owned().await;
        let tx = match self.backend {
            Backend::Sqlite => self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(db)?,
            Backend::Postgres => {
                let mut tx = self.pool.begin().await.map_err(db)?;
                sqlx::query("SELECT 1 FROM pg_advisory_xact_lock($1)")
                    .bind(PG_WRITE_LOCK)
                    .execute(&mut *tx)
                    .await
                    .map_err(db)?;
                tx
            }
        };
        Ok(WriteTx { tx, _queue: queue })
    }

    /// Stores a task; a repeat with the same content returns the stored one.
    pub async fn create_task(&self, task: &Task) -> Result<Stored<Task>> {
        task.basis()?;
        if task.name.len() > 256 {
            return Err(Error::invalid("name", task.name.len(), "at most 256 bytes"));
        }
        let dims = serde_json::to_string(&task.dimensions).map_err(Error::internal)?;
        let key = digest(&[
            task.name.as_bytes(),
            dims.as_bytes(),
            &task.order.to_le_bytes(),
        ]);
        let mut w = self.begin_write().await?;
        let existing: Option<String> =
            sqlx::query_scalar("SELECT digest FROM tasks WHERE task_id = $1")
                .bind(&task.task_id)
                .fetch_optional(&mut *w.tx)
                .await
                .map_err(db)?;
        if let Some(d) = existing {
            drop(w);
            if d == key {
                return Ok(Stored {
                    record: self.get_task(&task.task_id).await?,
                    created: false,
                });
            }
            return Err(Error::AlreadyExists(format!(
                "task {:?} exists with other content",
                task.task_id
            )));
        }
        let created_at: String = sqlx::query_scalar(
            "INSERT INTO tasks (task_id, name, order_k, dimensions, digest) VALUES ($1, $2, $3, $4, $5)
             RETURNING created_at",
        )
        .bind(&task.task_id)
        .bind(&task.name)
        .bind(task.order as i64)
        .bind(&dims)
        .bind(&key)
        .fetch_one(&mut *w.tx)
        .await
        .map_err(db)?;
        w.tx.commit().await.map_err(db)?;
        info!(task_id = %task.task_id, order = task.order, dims = task.dimensions.len(), "task created");
        Ok(Stored {
            record: Task {
                created_at,
                ..task.clone()
            },
            created: true,
        })
    }

    fn task_row(row: &AnyRow) -> Result<Task> {
        let dims: String = row.get("dimensions");
        Ok(Task {
            task_id: row.get("task_id"),
            name: row.get("name"),
            dimensions: serde_json::from_str(&dims).map_err(Error::internal)?,
            order: row.get::<i64, _>("order_k") as usize,
            created_at: row.get("created_at"),
        })
    }

    pub async fn get_task(&self, task_id: &str) -> Result<Task> {
        dyad_kit::validate::client_id("task_id", task_id)?;
        let row = sqlx::query("SELECT * FROM tasks WHERE task_id = $1")
            .bind(task_id)
            .fetch_optional(&self.pool)
            .await
            .map_err(db)?
            .ok_or_else(|| Error::not_found("task", task_id))?;
        Self::task_row(&row)
    }

    pub async fn list_tasks(&self) -> Result<Vec<Task>> {
        let rows = sqlx::query("SELECT * FROM tasks ORDER BY task_id")
            .fetch_all(&self.pool)
            .await
            .map_err(db)?;
        rows.iter().map(Self::task_row).collect()
    }

    /// Validates a demonstration against its task, computes its coefficients, then stores it
    /// in one transaction. The id is the content digest; a repeat returns the stored one.
    pub async fn add_demonstration(&self, d: &NewDemonstration) -> Result<Stored<Demonstration>> {
        let task = self.get_task(&d.task_id).await?;
        let basis = task.basis()?;
        let weight = if d.weight == 0.0 { 1.0 } else { d.weight };
        if !(weight > 0.0 && weight.is_finite()) {
            return Err(Error::invalid("weight", d.weight, "must be finite and > 0"));
        }
        for (name, v) in [
            ("demonstrator", &d.demonstrator),
            ("device", &d.device),
            ("recorded_at", &d.recorded_at),
        ] {
            if v.len() > 256 {
                return Err(Error::invalid(name, v.len(), "at most 256 bytes"));
            }
        }
        let traj = &d.trajectory;
        if traj.states.len() > MAX_VALUES {
            return Err(Error::invalid(
                "values",
                traj.states.len(),
                &format!("a demonstration holds at most {MAX_VALUES} values"),
            ));
        }
        // Trajectory::new already checked the times and shape; the task's bounds and
        // dimensions are checked here.
        let traj = Trajectory::new(traj.dims, traj.times.clone(), traj.states.clone())?;
        check_fits(&basis, &traj)?;
        let coefficients = trajectory_coefficients(&basis, &traj)?;
        let (tb, sb) = (to_blob(&traj.times), to_blob(&traj.states));
        let id = digest(&[
            d.task_id.as_bytes(),
            d.label.name().as_bytes(),
            &weight.to_le_bytes(),
            d.demonstrator.as_bytes(),
            d.device.as_bytes(),
            d.recorded_at.as_bytes(),
            &tb,
            &sb,
        ]);
        let mut w = self.begin_write().await?;
        let exists: Option<String> = sqlx::query_scalar(
            "SELECT demonstration_id FROM demonstrations WHERE demonstration_id = $1",
        )
        .bind(&id)
        .fetch_optional(&mut *w.tx)
        .await
        .map_err(db)?;
        if exists.is_some() {
            drop(w);
            return Ok(Stored {
                record: self.get_demonstration(&id, true).await?,
                created: false,
            });
        }
        let created_at: String = sqlx::query_scalar(
            "INSERT INTO demonstrations (demonstration_id, task_id, label, weight, demonstrator,
                 device, recorded_at, duration_s, samples, times, states, coefficients)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12) RETURNING created_at",
        )
        .bind(&id)
        .bind(&d.task_id)
        .bind(d.label.name())
        .bind(weight)
        .bind(&d.demonstrator)
        .bind(&d.device)
        .bind(&d.recorded_at)
        .bind(traj.duration())
        .bind(traj.len() as i64)
        .bind(tb)
        .bind(sb)
        .bind(to_blob(&coefficients))
        .fetch_one(&mut *w.tx)
        .await
        .map_err(db)?;
        w.tx.commit().await.map_err(db)?;
        info!(demonstration_id = %id, task_id = %d.task_id, label = d.label.name(), samples = traj.len(), "demonstration stored");
        Ok(Stored {
            record: Demonstration {
                demonstration_id: id,
                task_id: d.task_id.clone(),
                label: d.label,
                weight,
                demonstrator: d.demonstrator.clone(),
                device: d.device.clone(),
                recorded_at: d.recorded_at.clone(),
                duration_s: traj.duration(),
                samples: traj.len(),
                trajectory: Some(traj),
                coefficients,
                created_at,
            },
            created: true,
        })
    }

    fn demo_row(row: &AnyRow, dims: usize, with_samples: bool) -> Result<Demonstration> {
        let label: String = row.get("label");
        let trajectory = if with_samples {
            let times = from_blob(&row.get::<Vec<u8>, _>("times"));
            let states = from_blob(&row.get::<Vec<u8>, _>("states"));
            Some(Trajectory {
                dims,
                times,
                states,
            })
        } else {
            None
        };
        Ok(Demonstration {
            demonstration_id: row.get("demonstration_id"),
            task_id: row.get("task_id"),
            label: Label::from_name(&label)
                .ok_or_else(|| Error::internal(format!("stored label {label:?}")))?,
            weight: row.get("weight"),
            demonstrator: row.get("demonstrator"),
            device: row.get("device"),
            recorded_at: row.get("recorded_at"),
            duration_s: row.get("duration_s"),
            samples: row.get::<i64, _>("samples") as usize,
            trajectory,
            coefficients: from_blob(&row.get::<Vec<u8>, _>("coefficients")),
            created_at: row.get("created_at"),
        })
    }

    pub async fn get_demonstration(&self, id: &str, with_samples: bool) -> Result<Demonstration> {
        if id.len() != 32 || !id.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(Error::invalid(
                "demonstration_id",
                format!("{id:?}"),
                "must be 32 hex digits",
            ));
        }
        let row = sqlx::query(
            "SELECT d.*, t.dimensions AS task_dims FROM demonstrations d
             JOIN tasks t USING (task_id) WHERE demonstration_id = $1",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await
        .map_err(db)?
        .ok_or_else(|| Error::not_found("demonstration", id))?;
        let dims: Vec<Dimension> =
            serde_json::from_str(row.get("task_dims")).map_err(Error::internal)?;
        Self::demo_row(&row, dims.len(), with_samples)
    }

    pub async fn list_demonstrations(&self, task_id: &str) -> Result<Vec<Demonstration>> {
        let task = self.get_task(task_id).await?;
        let rows = sqlx::query(
            "SELECT * FROM demonstrations WHERE task_id = $1 ORDER BY created_at, demonstration_id",
        )
        .bind(task_id)
        .fetch_all(&self.pool)
        .await
        .map_err(db)?;
        rows.iter()
            .map(|r| Self::demo_row(r, task.dimensions.len(), false))
            .collect()
    }

    /// The definition built from `ids` (all of the task's demonstrations when empty) with
    /// `beta`: the stored version for this set, or the next version, stored now.
    pub async fn definition(&self, task_id: &str, ids: &[String], beta: f64) -> Result<Definition> {
        let task = self.get_task(task_id).await?;
        let basis = task.basis()?;
        let all = self.list_demonstrations(task_id).await?;
        let mut chosen: Vec<&Demonstration> = if ids.is_empty() {
            all.iter().collect()
        } else {
            let mut v = Vec::with_capacity(ids.len());
            for id in ids {
                let d = all
                    .iter()
                    .find(|d| &d.demonstration_id == id)
                    .ok_or_else(|| {
                        Error::invalid(
                            "demonstration_ids",
                            format!("{id:?}"),
                            &format!("not a demonstration of task {task_id:?}"),
                        )
                    })?;
                v.push(d);
            }
            v
        };
        chosen.sort_by(|a, b| a.demonstration_id.cmp(&b.demonstration_id));
        chosen.dedup_by(|a, b| a.demonstration_id == b.demonstration_id);
        let summaries: Vec<Summary> = chosen
            .iter()
            .map(|d| Summary {
                label: d.label,
                weight: d.weight,
                duration: d.duration_s,
                coefficients: d.coefficients.clone(),
            })
            .collect();
        let (phi, kind) = combine(&basis, &summaries, beta)?;
        let demo_ids: Vec<String> = chosen.iter().map(|d| d.demonstration_id.clone()).collect();
        let weights: Vec<f64> = chosen.iter().map(|d| d.weight).collect();
        let ids_json = serde_json::to_string(&demo_ids).map_err(Error::internal)?;
        let weights_json = serde_json::to_string(&weights).map_err(Error::internal)?;
        let key = digest(&[
            ids_json.as_bytes(),
            weights_json.as_bytes(),
            &beta.to_le_bytes(),
        ]);

        let mut w = self.begin_write().await?;
        let existing: Option<i64> = sqlx::query_scalar(
            "SELECT version FROM definitions WHERE task_id = $1 AND content_key = $2",
        )
        .bind(task_id)
        .bind(&key)
        .fetch_optional(&mut *w.tx)
        .await
        .map_err(db)?;
        if let Some(v) = existing {
            drop(w);
            return self.get_definition(task_id, v as u32).await;
        }
        let version: i64 = sqlx::query_scalar(
            "SELECT COALESCE(MAX(version), 0) + 1 FROM definitions WHERE task_id = $1",
        )
        .bind(task_id)
        .fetch_one(&mut *w.tx)
        .await
        .map_err(db)?;
        let created_at: String = sqlx::query_scalar(
            "INSERT INTO definitions (task_id, version, content_key, kind, beta,
                 demonstration_ids, weights, coefficients)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8) RETURNING created_at",
        )
        .bind(task_id)
        .bind(version)
        .bind(&key)
        .bind(kind.name())
        .bind(beta)
        .bind(&ids_json)
        .bind(&weights_json)
        .bind(to_blob(&phi))
        .fetch_one(&mut *w.tx)
        .await
        .map_err(db)?;
        for id in &demo_ids {
            sqlx::query(
                "INSERT INTO definition_members (task_id, version, demonstration_id) VALUES ($1, $2, $3)",
            )
            .bind(task_id)
            .bind(version)
            .bind(id)
            .execute(&mut *w.tx)
            .await
            .map_err(db)?;
        }
        w.tx.commit().await.map_err(db)?;
        info!(
            task_id,
            version,
            kind = kind.name(),
            demonstrations = demo_ids.len(),
            "definition version stored"
        );
        Ok(Definition {
            task_id: task_id.to_string(),
            version: version as u32,
            kind: kind.name().to_string(),
            beta,
            demonstration_ids: demo_ids,
            weights,
            coefficients: phi,
            created_at,
        })
    }

    /// A stored version (0 means the latest).
    pub async fn get_definition(&self, task_id: &str, version: u32) -> Result<Definition> {
        self.get_task(task_id).await?;
        let row = if version == 0 {
            sqlx::query(
                "SELECT * FROM definitions WHERE task_id = $1 ORDER BY version DESC LIMIT 1",
            )
            .bind(task_id)
            .fetch_optional(&self.pool)
            .await
        } else {
            sqlx::query("SELECT * FROM definitions WHERE task_id = $1 AND version = $2")
                .bind(task_id)
                .bind(i64::from(version))
                .fetch_optional(&self.pool)
                .await
        }
        .map_err(db)?
        .ok_or_else(|| {
            if version == 0 {
                Error::FailedPrecondition(format!(
                    "task {task_id:?} has no definition yet; call GetDefinition first"
                ))
            } else {
                Error::not_found("definition version", &format!("{task_id}/{version}"))
            }
        })?;
        Ok(Definition {
            task_id: row.get("task_id"),
            version: row.get::<i64, _>("version") as u32,
            kind: row.get("kind"),
            beta: row.get("beta"),
            demonstration_ids: serde_json::from_str(row.get("demonstration_ids"))
                .map_err(Error::internal)?,
            weights: serde_json::from_str(row.get("weights")).map_err(Error::internal)?,
            coefficients: from_blob(&row.get::<Vec<u8>, _>("coefficients")),
            created_at: row.get("created_at"),
        })
    }
}

#[cfg(test)]
mod tests;
