//! Property tests of the QADR invariants that the unit tests check by example (issue 8):
//! energies of a unit-energy spectrum sum to at most 1, a pure sinusoid's energy sits at its
//! own frequency whatever the rate and length, and percent loss is antisymmetric.

use dyad_assessment::dynamictasks::MAX_EXCLUDED_ROWS;
use dyad_assessment::spectrum::Spectrum;
use dyad_assessment::study::percent_loss;
use dyad_assessment::{Input, Method, Params, TASK_FREQUENCIES_HZ, score};
use proptest::prelude::*;

/// Rounding allowed on sums of energies that are 1 in exact arithmetic.
const ROUNDING: f64 = 1e-9;

/// A recording as the strategy draws it: sample rate, `fx`, `fy`, `lifted`, `green`.
type Recording = (f64, Vec<f64>, Vec<f64>, Option<Vec<f64>>, Option<Vec<f64>>);

/// Two force axes and optional masks of one length (masks as 0/1 values, mostly valid so
/// that most cases are scored rather than excluded).
fn recording() -> impl Strategy<Value = Recording> {
    // 2-20 s: long enough that the standard method's 1.25 s of valid time is usually there.
    (5.0f64..250.0, 2.0f64..20.0).prop_flat_map(|(fs, seconds)| {
        let n = ((fs * seconds).round() as usize).max(40);
        let axis = proptest::collection::vec(-1e3f64..1e3, n);
        let mask = |p_one: f64| {
            proptest::option::of(proptest::collection::vec(
                proptest::bool::weighted(p_one).prop_map(f64::from),
                n,
            ))
        };
        (Just(fs), axis.clone(), axis, mask(0.9), mask(0.1))
    })
}

proptest! {
    // Failing cases are printed with their inputs; none are persisted (an integration test
    // has no lib.rs beside it for proptest's source-relative files).
    #![proptest_config(ProptestConfig {
        cases: 96,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// Every energy of a scored trial lies in [0, 1], the spectrum has unit energy, and the
    /// energies in disjoint windows (energy@frequency at 0.5, 1, 1.5 and 2.5 Hz with w < 0.5)
    /// sum to at most 1, for both methods, with or without masks.
    #[test]
    fn energies_of_disjoint_windows_sum_to_at_most_one(
        (fs, fx, fy, lifted, green) in recording(),
        window in 0.05f64..0.49,
        f0 in 0.3f64..3.7,
    ) {
        let x = Input {
            sample_rate_hz: fs,
            fx: &fx,
            fy: &fy,
            lifted: lifted.as_deref(),
            green: green.as_deref(),
        };
        let w = window.min(2.0 * f0).min(2.0 * (4.0 - f0));
        for method in [Method::Standard, Method::DynamicTasks] {
            let s = score(&x, &Params::resonant(f0, w), method).unwrap();
            if s.is_excluded() {
                continue;
            }
            let total = s.spectrum.energy();
            prop_assert!((total - 1.0).abs() < ROUNDING, "{method}: spectrum energy {total}");
            let e = s.energy_at_resonance.unwrap();
            prop_assert!((0.0..=1.0 + ROUNDING).contains(&e), "{method}: energy@resonance {e}");
            let mut sum = 0.0;
            for (f, e) in s.energy_at_frequency {
                prop_assert!((0.0..=1.0 + ROUNDING).contains(&e), "{method}: energy@{f} Hz {e}");
                sum += e;
            }
            prop_assert!(sum <= 1.0 + ROUNDING, "{method}: energy@frequency sums to {sum}");
            for (c, e) in &s.average_amplitude {
                prop_assert!((0.0..=1.0 + ROUNDING).contains(e), "{method}: band at {c} Hz {e}");
            }
        }
    }

    /// A sinusoid exactly on an FFT bin `k * fs / n` inside the band has all its energy at
    /// its frequency, for any rate and length: `standard` puts energy 1 in a window of half a
    /// bin around it and reports it as the median frequency; `dynamictasks` puts energy 1 in
    /// the one 0.15 Hz bin whose range holds it. Amplitude, phase and offset are free, and the
    /// second axis either carries the same tone or nothing.
    #[test]
    fn a_pure_tone_on_a_bin_has_its_energy_at_its_frequency(
        fs in 5.0f64..1000.0,
        seconds in 1.5f64..60.0,
        bin_fraction in 0.0f64..1.0,
        amplitude in 0.01f64..100.0,
        phase in 0.0f64..std::f64::consts::TAU,
        offset in -50.0f64..50.0,
        second_axis_moves in any::<bool>(),
    ) {
        let n = (seconds * fs).round() as usize;
        let df = fs / n as f64;
        // Bins 1..=k_max lie in (0, 4 - df] and below Nyquist, so a half-bin window fits.
        let k_max = ((4.0 - df).min(fs / 2.0 - df) / df).floor() as usize;
        prop_assume!(k_max >= 1);
        let k = 1 + ((k_max - 1) as f64 * bin_fraction).round() as usize;
        let f = k as f64 * fs / n as f64;
        let tone = |a: f64, p: f64| -> Vec<f64> {
            (0..n)
                .map(|i| {
                    offset
                        + a * (std::f64::consts::TAU * k as f64 * i as f64 / n as f64 + p).sin()
                })
                .collect()
        };
        let fx = tone(amplitude, phase);
        let fy = if second_axis_moves { tone(0.5 * amplitude, phase + 1.0) } else { vec![offset; n] };
        let x = Input { sample_rate_hz: fs, fx: &fx, fy: &fy, lifted: None, green: None };

        let s = score(&x, &Params::resonant(f, df / 2.0), Method::Standard).unwrap();
        prop_assert!(!s.is_excluded(), "{:?}", s.excluded);
        let e = s.energy_at_resonance.unwrap();
        prop_assert!((e - 1.0).abs() < ROUNDING, "standard: energy at {f} Hz is {e}");
        let m = s.median_frequency_hz;
        prop_assert!((m - f).abs() < ROUNDING * f.max(1.0), "standard: median {m} Hz, tone {f} Hz");

        // dynamictasks scores a trial of more than 25 rows; its band is bins 1..24, from
        // 0.075 Hz (below, bin 0 holds the unremoved mean) to 3.6 Hz.
        if n > MAX_EXCLUDED_ROWS && f > 0.076 && f < 3.6 {
            let s = score(&x, &Params::resonant(f.max(0.2), 0.4), Method::DynamicTasks).unwrap();
            prop_assert!(!s.is_excluded(), "{:?}", s.excluded);
            let sp: &Spectrum = &s.spectrum;
            let (j, a) = sp
                .amplitude
                .iter()
                .enumerate()
                .fold((0, 0.0f64), |best, (j, a)| if *a > best.1 { (j, *a) } else { best });
            let e = a * a * sp.bin_width_hz;
            prop_assert!((e - 1.0).abs() < ROUNDING, "dynamictasks: peak bin energy {e}");
            let centre = sp.frequencies[j];
            prop_assert!(
                (centre - f).abs() <= sp.bin_width_hz / 2.0 + 1e-9,
                "dynamictasks: tone {f} Hz, energy in the bin centred at {centre} Hz"
            );
        }
    }

    /// Percent loss swaps sign when the arms swap: with `L = (E_np - E_p) / E_np * 100`, the
    /// swapped loss is `-L / (1 - L / 100)` (the same difference over the other energy), so
    /// it is 0 only when both are, and never of the same sign.
    #[test]
    fn percent_loss_is_antisymmetric(
        a in proptest::collection::vec(0.0f64..10.0, 24),
        b in proptest::collection::vec(0.0f64..10.0, 24),
        resonance in 0usize..4,
        window in 0.15f64..0.6,
    ) {
        let spectrum = |amplitude: &[f64]| -> Option<Spectrum> {
            let sp = Spectrum {
                method: Method::DynamicTasks,
                frequencies: (1..=24).map(|j| j as f64 * 0.15).collect(),
                amplitude: amplitude.to_vec(),
                bin_width_hz: 0.15,
            };
            let e = sp.energy();
            (e > 0.0).then(|| Spectrum {
                amplitude: sp.amplitude.iter().map(|v| v / e.sqrt()).collect(),
                ..sp
            })
        };
        let (Some(sa), Some(sb)) = (spectrum(&a), spectrum(&b)) else {
            return Ok(());
        };
        let p = Params::resonant(TASK_FREQUENCIES_HZ[resonance], window);
        let (Ok(ab), Ok(ba)) = (
            percent_loss(std::slice::from_ref(&sa), std::slice::from_ref(&sb), &p),
            percent_loss(std::slice::from_ref(&sb), std::slice::from_ref(&sa), &p),
        ) else {
            // One arm has no energy at resonance: percent loss is undefined (an error, never
            // a number), which the unit tests check.
            return Ok(());
        };
        prop_assert_eq!(ab.energy_at_resonance_paretic, ba.energy_at_resonance_nonparetic);
        prop_assert_eq!(ab.energy_at_resonance_nonparetic, ba.energy_at_resonance_paretic);
        let (l, l_swapped) = (ab.percent_loss, ba.percent_loss);
        let want = -l / (1.0 - l / 100.0);
        prop_assert!(
            (l_swapped - want).abs() <= 1e-9 * (1.0 + want.abs()),
            "loss {l} %, swapped {l_swapped} %, expected {want} %"
        );
        prop_assert!(l * l_swapped <= 0.0, "loss {l} % and swapped {l_swapped} % share a sign");
        let same = percent_loss(std::slice::from_ref(&sa), std::slice::from_ref(&sa), &p).unwrap();
        prop_assert_eq!(same.percent_loss, 0.0);
    }
}
