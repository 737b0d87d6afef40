//! The first `k` bins of a long real DFT, without the rest.
//!
//! Both methods read only the bins under about 4 Hz: 481 of the 12 001 bins of a 2-minute
//! 200 Hz recording. A full real FFT computes them all. Here the series of length `n = l m`
//! (`l` even) is split into its `l` polyphase components `x_j[t] = x[t l + j]` (each of
//! length `m`). Their DFTs `Y_j` give every bin as
//!
//! ```text
//! X[k] = sum_j W^(j k) Y_j[k mod m],   W = exp(-2 pi i / n)
//! ```
//!
//! Two real components share one complex FFT, `Z_p = FFT(x_{2p} + i x_{2p+1})`, and all
//! `l / 2` of them run as one batch. Splitting each `Z_p` back into its two components and
//! substituting gives, with `V = W^2`,
//!
//! ```text
//! X[k] = a_k A[k] + b_k conj(C[k]),   a_k = (1 - i W^k) / 2,   b_k = (1 + i W^k) / 2,
//! A[k] = sum_p V^(p k) Z_p[k],        C[k] = sum_p conj(V^k)^p Z_p[m - k]
//! ```
//!
//! (`Z_p[m]` is `Z_p[0]`), two sums evaluated by Horner's rule, each pass reading one FFT
//! forward (`C` is kept in the order of `m - k`). The work is about `(n / 2) log2 m` for the
//! FFTs plus `l k` complex multiply-adds, against `(n / 2) log2(n / 2)` plus a
//! post-processing pass for the full real FFT; [`LowBand::plan`] picks `l` from a cost model
//! and declines (the caller then uses the full FFT) when the gain is small: short series,
//! odd lengths, a wide band (`k` may not exceed `m`), or no `m` made of 2, 3 and 5.
//!
//! The result is the same DFT up to rounding (the tests require 1e-12 of the largest bin;
//! the parity with numpy is 1e-9).

use std::sync::{Arc, Mutex, OnceLock};

use realfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

/// Below this length the full FFT is cheap enough.
pub const MIN_LEN: usize = 2048;
/// The cost of one combination step (a complex multiply-add per component and bin) in units
/// of one FFT butterfly point-stage, fitted to timings of rustfft and this module on the
/// benchmark machine (docs/benchmarks.md).
const COMBINE_COST: f64 = 1.5;
/// Plan only when the model promises at least this saving over the full real FFT.
const MIN_SAVING: f64 = 0.1;

static PLANNER: OnceLock<Mutex<FftPlanner<f64>>> = OnceLock::new();

fn complex_plan(m: usize) -> Arc<dyn Fft<f64>> {
    let planner = PLANNER.get_or_init(|| Mutex::new(FftPlanner::new()));
    let mut p = planner.lock().unwrap_or_else(|e| e.into_inner());
    p.plan_fft_forward(m)
}

/// Largest prime factor of `m` (m >= 1).
fn largest_prime_factor(mut m: usize) -> usize {
    let mut largest = 1;
    let mut f = 2;
    while f * f <= m {
        while m.is_multiple_of(f) {
            largest = f;
            m /= f;
        }
        f += 1;
    }
    if m > 1 { m } else { largest }
}

/// Modelled cost per point of a length-`m` complex FFT: `log2 m`, with the radix-5 passes
/// dearer than radix 2 and 3 ones (rustfft on AVX2: lengths 480, 600 and 800 run at
/// about the same speed, 500, 750 and 1000, with 5^3, about 35 % slower).
fn fft_cost(m: usize) -> f64 {
    let mut fives = 0;
    let mut r = m;
    while r.is_multiple_of(5) {
        fives += 1;
        r /= 5;
    }
    (m as f64).log2() * (1.0 + 0.1 * fives as f64)
}

/// `(l, m)` for the first `k` bins of a length-`n` real DFT, or `None` when the full FFT is
/// the better choice.
pub fn choose(n: usize, k: usize) -> Option<(usize, usize)> {
    if n < MIN_LEN || !n.is_multiple_of(2) || k == 0 {
        return None;
    }
    let half = (n / 2) as f64;
    // The full real FFT: a complex FFT of n/2 points plus a post-processing pass over them.
    let full = half * (fft_cost(n / 2) + 1.0);
    let mut best: Option<(f64, usize)> = None;
    for l in (4..=n / 16).step_by(2) {
        if !n.is_multiple_of(l) {
            continue;
        }
        let m = n / l;
        if m < 16 || m < k || largest_prime_factor(m) > 5 {
            continue;
        }
        let cost = half * fft_cost(m) + COMBINE_COST * (l * k) as f64;
        if best.is_none_or(|(c, _)| cost < c) {
            best = Some((cost, l));
        }
    }
    let (cost, l) = best?;
    (cost <= (1.0 - MIN_SAVING) * full).then_some((l, n / l))
}

/// A plan for the first `k` bins of real DFTs of length `n`.
pub struct LowBand {
    n: usize,
    l: usize,
    m: usize,
    k: usize,
    fft: Arc<dyn Fft<f64>>,
    /// `V^k = W^(2k)`, k < K, as real and imaginary parts (so the Horner loops vectorize).
    v: (Vec<f64>, Vec<f64>),
    /// `conj(V^k)` in the order of `j = m - k`, for k = K-1 down to 1.
    u: (Vec<f64>, Vec<f64>),
    /// `a_k` and `b_k`.
    a: Vec<Complex<f64>>,
    b: Vec<Complex<f64>>,
}

/// Buffers a [`LowBand`] reuses between calls (one per thread).
#[derive(Default)]
pub struct Buffers {
    z: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
    acc_a: (Vec<f64>, Vec<f64>),
    acc_c: (Vec<f64>, Vec<f64>),
}

impl LowBand {
    /// The plan for the first `k` bins of length-`n` series, when it beats the full FFT.
    pub fn plan(n: usize, k: usize) -> Option<LowBand> {
        let (l, _) = choose(n, k)?;
        LowBand::with_split(n, k, l)
    }

    /// The plan with `l` components (even, dividing `n`, with `k <= n / l`), whatever the cost
    /// model says: for tests and for measuring the model.
    pub fn with_split(n: usize, k: usize, l: usize) -> Option<LowBand> {
        if l < 2 || !l.is_multiple_of(2) || !n.is_multiple_of(l) || k == 0 || k > n / l {
            return None;
        }
        let m = n / l;
        // W^j for j < 2k, each angle from the exact integer product (no drift).
        let w = |j: usize| {
            let (s, c) = (std::f64::consts::TAU * (j % n) as f64 / n as f64).sin_cos();
            Complex::new(c, -s)
        };
        let half = Complex::new(0.5, 0.0);
        let i_half = Complex::new(0.0, 0.5);
        Some(LowBand {
            n,
            l,
            m,
            k,
            fft: complex_plan(m),
            v: (0..k).map(|j| w(2 * j)).map(|c| (c.re, c.im)).unzip(),
            u: (1..k)
                .rev()
                .map(|j| w(2 * j).conj())
                .map(|c| (c.re, c.im))
                .unzip(),
            a: (0..k).map(|j| half - i_half * w(j)).collect(),
            b: (0..k).map(|j| half + i_half * w(j)).collect(),
        })
    }

    /// The polyphase split `(l, m)`.
    pub fn split(&self) -> (usize, usize) {
        (self.l, self.m)
    }

    /// The input buffer, to be filled in the plan's layout: value `x[i]` goes to the real
    /// part (i even) or imaginary part (i odd) of element `(i / 2) % (l / 2) * m + i / l`.
    /// [`load`](Self::load) does this from a plain series; a caller that already walks the
    /// samples can write it directly and call [`transform_loaded`](Self::transform_loaded).
    pub fn input<'b>(&self, b: &'b mut Buffers) -> &'b mut [Complex<f64>] {
        b.z.resize(self.l / 2 * self.m, Complex::default());
        &mut b.z
    }

    /// Copies the real series `x` (length `n`) into the plan's input layout.
    pub fn load(&self, x: &[f64], b: &mut Buffers) {
        assert_eq!(x.len(), self.n, "low-band DFT input length");
        let (l, m) = (self.l, self.m);
        // Consecutive values of x are one complex number, so row t of the (m x l/2) matrix
        // z_p[t] = x[t l + 2p] + i x[t l + 2p + 1] is x[t l .. (t + 1) l]; it is stored
        // transposed, one FFT per row of the result.
        crate::kernels::move_rows(x, 0, l, m, self.input(b));
    }

    /// Writes `X[0..k]` of the real series `x` (length `n`) into `out`.
    pub fn transform(&self, x: &[f64], b: &mut Buffers, out: &mut Vec<Complex<f64>>) {
        self.load(x, b);
        self.transform_loaded(b, out);
    }

    /// Writes `X[0..k]` of the series in the input buffer into `out` (the buffer is used up).
    pub fn transform_loaded(&self, b: &mut Buffers, out: &mut Vec<Complex<f64>>) {
        let (m, k) = (self.m, self.k);
        let pairs = self.l / 2;
        b.z.resize(pairs * m, Complex::default());
        b.scratch
            .resize(self.fft.get_inplace_scratch_len(), Complex::default());
        self.fft.process_with_scratch(&mut b.z, &mut b.scratch);

        for (acc, len) in [(&mut b.acc_a, k), (&mut b.acc_c, k - 1)] {
            for part in [&mut acc.0, &mut acc.1] {
                part.clear();
                part.resize(len, 0.0);
            }
        }
        // Horner over the pairs, last first.
        let lo = m - (k - 1);
        for p in (0..pairs).rev() {
            let z = &b.z[p * m..(p + 1) * m];
            horner_step(&mut b.acc_a, &self.v, &z[..k]);
            horner_step(&mut b.acc_c, &self.u, &z[lo..]);
        }
        let (ar, ai) = (&b.acc_a.0, &b.acc_a.1);
        let (cr, ci) = (&b.acc_c.0, &b.acc_c.1);
        out.clear();
        // k = 0: C[0] = A[0] (both sum Z_p[0]).
        let a0 = Complex::new(ar[0], ai[0]);
        out.push(self.a[0] * a0 + self.b[0] * a0.conj());
        out.extend((1..k).map(|j| {
            let c = Complex::new(cr[k - 1 - j], -ci[k - 1 - j]);
            self.a[j] * Complex::new(ar[j], ai[j]) + self.b[j] * c
        }));
    }
}

/// `acc = acc * v + z`, element by element (`acc` and `v` as real and imaginary parts).
#[inline]
fn horner_step(acc: &mut (Vec<f64>, Vec<f64>), v: &(Vec<f64>, Vec<f64>), z: &[Complex<f64>]) {
    let n = acc.0.len().min(z.len());
    let (ar, ai) = (&mut acc.0[..n], &mut acc.1[..n]);
    let (vr, vi, z) = (&v.0[..n], &v.1[..n], &z[..n]);
    for i in 0..n {
        let (x, y) = (ar[i], ai[i]);
        ar[i] = x * vr[i] - y * vi[i] + z[i].re;
        ai[i] = x * vi[i] + y * vr[i] + z[i].im;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use realfft::RealFftPlanner;

    fn signal(n: usize, seed: u64) -> Vec<f64> {
        let mut r = dyad_kit::rng::SplitMix64::new(seed);
        (0..n)
            .map(|i| {
                let t = i as f64 / 200.0;
                let u = (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
                2.0 * (std::f64::consts::TAU * 1.5 * t).sin() + 5.0 + u - 0.5
            })
            .collect()
    }

    fn full(x: &[f64]) -> Vec<Complex<f64>> {
        let plan = RealFftPlanner::<f64>::new().plan_fft_forward(x.len());
        let mut input = x.to_vec();
        let mut out = plan.make_output_vec();
        plan.process(&mut input, &mut out).unwrap();
        out
    }

    #[test]
    fn matches_the_full_fft() {
        for (n, k) in [
            (24_000, 481),
            (24_000, 459),
            (12_000, 241),
            (6_000, 200),
            (4096, 100),
        ] {
            let plan = LowBand::plan(n, k).unwrap_or_else(|| panic!("no plan for {n}, {k}"));
            let x = signal(n, n as u64 + k as u64);
            let want = full(&x);
            let mut got = Vec::new();
            let mut b = Buffers::default();
            plan.transform(&x, &mut b, &mut got);
            assert_eq!(got.len(), k);
            let scale = want.iter().map(|c| c.norm()).fold(0.0, f64::max);
            for (bin, (g, w)) in got.iter().zip(&want).enumerate() {
                let err = (g - w).norm();
                assert!(
                    err <= 1e-12 * scale,
                    "n {n} bin {bin}: {g} vs {w} (split {:?})",
                    plan.split()
                );
            }
            // Buffers are reused: a second series gives its own answer.
            let y: Vec<f64> = x.iter().rev().copied().collect();
            plan.transform(&y, &mut b, &mut got);
            let want = full(&y);
            assert!((got[7] - want[7]).norm() <= 1e-12 * scale);
        }
    }

    /// Every split the plan allows, on lengths of studies' trials (30 s to 5 min at 50 to
    /// 500 Hz) and bands from one bin to the widest allowed: the same bins as the full FFT.
    #[test]
    fn every_allowed_split_matches_the_full_fft() {
        let mut checked = 0;
        for n in [
            2048, 3000, 6000, 9000, 12_000, 24_000, 30_000, 48_000, 150_000,
        ] {
            let x = signal(n, n as u64);
            let want = full(&x);
            let scale = want.iter().map(|c| c.norm()).fold(0.0, f64::max);
            for l in [2, 4, 6, 8, 10, 16, 30, 40, 50, 64, 100] {
                for k in [1, 2, 17, 121, 481, 1201] {
                    let Some(plan) = LowBand::with_split(n, k, l) else {
                        continue;
                    };
                    let mut got = Vec::new();
                    plan.transform(&x, &mut Buffers::default(), &mut got);
                    assert_eq!(got.len(), k);
                    for (bin, (g, w)) in got.iter().zip(&want).enumerate() {
                        assert!(
                            (g - w).norm() <= 1e-12 * scale,
                            "n {n} l {l} k {k} bin {bin}: {g} vs {w}"
                        );
                    }
                    checked += 1;
                }
            }
        }
        assert!(checked > 150, "{checked} splits checked");
        // What the plan refuses: odd l, l not dividing n, more bins than a component's length.
        assert!(LowBand::with_split(24_000, 481, 3).is_none());
        assert!(LowBand::with_split(24_000, 481, 7).is_none());
        assert!(LowBand::with_split(24_000, 481, 100).is_none());
        assert!(LowBand::with_split(24_000, 0, 30).is_none());
    }

    #[test]
    fn declines_where_the_full_fft_is_as_good() {
        assert!(choose(600, 121).is_none(), "short");
        assert!(choose(24_001, 481).is_none(), "odd length");
        assert!(choose(24_000, 6000).is_none(), "wide band");
        // 2 * 7919: no length of small primes.
        assert!(choose(2 * 7919 * 2, 100).is_none(), "no smooth split");
        assert!(choose(24_000, 481).is_some());
    }
}
