//! The Dyad gateway: clinic sessions end to end over the platform's gRPC services.
//!
//! [`clinic`] is the `dyad.clinic.v1.Clinic` service, the only orchestrator. It reaches the
//! device simulator, records and assessment through gRPC clients only; this crate links no
//! service (the `dyad` command in `cli/` does, to serve them all from one binary).
//!
//! [`research`] serves gait and the task library on the gateway's port, as authenticated
//! pass-throughs balanced over their replicas.

pub mod clinic;
pub mod http;
pub mod protocol;
pub mod report;
pub mod research;

/// Version of the gateway, reported in session records.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
