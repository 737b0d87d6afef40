//! PostgreSQL: the schema of `migrations/records-postgres/`, applied by sqlx's migrator on a
//! typed connection (it takes PostgreSQL's advisory lock, so several records services starting
//! together migrate once), then the `Any` pool the store's queries run on.

/// The key of the transaction-scoped advisory lock every write holds (`dyadrec` in ASCII):
/// writers of all records services on one database take turns, as SQLite's one writer does.
pub(super) const WRITE_LOCK_KEY: i64 = 0x0064_7961_6472_6563;

/// The migrations of `migrations/records-postgres/`, in version order (the test below keeps
/// the list in step with the files).
pub(super) const MIGRATIONS: dyad_kit::sqlite::Migrations = &[(
    1,
    "init",
    include_str!("../../../../migrations/records-postgres/0001_init.sql"),
)];

pub(super) use dyad_kit::db_url::redacted;

/// Brings the schema at `url` up to date, then opens the store's pool on it.
pub(super) async fn open(url: &str, max_connections: u32) -> anyhow::Result<sqlx::AnyPool> {
    dyad_kit::postgres::open(url, "records", MIGRATIONS, max_connections).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_migrations_match_the_directory() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../migrations/records-postgres");
        dyad_kit::sqlite::check_directory(&dir, MIGRATIONS).unwrap();
    }
}
