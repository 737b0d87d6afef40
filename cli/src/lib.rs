//! The `dyad` command and the whole platform in one process.
//!
//! - [`platform`]: the one table of services ([`platform::Service`]) and starting all of them
//!   on loopback ports, each speaking real gRPC (for `dyad up`, `dyad demo` and the
//!   end-to-end tests);
//! - [`demo`]: `dyad demo`, a clinic session for a simulated participant;
//! - [`token`]: `dyad token`, the bearer tokens of a data directory;
//! - [`cli`]: the command line itself.
//!
//! This crate links every service so that one binary can serve each of them; the gateway
//! library it serves links none of them and reaches them only through gRPC.

pub mod cli;
pub mod demo;
pub mod platform;
pub mod token;
