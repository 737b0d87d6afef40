//! The `standard` QADR method (SPEC §3).
//!
//! For each of the x and y force channels: take the valid samples (arm lifted and ball not
//! green where those masks are given; all samples otherwise), subtract their mean, set the
//! masked samples to 0 so the series keeps its length N and its timing, take the real FFT,
//! `A_k = |X_k|` at `f_k = k fs / N`, keep `0 < f_k <= 4 Hz`, and normalize to unit energy
//! (`sum A_k^2 df = 1`, `df = fs / N`). The axes are combined by energy,
//! `A = sqrt(A_x^2 + A_y^2)`, renormalized to unit energy.

use std::cell::RefCell;

use dyad_kit::Error;
use realfft::RealFftPlanner;

use crate::{BAND_MAX_HZ, EDGE_TOLERANCE_HZ, MIN_VALID_SECONDS};

/// Largest series scored in one call (samples per channel): 24 h at 100 Hz.
pub const MAX_SAMPLES: usize = 8_640_000;

/// Largest sample rate accepted, in Hz.
pub const MAX_SAMPLE_RATE_HZ: f64 = 100_000.0;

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

/// Parameters of energy@resonance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// The task's resonant frequency f0 in Hz, in (0, 4].
    pub task_frequency_hz: f64,
    /// Window width w_f in Hz.
    pub window_hz: f64,
}

/// A unit-energy amplitude spectrum over `0 < f <= 4 Hz`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Spectrum {
    pub frequencies: Vec<f64>,
    pub amplitude: Vec<f64>,
    /// `df = fs / N`.
    pub bin_width_hz: f64,
}

impl Spectrum {
    /// `sum A_k^2 df` over bins with `|f_k - center| <= width / 2` (+ edge tolerance).
    pub fn energy_within(&self, center_hz: f64, width_hz: f64) -> f64 {
        let half = width_hz / 2.0 + EDGE_TOLERANCE_HZ;
        self.frequencies
            .iter()
            .zip(&self.amplitude)
            .filter(|(f, _)| (**f - center_hz).abs() <= half)
            .map(|(_, a)| a * a * self.bin_width_hz)
            .sum()
    }

    /// Frequency where cumulative energy from the lowest bin reaches 0.5, with each bin's
    /// energy spread evenly over `[f_k - df/2, f_k + df/2]` (so a pure tone's median is its
    /// own frequency).
    pub fn median_frequency(&self) -> f64 {
        let df = self.bin_width_hz;
        let mut cumulative = 0.0;
        for (f, a) in self.frequencies.iter().zip(&self.amplitude) {
            let e = a * a * df;
            if e > 0.0 && cumulative + e >= 0.5 {
                return f - df / 2.0 + (0.5 - cumulative) / e * df;
            }
            cumulative += e;
        }
        // Only reachable through rounding when the last bins hold the median.
        self.frequencies.last().copied().unwrap_or(0.0)
    }
}

/// The outcome of scoring one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Score {
    pub energy_at_resonance: f64,
    /// Energy in the window w_f around 0.5, 1, 1.5 and 2.5 Hz, in that order.
    pub energy_at_frequency: [f64; 4],
    pub median_frequency_hz: f64,
    pub valid_seconds: f64,
    /// `Some(reason)` when the trial is excluded; the metrics are then 0.
    pub excluded: Option<String>,
    pub spectrum: Spectrum,
}

/// Checks the parameters, naming the request field of a bad one.
pub fn validate_params(p: &Params) -> Result<(), Error> {
    let f0 = p.task_frequency_hz;
    if !(f0.is_finite() && f0 > 0.0 && f0 <= BAND_MAX_HZ) {
        return Err(Error::invalid(
            "task_frequency_hz",
            f0,
            "must be in (0, 4] Hz",
        ));
    }
    let w = p.window_hz;
    if !(w.is_finite() && w > 0.0 && w <= 2.0 * BAND_MAX_HZ) {
        return Err(Error::invalid("window_hz", w, "must be in (0, 8] Hz"));
    }
    Ok(())
}

/// Checks the recording, naming the field of a bad value.
pub fn validate_input(x: &Input<'_>) -> Result<(), Error> {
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
    dyad_kit::validate::all_finite("series.channels[fx].values", x.fx)?;
    dyad_kit::validate::all_finite("series.channels[fy].values", x.fy)?;
    for (name, m) in [("lifted", x.lifted), ("green", x.green)] {
        if let Some(m) = m
            && let Some(i) = m.iter().position(|v| *v != 0.0 && *v != 1.0)
        {
            return Err(Error::invalid(
                &format!("series.channels[{name}].values[{i}]"),
                m[i],
                "masks must be 0 or 1",
            ));
        }
    }
    Ok(())
}

thread_local! {
    // FFT plans are costly to build and reused across trials of the same length.
    static PLANNER: RefCell<RealFftPlanner<f64>> = RefCell::new(RealFftPlanner::new());
}

/// Which samples count: arm lifted and ball not green (where those masks exist).
fn valid_mask(x: &Input<'_>) -> Vec<bool> {
    (0..x.fx.len())
        .map(|i| {
            let lifted = x.lifted.is_none_or(|m| m[i] == 1.0);
            let green = x.green.is_some_and(|m| m[i] == 1.0);
            lifted && !green
        })
        .collect()
}

/// The amplitude spectrum `|X_k|` of one axis over the band, with the masking rule applied;
/// `None` when the axis carries no energy in the band.
fn axis_amplitude(values: &[f64], valid: &[bool], fs: f64) -> Result<Option<Vec<f64>>, Error> {
    let n = values.len();
    let n_valid = valid.iter().filter(|v| **v).count();
    let mean = values
        .iter()
        .zip(valid)
        .filter(|(_, ok)| **ok)
        .map(|(v, _)| v)
        .sum::<f64>()
        / n_valid as f64;
    let mut input: Vec<f64> = values
        .iter()
        .zip(valid)
        .map(|(v, ok)| if *ok { v - mean } else { 0.0 })
        .collect();
    let spectrum = PLANNER.with(|p| {
        let plan = p.borrow_mut().plan_fft_forward(n);
        let mut out = plan.make_output_vec();
        plan.process(&mut input, &mut out)
            .map(|_| out)
            .map_err(Error::internal)
    })?;
    let df = fs / n as f64;
    let amp: Vec<f64> = band_bins(n, fs).map(|k| spectrum[k].norm()).collect();
    let energy: f64 = amp.iter().map(|a| a * a * df).sum();
    if energy > 0.0 && energy.is_finite() {
        let scale = energy.sqrt().recip();
        Ok(Some(amp.into_iter().map(|a| a * scale).collect()))
    } else {
        Ok(None)
    }
}

/// Indices k of the rfft bins with `0 < f_k <= 4 Hz`.
fn band_bins(n: usize, fs: f64) -> impl Iterator<Item = usize> {
    (1..=n / 2).take_while(move |k| *k as f64 * fs / n as f64 <= BAND_MAX_HZ + EDGE_TOLERANCE_HZ)
}

/// Scores one trial with the standard method. Validates input and parameters first.
pub fn score(x: &Input<'_>, p: &Params) -> Result<Score, Error> {
    validate_params(p)?;
    validate_input(x)?;
    let fs = x.sample_rate_hz;
    let n = x.fx.len();
    let valid = valid_mask(x);
    let n_valid = valid.iter().filter(|v| **v).count();
    let valid_seconds = n_valid as f64 / fs;
    let excluded = |reason: String| Score {
        energy_at_resonance: 0.0,
        energy_at_frequency: [0.0; 4],
        median_frequency_hz: 0.0,
        valid_seconds,
        excluded: Some(reason),
        spectrum: Spectrum::default(),
    };
    if valid_seconds < MIN_VALID_SECONDS {
        return Ok(excluded(format!(
            "under {MIN_VALID_SECONDS} s of valid time ({valid_seconds:.3} s)"
        )));
    }
    let df = fs / n as f64;
    let frequencies: Vec<f64> = band_bins(n, fs).map(|k| k as f64 * df).collect();
    if frequencies.is_empty() {
        return Ok(excluded(format!(
            "no frequency bin in (0, 4] Hz: the series is too short ({n} samples at {fs} Hz)"
        )));
    }
    let ax = axis_amplitude(x.fx, &valid, fs)?;
    let ay = axis_amplitude(x.fy, &valid, fs)?;
    let combined: Vec<f64> = match (&ax, &ay) {
        (None, None) => {
            return Ok(excluded(
                "no motion energy in (0, 4] Hz: force is constant over the valid samples".into(),
            ));
        }
        (Some(a), None) | (None, Some(a)) => a.clone(),
        (Some(a), Some(b)) => a.iter().zip(b).map(|(u, v)| u.hypot(*v)).collect(),
    };
    let energy: f64 = combined.iter().map(|a| a * a * df).sum();
    let scale = energy.sqrt().recip();
    let spectrum = Spectrum {
        frequencies,
        amplitude: combined.into_iter().map(|a| a * scale).collect(),
        bin_width_hz: df,
    };
    let energy_at_frequency =
        crate::TASK_FREQUENCIES_HZ.map(|f| spectrum.energy_within(f, p.window_hz));
    Ok(Score {
        energy_at_resonance: spectrum.energy_within(p.task_frequency_hz, p.window_hz),
        energy_at_frequency,
        median_frequency_hz: spectrum.median_frequency(),
        valid_seconds,
        excluded: None,
        spectrum,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn sine(f: f64, fs: f64, n: usize, amp: f64, phase: f64) -> Vec<f64> {
        (0..n)
            .map(|i| amp * (2.0 * PI * f * i as f64 / fs + phase).sin())
            .collect()
    }

    fn input<'a>(fs: f64, fx: &'a [f64], fy: &'a [f64]) -> Input<'a> {
        Input {
            sample_rate_hz: fs,
            fx,
            fy,
            lifted: None,
            green: None,
        }
    }

    const P1: Params = Params {
        task_frequency_hz: 1.0,
        window_hz: 0.4,
    };

    #[test]
    fn pure_sinusoid_on_a_bin_has_all_its_energy_at_its_frequency() {
        // 30 s at 20 Hz: df = 1/30 Hz, every task frequency is on a bin.
        let (fs, n) = (20.0, 600);
        for f0 in crate::TASK_FREQUENCIES_HZ {
            let fx = sine(f0, fs, n, 3.0, 0.3);
            let fy = sine(f0, fs, n, 1.0, 1.1);
            let p = Params {
                task_frequency_hz: f0,
                window_hz: 0.4,
            };
            let s = score(&input(fs, &fx, &fy), &p).unwrap();
            assert!(
                (s.energy_at_resonance - 1.0).abs() < 1e-9,
                "{f0}: {}",
                s.energy_at_resonance
            );
            assert!(
                (s.median_frequency_hz - f0).abs() < 1e-9,
                "{}",
                s.median_frequency_hz
            );
        }
    }

    #[test]
    fn sinusoid_at_another_bin_outside_the_window_gives_no_energy() {
        let (fs, n) = (20.0, 600);
        let fx = sine(2.5, fs, n, 2.0, 0.0);
        let fy = vec![0.0; n];
        let s = score(&input(fs, &fx, &fy), &P1).unwrap();
        assert!(s.energy_at_resonance < 1e-9, "{}", s.energy_at_resonance);
        assert!((s.energy_at_frequency[3] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn spectrum_has_unit_energy_and_band_limits() {
        let (fs, n) = (50.0, 1001);
        let fx: Vec<f64> = (0..n).map(|i| ((i * 7919) % 101) as f64 / 10.0).collect();
        let fy: Vec<f64> = (0..n).map(|i| ((i * 104729) % 97) as f64 / 7.0).collect();
        let s = score(&input(fs, &fx, &fy), &P1).unwrap();
        let e: f64 =
            s.spectrum.amplitude.iter().map(|a| a * a).sum::<f64>() * s.spectrum.bin_width_hz;
        assert!((e - 1.0).abs() < 1e-12);
        assert!(s.spectrum.frequencies[0] > 0.0);
        assert!(*s.spectrum.frequencies.last().unwrap() <= 4.0 + 1e-9);
        assert!((s.spectrum.bin_width_hz - fs / n as f64).abs() < 1e-15);
    }

    #[test]
    fn masked_samples_are_zeroed_after_mean_removal() {
        // A large offset on masked samples must not leak into the spectrum.
        let (fs, n) = (20.0, 600);
        let mut fx = sine(1.0, fs, n, 1.0, 0.0);
        let fy = sine(1.0, fs, n, 1.0, 0.5);
        let lifted: Vec<f64> = (0..n).map(|i| if i < 100 { 0.0 } else { 1.0 }).collect();
        for v in fx.iter_mut().take(100) {
            *v += 1000.0;
        }
        let masked = Input {
            lifted: Some(&lifted),
            ..input(fs, &fx, &fy)
        };
        let s = score(&masked, &P1).unwrap();
        let clean: Vec<f64> = fx
            .iter()
            .enumerate()
            .map(|(i, v)| if i < 100 { 0.0 } else { *v })
            .collect();
        let s2 = score(
            &Input {
                lifted: Some(&lifted),
                ..input(fs, &clean, &fy)
            },
            &P1,
        )
        .unwrap();
        assert!((s.energy_at_resonance - s2.energy_at_resonance).abs() < 1e-12);
        assert!((s.valid_seconds - 25.0).abs() < 1e-12);
    }

    #[test]
    fn too_little_valid_time_is_excluded() {
        let (fs, n) = (20.0, 600);
        let fx = sine(1.0, fs, n, 1.0, 0.0);
        let green: Vec<f64> = (0..n).map(|i| if i < 24 { 0.0 } else { 1.0 }).collect();
        let s = score(
            &Input {
                green: Some(&green),
                ..input(fs, &fx, &fx)
            },
            &P1,
        )
        .unwrap();
        assert!(s.excluded.as_deref().unwrap().contains("1.25 s"));
        assert_eq!(s.energy_at_resonance, 0.0);
        assert!((s.valid_seconds - 1.2).abs() < 1e-12);
    }

    #[test]
    fn constant_force_is_excluded_not_nan() {
        let fx = vec![2.0; 600];
        let s = score(&input(20.0, &fx, &fx), &P1).unwrap();
        assert!(s.excluded.unwrap().contains("no motion energy"));
        assert!(!s.energy_at_resonance.is_nan());
    }

    #[test]
    fn bad_input_names_the_field() {
        let ok = sine(1.0, 20.0, 600, 1.0, 0.0);
        let mut nan = ok.clone();
        nan[17] = f64::NAN;
        let cases: Vec<(Input<'_>, Params, &str)> = vec![
            (
                input(20.0, &ok, &ok),
                Params {
                    task_frequency_hz: 4.5,
                    ..P1
                },
                "task_frequency_hz = 4.5",
            ),
            (
                input(20.0, &ok, &ok),
                Params {
                    task_frequency_hz: 0.0,
                    ..P1
                },
                "task_frequency_hz = 0",
            ),
            (
                input(20.0, &ok, &ok),
                Params {
                    window_hz: -1.0,
                    ..P1
                },
                "window_hz = -1",
            ),
            (input(0.0, &ok, &ok), P1, "series.sample_rate_hz = 0"),
            (input(f64::NAN, &ok, &ok), P1, "series.sample_rate_hz = NaN"),
            (input(20.0, &[], &[]), P1, "series is empty"),
            (
                input(20.0, &nan, &ok),
                P1,
                "series.channels[fx].values[17] = NaN",
            ),
            (input(20.0, &ok, &ok[..10]), P1, "series.channels[fy]"),
        ];
        for (x, p, needle) in cases {
            let e = score(&x, &p).unwrap_err();
            assert!(matches!(e, Error::InvalidArgument(_)), "{e:?}");
            assert!(
                e.to_string().contains(needle),
                "{e} does not contain {needle}"
            );
        }
    }

    #[test]
    fn two_tones_split_energy_by_power() {
        // Amplitudes 2 and 1 on bins: energy splits 4:1.
        let (fs, n) = (20.0, 600);
        let a = sine(1.0, fs, n, 2.0, 0.0);
        let b = sine(2.5, fs, n, 1.0, 0.2);
        let fx: Vec<f64> = a.iter().zip(&b).map(|(u, v)| u + v).collect();
        let zeros = vec![0.0; n];
        let s = score(&input(fs, &fx, &zeros), &P1).unwrap();
        assert!((s.energy_at_resonance - 0.8).abs() < 1e-9);
        assert!((s.energy_at_frequency[3] - 0.2).abs() < 1e-9);
    }
}
