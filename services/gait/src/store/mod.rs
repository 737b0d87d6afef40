//! Fitted models, versioned by name: each fit of a name adds version n + 1. In one SQLite
//! file (`data_dir/gait.db`, the default) or a PostgreSQL database, chosen by the database
//! URL, through sqlx's `Any` driver (the same queries with `$1, $2, ...` placeholders, the same
//! table in `migrations/gait/` and `migrations/gait-postgres/`).
//!
//! SQLite: WAL with `synchronous=FULL` (a fit is expensive to redo and rare, so every
//! committed model survives a power cut), busy timeout 5 s, writes in `BEGIN IMMEDIATE`.
//! PostgreSQL: a write holds a transaction-scoped advisory lock, so two gait services on one
//! database (replicas) number the versions of a name without a gap or a clash, as writers of
//! one SQLite file do.

mod migrations;
pub mod postgres;

use std::path::Path;

use dyad_kit::Error;
use dyad_kit::db_url::Target;
use sqlx::{AnyPool, Row};
use tracing::info;

use crate::codec;
use crate::ncd::Model;

/// A stored model and its identity.
#[derive(Debug, Clone, PartialEq)]
pub struct Stored {
    /// Model name.
    pub name: String,
    /// Version (1, 2, ...).
    pub version: u32,
    /// The bytes as stored.
    pub bytes: Vec<u8>,
    /// The decoded model.
    pub model: Model,
}

/// The environment variable holding gait's database URL.
pub const URL_VAR: &str = "DYAD_GAIT_DATABASE_URL";

/// Most connections of the store's pool.
const MAX_CONNECTIONS: u32 = 4;

/// The advisory lock key PostgreSQL writers take for their transaction ("dyadgait").
const PG_WRITE_LOCK: i64 = 0x6479_6164_6761_6974;

/// The database engine a store runs on, chosen by its URL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// One file on this machine (`sqlite://PATH`, or a plain path).
    Sqlite,
    /// A shared server (`postgres://...`).
    Postgres,
}

/// The model store.
#[derive(Debug, Clone)]
pub struct Store {
    pool: AnyPool,
    backend: Backend,
}

fn db(e: sqlx::Error) -> Error {
    match &e {
        sqlx::Error::Database(d) if d.message().contains("database is locked") => {
            Error::Unavailable("the gait store is busy; retry".into())
        }
        sqlx::Error::PoolTimedOut | sqlx::Error::Io(_) => {
            Error::Unavailable("the gait database is busy or unreachable; retry".into())
        }
        _ => Error::internal(format!("gait store: {e}")),
    }
}

/// The database URL gait uses: the first line of `file` when given, else
/// `DYAD_GAIT_DATABASE_URL`, else the SQLite file `default` (the URL is never a flag: it can
/// hold a password).
pub fn database_url(file: Option<&Path>, default: &Path) -> anyhow::Result<String> {
    dyad_kit::db_url::choose(file, URL_VAR, default, "gait")
}

/// Checks a model name: 1-128 of letters, digits, '-', '_', '.'.
pub fn check_name(name: &str) -> Result<(), Error> {
    let ok = !name.is_empty()
        && name.len() <= 128
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if ok {
        Ok(())
    } else {
        Err(Error::invalid(
            "name",
            format!("{name:?}"),
            "1-128 characters of letters, digits, '-', '_', '.'",
        ))
    }
}

/// Splits "<name>@<version>" (or "<name>" for the latest).
pub fn parse_id(id: &str) -> Result<(String, Option<u32>), Error> {
    let (name, version) = match id.split_once('@') {
        Some((n, v)) => {
            let v: u32 = v.parse().ok().filter(|v| *v >= 1).ok_or_else(|| {
                Error::invalid(
                    "model_id",
                    format!("{id:?}"),
                    "the version after '@' must be an integer >= 1",
                )
            })?;
            (n, Some(v))
        }
        None => (id, None),
    };
    check_name(name).map_err(|_| {
        Error::invalid(
            "model_id",
            format!("{id:?}"),
            "expected <name>@<version> or <name>",
        )
    })?;
    Ok((name.to_string(), version))
}

impl Store {
    /// Opens (creating) the SQLite database at `path` and runs the migrations.
    pub async fn open(path: &Path) -> anyhow::Result<Store> {
        // The kit's opener creates the file, sets WAL (kept by the file) and migrates.
        let pool =
            dyad_kit::postgres::open_sqlite(path, "gait", migrations::MIGRATIONS, MAX_CONNECTIONS)
                .await?;
        info!(path = %path.display(), "gait database open");
        Ok(Store {
            pool,
            backend: Backend::Sqlite,
        })
    }

    /// Opens the database a URL names (`sqlite://PATH` or a plain path, or
    /// `postgres://USER@HOST/DB`) and brings its schema up to date.
    pub async fn connect(url: &str) -> anyhow::Result<Store> {
        match dyad_kit::db_url::parse(url, "gait")? {
            Target::Sqlite(path) => Store::open(&path).await,
            Target::Postgres(url) => {
                let pool = postgres::open(&url, MAX_CONNECTIONS).await?;
                info!(url = %dyad_kit::db_url::redacted(&url), "gait database open (PostgreSQL)");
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

    /// Closes the pool.
    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// Stores `model` as the next version of `name`; returns the version.
    pub async fn put(&self, name: &str, model: &Model) -> Result<u32, Error> {
        check_name(name)?;
        let bytes = codec::encode(model);
        let mut tx = match self.backend {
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
        let last: Option<i64> =
            sqlx::query_scalar("SELECT MAX(version) FROM models WHERE name = $1")
                .bind(name)
                .fetch_one(&mut *tx)
                .await
                .map_err(db)?;
        let version = last.unwrap_or(0) + 1;
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        sqlx::query(
            "INSERT INTO models (name, version, created_at, channels, mode_count, basis, bytes) VALUES ($1, $2, $3, $4, $5, $6, $7)",
        )
        .bind(name)
        .bind(version)
        .bind(now.to_string())
        .bind(model.channel_names.len() as i64)
        .bind(model.modes() as i64)
        .bind(model.basis.name())
        .bind(&bytes)
        .execute(&mut *tx)
        .await
        .map_err(db)?;
        tx.commit().await.map_err(db)?;
        u32::try_from(version).map_err(Error::internal)
    }

    /// Loads `name` at `version` (latest when `None`).
    pub async fn get(&self, name: &str, version: Option<u32>) -> Result<Stored, Error> {
        let row = match version {
            Some(v) => {
                sqlx::query("SELECT version, bytes FROM models WHERE name = $1 AND version = $2")
                    .bind(name)
                    .bind(i64::from(v))
                    .fetch_optional(&self.pool)
                    .await
                    .map_err(db)?
            }
            None => sqlx::query(
                "SELECT version, bytes FROM models WHERE name = $1 ORDER BY version DESC LIMIT 1",
            )
            .bind(name)
            .fetch_optional(&self.pool)
            .await
            .map_err(db)?,
        };
        let id = match version {
            Some(v) => format!("{name}@{v}"),
            None => name.to_string(),
        };
        let row = row.ok_or_else(|| Error::not_found("model", &id))?;
        let v: i64 = row.try_get("version").map_err(db)?;
        let bytes: Vec<u8> = row.try_get("bytes").map_err(db)?;
        let model = codec::decode(&bytes)
            .map_err(|e| Error::internal(format!("stored model {id}: {e}")))?;
        Ok(Stored {
            name: name.to_string(),
            version: u32::try_from(v).map_err(Error::internal)?,
            bytes,
            model,
        })
    }
}

#[cfg(test)]
mod tests;
