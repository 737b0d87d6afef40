//! Study statistics over scores (SPEC §3; docs/statistics.md), matching R to its printed
//! digits: `cor.test` (Pearson, Spearman), `t.test` (paired, Welch, pooled), repeated-measures
//! ANOVA as `rstatix::anova_test` / `ez::ezANOVA` report it, `pairwise.t.test` with
//! `p.adjust`, and percentile bootstrap intervals.
//!
//! Everything here is pure and deterministic; input is a [`table::LongTable`] (subject,
//! factor levels, value) read from CSV ([`table::parse_csv`]) or built from stored scores
//! (`server::records_rows`, transport). [`cli`] is the `dyad stats` command; the gRPC mapping
//! is `server::stats`. Parity with R is tested in `tests/stats_parity.rs` against fixtures
//! written by `scripts/reference/stats_r.R`.

pub mod anova;
pub mod bootstrap;
pub mod cli;
pub mod correlation;
pub mod lmm;
pub mod object_hit;
pub mod pairwise;
pub mod shapiro;
pub mod special;
pub mod table;
pub mod ttest;

use dyad_kit::Error;

use table::{Duplicates, LongTable};
use ttest::{TTest, TTestKind};

/// Confidence level when the caller gives none (R's default).
pub const DEFAULT_CONF_LEVEL: f64 = 0.95;

/// Mean as R's `mean` computes it: the sum divided by n, then refined by the mean of the
/// residuals (R does this in long double; the refinement recovers most of that precision).
pub fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    m + x.iter().map(|v| v - m).sum::<f64>() / n
}

/// Sample variance (n - 1 denominator), two-pass, as R's `var`.
pub fn variance(x: &[f64]) -> f64 {
    let m = mean(x);
    x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() as f64 - 1.0)
}

/// Every value finite; names the first bad index.
pub fn check_finite(field: &str, x: &[f64]) -> Result<(), Error> {
    match x.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::invalid(
            &format!("{field}[{i}]"),
            x[i],
            "values must be finite (no NaN or infinity)",
        )),
    }
}

/// A confidence level strictly between 0 and 1.
pub fn check_level(level: f64) -> Result<(), Error> {
    if level > 0.0 && level < 1.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            "confidence_level",
            level,
            "must be in (0, 1)",
        ))
    }
}

/// `0` means the default confidence level.
pub fn level_or_default(level: f64) -> f64 {
    if level == 0.0 {
        DEFAULT_CONF_LEVEL
    } else {
        level
    }
}

/// Subject ids and their x and y values, in subject order.
pub type PairedValues = (Vec<String>, Vec<f64>, Vec<f64>);

/// Subjects with a value at both `level_x` and `level_y` of `factor`, and those values, for
/// paired tests, correlations across conditions and percent loss. A subject with only one of
/// the two levels is refused by name (pairing must not silently drop participants).
pub fn paired_by_subject(
    table: &LongTable,
    factor: &str,
    level_x: &str,
    level_y: &str,
    dups: Duplicates,
) -> Result<PairedValues, Error> {
    let fi = table.factor_index(factor)?;
    let levels = table.levels(fi);
    for (field, l) in [("x_level", level_x), ("y_level", level_y)] {
        if !levels.iter().any(|k| k == l) {
            return Err(Error::invalid(
                field,
                format!("{l:?}"),
                &format!("not a level of {factor:?}; levels are {levels:?}"),
            ));
        }
    }
    if level_x == level_y {
        return Err(Error::invalid(
            "y_level",
            format!("{level_y:?}"),
            "must differ from the x level",
        ));
    }
    let cells = table.by_subject_and_level(fi, dups)?;
    let (mut subjects, mut x, mut y) = (Vec::new(), Vec::new(), Vec::new());
    for s in table.subjects() {
        let a = cells.get(&(s.clone(), level_x.to_string()));
        let b = cells.get(&(s.clone(), level_y.to_string()));
        match (a, b) {
            (Some(a), Some(b)) => {
                subjects.push(s);
                x.push(*a);
                y.push(*b);
            }
            (None, _) | (_, None) => {
                let missing = if a.is_none() { level_x } else { level_y };
                return Err(Error::invalid(
                    "rows",
                    format!("subject {s:?} has no value at {factor}={missing}"),
                    "every subject needs both levels",
                ));
            }
        }
    }
    Ok((subjects, x, y))
}

/// The two levels compared: the given pair, or the factor's only two levels in order.
pub fn two_levels(
    table: &LongTable,
    factor: &str,
    given: &[String],
) -> Result<(String, String), Error> {
    let fi = table.factor_index(factor)?;
    let levels = table.levels(fi);
    match given {
        [] if levels.len() == 2 => Ok((levels[0].clone(), levels[1].clone())),
        [] => Err(Error::invalid(
            "levels",
            "[]",
            &format!(
                "factor {factor:?} has {} levels {levels:?}; name the two to compare",
                levels.len()
            ),
        )),
        [a, b] => Ok((a.clone(), b.clone())),
        other => Err(Error::invalid(
            "levels",
            format!("{other:?}"),
            "name exactly two levels",
        )),
    }
}

/// A t-test between two levels of `factor`: paired by subject, or two independent groups
/// (one value per subject and level) compared by Welch or pooled variance.
pub fn t_test_table(
    table: &LongTable,
    factor: &str,
    levels: &[String],
    kind: TTestKind,
    conf_level: f64,
    dups: Duplicates,
) -> Result<(String, String, TTest), Error> {
    let (a, b) = two_levels(table, factor, levels)?;
    let (x, y) = if kind == TTestKind::Paired {
        let (_, x, y) = paired_by_subject(table, factor, &a, &b, dups)?;
        (x, y)
    } else {
        let fi = table.factor_index(factor)?;
        let known = table.levels(fi);
        for l in [&a, &b] {
            if !known.contains(l) {
                return Err(Error::invalid(
                    "levels",
                    format!("{l:?}"),
                    &format!("not a level of {factor:?}; levels are {known:?}"),
                ));
            }
        }
        let cells = table.by_subject_and_level(fi, dups)?;
        let pick = |lv: &str| {
            cells
                .iter()
                .filter(|((_, l), _)| l == lv)
                .map(|(_, v)| *v)
                .collect::<Vec<_>>()
        };
        (pick(&a), pick(&b))
    };
    let r = ttest::t_test(kind, &x, &y, conf_level)?;
    Ok((a, b, r))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_variance() {
        assert_eq!(mean(&[1.0, 2.0, 3.0, 4.0]), 2.5);
        assert!((variance(&[1.0, 2.0, 3.0, 4.0]) - 5.0 / 3.0).abs() < 1e-15);
        assert!(
            check_finite("x", &[1.0, f64::INFINITY])
                .unwrap_err()
                .to_string()
                .starts_with("x[1]")
        );
        assert!(check_level(1.0).is_err());
    }
}
