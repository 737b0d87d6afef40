//! QADR assessment: frequency-based metrics of motion (thesis chapters 2 and 3; SPEC §3).
//!
//! Two methods, named in every result ([`Method`]):
//! - [`standard`], the platform's default (SPEC §3 `standard`);
//! - [`dynamictasks`], parity with the lab's published MurpheyLab DynamicTasks analysis.
//!
//! Both produce a unit-energy [`Spectrum`] from a trial's `fx`, `fy` forces and masks
//! ([`input`]); every per-trial metric is then read off the spectrum ([`score`]), and the
//! metrics that compare groups of trials (percent loss in function, haptic improvement, the
//! nonparetic-peak inclusion check) are in [`study`]. [`plot`] renders spectra as SVG and PNG,
//! [`cli`] is the `dyad score` logic. The domain code has no gRPC in it; [`server`] (the
//! transport: both gRPC services and the client of records) maps protobuf onto it. See `docs/qadr.md` for the definitions and where the methods differ.

pub mod cli;
pub mod dynamictasks;
pub mod input;
pub mod kernels;
pub mod lowband;
pub mod plot;
pub mod score;
pub mod server;
pub mod spectrum;
pub mod standard;
pub mod stats;
pub mod stream;
pub mod study;

pub use input::{Input, Params};
pub use score::{Score, score};
pub use server::{Config, serve};
pub use spectrum::Spectrum;

/// Version of the scoring code, recorded with every score.
pub const CODE_VERSION: &str = concat!("dyad-assessment ", env!("CARGO_PKG_VERSION"));

/// Upper edge of the analysed band in Hz (SPEC §3: `0 < f_k <= 4 Hz`): the study's resonance
/// limit, defined once in `dyad_proto::study`.
pub use dyad_proto::study::MAX_RESONANCE_HZ as BAND_MAX_HZ;

/// Trials with less valid time than this are excluded by the standard method (SPEC §3).
pub const MIN_VALID_SECONDS: f64 = 1.25;

/// Tolerance added to the standard method's window edges so that bins exactly on an edge are
/// included (SPEC §3).
pub const EDGE_TOLERANCE_HZ: f64 = 1e-9;

/// Window w_f of the validation study (chapter 2), the default (defined in `dyad_proto::study`).
pub use dyad_proto::study::DEFAULT_WINDOW_HZ;

/// Frequencies of the four ball-in-bowl tasks, at which energy@frequency is reported (the
/// study's resonances, defined in `dyad_proto::study`).
pub use dyad_proto::study::RESONANCES_HZ as TASK_FREQUENCIES_HZ;

/// Width of the average-amplitude bands (thesis §3.3.2: `± 0.5 Hz`, `w_f = 1 Hz`).
pub const AVERAGE_AMPLITUDE_WINDOW_HZ: f64 = 1.0;

/// Number of average-amplitude bands: centres 0, 0.25, ..., 3.25 Hz (thesis §3.3.2).
pub const AVERAGE_AMPLITUDE_BANDS: usize = 14;

/// Spacing of the average-amplitude band centres in Hz.
pub const AVERAGE_AMPLITUDE_STEP_HZ: f64 = 0.25;

/// Centre of average-amplitude band `i` (exact in binary: multiples of 0.25).
pub fn average_amplitude_center(i: usize) -> f64 {
    i as f64 * AVERAGE_AMPLITUDE_STEP_HZ
}

/// Which analysis produced a spectrum or a score.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The platform's method (SPEC §3 `standard`): full-resolution rfft spectrum.
    #[default]
    Standard,
    /// Parity with the lab's DynamicTasks analysis: 25 bins of 0.15 Hz.
    #[serde(rename = "dynamictasks")]
    #[value(name = "dynamictasks")]
    DynamicTasks,
}

impl Method {
    /// The method's name as results carry it.
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Standard => "standard",
            Method::DynamicTasks => "dynamictasks",
        }
    }

    /// Parses a method name (`standard` or `dynamictasks`).
    pub fn parse(s: &str) -> Option<Method> {
        match s {
            "standard" => Some(Method::Standard),
            "dynamictasks" => Some(Method::DynamicTasks),
            _ => None,
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::parse(s).ok_or_else(|| format!("{s:?}: must be standard or dynamictasks"))
    }
}
