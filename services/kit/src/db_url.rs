//! Database URLs of the stores that run on SQLite or PostgreSQL (records, the comms
//! trainer's jobs, the task library): which engine a URL names, the `Any` driver's URL of a
//! SQLite file, and a URL fit for logs.

use std::path::{Path, PathBuf};

/// Where a database URL points.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    Sqlite(PathBuf),
    Postgres(String),
}

/// The engine `url` names: `sqlite://PATH`, `sqlite:PATH` or a plain path (as `dyad up
/// --data-dir` lays the file out) is SQLite; `postgres://` or `postgresql://` is PostgreSQL.
/// `store` names the store in the refusal of any other scheme ("the records store runs on
/// ...").
pub fn parse(url: &str, store: &str) -> anyhow::Result<Target> {
    if let Some(rest) = url
        .strip_prefix("sqlite://")
        .or_else(|| url.strip_prefix("sqlite:"))
    {
        anyhow::ensure!(!rest.is_empty(), "database URL {url:?} names no file");
        anyhow::ensure!(
            !rest.contains('?'),
            "database URL {url:?}: SQLite options are set by the store, not the URL"
        );
        Ok(Target::Sqlite(rest.into()))
    } else if url.starts_with("postgres://") || url.starts_with("postgresql://") {
        Ok(Target::Postgres(url.to_string()))
    } else if url.contains("://") {
        anyhow::bail!(
            "database URL {:?}: the {store} store runs on sqlite:// or postgres://",
            url.split("://").next().unwrap_or_default()
        )
    } else {
        Ok(Target::Sqlite(url.into()))
    }
}

/// The `Any` driver's URL of a SQLite file: the path percent-encoded except for the
/// characters a path needs, so `?`, `#` and `%` in a directory name stay part of it.
pub fn sqlite_url(path: &Path) -> String {
    let mut url = String::from("sqlite://");
    for b in path.to_string_lossy().bytes() {
        if b.is_ascii_alphanumeric() || b"/._-~".contains(&b) {
            url.push(char::from(b));
        } else {
            url.push_str(&format!("%{b:02X}"));
        }
    }
    url
}

/// The database URL a store uses: the first line of `file` when given (a password stays out
/// of the process list), else the environment variable `var`, else the SQLite file
/// `default`. The URL is never a flag, since it can hold a password. An unreadable or empty
/// file is an error naming the `what` store and the file, never the file's contents.
pub fn choose(
    file: Option<&Path>,
    var: &str,
    default: &Path,
    what: &str,
) -> anyhow::Result<String> {
    if let Some(f) = file {
        let text = std::fs::read_to_string(f).map_err(|e| {
            anyhow::anyhow!(
                "cannot read the {what} database URL file {}: {e}",
                f.display()
            )
        })?;
        let line = text.lines().next().unwrap_or_default().trim();
        anyhow::ensure!(
            !line.is_empty(),
            "the {what} database URL file {} is empty",
            f.display()
        );
        return Ok(line.to_string());
    }
    match std::env::var(var) {
        Ok(u) if !u.trim().is_empty() => Ok(u.trim().to_string()),
        _ => default
            .to_str()
            .map(str::to_string)
            .ok_or_else(|| anyhow::anyhow!("{} is not UTF-8", default.display())),
    }
}

/// `url` with any password replaced, for logs and errors.
pub fn redacted(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let (authority, tail) = rest.split_at(rest.find(['/', '?']).unwrap_or(rest.len()));
    match authority.rsplit_once('@') {
        Some((userinfo, host)) => {
            let user = userinfo.split(':').next().unwrap_or_default();
            let hidden = if userinfo.contains(':') { ":***" } else { "" };
            format!("{scheme}://{user}{hidden}@{host}{tail}")
        }
        None => url.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::{choose, redacted, sqlite_url};
    use std::path::Path;

    #[test]
    fn sqlite_urls_keep_odd_directory_names() {
        assert_eq!(
            sqlite_url(Path::new("/tmp/a b?#%/records.db")),
            "sqlite:///tmp/a%20b%3F%23%25/records.db"
        );
    }

    #[test]
    fn a_url_file_comes_first_and_an_empty_one_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("url");
        std::fs::write(&f, "postgres://u:pw@h/db\nignored\n").unwrap();
        let default = dir.path().join("x.db");
        let var = "DYAD_KIT_TEST_UNSET_URL";
        assert_eq!(
            choose(Some(&f), var, &default, "test").unwrap(),
            "postgres://u:pw@h/db"
        );
        assert_eq!(
            choose(None, var, &default, "test").unwrap(),
            default.to_str().unwrap()
        );
        std::fs::write(&f, "\n").unwrap();
        let e = choose(Some(&f), var, &default, "test")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("test database URL file") && e.contains("empty"),
            "{e}"
        );
        let missing = dir.path().join("missing");
        let e = choose(Some(&missing), var, &default, "test")
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot read"), "{e}");
    }

    #[test]
    fn passwords_never_reach_the_logs() {
        assert_eq!(
            redacted("postgres://dyad:s3cret@db.local:5432/records?sslmode=disable"),
            "postgres://dyad:***@db.local:5432/records?sslmode=disable"
        );
        assert_eq!(
            redacted("postgres://dyad@localhost/records"),
            "postgres://dyad@localhost/records"
        );
        assert_eq!(
            redacted("postgres:///records?host=/tmp/pg"),
            "postgres:///records?host=/tmp/pg"
        );
    }
}
