//! The indicator function Φ(Ψ(x)) (thesis section 6.2.1, Algorithm 2 step 6): a multiclass
//! linear SVM, one-vs-rest, trained by dual coordinate descent on the hinge loss (Hsieh et
//! al., ICML 2008, the method behind LIBLINEAR). Written here because `linfa-svm` took 266 s
//! on 12,000 samples; this trains in milliseconds and predicts with B dot products.
//!
//! Features are standardized per column; a constant 1 is appended as the bias feature (it is
//! regularized like the weights, as in LIBLINEAR).

use crate::rng::Rng;

/// Training settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SvmParams {
    /// Penalty C on the hinge loss (> 0).
    pub c: f64,
    /// Passes over the data at most.
    pub max_epochs: usize,
    /// Stop when the projected-gradient spread of a pass falls below this.
    pub tolerance: f64,
    /// Seed of the visiting order.
    pub seed: u64,
}

impl Default for SvmParams {
    fn default() -> Self {
        SvmParams {
            c: 1.0,
            max_epochs: 200,
            tolerance: 1e-3,
            seed: 1,
        }
    }
}

/// A trained one-vs-rest linear SVM over `dim` features and `classes` classes.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearSvm {
    /// Feature means (standardization).
    pub mean: Vec<f64>,
    /// Feature scales (1 / standard deviation; 0 for constant features).
    pub inv_scale: Vec<f64>,
    /// One weight row per class: `dim` weights then the bias.
    pub weights: Vec<Vec<f64>>,
}

impl LinearSvm {
    /// Trains on `x` (rows of equal length) with labels in 0..classes. A single class gives
    /// a classifier that always answers it.
    pub fn train(x: &[Vec<f64>], y: &[usize], classes: usize, params: &SvmParams) -> LinearSvm {
        let dim = x.first().map_or(0, Vec::len);
        let n = x.len().max(1) as f64;
        let mut mean = vec![0.0; dim];
        for row in x {
            for (m, v) in mean.iter_mut().zip(row) {
                *m += v / n;
            }
        }
        let mut var = vec![0.0; dim];
        for row in x {
            for ((s, v), m) in var.iter_mut().zip(row).zip(&mean) {
                *s += (v - m) * (v - m) / n;
            }
        }
        let inv_scale: Vec<f64> = var
            .iter()
            .map(|v| if *v > 1e-24 { 1.0 / v.sqrt() } else { 0.0 })
            .collect();
        // Standardized rows with the bias feature appended.
        let z: Vec<Vec<f64>> = x
            .iter()
            .map(|row| {
                let mut r: Vec<f64> = row
                    .iter()
                    .zip(&mean)
                    .zip(&inv_scale)
                    .map(|((v, m), s)| (v - m) * s)
                    .collect();
                r.push(1.0);
                r
            })
            .collect();
        let q: Vec<f64> = z.iter().map(|r| r.iter().map(|v| v * v).sum()).collect();
        let weights = if classes <= 1 {
            let mut w = vec![0.0; dim + 1];
            w[dim] = 1.0;
            vec![w]
        } else if classes == 2 {
            // Two classes need one separating hyperplane (as LIBLINEAR does): class 1 scores
            // w·z, class 0 scores -w·z.
            let sign: Vec<f64> = y.iter().map(|&l| if l == 1 { 1.0 } else { -1.0 }).collect();
            let w = binary_dual_cd(&z, &q, &sign, params);
            vec![w.iter().map(|v| -v).collect(), w]
        } else {
            (0..classes)
                .map(|c| {
                    let sign: Vec<f64> =
                        y.iter().map(|&l| if l == c { 1.0 } else { -1.0 }).collect();
                    binary_dual_cd(&z, &q, &sign, params)
                })
                .collect()
        };
        LinearSvm {
            mean,
            inv_scale,
            weights,
        }
    }

    /// Number of classes.
    pub fn classes(&self) -> usize {
        self.weights.len()
    }

    /// The class with the largest decision value for the raw (unstandardized) features `x`.
    pub fn predict(&self, x: &[f64]) -> usize {
        let dim = self.mean.len();
        let mut best = (0, f64::NEG_INFINITY);
        for (c, w) in self.weights.iter().enumerate() {
            let mut s = w[dim];
            for i in 0..dim {
                s += w[i] * (x[i] - self.mean[i]) * self.inv_scale[i];
            }
            if s > best.1 {
                best = (c, s);
            }
        }
        best.0
    }
}

/// Dual coordinate descent for min_w ½|w|² + C Σ max(0, 1 - y_i w·z_i).
fn binary_dual_cd(z: &[Vec<f64>], q: &[f64], y: &[f64], p: &SvmParams) -> Vec<f64> {
    let n = z.len();
    let dim = z.first().map_or(0, Vec::len);
    let mut w = vec![0.0; dim];
    let mut alpha = vec![0.0; n];
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = Rng::new(p.seed);
    for _ in 0..p.max_epochs {
        // Fisher-Yates: a fresh random order each pass speeds convergence (Hsieh et al. §3.1).
        for i in (1..n).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let (mut pg_max, mut pg_min) = (f64::NEG_INFINITY, f64::INFINITY);
        for &i in &order {
            if q[i] <= 0.0 {
                continue;
            }
            let zi = &z[i];
            let g = y[i] * dot(&w, zi) - 1.0;
            let pg = if alpha[i] <= 0.0 {
                g.min(0.0)
            } else if alpha[i] >= p.c {
                g.max(0.0)
            } else {
                g
            };
            pg_max = pg_max.max(pg);
            pg_min = pg_min.min(pg);
            if pg.abs() > 1e-12 {
                let old = alpha[i];
                alpha[i] = (old - g / q[i]).clamp(0.0, p.c);
                let d = (alpha[i] - old) * y[i];
                for (wk, zk) in w.iter_mut().zip(zi) {
                    *wk += d * zk;
                }
            }
        }
        if pg_max - pg_min < p.tolerance {
            break;
        }
    }
    w
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separates_a_separable_set() {
        // Three classes around well-separated centres in 4-D, with spread.
        let mut rng = Rng::new(3);
        let centres = [
            [3.0, 0.0, 0.0, 1.0],
            [-3.0, 2.0, 0.0, 0.0],
            [0.0, -4.0, 3.0, -1.0],
        ];
        let mut x = Vec::new();
        let mut y = Vec::new();
        for k in 0..600 {
            let c = k % 3;
            x.push(
                centres[c]
                    .iter()
                    .map(|m| m + 0.5 * rng.normal())
                    .collect::<Vec<_>>(),
            );
            y.push(c);
        }
        let svm = LinearSvm::train(&x, &y, 3, &SvmParams::default());
        let wrong = x
            .iter()
            .zip(&y)
            .filter(|(r, l)| svm.predict(r) != **l)
            .count();
        assert_eq!(wrong, 0);
        assert_eq!(svm.classes(), 3);
    }

    #[test]
    fn two_classes_share_one_hyperplane() {
        let x: Vec<Vec<f64>> = (0..40).map(|i| vec![i as f64, (i % 3) as f64]).collect();
        let y: Vec<usize> = (0..40).map(|i| usize::from(i >= 20)).collect();
        let svm = LinearSvm::train(&x, &y, 2, &SvmParams::default());
        assert_eq!(
            svm.weights[0],
            svm.weights[1].iter().map(|v| -v).collect::<Vec<_>>()
        );
        assert!(x.iter().zip(&y).all(|(r, l)| svm.predict(r) == *l));
    }

    #[test]
    fn single_class_always_answers_it() {
        let svm = LinearSvm::train(&[vec![1.0], vec![2.0]], &[0, 0], 1, &SvmParams::default());
        assert_eq!(svm.predict(&[5.0]), 0);
    }
}
