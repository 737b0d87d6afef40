//! Type II Wald chi-square tests of the fixed-effect terms, as `car::Anova(model,
//! type = "II")` computes them for lme4 models.
//!
//! car's method (Anova.II for mixed models): the test of a term is the Wald test of the
//! term's coefficients after the coefficients of its relatives, the terms that contain it
//! (`A:B` contains `A`), in the inner product of the coefficients' covariance V. car builds
//! the hypothesis from the conjugate complement of the relatives' columns within the
//! columns of the relatives and the term; the Wald statistic of that complement is the
//! statistic of (relatives + term) minus that of the relatives alone, because the Wald
//! statistic of a set of rows is the squared length of a projection in the V^-1 metric and
//! the two projections are orthogonal there. So, with W(S) = beta_S' V_SS^-1 beta_S:
//!   chisq(term) = W(relatives u term) - W(relatives),   df = the term's columns.
//! The intercept is not tested.

use nalgebra::{DMatrix, DVector};

use super::formula::{Formula, Term};
use crate::stats::special::pchisq_upper;

/// One row of the table.
#[derive(Debug, Clone, PartialEq)]
pub struct WaldTest {
    /// R's term label, e.g. `Arm:Loading`.
    pub term: String,
    pub chisq: f64,
    pub df: usize,
    pub p: f64,
}

/// W(S) for the coefficient indices `s`.
fn wald(beta: &DVector<f64>, v: &DMatrix<f64>, s: &[usize]) -> f64 {
    if s.is_empty() {
        return 0.0;
    }
    let b = DVector::from_iterator(s.len(), s.iter().map(|&i| beta[i]));
    let vs = DMatrix::from_fn(s.len(), s.len(), |i, j| v[(s[i], s[j])]);
    match vs.cholesky() {
        Some(c) => b.dot(&c.solve(&b)),
        None => f64::NAN,
    }
}

/// Whether `outer` contains every variable of `inner`.
fn contains(outer: &Term, inner: &Term) -> bool {
    inner.iter().all(|v| outer.contains(v))
}

/// The table, one row per fixed term in formula order. `assign[j]` is the term of
/// coefficient j (0 = intercept, t + 1 = `formula.fixed[t]`); `vcov` is the coefficients'
/// covariance.
pub fn type_ii(
    formula: &Formula,
    beta: &DVector<f64>,
    vcov: &DMatrix<f64>,
    assign: &[usize],
) -> Vec<WaldTest> {
    let cols_of = |t: usize| -> Vec<usize> {
        assign
            .iter()
            .enumerate()
            .filter(|&(_, &a)| a == t + 1)
            .map(|(j, _)| j)
            .collect()
    };
    formula
        .fixed
        .iter()
        .enumerate()
        .map(|(t, term)| {
            let mut relatives: Vec<usize> = formula
                .fixed
                .iter()
                .enumerate()
                .filter(|&(o, other)| o != t && contains(other, term))
                .flat_map(|(o, _)| cols_of(o))
                .collect();
            relatives.sort_unstable();
            let own = cols_of(t);
            let mut both = relatives.clone();
            both.extend(&own);
            both.sort_unstable();
            let chisq = (wald(beta, vcov, &both) - wald(beta, vcov, &relatives)).max(0.0);
            let df = own.len();
            WaldTest {
                term: formula.label(term),
                chisq,
                df,
                p: pchisq_upper(chisq, df as f64),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::formula::parse;
    use super::*;

    #[test]
    fn highest_order_term_is_its_own_wald_test_and_lower_ones_come_after_it() {
        let f = parse("y ~ A*B + (1|g)").unwrap();
        // Coefficients: intercept, A1, B1, A1:B1 with a correlated covariance.
        let beta = DVector::from_vec(vec![1.0, 0.5, -0.2, 0.3]);
        let v = DMatrix::from_row_slice(
            4,
            4,
            &[
                0.04, 0.001, 0.0, 0.0, //
                0.001, 0.01, 0.002, 0.003, //
                0.0, 0.002, 0.02, 0.001, //
                0.0, 0.003, 0.001, 0.015,
            ],
        );
        let t = type_ii(&f, &beta, &v, &[0, 1, 2, 3]);
        assert_eq!(t.len(), 3);
        assert_eq!(t[2].term, "A:B");
        assert!((t[2].chisq - 0.3 * 0.3 / 0.015).abs() < 1e-12);
        // A after A:B: W({A, A:B}) - W({A:B}), computed by hand with the 2x2 inverse.
        let (a, c, b) = (0.01, 0.015, 0.003);
        let det = a * c - b * b;
        let w2 = (c * 0.25 - 2.0 * b * 0.5 * 0.3 + a * 0.09) / det;
        assert!((t[0].chisq - (w2 - 0.09 / 0.015)).abs() < 1e-10);
        assert_eq!((t[0].term.as_str(), t[0].df), ("A", 1));
        assert!(t[0].p > 0.0 && t[0].p < 1.0);
    }
}
