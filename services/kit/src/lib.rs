//! `dyad-kit`: what every Dyad server shares.
//!
//! - [`error`]: the closed error enum every domain error maps into, and its gRPC codes;
//! - [`auth`]: the caller's pseudonymous actor id and role, read from request metadata;
//! - [`server`]: bootstrap of a gRPC server with health, reflection and bounded limits;
//! - [`telemetry`]: structured logging setup.

pub mod auth;
pub mod error;
pub mod server;
pub mod telemetry;
pub mod validate;

pub use error::{Error, Result};
