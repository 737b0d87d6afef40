//! Pairwise t-tests between the levels of one factor, as R's `pairwise.t.test` computes
//! them, with `p.adjust` corrections.
//!
//! - paired: `t.test(xi, xj, paired = TRUE)` for each pair of levels, observations paired by
//!   subject (R pairs by position, so its input must be sorted by subject; pairing by id is
//!   the same thing without that trap). Every subject needs every level.
//! - unpaired, pooled SD (R's default when not paired): one SD pooled over *all* groups,
//!   `sqrt(Σ s_g² (n_g - 1) / Σ (n_g - 1))`, and t on `Σ (n_g - 1)` df.
//! - unpaired, not pooled: Welch's `t.test(xi, xj)` for each pair.
//!
//! Comparisons come in R's order: the lower triangle of its p-value matrix read column by
//! column, i.e. (L1, L2), (L1, L3), ..., (L2, L3), ... for levels in the table's level order;
//! `a` is the column (earlier) level and `b` the row (later) level.

use std::collections::BTreeMap;

use dyad_kit::Error;

use super::special::pt;
use super::table::{Duplicates, LongTable};
use super::ttest::{TTestKind, t_test};
use super::{mean, variance};

/// `p.adjust` method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Adjust {
    None,
    /// min(1, m p) over the m comparisons.
    #[default]
    Bonferroni,
    /// Holm's step-down (R's default for pairwise.t.test).
    Holm,
}

impl Adjust {
    pub fn parse(s: &str) -> Result<Adjust, Error> {
        match s {
            "none" => Ok(Adjust::None),
            "bonferroni" => Ok(Adjust::Bonferroni),
            "holm" => Ok(Adjust::Holm),
            _ => Err(Error::invalid(
                "adjust",
                format!("{s:?}"),
                "must be bonferroni, holm or none",
            )),
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Adjust::None => "none",
            Adjust::Bonferroni => "bonferroni",
            Adjust::Holm => "holm",
        }
    }
}

/// R's `p.adjust(p, method)` for the methods above.
pub fn p_adjust(p: &[f64], method: Adjust) -> Vec<f64> {
    let m = p.len() as f64;
    match method {
        Adjust::None => p.to_vec(),
        Adjust::Bonferroni => p.iter().map(|v| (v * m).min(1.0)).collect(),
        Adjust::Holm => {
            // pmin(1, cummax((m - i + 1) * p[o]))[order(o)], o = order(p) (stable).
            let mut o: Vec<usize> = (0..p.len()).collect();
            o.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
            let mut out = vec![0.0; p.len()];
            let mut run = f64::NEG_INFINITY;
            for (i, &k) in o.iter().enumerate() {
                run = run.max((m - i as f64) * p[k]);
                out[k] = run.min(1.0);
            }
            out
        }
    }
}

/// One comparison of two levels.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    pub a: String,
    pub b: String,
    /// Adjusted p-value.
    pub p: f64,
    pub p_unadjusted: f64,
}

/// The result of `pairwise.t.test`.
#[derive(Debug, Clone, PartialEq)]
pub struct Pairwise {
    /// R's method string: "paired t tests", "t tests with pooled SD", "t tests with non-pooled SD".
    pub method: &'static str,
    pub adjust: Adjust,
    pub levels: Vec<String>,
    pub comparisons: Vec<Comparison>,
}

/// Pairwise t-tests over the levels of `factor`. `pool_sd` defaults to `!paired` as in R;
/// pooling with paired tests is refused as R refuses it. Each subject contributes one value
/// per level (duplicates per `dups`).
pub fn pairwise_t(
    table: &LongTable,
    factor: &str,
    paired: bool,
    pool_sd: Option<bool>,
    adjust: Adjust,
    dups: Duplicates,
) -> Result<Pairwise, Error> {
    let pool = pool_sd.unwrap_or(!paired);
    if paired && pool {
        return Err(Error::invalid(
            "pool_sd",
            "true",
            "pooling of SD is incompatible with paired tests",
        ));
    }
    let fi = table.factor_index(factor)?;
    let levels = table.levels(fi);
    if levels.len() < 2 {
        return Err(Error::invalid(
            &format!("factor {factor:?}"),
            format!("{levels:?}"),
            "need at least 2 levels to compare",
        ));
    }
    let cells = table.by_subject_and_level(fi, dups)?;
    // Per level, values in subject order.
    let mut groups: BTreeMap<&str, Vec<(&str, f64)>> = BTreeMap::new();
    for ((s, l), v) in &cells {
        groups.entry(l.as_str()).or_default().push((s.as_str(), *v));
    }
    let group = |l: &str| -> Vec<f64> {
        groups
            .get(l)
            .map(|g| g.iter().map(|(_, v)| *v).collect())
            .unwrap_or_default()
    };
    if paired {
        let subjects = table.subjects();
        if subjects.len() < 2 {
            return Err(Error::invalid(
                "subjects",
                subjects.len(),
                "paired tests need at least 2 subjects",
            ));
        }
        for s in &subjects {
            for l in &levels {
                if !cells.contains_key(&(s.clone(), l.clone())) {
                    return Err(Error::invalid(
                        "rows",
                        format!("subject {s:?} has no value at {factor}={l}"),
                        "paired tests need every subject at every level",
                    ));
                }
            }
        }
    }
    let mut raw = Vec::new();
    let mut pairs = Vec::new();
    let pooled = if pool {
        let (mut num, mut den) = (0.0, 0.0);
        for l in &levels {
            let g = group(l);
            if g.len() > 1 {
                num += variance(&g) * (g.len() - 1) as f64;
                den += (g.len() - 1) as f64;
            }
        }
        if den <= 0.0 || num.is_nan() || num <= 0.0 {
            return Err(Error::invalid(
                "value",
                "no within-group variation",
                "the pooled SD is zero or has no degrees of freedom",
            ));
        }
        Some(((num / den).sqrt(), den))
    } else {
        None
    };
    for j in 0..levels.len() {
        for i in j + 1..levels.len() {
            let (xa, xb) = (group(&levels[j]), group(&levels[i]));
            // R: compare.levels(i, j) with i the row (later level), j the column.
            let p = match pooled {
                Some((sd, df)) => {
                    let se = sd * (1.0 / xb.len() as f64 + 1.0 / xa.len() as f64).sqrt();
                    let t = (mean(&xb) - mean(&xa)) / se;
                    2.0 * pt(-t.abs(), df).0
                }
                None => {
                    let kind = if paired {
                        TTestKind::Paired
                    } else {
                        TTestKind::Welch
                    };
                    t_test(kind, &xb, &xa, 0.95)
                        .map_err(|e| {
                            Error::InvalidArgument(format!(
                                "comparison {}={} vs {}: {e}",
                                factor, levels[j], levels[i]
                            ))
                        })?
                        .p
                }
            };
            raw.push(p);
            pairs.push((levels[j].clone(), levels[i].clone()));
        }
    }
    let adj = p_adjust(&raw, adjust);
    let method = if pool {
        "t tests with pooled SD"
    } else if paired {
        "paired t tests"
    } else {
        "t tests with non-pooled SD"
    };
    Ok(Pairwise {
        method,
        adjust,
        levels,
        comparisons: pairs
            .into_iter()
            .zip(raw.iter().zip(&adj))
            .map(|((a, b), (&p_unadjusted, &p))| Comparison {
                a,
                b,
                p,
                p_unadjusted,
            })
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holm_matches_r() {
        // p.adjust(c(0.01, 0.04, 0.03, 0.2), "holm") = 0.04 0.09 0.09 0.20
        let a = p_adjust(&[0.01, 0.04, 0.03, 0.2], Adjust::Holm);
        for (x, y) in a.iter().zip([0.04, 0.09, 0.09, 0.2]) {
            assert!((x - y).abs() < 1e-15, "{a:?}");
        }
        assert_eq!(p_adjust(&[0.3, 0.6], Adjust::Bonferroni), vec![0.6, 1.0]);
    }

    #[test]
    fn paired_pooling_is_refused() {
        let t = LongTable::new(vec!["r".into()], vec![]).unwrap();
        let e = pairwise_t(
            &t,
            "r",
            true,
            Some(true),
            Adjust::Bonferroni,
            Duplicates::Refuse,
        )
        .unwrap_err();
        assert!(e.to_string().contains("incompatible"), "{e}");
    }
}
