//! Unit-energy amplitude spectra of the `standard` method (SPEC §3) as a report combines them:
//! aggregate spectra per condition, percent loss in function and the inclusion check.
//!
//! The rules are those of the assessment service's study metrics (`dyad_assessment::study`),
//! restated here because the gateway links no service: spectra of one grid combine by energy
//! (`A = sqrt(sum A_i^2)`, renormalized so `sum A^2 df = 1`), so every trial counts equally;
//! a window around `c` of width `w` holds the bins with `|f - c| <= w/2 + 1e-9`.

use serde::Serialize;

/// Tolerance of the window rule (SPEC §3), so a bin exactly on the window's edge counts.
const WINDOW_EPS_HZ: f64 = 1e-9;

/// The inclusion check searches for the nonparetic peak within this many window widths
/// around resonance (wide enough to see a peak "visibly offset" from it, thesis Fig. B.1).
pub const INCLUSION_SEARCH_WIDTH_FACTOR: f64 = 2.0;
/// A peak's `A^2` must be at least this many times the spectrum's mean `A^2`, so a flat
/// spectrum has no peak (the assessment service's default criteria).
pub const INCLUSION_MIN_PEAK_RATIO: f64 = 2.0;

/// A unit-energy amplitude spectrum: `A_k` at `f_k`, bins `df` wide. In a report's JSON the
/// frequencies and amplitudes are written to [`SPECTRUM_DIGITS`] significant digits (a plot's
/// precision; the scores beside them keep every digit): they were most of a report's bytes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Spectrum {
    #[serde(serialize_with = "significant")]
    pub frequencies: Vec<f64>,
    #[serde(serialize_with = "significant")]
    pub amplitude: Vec<f64>,
    pub bin_width_hz: f64,
}

/// Significant digits of a report's spectrum values.
pub const SPECTRUM_DIGITS: usize = 6;

/// `x` rounded to [`SPECTRUM_DIGITS`] significant digits (non-finite values unchanged).
pub fn round_significant(x: f64) -> f64 {
    if !x.is_finite() || x == 0.0 {
        return x;
    }
    format!("{:.*e}", SPECTRUM_DIGITS - 1, x)
        .parse()
        .unwrap_or(x)
}

fn significant<S: serde::Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(v.iter().map(|&x| round_significant(x)))
}

impl Spectrum {
    /// Whether `f` lies in the window of width `w` around `c`.
    pub fn in_window(f: f64, c: f64, w: f64) -> bool {
        (f - c).abs() <= w / 2.0 + WINDOW_EPS_HZ
    }

    /// `sum A_k^2 df` over the bins in the window of width `w` around `c`.
    pub fn energy_within(&self, c: f64, w: f64) -> f64 {
        self.frequencies
            .iter()
            .zip(&self.amplitude)
            .filter(|(f, _)| Self::in_window(**f, c, w))
            .map(|(_, a)| a * a * self.bin_width_hz)
            .sum()
    }

    /// Whether two spectra share one grid (the same bins), so they may be combined.
    pub fn same_grid(&self, other: &Spectrum) -> bool {
        self.frequencies.len() == other.frequencies.len()
            && self.amplitude.len() == self.frequencies.len()
            && other.amplitude.len() == other.frequencies.len()
            && (self.bin_width_hz - other.bin_width_hz).abs() <= 1e-12
            && self
                .frequencies
                .iter()
                .zip(&other.frequencies)
                .all(|(a, b)| (a - b).abs() <= 1e-9)
    }

    /// The highest-amplitude bin in the window of width `w` around `c`, as `(f, A)`.
    pub fn peak_within(&self, c: f64, w: f64) -> Option<(f64, f64)> {
        self.frequencies
            .iter()
            .zip(&self.amplitude)
            .filter(|(f, _)| Self::in_window(**f, c, w))
            .fold(None, |best: Option<(f64, f64)>, (f, a)| match best {
                Some((_, b)) if b >= *a => best,
                _ => Some((*f, *a)),
            })
    }
}

/// The energy-weighted combination of spectra of one grid, renormalized to unit energy.
/// `None` when `spectra` is empty, the grids differ, or the combination has no energy.
pub fn combine(spectra: &[&Spectrum]) -> Option<Spectrum> {
    let first = spectra.first()?;
    if !spectra.iter().all(|s| s.same_grid(first)) || first.bin_width_hz <= 0.0 {
        return None;
    }
    let mut energy = vec![0.0; first.amplitude.len()];
    for s in spectra {
        for (e, a) in energy.iter_mut().zip(&s.amplitude) {
            *e += a * a;
        }
    }
    let total: f64 = energy.iter().sum::<f64>() * first.bin_width_hz;
    if !(total.is_finite() && total > 0.0) {
        return None;
    }
    Some(Spectrum {
        frequencies: first.frequencies.clone(),
        amplitude: energy.iter().map(|e| (e / total).sqrt()).collect(),
        bin_width_hz: first.bin_width_hz,
    })
}

/// The lab's weighting for an arm across loading levels (thesis §3.3.2): each level's trials
/// combined first, then the levels added and renormalized, so each level counts equally.
pub fn combine_levels(levels: &[Vec<&Spectrum>]) -> Option<Spectrum> {
    let per_level: Vec<Spectrum> = levels
        .iter()
        .filter(|l| !l.is_empty())
        .map(|l| combine(l))
        .collect::<Option<_>>()?;
    combine(&per_level.iter().collect::<Vec<_>>())
}

/// Percent loss in function at resonance `f0` with window `w` (thesis §3.3.2):
/// `(E@R_np - E@R_p) / E@R_np * 100` on the combined spectra.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PercentLoss {
    pub energy_at_resonance_paretic: f64,
    pub energy_at_resonance_nonparetic: f64,
    /// `None` when the nonparetic arm has no energy at resonance (the loss is undefined).
    pub percent_loss: Option<f64>,
}

pub fn percent_loss(paretic: &Spectrum, nonparetic: &Spectrum, f0: f64, w: f64) -> PercentLoss {
    let e_p = paretic.energy_within(f0, w);
    let e_np = nonparetic.energy_within(f0, w);
    PercentLoss {
        energy_at_resonance_paretic: e_p,
        energy_at_resonance_nonparetic: e_np,
        percent_loss: (e_np > 0.0).then(|| (e_np - e_p) / e_np * 100.0),
    }
}

/// The nonparetic-peak inclusion check (thesis appendix B.1) on the combined reference-arm
/// spectrum, by the assessment service's rule: the highest bin within
/// `INCLUSION_SEARCH_WIDTH_FACTOR * w` around `f0` must have at least
/// `INCLUSION_MIN_PEAK_RATIO` times the mean `A^2` ("no peak" otherwise, checked first) and
/// lie inside the resonance window ("shifted" otherwise). A screening aid shown beside the
/// spectra, not an automatic exclusion.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Inclusion {
    pub included: bool,
    pub peak_frequency_hz: Option<f64>,
    pub peak_ratio: Option<f64>,
    pub reason: Option<String>,
}

pub fn inclusion(reference: &Spectrum, f0: f64, w: f64) -> Inclusion {
    let Some((f_peak, a_peak)) = reference.peak_within(f0, INCLUSION_SEARCH_WIDTH_FACTOR * w)
    else {
        return Inclusion {
            included: false,
            peak_frequency_hz: None,
            peak_ratio: None,
            reason: Some(format!("no spectrum bin lies near {f0} Hz")),
        };
    };
    let n = reference.amplitude.len().max(1) as f64;
    let mean_sq = reference.amplitude.iter().map(|a| a * a).sum::<f64>() / n;
    let ratio = if mean_sq > 0.0 {
        a_peak * a_peak / mean_sq
    } else {
        0.0
    };
    let reason = if ratio < INCLUSION_MIN_PEAK_RATIO {
        Some(format!(
            "no peak at resonance: the highest bin near {f0} Hz holds {ratio:.2} times the mean \
             energy density (needs {INCLUSION_MIN_PEAK_RATIO})"
        ))
    } else if !Spectrum::in_window(f_peak, f0, w) {
        Some(format!(
            "peak shifted: at {f_peak:.3} Hz, outside {f0} +- {} Hz",
            w / 2.0
        ))
    } else {
        None
    };
    Inclusion {
        included: reason.is_none(),
        peak_frequency_hz: Some(f_peak),
        peak_ratio: Some(ratio),
        reason,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spectra_are_written_to_six_significant_digits() {
        assert_eq!(round_significant(1.0 / 30.0), 0.0333333);
        assert_eq!(round_significant(61.0 / 30.0), 2.03333);
        assert_eq!(round_significant(-0.000123456789), -0.000123457);
        assert_eq!(round_significant(0.0), 0.0);
        assert!(round_significant(f64::NAN).is_nan());
        let s = Spectrum {
            frequencies: vec![1.0 / 30.0, 0.5],
            amplitude: vec![0.123456789, 1e-12],
            bin_width_hz: 1.0 / 30.0,
        };
        assert_eq!(
            serde_json::to_string(&s).unwrap(),
            r#"{"frequencies":[0.0333333,0.5],"amplitude":[0.123457,1e-12],"bin_width_hz":0.03333333333333333}"#
        );
    }

    /// A spectrum on the 30 s grid (df = 1/30 Hz, 0 < f <= 4) with energy only in `bins`,
    /// given as (bin index from 1, A^2 weight), normalized.
    pub(crate) fn bins(weights: &[(usize, f64)]) -> Spectrum {
        let df = 1.0 / 30.0;
        let n = 120;
        let mut e = vec![0.0; n];
        for &(k, w) in weights {
            e[k - 1] = w;
        }
        let total: f64 = e.iter().sum::<f64>() * df;
        Spectrum {
            frequencies: (1..=n).map(|k| k as f64 * df).collect(),
            amplitude: e.iter().map(|x| (x / total).sqrt()).collect(),
            bin_width_hz: df,
        }
    }

    #[test]
    fn combining_adds_energy_and_renormalizes() {
        // Bin 30 is 1 Hz, bin 45 is 1.5 Hz. Each input has unit energy.
        let a = bins(&[(30, 1.0)]);
        let b = bins(&[(45, 1.0)]);
        let c = combine(&[&a, &b]).unwrap();
        let df = 1.0 / 30.0;
        // Half the energy in each bin: A^2 df = 0.5.
        assert!((c.amplitude[29].powi(2) * df - 0.5).abs() < 1e-12);
        assert!((c.amplitude[44].powi(2) * df - 0.5).abs() < 1e-12);
        assert!((c.energy_within(1.0, 0.4) - 0.5).abs() < 1e-12);
        assert!(combine(&[]).is_none());
        let mut other = a.clone();
        other.bin_width_hz = 0.05;
        assert!(combine(&[&a, &other]).is_none());
    }

    #[test]
    fn levels_count_equally_whatever_their_trial_counts() {
        // Level 1: three trials all at 1 Hz; level 2: one trial at 1.5 Hz. By level, each
        // holds half the energy; by trial it would be 3/4 and 1/4.
        let one = bins(&[(30, 1.0)]);
        let other = bins(&[(45, 1.0)]);
        let c = combine_levels(&[vec![&one, &one, &one], vec![&other]]).unwrap();
        assert!((c.energy_within(1.0, 0.2) - 0.5).abs() < 1e-12);
        assert!((c.energy_within(1.5, 0.2) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn percent_loss_against_a_hand_computation() {
        // Nonparetic: 80 % of the energy at 1.5 Hz. Paretic: 20 % there.
        let np = bins(&[(45, 4.0), (15, 1.0)]);
        let p = bins(&[(45, 1.0), (15, 4.0)]);
        let l = percent_loss(&p, &np, 1.5, 0.6);
        assert!((l.energy_at_resonance_nonparetic - 0.8).abs() < 1e-12);
        assert!((l.energy_at_resonance_paretic - 0.2).abs() < 1e-12);
        // (0.8 - 0.2) / 0.8 * 100 = 75.
        assert!((l.percent_loss.unwrap() - 75.0).abs() < 1e-9);
        let flat = bins(&[(15, 1.0)]);
        assert_eq!(percent_loss(&p, &flat, 2.5, 0.6).percent_loss, None);
    }

    #[test]
    fn the_window_edge_counts() {
        // 1.2 Hz is bin 36, exactly on the edge of 1 Hz +- 0.2.
        let s = bins(&[(36, 1.0)]);
        assert!((s.energy_within(1.0, 0.4) - 1.0).abs() < 1e-12);
        assert_eq!(s.energy_within(1.0, 0.39), 0.0);
    }

    #[test]
    fn inclusion_reads_appendix_b1() {
        let ok = inclusion(&bins(&[(75, 1.0), (30, 0.5)]), 2.5, 0.6);
        assert!(ok.included, "{ok:?}");
        assert!((ok.peak_frequency_hz.unwrap() - 2.5).abs() < 1e-12);
        // A peak at 2.0 Hz is within the search region (2.5 +- 0.6) but outside the window.
        let shifted = inclusion(&bins(&[(60, 1.0)]), 2.5, 0.6);
        assert!(!shifted.included);
        assert!(shifted.reason.unwrap().contains("shifted"));
        // Energy spread evenly: every bin holds the mean, ratio 1.
        let flat: Vec<(usize, f64)> = (1..=120).map(|k| (k, 1.0)).collect();
        let f = inclusion(&bins(&flat), 1.0, 0.6);
        assert!(!f.included);
        assert!((f.peak_ratio.unwrap() - 1.0).abs() < 1e-9);
        assert!(f.reason.unwrap().contains("no peak"));
    }

    /// Independent values from numpy (scripts/reference/report_numpy.py, which wrote the
    /// fixture): per-level combination, energy at resonance, percent loss, inclusion peak.
    fn refs(l: &[Vec<Spectrum>]) -> Vec<Vec<&Spectrum>> {
        l.iter().map(|s| s.iter().collect()).collect()
    }

    #[test]
    fn combination_percent_loss_and_inclusion_match_numpy() {
        let fx: serde_json::Value =
            serde_json::from_str(include_str!("fixtures/spectra_numpy.json")).unwrap();
        let floats = |v: &serde_json::Value| -> Vec<f64> {
            v.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        };
        let df = fx["bin_width_hz"].as_f64().unwrap();
        let w = fx["window_hz"].as_f64().unwrap();
        let freqs = floats(&fx["frequencies"]);
        let spectrum = |v: &serde_json::Value| Spectrum {
            frequencies: freqs.clone(),
            amplitude: floats(v),
            bin_width_hz: df,
        };
        let levels = |v: &serde_json::Value| -> Vec<Vec<Spectrum>> {
            v.as_array()
                .unwrap()
                .iter()
                .map(|l| l.as_array().unwrap().iter().map(spectrum).collect())
                .collect()
        };
        let close = |a: f64, b: f64, what: &str| {
            assert!(
                (a - b).abs() <= 1e-9 * b.abs().max(1.0),
                "{what}: {a} vs numpy {b}"
            );
        };
        let cases = fx["cases"].as_array().unwrap();
        assert_eq!(cases.len(), 4);
        for c in cases {
            let f0 = c["resonance_hz"].as_f64().unwrap();
            let (p, n) = (
                levels(&c["paretic_levels"]),
                levels(&c["nonparetic_levels"]),
            );

            let cp = combine_levels(&refs(&p)).unwrap();
            let cn = combine_levels(&refs(&n)).unwrap();
            for (got, want) in [
                (&cp, &c["combined_paretic"]),
                (&cn, &c["combined_nonparetic"]),
            ] {
                for (a, b) in got.amplitude.iter().zip(floats(want)) {
                    close(*a, b, &format!("combined amplitude at {f0} Hz"));
                }
            }
            let loss = percent_loss(&cp, &cn, f0, w);
            close(
                loss.energy_at_resonance_paretic,
                c["energy_at_resonance_paretic"].as_f64().unwrap(),
                "E@R paretic",
            );
            close(
                loss.energy_at_resonance_nonparetic,
                c["energy_at_resonance_nonparetic"].as_f64().unwrap(),
                "E@R nonparetic",
            );
            close(
                loss.percent_loss.unwrap(),
                c["percent_loss"].as_f64().unwrap(),
                "percent loss",
            );
            let inc = inclusion(&cn, f0, w);
            close(
                inc.peak_frequency_hz.unwrap(),
                c["inclusion_peak_hz"].as_f64().unwrap(),
                "peak",
            );
            close(
                inc.peak_ratio.unwrap(),
                c["inclusion_peak_ratio"].as_f64().unwrap(),
                "peak ratio",
            );
            assert!(inc.included, "{inc:?}");
        }
    }
}
