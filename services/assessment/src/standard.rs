//! The `standard` QADR method's spectrum (SPEC §3).
//!
//! For each of the x and y force channels: take the valid samples (arm lifted and ball not
//! green where those masks are given; all samples otherwise), subtract their mean, set the
//! masked samples to 0 so the series keeps its length N and its timing, take the real FFT,
//! `A_k = |X_k|` at `f_k = k fs / N`, keep `0 < f_k <= 4 Hz`, and normalize to unit energy
//! (`sum A_k^2 df = 1`, `df = fs / N`). The axes are combined by energy,
//! `A = sqrt(A_x^2 + A_y^2)`, renormalized to unit energy.
//!
//! Keeping N (rather than concatenating the valid samples) keeps the frequency grid of every
//! trial of a protocol identical, so spectra of trials can be combined bin by bin (percent
//! loss, aggregate plots), and the timing of the valid samples is not distorted by splicing.

use std::cell::RefCell;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use dyad_kit::Error;
use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};

use crate::input::{
    AxisSums, Input, NO_BAND_ENERGY_RATIO, NO_MOTION_RMS_RATIO, check_finite, no_motion,
    with_valid_sums,
};
use crate::lowband::{self, LowBand};
use crate::spectrum::Spectrum;
use crate::{BAND_MAX_HZ, EDGE_TOLERANCE_HZ, MIN_VALID_SECONDS, Method};

/// FFT plans, shared by every thread: building a plan costs far more than a short trial's FFT,
/// and the threads that score (tokio's blocking pool, benchmark workers) come and go, so a
/// per-thread planner would plan again on every new thread.
static PLANNER: OnceLock<Mutex<RealFftPlanner<f64>>> = OnceLock::new();

fn plan(n: usize) -> Arc<dyn RealToComplex<f64>> {
    let planner = PLANNER.get_or_init(|| Mutex::new(RealFftPlanner::new()));
    // A panic while planning cannot leave the planner's cache half-written in a way that
    // matters (it only caches finished plans), so a poisoned lock is still usable.
    let mut p = planner.lock().unwrap_or_else(|e| e.into_inner());
    p.plan_fft_forward(n)
}

/// Low-band plans by `(n, k)`, shared by every thread (`None`: the full FFT is better there).
/// A study has a few lengths; the cache is cleared if it ever holds many.
type LowBandCache = HashMap<(usize, usize), Option<Arc<LowBand>>>;
static LOW_BAND_PLANS: OnceLock<Mutex<LowBandCache>> = OnceLock::new();
const LOW_BAND_PLANS_KEPT: usize = 256;

/// A lookup of the low-band plan for `(n, k)` and its answer.
type LowBandLookup = ((usize, usize), Option<Arc<LowBand>>);

thread_local! {
    /// The last plan this thread asked for: trials of a study share a length, so most
    /// lookups never reach the shared cache and its lock.
    static LAST_LOW_BAND: RefCell<Option<LowBandLookup>> = const { RefCell::new(None) };
}

fn low_band_plan(n: usize, k: usize) -> Option<Arc<LowBand>> {
    if n < lowband::MIN_LEN {
        return None;
    }
    LAST_LOW_BAND.with(|last| {
        let mut last = last.borrow_mut();
        if let Some((key, p)) = &*last
            && *key == (n, k)
        {
            return p.clone();
        }
        let p = shared_low_band_plan(n, k);
        *last = Some(((n, k), p.clone()));
        p
    })
}

fn shared_low_band_plan(n: usize, k: usize) -> Option<Arc<LowBand>> {
    let cache = LOW_BAND_PLANS.get_or_init(|| Mutex::new(HashMap::new()));
    let mut c = cache.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = c.get(&(n, k)) {
        return p.clone();
    }
    if c.len() >= LOW_BAND_PLANS_KEPT {
        c.clear();
    }
    let p = LowBand::plan(n, k).map(Arc::new);
    c.insert((n, k), p.clone());
    p
}

/// The transform a thread used last (trials of a study share a length).
enum Last {
    Full(usize, usize, Arc<dyn RealToComplex<f64>>),
    Low(usize, usize, Arc<LowBand>),
}

impl Last {
    /// Whether this is the transform for `k` bins of length-`n` series.
    fn fits(&self, n: usize, k: usize) -> bool {
        let (Last::Full(len, bins, _) | Last::Low(len, bins, _)) = self;
        *len == n && *bins == k
    }
}

/// Per-thread FFT buffers and the last plan used.
#[derive(Default)]
struct Workspace {
    last: Option<Last>,
    input: Vec<f64>,
    output: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
    low: lowband::Buffers,
    /// The second axis's low-band input, when both axes are loaded in one pass.
    low_y: lowband::Buffers,
}

thread_local! {
    static WORKSPACE: RefCell<Workspace> = RefCell::new(Workspace::default());
}

/// The first `k` bins (`k <= n/2 + 1`) of the real DFT of a series of length `n` that `fill`
/// writes; `fill` returns false to skip the transform (then `None`). `read` gets exactly `k`
/// bins. Long series with a narrow band take the low-band DFT ([`crate::lowband`]), the
/// rest a full real FFT; the two agree to rounding.
pub(crate) fn with_low_bins<R>(
    n: usize,
    k: usize,
    fill: impl FnOnce(&mut Vec<f64>) -> bool,
    read: impl FnOnce(&[Complex<f64>]) -> R,
) -> Result<Option<R>, Error> {
    if k > n / 2 + 1 {
        return Err(Error::internal(format!(
            "{k} bins asked of a {n}-point real DFT"
        )));
    }
    WORKSPACE.with(|w| {
        let mut w = w.borrow_mut();
        let w = &mut *w;
        w.input.clear();
        if !fill(&mut w.input) {
            return Ok(None);
        }
        if w.input.len() != n {
            return Err(Error::internal(format!(
                "fft input has {} samples, expected {n}",
                w.input.len()
            )));
        }
        let last = match &mut w.last {
            Some(l) if l.fits(n, k) => l,
            slot => slot.insert(match low_band_plan(n, k) {
                Some(p) => Last::Low(n, k, p),
                None => Last::Full(n, k, plan(n)),
            }),
        };
        match last {
            Last::Low(_, _, p) => p.transform(&w.input, &mut w.low, &mut w.output),
            Last::Full(_, _, p) => {
                w.output.resize(n / 2 + 1, Complex::default());
                w.scratch.resize(p.get_scratch_len(), Complex::default());
                p.process_with_scratch(&mut w.input, &mut w.output, &mut w.scratch)
                    .map_err(Error::internal)?;
            }
        }
        Ok(Some(read(&w.output[..k])))
    })
}

/// `|z|` as `sqrt(re^2 + im^2)`: a few times faster than `hypot`, and as accurate as the
/// metrics need (relative error of an ulp or two; no overflow for finite forces).
#[inline]
pub(crate) fn magnitude(c: &Complex<f64>) -> f64 {
    (c.re * c.re + c.im * c.im).sqrt()
}

/// What a method made of a trial: how much of it was valid, and its spectrum or the reason
/// it is excluded.
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    pub valid_samples: usize,
    pub valid_seconds: f64,
    pub spectrum: Result<Spectrum, String>,
}

/// Number of standard-method bins in `0 < f_k <= 4 Hz` for `n` samples at `fs`.
pub fn band_bins(n: usize, fs: f64) -> usize {
    let df = fs / n as f64;
    (1..=n / 2)
        .take_while(|k| *k as f64 * df <= BAND_MAX_HZ + EDGE_TOLERANCE_HZ)
        .count()
}

/// The error for forces whose sum overflows (after looking for a NaN or infinity to name).
fn overflow(name: &str, values: &[f64]) -> Error {
    if let Err(e) = check_finite(name, values) {
        return e;
    }
    Error::invalid(
        &format!("series.channels[{name}].values"),
        "overflow",
        "forces are too large to sum",
    )
}

/// The magnitudes of bins `1..=bins` of a DFT and their energy `sum |X_k|^2`.
fn band_amplitude(spec: &[Complex<f64>], bins: usize) -> (f64, Vec<f64>) {
    let amp: Vec<f64> = spec[1..=bins].iter().map(magnitude).collect();
    (amp.iter().map(|a| a * a).sum::<f64>(), amp)
}

/// Scales the band's magnitudes to unit energy, or `None` when the band holds only rounding
/// noise of the axis's energy (`n ss` by Parseval, `ss` its sum of squared deviations).
fn unit_band(mut amp: Vec<f64>, band_energy: f64, n: usize, ss: f64, df: f64) -> Option<Vec<f64>> {
    if band_energy <= NO_BAND_ENERGY_RATIO * n as f64 * ss || band_energy.is_nan() {
        return None;
    }
    let scale = (band_energy * df).sqrt().recip();
    for a in &mut amp {
        *a *= scale;
    }
    Some(amp)
}

/// Largest `mean^2 / variance` for which the all-valid route leaves the mean in (see
/// [`finish_unmasked`]).
const MAX_OFFSET_TO_SPREAD: f64 = 1e6;

/// One axis of [`analyse_long_all_valid`]'s trial, once the plan's input holds `values` and
/// `(sum, sum_sq)` are their sums: the mean removed if it is large, the no-motion rule, the
/// low-band DFT and the unit-energy band.
#[allow(clippy::too_many_arguments)]
fn finish_unmasked(
    low: &mut lowband::Buffers,
    output: &mut Vec<Complex<f64>>,
    name: &str,
    values: &[f64],
    plan: &LowBand,
    (sum, sum_sq): (f64, f64),
    bins: usize,
    df: f64,
) -> Result<Option<Vec<f64>>, Error> {
    let n = values.len();
    if !(sum.is_finite() && sum_sq.is_finite()) {
        return Err(overflow(name, values));
    }
    let mean = sum / n as f64;
    // Removing the mean changes only bin 0 of the DFT, which the band leaves out, so it is
    // skipped when the mean is small next to the spread: then the rounding the offset leaves
    // in the band (about eps sqrt(n) |mean| / sd of the band's amplitudes) is far below 1e-9,
    // and so is the cancellation in `sum_sq - n mean^2`. A large offset is removed in place
    // first, exactly as the general path does.
    let ss_one_pass = sum_sq - n as f64 * mean * mean;
    let ss = if ss_one_pass > 0.0 && mean * mean <= MAX_OFFSET_TO_SPREAD * ss_one_pass / n as f64 {
        ss_one_pass
    } else {
        crate::kernels::subtract_mean_pairs(plan.input(low), mean)
    };
    // The no-motion rule needs the largest magnitude only near its threshold: since
    // peak^2 <= sum_sq, an RMS deviation above the ratio times sqrt(sum_sq) is motion.
    let clearly_moving = ss / n as f64 > 1.0001 * NO_MOTION_RMS_RATIO.powi(2) * sum_sq;
    if !clearly_moving && no_motion(n, ss, crate::kernels::peak(values)) {
        return Ok(None);
    }
    plan.transform_loaded(low, output);
    let (band_energy, amp) = band_amplitude(output, bins);
    Ok(unit_band(amp, band_energy, n, ss, df))
}

/// A long trial with no masks or masks that are all valid (recorded, arm up and ball never
/// green throughout: common for long recordings): one pass from memory reads the masks and
/// both axes together (several streams at once use the memory far better than one after
/// the other) and loads both low-band inputs. `None` when that does not apply (no low-band
/// plan, too short, or some sample masked or a mask value not 0/1); the general route then
/// handles the trial from the start, with its own checks and messages.
fn analyse_long_all_valid(x: &Input<'_>) -> Result<Option<Analysis>, Error> {
    let (n, fs) = (x.fx.len(), x.sample_rate_hz);
    let bins = band_bins(n, fs);
    let valid_seconds = n as f64 / fs;
    if bins == 0 || valid_seconds < MIN_VALID_SECONDS || x.fy.len() != n {
        return Ok(None);
    }
    let Some(plan) = low_band_plan(n, bins + 1) else {
        return Ok(None);
    };
    let df = fs / n as f64;
    let axes = WORKSPACE.with(|w| {
        let mut w = w.borrow_mut();
        let w = &mut *w;
        let (l, m) = plan.split();
        let zx = plan.input(&mut w.low);
        let (sx, sy, all_valid) = crate::kernels::load_two_pairs_sums_if_valid(
            [x.fx, x.fy],
            x.lifted,
            x.green,
            l,
            m,
            zx,
            plan.input(&mut w.low_y),
        );
        if !all_valid {
            return Ok(None);
        }
        let ax = finish_unmasked(&mut w.low, &mut w.output, "fx", x.fx, &plan, sx, bins, df)?;
        let ay = finish_unmasked(&mut w.low_y, &mut w.output, "fy", x.fy, &plan, sy, bins, df)?;
        Ok(Some((ax, ay)))
    })?;
    let Some((ax, ay)) = axes else {
        return Ok(None);
    };
    combine_axes(ax, ay, bins, df, n, valid_seconds).map(Some)
}

/// The normalized amplitude spectrum of one axis over the band, with the masking rule
/// applied (`weights` 0/1, `None` = all valid); `None` when the axis carries no motion (see
/// `docs/qadr.md`). `(sum, peak)` are [`crate::kernels::sum_peak`] of the axis: the mean and
/// largest magnitude of its valid samples come from them. Then one pass writes the FFT input,
/// and the FFT (or the low-band DFT) runs.
#[allow(clippy::too_many_arguments)]
fn axis_amplitude_general(
    name: &str,
    values: &[f64],
    weights: Option<&[f64]>,
    n_valid: usize,
    bins: usize,
    df: f64,
    (sum, peak): (f64, f64),
) -> Result<Option<Vec<f64>>, Error> {
    if !sum.is_finite() {
        // A NaN or an infinity anywhere (masked or not) makes the sum non-finite.
        return Err(overflow(name, values));
    }
    let mean = sum / n_valid as f64;
    let n = values.len();
    // Pass 2 (the FFT input): mean removed, masked samples 0; its energy is the sum of squared
    // deviations of the valid samples.
    let mut ss = 0.0;
    let spectrum = with_low_bins(
        n,
        bins + 1,
        |buf| {
            buf.resize(n, 0.0);
            ss = crate::kernels::center(values, weights, mean, buf);
            !no_motion(n_valid, ss, peak)
        },
        |spec| band_amplitude(spec, bins),
    )?;
    let Some((band_energy, amp)) = spectrum else {
        return Ok(None);
    };
    Ok(unit_band(amp, band_energy, n, ss, df))
}

/// The standard method's spectrum of a trial of checked shape (values are checked here).
pub fn analyse(x: &Input<'_>) -> Result<Analysis, Error> {
    if let Some(a) = analyse_long_all_valid(x)? {
        return Ok(a);
    }
    with_valid_sums(x, |weights, valid_samples, sums| {
        analyse_weighted(x, weights, valid_samples, sums)
    })?
}

fn analyse_weighted(
    x: &Input<'_>,
    weights: Option<&[f64]>,
    valid_samples: usize,
    sums: Option<AxisSums>,
) -> Result<Analysis, Error> {
    let fs = x.sample_rate_hz;
    let n = x.fx.len();
    let valid_seconds = valid_samples as f64 / fs;
    let done = |spectrum| {
        Ok(Analysis {
            valid_samples,
            valid_seconds,
            spectrum,
        })
    };
    let bins = band_bins(n, fs);
    if valid_seconds < MIN_VALID_SECONDS || bins == 0 {
        // Excluded before the forces are read: check them all the same.
        check_finite("fx", x.fx)?;
        check_finite("fy", x.fy)?;
        return done(Err(if valid_seconds < MIN_VALID_SECONDS {
            format!("under {MIN_VALID_SECONDS} s of valid time ({valid_seconds:.3} s)")
        } else {
            format!(
                "no frequency bin in (0, 4] Hz: the series is too short ({n} samples at {fs} Hz)"
            )
        }));
    }
    let df = fs / n as f64;
    // Both axes' sums in one pass (two streams from memory at once), unless the masks' pass
    // already made them. (Trials with every sample valid and a low-band plan took
    // `analyse_long_all_valid` before getting here.)
    let [sx, sy] = sums.unwrap_or_else(|| crate::kernels::sum_peak_two([x.fx, x.fy], weights));
    let ax = axis_amplitude_general("fx", x.fx, weights, valid_samples, bins, df, sx)?;
    let ay = axis_amplitude_general("fy", x.fy, weights, valid_samples, bins, df, sy)?;
    combine_axes(ax, ay, bins, df, valid_samples, valid_seconds)
}

/// The trial's spectrum from its axes' unit-energy band amplitudes (`None`: no motion).
fn combine_axes(
    ax: Option<Vec<f64>>,
    ay: Option<Vec<f64>>,
    bins: usize,
    df: f64,
    valid_samples: usize,
    valid_seconds: f64,
) -> Result<Analysis, Error> {
    let done = |spectrum| {
        Ok(Analysis {
            valid_samples,
            valid_seconds,
            spectrum,
        })
    };
    let amplitude: Vec<f64> = match (ax, ay) {
        (None, None) => {
            return done(Err(
                "no motion energy in (0, 4] Hz: force is constant over the valid samples".into(),
            ));
        }
        (Some(a), None) | (None, Some(a)) => a,
        (Some(a), Some(b)) => a
            .iter()
            .zip(&b)
            .map(|(u, v)| (u * u + v * v).sqrt())
            .collect(),
    };
    let mut spectrum = Spectrum {
        method: Method::Standard,
        frequencies: (1..=bins).map(|k| k as f64 * df).collect(),
        amplitude,
        bin_width_hz: df,
    };
    if !spectrum.normalize() {
        return Err(Error::internal("standard spectrum lost its energy"));
    }
    done(Ok(spectrum))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn long_axis(offset: f64) -> Vec<f64> {
        (0..24_000)
            .map(|i| {
                let t = i as f64 / 200.0;
                offset
                    + 2.0 * (std::f64::consts::TAU * 1.5 * t).sin()
                    + 0.5 * (std::f64::consts::TAU * 0.7 * t + 0.3).cos()
                    + ((i * 7919 % 1009) as f64 / 1009.0 - 0.5)
            })
            .collect()
    }

    fn spectrum_of(fx: &[f64], fy: &[f64], masks: bool) -> Spectrum {
        let ones = vec![1.0; fx.len()];
        let x = Input {
            sample_rate_hz: 200.0,
            fx,
            fy,
            lifted: masks.then_some(&ones[..]),
            green: None,
        };
        analyse(&x).unwrap().spectrum.unwrap()
    }

    /// The general path's spectrum (full real FFT, mean removed first) of the same samples.
    fn general(fx: &[f64], fy: &[f64]) -> Spectrum {
        let df = 200.0 / 24_000.0;
        let axis = |name, v: &[f64]| {
            let sums = crate::kernels::sum_peak(v, None);
            axis_amplitude_general(name, v, None, v.len(), 480, df, sums)
                .unwrap()
                .unwrap()
        };
        let (ax, ay) = (axis("fx", fx), axis("fy", fy));
        let mut s = Spectrum {
            method: Method::Standard,
            frequencies: (1..=480).map(|k| k as f64 * df).collect(),
            amplitude: ax
                .iter()
                .zip(&ay)
                .map(|(a, b)| (a * a + b * b).sqrt())
                .collect(),
            bin_width_hz: df,
        };
        assert!(s.normalize());
        s
    }

    /// The unmasked long-trial path (low-band DFT; the mean left in, or removed in place when
    /// it is large) gives the general path's spectrum, with or without all-valid masks.
    #[test]
    fn long_unmasked_trials_match_the_general_path_at_any_offset() {
        assert!(low_band_plan(24_000, band_bins(24_000, 200.0) + 1).is_some());
        for offset in [0.0, 3.0, -250.0, 1e5] {
            let (fx, fy) = (long_axis(offset), long_axis(-offset / 2.0));
            let want = general(&fx, &fy);
            let top = want.amplitude.iter().copied().fold(0.0, f64::max);
            for masks in [false, true] {
                let got = spectrum_of(&fx, &fy, masks);
                assert_eq!(got.frequencies, want.frequencies);
                for (k, (a, b)) in got.amplitude.iter().zip(&want.amplitude).enumerate() {
                    assert!(
                        (a - b).abs() <= 1e-9 * b.abs().max(1e-3 * top),
                        "offset {offset} bin {k}: {a} vs {b}"
                    );
                }
            }
        }
    }

    /// Bad values in a long trial with masks are refused by the fast path as by the general
    /// one, naming the field.
    #[test]
    fn long_trials_with_masks_refuse_bad_values_by_name() {
        let (mut fx, fy) = (long_axis(0.0), long_axis(1.0));
        let ones = vec![1.0; fx.len()];
        let zeros = vec![0.0; fx.len()];
        let run = |fx: &[f64], lifted: &[f64], green: &[f64]| {
            analyse(&Input {
                sample_rate_hz: 200.0,
                fx,
                fy: &fy,
                lifted: Some(lifted),
                green: Some(green),
            })
        };
        fx[100] = f64::NAN;
        let e = run(&fx, &ones, &zeros).unwrap_err();
        assert!(e.to_string().contains("fx"), "{e}");
        fx[100] = 0.0;
        let mut lifted = ones.clone();
        lifted[5] = 0.5;
        let e = run(&fx, &lifted, &zeros).unwrap_err();
        assert!(e.to_string().contains("lifted"), "{e}");
        // A masked stretch takes the general route: fewer valid samples, still a spectrum.
        let mut green = zeros.clone();
        green[1000..3000].fill(1.0);
        let a = run(&fx, &ones, &green).unwrap();
        assert_eq!(a.valid_samples, 22_000);
        assert!(a.spectrum.is_ok());
    }

    /// A constant axis of a long trial carries no motion on the fast route too; both
    /// constant, the trial is excluded with the reason.
    #[test]
    fn long_constant_axes_are_no_motion() {
        let moving = long_axis(0.0);
        let flat = vec![2.5; moving.len()];
        let ones = vec![1.0; moving.len()];
        for masks in [false, true] {
            let run = |fx: &[f64], fy: &[f64]| {
                analyse(&Input {
                    sample_rate_hz: 200.0,
                    fx,
                    fy,
                    lifted: masks.then_some(&ones[..]),
                    green: None,
                })
                .unwrap()
            };
            let one = run(&flat, &moving).spectrum.unwrap();
            let want = general(&moving, &moving);
            // The moving axis alone is the spectrum (compared in shape with both axes equal).
            for (a, b) in one.amplitude.iter().zip(&want.amplitude) {
                assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-6), "{a} vs {b}");
            }
            let both = run(&flat, &flat).spectrum.unwrap_err();
            assert!(both.starts_with("no motion energy"), "{both}");
        }
    }
}
