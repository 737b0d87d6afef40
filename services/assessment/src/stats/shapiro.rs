//! The Shapiro-Wilk test of normality as R's `shapiro.test` computes it: Royston's
//! approximations (Royston 1992, "Approximating the Shapiro-Wilk W-test for non-normality";
//! Royston 1995, algorithm AS R94) for 3 <= n <= 5000. The thesis checks every test's
//! normality assumption with it (§3.4).
//!
//! The coefficients a_i: m_i = Phi^-1((i - 3/8) / (n + 1/4)) are Blom's approximations to
//! the expected normal order statistics; the two largest coefficients come from Royston's
//! polynomials in u = 1/sqrt(n), the rest are the m_i rescaled so that sum a_i^2 = 1. W is
//! the squared correlation of the sorted sample with the coefficients, computed as
//! 1 - (1 - W) from centred, range-scaled values so that W close to 1 keeps its digits. The
//! p-value: exact for n = 3; otherwise log(1 - W) (or a transform of it for n <= 11) is
//! approximately normal with mean and sd given by Royston's polynomials in n or log n.

use dyad_kit::Error;

use super::special::{pnorm, qnorm};

/// Smallest and largest sample R accepts.
pub const MIN_N: usize = 3;
pub const MAX_N: usize = 5000;

/// The test's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapiroWilk {
    pub n: usize,
    pub w: f64,
    pub p: f64,
}

/// c[0] + c[1] x + c[2] x^2 + ..., by Horner's rule.
fn poly(c: &[f64], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &ci| acc * x + ci)
}

// Royston's (1992, 1995) polynomial coefficients.
// The largest coefficient a_n and the second largest a_{n-1}, in u = 1/sqrt(n).
const C1: [f64; 6] = [0.0, 0.221157, -0.147981, -2.07119, 4.434685, -2.706056];
const C2: [f64; 6] = [0.0, 0.042981, -0.293762, -1.752461, 5.682633, -3.582633];
// n <= 11: gamma in n, then the mean and log sd of -log(gamma - log(1 - W)) in n.
const G: [f64; 2] = [-2.273, 0.459];
const C3: [f64; 4] = [0.544, -0.39978, 0.025054, -6.714e-4];
const C4: [f64; 4] = [1.3822, -0.77857, 0.062767, -0.0020322];
// n >= 12: the mean and log sd of log(1 - W), in log n.
const C5: [f64; 4] = [-1.5861, -0.31082, -0.083751, 0.0038915];
const C6: [f64; 3] = [-0.4803, -0.082676, 0.0030302];

/// The coefficients a_1 >= a_2 >= ... of the n/2 largest order statistics (the smallest
/// ones get the negatives; the middle one of an odd sample gets 0).
pub fn coefficients(n: usize) -> Vec<f64> {
    let half = n / 2;
    if n == 3 {
        return vec![std::f64::consts::FRAC_1_SQRT_2];
    }
    let nf = n as f64;
    // Blom's scores of the largest half, largest first: -Phi^-1((i - 3/8) / (n + 1/4)).
    let m: Vec<f64> = (1..=half)
        .map(|i| -qnorm((i as f64 - 0.375) / (nf + 0.25)))
        .collect();
    let sum_m2 = 2.0 * m.iter().map(|v| v * v).sum::<f64>();
    let norm = sum_m2.sqrt();
    let u = 1.0 / nf.sqrt();
    let a1 = poly(&C1, u) + m[0] / norm;
    let mut a = vec![0.0; half];
    a[0] = a1;
    let (first_scaled, scale) = if n > 5 {
        let a2 = m[1] / norm + poly(&C2, u);
        a[1] = a2;
        let s = ((sum_m2 - 2.0 * m[0] * m[0] - 2.0 * m[1] * m[1])
            / (1.0 - 2.0 * a1 * a1 - 2.0 * a2 * a2))
            .sqrt();
        (2, s)
    } else {
        let s = ((sum_m2 - 2.0 * m[0] * m[0]) / (1.0 - 2.0 * a1 * a1)).sqrt();
        (1, s)
    };
    for i in first_scaled..half {
        a[i] = m[i] / scale;
    }
    a
}

/// The test of a sample (any order; every value finite; 3 to 5000 values, not all equal).
pub fn shapiro_wilk(x: &[f64]) -> Result<ShapiroWilk, Error> {
    super::check_finite("x", x)?;
    let n = x.len();
    if !(MIN_N..=MAX_N).contains(&n) {
        return Err(Error::invalid(
            "x",
            format!("{n} values"),
            &format!("the sample size must be between {MIN_N} and {MAX_N}"),
        ));
    }
    let mut xs = x.to_vec();
    xs.sort_by(f64::total_cmp);
    let range = xs[n - 1] - xs[0];
    if range < 1e-10 {
        return Err(Error::invalid(
            "x",
            format!("range {range:e}"),
            "all values are (nearly) identical",
        ));
    }
    let a = coefficients(n);
    // The full antisymmetric coefficient vector, in sample order (smallest first).
    let coef = |i: usize| -> f64 {
        let j = n - 1 - i;
        match i.cmp(&j) {
            std::cmp::Ordering::Less => -a[i],
            std::cmp::Ordering::Greater => a[j],
            std::cmp::Ordering::Equal => 0.0,
        }
    };
    // Squared correlation of coefficients and range-scaled values, as 1 - (1 - W).
    let mean_c = (0..n).map(coef).sum::<f64>() / n as f64;
    let mean_x = xs.iter().map(|v| v / range).sum::<f64>() / n as f64;
    let (mut scc, mut sxx, mut scx) = (0.0, 0.0, 0.0);
    for (i, v) in xs.iter().enumerate() {
        let c = coef(i) - mean_c;
        let d = v / range - mean_x;
        scc += c * c;
        sxx += d * d;
        scx += c * d;
    }
    let root = (scc * sxx).sqrt();
    let one_minus_w = (root - scx) * (root + scx) / (scc * sxx);
    let w = 1.0 - one_minus_w;
    let p = if n == 3 {
        // Exact: P = (6/pi) (asin(sqrt(W)) - asin(sqrt(3/4))), W >= 3/4.
        let p = 6.0 / std::f64::consts::PI * (w.sqrt().asin() - (0.75f64).sqrt().asin());
        p.clamp(0.0, 1.0)
    } else {
        let nf = n as f64;
        let y = one_minus_w.ln();
        let (z, mean, sd) = if n <= 11 {
            let gamma = poly(&G, nf);
            if y >= gamma {
                // Beyond the range of the transform: as R, a p-value of "zero" (1e-99).
                return Ok(ShapiroWilk { n, w, p: 1e-99 });
            }
            (-(gamma - y).ln(), poly(&C3, nf), poly(&C4, nf).exp())
        } else {
            let ln_n = nf.ln();
            (y, poly(&C5, ln_n), poly(&C6, ln_n).exp())
        };
        pnorm((z - mean) / sd).1
    };
    Ok(ShapiroWilk { n, w, p })
}

/// A cell of a table and its test.
pub type CellTest = (Vec<String>, ShapiroWilk);

/// The test of a table's values per cell of the factors `by` (of all values when `by` is
/// empty), cells in level order, the first factor varying slowest. A cell whose values R
/// would refuse (fewer than 3, all equal) is refused by its levels.
pub fn by_cells(table: &super::table::LongTable, by: &[String]) -> Result<Vec<CellTest>, Error> {
    let idx = by
        .iter()
        .map(|f| table.factor_index(f))
        .collect::<Result<Vec<_>, _>>()?;
    let mut cells: std::collections::BTreeMap<Vec<usize>, Vec<f64>> = Default::default();
    let levels: Vec<Vec<String>> = idx.iter().map(|&i| table.levels(i)).collect();
    for r in table.rows() {
        let key = idx
            .iter()
            .zip(&levels)
            .map(|(&i, ls)| ls.iter().position(|l| *l == r.levels[i]).unwrap_or(0))
            .collect();
        cells.entry(key).or_default().push(r.value);
    }
    cells
        .into_iter()
        .map(|(key, x)| {
            let names: Vec<String> = key
                .iter()
                .zip(&levels)
                .map(|(&k, ls)| ls[k].clone())
                .collect();
            let t = shapiro_wilk(&x).map_err(|e| match e {
                Error::InvalidArgument(m) if !by.is_empty() => {
                    Error::InvalidArgument(format!("cell {by:?} = {names:?}: {m}"))
                }
                other => other,
            })?;
            Ok((names, t))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_are_unit_length_and_decreasing() {
        for n in [4, 5, 6, 7, 11, 12, 50, 5000] {
            let a = coefficients(n);
            let norm2 = 2.0 * a.iter().map(|v| v * v).sum::<f64>();
            assert!((norm2 - 1.0).abs() < 1e-12, "n = {n}: {norm2}");
            assert!(a.windows(2).all(|w| w[0] > w[1]), "n = {n}");
        }
        // n = 3: the exact coefficient 1/sqrt(2).
        assert_eq!(coefficients(3), [std::f64::consts::FRAC_1_SQRT_2]);
    }

    #[test]
    fn three_equally_spaced_values_are_perfectly_normal() {
        // W = 1 and p = 1 for (1, 2, 3): the exact n = 3 formula at its upper end.
        let r = shapiro_wilk(&[3.0, 1.0, 2.0]).unwrap();
        assert!((r.w - 1.0).abs() < 1e-15, "{r:?}");
        assert!((r.p - 1.0).abs() < 1e-12, "{r:?}");
    }

    #[test]
    fn refuses_what_r_refuses() {
        assert!(shapiro_wilk(&[1.0, 2.0]).is_err());
        assert!(shapiro_wilk(&[1.0; 10]).is_err());
        assert!(shapiro_wilk(&vec![0.5; 5001]).is_err());
        let e = shapiro_wilk(&[1.0, f64::NAN, 2.0]).unwrap_err().to_string();
        assert!(e.starts_with("x[1]"), "{e}");
    }

    #[test]
    fn tests_each_cell_of_a_table() {
        use crate::stats::table::{LongTable, Row};
        let rows = (0..12)
            .map(|i| Row {
                subject: format!("s{}", i % 6),
                levels: vec![if i < 6 { "np" } else { "p" }.into()],
                value: [1.0, 2.5, 2.0, 4.0, 3.1, 7.0][i % 6] * if i < 6 { 1.0 } else { 0.5 },
            })
            .collect();
        let t = LongTable::new(vec!["arm".into()], rows).unwrap();
        let cells = by_cells(&t, &["arm".into()]).unwrap();
        assert_eq!(cells.len(), 2);
        assert_eq!(cells[0].0, ["np"]);
        // Scaling a sample leaves W and p as they are.
        assert!((cells[0].1.w - cells[1].1.w).abs() < 1e-14);
        assert_eq!(by_cells(&t, &[]).unwrap()[0].1.n, 12);
        let e = by_cells(&t, &["side".into()]).unwrap_err().to_string();
        assert!(e.contains("side"), "{e}");
    }
}
