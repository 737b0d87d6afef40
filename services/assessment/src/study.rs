//! Metrics that compare groups of trials (SPEC §3): percent loss in function (thesis
//! §3.3.2), haptic improvement (thesis §2.2.6) and the nonparetic-peak inclusion check
//! (thesis appendix B.1).
//!
//! Each takes unit-energy spectra of one grid (one method, one trial length and rate) and
//! combines them first with [`crate::spectrum::combine`]: every spectrum passed counts with
//! equal weight. To weight loading levels equally, as the lab did (a participant's trials
//! averaged per loading level, then the levels added), combine each level's trials first and
//! pass one spectrum per level; to weight trials equally, pass the trials.

use dyad_kit::Error;

use crate::input::{Params, validate_params};
use crate::spectrum::{Spectrum, check_same_grid, combine};

/// Percent loss in function of the paretic arm against the nonparetic arm.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PercentLoss {
    /// energy@resonance of the combined paretic spectrum.
    pub energy_at_resonance_paretic: f64,
    /// energy@resonance of the combined nonparetic spectrum.
    pub energy_at_resonance_nonparetic: f64,
    /// `(E@R_np - E@R_p) / E@R_np * 100`: positive when the paretic arm does worse.
    pub percent_loss: f64,
}

/// The task frequency of `p`, which these comparisons require.
fn resonance(p: &Params) -> Result<f64, Error> {
    validate_params(p)?;
    p.task_frequency_hz.ok_or_else(|| {
        Error::invalid(
            "task_frequency_hz",
            "unset",
            "a resonant frequency is required to compare energy@resonance",
        )
    })
}

/// `(E@R_np - E@R_p) / E@R_np * 100` on the paretic and the nonparetic spectra, each group
/// summed and renormalized first (thesis §3.3.2: "the frequency spectra for each
/// participant's movement with and without loading are additively combined and renormalized
/// prior to computing the percent loss"). Every spectrum must have the grid of
/// `nonparetic[0]`; an error names the first that does not.
pub fn percent_loss(
    paretic: &[Spectrum],
    nonparetic: &[Spectrum],
    p: &Params,
) -> Result<PercentLoss, Error> {
    let f0 = resonance(p)?;
    let reference = nonparetic
        .first()
        .or(paretic.first())
        .ok_or_else(|| Error::invalid("nonparetic", "[]", "at least one spectrum is required"))?;
    check_same_grid(
        reference,
        &[("nonparetic", nonparetic), ("paretic", paretic)],
    )?;
    let np = combine("nonparetic", nonparetic)?;
    let pa = combine("paretic", paretic)?;
    let e_np = np.energy_within(f0, p.window_hz);
    let e_p = pa.energy_within(f0, p.window_hz);
    if e_np <= 0.0 || e_np.is_nan() {
        return Err(Error::invalid(
            "nonparetic",
            format!("energy@resonance {e_np}"),
            "the nonparetic arm has no energy at resonance: percent loss is undefined",
        ));
    }
    Ok(PercentLoss {
        energy_at_resonance_paretic: e_p,
        energy_at_resonance_nonparetic: e_np,
        percent_loss: (e_np - e_p) / e_np * 100.0,
    })
}

/// Haptic improvement `(e_h - e_nh) / e_nh` (thesis §2.2.6), a fraction (0.1 = 10 % more
/// energy at resonance with haptics).
pub fn haptic_improvement(e_haptic: f64, e_no_haptic: f64) -> Result<f64, Error> {
    dyad_kit::validate::finite("energy_haptic", e_haptic)?;
    dyad_kit::validate::finite("energy_no_haptic", e_no_haptic)?;
    if e_no_haptic <= 0.0 {
        return Err(Error::invalid(
            "energy_no_haptic",
            e_no_haptic,
            "must be > 0: haptic improvement is relative to it",
        ));
    }
    Ok((e_haptic - e_no_haptic) / e_no_haptic)
}

/// Haptic improvement on aggregated trials: each group's spectra combined, then
/// [`haptic_improvement`] of their energy@resonance. Returns `(e_h, e_nh, improvement)`.
pub fn haptic_improvement_spectra(
    haptic: &[Spectrum],
    no_haptic: &[Spectrum],
    p: &Params,
) -> Result<(f64, f64, f64), Error> {
    let f0 = resonance(p)?;
    let reference = no_haptic
        .first()
        .or(haptic.first())
        .ok_or_else(|| Error::invalid("no_haptic", "[]", "at least one spectrum is required"))?;
    check_same_grid(reference, &[("no_haptic", no_haptic), ("haptic", haptic)])?;
    let e_h = combine("haptic", haptic)?.energy_within(f0, p.window_hz);
    let e_nh = combine("no_haptic", no_haptic)?.energy_within(f0, p.window_hz);
    let h = haptic_improvement(e_h, e_nh)?;
    Ok((e_h, e_nh, h))
}

/// How the nonparetic-peak inclusion check decides (appendix B.1; see [`inclusion_check`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct InclusionCriteria {
    /// The peak is searched for within `search_width_factor * w_f` around f0 (default 2:
    /// twice the resonance window, wide enough to see a peak "visibly offset" from it).
    pub search_width_factor: f64,
    /// The peak's energy density `A^2` must be at least this many times the spectrum's mean
    /// `A^2` (default 2), so a flat spectrum has no peak.
    pub min_peak_ratio: f64,
}

impl Default for InclusionCriteria {
    fn default() -> Self {
        InclusionCriteria {
            search_width_factor: 2.0,
            min_peak_ratio: 2.0,
        }
    }
}

/// The outcome of the inclusion check.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct InclusionCheck {
    /// Whether the participant's nonparetic arm shows a peak at resonance.
    pub included: bool,
    /// The highest bin within the search region, and its `A^2` over the spectrum's mean
    /// `A^2`.
    pub peak_frequency_hz: f64,
    pub peak_ratio: f64,
    /// Why the participant is not included (`None` when included).
    pub reason: Option<String>,
}

/// The nonparetic-peak inclusion check (thesis appendix B.1): a participant is kept in the
/// aggregate analysis of a task frequency only if the frequency spectrum of their nonparetic
/// arm shows a peak at resonance that is not consistently shifted, which confirms they
/// understood the task.
///
/// The thesis decided by eye on each participant's aggregate nonparetic spectrum. This reading
/// makes it a rule on the combined nonparetic spectrum (all of the participant's nonparetic
/// trials at that task frequency, both loading levels): the highest bin within
/// `search_width_factor * w_f` of f0 must lie inside the resonance window (`|f - f0| <= w_f/2`
/// by the method's window rule), else the peak is "shifted"; and that bin's `A^2` must be at
/// least `min_peak_ratio` times the mean `A^2` of the spectrum, else there is "no peak"
/// (checked first). It is
/// a screening aid to report with the spectra, not an automatic exclusion.
pub fn inclusion_check(
    nonparetic: &[Spectrum],
    p: &Params,
    criteria: &InclusionCriteria,
) -> Result<InclusionCheck, Error> {
    let f0 = resonance(p)?;
    let c = criteria;
    if !(c.search_width_factor.is_finite() && c.search_width_factor >= 1.0) {
        return Err(Error::invalid(
            "search_width_factor",
            c.search_width_factor,
            "must be finite and >= 1",
        ));
    }
    if !(c.min_peak_ratio.is_finite() && c.min_peak_ratio >= 0.0) {
        return Err(Error::invalid(
            "min_peak_ratio",
            c.min_peak_ratio,
            "must be finite and >= 0",
        ));
    }
    let s = combine("nonparetic", nonparetic)?;
    let w = p.window_hz;
    let Some((f_peak, a_peak)) = s.peak_within(f0, c.search_width_factor * w) else {
        return Err(Error::invalid(
            "nonparetic",
            format!("{} bins", s.frequencies.len()),
            "no bin of the spectrum lies near the resonance",
        ));
    };
    let mean_sq = s.amplitude.iter().map(|a| a * a).sum::<f64>() / s.amplitude.len() as f64;
    let ratio = a_peak * a_peak / mean_sq;
    let reason = if ratio < c.min_peak_ratio {
        Some(format!(
            "no nonparetic peak at resonance: the highest bin near {f0} Hz has {ratio:.2} times \
             the mean energy density (needs {})",
            c.min_peak_ratio
        ))
    } else if !s.in_window(f_peak, f0, w) {
        Some(format!(
            "nonparetic peak at {f_peak:.3} Hz is outside the resonance window {f0} +- {} Hz",
            w / 2.0
        ))
    } else {
        None
    };
    Ok(InclusionCheck {
        included: reason.is_none(),
        peak_frequency_hz: f_peak,
        peak_ratio: ratio,
        reason,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Method;

    /// A standard-grid spectrum (30 s at 20 Hz) with Gaussian bumps at `peaks` (f, height)
    /// over a floor.
    fn bumps(peaks: &[(f64, f64)]) -> Spectrum {
        let df = 1.0 / 30.0;
        let frequencies: Vec<f64> = (1..=120).map(|k| k as f64 * df).collect();
        let amplitude = frequencies
            .iter()
            .map(|f| {
                0.05 + peaks
                    .iter()
                    .map(|(c, h)| h * (-((f - c) / 0.08).powi(2)).exp())
                    .sum::<f64>()
            })
            .collect();
        let mut s = Spectrum {
            method: Method::Standard,
            frequencies,
            amplitude,
            bin_width_hz: df,
        };
        assert!(s.normalize());
        s
    }

    #[test]
    fn percent_loss_combines_first_and_signs_the_loss() {
        let p = Params::resonant(2.5, 0.6);
        let np = [bumps(&[(2.5, 1.0)]), bumps(&[(2.5, 0.8), (1.0, 0.3)])];
        let pa = [bumps(&[(1.0, 1.0), (2.5, 0.3)]), bumps(&[(1.0, 1.0)])];
        let r = percent_loss(&pa, &np, &p).unwrap();
        assert!(r.percent_loss > 0.0 && r.percent_loss < 100.0, "{r:?}");
        let np_c = combine("np", &np).unwrap();
        let pa_c = combine("p", &pa).unwrap();
        let (a, b) = (np_c.energy_within(2.5, 0.6), pa_c.energy_within(2.5, 0.6));
        assert!((r.percent_loss - (a - b) / a * 100.0).abs() < 1e-12);
        // Better on the paretic side: negative.
        let r2 = percent_loss(&np, &pa, &p).unwrap();
        assert!(r2.percent_loss < 0.0);
        // Identical arms: no loss.
        assert!(percent_loss(&np, &np, &p).unwrap().percent_loss.abs() < 1e-12);
    }

    #[test]
    fn percent_loss_refuses_mixed_grids_and_missing_resonance() {
        let p = Params::resonant(1.0, 0.6);
        let mut other = bumps(&[(1.0, 1.0)]);
        other.frequencies.pop();
        other.amplitude.pop();
        let e = percent_loss(&[other], &[bumps(&[(1.0, 1.0)])], &p).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("paretic[0].frequencies = 119 bins"),
            "{e}"
        );
        let e = percent_loss(&[], &[bumps(&[(1.0, 1.0)])], &p).unwrap_err();
        assert!(e.to_string().starts_with("paretic = []"), "{e}");
        let none = Params {
            task_frequency_hz: None,
            window_hz: 0.6,
        };
        let e = percent_loss(&[bumps(&[])], &[bumps(&[])], &none).unwrap_err();
        assert!(
            e.to_string().starts_with("task_frequency_hz = unset"),
            "{e}"
        );
    }

    #[test]
    fn haptic_improvement_is_relative() {
        assert!((haptic_improvement(0.3, 0.2).unwrap() - 0.5).abs() < 1e-15);
        assert!(haptic_improvement(0.3, 0.0).is_err());
        assert!(haptic_improvement(f64::NAN, 0.2).is_err());
        let p = Params::resonant(1.5, 0.4);
        let (eh, enh, h) =
            haptic_improvement_spectra(&[bumps(&[(1.5, 2.0)])], &[bumps(&[(1.5, 1.0)])], &p)
                .unwrap();
        assert!(eh > enh && (h - (eh - enh) / enh).abs() < 1e-15);
    }

    #[test]
    fn inclusion_check_reads_appendix_b1() {
        let p = Params::resonant(2.5, 0.6);
        let c = InclusionCriteria::default();
        let ok = inclusion_check(&[bumps(&[(2.5, 1.0), (1.0, 0.5)])], &p, &c).unwrap();
        assert!(ok.included, "{ok:?}");
        assert!((ok.peak_frequency_hz - 2.5).abs() < 0.05);
        // Fig. B.1: nonparetic peaks visibly offset from 2.5 Hz.
        let shifted = inclusion_check(&[bumps(&[(2.0, 1.0)])], &p, &c).unwrap();
        assert!(!shifted.included);
        assert!(
            shifted
                .reason
                .unwrap()
                .contains("outside the resonance window")
        );
        // A flat spectrum has no peak.
        let flat = inclusion_check(&[bumps(&[])], &p, &c).unwrap();
        assert!(!flat.included);
        assert!(flat.reason.unwrap().contains("no nonparetic peak"));
    }
}
