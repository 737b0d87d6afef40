use super::*;
use crate::{Input, score};

/// splitmix64 uniform in [-1, 1), so the tests need no crate.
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

fn cfg(fs: f64, window: usize, hop: usize, f0: f64) -> StreamConfig {
    StreamConfig {
        sample_rate_hz: fs,
        window_samples: window,
        hop_samples: hop,
        params: Params::resonant(f0, 0.6),
    }
}

/// Every update equals the batch method on the same window (1e-9 absolute on energies in
/// [0, 1], 1e-9 on the median in Hz), excluded windows with the same reason.
fn assert_matches_batch(c: StreamConfig, fx: &[f64], fy: &[f64], valid: &[bool]) -> usize {
    let mut e = Estimator::new(c).unwrap();
    let lifted: Vec<f64> = valid.iter().map(|v| f64::from(u8::from(*v))).collect();
    let mut checked = 0;
    for i in 0..fx.len() {
        let Some(u) = e.push(fx[i], fy[i], valid[i]) else {
            continue;
        };
        let (a, b) = (u.first_sample as usize, u.last_sample as usize + 1);
        assert_eq!(b - a, c.window_samples);
        let s = score(
            &Input {
                sample_rate_hz: c.sample_rate_hz,
                fx: &fx[a..b],
                fy: &fy[a..b],
                lifted: Some(&lifted[a..b]),
                green: None,
            },
            &c.params,
            Method::Standard,
        )
        .unwrap();
        assert_eq!(u.valid_samples, s.valid_samples, "window {a}..{b}");
        assert_eq!(u.excluded, s.excluded, "window {a}..{b}");
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-9;
        assert!(
            close(
                u.energy_at_resonance.unwrap(),
                s.energy_at_resonance.unwrap()
            ),
            "window {a}..{b}: {:?} vs {:?}",
            u.energy_at_resonance,
            s.energy_at_resonance
        );
        for (p, q) in u.energy_at_frequency.iter().zip(&s.energy_at_frequency) {
            assert_eq!(p.0, q.0);
            assert!(
                close(p.1, q.1),
                "window {a}..{b} at {} Hz: {} vs {}",
                p.0,
                p.1,
                q.1
            );
        }
        assert!(
            close(u.median_frequency_hz, s.median_frequency_hz),
            "window {a}..{b}: {} vs {}",
            u.median_frequency_hz,
            s.median_frequency_hz
        );
        checked += 1;
    }
    checked
}

fn tones(fs: f64, n: usize, parts: &[(f64, f64, f64)], offset: f64, seed: u64) -> Vec<f64> {
    let z = noise(seed, n);
    (0..n)
        .map(|i| {
            let t = i as f64 / fs;
            offset
                + 0.3 * z[i]
                + parts
                    .iter()
                    .map(|(a, f, p)| a * (std::f64::consts::TAU * f * t + p).sin())
                    .sum::<f64>()
        })
        .collect()
}

#[test]
fn every_window_matches_the_batch_method_unmasked() {
    let (fs, n) = (20.0, 1200);
    let fx = tones(fs, n, &[(2.0, 1.5, 0.2), (0.7, 0.9, 1.0)], 3.0, 1);
    let fy = tones(fs, n, &[(1.0, 1.4, 0.0), (0.5, 2.6, 0.3)], -8.0, 2);
    let valid = vec![true; n];
    for (window, hop) in [(100, 1), (100, 7), (160, 20), (37, 3), (300, 300)] {
        let checked = assert_matches_batch(cfg(fs, window, hop, 1.5), &fx, &fy, &valid);
        assert_eq!(checked, (n - window) / hop + 1);
    }
}

#[test]
fn every_window_matches_the_batch_method_with_masked_stretches() {
    let (fs, n) = (20.0, 2000);
    let fx = tones(fs, n, &[(2.0, 2.5, 0.2), (0.7, 1.1, 1.0)], 12.0, 3);
    let fy = tones(fs, n, &[(1.0, 2.3, 0.0)], -4.0, 4);
    // Runs of valid and masked samples, some longer than the window (so some windows have
    // under 1.25 s valid and are excluded), from a seeded draw.
    let r = noise(5, n);
    let mut valid = Vec::with_capacity(n);
    let mut state = true;
    for (i, u) in r.iter().enumerate() {
        if i % 10 == 0 && *u > 0.4 {
            state = !state;
        }
        valid.push(state);
    }
    valid[600..800].fill(false);
    let checked = assert_matches_batch(cfg(fs, 100, 1, 2.5), &fx, &fy, &valid);
    assert_eq!(checked, n - 100 + 1);
}

#[test]
fn long_streams_do_not_drift() {
    // 200 windows' worth of a 1 kHz stream with a large offset and a loud start that
    // quietens: the running sums are renewed every window, so late windows still match.
    let (fs, n) = (1000.0, 200_000);
    let mut fx = tones(fs, n, &[(2.0, 1.0, 0.2), (1.0, 3.0, 0.1)], 500.0, 6);
    let fy = tones(fs, n, &[(1.0, 1.0, 0.4)], -50.0, 7);
    for v in fx.iter_mut().take(20_000) {
        *v *= 1e4;
    }
    let valid = vec![true; n];
    let mut e = Estimator::new(cfg(fs, 2000, 50, 1.0)).unwrap();
    let mut last = None;
    for i in 0..n {
        if let Some(u) = e.push(fx[i], fy[i], valid[i]) {
            last = Some(u);
        }
    }
    let u = last.unwrap();
    let (a, b) = (u.first_sample as usize, u.last_sample as usize + 1);
    assert_eq!(b, n);
    let s = score(
        &Input {
            sample_rate_hz: fs,
            fx: &fx[a..b],
            fy: &fy[a..b],
            lifted: None,
            green: None,
        },
        &cfg(fs, 2000, 50, 1.0).params,
        Method::Standard,
    )
    .unwrap();
    assert!((u.energy_at_resonance.unwrap() - s.energy_at_resonance.unwrap()).abs() < 1e-9);
    assert!((u.median_frequency_hz - s.median_frequency_hz).abs() < 1e-9);
    // And the whole stream, window by window, at a coarser hop.
    let checked = assert_matches_batch(cfg(fs, 2000, 997, 1.0), &fx, &fy, &valid);
    assert_eq!(checked, (n - 2000) / 997 + 1);
}

#[test]
fn a_pure_tone_on_a_bin_has_all_its_energy_at_resonance() {
    let (fs, n) = (20.0, 400);
    let fx: Vec<f64> = (0..n)
        .map(|i| (std::f64::consts::TAU * 1.5 * i as f64 / fs).sin())
        .collect();
    let fy = vec![0.0; n];
    let mut e = Estimator::new(cfg(fs, 120, 10, 1.5)).unwrap();
    let mut seen = 0;
    for i in 0..n {
        if let Some(u) = e.push(fx[i], fy[i], true) {
            let e = u.energy_at_resonance.unwrap();
            assert!((e - 1.0).abs() < 1e-12, "{e}");
            assert!((u.median_frequency_hz - 1.5).abs() < 1e-9);
            assert!(u.excluded.is_none());
            seen += 1;
        }
    }
    assert_eq!(seen, 29);
}

#[test]
fn constant_force_windows_are_excluded_like_the_batch() {
    let (fs, n) = (20.0, 300);
    let mut fx = vec![2.5; n];
    let fy = vec![-1.0; n];
    // Motion only in the first 60 samples: later windows are constant.
    for (i, v) in fx.iter_mut().enumerate().take(60) {
        *v += (i as f64 * 0.7).sin();
    }
    let valid = vec![true; n];
    assert_matches_batch(cfg(fs, 30, 1, 1.0), &fx, &fy, &valid);
    let mut e = Estimator::new(cfg(fs, 30, 1, 1.0)).unwrap();
    let last = (0..n)
        .filter_map(|i| e.push(fx[i], fy[i], true))
        .last()
        .unwrap();
    assert!(last.excluded.unwrap().starts_with("no motion energy"));
}

#[test]
fn bad_configurations_name_the_field() {
    let cases = [
        (cfg(20.0, 7, 1, 2.5), "window_samples = 7", "one period"),
        (cfg(20.0, 30, 1, 0.5), "window_samples = 30", "one period"),
        (cfg(20.0, 24, 1, 2.5), "window_samples = 24", "1.25 s"),
        (cfg(20.0, 0, 1, 1.0), "window_samples = 0", "[1,"),
        (cfg(20.0, 100, 0, 1.0), "hop_samples = 0", "[1,"),
        (cfg(20.0, 100, 101, 1.0), "hop_samples = 101", "[1,"),
        (cfg(0.0, 100, 1, 1.0), "sample_rate_hz = 0", "> 0"),
        (cfg(f64::NAN, 100, 1, 1.0), "sample_rate_hz = NaN", "finite"),
        (cfg(20.0, 100, 1, 4.5), "task_frequency_hz = 4.5", "(0, 4]"),
        (
            cfg(20.0, MAX_WINDOW_SAMPLES + 1, 1, 1.0),
            "window_samples = 1048577",
            "[1,",
        ),
    ];
    for (c, field, why) in cases {
        let e = Estimator::new(c).unwrap_err();
        assert!(matches!(e, Error::InvalidArgument(_)), "{e:?}");
        let m = e.to_string();
        assert!(m.contains(field) && m.contains(why), "{m}");
    }
    // Exactly one period is enough (2.5 Hz at 20 Hz: 8 samples is 0.4 s, but 1.25 s is the
    // floor; 0.5 Hz: 40 samples is 2 s, one period).
    assert!(Estimator::new(cfg(20.0, 40, 1, 0.5)).is_ok());
    assert!(Estimator::new(cfg(20.0, 25, 1, 2.5)).is_ok());
}

#[test]
fn a_bad_chunk_is_refused_whole() {
    let mut s = Session::new(cfg(20.0, 40, 1, 1.0)).unwrap();
    let good = noise(9, 50);
    let mut out = Vec::new();
    s.feed(
        &Chunk {
            fx: &good,
            fy: &good,
            lifted: &[],
            green: &[],
        },
        &mut out,
    )
    .unwrap();
    assert_eq!(out.len(), 11);
    let mut bad = good.clone();
    bad[7] = f64::NAN;
    let before = s.estimator().samples();
    let e = s
        .feed(
            &Chunk {
                fx: &good,
                fy: &bad,
                lifted: &[],
                green: &[],
            },
            &mut out,
        )
        .unwrap_err();
    assert!(e.to_string().contains("samples.fy[7] = NaN"), "{e}");
    assert!(e.to_string().contains("sample 57 of the stream"), "{e}");
    assert_eq!(s.estimator().samples(), before);
    let mask = vec![0.5; 50];
    let e = s
        .feed(
            &Chunk {
                fx: &good,
                fy: &good,
                lifted: &mask,
                green: &[],
            },
            &mut out,
        )
        .unwrap_err();
    assert!(e.to_string().contains("samples.lifted[0] = 0.5"), "{e}");
    let e = s
        .feed(
            &Chunk {
                fx: &good,
                fy: &good[..3],
                lifted: &[],
                green: &[],
            },
            &mut out,
        )
        .unwrap_err();
    assert!(e.to_string().contains("samples.fy = 3 samples"), "{e}");
    assert_eq!(s.estimator().samples(), before);
}
