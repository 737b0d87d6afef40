//! PostgreSQL: the schema of `migrations/comms-trainer-postgres/`, applied by sqlx's migrator
//! on a typed connection (under PostgreSQL's advisory lock, so a service and several workers
//! starting together migrate once), then the `Any` pool the store's queries run on.

/// The migrations of `migrations/comms-trainer-postgres/`, in version order (the test below
/// keeps the list in step with the files).
pub(super) const MIGRATIONS: dyad_kit::sqlite::Migrations = &[(
    1,
    "init",
    include_str!("../../../../migrations/comms-trainer-postgres/0001_init.sql"),
)];

pub use dyad_kit::db_url::redacted;

/// Brings the schema at `url` up to date, then opens the store's pool on it.
pub(super) async fn open(url: &str, max_connections: u32) -> anyhow::Result<sqlx::AnyPool> {
    dyad_kit::postgres::open(url, "comms", MIGRATIONS, max_connections).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_migrations_match_the_directory() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../migrations/comms-trainer-postgres");
        dyad_kit::sqlite::check_directory(&dir, MIGRATIONS).unwrap();
    }
}
