//! Two-sided t-tests as R's `stats::t.test` computes them: paired, Welch (the default) and
//! pooled variance (`var.equal = TRUE`).

use dyad_kit::Error;

use super::special::{pt, qt};
use super::{check_finite, check_level, mean, variance};

/// Which t-test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TTestKind {
    /// `t.test(x, y, paired = TRUE)`: a one-sample test of x - y.
    Paired,
    /// `t.test(x, y)`: Welch's unequal-variance test with Satterthwaite's df.
    Welch,
    /// `t.test(x, y, var.equal = TRUE)`.
    Pooled,
}

impl TTestKind {
    pub fn as_str(self) -> &'static str {
        match self {
            TTestKind::Paired => "paired",
            TTestKind::Welch => "welch",
            TTestKind::Pooled => "pooled",
        }
    }
}

/// A t-test result, with R's names in the comments.
#[derive(Debug, Clone, PartialEq)]
pub struct TTest {
    pub kind: TTestKind,
    /// `statistic`.
    pub t: f64,
    /// `parameter` (non-integer for Welch).
    pub df: f64,
    /// `p.value`, two-sided.
    pub p: f64,
    /// `conf.int` for the mean difference.
    pub conf_int: (f64, f64),
    pub conf_level: f64,
    /// Mean of x - y (paired) or mean(x) - mean(y).
    pub mean_difference: f64,
    /// mean(x), mean(y) (for paired, of the paired observations).
    pub mean_x: f64,
    pub mean_y: f64,
    /// `stderr`.
    pub stderr: f64,
    pub n_x: usize,
    pub n_y: usize,
}

/// Runs the test of `kind` on x and y (equal lengths, paired by position, for `Paired`).
pub fn t_test(kind: TTestKind, x: &[f64], y: &[f64], conf_level: f64) -> Result<TTest, Error> {
    check_finite("x", x)?;
    check_finite("y", y)?;
    check_level(conf_level)?;
    let (mx, my) = (mean(x), mean(y));
    let (estimate, stderr, df, scale) = match kind {
        TTestKind::Paired => {
            if x.len() != y.len() {
                return Err(Error::invalid(
                    "y",
                    format!("{} values", y.len()),
                    &format!("a paired test needs as many values as x ({})", x.len()),
                ));
            }
            if x.len() < 2 {
                return Err(Error::invalid(
                    "x",
                    format!("{} pairs", x.len()),
                    "a paired t-test needs at least 2 pairs",
                ));
            }
            let d: Vec<f64> = x.iter().zip(y).map(|(a, b)| a - b).collect();
            let md = mean(&d);
            let n = d.len() as f64;
            (md, (variance(&d) / n).sqrt(), n - 1.0, md.abs())
        }
        TTestKind::Welch | TTestKind::Pooled => {
            let min = if kind == TTestKind::Welch { 2 } else { 1 };
            for (name, v) in [("x", x), ("y", y)] {
                if v.len() < min {
                    return Err(Error::invalid(
                        name,
                        format!("{} values", v.len()),
                        &format!(
                            "a {} t-test needs at least {min} values per group",
                            kind.as_str()
                        ),
                    ));
                }
            }
            let (nx, ny) = (x.len() as f64, y.len() as f64);
            let (vx, vy) = (
                if x.len() > 1 { variance(x) } else { 0.0 },
                if y.len() > 1 { variance(y) } else { 0.0 },
            );
            let (stderr, df) = if kind == TTestKind::Pooled {
                if x.len() + y.len() < 3 {
                    return Err(Error::invalid(
                        "y",
                        format!("{} values", y.len()),
                        "a pooled t-test needs at least 3 values in all",
                    ));
                }
                let df = nx + ny - 2.0;
                let v = ((nx - 1.0) * vx + (ny - 1.0) * vy) / df;
                ((v * (1.0 / nx + 1.0 / ny)).sqrt(), df)
            } else {
                let (sx, sy) = ((vx / nx).sqrt(), (vy / ny).sqrt());
                let se = (sx * sx + sy * sy).sqrt();
                (
                    se,
                    se.powi(4) / (sx.powi(4) / (nx - 1.0) + sy.powi(4) / (ny - 1.0)),
                )
            };
            (mx - my, stderr, df, mx.abs().max(my.abs()))
        }
    };
    // R refuses "data are essentially constant" with the same threshold.
    if stderr.is_nan() || stderr < 10.0 * f64::EPSILON * scale || stderr == 0.0 {
        return Err(Error::invalid(
            "x",
            "essentially constant",
            "the data do not vary enough for a t-test",
        ));
    }
    let t = estimate / stderr;
    let p = 2.0 * pt(-t.abs(), df).0;
    let q = qt(1.0 - (1.0 - conf_level) / 2.0, df);
    // R forms the interval as (t ± q) * stderr.
    let conf_int = ((t - q) * stderr, (t + q) * stderr);
    let (mean_x, mean_y) = (mx, my);
    Ok(TTest {
        kind,
        t,
        df,
        p,
        conf_int,
        conf_level,
        mean_difference: estimate,
        mean_x,
        mean_y,
        stderr,
        n_x: x.len(),
        n_y: y.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paired_equals_one_sample_of_differences() {
        let x = [5.1, 4.9, 6.2, 5.8, 6.0];
        let y = [4.0, 4.5, 5.9, 5.0, 5.1];
        let r = t_test(TTestKind::Paired, &x, &y, 0.95).unwrap();
        let d: Vec<f64> = x.iter().zip(&y).map(|(a, b)| a - b).collect();
        let se = (variance(&d) / 5.0).sqrt();
        assert!((r.t - mean(&d) / se).abs() < 1e-12);
        assert_eq!(r.df, 4.0);
        assert!(r.conf_int.0 < r.mean_difference && r.mean_difference < r.conf_int.1);
    }

    #[test]
    fn refuses_constant_and_tiny_input() {
        let e = t_test(TTestKind::Paired, &[1.0, 2.0], &[0.0, 1.0], 0.95).unwrap_err();
        assert!(e.to_string().contains("essentially constant"), "{e}");
        assert!(t_test(TTestKind::Welch, &[1.0], &[1.0, 2.0], 0.95).is_err());
        assert!(t_test(TTestKind::Paired, &[1.0, 2.0], &[1.0], 0.95).is_err());
        assert!(t_test(TTestKind::Pooled, &[1.0, 2.0], &[1.0, 3.0], 1.5).is_err());
    }
}
