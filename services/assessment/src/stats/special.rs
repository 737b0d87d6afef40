//! Special functions and distribution functions, written here rather than taken from a crate
//! so that the p-values match R's `pt`, `pf`, `pchisq`, `pnorm`, `qt` and `qnorm` to about
//! 1e-13 relative over the ranges study statistics use (checked against R in
//! `tests/stats_parity.rs`).
//!
//! - log-gamma: Stirling's series for x >= 10 (six correction terms), and below that the
//!   recurrence down into [0.5, 1.5] where the Taylor series of ln Γ(1 + z) in ζ(k) - 1 is
//!   used. A Lanczos sum would lose about 3e-15 absolute near x = 1 and 2 (its terms are ~10
//!   while ln Γ is ~0); this keeps the absolute error at a few ulp, and lets `ln_beta` share
//!   the Stirling correction.
//! - `ln_beta` follows the case split of R's `lbeta` (nmath/lbeta.c): when an argument is
//!   large the large log-gamma terms are cancelled analytically, so `B(a, b)` keeps its
//!   relative precision for the large degrees of freedom of t and F tests.
//! - the regularized incomplete beta `I_x(a, b)` is the classical continued fraction
//!   evaluated with the modified Lentz method (in double-double arithmetic, see `beta_cf`), on
//!   whichever side of the mean converges, and returns both tails so that small upper tails
//!   are never computed as `1 - (1 - p)`.
//! - the regularized incomplete gamma uses its power series below `a + 1` and the Legendre
//!   continued fraction (modified Lentz) above; the normal CDF is `Q(1/2, x²/2) / 2`.

use std::f64::consts::PI;

/// Machine epsilon; the continued fractions stop when a step changes the value by less.
const EPS: f64 = f64::EPSILON;
/// Lentz's guard against a zero denominator.
const TINY: f64 = 1e-300;
/// Iteration bound of every series and continued fraction. They converge in O(sqrt(max(a, b)))
/// steps; this allows shape parameters up to about 1e8 and keeps every call bounded.
const MAX_ITER: usize = 100_000;
/// ln(sqrt(2 pi)).
const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// Stirling correction `lnΓ(x) - ((x - 1/2) ln x - x + ln sqrt(2 pi))` for x >= 10
/// (R's `lgammacor`). The Bernoulli series 1/(12x) - 1/(360x³) + ... truncated after the
/// x^-11 term errs by less than the first omitted term, x^-13 / 156: 7e-16 at x = 10,
/// 4e-18 at x = 15.
fn stirling_correction(x: f64) -> f64 {
    let z = 1.0 / (x * x);
    // B_{2k} / (2k (2k-1)) for k = 1..6.
    let series = 1.0 / 12.0
        + z * (-1.0 / 360.0
            + z * (1.0 / 1260.0
                + z * (-1.0 / 1680.0 + z * (1.0 / 1188.0 + z * (-691.0 / 360360.0)))));
    series / x
}

/// Euler-Mascheroni constant.
const EULER_GAMMA: f64 = 0.577_215_664_901_532_9;

/// Coefficients `zeta(k) - 1` for k = 2..=31 of the series of ln Γ(1 + z), computed once: the
/// sum of n^-k for n = 2..49 plus the Euler-Maclaurin tail at 50 (three Bernoulli terms; the
/// first omitted term is below 2e-17 for k = 2 and smaller for larger k).
fn zeta_minus_one() -> &'static [f64; 30] {
    static Z: std::sync::OnceLock<[f64; 30]> = std::sync::OnceLock::new();
    Z.get_or_init(|| {
        let mut out = [0.0; 30];
        for (i, slot) in out.iter_mut().enumerate() {
            let k = (i + 2) as f64;
            let n = 50.0_f64;
            // Small terms first, so the sum rounds once at the end.
            let tail = n.powf(1.0 - k) / (k - 1.0) + 0.5 * n.powf(-k) + k / 12.0 * n.powf(-k - 1.0)
                - k * (k + 1.0) * (k + 2.0) / 720.0 * n.powf(-k - 3.0)
                + k * (k + 1.0) * (k + 2.0) * (k + 3.0) * (k + 4.0) / 30240.0 * n.powf(-k - 5.0);
            let mut sum = tail;
            for m in (2..50).rev() {
                sum += (m as f64).powf(-k);
            }
            *slot = sum;
        }
        out
    })
}

/// ln Γ(x) for 0.5 <= x <= 1.5 from
/// ln Γ(1 + z) = -ln(1 + z) + z (1 - γ) + Σ_{k>=2} (-1)^k (ζ(k) - 1) z^k / k
/// (Abramowitz and Stegun 6.1.41); for |z| <= 1/2 the
/// terms fall like 4^-k / k, so 30 terms reach 1e-19. Exact zero at x = 1.
fn ln_gamma_near_one(x: f64) -> f64 {
    let z = x - 1.0;
    let zm1 = zeta_minus_one();
    let mut series = 0.0;
    // Horner from the highest power down.
    for (i, c) in zm1.iter().enumerate().rev() {
        let k = (i + 2) as f64;
        let sign = if (i + 2) % 2 == 0 { 1.0 } else { -1.0 };
        series = series * z + sign * c / k;
    }
    -z.ln_1p() + z * (1.0 - EULER_GAMMA) + series * z * z
}

/// ln Γ(x) for x > 0 (NaN otherwise). Absolute error a few ulp of the larger of 1 and the
/// result, which is what `exp(ln Γ ...)` prefactors need.
pub fn ln_gamma(x: f64) -> f64 {
    if x.is_nan() || x <= 0.0 {
        return f64::NAN;
    }
    if x.is_infinite() {
        return f64::INFINITY;
    }
    if x >= 10.0 {
        return (x - 0.5) * x.ln() - x + LN_SQRT_2PI + stirling_correction(x);
    }
    if x < 0.5 {
        return ln_gamma_near_one(x + 1.0) - x.ln();
    }
    // Recur down into [0.5, 1.5]: ln Γ(x) = ln Γ(x - k) + ln((x-1) ... (x-k)). Subtracting 1 is
    // exact here and the product has at most 9 factors, so nothing cancels.
    let mut y = x;
    let mut prod = 1.0;
    while y > 1.5 {
        y -= 1.0;
        prod *= y;
    }
    ln_gamma_near_one(y) + prod.ln()
}

/// ln B(a, b) = ln Γ(a) + ln Γ(b) - ln Γ(a + b), a, b > 0, following R's `lbeta` case split.
pub fn ln_beta(a: f64, b: f64) -> f64 {
    let (p, q) = if a < b { (a, b) } else { (b, a) };
    if p.is_nan() || p <= 0.0 {
        return f64::NAN;
    }
    if p >= 10.0 {
        // Both large: the (x - 1/2) ln x - x parts cancel analytically.
        let corr = stirling_correction(p) + stirling_correction(q) - stirling_correction(p + q);
        -0.5 * q.ln()
            + LN_SQRT_2PI
            + corr
            + (p - 0.5) * (p / (p + q)).ln()
            + q * (-p / (p + q)).ln_1p()
    } else if q >= 10.0 {
        // p small, q large.
        let corr = stirling_correction(q) - stirling_correction(p + q);
        ln_gamma(p) + corr + p - p * (p + q).ln() + (q - 0.5) * (-p / (p + q)).ln_1p()
    } else {
        ln_gamma(p) + ln_gamma(q) - ln_gamma(p + q)
    }
}

/// Double-double numbers (an unevaluated sum hi + lo, ~32 significant digits), for the one
/// place that needs them: the continued fraction of I_x(a, b) near its switch point with a
/// large shape parameter, where `1 + aa d` cancels by four or more digits per step and the
/// result in plain doubles is only good to ~1e-12 (t with 1e5 df).
#[derive(Debug, Clone, Copy)]
struct Dd(f64, f64);

impl Dd {
    fn new(v: f64) -> Dd {
        Dd(v, 0.0)
    }
    fn two_sum(a: f64, b: f64) -> Dd {
        let s = a + b;
        let bb = s - a;
        Dd(s, (a - (s - bb)) + (b - bb))
    }
    fn quick(hi: f64, lo: f64) -> Dd {
        let s = hi + lo;
        Dd(s, lo - (s - hi))
    }
    fn add(self, o: Dd) -> Dd {
        let Dd(s, e) = Dd::two_sum(self.0, o.0);
        Dd::quick(s, e + self.1 + o.1)
    }
    fn neg(self) -> Dd {
        Dd(-self.0, -self.1)
    }
    fn mul(self, o: Dd) -> Dd {
        let p = self.0 * o.0;
        let e = self.0.mul_add(o.0, -p);
        Dd::quick(p, e + self.0 * o.1 + self.1 * o.0)
    }
    fn div(self, o: Dd) -> Dd {
        let q1 = self.0 / o.0;
        let r = self.add(o.mul(Dd::new(q1)).neg());
        let q2 = r.0 / o.0;
        let r = r.add(o.mul(Dd::new(q2)).neg());
        let q3 = r.0 / o.0;
        Dd::quick(q1, q2).add(Dd::new(q3))
    }
    fn guard(self) -> Dd {
        if self.0.abs() < TINY {
            Dd::new(TINY)
        } else {
            self
        }
    }
}

/// Continued fraction of I_x(a, b) (without its prefactor), modified Lentz in double-double;
/// converges fast for x < (a + 1) / (a + b + 2). `y = 1 - x`; whichever of the two is below
/// 1/2 is taken as exact and the other derived from it, so that x near 1 keeps the digits
/// its small complement carries.
fn beta_cf(a: f64, b: f64, x: f64, y: f64) -> f64 {
    let one = Dd::new(1.0);
    let xd = if y < 0.5 {
        one.add(Dd::new(y).neg())
    } else {
        Dd::new(x)
    };
    let (a_d, b_d) = (Dd::new(a), Dd::new(b));
    let qab = a_d.add(b_d);
    let qap = a_d.add(one);
    let qam = a_d.add(one.neg());
    let mut c = one;
    let mut d = one.div(one.add(qab.mul(xd).div(qap).neg()).guard());
    let mut h = d;
    for m in 1..=MAX_ITER {
        let md = Dd::new(m as f64);
        let m2 = Dd::new(2.0 * m as f64);
        // Even step: m (b - m) x / ((a - 1 + 2m) (a + 2m)).
        let aa = md
            .mul(b_d.add(md.neg()))
            .mul(xd)
            .div(qam.add(m2).mul(a_d.add(m2)));
        d = one.div(one.add(aa.mul(d)).guard());
        c = one.add(aa.div(c)).guard();
        h = h.mul(d).mul(c);
        // Odd step: -(a + m) (a + b + m) x / ((a + 2m) (a + 1 + 2m)).
        let aa = a_d
            .add(md)
            .mul(qab.add(md))
            .mul(xd)
            .div(a_d.add(m2).mul(qap.add(m2)))
            .neg();
        d = one.div(one.add(aa.mul(d)).guard());
        c = one.add(aa.div(c)).guard();
        let del = d.mul(c);
        h = h.mul(del);
        if (del.0 - 1.0).abs() + del.1.abs() <= 0.5 * EPS {
            break;
        }
    }
    h.0 + h.1
}

/// Regularized incomplete beta: returns `(I_x(a, b), 1 - I_x(a, b))`, each accurate in
/// relative terms. `y` must be `1 - x`, passed separately so callers can compute it without
/// cancellation (e.g. `t² / (df + t²)`).
pub fn beta_inc(a: f64, b: f64, x: f64, y: f64) -> (f64, f64) {
    if a.is_nan() || b.is_nan() || x.is_nan() || y.is_nan() || a <= 0.0 || b <= 0.0 {
        return (f64::NAN, f64::NAN);
    }
    if x <= 0.0 {
        return (0.0, 1.0);
    }
    if y <= 0.0 {
        return (1.0, 0.0);
    }
    // ln of x^a y^b / B(a, b); ln(1 - small) through ln_1p keeps the large-a terms exact.
    let ln_x = if x > 0.5 { (-y).ln_1p() } else { x.ln() };
    let ln_y = if y > 0.5 { (-x).ln_1p() } else { y.ln() };
    let ln_front = a * ln_x + b * ln_y - ln_beta(a, b);
    if x < (a + 1.0) / (a + b + 2.0) {
        let lower = (ln_front.exp() * beta_cf(a, b, x, y) / a).clamp(0.0, 1.0);
        (lower, 1.0 - lower)
    } else {
        let upper = (ln_front.exp() * beta_cf(b, a, y, x) / b).clamp(0.0, 1.0);
        (1.0 - upper, upper)
    }
}

/// Regularized incomplete gamma: returns `(P(a, x), Q(a, x))`, each accurate in relative
/// terms (series below a + 1, continued fraction above).
pub fn gamma_inc(a: f64, x: f64) -> (f64, f64) {
    if a.is_nan() || x.is_nan() || a <= 0.0 {
        return (f64::NAN, f64::NAN);
    }
    if x <= 0.0 {
        return (0.0, 1.0);
    }
    if x.is_infinite() {
        return (1.0, 0.0);
    }
    let ln_front = -x + a * x.ln() - ln_gamma(a);
    if x < a + 1.0 {
        let mut ap = a;
        let mut del = 1.0 / a;
        let mut sum = del;
        for _ in 0..MAX_ITER {
            ap += 1.0;
            del *= x / ap;
            sum += del;
            if del.abs() < sum.abs() * EPS {
                break;
            }
        }
        let p = (sum * ln_front.exp()).clamp(0.0, 1.0);
        (p, 1.0 - p)
    } else {
        let guard = |v: f64| if v.abs() < TINY { TINY } else { v };
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / TINY;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..=MAX_ITER {
            let i = i as f64;
            let an = -i * (i - a);
            b += 2.0;
            d = 1.0 / guard(an * d + b);
            c = guard(b + an / c);
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() <= EPS {
                break;
            }
        }
        let q = (ln_front.exp() * h).clamp(0.0, 1.0);
        (1.0 - q, q)
    }
}

/// Standard normal CDF, both tails: `(Φ(x), 1 - Φ(x))` (R `pnorm`).
pub fn pnorm(x: f64) -> (f64, f64) {
    if x.is_nan() {
        return (f64::NAN, f64::NAN);
    }
    // Q(1/2, x²/2) = P(|Z| > |x|).
    let (_, two_tail) = gamma_inc(0.5, 0.5 * x * x);
    let small = 0.5 * two_tail;
    if x < 0.0 {
        (small, 1.0 - small)
    } else {
        (1.0 - small, small)
    }
}

/// Standard normal density.
pub fn dnorm(x: f64) -> f64 {
    (-0.5 * x * x).exp() / (2.0 * PI).sqrt()
}

/// Student t CDF, both tails: `(P(T <= t), P(T > t))` for `df > 0` (R `pt`).
pub fn pt(t: f64, df: f64) -> (f64, f64) {
    if t.is_nan() || df.is_nan() || df <= 0.0 {
        return (f64::NAN, f64::NAN);
    }
    if t.is_infinite() {
        return if t > 0.0 { (1.0, 0.0) } else { (0.0, 1.0) };
    }
    let t2 = t * t;
    // P(|T| > |t|) = I_{df/(df+t²)}(df/2, 1/2).
    let (two_tail, _) = beta_inc(0.5 * df, 0.5, df / (df + t2), t2 / (df + t2));
    let small = 0.5 * two_tail;
    if t < 0.0 {
        (small, 1.0 - small)
    } else {
        (1.0 - small, small)
    }
}

/// Student t density.
pub fn dt(t: f64, df: f64) -> f64 {
    let ln_c = ln_gamma(0.5 * (df + 1.0)) - ln_gamma(0.5 * df) - 0.5 * (df * PI).ln();
    (ln_c - 0.5 * (df + 1.0) * (t * t / df).ln_1p()).exp()
}

/// Upper tail of the F distribution, `P(F > f)`, for `df1, df2 > 0` (R `pf(lower.tail = FALSE)`).
pub fn pf_upper(f: f64, df1: f64, df2: f64) -> f64 {
    if f.is_nan() || df1.is_nan() || df2.is_nan() || df1 <= 0.0 || df2 <= 0.0 {
        return f64::NAN;
    }
    if f <= 0.0 {
        return 1.0;
    }
    if f.is_infinite() {
        return 0.0;
    }
    let den = df1 * f + df2;
    // P(F > f) = I_{df2/(df1 f + df2)}(df2/2, df1/2).
    beta_inc(0.5 * df2, 0.5 * df1, df2 / den, df1 * f / den).0
}

/// Upper tail of the chi-square distribution, `P(X > x)` (R `pchisq(lower.tail = FALSE)`).
pub fn pchisq_upper(x: f64, df: f64) -> f64 {
    if x.is_nan() || df.is_nan() || df <= 0.0 {
        return f64::NAN;
    }
    gamma_inc(0.5 * df, 0.5 * x).1
}

/// Finds x with `cdf(x) = p` for an increasing `cdf` with density `pdf`, by Newton steps kept
/// inside a bracket that bisection shrinks whenever a step would leave it.
fn invert(p: f64, mut x: f64, cdf: impl Fn(f64) -> f64, pdf: impl Fn(f64) -> f64) -> f64 {
    // Bracket the root, expanding geometrically; every cdf here is below p at -1e300 and above
    // it at 1e300, so this ends.
    let mut lo = x - 1.0;
    let mut hi = x + 1.0;
    let mut step = 1.0;
    while cdf(lo) > p && lo > -1e300 {
        step *= 2.0;
        lo = x - step;
    }
    step = 1.0;
    while cdf(hi) < p && hi < 1e300 {
        step *= 2.0;
        hi = x + step;
    }
    for _ in 0..500 {
        let f = cdf(x) - p;
        if f == 0.0 {
            return x;
        }
        if f < 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        let d = pdf(x);
        let newton = x - f / d;
        let next = if d > 0.0 && newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if (next - x).abs() <= 4.0 * EPS * x.abs().max(1e-300) || hi - lo <= 4.0 * EPS * x.abs() {
            return next;
        }
        x = next;
    }
    x
}

/// Standard normal quantile (R `qnorm`), for 0 < p < 1. The lower half is solved on the lower
/// tail and the upper half by symmetry, so tail quantiles keep their precision.
pub fn qnorm(p: f64) -> f64 {
    if !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    if p == 0.0 {
        return f64::NEG_INFINITY;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    if p > 0.5 {
        return -qnorm(1.0 - p);
    }
    if p == 0.5 {
        return 0.0;
    }
    // Abramowitz and Stegun 26.2.23 as the start (error < 4.5e-4), then Newton.
    let t = (-2.0 * p.ln()).sqrt();
    let x0 = -(t
        - (2.515_517 + 0.802_853 * t + 0.010_328 * t * t)
            / (1.0 + 1.432_788 * t + 0.189_269 * t * t + 0.001_308 * t * t * t));
    invert(p, x0, |x| pnorm(x).0, dnorm)
}

/// Student t quantile (R `qt`), for 0 < p < 1 and df > 0.
pub fn qt(p: f64, df: f64) -> f64 {
    if p.is_nan() || df.is_nan() || df <= 0.0 || !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    if p == 0.0 {
        return f64::NEG_INFINITY;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    if p > 0.5 {
        return -qt(1.0 - p, df);
    }
    if p == 0.5 {
        return 0.0;
    }
    // Start from the normal quantile widened for heavy tails (Cornish-Fisher first term).
    let z = qnorm(p);
    let x0 = z + (z * z * z + z) / (4.0 * df);
    invert(p, x0, |x| pt(x, df).0, |x| dt(x, df))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-300)
    }

    #[test]
    fn log_gamma_known_values() {
        assert!(ln_gamma(1.0).abs() < 1e-15);
        assert!(ln_gamma(2.0).abs() < 1e-15);
        assert!(close(ln_gamma(0.5), 0.5 * PI.ln(), 1e-15));
        // ln(9!) = ln 362880
        assert!(close(ln_gamma(10.0), 362_880f64.ln(), 1e-15));
        assert!(close(ln_gamma(100.0), 359.134_205_369_575_4, 1e-15));
        assert!(ln_gamma(0.0).is_nan());
    }

    #[test]
    fn beta_tails_are_complementary_and_symmetric() {
        for &(a, b, x) in &[
            (2.0, 3.0, 0.3),
            (0.5, 7.5, 0.9),
            (40.0, 0.5, 0.95),
            (3.0, 3.0, 0.5),
        ] {
            let (lo, up) = beta_inc(a, b, x, 1.0 - x);
            assert!(close(lo + up, 1.0, 1e-15));
            let (lo2, up2) = beta_inc(b, a, 1.0 - x, x);
            assert!(close(lo, up2, 1e-13) && close(up, lo2, 1e-13));
        }
        // I_x(1, 1) = x.
        assert!(close(beta_inc(1.0, 1.0, 0.37, 0.63).0, 0.37, 1e-15));
    }

    #[test]
    fn normal_and_t_basics() {
        assert!(close(pnorm(0.0).0, 0.5, 1e-15));
        assert!(close(pnorm(1.959_963_984_540_054).1, 0.025, 1e-13));
        // t with 1 df is Cauchy: P(T > 1) = 1/4.
        assert!(close(pt(1.0, 1.0).1, 0.25, 1e-14));
        assert!(close(qnorm(0.975), 1.959_963_984_540_054, 1e-14));
        assert!(close(qt(0.75, 1.0), 1.0, 1e-13));
        assert_eq!(pt(f64::INFINITY, 3.0), (1.0, 0.0));
    }

    #[test]
    fn chisq_with_two_df_is_exponential() {
        for &x in &[0.1, 1.0, 7.0, 50.0] {
            assert!(close(pchisq_upper(x, 2.0), (-x / 2.0).exp(), 1e-14));
        }
    }

    /// Seeded random checks of invariants (quantile inverts the CDF, tails add to 1, the
    /// beta function is symmetric).
    #[test]
    fn seeded_invariants() {
        let mut rng = dyad_kit::rng::SplitMix64::new(20240601);
        let mut unit = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        for _ in 0..300 {
            let df = 0.5 + 200.0 * unit();
            let p = 1e-6 + (1.0 - 2e-6) * unit();
            let q = qt(p, df);
            let back = pt(q, df).0;
            assert!(close(back, p, 1e-12), "qt/pt df {df} p {p}: {back}");
            let (lo, up) = pt(10.0 * unit() - 5.0, df);
            assert!(close(lo + up, 1.0, 1e-15));
            let (a, b) = (0.1 + 50.0 * unit(), 0.1 + 50.0 * unit());
            assert!(close(ln_beta(a, b), ln_beta(b, a), 1e-15));
            let z = qnorm(p);
            assert!(close(pnorm(z).0, p, 1e-13), "qnorm p {p}");
        }
    }
}
