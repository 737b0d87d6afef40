//! Repeated-measures ANOVA for fully within-subject designs, reporting what
//! `rstatix::anova_test(dv, wid, within)` and `ez::ezANOVA` report: for each effect DFn, DFd,
//! F, p and generalized eta squared; Mauchly's W and p for effects with more than one degree
//! of freedom; Greenhouse-Geisser and Huynh-Feldt epsilons with corrected p-values.
//!
//! Method (the univariate approach of `car::Anova` on a multivariate lm, which rstatix calls):
//! the subjects x cells matrix Y is projected onto an orthonormal contrast basis C of each
//! term (Kronecker products of normalized Helmert contrasts for the term's factors and a
//! normalized mean for the others), Z = Y C. With zbar the column means of Z and E the
//! centered cross-products of Z (car's error SSP matrix of the term):
//!
//! - SSn = n |zbar|², SSd = tr E, DFn = p (columns of C), DFd = p (n - 1),
//!   F = (SSn / DFn) / (SSd / DFd). For a complete balanced within design these are the
//!   type II and type III sums of squares alike.
//! - ges = SSn / (SSn + Σ SSd over all terms including the intercept, whose SSd is the
//!   subjects' sum of squares). rstatix sums `unique(SSd)`; two terms with bit-identical SSd
//!   do not occur in real data, so we sum them all.
//! - Greenhouse-Geisser: ε = tr(E)² / (p tr(E²)) (car's `GG`, the eigenvalue form).
//! - Huynh-Feldt: ε = (n p ε_GG - 2) / (p (n - 1 - p ε_GG)) (car's `HF` with error df n - 1).
//!   It is reported as computed, and may exceed 1; its p-value uses min(1, ε), exactly as car
//!   ("HF eps > 1 treated as 1") and rstatix print them.
//! - Mauchly: W = det E / (tr E / p)^p with the chi-square approximation and second-order
//!   correction of `stats:::mauchly.test.SSD`, as car copies it, including its use of the
//!   number of cells (not p) in the `3 * p` term of w2.
//!
//! Because C is orthonormal every quantity is basis-free and equals car's for its contrasts.
//! Sphericity rows are omitted for a term whose E is singular (fewer than p + 1 subjects),
//! as car omits them ("error SSP matrix ... singular").

use dyad_kit::Error;

use super::special::{pchisq_upper, pf_upper};
use super::table::WithinDesign;

/// One row of the ANOVA table.
#[derive(Debug, Clone, PartialEq)]
pub struct Effect {
    /// R's name: factors joined by ':' in the order given, e.g. "arm:resonance".
    pub effect: String,
    pub dfn: f64,
    pub dfd: f64,
    /// Sums of squares of the effect and of its error (rstatix `detailed = TRUE`).
    pub ssn: f64,
    pub ssd: f64,
    pub f: f64,
    pub p: f64,
    /// Generalized eta squared (all factors manipulated).
    pub ges: f64,
}

/// Mauchly's test of sphericity for one effect.
#[derive(Debug, Clone, PartialEq)]
pub struct Mauchly {
    pub effect: String,
    pub w: f64,
    pub p: f64,
}

/// Sphericity corrections for one effect.
#[derive(Debug, Clone, PartialEq)]
pub struct Sphericity {
    pub effect: String,
    pub gg_epsilon: f64,
    pub p_gg: f64,
    /// As computed: may exceed 1 (the p-value uses min(1, epsilon)).
    pub hf_epsilon: f64,
    pub p_hf: f64,
}

/// The result of a repeated-measures ANOVA.
#[derive(Debug, Clone, PartialEq)]
pub struct RmAnova {
    pub subjects: usize,
    /// Main effects in the order of the factors, then two-way interactions, and so on.
    pub effects: Vec<Effect>,
    /// Effects with DFn >= 2 whose error matrix is not singular.
    pub mauchly: Vec<Mauchly>,
    pub sphericity: Vec<Sphericity>,
}

/// Normalized Helmert contrasts: k x (k - 1), orthonormal columns orthogonal to the mean.
fn helmert(k: usize) -> Vec<Vec<f64>> {
    let mut m = vec![vec![0.0; k - 1]; k];
    for j in 1..k {
        let norm = ((j * (j + 1)) as f64).sqrt();
        for (i, row) in m.iter_mut().enumerate().take(j + 1) {
            row[j - 1] = if i < j {
                1.0 / norm
            } else {
                -(j as f64) / norm
            };
        }
    }
    m
}

/// The cells x p contrast matrix (row-major) of a term: the Kronecker product, first factor
/// leftmost (slowest), of Helmert contrasts for the term's factors and the normalized mean
/// vector for the others.
fn term_contrasts(levels: &[usize], term: &[bool]) -> (Vec<f64>, usize) {
    let parts: Vec<Vec<Vec<f64>>> = levels
        .iter()
        .zip(term)
        .map(|(&k, &inside)| {
            if inside {
                helmert(k)
            } else {
                vec![vec![1.0 / (k as f64).sqrt()]; k]
            }
        })
        .collect();
    let cells: usize = levels.iter().product();
    let p: usize = parts.iter().map(|m| m[0].len()).product();
    let mut c = vec![0.0; cells * p];
    for cell in 0..cells {
        // Decompose the cell and column indices in mixed radix, first factor slowest.
        for col in 0..p {
            let (mut rc, mut rj) = (cell, col);
            let mut v = 1.0;
            for m in parts.iter().rev() {
                let (k, q) = (m.len(), m[0].len());
                v *= m[rc % k][rj % q];
                rc /= k;
                rj /= q;
            }
            c[cell * p + col] = v;
        }
    }
    (c, p)
}

/// Cholesky factorization of a symmetric p x p matrix; `None` unless clearly positive
/// definite (every pivot above 1e-10 of the largest diagonal entry, as a rank test).
fn ln_det_spd(a: &[f64], p: usize) -> Option<f64> {
    let scale = (0..p).map(|i| a[i * p + i]).fold(0.0, f64::max);
    if scale.is_nan() || scale <= 0.0 {
        return None;
    }
    let mut l = vec![0.0; p * p];
    let mut ln_det = 0.0;
    for j in 0..p {
        let mut d = a[j * p + j];
        for k in 0..j {
            d -= l[j * p + k] * l[j * p + k];
        }
        // NaN also fails here.
        if d.is_nan() || d <= 1e-10 * scale {
            return None;
        }
        let ljj = d.sqrt();
        l[j * p + j] = ljj;
        ln_det += 2.0 * ljj.ln();
        for i in j + 1..p {
            let mut s = a[i * p + j];
            for k in 0..j {
                s -= l[i * p + k] * l[j * p + k];
            }
            l[i * p + j] = s / ljj;
        }
    }
    Some(ln_det)
}

struct TermFit {
    name: String,
    p: usize,
    ssn: f64,
    ssd: f64,
    /// The centered cross-product (error SSP) matrix, p x p.
    e: Vec<f64>,
}

fn fit_term(d: &WithinDesign, levels: &[usize], term: &[bool]) -> TermFit {
    let n = d.subjects.len();
    let cells = d.cells();
    let (c, p) = term_contrasts(levels, term);
    let mut z = vec![0.0; n * p];
    for s in 0..n {
        let y = &d.values[s * cells..(s + 1) * cells];
        for (cell, &yv) in y.iter().enumerate() {
            let row = &c[cell * p..(cell + 1) * p];
            for (zj, cj) in z[s * p..(s + 1) * p].iter_mut().zip(row) {
                *zj += yv * cj;
            }
        }
    }
    let mut zbar = vec![0.0; p];
    for s in 0..n {
        for j in 0..p {
            zbar[j] += z[s * p + j];
        }
    }
    for v in &mut zbar {
        *v /= n as f64;
    }
    let mut e = vec![0.0; p * p];
    for s in 0..n {
        for i in 0..p {
            let di = z[s * p + i] - zbar[i];
            for j in 0..=i {
                e[i * p + j] += di * (z[s * p + j] - zbar[j]);
            }
        }
    }
    for i in 0..p {
        for j in 0..i {
            e[j * p + i] = e[i * p + j];
        }
    }
    let ssn = n as f64 * zbar.iter().map(|v| v * v).sum::<f64>();
    let ssd = (0..p).map(|i| e[i * p + i]).sum();
    let name = d
        .factors
        .iter()
        .zip(term)
        .filter(|(_, inside)| **inside)
        .map(|(f, _)| f.as_str())
        .collect::<Vec<_>>()
        .join(":");
    TermFit {
        name,
        p,
        ssn,
        ssd,
        e,
    }
}

/// Every non-empty subset of k factors: by size, then lexicographically by factor index
/// (rstatix's order: main effects, then two-way interactions, ...).
fn terms(k: usize) -> Vec<Vec<bool>> {
    let mut out: Vec<Vec<usize>> = Vec::new();
    fn combos(
        start: usize,
        k: usize,
        size: usize,
        cur: &mut Vec<usize>,
        out: &mut Vec<Vec<usize>>,
    ) {
        if cur.len() == size {
            out.push(cur.clone());
            return;
        }
        for i in start..k {
            cur.push(i);
            combos(i + 1, k, size, cur, out);
            cur.pop();
        }
    }
    for size in 1..=k {
        combos(0, k, size, &mut Vec::new(), &mut out);
    }
    out.into_iter()
        .map(|c| (0..k).map(|i| c.contains(&i)).collect())
        .collect()
}

/// Runs the ANOVA on a complete within-subject design (see the module doc).
pub fn rm_anova(d: &WithinDesign) -> Result<RmAnova, Error> {
    let n = d.subjects.len();
    if n < 3 {
        return Err(Error::invalid(
            "subjects",
            n,
            "a repeated-measures ANOVA needs at least 3 subjects",
        ));
    }
    // The fields are public: re-check what `WithinDesign::from_table` guarantees, so a
    // hand-built design cannot make the contrasts below divide by zero.
    if d.factors.is_empty() || d.levels.len() != d.factors.len() {
        return Err(Error::invalid(
            "within",
            format!("{:?}", d.factors),
            "need one level list per factor",
        ));
    }
    if let Some((f, l)) = d.factors.iter().zip(&d.levels).find(|(_, l)| l.len() < 2) {
        return Err(Error::invalid(
            &format!("factor {f:?}"),
            format!("{l:?}"),
            "a factor needs at least 2 levels",
        ));
    }
    let cells = d.cells();
    if cells > super::table::MAX_CELLS || d.values.len() != n * cells {
        return Err(Error::invalid(
            "values",
            d.values.len(),
            &format!(
                "need subjects x cells values and at most {} cells",
                super::table::MAX_CELLS
            ),
        ));
    }
    let levels: Vec<usize> = d.levels.iter().map(Vec::len).collect();
    let intercept = fit_term(d, &levels, &vec![false; levels.len()]);
    let fits: Vec<TermFit> = terms(levels.len())
        .iter()
        .map(|t| fit_term(d, &levels, t))
        .collect();
    let total_error: f64 = intercept.ssd + fits.iter().map(|t| t.ssd).sum::<f64>();
    if total_error.is_nan() || total_error <= 0.0 {
        return Err(Error::invalid(
            "value",
            "constant within subjects",
            "the values do not vary; nothing to test",
        ));
    }
    let err_df = (n - 1) as f64;
    let mut out = RmAnova {
        subjects: n,
        effects: Vec::new(),
        mauchly: Vec::new(),
        sphericity: Vec::new(),
    };
    for t in &fits {
        let p = t.p as f64;
        let (dfn, dfd) = (p, p * err_df);
        let f = (t.ssn / dfn) / (t.ssd / dfd);
        let pval = pf_upper(f, dfn, dfd);
        out.effects.push(Effect {
            effect: t.name.clone(),
            dfn,
            dfd,
            ssn: t.ssn,
            ssd: t.ssd,
            f,
            p: pval,
            ges: t.ssn / (t.ssn + total_error),
        });
        if t.p < 2 {
            continue;
        }
        let Some(ln_det) = ln_det_spd(&t.e, t.p) else {
            continue;
        };
        let tr = t.ssd;
        let tr2: f64 = t.e.iter().map(|v| v * v).sum();
        let gg = tr * tr / (p * tr2);
        let hf = ((err_df + 1.0) * p * gg - 2.0) / (p * (err_df - p * gg));
        let hf_used = hf.min(1.0);
        out.sphericity.push(Sphericity {
            effect: t.name.clone(),
            gg_epsilon: gg,
            p_gg: pf_upper(f, dfn * gg, dfd * gg),
            hf_epsilon: hf,
            p_hf: pf_upper(f, dfn * hf_used, dfd * hf_used),
        });
        // Mauchly (stats:::mauchly.test.SSD via car): pp = p, and the w2 term uses the
        // number of cells.
        let pp = p;
        let log_w = ln_det - pp * (tr / pp).ln();
        let rho = 1.0 - (2.0 * pp * pp + pp + 2.0) / (6.0 * pp * err_df);
        let w2 = (pp + 2.0)
            * (pp - 1.0)
            * (pp - 2.0)
            * (2.0 * pp.powi(3) + 6.0 * pp * pp + 3.0 * cells as f64 + 2.0)
            / (288.0 * (err_df * pp * rho).powi(2));
        let z = -err_df * rho * log_w;
        let df = pp * (pp + 1.0) / 2.0 - 1.0;
        let p1 = pchisq_upper(z, df);
        let p2 = pchisq_upper(z, df + 4.0);
        out.mauchly.push(Mauchly {
            effect: t.name.clone(),
            w: log_w.exp(),
            p: p1 + w2 * (p2 - p1),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn helmert_is_orthonormal() {
        for k in 2..6 {
            let h = helmert(k);
            for a in 0..k - 1 {
                let sum: f64 = h.iter().map(|r| r[a]).sum();
                assert!(sum.abs() < 1e-15);
                for b in 0..k - 1 {
                    let dot: f64 = h.iter().map(|r| r[a] * r[b]).sum();
                    assert!((dot - if a == b { 1.0 } else { 0.0 }).abs() < 1e-15);
                }
            }
        }
    }

    #[test]
    fn term_order_matches_rstatix() {
        let names: Vec<Vec<usize>> = terms(3)
            .iter()
            .map(|t| (0..3).filter(|&i| t[i]).collect())
            .collect();
        assert_eq!(
            names,
            vec![
                vec![0],
                vec![1],
                vec![2],
                vec![0, 1],
                vec![0, 2],
                vec![1, 2],
                vec![0, 1, 2]
            ]
        );
    }

    #[test]
    fn sums_of_squares_decompose() {
        // Subjects x 3 cells; SS total around the grand mean = subjects + effect + error.
        let values = vec![1.0, 2.0, 4.0, 2.0, 2.5, 5.0, 0.5, 2.0, 3.0, 1.5, 3.5, 3.0];
        let d = WithinDesign {
            factors: vec!["r".into()],
            levels: vec![vec!["a".into(), "b".into(), "c".into()]],
            subjects: vec!["1".into(), "2".into(), "3".into(), "4".into()],
            values: values.clone(),
        };
        let a = rm_anova(&d).unwrap();
        let grand = values.iter().sum::<f64>() / 12.0;
        let total: f64 = values.iter().map(|v| (v - grand).powi(2)).sum();
        let subj: f64 = (0..4)
            .map(|s| 3.0 * (values[s * 3..s * 3 + 3].iter().sum::<f64>() / 3.0 - grand).powi(2))
            .sum();
        let e = &a.effects[0];
        assert!((subj + e.ssn + e.ssd - total).abs() < 1e-12);
        assert_eq!((e.dfn, e.dfd), (2.0, 6.0));
        assert!(
            a.sphericity[0].gg_epsilon >= 0.5 - 1e-12 && a.sphericity[0].gg_epsilon <= 1.0 + 1e-12
        );
    }

    /// Seeded random designs: results do not depend on row order or level names, and adding a
    /// constant per subject (the subject effect) changes no effect.
    #[test]
    fn seeded_invariants() {
        use crate::stats::table::{Duplicates, LongTable, Row};
        let mut rng = dyad_kit::rng::SplitMix64::new(7);
        let mut unit = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        for case in 0..20 {
            let (ka, kb, n) = (2 + case % 3, 2 + case % 2, 5 + case % 4);
            let mut rows = Vec::new();
            for s in 0..n {
                let offset = 10.0 * unit();
                for a in 0..ka {
                    for b in 0..kb {
                        rows.push(Row {
                            subject: format!("s{s}"),
                            levels: vec![format!("a{a}"), format!("b{b}")],
                            value: offset + a as f64 * 0.3 + unit(),
                        });
                    }
                }
            }
            let factors = vec!["a".to_string(), "b".to_string()];
            let run = |rows: Vec<Row>| {
                let t = LongTable::new(factors.clone(), rows).unwrap();
                rm_anova(&WithinDesign::from_table(&t, Duplicates::Refuse).unwrap()).unwrap()
            };
            let base = run(rows.clone());
            let mut shuffled = rows.clone();
            dyad_kit::rng::SplitMix64::new(case as u64).shuffle(&mut shuffled);
            let renamed: Vec<Row> = rows
                .iter()
                .map(|r| Row {
                    levels: vec![format!("z{}", r.levels[0]), r.levels[1].clone()],
                    ..r.clone()
                })
                .collect();
            let shifted: Vec<Row> = rows
                .iter()
                .map(|r| Row {
                    value: r.value + r.subject[1..].parse::<f64>().unwrap() * 3.0,
                    ..r.clone()
                })
                .collect();
            for other in [run(shuffled), run(renamed), run(shifted)] {
                for (x, y) in base.effects.iter().zip(&other.effects) {
                    assert!(
                        (x.f - y.f).abs() <= 1e-9 * x.f.abs(),
                        "case {case}: {x:?} vs {y:?}"
                    );
                    assert!((x.p - y.p).abs() <= 1e-9 * x.p.abs().max(1e-300));
                }
                for (x, y) in base.sphericity.iter().zip(&other.sphericity) {
                    assert!((x.gg_epsilon - y.gg_epsilon).abs() <= 1e-9);
                }
            }
            for s in &base.sphericity {
                let dfn = base
                    .effects
                    .iter()
                    .find(|e| e.effect == s.effect)
                    .map(|e| e.dfn)
                    .unwrap();
                // 1 / (k - 1) <= GG epsilon <= 1.
                assert!(
                    s.gg_epsilon >= 1.0 / dfn - 1e-12 && s.gg_epsilon <= 1.0 + 1e-12,
                    "{s:?}"
                );
            }
        }
    }
}
