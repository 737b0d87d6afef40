//! The sip-and-puff symbol learner of thesis section 4.8: a person makes their own symbols
//! for forward, left, right and stop by sipping and puffing into a pressure straw, and a
//! small 1D CNN per user learns them from 5 demonstrations each.
//!
//! - [`user`]: a synthetic pressure-signal user model (each user their own 4 symbols, timing,
//!   strength, trial-to-trial variability, sensor noise and breathing at rest);
//! - [`preprocess`]: smoothing, baseline removal and per-user scaling, centring in time,
//!   decimation to the network's rate;
//! - [`augment`]: x1000 augmentation of the demos (time stretch, amplitude scale or shift,
//!   each with noise), plus displaced symbols for the rejection class;
//! - [`layers`] and [`cnn`]: a Conv1d, max pooling and softmax cross-entropy on the crate's
//!   hand-written backend ([`crate::nn`]), and the per-user classifier trained with Adam;
//! - [`dtw`]: the dynamic-time-warping nearest-neighbour baseline;
//! - [`stream`]: a sliding-window classifier over a continuous signal with a decision rule;
//! - [`study`]: the study behind `dyad comms sip-study` and `examples/sip_study.rs`.

pub mod augment;
pub mod cli;
pub mod cnn;
pub mod dtw;
pub mod layers;
pub mod plot;
pub mod preprocess;
pub mod stream;
pub mod study;
pub mod user;

/// Sample rate of the pressure sensor in Hz. Commercial sip-and-puff switches and the
/// pressure straws used with them are read at tens to hundreds of Hz; sips and puffs last
/// 0.1-1 s, so 100 Hz resolves their onsets to 10 ms.
pub const SAMPLE_RATE_HZ: f32 = 100.0;

/// A symbol window (a demonstration, a test trial, one step of the streaming classifier):
/// 2 s of raw samples at [`SAMPLE_RATE_HZ`]. A user's symbol lasts at most
/// [`user::MAX_SYMBOL_S`], so a centred symbol leaves rest at both ends.
pub const WINDOW: usize = 200;

/// The network sees the window decimated by this factor (after smoothing, which is the
/// anti-aliasing filter): 100 samples at 50 Hz.
pub const DECIMATE: usize = 2;

/// Samples the network sees per window.
pub const NET_LEN: usize = WINDOW / DECIMATE;

/// The four commands and the rejection class, in the order of the network's outputs.
pub const CLASSES: [&str; 5] = ["forward", "left", "right", "stop", "none"];

/// Index of the rejection class ("no command") among [`CLASSES`].
pub const REJECT: usize = 4;

/// Number of commands (the classes other than the rejection class).
pub const COMMANDS: usize = 4;

/// Bad input to the sip-and-puff learner, with the field and value named.
#[derive(Debug, Clone, PartialEq)]
pub struct SipError(pub String);

impl std::fmt::Display for SipError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SipError {}

/// Shorthand for an `Err(SipError)` from a format string.
macro_rules! bail {
    ($($t:tt)*) => {
        return Err($crate::sip::SipError(format!($($t)*)))
    };
}
pub(crate) use bail;

/// Refuses an empty signal or one with a non-finite sample, naming `what` and the index.
pub fn check_signal(what: &str, x: &[f32]) -> Result<(), SipError> {
    if x.is_empty() {
        bail!("{what}: the signal is empty");
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        bail!("{what}: sample {i} is {} (samples must be finite)", x[i]);
    }
    Ok(())
}

/// A labelled window of samples (raw, or preprocessed, depending on where it is used).
#[derive(Debug, Clone, PartialEq)]
pub struct Example {
    pub x: Vec<f32>,
    /// Index into [`CLASSES`].
    pub label: usize,
}
