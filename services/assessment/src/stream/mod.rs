//! Streaming QADR (thesis §3.6.3, Fig. 3.12; SPEC §3 "Real time"): energy@resonance,
//! energy@frequency and median frequency of the `standard` method over a sliding window of a
//! live force stream, equal to [`crate::score`] on the same window.
//!
//! # How it stays exact and cheap
//! The standard method's spectrum of a window of `N` samples needs only the bins
//! `k = 1..=K` with `k fs / N <= 4 Hz` of the DFT of `w_i (x_i - mu)`, where `w_i` is the
//! 0/1 validity mask and `mu` the mean of the valid samples. Linearity splits it:
//!
//! `X_k = sum w_i x_i e^{-2 pi i k i / N} - mu sum w_i e^{-2 pi i k i / N}`,
//!
//! and indexing the twiddle by the *absolute* sample number `t` (modulo `N`) rather than by
//! the position in the window only rotates every `X_k` by a phase, which the magnitudes
//! `|X_k|` (all the method uses) ignore. Because `e^{-2 pi i k t / N}` has period `N` in `t`,
//! the sample entering at `t` and the one leaving (`t - N`) share a twiddle, so a new sample
//! costs one complex multiply-add per bin per sum, with the twiddle read from a table (never
//! a recursively rotated phasor, so no phase drift).
//!
//! Running sums that add and subtract forever collect rounding error. Two accumulators
//! bound it: the *live* one (add the new sample, subtract the old) answers queries, and a
//! *fresh* one only adds, starting anew every `N` samples; when it has seen `N` samples it
//! holds exactly the current window's sums and replaces the live one. So every answer is
//! built from at most `2N` rounded terms, however long the stream runs, with no periodic
//! recompute spike. Each accumulator also subtracts an offset (the window's valid mean when
//! it started) from the forces before summing, so a large constant force does not cancel
//! catastrophically in `sum w x - mu sum w`.
//!
//! The rest (per-axis unit energy, the no-motion rules, combining the axes, the window rules
//! and the median) is the batch method's own code ([`crate::spectrum::Spectrum`]).

use dyad_kit::Error;
use realfft::num_complex::Complex;

use crate::input::{NO_BAND_ENERGY_RATIO, NO_MOTION_RMS_RATIO, Params, validate_params};
use crate::spectrum::Spectrum;
use crate::standard::band_bins;
use crate::{MIN_VALID_SECONDS, Method};

pub mod session;

pub use session::{Chunk, Session};

/// Longest window accepted, in samples (the twiddle table holds one complex per sample:
/// 16 MiB at this size).
pub const MAX_WINDOW_SAMPLES: usize = 1 << 20;

/// The shape of a stream and its window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamConfig {
    /// Sample rate of the stream, Hz.
    pub sample_rate_hz: f64,
    /// Window length N in samples.
    pub window_samples: usize,
    /// Samples between updates (an update every `hop` samples once the window is full).
    pub hop_samples: usize,
    /// Resonance and window width w_f, as the batch method takes them.
    pub params: Params,
}

impl StreamConfig {
    /// Window length in seconds.
    pub fn window_seconds(&self) -> f64 {
        self.window_samples as f64 / self.sample_rate_hz
    }

    /// Checks the configuration, naming the field of a bad value: the batch method's
    /// parameter rules, then a window at least one period of the task frequency long (a
    /// shorter one cannot hold a cycle of the motion it measures) and at least the 1.25 s of
    /// valid time the method needs (a shorter one would exclude every window), and a hop in
    /// `[1, window]`.
    pub fn validate(&self) -> Result<(), Error> {
        let fs = self.sample_rate_hz;
        if !(fs.is_finite() && fs > 0.0 && fs <= crate::input::MAX_SAMPLE_RATE_HZ) {
            return Err(Error::invalid(
                "sample_rate_hz",
                fs,
                "must be finite, > 0 and <= 100000 Hz",
            ));
        }
        validate_params(&self.params)?;
        let n = self.window_samples;
        if n == 0 || n > MAX_WINDOW_SAMPLES {
            return Err(Error::invalid(
                "window_samples",
                n,
                &format!("must be in [1, {MAX_WINDOW_SAMPLES}]"),
            ));
        }
        let seconds = self.window_seconds();
        if let Some(f0) = self.params.task_frequency_hz
            && seconds * f0 < 1.0 - 1e-12
        {
            return Err(Error::invalid(
                "window_samples",
                n,
                &format!(
                    "the window ({seconds} s at {fs} Hz) is shorter than one period of the task frequency ({f0} Hz: {} s)",
                    1.0 / f0
                ),
            ));
        }
        if seconds < MIN_VALID_SECONDS {
            return Err(Error::invalid(
                "window_samples",
                n,
                &format!(
                    "the window ({seconds} s at {fs} Hz) is shorter than the {MIN_VALID_SECONDS} s of valid time the standard method needs"
                ),
            ));
        }
        if self.hop_samples == 0 || self.hop_samples > n {
            return Err(Error::invalid(
                "hop_samples",
                self.hop_samples,
                &format!("must be in [1, window_samples = {n}]"),
            ));
        }
        Ok(())
    }
}

/// The metrics of one window.
#[derive(Debug, Clone, PartialEq)]
pub struct Update {
    /// Updates so far, from 0.
    pub index: u64,
    /// Absolute sample numbers of the window's first and last samples (from 0).
    pub first_sample: u64,
    pub last_sample: u64,
    /// Valid samples in the window and their duration, s.
    pub valid_samples: usize,
    pub valid_seconds: f64,
    /// Why the window is excluded (the batch method's reasons); the metrics are then 0.
    pub excluded: Option<String>,
    /// `None` for a task without resonance.
    pub energy_at_resonance: Option<f64>,
    /// `(frequency, energy)` at 0.5, 1, 1.5 and 2.5 Hz with the window w_f.
    pub energy_at_frequency: [(f64, f64); 4],
    pub median_frequency_hz: f64,
}

/// One accumulator of the window's DFT bins and sums (see the module documentation).
#[derive(Debug, Clone)]
struct Acc {
    /// Offsets subtracted from fx, fy before summing (N).
    offset: [f64; 2],
    /// `sum w (x - offset) W^{k t}` for x = fx, fy, and `sum w W^{k t}`, for k = 1..=K.
    sx: Vec<Complex<f64>>,
    sy: Vec<Complex<f64>>,
    sw: Vec<Complex<f64>>,
    /// Valid samples, `sum w (x - offset)` and `sum w (x - offset)^2` per axis.
    count: i64,
    sum: [f64; 2],
    sum_sq: [f64; 2],
}

impl Acc {
    fn new(bins: usize, offset: [f64; 2]) -> Acc {
        Acc {
            offset,
            sx: vec![Complex::default(); bins],
            sy: vec![Complex::default(); bins],
            sw: vec![Complex::default(); bins],
            count: 0,
            sum: [0.0; 2],
            sum_sq: [0.0; 2],
        }
    }

    /// The valid mean of each axis (the offset when nothing is valid).
    fn mean(&self) -> [f64; 2] {
        if self.count == 0 {
            return self.offset;
        }
        let n = self.count as f64;
        [
            self.offset[0] + self.sum[0] / n,
            self.offset[1] + self.sum[1] / n,
        ]
    }
}

/// The incremental estimator: push samples, read updates.
#[derive(Debug, Clone)]
pub struct Estimator {
    cfg: StreamConfig,
    bins: usize,
    df: f64,
    /// `e^{-2 pi i j / N}` for j in 0..N.
    twiddle: Vec<Complex<f64>>,
    /// Per bin k, `k t mod N` for the next sample t.
    phase: Vec<usize>,
    /// The window's raw samples (ring, slot `t mod N`) and their 0/1 weights.
    ring_x: Vec<f64>,
    ring_y: Vec<f64>,
    ring_w: Vec<f64>,
    live: Acc,
    fresh: Acc,
    /// Samples the fresh accumulator has taken.
    fresh_len: usize,
    /// Samples pushed so far.
    t: u64,
    updates: u64,
    /// Scratch for one axis's band amplitudes.
    amp: [Vec<f64>; 2],
    spectrum: Spectrum,
}

impl Estimator {
    /// An estimator for `cfg` (validated here).
    pub fn new(cfg: StreamConfig) -> Result<Estimator, Error> {
        cfg.validate()?;
        let n = cfg.window_samples;
        let fs = cfg.sample_rate_hz;
        let bins = band_bins(n, fs);
        let twiddle = (0..n)
            .map(|j| {
                let a = -std::f64::consts::TAU * j as f64 / n as f64;
                Complex::new(a.cos(), a.sin())
            })
            .collect();
        Ok(Estimator {
            bins,
            df: fs / n as f64,
            twiddle,
            phase: vec![0; bins],
            ring_x: vec![0.0; n],
            ring_y: vec![0.0; n],
            ring_w: vec![0.0; n],
            live: Acc::new(bins, [0.0; 2]),
            fresh: Acc::new(bins, [0.0; 2]),
            fresh_len: 0,
            t: 0,
            updates: 0,
            amp: [Vec::with_capacity(bins), Vec::with_capacity(bins)],
            spectrum: Spectrum {
                method: Method::Standard,
                frequencies: (1..=bins).map(|k| k as f64 * (fs / n as f64)).collect(),
                amplitude: Vec::with_capacity(bins),
                bin_width_hz: fs / n as f64,
            },
            cfg,
        })
    }

    pub fn config(&self) -> &StreamConfig {
        &self.cfg
    }

    /// Samples pushed so far.
    pub fn samples(&self) -> u64 {
        self.t
    }

    /// Bins of the band (k = 1..=K).
    pub fn bins(&self) -> usize {
        self.bins
    }

    /// Takes one sample (forces in N, `valid` the masking rule's verdict: arm lifted and ball
    /// not green). Values must be finite (checked by the caller: [`Session`] does). Returns
    /// the window's metrics when this sample completes a hop of a full window.
    pub fn push(&mut self, fx: f64, fy: f64, valid: bool) -> Option<Update> {
        let n = self.cfg.window_samples;
        let slot = (self.t % n as u64) as usize;
        if self.t == 0 {
            // Offsets near the data from the start.
            self.live.offset = [fx, fy];
            self.fresh.offset = [fx, fy];
        }
        let w_new = if valid { 1.0 } else { 0.0 };
        let (old_x, old_y, w_old) = (self.ring_x[slot], self.ring_y[slot], self.ring_w[slot]);
        self.ring_x[slot] = fx;
        self.ring_y[slot] = fy;
        self.ring_w[slot] = w_new;

        let lo = self.live.offset;
        let fo = self.fresh.offset;
        // Live: add the new sample, remove the one leaving (weight 0 before the window fills).
        let (ln, lo_) = (
            [w_new * (fx - lo[0]), w_new * (fy - lo[1])],
            [w_old * (old_x - lo[0]), w_old * (old_y - lo[1])],
        );
        let dl = [ln[0] - lo_[0], ln[1] - lo_[1]];
        let dw = w_new - w_old;
        // Fresh: add only.
        let fnew = [w_new * (fx - fo[0]), w_new * (fy - fo[1])];
        {
            let (live, fresh) = (&mut self.live, &mut self.fresh);
            for k in 0..self.bins {
                let tw = self.twiddle[self.phase[k]];
                live.sx[k] += tw * dl[0];
                live.sy[k] += tw * dl[1];
                live.sw[k] += tw * dw;
                if valid {
                    fresh.sx[k] += tw * fnew[0];
                    fresh.sy[k] += tw * fnew[1];
                    fresh.sw[k] += tw;
                }
                let mut p = self.phase[k] + k + 1;
                if p >= n {
                    p -= n;
                }
                self.phase[k] = p;
            }
            live.count += i64::from(valid) - i64::from(w_old != 0.0);
            for a in 0..2 {
                live.sum[a] += dl[a];
                live.sum_sq[a] += ln[a] * ln[a] - lo_[a] * lo_[a];
                fresh.sum[a] += fnew[a];
                fresh.sum_sq[a] += fnew[a] * fnew[a];
            }
            fresh.count += i64::from(valid);
        }
        self.fresh_len += 1;
        self.t += 1;
        if self.fresh_len == n {
            // The fresh sums now cover exactly the window: they replace the live ones, and a
            // new fresh accumulator starts at the window's valid mean.
            let mean = self.fresh.mean();
            let start = if self.fresh.count > 0 { mean } else { [fx, fy] };
            let next = Acc::new(self.bins, start);
            self.live = std::mem::replace(&mut self.fresh, next);
            self.fresh_len = 0;
        }
        let full = self.t >= n as u64;
        if full && (self.t - n as u64).is_multiple_of(self.cfg.hop_samples as u64) {
            Some(self.evaluate())
        } else {
            None
        }
    }

    /// The metrics of the current window (the last N samples).
    fn evaluate(&mut self) -> Update {
        let n = self.cfg.window_samples;
        let fs = self.cfg.sample_rate_hz;
        let acc = &self.live;
        let valid = acc.count.max(0) as usize;
        let valid_seconds = valid as f64 / fs;
        let params = self.cfg.params;
        let mut u = Update {
            index: self.updates,
            first_sample: self.t - n as u64,
            last_sample: self.t - 1,
            valid_samples: valid,
            valid_seconds,
            excluded: None,
            energy_at_resonance: params.task_frequency_hz.map(|_| 0.0),
            energy_at_frequency: crate::TASK_FREQUENCIES_HZ.map(|f| (f, 0.0)),
            median_frequency_hz: 0.0,
        };
        self.updates += 1;
        if valid_seconds < MIN_VALID_SECONDS {
            u.excluded = Some(format!(
                "under {MIN_VALID_SECONDS} s of valid time ({valid_seconds:.3} s)"
            ));
            return u;
        }
        let df = self.df;
        let nv = valid as f64;
        let mut have = [false; 2];
        for (axis, has) in have.iter_mut().enumerate() {
            // Mean of the valid samples relative to the offset, and their squared deviations.
            let m = acc.sum[axis] / nv;
            let ss = (acc.sum_sq[axis] - nv * m * m).max(0.0);
            if self.no_motion(axis, valid, ss) {
                continue;
            }
            let acc = &self.live;
            let s = if axis == 0 { &acc.sx } else { &acc.sy };
            let amp = &mut self.amp[axis];
            amp.clear();
            let mut band = 0.0;
            for (x, w) in s.iter().zip(&acc.sw) {
                let c = x - w * m;
                let a = (c.re * c.re + c.im * c.im).sqrt();
                band += a * a;
                amp.push(a);
            }
            if band <= NO_BAND_ENERGY_RATIO * n as f64 * ss || band.is_nan() {
                continue;
            }
            let scale = (band * df).sqrt().recip();
            for a in amp.iter_mut() {
                *a *= scale;
            }
            *has = true;
        }
        let sp = &mut self.spectrum;
        sp.amplitude.clear();
        match have {
            [false, false] => {
                u.excluded = Some(
                    "no motion energy in (0, 4] Hz: force is constant over the valid samples"
                        .into(),
                );
                return u;
            }
            [true, false] => sp.amplitude.extend_from_slice(&self.amp[0]),
            [false, true] => sp.amplitude.extend_from_slice(&self.amp[1]),
            [true, true] => sp.amplitude.extend(
                self.amp[0]
                    .iter()
                    .zip(&self.amp[1])
                    .map(|(a, b)| (a * a + b * b).sqrt()),
            ),
        }
        if !sp.normalize() {
            u.excluded = Some("no motion energy in (0, 4] Hz: the band holds no energy".into());
            return u;
        }
        let w = params.window_hz;
        u.energy_at_resonance = params.task_frequency_hz.map(|f0| sp.energy_within(f0, w));
        u.energy_at_frequency = crate::TASK_FREQUENCIES_HZ.map(|f| (f, sp.energy_within(f, w)));
        u.median_frequency_hz = sp.median_frequency();
        u
    }

    /// The batch method's no-motion rule for one axis: RMS about the valid mean at most
    /// 1e-12 of the largest valid magnitude. The peak is scanned from the ring only near the
    /// threshold (peak^2 <= sum of squares, so a clear margin over that bound is motion).
    fn no_motion(&self, axis: usize, valid: usize, ss: f64) -> bool {
        let acc = &self.live;
        let nv = valid as f64;
        let c = acc.offset[axis];
        // sum w x^2 = sum w (x - c)^2 + 2 c sum w (x - c) + n c^2.
        let raw_sq = (acc.sum_sq[axis] + 2.0 * c * acc.sum[axis] + nv * c * c).max(0.0);
        if ss / nv > 1.0001 * NO_MOTION_RMS_RATIO.powi(2) * raw_sq {
            return false;
        }
        let ring = if axis == 0 {
            &self.ring_x
        } else {
            &self.ring_y
        };
        let peak = ring
            .iter()
            .zip(&self.ring_w)
            .filter(|(_, w)| **w != 0.0)
            .fold(0.0f64, |p, (v, _)| p.max(v.abs()));
        crate::input::no_motion(valid, ss, peak)
    }
}

#[cfg(test)]
mod tests;
