//! Fitted models in SQLite (`data_dir/gait.db`), versioned by name: each fit of a name adds
//! version n + 1. WAL with `synchronous=FULL`: a fit is expensive to redo and rare, so every
//! committed model survives a power cut; busy timeout 5 s; writes in `BEGIN IMMEDIATE`.

mod migrations;

use std::path::Path;

use dyad_kit::Error;
use sqlx::Row;
use sqlx::sqlite::SqlitePool;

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

/// The model store.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
}

fn db(e: sqlx::Error) -> Error {
    Error::internal(format!("gait store: {e}"))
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
    /// Opens (creating) the database at `path` and runs the migrations.
    pub async fn open(path: &Path) -> anyhow::Result<Store> {
        let pool = dyad_kit::sqlite::open(path, "gait", migrations::MIGRATIONS, 4).await?;
        Ok(Store { pool })
    }

    /// Stores `model` as the next version of `name`; returns the version.
    pub async fn put(&self, name: &str, model: &Model) -> Result<u32, Error> {
        check_name(name)?;
        let bytes = codec::encode(model);
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(db)?;
        let last: Option<i64> =
            sqlx::query_scalar("SELECT MAX(version) FROM models WHERE name = ?")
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
            "INSERT INTO models (name, version, created_at, channels, mode_count, basis, bytes) VALUES (?, ?, ?, ?, ?, ?, ?)",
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
                sqlx::query("SELECT version, bytes FROM models WHERE name = ? AND version = ?")
                    .bind(name)
                    .bind(i64::from(v))
                    .fetch_optional(&self.pool)
                    .await
                    .map_err(db)?
            }
            None => sqlx::query(
                "SELECT version, bytes FROM models WHERE name = ? ORDER BY version DESC LIMIT 1",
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
