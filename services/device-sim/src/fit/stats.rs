//! The same summaries of recorded and simulated trials, and how far apart they are: group
//! medians and interquartile ranges of energy@resonance, mean normalized spectra and their
//! peaks, and the able-bodied haptic and still-ball ratios.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::fit::data::{AbleCondition, LabData, SPECTRUM_BINS, STROKE_RESONANCES_HZ, Subject};
use crate::fit::simulate::CHAPTER3_RESONANCES_HZ;

/// Key of one person's condition: (subject, arm 0 paretic / 1 nonparetic, loading index,
/// resonance index).
pub type CellKey = (String, usize, usize, usize);

/// Trials reduced to what the comparison needs (recorded or simulated alike).
#[derive(Debug, Clone, Default)]
pub struct Observed {
    pub subjects: Vec<Subject>,
    /// Energy@resonance of every scored trial per person and condition.
    pub energies: BTreeMap<CellKey, Vec<f64>>,
    /// The aggregate normalized spectrum per person and condition (bins 0.15-3.6 Hz).
    pub spectra: BTreeMap<CellKey, [f64; SPECTRUM_BINS]>,
    /// Able-bodied energy at the trial's resonance per condition and resonance index.
    pub able: BTreeMap<(AbleCondition, usize), Vec<f64>>,
    /// Simulated only, with the design's trends: chapter 2's open-loop peak per able-bodied
    /// person, Hz, and chapter 3's percent loss per stroke survivor and resonance index of
    /// [`CHAPTER3_RESONANCES_HZ`] (haptics on).
    pub open_loop_peaks_hz: Vec<f64>,
    pub percent_loss: BTreeMap<(String, usize), f64>,
}

impl Observed {
    /// The recorded data's summaries.
    pub fn from_lab(d: &LabData) -> Observed {
        let mut o = Observed {
            subjects: d.subjects(),
            ..Default::default()
        };
        for t in &d.stroke {
            o.energies
                .entry((t.subject.clone(), t.arm, t.loading, t.resonance))
                .or_default()
                .push(t.energy);
        }
        for s in &d.spectra {
            o.spectra.insert(
                (s.subject.clone(), s.arm, s.loading, s.resonance),
                s.amplitude,
            );
        }
        for a in &d.able {
            o.able
                .entry((a.condition, a.resonance))
                .or_default()
                .push(a.energy);
        }
        o
    }

    fn mild_of(&self, code: &str) -> Option<bool> {
        self.subjects
            .iter()
            .find(|s| s.code == code)
            .map(Subject::mild)
    }

    /// Energies of a group: severity (mild?), arm, resonance, and the loading (`None`: both),
    /// of the subjects `who` accepts.
    pub fn group_energies(
        &self,
        mild: bool,
        arm: usize,
        loading: Option<usize>,
        resonance: usize,
        who: &dyn Fn(&str) -> bool,
    ) -> Vec<f64> {
        self.energies
            .iter()
            .filter(|((s, a, l, r), _)| {
                *a == arm
                    && *r == resonance
                    && loading.is_none_or(|x| x == *l)
                    && who(s)
                    && self.mild_of(s) == Some(mild)
            })
            .flat_map(|(_, v)| v.iter().copied())
            .collect()
    }

    /// Mean of a group's per-person spectra (both loadings), renormalized to unit energy.
    pub fn group_spectrum(
        &self,
        mild: bool,
        arm: usize,
        resonance: usize,
    ) -> Option<[f64; SPECTRUM_BINS]> {
        let rows: Vec<&[f64; SPECTRUM_BINS]> = self
            .spectra
            .iter()
            .filter(|((s, a, _, r), _)| {
                *a == arm && *r == resonance && self.mild_of(s) == Some(mild)
            })
            .map(|(_, v)| v)
            .collect();
        if rows.is_empty() {
            return None;
        }
        let mut m = [0.0; SPECTRUM_BINS];
        for row in &rows {
            for (x, y) in m.iter_mut().zip(row.iter()) {
                *x += y / rows.len() as f64;
            }
        }
        Some(m)
    }

    /// Mean energy of an able-bodied condition at a resonance (NaN when absent).
    pub fn able_mean(&self, c: AbleCondition, resonance: usize) -> f64 {
        self.able.get(&(c, resonance)).map_or(f64::NAN, |v| mean(v))
    }
}

pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.iter().sum::<f64>() / v.len() as f64
}

/// Quantile by linear interpolation between order statistics (numpy's default), NaN when empty.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let h = (s.len() - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = h.ceil() as usize;
    s[lo] + (h - lo as f64) * (s[hi] - s[lo])
}

/// Bin centre of spectrum bin `j` (0-based over 0.15-3.6 Hz), Hz.
pub fn bin_hz(j: usize) -> f64 {
    0.15 * (j + 1) as f64
}

/// The peak bin of a spectrum within +-0.6 Hz of the resonance (the bowl's own band: a
/// reaching rhythm elsewhere does not count as the peak).
pub fn peak_bin(a: &[f64; SPECTRUM_BINS], resonance_hz: f64) -> usize {
    let mut best = 0;
    let mut best_a = f64::NEG_INFINITY;
    for (j, v) in a.iter().enumerate() {
        if (bin_hz(j) - resonance_hz).abs() <= 0.6 + 1e-9 && *v > best_a {
            best = j;
            best_a = *v;
        }
    }
    best
}

/// Amplitude-weighted mean frequency within +-0.45 Hz of the resonance: a smooth stand-in
/// for the peak's position that the optimizer can follow.
pub fn centroid_hz(a: &[f64; SPECTRUM_BINS], resonance_hz: f64) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (j, v) in a.iter().enumerate() {
        let f = bin_hz(j);
        if (f - resonance_hz).abs() <= 0.45 + 1e-9 {
            let w = v * v;
            num += w * f;
            den += w;
        }
    }
    if den > 0.0 { num / den } else { resonance_hz }
}

/// Mean absolute difference per bin over the real spectrum's mean bin.
pub fn spectrum_error(sim: &[f64; SPECTRUM_BINS], real: &[f64; SPECTRUM_BINS]) -> f64 {
    let diff: f64 = sim
        .iter()
        .zip(real)
        .map(|(a, b)| (a - b).abs())
        .sum::<f64>();
    let level: f64 = real.iter().sum::<f64>();
    if level > 0.0 { diff / level } else { f64::NAN }
}

/// Where a group's spectrum error lies: bins more than a bin below the resonance f0, within
/// a bin of it, within a bin of its third harmonic 3 f0, and the other bins above. Each is
/// the sum of (sim - real) over its bins over the real spectrum's level: with `absolute`
/// the absolute differences (the four add up to [`spectrum_error`]), else the signed ones
/// (positive: the simulated spectrum has more there).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ErrorBands {
    pub below: f64,
    pub peak: f64,
    pub harmonic: f64,
    pub above: f64,
}

impl ErrorBands {
    /// The four in the order below, peak, harmonic, above.
    pub fn as_array(&self) -> [f64; 4] {
        [self.below, self.peak, self.harmonic, self.above]
    }
}

/// [`ErrorBands`] of `sim` against `real` at resonance `resonance_hz`.
pub fn spectrum_error_bands(
    sim: &[f64; SPECTRUM_BINS],
    real: &[f64; SPECTRUM_BINS],
    resonance_hz: f64,
    absolute: bool,
) -> ErrorBands {
    let level: f64 = real.iter().sum::<f64>();
    let mut b = ErrorBands::default();
    if level <= 0.0 {
        return ErrorBands {
            below: f64::NAN,
            peak: f64::NAN,
            harmonic: f64::NAN,
            above: f64::NAN,
        };
    }
    let one_bin = 0.15 + 1e-9;
    for (j, (s, r)) in sim.iter().zip(real).enumerate() {
        let f = bin_hz(j);
        let d = if absolute { (s - r).abs() } else { s - r } / level;
        let slot = if (f - resonance_hz).abs() <= one_bin {
            &mut b.peak
        } else if f < resonance_hz {
            &mut b.below
        } else if (f - 3.0 * resonance_hz).abs() <= one_bin {
            &mut b.harmonic
        } else {
            &mut b.above
        };
        *slot += d;
    }
    b
}

/// One severity x arm x resonance group, recorded against simulated.
#[derive(Debug, Clone, Serialize)]
pub struct GroupRow {
    pub severity: &'static str,
    pub arm: &'static str,
    pub resonance_hz: f64,
    pub real_median: f64,
    pub sim_median: f64,
    pub real_iqr: [f64; 2],
    pub sim_iqr: [f64; 2],
    pub real_n: usize,
    pub sim_n: usize,
    pub spectrum_error: f64,
    pub real_peak_hz: f64,
    pub sim_peak_hz: f64,
    pub real_spectrum: Vec<f64>,
    pub sim_spectrum: Vec<f64>,
    /// Every trial's energy@resonance (both loadings), for the report's boxplots.
    pub real_values: Vec<f64>,
    pub sim_values: Vec<f64>,
}

/// The able-bodied ratios, recorded against simulated, per resonance (0.5, 1, 1.5, 2.5 Hz).
#[derive(Debug, Clone, Serialize)]
pub struct AbleRow {
    pub resonance_hz: f64,
    /// Mean energy with haptics over without (moving ball).
    pub real_haptic_ratio: f64,
    pub sim_haptic_ratio: f64,
    /// Mean energy with a still ball over a moving one (haptics on).
    pub real_still_ratio: f64,
    pub sim_still_ratio: f64,
}

/// The whole comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub groups: Vec<GroupRow>,
    pub able: Vec<AbleRow>,
}

pub const SEVERITIES: [(&str, bool); 2] = [("mild", true), ("mod-severe", false)];
pub const ARMS: [&str; 2] = ["paretic", "nonparetic"];

impl Comparison {
    /// Recorded `real` against simulated `sim` (subjects matched by code; `who` picks the
    /// stroke survivors compared).
    pub fn new(real: &Observed, sim: &Observed, who: &dyn Fn(&str) -> bool) -> Comparison {
        let mut groups = Vec::new();
        for (severity, mild) in SEVERITIES {
            for (arm, arm_name) in ARMS.iter().enumerate() {
                for (r, f0) in STROKE_RESONANCES_HZ.iter().enumerate() {
                    let re = real.group_energies(mild, arm, None, r, who);
                    let se = sim.group_energies(mild, arm, None, r, who);
                    if re.is_empty() {
                        continue;
                    }
                    let rs = real.group_spectrum(mild, arm, r);
                    let ss = sim.group_spectrum(mild, arm, r);
                    let (spectrum_error, real_peak_hz, sim_peak_hz, rv, sv) = match (rs, ss) {
                        (Some(a), Some(b)) => (
                            self::spectrum_error(&b, &a),
                            bin_hz(peak_bin(&a, *f0)),
                            bin_hz(peak_bin(&b, *f0)),
                            a.to_vec(),
                            b.to_vec(),
                        ),
                        _ => (f64::NAN, f64::NAN, f64::NAN, Vec::new(), Vec::new()),
                    };
                    groups.push(GroupRow {
                        severity,
                        arm: arm_name,
                        resonance_hz: *f0,
                        real_median: quantile(&re, 0.5),
                        sim_median: quantile(&se, 0.5),
                        real_iqr: [quantile(&re, 0.25), quantile(&re, 0.75)],
                        sim_iqr: [quantile(&se, 0.25), quantile(&se, 0.75)],
                        real_n: re.len(),
                        sim_n: se.len(),
                        spectrum_error,
                        real_peak_hz,
                        sim_peak_hz,
                        real_spectrum: rv,
                        sim_spectrum: sv,
                        real_values: re,
                        sim_values: se,
                    });
                }
            }
        }
        let mut able = Vec::new();
        for (r, f0) in STROKE_RESONANCES_HZ.iter().enumerate() {
            let ratio = |o: &Observed, a: AbleCondition, b: AbleCondition| {
                o.able_mean(a, r) / o.able_mean(b, r)
            };
            use AbleCondition::*;
            able.push(AbleRow {
                resonance_hz: *f0,
                real_haptic_ratio: ratio(real, HapticsOnMoving, HapticsOffMoving),
                sim_haptic_ratio: ratio(sim, HapticsOnMoving, HapticsOffMoving),
                real_still_ratio: ratio(real, HapticsOnStill, HapticsOnMoving),
                sim_still_ratio: ratio(sim, HapticsOnStill, HapticsOnMoving),
            });
        }
        Comparison { groups, able }
    }

    /// Largest |simulated - real| group median.
    pub fn worst_median_error(&self) -> f64 {
        self.groups
            .iter()
            .map(|g| (g.sim_median - g.real_median).abs())
            .fold(0.0, f64::max)
    }

    /// Groups whose median is within `tol` of the real one.
    pub fn medians_within(&self, tol: f64) -> usize {
        self.groups
            .iter()
            .filter(|g| (g.sim_median - g.real_median).abs() <= tol)
            .count()
    }

    /// Largest spectrum error, and the number of groups whose peak is more than a bin off.
    pub fn worst_spectrum_error(&self) -> f64 {
        self.groups
            .iter()
            .map(|g| g.spectrum_error)
            .fold(0.0, f64::max)
    }

    pub fn peaks_off_by_more_than_a_bin(&self) -> usize {
        self.groups
            .iter()
            .filter(|g| {
                let d = (g.sim_peak_hz - g.real_peak_hz).abs();
                d.is_nan() || d > 0.15 + 1e-9
            })
            .count()
    }

    /// Largest relative error of the able-bodied ratios.
    pub fn worst_able_ratio_error(&self) -> f64 {
        self.able
            .iter()
            .flat_map(|a| {
                [
                    (a.sim_haptic_ratio / a.real_haptic_ratio - 1.0).abs(),
                    (a.sim_still_ratio / a.real_still_ratio - 1.0).abs(),
                ]
            })
            .fold(0.0, f64::max)
    }
}

/// The fit's objective by kind: each the mean of its squared errors over their targets.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct LossParts {
    /// Median and IQR of energy@resonance per severity x arm x loading x resonance.
    pub medians: f64,
    /// Mean normalized spectra and their centroids near the resonance.
    pub spectra: f64,
    /// The able-bodied haptic and still-ball ratios (weighted 0.5 in the total).
    pub able: f64,
    /// The thesis's trends beyond this data ([`trend_terms`]; 0 when the design ran none).
    pub trends: f64,
}

impl LossParts {
    /// The objective: `medians + spectra + 0.5 able + trends`.
    pub fn total(&self) -> f64 {
        // Without trends (+ 0) the sum is the earlier objective's to the bit.
        self.medians + self.spectra + 0.5 * self.able + self.trends
    }
}

/// The bands the 30-seed sweep checks (`tests/support/cohort_eval.rs`, `check_trends`) that
/// this data does not measure, each with the room the fit asks for inside it: chapter 2's
/// open-loop peak per person in [3, 5] Hz, and chapter 3's median percent loss of the
/// moderate-severe survivors in [-10, 10], [0, 25], [25, 60] % at 1, 1.5, 2.5 Hz and of the
/// mild ones within +-15 %.
pub const OPEN_LOOP_BAND_HZ: (f64, f64) = (3.0, 5.0);
pub const MOD_SEVERE_LOSS_BANDS: [(f64, f64); 3] = [(-10.0, 10.0), (0.0, 25.0), (25.0, 60.0)];
pub const MILD_LOSS_BAND: (f64, f64) = (-15.0, 15.0);
/// Room asked for inside each band, and the scale of a shortfall: 0.5 Hz and 0.2 Hz for the
/// open-loop peak, 5 % and 3 % for a percent loss.
pub const OPEN_LOOP_ROOM: (f64, f64) = (0.5, 0.2);
pub const LOSS_ROOM: (f64, f64) = (5.0, 3.0);

/// A hinge: 0 inside `band` shrunk by `room`, else the squared distance over `scale`; 100
/// when `x` is not finite.
fn outside(x: f64, band: (f64, f64), (room, scale): (f64, f64)) -> f64 {
    if !x.is_finite() {
        return 100.0;
    }
    let d = ((band.0 + room) - x).max(x - (band.1 - room)).max(0.0) / scale;
    d * d
}

/// The trends' loss terms (the mean of the open-loop term and the percent-loss terms), or 0
/// when `sim` has no trend trials.
pub fn trend_terms(sim: &Observed) -> f64 {
    if sim.open_loop_peaks_hz.is_empty() && sim.percent_loss.is_empty() {
        return 0.0;
    }
    let open: Vec<f64> = sim
        .open_loop_peaks_hz
        .iter()
        .map(|p| outside(*p, OPEN_LOOP_BAND_HZ, OPEN_LOOP_ROOM))
        .collect();
    let mut terms = vec![if open.is_empty() { 100.0 } else { mean(&open) }];
    for (r, band) in MOD_SEVERE_LOSS_BANDS.iter().enumerate() {
        for (mild, band) in [(false, *band), (true, MILD_LOSS_BAND)] {
            terms.push(outside(percent_loss_median(sim, mild, r), band, LOSS_ROOM));
        }
    }
    mean(&terms)
}

/// Median percent loss of the mild (or moderate-severe) survivors at resonance index `r` of
/// [`CHAPTER3_RESONANCES_HZ`]; NaN when none.
pub fn percent_loss_median(sim: &Observed, mild: bool, r: usize) -> f64 {
    debug_assert!(r < CHAPTER3_RESONANCES_HZ.len());
    let v: Vec<f64> = sim
        .percent_loss
        .iter()
        .filter(|((s, ri), _)| *ri == r && sim.mild_of(s) == Some(mild))
        .map(|(_, l)| *l)
        .collect();
    quantile(&v, 0.5)
}

/// The fit's objective: squared errors over their targets, averaged per kind (module docs of
/// `fit`). Finer than the checks: medians and IQRs per loading as well.
pub fn loss(real: &Observed, sim: &Observed, who: &dyn Fn(&str) -> bool) -> f64 {
    loss_parts(real, sim, who).total()
}

/// [`loss`] by kind.
pub fn loss_parts(real: &Observed, sim: &Observed, who: &dyn Fn(&str) -> bool) -> LossParts {
    let mut median_terms = Vec::new();
    for (_, mild) in SEVERITIES {
        for arm in 0..2 {
            for r in 0..STROKE_RESONANCES_HZ.len() {
                for l in 0..2 {
                    let re = real.group_energies(mild, arm, Some(l), r, who);
                    if re.is_empty() {
                        continue;
                    }
                    let se = sim.group_energies(mild, arm, Some(l), r, who);
                    if se.is_empty() {
                        median_terms.push(100.0);
                        continue;
                    }
                    let d = (quantile(&se, 0.5) - quantile(&re, 0.5)) / 0.04;
                    let iqr = |v: &[f64]| quantile(v, 0.75) - quantile(v, 0.25);
                    let di = (iqr(&se) - iqr(&re)) / 0.08;
                    median_terms.push(d * d + 0.5 * di * di);
                }
            }
        }
    }
    let c = Comparison::new(real, sim, who);
    let mut spectrum_terms = Vec::new();
    for g in &c.groups {
        let (Ok(a), Ok(b)) = (
            <[f64; SPECTRUM_BINS]>::try_from(g.real_spectrum.as_slice()),
            <[f64; SPECTRUM_BINS]>::try_from(g.sim_spectrum.as_slice()),
        ) else {
            spectrum_terms.push(100.0);
            continue;
        };
        let e = g.spectrum_error / 0.10;
        let dc = (centroid_hz(&b, g.resonance_hz) - centroid_hz(&a, g.resonance_hz)) / 0.15;
        spectrum_terms.push(e * e + dc * dc);
    }
    let mut able_terms = Vec::new();
    for a in &c.able {
        for (s, r) in [
            (a.sim_haptic_ratio, a.real_haptic_ratio),
            (a.sim_still_ratio, a.real_still_ratio),
        ] {
            if r.is_finite() {
                let e = if s.is_finite() {
                    (s / r - 1.0) / 0.2
                } else {
                    10.0
                };
                able_terms.push(e * e);
            }
        }
    }
    LossParts {
        medians: mean(&median_terms),
        spectra: mean(&spectrum_terms),
        able: mean(&able_terms).max(0.0),
        trends: trend_terms(sim),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_numpys_linear_rule() {
        // numpy.percentile([1, 2, 3, 4], [25, 50, 75]) = 1.75, 2.5, 3.25
        let v = [4.0, 1.0, 3.0, 2.0];
        assert!((quantile(&v, 0.25) - 1.75).abs() < 1e-12);
        assert!((quantile(&v, 0.5) - 2.5).abs() < 1e-12);
        assert!((quantile(&v, 0.75) - 3.25).abs() < 1e-12);
        assert!(quantile(&[], 0.5).is_nan());
    }

    #[test]
    fn the_trend_terms_are_zero_with_room_to_spare_and_grow_outside_it() {
        let mild = Subject {
            code: "M".into(),
            ue_fma: 60,
        };
        let severe = Subject {
            code: "S".into(),
            ue_fma: 20,
        };
        let mut o = Observed {
            subjects: vec![mild, severe],
            ..Default::default()
        };
        // No trend trials: no term (the objective without trends).
        assert_eq!(trend_terms(&o), 0.0);
        o.open_loop_peaks_hz = vec![4.0, 4.0];
        for (r, loss) in [0.0, 12.0, 40.0].into_iter().enumerate() {
            o.percent_loss.insert(("S".into(), r), loss);
            o.percent_loss.insert(("M".into(), r), 0.0);
        }
        assert_eq!(trend_terms(&o), 0.0);
        // One of two peaks 0.2 Hz below the band's room (3.5 Hz): (0.2 / 0.2)^2 / 2 on the
        // open-loop term, averaged over the seven terms.
        o.open_loop_peaks_hz = vec![3.3, 4.0];
        assert!(
            (trend_terms(&o) - 0.5 / 7.0).abs() < 1e-12,
            "{}",
            trend_terms(&o)
        );
        // The moderate-severe loss at 1 Hz 3 % above its room (10 - 5): one more term of 1.
        o.percent_loss.insert(("S".into(), 0), 8.0);
        assert!((trend_terms(&o) - 1.5 / 7.0).abs() < 1e-12);
        assert!((percent_loss_median(&o, false, 0) - 8.0).abs() < 1e-12);
        // A missing group or a non-finite peak is a large term, never a silent 0.
        o.percent_loss.remove(&("M".into(), 2));
        assert!(trend_terms(&o) > 10.0);
    }

    #[test]
    fn the_error_bands_split_the_spectrum_error_by_where_it_lies() {
        let real = [1.0; SPECTRUM_BINS];
        let mut sim = real;
        sim[0] = 1.5; // 0.15 Hz: below a 1 Hz resonance
        sim[6] = 0.8; // 1.05 Hz: within a bin of it
        sim[19] = 0.9; // 3.0 Hz: its third harmonic
        sim[23] = 1.2; // 3.6 Hz: above
        let a = spectrum_error_bands(&sim, &real, 1.0, true);
        let level = SPECTRUM_BINS as f64;
        for (got, want) in a.as_array().iter().zip([0.5, 0.2, 0.1, 0.2]) {
            assert!((got - want / level).abs() < 1e-12, "{a:?}");
        }
        let total: f64 = a.as_array().iter().sum();
        assert!((total - spectrum_error(&sim, &real)).abs() < 1e-12);
        let s = spectrum_error_bands(&sim, &real, 1.0, false);
        for (got, want) in s.as_array().iter().zip([0.5, -0.2, -0.1, 0.2]) {
            assert!((got - want / level).abs() < 1e-12, "{s:?}");
        }
        // At 2.5 Hz the third harmonic (7.5 Hz) is outside the bins: nothing lands there.
        let b = spectrum_error_bands(&sim, &real, 2.5, true);
        assert_eq!(b.harmonic, 0.0);
        assert!(
            spectrum_error_bands(&sim, &[0.0; SPECTRUM_BINS], 1.0, true)
                .peak
                .is_nan()
        );
    }

    #[test]
    fn spectrum_error_peak_and_centroid() {
        let mut a = [1.0; SPECTRUM_BINS];
        a[9] = 3.0; // 1.5 Hz
        let mut b = a;
        b[8] = 3.0; // 1.35 Hz
        b[9] = 1.0;
        assert_eq!(bin_hz(peak_bin(&a, 1.5)), 1.5);
        assert!((bin_hz(peak_bin(&b, 1.5)) - 1.35).abs() < 1e-12);
        // Two bins differ by 2 each over a level of 26.
        assert!((spectrum_error(&b, &a) - 4.0 / 26.0).abs() < 1e-12);
        assert!(centroid_hz(&b, 1.5) < centroid_hz(&a, 1.5));
    }
}
