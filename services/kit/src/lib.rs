//! `dyad-kit`: what every Dyad server shares.
//!
//! - [`error`]: the closed error enum every domain error maps into, and its gRPC codes;
//! - [`auth`]: who is calling: bearer tokens checked in front of every service, roles;
//! - [`tokens`]: the hashed token store and the platform's service token;
//! - [`server`]: bootstrap of a gRPC server with health, reflection and bounded limits;
//! - [`telemetry`]: structured logging setup (stderr, a log file, or off);
//! - [`progress`]: a progress bar on stderr for long commands;
//! - [`deadline`]: passing a request's remaining deadline downstream;
//! - [`client`]: lazily connected, bounded channels between services;
//! - [`tls`]: TLS (rustls) on listeners and channels, mutual TLS as an option;
//! - [`records`]: the typed records client the gateway and assessment share;
//! - `sqlite` (feature `sqlite`): opening a store's SQLite file and running its migrations;
//! - [`rng`], [`time`]: seeded choices and timestamps without extra crates.

pub mod auth;
pub mod client;
pub mod db_url;
pub mod deadline;
pub mod error;
#[cfg(feature = "postgres")]
pub mod postgres;
pub mod progress;
pub mod records;
pub mod rng;
pub mod server;
#[cfg(any(test, feature = "sqlite"))]
pub mod sqlite;
pub mod telemetry;
pub mod time;
pub mod tls;
pub mod tokens;
pub mod validate;

pub use error::{Error, Result};
