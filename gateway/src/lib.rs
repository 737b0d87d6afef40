//! The Dyad gateway: clinic sessions end to end over the platform's gRPC services.
//!
//! - [`clinic`]: the `dyad.clinic.v1.Clinic` service; the only orchestrator. It reaches the
//!   device simulator, records and assessment through gRPC clients only.
//! - [`platform`]: starts every service in one process on loopback (for `dyad up`,
//!   `dyad demo` and the end-to-end tests), each on its own real gRPC port.
//! - [`cli`]: the `dyad` command.

pub mod cli;
pub mod clinic;
pub mod demo;
pub mod platform;

/// Version of the gateway, reported in session records.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
