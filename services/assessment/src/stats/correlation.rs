//! Pearson and Spearman correlation tests, two-sided, as R's `cor.test` computes them.

use dyad_kit::Error;

use super::special::{pnorm, pt, qnorm};
use super::{check_finite, mean};

/// Largest n for which R computes Spearman's p from AS 89 (`n * (n² - 1)` fits an int).
pub const SPEARMAN_AS89_MAX_N: usize = 1290;
/// Largest n for which AS 89 (and R) enumerates all n! permutations.
pub const SPEARMAN_EXACT_MAX_N: usize = 9;

/// `cor.test(x, y)`: Pearson's product-moment correlation.
#[derive(Debug, Clone, PartialEq)]
pub struct Pearson {
    pub n: usize,
    pub r: f64,
    /// t statistic `sqrt(n - 2) r / sqrt(1 - r²)` on `df = n - 2`.
    pub t: f64,
    pub df: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// Fisher-z confidence interval at `conf_level`; R gives one only for n > 3.
    pub conf_int: Option<(f64, f64)>,
    pub conf_level: f64,
}

/// How Spearman's p-value was computed (R's `cor.test(method = "spearman")` rules).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpearmanMethod {
    /// n <= 9, no ties: exact, by counting all n! permutations (AS 89).
    Exact,
    /// 10 <= n <= 1290, no ties: the AS 89 Edgeworth series.
    Edgeworth,
    /// Ties, or n > 1290: the t approximation on n - 2 df (R warns "Cannot compute exact
    /// p-value with ties").
    TApproximation,
}

impl SpearmanMethod {
    pub fn as_str(self) -> &'static str {
        match self {
            SpearmanMethod::Exact => "exact",
            SpearmanMethod::Edgeworth => "edgeworth",
            SpearmanMethod::TApproximation => "t-approximation",
        }
    }
}

/// `cor.test(x, y, method = "spearman")`.
#[derive(Debug, Clone, PartialEq)]
pub struct Spearman {
    pub n: usize,
    pub rho: f64,
    /// R's statistic S = (n³ - n)(1 - rho) / 6.
    pub s: f64,
    /// Two-sided p-value.
    pub p: f64,
    pub ties: bool,
    pub method: SpearmanMethod,
}

fn check_pairs(x: &[f64], y: &[f64]) -> Result<(), Error> {
    if x.len() != y.len() {
        return Err(Error::invalid(
            "y",
            format!("{} values", y.len()),
            &format!("x has {} values; pairs must match", x.len()),
        ));
    }
    if x.len() < 3 {
        return Err(Error::invalid(
            "x",
            format!("{} pairs", x.len()),
            "a correlation test needs at least 3 pairs",
        ));
    }
    check_finite("x", x)?;
    check_finite("y", y)?;
    Ok(())
}

/// Pearson's r by two passes (means first), as R's `cor` does; `None` if x or y is constant.
fn r_of(x: &[f64], y: &[f64]) -> Option<f64> {
    let (mx, my) = (mean(x), mean(y));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        let (dx, dy) = (a - mx, b - my);
        sxy += dx * dy;
        sxx += dx * dx;
        syy += dy * dy;
    }
    if sxx == 0.0 || syy == 0.0 {
        return None;
    }
    // R clamps to [-1, 1] too (cor's C code).
    Some((sxy / (sxx.sqrt() * syy.sqrt())).clamp(-1.0, 1.0))
}

/// Pearson's r of pairs, or `None` when one side is constant (used by the bootstrap).
pub fn pearson_r(x: &[f64], y: &[f64]) -> Option<f64> {
    r_of(x, y)
}

/// Spearman's rho of pairs, or `None` when one side is constant (used by the bootstrap).
pub fn spearman_rho(x: &[f64], y: &[f64]) -> Option<f64> {
    r_of(&rank_average(x), &rank_average(y))
}

/// Pearson's correlation test (two-sided), `conf_level` in (0, 1).
pub fn pearson(x: &[f64], y: &[f64], conf_level: f64) -> Result<Pearson, Error> {
    check_pairs(x, y)?;
    super::check_level(conf_level)?;
    let n = x.len();
    let r = r_of(x, y).ok_or_else(|| constant_error(x))?;
    let df = (n - 2) as f64;
    let t = df.sqrt() * r / (1.0 - r * r).sqrt();
    let (lo, up) = pt(t, df);
    let p = (2.0 * lo.min(up)).min(1.0);
    let conf_int = (n > 3).then(|| {
        let z = r.atanh();
        let sigma = 1.0 / ((n - 3) as f64).sqrt();
        let q = qnorm(0.5 * (1.0 + conf_level));
        ((z - sigma * q).tanh(), (z + sigma * q).tanh())
    });
    Ok(Pearson {
        n,
        r,
        t,
        df,
        p,
        conf_int,
        conf_level,
    })
}

fn constant_error(x: &[f64]) -> Error {
    let which = if x.iter().all(|v| *v == x[0]) {
        "x"
    } else {
        "y"
    };
    Error::invalid(which, "constant", "a correlation needs values that vary")
}

/// Ranks with ties given their average rank (R's `rank(ties.method = "average")`).
pub fn rank_average(x: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut ranks = vec![0.0; x.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
            j += 1;
        }
        // Ranks i+1 ..= j+1 share their mean.
        let r = 0.5 * ((i + 1) as f64 + (j + 1) as f64);
        for &k in &idx[i..=j] {
            ranks[k] = r;
        }
        i = j + 1;
    }
    ranks
}

/// Spearman's rank correlation test (two-sided).
pub fn spearman(x: &[f64], y: &[f64]) -> Result<Spearman, Error> {
    check_pairs(x, y)?;
    let n = x.len();
    let rho = spearman_rho(x, y).ok_or_else(|| constant_error(x))?;
    let distinct = |v: &[f64]| {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        s.dedup();
        s.len()
    };
    let ties = distinct(x).min(distinct(y)) < n;
    let nf = n as f64;
    let den = (nf * (nf * nf - 1.0)) / 6.0;
    let q = (nf * nf * nf - nf) * (1.0 - rho) / 6.0;
    // Two-sided: the tail on rho's side, doubled (cor.test.default).
    let lower_tail = q <= den;
    let (p_one, method) = if !ties && n <= SPEARMAN_AS89_MAX_N {
        let method = if n <= SPEARMAN_EXACT_MAX_N {
            SpearmanMethod::Exact
        } else {
            SpearmanMethod::Edgeworth
        };
        // R passes round(q) + 2 * lower.tail: S is even without ties, so P(S < round(q) + 2)
        // is P(S <= q).
        let is = q.round_ties_even() + if lower_tail { 2.0 } else { 0.0 };
        (prho(n, is, lower_tail), method)
    } else {
        let r = 1.0 - q / den;
        let t = r / ((1.0 - r * r) / (nf - 2.0)).sqrt();
        let (lo, up) = pt(t, nf - 2.0);
        (
            if lower_tail { up } else { lo },
            SpearmanMethod::TApproximation,
        )
    };
    Ok(Spearman {
        n,
        rho,
        s: q,
        p: (2.0 * p_one).min(1.0),
        ties,
        method,
    })
}

/// AS 89 (Best and Roberts 1975) as R's prho.c evaluates it: `P(S >= is)`, or `P(S < is)` when
/// `lower_tail`, for S the sum of squared rank differences of a random permutation of n.
fn prho(n: usize, is: f64, lower_tail: bool) -> f64 {
    let default = if lower_tail { 0.0 } else { 1.0 };
    if n <= 1 || is <= 0.0 {
        return default;
    }
    let nf = n as f64;
    let n3 = nf * (nf * nf - 1.0) / 3.0; // the largest S
    if is > n3 {
        return 1.0 - default;
    }
    if n <= SPEARMAN_EXACT_MAX_N {
        let counts = s_distribution(n);
        let total: u64 = counts.iter().sum();
        let at_least: u64 = counts
            .iter()
            .enumerate()
            .filter(|(s, _)| *s as f64 >= is)
            .map(|(_, c)| *c)
            .sum();
        let k = if lower_tail {
            total - at_least
        } else {
            at_least
        };
        return k as f64 / total as f64;
    }
    // Edgeworth series with AS 89's coefficients.
    const C: [f64; 12] = [
        0.2274, 0.2531, 0.1745, 0.0758, 0.1033, 0.3932, 0.0879, 0.0151, 0.0072, 0.0831, 0.0131,
        4.6e-4,
    ];
    let b = 1.0 / nf;
    // rho * sqrt(n - 1), approximately standard normal.
    let x = (6.0 * (is - 1.0) * b / (nf * nf - 1.0) - 1.0) * (nf - 1.0).sqrt();
    let y = x * x;
    let u = x
        * b
        * (C[0]
            + b * (C[1] + C[2] * b)
            + y * (-C[3] + b * (C[4] + C[5] * b)
                - y * b * (C[6] + C[7] * b - y * (C[8] - C[9] * b + y * b * (C[10] - C[11] * y)))));
    let corr = u / (y / 2.0).exp();
    let (plo, pup) = pnorm(x);
    let pv = if lower_tail { plo - corr } else { pup + corr };
    pv.clamp(0.0, 1.0)
}

/// Number of permutations of 1..=n with each value of S = Σ (i - π(i))², for n <= 9
/// (362 880 permutations), by Heap's algorithm updating S incrementally at each swap.
fn s_distribution(n: usize) -> Vec<u64> {
    let max_s = n * (n * n - 1) / 3;
    let mut counts = vec![0u64; max_s + 1];
    let mut perm: Vec<usize> = (0..n).collect();
    let sq = |i: usize, v: usize| (i as i64 - v as i64).pow(2);
    let mut s: i64 = 0; // identity
    counts[0] += 1;
    let mut c = vec![0usize; n];
    let mut i = 1;
    while i < n {
        if c[i] < i {
            let j = if i % 2 == 0 { 0 } else { c[i] };
            s -= sq(j, perm[j]) + sq(i, perm[i]);
            perm.swap(j, i);
            s += sq(j, perm[j]) + sq(i, perm[i]);
            // 0 <= s <= max_s for every permutation.
            if let Some(slot) = counts.get_mut(s as usize) {
                *slot += 1;
            }
            c[i] += 1;
            i = 1;
        } else {
            c[i] = 0;
            i += 1;
        }
    }
    counts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn s_distribution_is_a_distribution() {
        for n in 2..=7 {
            let c = s_distribution(n);
            let total: u64 = c.iter().sum();
            assert_eq!(total, (1..=n as u64).product::<u64>());
            // Symmetric about its mean (n³ - n) / 6; only even values occur.
            let max = c.len() - 1;
            for s in 0..=max {
                assert_eq!(c[s], c[max - s]);
                if s % 2 == 1 {
                    assert_eq!(c[s], 0);
                }
            }
        }
    }

    #[test]
    fn perfect_rank_agreement() {
        let x = [1.0, 2.0, 3.0, 4.0, 5.0];
        let y = [2.0, 4.0, 8.0, 16.0, 32.0];
        let s = spearman(&x, &y).unwrap();
        assert!((s.rho - 1.0).abs() < 1e-15);
        // Exact: only the identity has S = 0, so p = 2 / 5! = 1/60.
        assert!((s.p - 2.0 / 120.0).abs() < 1e-15);
        assert_eq!(s.method, SpearmanMethod::Exact);
    }

    #[test]
    fn refuses_bad_input() {
        assert!(
            pearson(&[1.0, 2.0], &[1.0, 2.0], 0.95)
                .unwrap_err()
                .to_string()
                .contains("at least 3")
        );
        assert!(
            pearson(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0], 0.95)
                .unwrap_err()
                .to_string()
                .contains("x = constant")
        );
        assert!(
            spearman(&[1.0, 2.0, f64::NAN], &[1.0, 2.0, 3.0])
                .unwrap_err()
                .to_string()
                .contains("x[2]")
        );
        assert!(
            spearman(&[1.0, 2.0, 3.0], &[1.0, 2.0])
                .unwrap_err()
                .to_string()
                .contains("pairs must match")
        );
    }

    #[test]
    fn average_ranks() {
        assert_eq!(
            rank_average(&[3.0, 1.0, 3.0, 2.0]),
            vec![3.5, 1.0, 3.5, 2.0]
        );
    }
}
