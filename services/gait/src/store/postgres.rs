//! PostgreSQL: the schema of `migrations/gait-postgres/`, applied by sqlx's migrator on a
//! typed connection (under PostgreSQL's advisory lock, so replicas starting together migrate
//! once), then the `Any` pool the store's queries run on.

use std::borrow::Cow;
use std::future::Future;
use std::pin::Pin;

use anyhow::Context as _;
use sqlx::AnyPool;
use sqlx::any::AnyPoolOptions;
use sqlx::error::BoxDynError;
use sqlx::migrate::{Migration, MigrationSource, MigrationType, Migrator};
use sqlx::postgres::PgPoolOptions;

/// The migrations of `migrations/gait-postgres/`, in version order (the test below
/// keeps the list in step with the files).
pub(super) const MIGRATIONS: dyad_kit::sqlite::Migrations = &[(
    1,
    "init",
    include_str!("../../../../migrations/gait-postgres/0001_init.sql"),
)];

/// [`MIGRATIONS`] as sqlx's migrator reads them.
#[derive(Debug, Clone, Copy)]
struct Embedded;

impl MigrationSource<'static> for Embedded {
    fn resolve(self) -> Pin<Box<dyn Future<Output = Result<Vec<Migration>, BoxDynError>> + Send>> {
        let migrations = MIGRATIONS
            .iter()
            .map(|&(version, description, sql)| {
                Migration::new(
                    version,
                    Cow::Borrowed(description),
                    MigrationType::Simple,
                    Cow::Borrowed(sql),
                    false,
                )
            })
            .collect();
        Box::pin(async move { Ok(migrations) })
    }
}

/// Brings the schema at `url` up to date, then opens the store's pool on it.
pub(super) async fn open(url: &str, max_connections: u32) -> anyhow::Result<AnyPool> {
    let shown = dyad_kit::db_url::redacted(url);
    let typed = PgPoolOptions::new()
        .max_connections(1)
        .connect(url)
        .await
        .with_context(|| format!("cannot connect to gait database {shown}"))?;
    let migrated = async {
        Migrator::new(Embedded).await?.run(&typed).await?;
        anyhow::Ok(())
    }
    .await
    .with_context(|| format!("cannot migrate gait database {shown}"));
    typed.close().await;
    migrated?;
    sqlx::any::install_default_drivers();
    AnyPoolOptions::new()
        .max_connections(max_connections)
        .connect(url)
        .await
        .with_context(|| format!("cannot open gait database {shown}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_migrations_match_the_directory() {
        let dir =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../migrations/gait-postgres");
        dyad_kit::sqlite::check_directory(&dir, MIGRATIONS).unwrap();
    }
}
