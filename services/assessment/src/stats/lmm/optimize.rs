//! A bounded Nelder-Mead simplex minimizer, derivative-free, for the profiled deviance of a
//! mixed model (lme4 uses BOBYQA; any derivative-free bounded method reaches the same
//! optimum of this smooth, low-dimensional function, to the tolerances below).
//!
//! Bounds are handled by projection: every trial point is clamped into the box, so the
//! simplex can settle on a face of it (a variance parameter at zero, a singular fit).
//! Coefficients are the dimension-adaptive ones of Gao and Han (2012), which keep the
//! method from stalling in 5 to 20 dimensions. After the simplex converges the search is
//! restarted from the best point with a fresh simplex, until a restart no longer improves
//! the value: a converged simplex can be degenerate (flat along a face), and a restart is
//! the standard remedy.

/// What a minimization found.
#[derive(Debug, Clone, PartialEq)]
pub struct Minimum {
    pub x: Vec<f64>,
    pub f: f64,
    /// Objective evaluations used.
    pub evaluations: usize,
    /// Whether the tolerances were met before the evaluation budget ran out.
    pub converged: bool,
}

/// Tolerances and budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Converged when the simplex's values differ by at most `f_abs + f_rel |f|` ...
    pub f_abs: f64,
    pub f_rel: f64,
    /// ... and its vertices lie within `x_abs` of the best one in every coordinate.
    pub x_abs: f64,
    /// Relative size of a (re)started simplex's edges (at least `initial_step` absolute).
    pub initial_step: f64,
    pub max_evaluations: usize,
    pub max_restarts: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            f_abs: 1e-13,
            f_rel: 1e-15,
            x_abs: 1e-10,
            initial_step: 0.25,
            max_evaluations: 200_000,
            max_restarts: 12,
        }
    }
}

fn clamp(x: &mut [f64], lower: &[f64], upper: &[f64]) {
    for ((v, lo), hi) in x.iter_mut().zip(lower).zip(upper) {
        *v = v.clamp(*lo, *hi);
    }
}

/// Minimizes `f` over the box `[lower, upper]` from `x0` (clamped into the box). `f` may
/// return infinity or NaN for points it cannot evaluate; they are never accepted.
pub fn minimize(
    mut f: impl FnMut(&[f64]) -> f64,
    x0: &[f64],
    lower: &[f64],
    upper: &[f64],
    s: Settings,
) -> Minimum {
    let n = x0.len();
    let mut evals = 0usize;
    let mut eval = |x: &[f64], evals: &mut usize| {
        *evals += 1;
        let v = f(x);
        if v.is_nan() { f64::INFINITY } else { v }
    };
    let mut best: Vec<f64> = x0.to_vec();
    clamp(&mut best, lower, upper);
    let mut fbest = eval(&best, &mut evals);
    if n == 0 {
        return Minimum {
            x: best,
            f: fbest,
            evaluations: evals,
            converged: true,
        };
    }
    let nf = n as f64;
    // Gao and Han's adaptive coefficients: reflection, expansion, contraction, shrink.
    let (alpha, beta, gamma, delta) = (1.0, 1.0 + 2.0 / nf, 0.75 - 0.5 / nf, 1.0 - 1.0 / nf);
    let mut converged = false;
    let mut restarts = 0usize;
    let mut step_scale = 1.0;
    loop {
        // A fresh simplex at the best point: one vertex moved along each axis, inward
        // when the outward step would leave the box.
        let mut pts: Vec<Vec<f64>> = vec![best.clone()];
        let mut vals: Vec<f64> = vec![fbest];
        for i in 0..n {
            let mut p = best.clone();
            let h = step_scale * s.initial_step * best[i].abs().max(1.0);
            p[i] = if best[i] + h <= upper[i] {
                best[i] + h
            } else {
                best[i] - h
            };
            clamp(&mut p, lower, upper);
            vals.push(eval(&p, &mut evals));
            pts.push(p);
        }
        let mut simplex_converged = false;
        while evals < s.max_evaluations {
            // Order the vertices by value.
            let mut order: Vec<usize> = (0..=n).collect();
            order.sort_by(|&a, &b| vals[a].total_cmp(&vals[b]));
            pts = order.iter().map(|&i| pts[i].clone()).collect();
            vals = order.iter().map(|&i| vals[i]).collect();
            let spread_f = vals[n] - vals[0];
            let spread_x = pts[1..]
                .iter()
                .flat_map(|p| p.iter().zip(&pts[0]).map(|(a, b)| (a - b).abs()))
                .fold(0.0, f64::max);
            if spread_f.is_finite()
                && spread_f <= s.f_abs + s.f_rel * vals[0].abs()
                && spread_x <= s.x_abs
            {
                simplex_converged = true;
                break;
            }
            let centroid: Vec<f64> = (0..n)
                .map(|j| pts[..n].iter().map(|p| p[j]).sum::<f64>() / nf)
                .collect();
            let along = |t: f64| -> Vec<f64> {
                let mut p: Vec<f64> = centroid
                    .iter()
                    .zip(&pts[n])
                    .map(|(c, w)| c + t * (c - w))
                    .collect();
                clamp(&mut p, lower, upper);
                p
            };
            let xr = along(alpha);
            let fr = eval(&xr, &mut evals);
            if fr < vals[0] {
                let xe = along(alpha * beta);
                let fe = eval(&xe, &mut evals);
                if fe < fr {
                    pts[n] = xe;
                    vals[n] = fe;
                } else {
                    pts[n] = xr;
                    vals[n] = fr;
                }
                continue;
            }
            if fr < vals[n - 1] {
                pts[n] = xr;
                vals[n] = fr;
                continue;
            }
            // Contract: outside when the reflection beat the worst vertex, else inside.
            let (xc, fc) = if fr < vals[n] {
                let xc = along(alpha * gamma);
                let fc = eval(&xc, &mut evals);
                (xc, fc)
            } else {
                let xc = along(-gamma);
                let fc = eval(&xc, &mut evals);
                (xc, fc)
            };
            if fc < vals[n].min(fr) {
                pts[n] = xc;
                vals[n] = fc;
                continue;
            }
            // Shrink towards the best vertex.
            for i in 1..=n {
                let mut p: Vec<f64> = pts[0]
                    .iter()
                    .zip(&pts[i])
                    .map(|(b, x)| b + delta * (x - b))
                    .collect();
                clamp(&mut p, lower, upper);
                vals[i] = eval(&p, &mut evals);
                pts[i] = p;
            }
        }
        let (ib, fb) =
            vals.iter().enumerate().fold(
                (0, f64::INFINITY),
                |acc, (i, &v)| if v < acc.1 { (i, v) } else { acc },
            );
        let improved = fbest - fb;
        if fb <= fbest {
            best = pts[ib].clone();
            fbest = fb;
        }
        if !simplex_converged || evals >= s.max_evaluations {
            break;
        }
        // Converged: stop when the restart did not find anything better (beyond the
        // tolerance), else restart with a smaller simplex around the new best point.
        if restarts > 0 && improved <= s.f_abs + s.f_rel * fbest.abs() {
            converged = true;
            break;
        }
        restarts += 1;
        if restarts > s.max_restarts {
            converged = true;
            break;
        }
        step_scale = (step_scale * 0.5).max(1e-3);
    }
    Minimum {
        x: best,
        f: fbest,
        evaluations: evals,
        converged,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const INF: f64 = f64::INFINITY;

    #[test]
    fn finds_the_rosenbrock_minimum() {
        let rosen = |x: &[f64]| {
            (0..x.len() - 1)
                .map(|i| 100.0 * (x[i + 1] - x[i] * x[i]).powi(2) + (1.0 - x[i]).powi(2))
                .sum::<f64>()
        };
        let n = 4;
        let m = minimize(
            rosen,
            &vec![-1.2; n],
            &vec![-INF; n],
            &vec![INF; n],
            Settings::default(),
        );
        assert!(m.converged, "{m:?}");
        for v in &m.x {
            assert!((v - 1.0).abs() < 1e-6, "{m:?}");
        }
    }

    #[test]
    fn stops_on_an_active_bound() {
        // Minimum of the unconstrained quadratic at (-1, 2); the box holds x >= 0, so the
        // bounded minimum is (0, 2) with value 1.
        let q = |x: &[f64]| (x[0] + 1.0).powi(2) + (x[1] - 2.0).powi(2);
        let m = minimize(
            q,
            &[1.0, 1.0],
            &[0.0, -INF],
            &[INF, INF],
            Settings::default(),
        );
        assert_eq!(m.x[0], 0.0, "{m:?}");
        assert!((m.x[1] - 2.0).abs() < 1e-8, "{m:?}");
        assert!((m.f - 1.0).abs() < 1e-12);
    }

    #[test]
    fn never_accepts_nan_and_honours_the_budget() {
        let f = |x: &[f64]| {
            if x[0] < 0.5 {
                f64::NAN
            } else {
                (x[0] - 0.7).powi(2)
            }
        };
        let m = minimize(f, &[2.0], &[-INF], &[INF], Settings::default());
        assert!((m.x[0] - 0.7).abs() < 1e-8, "{m:?}");
        let s = Settings {
            max_evaluations: 10,
            ..Settings::default()
        };
        let m = minimize(|x| x[0] * x[0], &[3.0], &[-INF], &[INF], s);
        assert!(!m.converged);
        assert!(m.evaluations <= 12);
    }
}
