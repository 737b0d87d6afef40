//! `dyad-records`: participants, clinical assessments, sessions, trials with their raw time
//! series, scores and an audit log, in SQLite or PostgreSQL, chosen by the database URL
//! (SPEC.md section 2; issue 14).
//!
//! - [`model`]: the records' own types, which the store reads and writes;
//! - [`store`]: the [`Store`]: transactional, idempotent writes (client-chosen ids), each with
//!   its audit row; durable on power loss (WAL + `synchronous=FULL`); one module per entity;
//! - [`validate`]: record checks, run before anything is written;
//! - [`view`]: what each role sees (researchers: pseudonymous views);
//! - [`cli`]: `dyad records export|erase`, on the database file directly;
//! - [`server`]: the gRPC service (role checks, proto <-> domain through `convert`) and
//!   [`serve`].
//!
//! Participant data is health data: participants are known by pseudonymous codes only, and
//! logs and the audit log carry ids, never codes or details.

pub mod cli;
mod convert;
mod digest;
pub mod model;
pub mod server;
pub mod store;
pub mod validate;
pub mod view;

#[cfg(test)]
mod proptests;
#[cfg(test)]
mod tests;

pub use server::{DATABASE_URL_ENV, RecordsService, database_url, serve, serve_url};
pub use store::{CalibrationScope, ExportScope, ExportWhat, ScoreScope, Store, Stored};
