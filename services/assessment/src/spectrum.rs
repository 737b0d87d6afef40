//! Unit-energy amplitude spectra and the metrics read off them (SPEC §3).
//!
//! A [`Spectrum`] is the combined x+y amplitude `A_k` at frequencies `f_k` with bin width
//! `df`, normalized so that `sum A_k^2 df = 1`. Its [`Method`] decides which bins a window
//! takes:
//! - `standard`: `|f_k - c| <= w/2 + 1e-9` (SPEC §3);
//! - `dynamictasks`: bins strictly inside `(c - h, c + h)`, `h = w/2 + 1e-13` (SPEC §3, the
//!   lab's rule; 1.5 Hz with w_f = 0.6 gets 5 bins, the other task frequencies 4).

use dyad_kit::Error;

use crate::{EDGE_TOLERANCE_HZ, Method};

/// Tolerance of the dynamictasks window edges (SPEC §3).
pub const DYNAMICTASKS_EDGE_TOLERANCE_HZ: f64 = 1e-13;

/// A unit-energy amplitude spectrum over the analysed band.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct Spectrum {
    /// The method whose grid and window rule this spectrum follows.
    pub method: Method,
    /// Bin frequencies in Hz, strictly ascending (the window metrics rely on it).
    pub frequencies: Vec<f64>,
    /// Amplitude per bin, `sum A^2 df = 1`.
    pub amplitude: Vec<f64>,
    /// Bin width `df` in Hz: `fs / N` (standard) or 0.15 (dynamictasks).
    pub bin_width_hz: f64,
}

impl Spectrum {
    /// Whether bin frequency `f` lies in the window of width `width_hz` centred at `center_hz`,
    /// under this spectrum's method.
    pub fn in_window(&self, f: f64, center_hz: f64, width_hz: f64) -> bool {
        in_window(self.method, f, center_hz, width_hz)
    }

    /// Indices of the bins that can lie in the window (frequencies are ascending): a range a
    /// little wider than either method's window, so only its ends need the exact rule.
    fn candidates(&self, center_hz: f64, width_hz: f64) -> std::ops::Range<usize> {
        let reach = width_hz / 2.0 + 1e-6;
        let (lo, hi) = (center_hz - reach, center_hz + reach);
        let start = self.partition_near(lo, |f| f < lo);
        let end = self.partition_near(hi, |f| f <= hi);
        // A malformed spectrum (fewer amplitudes than frequencies) is read as far as it goes.
        let end = end.min(self.amplitude.len());
        start.min(end)..end
    }

    /// `frequencies.partition_point(pred)` for a predicate that turns false near `x`: the
    /// bins are (close to) evenly spaced by the bin width, so the search starts at the bin
    /// that spacing puts at `x` and steps to the exact boundary (the same index as a binary
    /// search, a few steps instead of a dozen unpredictable branches).
    fn partition_near(&self, x: f64, pred: impl Fn(f64) -> bool) -> usize {
        let f = &self.frequencies;
        let (Some(first), df) = (f.first(), self.bin_width_hz) else {
            return 0;
        };
        let guess = (x - first) / df;
        if !(df > 0.0 && guess.is_finite()) {
            return f.partition_point(|v| pred(*v));
        }
        // ceil(guess) without a libm call (no rounding instruction in baseline x86-64).
        // (`as` saturates, so a guess far past the last bin lands on it.)
        let g = guess.max(0.0);
        let floor = g as usize;
        let ceil = if (floor as f64) < g {
            floor.saturating_add(1)
        } else {
            floor
        };
        let mut i = ceil.min(f.len());
        while i > 0 && !pred(f[i - 1]) {
            i -= 1;
        }
        while i < f.len() && pred(f[i]) {
            i += 1;
        }
        i
    }

    /// Energy `sum A_k^2 df` over the bins in the window of width `width_hz` around
    /// `center_hz`.
    pub fn energy_within(&self, center_hz: f64, width_hz: f64) -> f64 {
        let df = self.bin_width_hz;
        let r = self.candidates(center_hz, width_hz);
        // Bins outside the window add an exact 0 (a select rather than a branch, so the loop
        // vectorizes; the sum is the same bit for bit).
        self.frequencies[r.clone()]
            .iter()
            .zip(&self.amplitude[r])
            .map(|(f, a)| {
                if self.in_window(*f, center_hz, width_hz) {
                    a * a * df
                } else {
                    0.0
                }
            })
            .sum()
    }

    /// Total energy `sum A_k^2 df` (1 for a normalized spectrum, 0 for an empty one).
    pub fn energy(&self) -> f64 {
        self.amplitude.iter().map(|a| a * a).sum::<f64>() * self.bin_width_hz
    }

    /// Frequency where cumulative energy from the lowest bin reaches 0.5, with each bin's
    /// energy spread evenly over `[f_k - df/2, f_k + df/2]` (SPEC §3; a pure tone on a bin has
    /// its own frequency as median). 0 for an empty spectrum.
    pub fn median_frequency(&self) -> f64 {
        let df = self.bin_width_hz;
        let half = 0.5 * self.energy();
        let mut cumulative = 0.0;
        for (f, a) in self.frequencies.iter().zip(&self.amplitude) {
            let e = a * a * df;
            if e > 0.0 && cumulative + e >= half {
                return f - df / 2.0 + (half - cumulative) / e * df;
            }
            cumulative += e;
        }
        // Only reachable for an empty or all-zero spectrum.
        self.frequencies.last().copied().unwrap_or(0.0)
    }

    /// Average amplitude bands (thesis §3.3.2): energy within `± 0.5 Hz` of 0, 0.25, ...,
    /// 3.25 Hz, as `(center, energy)`.
    pub fn average_amplitude(&self) -> Vec<(f64, f64)> {
        (0..crate::AVERAGE_AMPLITUDE_BANDS)
            .map(|i| {
                let c = crate::average_amplitude_center(i);
                (c, self.energy_within(c, crate::AVERAGE_AMPLITUDE_WINDOW_HZ))
            })
            .collect()
    }

    /// The frequency of the largest amplitude among the bins within the window of width
    /// `width_hz` around `center_hz` (the first on ties), with that amplitude.
    pub fn peak_within(&self, center_hz: f64, width_hz: f64) -> Option<(f64, f64)> {
        let mut best: Option<(f64, f64)> = None;
        let r = self.candidates(center_hz, width_hz);
        for (f, a) in self.frequencies[r.clone()].iter().zip(&self.amplitude[r]) {
            if self.in_window(*f, center_hz, width_hz) && best.is_none_or(|(_, b)| *a > b) {
                best = Some((*f, *a));
            }
        }
        best
    }

    /// Renormalizes to unit energy in place; false (and unchanged) if the energy is not
    /// positive and finite.
    pub(crate) fn normalize(&mut self) -> bool {
        let e = self.energy();
        if !(e > 0.0 && e.is_finite()) {
            return false;
        }
        let scale = e.sqrt().recip();
        for a in &mut self.amplitude {
            *a *= scale;
        }
        true
    }
}

/// The window membership rule of `method` (see the module documentation).
pub fn in_window(method: Method, f: f64, center_hz: f64, width_hz: f64) -> bool {
    match method {
        Method::Standard => (f - center_hz).abs() <= width_hz / 2.0 + EDGE_TOLERANCE_HZ,
        Method::DynamicTasks => {
            let h = width_hz / 2.0 + DYNAMICTASKS_EDGE_TOLERANCE_HZ;
            f > center_hz - h && f < center_hz + h
        }
    }
}

/// Checks that every spectrum has the grid of the first: same method, same number of bins,
/// same bin width and frequencies (to 1e-9 relative, so spectra that went through JSON still
/// match). `label` names the argument in errors, e.g. `"paretic"`.
pub fn check_same_grid(reference: &Spectrum, others: &[(&str, &[Spectrum])]) -> Result<(), Error> {
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300);
    for (label, list) in others {
        for (i, s) in list.iter().enumerate() {
            let field = format!("{label}[{i}]");
            if s.method != reference.method {
                return Err(Error::invalid(
                    &format!("{field}.method"),
                    s.method,
                    &format!(
                        "every spectrum must come from one method ({})",
                        reference.method
                    ),
                ));
            }
            if s.frequencies.len() != s.amplitude.len() {
                return Err(Error::invalid(
                    &format!("{field}.amplitude"),
                    format!("{} values", s.amplitude.len()),
                    &format!(
                        "must have one value per frequency ({})",
                        s.frequencies.len()
                    ),
                ));
            }
            let same = s.frequencies.len() == reference.frequencies.len()
                && close(s.bin_width_hz, reference.bin_width_hz)
                && s.frequencies
                    .iter()
                    .zip(&reference.frequencies)
                    .all(|(a, b)| close(*a, *b));
            if !same {
                return Err(Error::invalid(
                    &format!("{field}.frequencies"),
                    format!("{} bins of {} Hz", s.frequencies.len(), s.bin_width_hz),
                    &format!(
                        "the frequency grid differs from the first spectrum's ({} bins of {} Hz): \
                         spectra to combine must come from trials of the same length and rate",
                        reference.frequencies.len(),
                        reference.bin_width_hz
                    ),
                ));
            }
            if let Some(j) = s.amplitude.iter().position(|a| !a.is_finite()) {
                return Err(Error::invalid(
                    &format!("{field}.amplitude[{j}]"),
                    s.amplitude[j],
                    "must be finite",
                ));
            }
        }
    }
    Ok(())
}

/// Sums spectra of one grid and renormalizes to unit energy, the way each method combines
/// spectra (SPEC §3; thesis §3.3.2 "additively combined and renormalized"):
/// - `standard` adds energy, `A = sqrt(sum A_i^2)`, as it combines x and y;
/// - `dynamictasks` adds amplitudes, `A = sum A_i`, as the lab's code combines x and y and
///   averages a participant's trials.
///
/// Errors name `label` and the index of a spectrum whose grid differs.
pub fn combine(label: &str, spectra: &[Spectrum]) -> Result<Spectrum, Error> {
    let Some(first) = spectra.first() else {
        return Err(Error::invalid(
            label,
            "[]",
            "at least one spectrum is required",
        ));
    };
    check_same_grid(first, &[(label, spectra)])?;
    let mut out = Spectrum {
        method: first.method,
        frequencies: first.frequencies.clone(),
        amplitude: vec![0.0; first.amplitude.len()],
        bin_width_hz: first.bin_width_hz,
    };
    match first.method {
        Method::Standard => {
            for s in spectra {
                for (o, a) in out.amplitude.iter_mut().zip(&s.amplitude) {
                    *o += a * a;
                }
            }
            for o in &mut out.amplitude {
                *o = o.sqrt();
            }
        }
        Method::DynamicTasks => {
            for s in spectra {
                for (o, a) in out.amplitude.iter_mut().zip(&s.amplitude) {
                    *o += a;
                }
            }
        }
    }
    if !out.normalize() {
        return Err(Error::invalid(
            label,
            format!("{} spectra", spectra.len()),
            "the combined spectrum has no energy",
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(method: Method, n: usize, df: f64) -> Spectrum {
        let mut s = Spectrum {
            method,
            frequencies: (1..=n).map(|k| k as f64 * df).collect(),
            amplitude: vec![1.0; n],
            bin_width_hz: df,
        };
        s.normalize();
        s
    }

    /// The stepped search finds the binary search's index for every window edge, on even
    /// grids, an accumulated (uneven in the last bits) one, and a grid whose spacing is not
    /// its bin width.
    #[test]
    fn stepped_search_equals_binary_search() {
        let mut grids = vec![
            flat(Method::Standard, 481, 200.0 / 24_000.0),
            flat(Method::Standard, 121, 1.0 / 30.0),
        ];
        let mut acc = vec![0.15f64];
        for _ in 1..24 {
            acc.push(acc.last().unwrap() + 0.15);
        }
        grids.push(Spectrum {
            method: Method::DynamicTasks,
            amplitude: vec![1.0; acc.len()],
            frequencies: acc,
            bin_width_hz: 0.15,
        });
        let mut odd = flat(Method::Standard, 50, 0.1);
        odd.bin_width_hz = 0.37;
        grids.push(odd);
        // Exact bin frequencies, and points far past either end (the guess saturates).
        let far = [0.0, 0.15, 3.0, 1e6, 1e300, f64::MAX, -1e300];
        for g in &grids {
            let grid = (-40..500).map(|i| i as f64 * 0.0101 - 0.2);
            for x in grid.chain(far).chain(g.frequencies.clone()) {
                assert_eq!(
                    g.partition_near(x, |f| f < x),
                    g.frequencies.partition_point(|f| *f < x)
                );
                assert_eq!(
                    g.partition_near(x, |f| f <= x),
                    g.frequencies.partition_point(|f| *f <= x)
                );
            }
        }
    }

    #[test]
    fn dynamictasks_window_counts_bins_as_the_spec_says() {
        // Bin centres by repeated addition of 0.15 (SPEC §3).
        let mut w = vec![0.0f64];
        for _ in 1..25 {
            let last = *w.last().unwrap();
            w.push(last + 0.15);
        }
        let count = |f0: f64| {
            w[1..]
                .iter()
                .filter(|f| in_window(Method::DynamicTasks, **f, f0, 0.6))
                .count()
        };
        assert_eq!(count(0.5), 4);
        assert_eq!(count(1.0), 4);
        assert_eq!(count(1.5), 5);
        assert_eq!(count(2.5), 4);
    }

    #[test]
    fn median_of_a_flat_spectrum_is_the_middle_of_its_support() {
        let s = flat(Method::Standard, 120, 1.0 / 30.0);
        // Support is [df/2, 4 + df/2]; its middle is 2 + df/2.
        assert!((s.median_frequency() - (2.0 + 1.0 / 60.0)).abs() < 1e-12);
    }

    #[test]
    fn combining_checks_the_grid() {
        let a = flat(Method::Standard, 120, 1.0 / 30.0);
        let b = flat(Method::Standard, 240, 1.0 / 60.0);
        let e = combine("paretic", &[a.clone(), b]).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("paretic[1].frequencies = 240 bins"),
            "{e}"
        );
        let c = combine("paretic", &[a.clone(), a.clone()]).unwrap();
        assert!((c.energy() - 1.0).abs() < 1e-12);
        assert!(combine("x", &[]).is_err());
        let d = flat(Method::DynamicTasks, 120, 1.0 / 30.0);
        assert!(
            combine("x", &[a, d])
                .unwrap_err()
                .to_string()
                .contains("method")
        );
    }
}
