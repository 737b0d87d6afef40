//! Percentile bootstrap confidence intervals, deterministic given a seed.
//!
//! Each resample draws n indices with replacement from `SplitMix64(seed)` (dyad-kit's
//! generator, `below(n)` by rejection, so no modulo bias), in order, and evaluates the
//! statistic on the resampled units; the interval is the (α/2, 1 - α/2) quantiles of the
//! replicates by R's default `quantile(type = 7)` (linear interpolation between order
//! statistics). R's own resamples cannot be reproduced (its RNG differs), so these intervals
//! are checked for determinism and coverage, not against R's numbers.
//!
//! Resamples where the statistic is undefined (e.g. a correlation of a resample whose x
//! values are all equal) are skipped and counted; `used` says how many replicates the
//! interval rests on.

use dyad_kit::Error;
use dyad_kit::rng::SplitMix64;

use super::correlation::{pearson_r, spearman_rho};
use super::{check_finite, check_level, mean};

/// Resamples when the caller gives 0.
pub const DEFAULT_RESAMPLES: usize = 2000;
/// Most resamples a request may ask for (bounds CPU time).
pub const MAX_RESAMPLES: usize = 100_000;
/// Most resampled units in all (resamples x n), another bound on CPU time.
pub const MAX_DRAWS: usize = 200_000_000;

/// A percentile bootstrap interval.
#[derive(Debug, Clone, PartialEq)]
pub struct BootstrapCi {
    /// The statistic on the original data.
    pub estimate: f64,
    pub lower: f64,
    pub upper: f64,
    pub conf_level: f64,
    pub resamples: usize,
    /// Replicates where the statistic was defined.
    pub used: usize,
    pub seed: u64,
}

/// R's `quantile(x, prob, type = 7)` of sorted data.
pub fn quantile_type7(sorted: &[f64], prob: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = (sorted.len() - 1) as f64 * prob;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

fn resolve_resamples(resamples: usize) -> Result<usize, Error> {
    match resamples {
        0 => Ok(DEFAULT_RESAMPLES),
        r if r > MAX_RESAMPLES => Err(Error::invalid(
            "resamples",
            r,
            &format!("at most {MAX_RESAMPLES}"),
        )),
        r => Ok(r),
    }
}

/// Percentile interval of `stat` over `n` units resampled with replacement. `stat` gets the
/// resampled indices and returns `None` when undefined.
pub fn percentile_ci(
    n: usize,
    stat: impl Fn(&[usize]) -> Option<f64>,
    resamples: usize,
    seed: u64,
    conf_level: f64,
) -> Result<BootstrapCi, Error> {
    check_level(conf_level)?;
    let resamples = resolve_resamples(resamples)?;
    if n < 2 {
        return Err(Error::invalid("n", n, "a bootstrap needs at least 2 units"));
    }
    if n.saturating_mul(resamples) > MAX_DRAWS {
        return Err(Error::invalid(
            "resamples",
            resamples,
            &format!("resamples x units ({n}) must stay under {MAX_DRAWS}"),
        ));
    }
    let all: Vec<usize> = (0..n).collect();
    let estimate = stat(&all).ok_or_else(|| {
        Error::invalid(
            "values",
            "degenerate",
            "the statistic is undefined on the data",
        )
    })?;
    let mut rng = SplitMix64::new(seed);
    let mut idx = vec![0usize; n];
    let mut reps = Vec::with_capacity(resamples);
    for _ in 0..resamples {
        for slot in idx.iter_mut() {
            *slot = rng.below(n as u64) as usize;
        }
        if let Some(v) = stat(&idx).filter(|v| v.is_finite()) {
            reps.push(v);
        }
    }
    if reps.len() < 2 {
        return Err(Error::invalid(
            "values",
            "degenerate",
            "the statistic is undefined on almost every resample",
        ));
    }
    reps.sort_by(f64::total_cmp);
    let alpha = 1.0 - conf_level;
    Ok(BootstrapCi {
        estimate,
        lower: quantile_type7(&reps, alpha / 2.0),
        upper: quantile_type7(&reps, 1.0 - alpha / 2.0),
        conf_level,
        resamples,
        used: reps.len(),
        seed,
    })
}

/// Interval for the mean percent loss in function over subjects, each subject's loss being
/// `(reference - test) / reference * 100` (SPEC §3: reference = nonparetic, test = paretic
/// energy at resonance). Subjects are resampled.
pub fn percent_loss_ci(
    reference: &[f64],
    test: &[f64],
    resamples: usize,
    seed: u64,
    conf_level: f64,
) -> Result<BootstrapCi, Error> {
    check_finite("reference", reference)?;
    check_finite("test", test)?;
    if reference.len() != test.len() {
        return Err(Error::invalid(
            "test",
            format!("{} values", test.len()),
            &format!("need one per subject, as reference ({})", reference.len()),
        ));
    }
    if let Some(i) = reference.iter().position(|v| *v <= 0.0) {
        return Err(Error::invalid(
            &format!("reference[{i}]"),
            reference[i],
            "percent loss needs a positive reference",
        ));
    }
    let loss: Vec<f64> = reference
        .iter()
        .zip(test)
        .map(|(r, t)| (r - t) / r * 100.0)
        .collect();
    percentile_ci(
        loss.len(),
        |idx| Some(mean(&idx.iter().map(|&i| loss[i]).collect::<Vec<_>>())),
        resamples,
        seed,
        conf_level,
    )
}

/// Which correlation to bootstrap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CorrelationKind {
    Pearson,
    Spearman,
}

/// Interval for a correlation, resampling (x, y) pairs.
pub fn correlation_ci(
    x: &[f64],
    y: &[f64],
    kind: CorrelationKind,
    resamples: usize,
    seed: u64,
    conf_level: f64,
) -> Result<BootstrapCi, Error> {
    check_finite("x", x)?;
    check_finite("y", y)?;
    if x.len() != y.len() || x.len() < 3 {
        return Err(Error::invalid(
            "x",
            format!("{} and {} values", x.len(), y.len()),
            "need at least 3 pairs",
        ));
    }
    percentile_ci(
        x.len(),
        |idx| {
            let xs: Vec<f64> = idx.iter().map(|&i| x[i]).collect();
            let ys: Vec<f64> = idx.iter().map(|&i| y[i]).collect();
            match kind {
                CorrelationKind::Pearson => pearson_r(&xs, &ys),
                CorrelationKind::Spearman => spearman_rho(&xs, &ys),
            }
        },
        resamples,
        seed,
        conf_level,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type7_quantiles_match_r() {
        // quantile(c(1, 2, 4, 7), c(0.025, 0.5, 0.975)) = 1.075 3.000 6.775
        let s = [1.0, 2.0, 4.0, 7.0];
        assert!((quantile_type7(&s, 0.025) - 1.075).abs() < 1e-12);
        assert!((quantile_type7(&s, 0.5) - 3.0).abs() < 1e-12);
        assert!((quantile_type7(&s, 0.975) - 6.775).abs() < 1e-12);
    }

    #[test]
    fn deterministic_given_seed_and_brackets_estimate() {
        let r = [10.0, 12.0, 9.5, 11.0, 14.0, 8.0, 10.5];
        let t = [7.0, 9.0, 8.0, 6.5, 10.0, 7.5, 6.0];
        let a = percent_loss_ci(&r, &t, 500, 42, 0.95).unwrap();
        let b = percent_loss_ci(&r, &t, 500, 42, 0.95).unwrap();
        assert_eq!(a, b);
        assert!(a.lower <= a.estimate && a.estimate <= a.upper, "{a:?}");
        let c = percent_loss_ci(&r, &t, 500, 43, 0.95).unwrap();
        assert_ne!(a.lower, c.lower);
        assert_eq!(a.used, 500);
    }

    #[test]
    fn correlation_ci_skips_degenerate_resamples() {
        let x = [1.0, 2.0, 3.0, 4.0];
        let y = [1.1, 1.9, 3.2, 3.9];
        let ci = correlation_ci(&x, &y, CorrelationKind::Pearson, 400, 7, 0.9).unwrap();
        assert!(ci.used < 400 && ci.used > 300, "{ci:?}");
        assert!(ci.upper <= 1.0 && ci.lower >= -1.0);
        assert!(percent_loss_ci(&[1.0, 0.0], &[0.5, 0.5], 10, 1, 0.95).is_err());
        assert!(percent_loss_ci(&[1.0, 2.0], &[0.5, 0.5], MAX_RESAMPLES + 1, 1, 0.95).is_err());
    }
}
