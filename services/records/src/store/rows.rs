//! What every entity's queries share: reading typed columns, existence and key look-ups, and
//! the mapping of database failures onto the closed error enum.

use dyad_kit::{Error, Result};
use sqlx::AnyPool;
use sqlx::any::AnyRow;
use sqlx::{Any, Row};

/// Whether a database error code says "try again": SQLite's BUSY (5; its extended codes keep
/// 5 in the low byte), or a PostgreSQL SQLSTATE (always five characters) of a serialization
/// failure or deadlock (class 40), a lost connection (class 08), too many connections or
/// another resource shortage (class 53), or a server shutting down or starting (57P0x).
fn retryable_code(code: &str) -> bool {
    if code.len() == 5 {
        ["40", "08", "53"]
            .iter()
            .any(|class| code.starts_with(class))
            || code.starts_with("57P0")
    } else {
        code.parse::<i32>().is_ok_and(|c| c & 0xff == 5)
    }
}

/// Maps a database failure onto the closed error enum. Lock contention that outlasted the
/// busy timeout, and a PostgreSQL server that is unreachable or asks for a retry, are
/// retryable (UNAVAILABLE); anything else is a bug or a broken disk, logged in full by the
/// conversion into a status and sent only as "internal error".
pub(super) fn db(e: sqlx::Error) -> Error {
    let retry = match &e {
        sqlx::Error::Database(d) => d.code().is_some_and(|c| retryable_code(&c)),
        sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed | sqlx::Error::Io(_) => true,
        _ => false,
    };
    if retry {
        tracing::warn!(error = %e, "records database busy or unreachable");
        Error::Unavailable("the records database is busy or unreachable; retry".into())
    } else {
        Error::internal(format!("records database: {e}"))
    }
}

/// A column of `row`.
pub(super) fn get<'r, T>(row: &'r AnyRow, column: &str) -> Result<T>
where
    T: sqlx::Decode<'r, Any> + sqlx::Type<Any>,
{
    row.try_get(column).map_err(db)
}

/// A 0/1 INTEGER column that holds a flag. Flags are integers on both engines (not
/// PostgreSQL's BOOLEAN), so one query reads and writes them the same way.
pub(super) fn get_bool(row: &AnyRow, column: &str) -> Result<bool> {
    match get::<i64>(row, column)? {
        0 => Ok(false),
        1 => Ok(true),
        v => Err(Error::internal(format!(
            "stored {column} = {v} is not 0 or 1"
        ))),
    }
}

/// A flag as the 0/1 INTEGER it is stored as.
pub(super) fn flag(b: bool) -> i64 {
    i64::from(b)
}

/// An INTEGER column that holds a `u32` (the schema's CHECKs keep it in range).
pub(super) fn get_u32(row: &AnyRow, column: &str) -> Result<u32> {
    let v: i64 = get(row, column)?;
    u32::try_from(v).map_err(|_| Error::internal(format!("stored {column} = {v} is out of range")))
}

/// An enum column, stored by its proto name (`SIDE_LEFT`, see the migration's conventions);
/// `parse` is the enum's `from_str_name`. Writing is the enum's own `as_str_name`.
pub(super) fn stored_enum<E>(
    row: &AnyRow,
    column: &str,
    parse: fn(&str) -> Option<E>,
) -> Result<E> {
    let name: String = get(row, column)?;
    parse(&name).ok_or_else(|| Error::internal(format!("stored {column} = {name:?} is not known")))
}

/// Whether `sql` (a `SELECT 1 ... WHERE key = $1`) finds a row.
pub(super) async fn exists<'e, E>(executor: E, sql: &str, key: &str) -> Result<bool>
where
    E: sqlx::Executor<'e, Database = Any>,
{
    let row = sqlx::query(sql)
        .bind(key)
        .fetch_optional(executor)
        .await
        .map_err(db)?;
    Ok(row.is_some())
}

/// The record that `sql` (a `SELECT ... WHERE key = $1`) finds, read by `from_row`.
pub(super) async fn fetch_by_key<'e, E, T>(
    executor: E,
    sql: &str,
    key: &str,
    from_row: fn(&AnyRow) -> Result<T>,
) -> Result<Option<T>>
where
    E: sqlx::Executor<'e, Database = Any>,
{
    sqlx::query(sql)
        .bind(key)
        .fetch_optional(executor)
        .await
        .map_err(db)?
        .as_ref()
        .map(from_row)
        .transpose()
}

/// [`fetch_by_key`], NOT_FOUND naming `kind` and the key when there is no such record.
pub(super) async fn require_by_key<'e, E, T>(
    executor: E,
    sql: &str,
    kind: &str,
    key: &str,
    from_row: fn(&AnyRow) -> Result<T>,
) -> Result<T>
where
    E: sqlx::Executor<'e, Database = Any>,
{
    fetch_by_key(executor, sql, key, from_row)
        .await?
        .ok_or_else(|| Error::not_found(kind, key))
}

/// A kind of record that others are created and listed under.
#[derive(Debug, Clone, Copy)]
pub(super) struct ParentKind {
    /// As NOT_FOUND names it ("participant").
    pub name: &'static str,
    /// The request field that holds its id ("participant_id").
    pub id_field: &'static str,
    /// `SELECT 1 FROM <its table> WHERE <its id> = $1`.
    pub exists_sql: &'static str,
}

/// The parent of assessments and sessions.
pub(super) const PARTICIPANT: ParentKind = ParentKind {
    name: "participant",
    id_field: "participant_id",
    exists_sql: "SELECT 1 FROM participants WHERE participant_id = $1",
};
/// The parent of trials.
pub(super) const SESSION: ParentKind = ParentKind {
    name: "session",
    id_field: "session_id",
    exists_sql: "SELECT 1 FROM sessions WHERE session_id = $1",
};
/// The parent of scores.
pub(super) const TRIAL: ParentKind = ParentKind {
    name: "trial",
    id_field: "trial_id",
    exists_sql: "SELECT 1 FROM trials WHERE trial_id = $1",
};

/// NOT_FOUND unless the `kind` with this id exists (the check before listing what it holds);
/// the id is first checked as a client id.
pub(super) async fn require_exists(pool: &AnyPool, kind: ParentKind, id: &str) -> Result<()> {
    dyad_kit::validate::client_id(kind.id_field, id)?;
    if exists(pool, kind.exists_sql, id).await? {
        Ok(())
    } else {
        Err(Error::not_found(kind.name, id))
    }
}
