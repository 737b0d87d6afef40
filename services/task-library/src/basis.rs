//! The cosine basis of the ergodic metric on a box-shaped state space (SPEC section 5,
//! thesis eq. 5.1 with the normalization made exact).
//!
//! `F_k(x) = (1/h_k) prod_i cos(k_i pi (x_i - lo_i) / L_i)` with
//! `h_k = sqrt(prod_i L_i * (1 if k_i = 0 else 1/2))`, so `int F_k^2 dx = 1` over the box, and
//! the weights `Lambda_k = (1 + |k|^2)^(-(n+1)/2)` (eq. 5.5).
//!
//! Multi-indices are enumerated row-major: the first dimension varies slowest, so index
//! `j = sum_i k_i (K+1)^(n-1-i)`. Every vector of coefficients in this crate uses that order.

use dyad_kit::{Error, Result};

/// Largest number of coefficients `(K+1)^n` a basis may have: a definition of this size is
/// 8 MiB of f64, and every sample of a trajectory costs one evaluation per coefficient.
pub const MAX_COEFFICIENTS: usize = 1 << 20;

/// Largest number of dimensions of a state space.
pub const MAX_DIMENSIONS: usize = 8;

/// A box-shaped state space: per dimension its bounds and whether it wraps (an angle).
#[derive(Debug, Clone, PartialEq)]
pub struct Domain {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    /// A wrapping dimension maps every value into `[lo, hi)` modulo `L` (angles).
    pub wraps: Vec<bool>,
}

impl Domain {
    /// Checks the bounds: at least one dimension, finite, `lo < hi`, one flag per dimension.
    pub fn new(lo: Vec<f64>, hi: Vec<f64>, wraps: Vec<bool>) -> Result<Domain> {
        if lo.is_empty() || lo.len() > MAX_DIMENSIONS {
            return Err(Error::invalid(
                "dimensions",
                lo.len(),
                &format!("a state space has 1 to {MAX_DIMENSIONS} dimensions"),
            ));
        }
        if hi.len() != lo.len() || wraps.len() != lo.len() {
            return Err(Error::invalid(
                "bounds",
                format!(
                    "{} lower, {} upper, {} wrap flags",
                    lo.len(),
                    hi.len(),
                    wraps.len()
                ),
                "need one of each per dimension",
            ));
        }
        for (i, (&a, &b)) in lo.iter().zip(&hi).enumerate() {
            if !a.is_finite() || !b.is_finite() || a >= b {
                return Err(Error::invalid(
                    &format!("bounds[{i}]"),
                    format!("{a}:{b}"),
                    "need finite lo < hi",
                ));
            }
        }
        Ok(Domain { lo, hi, wraps })
    }

    /// A domain with no wrapping dimension.
    pub fn boxed(bounds: &[(f64, f64)]) -> Result<Domain> {
        Domain::new(
            bounds.iter().map(|b| b.0).collect(),
            bounds.iter().map(|b| b.1).collect(),
            vec![false; bounds.len()],
        )
    }

    pub fn dims(&self) -> usize {
        self.lo.len()
    }

    /// `L_i = hi_i - lo_i`.
    pub fn length(&self, i: usize) -> f64 {
        self.hi[i] - self.lo[i]
    }

    /// The volume `prod_i L_i`.
    pub fn volume(&self) -> f64 {
        (0..self.dims()).map(|i| self.length(i)).product()
    }

    /// The value of dimension `i` as the basis sees it: wrapped into `[lo, hi)` for angles,
    /// unchanged otherwise.
    pub fn wrap(&self, i: usize, v: f64) -> f64 {
        if self.wraps[i] {
            self.lo[i] + (v - self.lo[i]).rem_euclid(self.length(i))
        } else {
            v
        }
    }

    /// Whether `x` lies inside the bounds (wrapping dimensions always do).
    pub fn contains(&self, x: &[f64]) -> bool {
        x.iter()
            .enumerate()
            .all(|(i, &v)| v.is_finite() && (self.wraps[i] || (self.lo[i] <= v && v <= self.hi[i])))
    }
}

/// The basis of order `K` (`k_i = 0..=K` per dimension) on a domain.
#[derive(Debug, Clone)]
pub struct Basis {
    domain: Domain,
    order: usize,
    /// `1 / h_k`, one per coefficient.
    inv_h: Vec<f64>,
    /// `Lambda_k`, one per coefficient.
    lambda: Vec<f64>,
}

impl Basis {
    /// Refuses `K = 0` (the constant alone carries no information about a task) and bases
    /// past [`MAX_COEFFICIENTS`].
    pub fn new(domain: Domain, order: usize) -> Result<Basis> {
        if order == 0 {
            return Err(Error::invalid("order", 0, "K must be at least 1"));
        }
        let n = domain.dims();
        let count = (order as u128 + 1).checked_pow(n as u32);
        if count.is_none_or(|c| c > MAX_COEFFICIENTS as u128) {
            return Err(Error::invalid(
                "order",
                order,
                &format!("(K+1)^{n} coefficients exceed the limit of {MAX_COEFFICIENTS}; lower K"),
            ));
        }
        let count = (order + 1).pow(n as u32);
        let s = (n as f64 + 1.0) / 2.0;
        let mut inv_h = Vec::with_capacity(count);
        let mut lambda = Vec::with_capacity(count);
        let mut k = vec![0usize; n];
        for _ in 0..count {
            let mut h2 = 1.0;
            let mut k2 = 0.0;
            for (i, &ki) in k.iter().enumerate() {
                h2 *= domain.length(i) * if ki == 0 { 1.0 } else { 0.5 };
                k2 += (ki * ki) as f64;
            }
            inv_h.push(1.0 / h2.sqrt());
            lambda.push((1.0 + k2).powf(-s));
            next_index(&mut k, order);
        }
        Ok(Basis {
            domain,
            order,
            inv_h,
            lambda,
        })
    }

    pub fn domain(&self) -> &Domain {
        &self.domain
    }

    pub fn order(&self) -> usize {
        self.order
    }

    pub fn dims(&self) -> usize {
        self.domain.dims()
    }

    /// `(K+1)^n`.
    pub fn len(&self) -> usize {
        self.inv_h.len()
    }

    pub fn is_empty(&self) -> bool {
        self.inv_h.is_empty()
    }

    /// `Lambda_k` in basis order.
    pub fn lambda(&self) -> &[f64] {
        &self.lambda
    }

    /// `1/h_k` in basis order.
    pub fn inv_h(&self) -> &[f64] {
        &self.inv_h
    }

    /// The multi-index of coefficient `j`.
    pub fn index(&self, mut j: usize) -> Vec<usize> {
        let n = self.dims();
        let mut k = vec![0; n];
        for i in (0..n).rev() {
            k[i] = j % (self.order + 1);
            j /= self.order + 1;
        }
        k
    }

    /// The per-dimension cosines `cos(k pi (x_i - lo_i)/L_i)` for `k = 0..=K`, row `i` at
    /// `[i*(K+1) ..]`, and, when `sines` is given, `d/dx_i` of each of them.
    fn factors(&self, x: &[f64], cosines: &mut [f64], sines: Option<&mut [f64]>) {
        let m = self.order + 1;
        let mut sines = sines;
        for i in 0..self.dims() {
            let w = std::f64::consts::PI / self.domain.length(i);
            let u = (self.domain.wrap(i, x[i]) - self.domain.lo[i]) * w;
            // The angle-addition recurrence keeps one cos/sin pair per dimension instead of
            // K of each; its error grows like K * eps, far inside the 1e-9 the fixtures check.
            let (s1, c1) = u.sin_cos();
            let (mut c, mut s) = (1.0, 0.0);
            for k in 0..m {
                cosines[i * m + k] = c;
                if let Some(sn) = sines.as_deref_mut() {
                    sn[i * m + k] = -(k as f64) * w * s;
                }
                let (cn, sn) = (c * c1 - s * s1, s * c1 + c * s1);
                c = cn;
                s = sn;
            }
        }
    }

    /// Adds `weight * F_k(x)` to `out[k]` for every `k`.
    pub fn accumulate(&self, x: &[f64], weight: f64, out: &mut [f64], scratch: &mut Scratch) {
        let m = self.order + 1;
        scratch.ensure(self.dims() * m);
        self.factors(x, &mut scratch.cos, None);
        let n = self.dims();
        // Products of the per-dimension factors, one dimension at a time (row-major order).
        scratch.prod.clear();
        scratch.prod.push(weight);
        for i in 0..n {
            std::mem::swap(&mut scratch.prod, &mut scratch.spare);
            scratch.prod.clear();
            for &p in &scratch.spare {
                for k in 0..m {
                    scratch.prod.push(p * scratch.cos[i * m + k]);
                }
            }
        }
        for ((o, p), ih) in out.iter_mut().zip(&scratch.prod).zip(&self.inv_h) {
            *o += p * ih;
        }
    }

    /// `F_k(x)` for every `k`.
    pub fn evaluate(&self, x: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; self.len()];
        self.accumulate(x, 1.0, &mut out, &mut Scratch::default());
        out
    }

    /// `F_k(x)` into `value` and `dF_k/dx_i` into `grad[k * n + i]`.
    pub fn evaluate_with_gradient(
        &self,
        x: &[f64],
        value: &mut [f64],
        grad: &mut [f64],
        scratch: &mut Scratch,
    ) {
        let m = self.order + 1;
        let n = self.dims();
        scratch.ensure(n * m);
        self.factors(x, &mut scratch.cos, Some(&mut scratch.dcos));
        let mut k = vec![0usize; n];
        for j in 0..self.len() {
            let mut v = self.inv_h[j];
            for (i, &ki) in k.iter().enumerate() {
                v *= scratch.cos[i * m + ki];
            }
            value[j] = v;
            for i in 0..n {
                let mut g = self.inv_h[j];
                for (l, &kl) in k.iter().enumerate() {
                    g *= if l == i {
                        scratch.dcos[l * m + kl]
                    } else {
                        scratch.cos[l * m + kl]
                    };
                }
                grad[j * n + i] = g;
            }
            next_index(&mut k, self.order);
        }
    }

    /// The coefficients of the uniform density on the domain: `1/sqrt(V)` for `k = 0`, zero
    /// for every other `k` (each cosine integrates to zero over whole half periods).
    pub fn uniform(&self) -> Vec<f64> {
        let mut c = vec![0.0; self.len()];
        c[0] = 1.0 / self.domain.volume().sqrt();
        c
    }
}

/// Reusable buffers for basis evaluation, so hot loops do not allocate.
#[derive(Debug, Default, Clone)]
pub struct Scratch {
    cos: Vec<f64>,
    dcos: Vec<f64>,
    prod: Vec<f64>,
    spare: Vec<f64>,
}

impl Scratch {
    fn ensure(&mut self, len: usize) {
        if self.cos.len() < len {
            self.cos.resize(len, 0.0);
            self.dcos.resize(len, 0.0);
        }
    }
}

/// Advances a row-major multi-index (last dimension fastest).
fn next_index(k: &mut [usize], order: usize) {
    for ki in k.iter_mut().rev() {
        if *ki < order {
            *ki += 1;
            return;
        }
        *ki = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_zero_and_huge_orders_are_refused() {
        let d = Domain::boxed(&[(0.0, 1.0), (0.0, 1.0)]).unwrap();
        let e = Basis::new(d.clone(), 0).unwrap_err();
        assert!(e.to_string().starts_with("order = 0"), "{e}");
        let e = Basis::new(d, 5000).unwrap_err();
        assert!(e.to_string().contains("exceed the limit"), "{e}");
    }

    #[test]
    fn bad_bounds_are_refused() {
        let e = Domain::boxed(&[(1.0, 1.0)]).unwrap_err();
        assert_eq!(e.to_string(), "bounds[0] = 1:1: need finite lo < hi");
        assert!(Domain::boxed(&[]).is_err());
    }

    #[test]
    fn index_is_row_major() {
        let b = Basis::new(Domain::boxed(&[(0.0, 1.0), (0.0, 2.0)]).unwrap(), 3).unwrap();
        assert_eq!(b.index(0), vec![0, 0]);
        assert_eq!(b.index(1), vec![0, 1]);
        assert_eq!(b.index(4), vec![1, 0]);
        assert_eq!(b.index(15), vec![3, 3]);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let b = Basis::new(Domain::boxed(&[(-1.0, 2.0), (0.0, 0.5)]).unwrap(), 4).unwrap();
        let x = [0.3, 0.17];
        let mut v = vec![0.0; b.len()];
        let mut g = vec![0.0; b.len() * 2];
        b.evaluate_with_gradient(&x, &mut v, &mut g, &mut Scratch::default());
        for (a, e) in v.iter().zip(b.evaluate(&x)) {
            assert!((a - e).abs() < 1e-12);
        }
        for i in 0..2 {
            let h = 1e-6;
            let mut xp = x;
            let mut xm = x;
            xp[i] += h;
            xm[i] -= h;
            let (fp, fm) = (b.evaluate(&xp), b.evaluate(&xm));
            for j in 0..b.len() {
                let fd = (fp[j] - fm[j]) / (2.0 * h);
                assert!(
                    (fd - g[j * 2 + i]).abs() < 1e-6,
                    "k {j} dim {i}: {fd} vs {}",
                    g[j * 2 + i]
                );
            }
        }
    }
}
