//! A trial's recording and scoring parameters, their validation, and the masking rule shared
//! by both methods.
//!
//! Masking (SPEC §3; thesis §3.3.2: "timesteps where the participant is resting their arm on
//! the haptic table or when the ball is green are not counted"): a sample is valid when the
//! arm is lifted and the ball is not green, for the masks that are given; every sample is
//! valid when neither mask is given.

use dyad_kit::Error;

use crate::kernels;
use crate::{BAND_MAX_HZ, EDGE_TOLERANCE_HZ};

/// Largest series scored in one call (samples per channel): 24 h at 100 Hz.
pub const MAX_SAMPLES: usize = 8_640_000;

/// Largest sample rate accepted, in Hz.
pub const MAX_SAMPLE_RATE_HZ: f64 = 100_000.0;

/// An axis "carries no motion" when the RMS of its analysed samples about their mean is at
/// most this fraction of their largest magnitude. Far below any load cell's resolution, it
/// separates a constant force (whose FFT is pure rounding noise, which normalization would
/// blow up to unit energy) from real motion. See docs/qadr.md.
pub const NO_MOTION_RMS_RATIO: f64 = 1e-12;

/// An axis "carries no motion in the band" when its in-band spectral energy is at most this
/// fraction of its total energy (Parseval): e.g. a tone above 4 Hz exactly on a bin, whose
/// in-band content is rounding noise. See docs/qadr.md.
pub const NO_BAND_ENERGY_RATIO: f64 = 1e-20;

/// One trial's force recording and masks, borrowed from the caller.
#[derive(Debug, Clone, Copy)]
pub struct Input<'a> {
    /// Sample rate in Hz.
    pub sample_rate_hz: f64,
    /// Participant force on x and y (N).
    pub fx: &'a [f64],
    pub fy: &'a [f64],
    /// 1 where the arm is lifted above the table, 0 otherwise.
    pub lifted: Option<&'a [f64]>,
    /// 1 where the ball is green (safe), 0 otherwise.
    pub green: Option<&'a [f64]>,
}

/// Parameters of the window metrics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// The task's resonant frequency f0 in Hz, in (0, 4]; `None` for tasks without a resonance
    /// (nail-and-hammer, object hit), which get no energy@resonance.
    pub task_frequency_hz: Option<f64>,
    /// Window width w_f in Hz (0.4 in the validation study, 0.6 in the stroke study).
    pub window_hz: f64,
}

impl Params {
    /// Parameters of a resonant task at `f0` with window `w`.
    pub fn resonant(f0: f64, w: f64) -> Params {
        Params {
            task_frequency_hz: Some(f0),
            window_hz: w,
        }
    }
}

/// Checks the parameters, naming the request field of a bad one.
///
/// The window must fit in the band: `0 < w_f <= 4 Hz` (no window wider than the analysed
/// band), and with a resonance, `[f0 - w_f/2, f0 + w_f/2]` must lie within `[0, 4]` Hz, so the
/// resonance window is never silently truncated. energy@frequency at the fixed 0.5-2.5 Hz
/// centres uses the same w_f and is truncated at 0 Hz when `w_f > 1` (documented).
pub fn validate_params(p: &Params) -> Result<(), Error> {
    let w = p.window_hz;
    if !(w.is_finite() && w > 0.0 && w <= BAND_MAX_HZ) {
        return Err(Error::invalid(
            "window_hz",
            w,
            "must be in (0, 4] Hz: the window cannot be wider than the 0-4 Hz band",
        ));
    }
    if let Some(f0) = p.task_frequency_hz {
        if !(f0.is_finite() && f0 > 0.0 && f0 <= BAND_MAX_HZ) {
            return Err(Error::invalid(
                "task_frequency_hz",
                f0,
                "must be in (0, 4] Hz",
            ));
        }
        let (lo, hi) = (f0 - w / 2.0, f0 + w / 2.0);
        if lo < -EDGE_TOLERANCE_HZ || hi > BAND_MAX_HZ + EDGE_TOLERANCE_HZ {
            return Err(Error::invalid(
                "window_hz",
                w,
                &format!(
                    "the window [{lo}, {hi}] Hz around task_frequency_hz = {f0} must lie within the 0-4 Hz band"
                ),
            ));
        }
    }
    Ok(())
}

/// Checks the recording, naming the field of a bad value: its shape
/// ([`validate_shape`]) and every value (forces finite, masks 0 or 1).
pub fn validate_input(x: &Input<'_>) -> Result<(), Error> {
    validate_shape(x)?;
    for (name, m) in [("lifted", x.lifted), ("green", x.green)] {
        if let Some(m) = m {
            check_binary(name, m)?;
        }
    }
    check_finite("fx", x.fx)?;
    check_finite("fy", x.fy)
}

/// Checks the sample rate and the lengths (the values are checked as they are read).
pub fn validate_shape(x: &Input<'_>) -> Result<(), Error> {
    let fs = x.sample_rate_hz;
    if !(fs.is_finite() && fs > 0.0 && fs <= MAX_SAMPLE_RATE_HZ) {
        return Err(Error::invalid(
            "series.sample_rate_hz",
            fs,
            "must be finite, > 0 and <= 100000 Hz",
        ));
    }
    let n = x.fx.len();
    if n == 0 {
        return Err(Error::invalid(
            "series.channels[fx]",
            "[]",
            "series is empty",
        ));
    }
    if n > MAX_SAMPLES {
        return Err(Error::invalid(
            "series.channels[fx]",
            format!("{n} samples"),
            "at most 8640000 samples per channel",
        ));
    }
    let channels = [("fy", Some(x.fy)), ("lifted", x.lifted), ("green", x.green)];
    for (name, c) in channels {
        if let Some(c) = c
            && c.len() != n
        {
            return Err(Error::invalid(
                &format!("series.channels[{name}]"),
                format!("{} samples", c.len()),
                &format!("must have as many samples as fx ({n})"),
            ));
        }
    }
    Ok(())
}

/// Every force value finite; the error names the channel and the first bad index. A fast
/// whole-array check runs first; the index is looked for only on failure.
pub fn check_finite(name: &str, values: &[f64]) -> Result<(), Error> {
    if kernels::all_finite(values) {
        return Ok(());
    }
    dyad_kit::validate::all_finite(&format!("series.channels[{name}].values"), values)
}

/// Every mask value 0 or 1; the error names the mask and the first bad index.
pub fn check_binary(name: &str, m: &[f64]) -> Result<(), Error> {
    if kernels::all_binary(m) {
        return Ok(());
    }
    match m.iter().position(|v| *v != 0.0 && *v != 1.0) {
        Some(i) => Err(Error::invalid(
            &format!("series.channels[{name}].values[{i}]"),
            m[i],
            "masks must be 0 or 1",
        )),
        None => Ok(()),
    }
}

/// Which samples count: arm lifted and ball not green (where those masks exist).
pub fn valid_mask(x: &Input<'_>) -> Vec<bool> {
    (0..x.fx.len())
        .map(|i| {
            let lifted = x.lifted.is_none_or(|m| m[i] == 1.0);
            let green = x.green.is_some_and(|m| m[i] == 1.0);
            lifted && !green
        })
        .collect()
}

thread_local! {
    // Reused weights buffer: a 2-minute 200 Hz trial's weights are 192 KB, which malloc would
    // otherwise map and unmap (and fault in) on every trial.
    static WEIGHTS: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Runs `f` with the masking rule as 0/1 weights (`lifted * (1 - green)`; `None` when every
/// sample is valid) and the number of valid samples. Checks the masks (0 or 1) in the same
/// pass that builds the weights.
pub fn with_valid<R>(
    x: &Input<'_>,
    f: impl FnOnce(Option<&[f64]>, usize) -> R,
) -> Result<R, Error> {
    let n = x.fx.len();
    let binary = |v: f64| (v == 0.0) | (v == 1.0);
    match (x.lifted, x.green) {
        (None, None) => Ok(f(None, n)),
        (Some(l), None) => {
            check_binary("lifted", l)?;
            let count = l.iter().filter(|v| **v != 0.0).count();
            Ok(if count == n {
                f(None, n)
            } else {
                f(Some(l), count)
            })
        }
        (lifted, green) => {
            // One pass reads the masks: checks them, counts the valid samples and writes the
            // weights. Masks that leave every sample valid (common: masks recorded, arm up
            // throughout) then need no weights at all.
            WEIGHTS.with(|buf| {
                let mut w = buf.borrow_mut();
                w.clear();
                let (mut ok, mut count) = (true, 0usize);
                match (lifted, green) {
                    (None, Some(g)) => w.extend(g.iter().map(|g| {
                        ok &= binary(*g);
                        let v = 1.0 - *g;
                        count += usize::from(v != 0.0);
                        v
                    })),
                    (Some(l), Some(g)) => w.extend(l.iter().zip(g).map(|(l, g)| {
                        ok &= binary(*l) & binary(*g);
                        let v = *l * (1.0 - *g);
                        count += usize::from(v != 0.0);
                        v
                    })),
                    _ => {}
                }
                if !ok {
                    if let Some(l) = lifted {
                        check_binary("lifted", l)?;
                    }
                    if let Some(g) = green {
                        check_binary("green", g)?;
                    }
                }
                Ok(if count == n {
                    f(None, n)
                } else {
                    f(Some(&w), count)
                })
            })
        }
    }
}

/// `(sum, peak)` of the valid samples of each axis, as [`kernels::sum_peak`] gives
/// them.
pub type AxisSums = [(f64, f64); 2];

/// Samples per block of [`with_valid_sums`] ([`kernels::SUM_BLOCK_SAMPLES`]: the four streams,
/// masks and axes, advance together a few cache lines at a time).
pub const VALID_SUMS_BLOCK: usize = kernels::SUM_BLOCK_SAMPLES;

/// [`with_valid`] that, when the trial has both masks, also sums both axes over the valid
/// samples in the same pass (the masks and the axes read from memory together, a block at a
/// time); `f` gets those sums, or `None` when it must compute them itself.
pub fn with_valid_sums<R>(
    x: &Input<'_>,
    f: impl FnOnce(Option<&[f64]>, usize, Option<AxisSums>) -> R,
) -> Result<R, Error> {
    let (Some(lifted), Some(green)) = (x.lifted, x.green) else {
        return with_valid(x, |w, n| f(w, n, None));
    };
    let n = x.fx.len();
    if lifted.len() != n || green.len() != n || x.fy.len() != n {
        return with_valid(x, |w, n| f(w, n, None));
    }
    let binary = |v: f64| (v == 0.0) | (v == 1.0);
    const BLOCK: usize = VALID_SUMS_BLOCK;
    WEIGHTS.with(|buf| {
        let mut w = buf.borrow_mut();
        w.clear();
        let (mut ok, mut count) = (true, 0usize);
        let mut sums = [(0.0f64, 0.0f64); 2];
        for start in (0..n).step_by(BLOCK) {
            let end = (start + BLOCK).min(n);
            w.extend(
                lifted[start..end]
                    .iter()
                    .zip(&green[start..end])
                    .map(|(l, g)| {
                        ok &= binary(*l) & binary(*g);
                        let v = *l * (1.0 - *g);
                        count += usize::from(v != 0.0);
                        v
                    }),
            );
            for (s, axis) in sums.iter_mut().zip([x.fx, x.fy]) {
                let (sum, peak) = kernels::sum_peak(&axis[start..end], Some(&w[start..end]));
                s.0 += sum;
                s.1 = if peak > s.1 { peak } else { s.1 };
            }
        }
        if !ok {
            check_binary("lifted", lifted)?;
            check_binary("green", green)?;
        }
        Ok(if count == n {
            f(None, n, Some(sums))
        } else {
            f(Some(&w), count, Some(sums))
        })
    })
}

/// The no-motion rule from an axis's sums over its `n` analysed samples: the RMS about the mean
/// (`sqrt(ss / n)`, `ss` the sum of squared deviations) at most [`NO_MOTION_RMS_RATIO`] of the
/// largest magnitude `peak` (always true for no samples or all zeros).
pub fn no_motion(n: usize, ss: f64, peak: f64) -> bool {
    n == 0 || peak == 0.0 || (ss / n as f64).sqrt() <= NO_MOTION_RMS_RATIO * peak
}

/// The no-motion rule on an axis's analysed samples: true when their RMS about their mean is
/// at most [`NO_MOTION_RMS_RATIO`] of their largest magnitude (always true for no samples).
pub fn is_constant(values: impl Iterator<Item = f64> + Clone) -> bool {
    let (mut n, mut sum, mut peak) = (0usize, 0.0f64, 0.0f64);
    for v in values.clone() {
        n += 1;
        sum += v;
        peak = peak.max(v.abs());
    }
    if n == 0 || peak == 0.0 {
        return true;
    }
    let mean = sum / n as f64;
    let ss: f64 = values.map(|v| (v - mean) * (v - mean)).sum();
    let rms = (ss / n as f64).sqrt();
    rms <= NO_MOTION_RMS_RATIO * peak
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_must_fit_in_the_band() {
        assert!(validate_params(&Params::resonant(1.0, 0.4)).is_ok());
        assert!(validate_params(&Params::resonant(0.5, 1.0)).is_ok());
        let e = validate_params(&Params::resonant(0.5, 1.2)).unwrap_err();
        assert!(e.to_string().starts_with("window_hz = 1.2"), "{e}");
        let e = validate_params(&Params::resonant(3.9, 0.4)).unwrap_err();
        assert!(e.to_string().contains("within the 0-4 Hz band"), "{e}");
        let e = validate_params(&Params {
            task_frequency_hz: None,
            window_hz: 4.5,
        })
        .unwrap_err();
        assert!(e.to_string().starts_with("window_hz = 4.5"), "{e}");
        // Edges exactly on the band limits are fine.
        assert!(validate_params(&Params::resonant(3.8, 0.4)).is_ok());
    }

    #[test]
    fn constant_detection_is_relative() {
        assert!(is_constant([0.1; 600].into_iter()));
        assert!(is_constant([0.0; 3].into_iter()));
        assert!(is_constant(std::iter::empty()));
        assert!(!is_constant([1e-6, 2e-6, 1e-6].into_iter()));
        assert!(!is_constant([1000.0, 1000.0 + 1e-6].into_iter()));
    }
}
