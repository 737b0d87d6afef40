//! Opening a service's store on PostgreSQL the one way every Dyad store does (feature
//! `postgres`): the store's embedded migrations applied by sqlx's migrator on a typed
//! connection (it takes PostgreSQL's advisory lock, so replicas and workers starting together
//! migrate once), then the `Any` pool the store's queries run on.

use anyhow::Context as _;
use sqlx::AnyPool;
use sqlx::any::AnyPoolOptions;
use sqlx::migrate::Migrator;
use sqlx::postgres::PgPoolOptions;

use crate::db_url::redacted;
use crate::sqlite::{Embedded, Migrations};

/// Brings the schema of the `what` database at `url` up to date with `migrations`, then
/// opens a pool of at most `max_connections` on it. Errors name the store and the URL with
/// its password hidden.
pub async fn open(
    url: &str,
    what: &str,
    migrations: Migrations,
    max_connections: u32,
) -> anyhow::Result<AnyPool> {
    let shown = redacted(url);
    let typed = PgPoolOptions::new()
        .max_connections(1)
        .connect(url)
        .await
        .with_context(|| format!("cannot connect to {what} database {shown}"))?;
    let migrated = async {
        Migrator::new(Embedded(migrations))
            .await?
            .run(&typed)
            .await?;
        anyhow::Ok(())
    }
    .await
    .with_context(|| format!("cannot migrate {what} database {shown}"));
    typed.close().await;
    migrated?;
    sqlx::any::install_default_drivers();
    AnyPoolOptions::new()
        .max_connections(max_connections)
        .connect(url)
        .await
        .with_context(|| format!("cannot open {what} database {shown}"))
}

/// The SQLite file of a store that also runs on PostgreSQL: the file opened (created with its
/// directory, WAL, migrated) as [`crate::sqlite::open`] does, then an `Any` pool of at most
/// `max_connections` on it, with the per-connection settings that do not persist in the file
/// (foreign keys, `synchronous=FULL`, the busy timeout), so the store's queries are the same
/// on both engines.
pub async fn open_sqlite(
    path: &std::path::Path,
    what: &str,
    migrations: Migrations,
    max_connections: u32,
) -> anyhow::Result<AnyPool> {
    use sqlx::Executor as _;
    crate::sqlite::open(path, what, migrations, 1)
        .await?
        .close()
        .await;
    sqlx::any::install_default_drivers();
    // Absolute and without `..`: the URL's parser would fold dot segments and read a
    // relative path's first directory as a host.
    let absolute = std::fs::canonicalize(path)
        .with_context(|| format!("cannot resolve {what} database {}", path.display()))?;
    AnyPoolOptions::new()
        .max_connections(max_connections)
        .after_connect(|conn, _meta| {
            Box::pin(async move {
                conn.execute(
                    format!(
                        "PRAGMA foreign_keys = ON; PRAGMA synchronous = FULL; \
                         PRAGMA busy_timeout = {};",
                        crate::sqlite::BUSY_TIMEOUT.as_millis()
                    )
                    .as_str(),
                )
                .await
                .map(drop)
            })
        })
        .connect(&crate::db_url::sqlite_url(&absolute))
        .await
        .with_context(|| format!("cannot open {what} database {}", path.display()))
}
