//! PostgreSQL for tests: the server at `DYAD_TEST_PG_URL` (as `scripts/pg-test.sh` sets it),
//! or else a throwaway cluster that `scripts/pg-test.sh --watch` starts once per test process
//! and removes when the process has exited. Each test gets a fresh database on it.
//!
//! Included with `#[path]` by the unit tests (`src/tests`) and the integration tests.

#![allow(dead_code)]

use std::io::BufRead as _;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU32, Ordering};

use sqlx::Connection as _;

/// Set to a server's URL (a throwaway one: tests create databases on it) to run the whole
/// records suite on PostgreSQL instead of SQLite.
pub const URL_VAR: &str = "DYAD_TEST_PG_URL";

/// Whether `DYAD_TEST_PG_URL` asks for the whole suite on PostgreSQL.
pub fn suite_on_postgres() -> bool {
    std::env::var(URL_VAR).is_ok_and(|u| !u.is_empty())
}

fn have_binaries() -> bool {
    std::fs::read_dir("/usr/lib/postgresql").is_ok_and(|dirs| {
        dirs.flatten()
            .any(|d| d.path().join("bin/initdb").is_file() && d.path().join("bin/pg_ctl").is_file())
    })
}

/// The server's URL, or why there is none (no PostgreSQL binaries on this machine).
pub fn server() -> Result<&'static str, &'static str> {
    static SERVER: OnceLock<Result<String, String>> = OnceLock::new();
    SERVER
        .get_or_init(|| {
            if suite_on_postgres() {
                return Ok(std::env::var(URL_VAR).unwrap());
            }
            if !have_binaries() {
                return Err(format!(
                    "{URL_VAR} is not set and there are no PostgreSQL binaries in \
                     /usr/lib/postgresql/*/bin"
                ));
            }
            // The workspace's script, found from whichever crate includes this file.
            let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .ancestors()
                .map(|d| d.join("scripts/pg-test.sh"))
                .find(|p| p.is_file())
                .expect("scripts/pg-test.sh above the crate");
            let mut child = std::process::Command::new(script)
                .arg("--watch")
                .arg(std::process::id().to_string())
                .stdin(std::process::Stdio::null())
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::inherit())
                .spawn()
                .expect("start scripts/pg-test.sh");
            let mut line = String::new();
            std::io::BufReader::new(child.stdout.take().unwrap())
                .read_line(&mut line)
                .expect("read the cluster's URL");
            let url = line.trim().to_string();
            assert!(
                url.starts_with("postgres://"),
                "scripts/pg-test.sh --watch printed no URL (its errors are above)"
            );
            // The script stays behind, watching this process; it is not waited for.
            drop(child);
            Ok(url)
        })
        .as_deref()
        .map_err(String::as_str)
}

/// `url` with its database replaced by `db` (any `?options` kept).
fn with_database(url: &str, db: &str) -> String {
    let (base, query) = url
        .split_once('?')
        .map_or((url, None), |(b, q)| (b, Some(q)));
    let (scheme, rest) = base.split_once("://").expect("a URL");
    let authority = rest.split('/').next().unwrap_or_default();
    match query {
        Some(q) => format!("{scheme}://{authority}/{db}?{q}"),
        None => format!("{scheme}://{authority}/{db}"),
    }
}

/// A fresh, empty database on the server; `None` (with the reason printed) when there is no
/// server.
pub async fn fresh_database(what: &str) -> Option<String> {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let server = match server() {
        Ok(url) => url,
        Err(reason) => {
            eprintln!("{what}: skipped on PostgreSQL: {reason}");
            return None;
        }
    };
    let name = format!(
        "records_t{}_{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    );
    let mut admin = sqlx::PgConnection::connect(server)
        .await
        .expect("connect to the test PostgreSQL server");
    sqlx::query(&format!("CREATE DATABASE {name}"))
        .execute(&mut admin)
        .await
        .expect("create a test database");
    admin.close().await.ok();
    Some(with_database(server, &name))
}
