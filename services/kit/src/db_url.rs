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
