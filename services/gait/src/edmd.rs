//! Extended dynamic mode decomposition: the finite Koopman operator K = A G^+ of thesis
//! eqs. 6.1-6.2, from lifted states Ψ(x_k) stored one row per sample.
//!
//! G = (1/M) Σ Ψ(x_k) Ψ(x_k)^T and A = (1/M) Σ Ψ(x_{k+1}) Ψ(x_k)^T over the M-1 consecutive
//! pairs. With a ridge term λ > 0 the operator is K = A (G + λI)^-1 (explicit Tikhonov
//! regularization: short windows of smooth walking data give nearly singular G); with λ = 0
//! it is the Moore-Penrose solution of the thesis.

use nalgebra::{DMatrix, DMatrixView};

/// The second-moment sums of a run of consecutive pairs, kept unnormalized so that runs can
/// be pooled (per-mode models add the statistics of every run labelled with the mode).
#[derive(Debug, Clone, PartialEq)]
pub struct PairStats {
    /// Σ Ψ(x_k) Ψ(x_k)^T.
    pub g: DMatrix<f64>,
    /// Σ Ψ(x_{k+1}) Ψ(x_k)^T.
    pub a: DMatrix<f64>,
    /// Number of pairs summed.
    pub pairs: usize,
}

impl PairStats {
    /// Empty sums for N basis functions.
    pub fn zeros(n: usize) -> PairStats {
        PairStats {
            g: DMatrix::zeros(n, n),
            a: DMatrix::zeros(n, n),
            pairs: 0,
        }
    }

    /// The sums over the pairs (k, k+1) for k in `rows` ... `rows + len - 2` of `psi`
    /// (samples by basis functions), i.e. over the `len` samples starting at `start`.
    pub fn of_run(psi: &DMatrix<f64>, start: usize, len: usize) -> PairStats {
        let n = psi.ncols();
        if len < 2 {
            return PairStats::zeros(n);
        }
        let x: DMatrixView<f64> = psi.view((start, 0), (len - 1, n));
        let y: DMatrixView<f64> = psi.view((start + 1, 0), (len - 1, n));
        PairStats {
            g: x.transpose() * x,
            a: y.transpose() * x,
            pairs: len - 1,
        }
    }

    /// Adds another run's sums.
    pub fn add(&mut self, other: &PairStats) {
        self.g += &other.g;
        self.a += &other.a;
        self.pairs += other.pairs;
    }

    /// The operator K (N x N) with ridge `lambda` on the normalized G (so λ does not depend
    /// on the number of pairs). `None` when there are no pairs or the solve fails.
    pub fn operator(&self, lambda: f64) -> Option<DMatrix<f64>> {
        if self.pairs == 0 {
            return None;
        }
        let m = self.pairs as f64;
        let g = &self.g / m;
        let a = &self.a / m;
        let n = g.nrows();
        if lambda > 0.0 {
            // K (G + λI) = A with G symmetric: solve (G + λI) K^T = A^T by Cholesky.
            let reg = g + DMatrix::identity(n, n) * lambda;
            let chol = reg.cholesky()?;
            Some(chol.solve(&a.transpose()).transpose())
        } else {
            let pinv = g.pseudo_inverse(1e-12).ok()?;
            Some(a * pinv)
        }
    }
}

/// One window's operator, flattened without its first row (the constant basis function maps
/// to itself, so that row carries nothing): (N-1)·N features, row-major.
pub fn operator_features(k: &DMatrix<f64>, out: &mut Vec<f64>) {
    for r in 1..k.nrows() {
        for c in 0..k.ncols() {
            out.push(k[(r, c)]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::basis::Basis;
    use crate::rng::Rng;

    /// x_{k+1} = M x_k + small excitation; the linear basis [1, x] must give K = [[1, 0], [0, M]]
    /// exactly when the data are noise-free and exciting.
    #[test]
    fn recovers_a_known_linear_operator() {
        let m = [[0.9, -0.2, 0.05], [0.1, 0.95, 0.0], [-0.05, 0.03, 0.8]];
        let mut rng = Rng::new(7);
        let mut x = [1.0, -0.5, 0.3];
        let mut rows = Vec::new();
        // Noise-free trajectories: restart from random points so the data span the space.
        for k in 0..400 {
            if k % 20 == 0 {
                x = [rng.normal(), rng.normal(), rng.normal()];
                // A restart breaks the chain; keep runs separate below.
            }
            rows.push(x);
            let nx = [
                m[0][0] * x[0] + m[0][1] * x[1] + m[0][2] * x[2],
                m[1][0] * x[0] + m[1][1] * x[1] + m[1][2] * x[2],
                m[2][0] * x[0] + m[2][1] * x[1] + m[2][2] * x[2],
            ];
            x = nx;
        }
        let b = Basis::LINEAR;
        let psi = DMatrix::from_fn(rows.len(), 4, |i, j| b.lift(&rows[i])[j]);
        let mut stats = PairStats::zeros(4);
        for run in 0..20 {
            stats.add(&PairStats::of_run(&psi, run * 20, 20));
        }
        for lambda in [0.0, 1e-10] {
            let k = stats.operator(lambda).unwrap();
            assert!((k[(0, 0)] - 1.0).abs() < 1e-8, "{k}");
            for c in 1..4 {
                assert!(k[(0, c)].abs() < 1e-8);
                assert!(k[(c, 0)].abs() < 1e-8);
            }
            for r in 0..3 {
                for c in 0..3 {
                    assert!(
                        (k[(r + 1, c + 1)] - m[r][c]).abs() < 1e-7,
                        "lambda {lambda}: {k}"
                    );
                }
            }
        }
    }

    #[test]
    fn ridge_shrinks_and_features_drop_the_constant_row() {
        let psi = DMatrix::from_fn(30, 3, |i, j| {
            if j == 0 {
                1.0
            } else {
                ((i * (j + 1)) as f64 * 0.3).sin()
            }
        });
        let s = PairStats::of_run(&psi, 0, 30);
        assert_eq!(s.pairs, 29);
        let k0 = s.operator(1e-9).unwrap();
        let k1 = s.operator(10.0).unwrap();
        assert!(k1.norm() < k0.norm());
        let mut f = Vec::new();
        operator_features(&k0, &mut f);
        assert_eq!(f.len(), 6);
        assert_eq!(f[0], k0[(1, 0)]);
        assert!(PairStats::zeros(3).operator(0.1).is_none());
    }
}
