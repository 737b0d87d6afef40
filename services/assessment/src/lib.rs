//! QADR assessment: frequency-based metrics of motion (thesis chapters 2 and 3; SPEC §3).
//!
//! [`standard`] is the platform's default method. The domain code here has no gRPC in it;
//! [`server`] maps protobuf onto it.

pub mod records_link;
pub mod server;
pub mod standard;
pub mod stats;

pub use server::{Config, serve};

/// Version of the scoring code, recorded with every score.
pub const CODE_VERSION: &str = concat!("dyad-assessment ", env!("CARGO_PKG_VERSION"));

/// Upper edge of the analysed band in Hz (SPEC §3: `0 < f_k <= 4 Hz`).
pub const BAND_MAX_HZ: f64 = 4.0;

/// Trials with less valid time than this are excluded (SPEC §3).
pub const MIN_VALID_SECONDS: f64 = 1.25;

/// Tolerance added to window edges so that bins exactly on an edge are included (SPEC §3).
pub const EDGE_TOLERANCE_HZ: f64 = 1e-9;

/// Window w_f of the validation study (chapter 2), the default.
pub const DEFAULT_WINDOW_HZ: f64 = 0.4;

/// Frequencies of the four ball-in-bowl tasks, at which energy@frequency is reported.
pub const TASK_FREQUENCIES_HZ: [f64; 4] = [0.5, 1.0, 1.5, 2.5];
