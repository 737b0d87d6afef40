//! Opening a service's own SQLite database the one way every Dyad store does (feature
//! `sqlite`): the file and its directory created if missing, WAL, `synchronous=FULL`, a busy
//! timeout, foreign keys on, and the store's migrations (embedded in the binary) applied.

use std::borrow::Cow;
use std::future::Future;
use std::path::Path;
use std::pin::Pin;
use std::time::Duration;

use anyhow::Context as _;
use sqlx::SqlitePool;
use sqlx::error::BoxDynError;
use sqlx::migrate::{Migration, MigrationSource, MigrationType, Migrator};
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

/// How long a writer waits for another process's lock before giving up.
pub const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// A store's migrations, embedded with `include_str!`: `(version, description, sql)` in
/// version order, as the files `migrations/<store>/NNNN_<description>.sql` hold them.
///
/// `sqlx::migrate!` would embed them too, but it lives in sqlx's proc-macro crate, which the
/// workspace keeps out of the build (it would compile SQLite a second time for the host).
/// `Migration::new` computes the same checksums the macro does. [`check_directory`] keeps a
/// list in step with its directory (each store's tests call it).
pub type Migrations = &'static [(i64, &'static str, &'static str)];

/// [`Migrations`] as sqlx's migrator reads them (the PostgreSQL stores' too).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Embedded(pub(crate) Migrations);

impl MigrationSource<'static> for Embedded {
    fn resolve(self) -> Pin<Box<dyn Future<Output = Result<Vec<Migration>, BoxDynError>> + Send>> {
        let migrations = self
            .0
            .iter()
            .map(|&(version, description, sql)| {
                Migration::new(
                    version,
                    Cow::Borrowed(description),
                    MigrationType::Simple,
                    Cow::Borrowed(sql),
                    sql.starts_with("-- no-transaction"),
                )
            })
            .collect();
        Box::pin(async move { Ok(migrations) })
    }
}

/// Opens (creating if missing, parent directory included) the `what` database at `path` with
/// at most `max_connections` connections, and brings its schema up to date.
pub async fn open(
    path: &Path,
    what: &str,
    migrations: Migrations,
    max_connections: u32,
) -> anyhow::Result<SqlitePool> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create directory {}", dir.display()))?;
    }
    let options = SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(true)
        // WAL: readers never block the writer, and a commit is one sequential append.
        .journal_mode(SqliteJournalMode::Wal)
        // FULL, not NORMAL: in WAL mode NORMAL skips the fsync at commit, so a power loss can
        // drop the last transactions even though the caller was told they were stored. The
        // stores hold health data and results that are costly to redo, and writes are few.
        .synchronous(SqliteSynchronous::Full)
        .busy_timeout(BUSY_TIMEOUT)
        // Foreign keys are off by default in SQLite; parent checks and cascades rely on them.
        .foreign_keys(true);
    let pool = SqlitePoolOptions::new()
        .max_connections(max_connections)
        .connect_with(options)
        .await
        .with_context(|| format!("cannot open {what} database {}", path.display()))?;
    Migrator::new(Embedded(migrations))
        .await?
        .run(&pool)
        .await
        .with_context(|| format!("cannot migrate {what} database {}", path.display()))?;
    Ok(pool)
}

/// Checks that `migrations` are exactly the `.sql` files of `dir` (`NNNN_<description>.sql`),
/// in order and with the same text: an error names the first difference.
pub fn check_directory(dir: &Path, migrations: Migrations) -> anyhow::Result<()> {
    let mut on_disk = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot read {}", dir.display()))? {
        let path = entry?.path();
        if path.extension().is_none_or(|x| x != "sql") {
            continue;
        }
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .with_context(|| format!("{} is not UTF-8", path.display()))?;
        let (version, description) = name
            .split_once('_')
            .with_context(|| format!("{name}.sql is not named NNNN_description.sql"))?;
        let version: i64 = version
            .parse()
            .with_context(|| format!("{name}.sql does not start with a version number"))?;
        // sqlx's convention: underscores in a file's description are spaces.
        on_disk.push((
            version,
            description.replace('_', " "),
            std::fs::read_to_string(&path)?,
        ));
    }
    on_disk.sort();
    let embedded: Vec<(i64, String, String)> = migrations
        .iter()
        .map(|&(v, d, s)| (v, d.to_string(), s.to_string()))
        .collect();
    if on_disk.len() != embedded.len() {
        anyhow::bail!(
            "{} has {} migrations, the binary embeds {}",
            dir.display(),
            on_disk.len(),
            embedded.len()
        );
    }
    for (disk, emb) in on_disk.iter().zip(&embedded) {
        if disk != emb {
            anyhow::bail!(
                "migration {} ({}) in {} differs from the embedded one ({} {})",
                disk.0,
                disk.1,
                dir.display(),
                emb.0,
                emb.1
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: Migrations = &[
        (1, "init", "CREATE TABLE a (id INTEGER PRIMARY KEY);\n"),
        (
            2,
            "more",
            "CREATE TABLE b (id INTEGER PRIMARY KEY, a INTEGER REFERENCES a(id));\n",
        ),
    ];

    #[tokio::test]
    async fn opens_migrates_and_reopens() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/x.db");
        let pool = open(&path, "test", TWO, 2).await.unwrap();
        let fk: i64 = sqlx::query_scalar("PRAGMA foreign_keys")
            .fetch_one(&pool)
            .await
            .unwrap();
        assert_eq!(fk, 1);
        let mode: String = sqlx::query_scalar("PRAGMA journal_mode")
            .fetch_one(&pool)
            .await
            .unwrap();
        assert_eq!(mode, "wal");
        pool.close().await;
        // A second open finds the schema current and changes nothing.
        let pool = open(&path, "test", TWO, 2).await.unwrap();
        let n: i64 = sqlx::query_scalar("SELECT count(*) FROM _sqlx_migrations")
            .fetch_one(&pool)
            .await
            .unwrap();
        assert_eq!(n, 2);
    }

    #[test]
    fn the_directory_check_names_what_differs() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("0001_init.sql"), TWO[0].2).unwrap();
        assert!(check_directory(dir.path(), &TWO[..1]).is_ok());
        let e = check_directory(dir.path(), TWO).unwrap_err().to_string();
        assert!(
            e.contains("has 1 migrations") && e.contains("embeds 2"),
            "{e}"
        );
        std::fs::write(
            dir.path().join("0001_init.sql"),
            "CREATE TABLE z (id INTEGER);",
        )
        .unwrap();
        let e = check_directory(dir.path(), &TWO[..1])
            .unwrap_err()
            .to_string();
        assert!(e.contains("migration 1 (init)"), "{e}");
    }
}
