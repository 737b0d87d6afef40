//! Scoring one trial with either method: every per-trial metric of SPEC §3, read off the
//! method's unit-energy spectrum.
//!
//! - energy@resonance: energy in the window w_f around the task's resonance f0;
//! - energy@frequency: the same at 0.5, 1, 1.5 and 2.5 Hz regardless of the task;
//! - median frequency (thesis §3.3.2; SPEC §3 spreading rule);
//! - average amplitude: energy within ± 0.5 Hz of 0, 0.25, ..., 3.25 Hz (thesis §3.3.2).
//!
//! Each result names its method, its parameters and [`crate::CODE_VERSION`].

use dyad_kit::Error;
use serde_json::{Value, json};

use crate::input::{Input, Params, validate_params, validate_shape};
use crate::spectrum::Spectrum;
use crate::{Method, dynamictasks, standard};

/// The outcome of scoring one trial.
#[derive(Debug, Clone, PartialEq)]
pub struct Score {
    pub method: Method,
    pub params: Params,
    pub sample_rate_hz: f64,
    /// Samples per channel of the recording.
    pub samples: usize,
    /// Which masks the recording had: (lifted, green).
    pub masks: (bool, bool),
    /// Valid samples (standard) or remaining rows (dynamictasks), and their duration.
    pub valid_samples: usize,
    pub valid_seconds: f64,
    /// `Some(reason)` when the trial is excluded; the metrics are then 0 and the spectrum
    /// empty.
    pub excluded: Option<String>,
    /// `None` for a task without resonance (and 0 when excluded).
    pub energy_at_resonance: Option<f64>,
    /// `(frequency, energy)` at 0.5, 1, 1.5 and 2.5 Hz, with the window w_f.
    pub energy_at_frequency: [(f64, f64); 4],
    pub median_frequency_hz: f64,
    /// `(center, energy)` for centres 0, 0.25, ..., 3.25 Hz.
    pub average_amplitude: Vec<(f64, f64)>,
    pub spectrum: Spectrum,
}

/// Scores one trial with `method`. Validates the recording and the parameters first: bad
/// input is INVALID_ARGUMENT naming the field and the value.
pub fn score(x: &Input<'_>, p: &Params, method: Method) -> Result<Score, Error> {
    validate_params(p)?;
    // The values (forces finite, masks 0/1) are checked by the methods as they read them, so
    // a long trial is read from memory as few times as possible.
    validate_shape(x)?;
    let analysis = match method {
        Method::Standard => standard::analyse(x)?,
        Method::DynamicTasks => dynamictasks::analyse(x)?,
    };
    let mut s = Score {
        method,
        params: *p,
        sample_rate_hz: x.sample_rate_hz,
        samples: x.fx.len(),
        masks: (x.lifted.is_some(), x.green.is_some()),
        valid_samples: analysis.valid_samples,
        valid_seconds: analysis.valid_seconds,
        excluded: None,
        energy_at_resonance: p.task_frequency_hz.map(|_| 0.0),
        energy_at_frequency: crate::TASK_FREQUENCIES_HZ.map(|f| (f, 0.0)),
        median_frequency_hz: 0.0,
        average_amplitude: (0..crate::AVERAGE_AMPLITUDE_BANDS)
            .map(|i| (crate::average_amplitude_center(i), 0.0))
            .collect(),
        spectrum: Spectrum {
            method,
            ..Spectrum::default()
        },
    };
    match analysis.spectrum {
        Err(reason) => s.excluded = Some(reason),
        Ok(spectrum) => {
            let w = p.window_hz;
            s.energy_at_resonance = p.task_frequency_hz.map(|f0| spectrum.energy_within(f0, w));
            s.energy_at_frequency =
                crate::TASK_FREQUENCIES_HZ.map(|f| (f, spectrum.energy_within(f, w)));
            s.median_frequency_hz = spectrum.median_frequency();
            s.average_amplitude = spectrum.average_amplitude();
            s.spectrum = spectrum;
        }
    }
    Ok(s)
}

/// The exact parameters of a method, as recorded with its scores.
pub fn method_parameters(method: Method) -> Value {
    match method {
        Method::Standard => json!({
            "band_hz": [0.0, crate::BAND_MAX_HZ],
            "mean_removal": "mean of the valid samples",
            "masked_samples": "set to 0 (series keeps its length and timing)",
            "fft": "rfft, A_k = |X_k| at f_k = k fs / N, 0 < f_k <= 4 Hz",
            "axis_combination": "sqrt(A_x^2 + A_y^2), renormalized",
            "window_rule": "|f_k - c| <= w/2 + 1e-9",
            "min_valid_seconds": crate::MIN_VALID_SECONDS,
        }),
        Method::DynamicTasks => json!({
            "bins": dynamictasks::BINS,
            "bin_spacing_hz": dynamictasks::BIN_SPACING_HZ,
            "mean_removal": "none",
            "masked_samples": "rows dropped and the rest concatenated",
            "fft": "|fft(y, norm=\"ortho\")| over the first n // 2 bins, numpy fftfreq",
            "bin_rule": "[w_j - 0.075, w_j + 0.075), mean of magnitudes, empty bin 0",
            "energy": "sum over bins j >= 1 of A_j^2 * 0.15",
            "axis_combination": "A_x + A_y, renormalized",
            "window_rule": "c - h < w_j < c + h, h = w/2 + 1e-13",
            "min_rows": dynamictasks::MAX_EXCLUDED_ROWS + 1,
        }),
    }
}

impl Score {
    /// Whether the trial is excluded.
    pub fn is_excluded(&self) -> bool {
        self.excluded.is_some()
    }

    /// The exact parameters that produced this score, as JSON (recorded with the score).
    pub fn parameters_json(&self) -> Value {
        let valid_rule = match self.masks {
            (false, false) => "all samples",
            (true, false) => "lifted",
            (false, true) => "!green",
            (true, true) => "lifted && !green",
        };
        json!({
            "method": self.method.as_str(),
            "task_frequency_hz": self.params.task_frequency_hz,
            "window_hz": self.params.window_hz,
            "energy_at_frequency_hz": crate::TASK_FREQUENCIES_HZ,
            "average_amplitude_window_hz": crate::AVERAGE_AMPLITUDE_WINDOW_HZ,
            "average_amplitude_centers_hz": self.average_amplitude.iter().map(|(c, _)| *c).collect::<Vec<_>>(),
            "valid_rule": valid_rule,
            "sample_rate_hz": self.sample_rate_hz,
            "samples": self.samples,
            "method_parameters": method_parameters(self.method),
        })
    }

    /// The metrics other than energy@resonance, as JSON (what records stores as
    /// `metrics_json`).
    pub fn metrics_json(&self) -> Value {
        let ex = self.is_excluded();
        let num = |v: f64| if ex { Value::Null } else { json!(v) };
        let eaf: serde_json::Map<String, Value> = self
            .energy_at_frequency
            .iter()
            .map(|(f, e)| (format!("{f}"), num(*e)))
            .collect();
        json!({
            "energy_at_frequency": eaf,
            "median_frequency": num(self.median_frequency_hz),
            "average_amplitude": self.average_amplitude.iter()
                .map(|(c, e)| json!({"center": c, "energy": num(*e)}))
                .collect::<Vec<_>>(),
        })
    }

    /// The whole score as JSON: every metric (null when excluded or not defined), the
    /// spectrum, the method, its parameters and the code version. This is what `dyad score`
    /// prints.
    pub fn to_json(&self) -> Value {
        let ex = self.is_excluded();
        let mut v = self.metrics_json();
        let obj = match v.as_object_mut() {
            Some(o) => o,
            None => return v,
        };
        obj.insert("method".into(), json!(self.method.as_str()));
        obj.insert(
            "energy_at_resonance".into(),
            match self.energy_at_resonance {
                Some(e) if !ex => json!(e),
                _ => Value::Null,
            },
        );
        obj.insert("valid_seconds".into(), json!(self.valid_seconds));
        obj.insert("valid_samples".into(), json!(self.valid_samples));
        obj.insert("excluded".into(), json!(self.excluded));
        obj.insert(
            "spectrum".into(),
            json!({
                "frequencies": self.spectrum.frequencies,
                "amplitude": self.spectrum.amplitude,
                "bin_width_hz": self.spectrum.bin_width_hz,
            }),
        );
        obj.insert("parameters".into(), self.parameters_json());
        obj.insert("code_version".into(), json!(crate::CODE_VERSION));
        v
    }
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

    /// A seeded uniform generator in [-1, 1) (splitmix64), so tests need no crate.
    fn noise(seed: u64, n: usize) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = s;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                z ^= z >> 31;
                (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64) * 2.0 - 1.0
            })
            .collect()
    }

    const P1: Params = Params {
        task_frequency_hz: Some(1.0),
        window_hz: 0.4,
    };
    const METHODS: [Method; 2] = [Method::Standard, Method::DynamicTasks];

    #[test]
    fn pure_sinusoid_on_a_bin_has_all_its_energy_at_its_frequency() {
        // 30 s at 20 Hz: df = 1/30 Hz, every task frequency is on a bin.
        let (fs, n) = (20.0, 600);
        for f0 in crate::TASK_FREQUENCIES_HZ {
            let fx = sine(f0, fs, n, 3.0, 0.3);
            let fy = sine(f0, fs, n, 1.0, 1.1);
            let p = Params::resonant(f0, 0.4);
            let s = score(&input(fs, &fx, &fy), &p, Method::Standard).unwrap();
            let e = s.energy_at_resonance.unwrap();
            assert!((e - 1.0).abs() < 1e-9, "{f0}: {e}");
            assert!(
                (s.median_frequency_hz - f0).abs() < 1e-9,
                "{}",
                s.median_frequency_hz
            );
            let i = crate::TASK_FREQUENCIES_HZ
                .iter()
                .position(|f| *f == f0)
                .unwrap();
            assert!((s.energy_at_frequency[i].1 - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn pure_sinusoid_under_dynamictasks_lands_in_its_bins() {
        // A tone exactly on a bin centre (1.05 Hz = w_7) and on the FFT grid (20 s at 20 Hz:
        // df = 0.05 Hz) puts all its energy in that bin; the median is the bin's centre.
        let (fs, n) = (20.0, 400);
        let fx = sine(1.05, fs, n, 2.0, 0.4);
        let fy = sine(1.05, fs, n, 1.0, 0.0);
        let s = score(&input(fs, &fx, &fy), &P1, Method::DynamicTasks).unwrap();
        assert!((s.energy_at_resonance.unwrap() - 1.0).abs() < 1e-9);
        assert!(
            (s.median_frequency_hz - 1.05).abs() < 1e-9,
            "{}",
            s.median_frequency_hz
        );
        assert_eq!(s.spectrum.frequencies.len(), 24);
    }

    #[test]
    fn sinusoid_outside_the_window_gives_no_energy() {
        let (fs, n) = (20.0, 600);
        let fx = sine(2.5, fs, n, 2.0, 0.0);
        let fy = vec![0.0; n];
        for m in METHODS {
            let s = score(&input(fs, &fx, &fy), &P1, m).unwrap();
            assert!(s.energy_at_resonance.unwrap() < 1e-9, "{m}");
            assert!((s.energy_at_frequency[3].1 - 1.0).abs() < 1e-9, "{m}");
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
        let s = score(&input(fs, &fx, &zeros), &P1, Method::Standard).unwrap();
        assert!((s.energy_at_resonance.unwrap() - 0.8).abs() < 1e-9);
        assert!((s.energy_at_frequency[3].1 - 0.2).abs() < 1e-9);
        // Median: 0.8 of the energy sits in the 1 Hz bin; half is reached inside it at
        // 1 - df/2 + 0.5/0.8 df.
        let df = 1.0 / 30.0;
        assert!((s.median_frequency_hz - (1.0 - df / 2.0 + 0.625 * df)).abs() < 1e-9);
        // dynamictasks on bin centres (1.05 and 2.55 Hz, on the FFT grid of 400 samples):
        // each bin averages three FFT values of which one is non-zero, the same 4:1 split.
        let n = 400;
        let zeros = vec![0.0; n];
        let a = sine(1.05, fs, n, 2.0, 0.0);
        let b = sine(2.55, fs, n, 1.0, 0.2);
        let fx: Vec<f64> = a.iter().zip(&b).map(|(u, v)| u + v).collect();
        let s = score(&input(fs, &fx, &zeros), &P1, Method::DynamicTasks).unwrap();
        assert!((s.energy_at_resonance.unwrap() - 0.8).abs() < 1e-9);
        assert!((s.energy_at_frequency[3].1 - 0.2).abs() < 1e-9);
    }

    #[test]
    fn constant_force_is_excluded_not_nan() {
        for c in [2.0, 0.1, -3.7, 0.0] {
            let fx = vec![c; 600];
            for m in METHODS {
                let s = score(&input(20.0, &fx, &fx), &P1, m).unwrap();
                assert!(
                    s.excluded.as_deref().unwrap().contains("no motion energy"),
                    "{m} {c}"
                );
                assert!(!s.energy_at_resonance.unwrap().is_nan());
                assert!(!s.median_frequency_hz.is_nan());
            }
        }
        // One constant axis: the other carries the score.
        let fx = sine(1.0, 20.0, 600, 1.0, 0.0);
        let fy = vec![0.1; 600];
        for m in METHODS {
            let s = score(&input(20.0, &fx, &fy), &P1, m).unwrap();
            assert!(s.excluded.is_none(), "{m}");
            assert!(s.energy_at_resonance.unwrap() > 0.99, "{m}");
        }
    }

    #[test]
    fn white_noise_spreads_energy_evenly() {
        // Over many seeds, each 1-Hz band of (0, 4] holds about a quarter of the energy.
        let (fs, n) = (20.0, 600);
        for m in METHODS {
            let mut bands = [0.0f64; 4];
            let seeds = 40;
            for seed in 0..seeds {
                let fx = noise(seed, n);
                let fy = noise(seed + 1000, n);
                let s = score(&input(fs, &fx, &fy), &P1, m).unwrap();
                // Band b: frequencies in (b, b + 1]; by the method's window rule around
                // b + 0.5 with width 1 (edges shared between bands are negligible on average).
                for (b, acc) in bands.iter_mut().enumerate() {
                    *acc += s.spectrum.energy_within(b as f64 + 0.5, 1.0) / seeds as f64;
                }
            }
            // dynamictasks has 24 bins up to 3.6 Hz: 6, 7, 7 and 5 of them fall in the four
            // bands (w_20 = 2.999999999999999 lies within 1e-13 of 3 and counts in both of
            // its neighbours' bands).
            let expected: [f64; 4] = match m {
                Method::Standard => [0.25; 4],
                Method::DynamicTasks => [6.0 / 24.0, 7.0 / 24.0, 7.0 / 24.0, 5.0 / 24.0],
            };
            for (b, e) in bands.iter().enumerate() {
                assert!(
                    (e - expected[b]).abs() < 0.03,
                    "{m} band {b}: {e} vs {}",
                    expected[b]
                );
            }
        }
    }

    #[test]
    fn properties_hold_over_seeds() {
        // Unit energy, 0 <= energy <= 1, and invariance to scaling the force.
        for seed in 0..30u64 {
            let n = 300 + (seed as usize * 37) % 700;
            let fs = [20.0, 50.0, 200.0][seed as usize % 3];
            let mut fx = noise(seed, n);
            let fy = noise(seed ^ 0xABCD, n);
            // Give it some low-frequency content too.
            for (i, v) in fx.iter_mut().enumerate() {
                *v += 3.0 * (2.0 * PI * 1.3 * i as f64 / fs).sin();
            }
            let p = Params::resonant(1.5, 0.6);
            for m in METHODS {
                let s = score(&input(fs, &fx, &fy), &p, m).unwrap();
                assert!((s.spectrum.energy() - 1.0).abs() < 1e-12, "{m} {seed}");
                let mut all = vec![s.energy_at_resonance.unwrap()];
                all.extend(s.energy_at_frequency.iter().map(|(_, e)| *e));
                all.extend(s.average_amplitude.iter().map(|(_, e)| *e));
                for e in all {
                    assert!((0.0..=1.0 + 1e-12).contains(&e), "{m} {seed}: {e}");
                }
                assert!(s.median_frequency_hz > 0.0 && s.median_frequency_hz <= 4.0);
                let k = 1e3 * (seed as f64 + 0.5);
                let gx: Vec<f64> = fx.iter().map(|v| v * k).collect();
                let gy: Vec<f64> = fy.iter().map(|v| v * k).collect();
                let g = score(&input(fs, &gx, &gy), &p, m).unwrap();
                let rel = |a: f64, b: f64| (a - b).abs() <= 1e-10 * a.abs().max(1e-3);
                assert!(rel(
                    s.energy_at_resonance.unwrap(),
                    g.energy_at_resonance.unwrap()
                ));
                assert!(rel(s.median_frequency_hz, g.median_frequency_hz));
                for (a, b) in s.spectrum.amplitude.iter().zip(&g.spectrum.amplitude) {
                    assert!(rel(*a, *b), "{m} {seed}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn masked_samples_are_zeroed_after_mean_removal() {
        // A large offset on masked samples must not leak into the spectrum.
        let (fs, n) = (20.0, 600);
        let mut fx = sine(1.0, fs, n, 1.0, 0.0);
        let fy = sine(1.0, fs, n, 1.0, 0.5);
        let lifted: Vec<f64> = (0..n).map(|i| if i < 100 { 0.0 } else { 1.0 }).collect();
        let clean = fx.clone();
        for v in fx.iter_mut().take(100) {
            *v += 1000.0;
        }
        for m in METHODS {
            let a = score(
                &Input {
                    lifted: Some(&lifted),
                    ..input(fs, &fx, &fy)
                },
                &P1,
                m,
            )
            .unwrap();
            let b = score(
                &Input {
                    lifted: Some(&lifted),
                    ..input(fs, &clean, &fy)
                },
                &P1,
                m,
            )
            .unwrap();
            assert!(
                (a.energy_at_resonance.unwrap() - b.energy_at_resonance.unwrap()).abs() < 1e-12
            );
            assert!((a.valid_seconds - 25.0).abs() < 1e-12);
            assert_eq!(a.valid_samples, 500);
        }
    }

    #[test]
    fn masks_that_keep_every_sample_change_nothing() {
        let fx = noise(11, 997);
        let fy = noise(12, 997);
        let (ones, zeros) = (vec![1.0; 997], vec![0.0; 997]);
        for m in METHODS {
            let plain = score(&input(50.0, &fx, &fy), &P1, m).unwrap();
            for (l, g) in [
                (Some(&ones[..]), None),
                (None, Some(&zeros[..])),
                (Some(&ones[..]), Some(&zeros[..])),
            ] {
                let masked = Input {
                    lifted: l,
                    green: g,
                    ..input(50.0, &fx, &fy)
                };
                let s = score(&masked, &P1, m).unwrap();
                assert_eq!(s.spectrum, plain.spectrum, "{m}");
                assert_eq!(s.valid_samples, 997);
            }
        }
    }

    #[test]
    fn too_little_valid_time_is_excluded() {
        let (fs, n) = (20.0, 600);
        let fx = sine(1.0, fs, n, 1.0, 0.0);
        // 24 valid samples = 1.2 s: under 1.25 s (standard) and under 26 rows (dynamictasks).
        let green: Vec<f64> = (0..n).map(|i| if i < 24 { 0.0 } else { 1.0 }).collect();
        let x = Input {
            green: Some(&green),
            ..input(fs, &fx, &fx)
        };
        let s = score(&x, &P1, Method::Standard).unwrap();
        assert!(s.excluded.as_deref().unwrap().contains("1.25 s"));
        assert_eq!(s.energy_at_resonance, Some(0.0));
        assert!((s.valid_seconds - 1.2).abs() < 1e-12);
        assert!(s.to_json()["energy_at_resonance"].is_null());
        let d = score(&x, &P1, Method::DynamicTasks).unwrap();
        assert!(
            d.excluded.as_deref().unwrap().contains("25 or fewer"),
            "{:?}",
            d.excluded
        );
        // Exactly 25 valid samples = 1.25 s is kept by standard, excluded by dynamictasks.
        let green: Vec<f64> = (0..n).map(|i| if i < 25 { 0.0 } else { 1.0 }).collect();
        let x = Input {
            green: Some(&green),
            ..input(fs, &fx, &fx)
        };
        assert!(score(&x, &P1, Method::Standard).unwrap().excluded.is_none());
        assert!(
            score(&x, &P1, Method::DynamicTasks)
                .unwrap()
                .excluded
                .is_some()
        );
    }

    #[test]
    fn no_resonance_gives_no_energy_at_resonance() {
        let fx = noise(3, 1000);
        let p = Params {
            task_frequency_hz: None,
            window_hz: 0.6,
        };
        let s = score(&input(50.0, &fx, &fx), &p, Method::Standard).unwrap();
        assert_eq!(s.energy_at_resonance, None);
        let j = s.to_json();
        assert!(j["energy_at_resonance"].is_null());
        assert!(j["median_frequency"].is_number());
        assert_eq!(j["average_amplitude"].as_array().unwrap().len(), 14);
        assert_eq!(j["average_amplitude"][13]["center"], 3.25);
        for k in ["0.5", "1", "1.5", "2.5"] {
            assert!(j["energy_at_frequency"][k].is_number(), "{k}");
        }
    }

    #[test]
    fn bad_input_names_the_field() {
        let ok = sine(1.0, 20.0, 600, 1.0, 0.0);
        let mut nan = ok.clone();
        nan[17] = f64::NAN;
        let mut inf = ok.clone();
        inf[5] = f64::INFINITY;
        let mut bad_mask = vec![1.0; 600];
        bad_mask[9] = 0.5;
        let cases: Vec<(Input<'_>, Params, &str)> = vec![
            (
                input(20.0, &ok, &ok),
                Params::resonant(4.5, 0.4),
                "task_frequency_hz = 4.5",
            ),
            (
                input(20.0, &ok, &ok),
                Params::resonant(0.0, 0.4),
                "task_frequency_hz = 0",
            ),
            (
                input(20.0, &ok, &ok),
                Params::resonant(1.0, -1.0),
                "window_hz = -1",
            ),
            (
                input(20.0, &ok, &ok),
                Params::resonant(1.0, 5.0),
                "window_hz = 5",
            ),
            (
                input(20.0, &ok, &ok),
                Params::resonant(0.5, 1.4),
                "window_hz = 1.4",
            ),
            (
                input(20.0, &ok, &ok),
                Params::resonant(f64::NAN, 0.4),
                "task_frequency_hz = NaN",
            ),
            (input(0.0, &ok, &ok), P1, "series.sample_rate_hz = 0"),
            (input(-20.0, &ok, &ok), P1, "series.sample_rate_hz = -20"),
            (
                input(1e9, &ok, &ok),
                P1,
                "series.sample_rate_hz = 1000000000",
            ),
            (input(f64::NAN, &ok, &ok), P1, "series.sample_rate_hz = NaN"),
            (input(20.0, &[], &[]), P1, "series is empty"),
            (
                input(20.0, &nan, &ok),
                P1,
                "series.channels[fx].values[17] = NaN",
            ),
            (
                input(20.0, &ok, &inf),
                P1,
                "series.channels[fy].values[5] = inf",
            ),
            (
                input(20.0, &ok, &ok[..10]),
                P1,
                "series.channels[fy] = 10 samples",
            ),
            (
                Input {
                    lifted: Some(&bad_mask),
                    ..input(20.0, &ok, &ok)
                },
                P1,
                "series.channels[lifted].values[9] = 0.5",
            ),
            (
                Input {
                    green: Some(&bad_mask[..7]),
                    ..input(20.0, &ok, &ok)
                },
                P1,
                "series.channels[green] = 7 samples",
            ),
        ];
        for (x, p, needle) in cases {
            for m in METHODS {
                let e = score(&x, &p, m).unwrap_err();
                assert!(matches!(e, Error::InvalidArgument(_)), "{e:?}");
                assert!(
                    e.to_string().contains(needle),
                    "{e} does not contain {needle}"
                );
            }
        }
    }

    #[test]
    fn results_name_method_parameters_and_version() {
        let fx = noise(1, 600);
        for m in METHODS {
            let j = score(&input(20.0, &fx, &fx), &P1, m).unwrap().to_json();
            assert_eq!(j["method"], m.as_str());
            assert_eq!(j["parameters"]["method"], m.as_str());
            assert_eq!(j["parameters"]["window_hz"], 0.4);
            assert!(
                j["code_version"]
                    .as_str()
                    .unwrap()
                    .starts_with("dyad-assessment ")
            );
            assert!(j["excluded"].is_null());
        }
    }
}
