//! `dyad-kit`: what every Dyad server shares.
//!
//! - [`error`]: the closed error enum every domain error maps into, and its gRPC codes;
//! - [`auth`]: the caller's pseudonymous actor id and role, read from request metadata;
//! - [`server`]: bootstrap of a gRPC server with health, reflection and bounded limits;
//! - [`telemetry`]: structured logging setup;
//! - [`deadline`]: passing a request's remaining deadline downstream;
//! - [`client`]: lazily connected, bounded channels between services;
//! - [`rng`], [`time`]: seeded choices and timestamps without extra crates.

pub mod auth;
pub mod client;
pub mod deadline;
pub mod error;
pub mod rng;
pub mod server;
pub mod telemetry;
pub mod time;
pub mod validate;

pub use error::{Error, Result};
