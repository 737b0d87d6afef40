//! Hot loops over a trial's samples, written with four independent accumulators so they
//! pipeline (and vectorize) instead of waiting on one running sum. Summation order differs
//! from a single running sum only in the last bits, far inside the 1e-9 parity with numpy
//! (whose own sums are pairwise).

use realfft::num_complex::Complex;

const LANES: usize = 4;

/// Samples per block when several streams of a trial are read together (the masks and both
/// axes in `input::with_valid_sums`, both axes in [`sum_peak_two`]): the streams advance a
/// few cache lines at a time, a few per cent faster on the benchmark machine than
/// 512-sample blocks (see [`LOAD_BLOCK_SAMPLES`]). Both passes use the same blocks, so a
/// trial whose masks keep every sample sums in the same order as one without masks.
pub const SUM_BLOCK_SAMPLES: usize = 64;

/// `max(a, b)` for finite values as one `maxsd` (`f64::max` carries NaN handling the
/// compiler will not vectorize).
#[inline(always)]
fn fmax(a: f64, b: f64) -> f64 {
    if b > a { b } else { a }
}

/// `(sum, max |v|)` of the valid samples: `weights` are 0/1 (`None` = all valid), so the sum
/// is `sum v w` and the peak `max |v| w`.
pub fn sum_peak(values: &[f64], weights: Option<&[f64]>) -> (f64, f64) {
    let mut s = [0.0f64; LANES];
    let mut p = [0.0f64; LANES];
    match weights {
        None => {
            let mut it = values.chunks_exact(LANES);
            for c in it.by_ref() {
                for l in 0..LANES {
                    s[l] += c[l];
                    p[l] = fmax(p[l], c[l].abs());
                }
            }
            for (l, v) in it.remainder().iter().enumerate() {
                s[l] += v;
                p[l] = fmax(p[l], v.abs());
            }
        }
        Some(w) => {
            let mut it = values.chunks_exact(LANES).zip(w.chunks_exact(LANES));
            for (c, w) in it.by_ref() {
                for l in 0..LANES {
                    s[l] += c[l] * w[l];
                    p[l] = fmax(p[l], c[l].abs() * w[l]);
                }
            }
            let done = values.len() / LANES * LANES;
            for (l, (v, w)) in values[done..].iter().zip(&w[done..]).enumerate() {
                s[l] += v * w;
                p[l] = fmax(p[l], v.abs() * w);
            }
        }
    }
    (
        (s[0] + s[1]) + (s[2] + s[3]),
        fmax(fmax(p[0], p[1]), fmax(p[2], p[3])),
    )
}

/// [`sum_peak`] of two series of one length with the same weights, in one pass (two
/// streams from memory at once instead of one after the other).
pub fn sum_peak_two(values: [&[f64]; 2], weights: Option<&[f64]>) -> [(f64, f64); 2] {
    let n = values[0].len().min(values[1].len());
    if weights.is_some_and(|w| w.len() < n) || values[0].len() != values[1].len() {
        return values.map(|v| sum_peak(v, weights));
    }
    // Both series advance together a few cache lines at a time, in the blocks of the masks'
    // pass (so a trial with all-valid masks sums in the same order as one without masks, to
    // the last bit).
    const BLOCK: usize = SUM_BLOCK_SAMPLES;
    let mut out = [(0.0, 0.0); 2];
    for start in (0..n).step_by(BLOCK) {
        let end = (start + BLOCK).min(n);
        let w = weights.map(|w| &w[start..end]);
        for (o, v) in out.iter_mut().zip(values) {
            let (s, p) = sum_peak(&v[start..end], w);
            o.0 += s;
            o.1 = fmax(o.1, p);
        }
    }
    out
}

/// Writes `(v - mean) * w` into `out` (masked samples become 0) and returns its sum of
/// squares, the valid samples' sum of squared deviations.
pub fn center(values: &[f64], weights: Option<&[f64]>, mean: f64, out: &mut [f64]) -> f64 {
    let mut ss = [0.0f64; LANES];
    let n = values.len().min(out.len());
    let (values, out) = (&values[..n], &mut out[..n]);
    let done = n / LANES * LANES;
    match weights {
        None => {
            for (o, v) in out.chunks_exact_mut(LANES).zip(values.chunks_exact(LANES)) {
                for l in 0..LANES {
                    let x = v[l] - mean;
                    o[l] = x;
                    ss[l] += x * x;
                }
            }
            for (l, (o, v)) in out[done..].iter_mut().zip(&values[done..]).enumerate() {
                let x = v - mean;
                *o = x;
                ss[l] += x * x;
            }
        }
        Some(w) => {
            let w = &w[..n.min(w.len())];
            for ((o, v), w) in out
                .chunks_exact_mut(LANES)
                .zip(values.chunks_exact(LANES))
                .zip(w.chunks_exact(LANES))
            {
                for l in 0..LANES {
                    let x = (v[l] - mean) * w[l];
                    o[l] = x;
                    ss[l] += x * x;
                }
            }
            for (l, ((o, v), w)) in out[done..]
                .iter_mut()
                .zip(&values[done..])
                .zip(&w[done.min(w.len())..])
                .enumerate()
            {
                let x = (v - mean) * w;
                *o = x;
                ss[l] += x * x;
            }
        }
    }
    (ss[0] + ss[1]) + (ss[2] + ss[3])
}

/// `(sum (v - mean)^2, sum v^2)`.
pub fn deviations(values: &[f64], mean: f64) -> (f64, f64) {
    let mut d = [0.0f64; LANES];
    let mut q = [0.0f64; LANES];
    let mut it = values.chunks_exact(LANES);
    for c in it.by_ref() {
        for l in 0..LANES {
            let x = c[l] - mean;
            d[l] += x * x;
            q[l] += c[l] * c[l];
        }
    }
    for (l, v) in it.remainder().iter().enumerate() {
        d[l] += (v - mean) * (v - mean);
        q[l] += v * v;
    }
    ((d[0] + d[1]) + (d[2] + d[3]), (q[0] + q[1]) + (q[2] + q[3]))
}

/// `(sum, sum of squares)` of `values`, a block that is already in L1: two passes of eight
/// independent accumulators each (one pass updating both sums pairs them in registers and
/// runs a third slower).
pub fn sums(values: &[f64]) -> (f64, f64) {
    const WIDE: usize = 8;
    let reduce = |a: [f64; WIDE]| ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]));
    let mut s = [0.0f64; WIDE];
    let mut q = [0.0f64; WIDE];
    let chunks = values.chunks_exact(WIDE);
    let rest = chunks.remainder();
    for c in chunks.clone() {
        for l in 0..WIDE {
            s[l] += c[l];
        }
    }
    for c in chunks {
        for l in 0..WIDE {
            q[l] += c[l] * c[l];
        }
    }
    for (l, v) in rest.iter().enumerate() {
        s[l] += v;
        q[l] += v * v;
    }
    (reduce(s), reduce(q))
}

/// `max |v|` of finite values.
pub fn peak(values: &[f64]) -> f64 {
    sum_peak(values, None).1
}

/// Samples per stream handled per block of [`load_two_pairs_sums_if_valid`] (rounded to whole
/// rows of the low-band layout, at least one): the four streams (both axes, both masks)
/// advance together a few cache lines at a time. On the benchmark machine this reads the
/// two-minute trials about 15 % faster than blocks of 64 rows (about 2000 samples), which
/// read each stream a page at a time (docs/benchmarks.md).
const LOAD_BLOCK_SAMPLES: usize = 64;

/// `(sum, sum of squares)` of an axis, for [`load_two_pairs_sums_if_valid`].
type Sums = (f64, f64);

fn add_sums(a: Sums, b: Sums) -> Sums {
    (a.0 + b.0, a.1 + b.1)
}

/// Moves a block of whole rows of the low-band layout (`l` values per row, starting at row
/// `t0`) into `z`: row t of the (m x l/2) complex matrix to column t of its transpose.
#[inline]
pub(crate) fn move_rows(chunk: &[f64], t0: usize, l: usize, m: usize, z: &mut [Complex<f64>]) {
    for (dt, row) in chunk.chunks_exact(l).enumerate() {
        for (j, v) in row.chunks_exact(2).enumerate() {
            z[j * m + t0 + dt] = Complex::new(v[0], v[1]);
        }
    }
}

/// Writes the two axes of a trial into low-band plans' input layout (`l` components of length
/// `m`, two per complex row: see `LowBand::input` in `lowband.rs`) in one pass from memory,
/// reading the masks too (`lifted` 1 and `green` 0 is valid): each axis's
/// `(sum, sum of squares)`, and whether every sample is valid. When it is not, what was
/// loaded is to be discarded.
pub fn load_two_pairs_sums_if_valid(
    axes: [&[f64]; 2],
    lifted: Option<&[f64]>,
    green: Option<&[f64]>,
    l: usize,
    m: usize,
    zx: &mut [Complex<f64>],
    zy: &mut [Complex<f64>],
) -> (Sums, Sums, bool) {
    let n = axes[0].len();
    let none = (0.0, 0.0);
    if axes[1].len() != n
        || lifted.is_some_and(|v| v.len() != n)
        || green.is_some_and(|v| v.len() != n)
    {
        return (none, none, false);
    }
    let (mut sx, mut sy) = (none, none);
    let mut valid = true;
    let rows = (LOAD_BLOCK_SAMPLES / l.max(1)).max(1);
    let block = l * rows;
    for (b, (cx, cy)) in axes[0].chunks(block).zip(axes[1].chunks(block)).enumerate() {
        let t0 = b * rows;
        move_rows(cx, t0, l, m, zx);
        move_rows(cy, t0, l, m, zy);
        sx = add_sums(sx, sums(cx));
        sy = add_sums(sy, sums(cy));
        let range = b * block..b * block + cx.len();
        if let Some(lv) = lifted {
            valid &= lv[range.clone()]
                .iter()
                .fold(true, |ok, v| ok & (*v == 1.0));
        }
        if let Some(gv) = green {
            valid &= gv[range].iter().fold(true, |ok, v| ok & (*v == 0.0));
        }
    }
    (sx, sy, valid)
}

/// Subtracts `mean` from both parts of every element and returns the sum of squares after.
pub fn subtract_mean_pairs(z: &mut [Complex<f64>], mean: f64) -> f64 {
    let mut ss = [0.0f64; 2];
    for c in z.iter_mut() {
        c.re -= mean;
        c.im -= mean;
        ss[0] += c.re * c.re;
        ss[1] += c.im * c.im;
    }
    ss[0] + ss[1]
}

/// Whether every value is finite, without an early exit so the loop vectorizes; the caller
/// looks for the first bad index only when this fails.
pub fn all_finite(values: &[f64]) -> bool {
    values
        .chunks(64)
        .all(|c| c.iter().fold(true, |ok, v| ok & v.is_finite()))
}

/// Whether every value is 0 or 1 (same shape as [`all_finite`]).
pub fn all_binary(values: &[f64]) -> bool {
    values.chunks(64).all(|c| {
        c.iter()
            .fold(true, |ok, v| ok & ((*v == 0.0) | (*v == 1.0)))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels_agree_with_plain_loops() {
        let v: Vec<f64> = (0..1003)
            .map(|i| ((i * 7919) % 101) as f64 - 50.3)
            .collect();
        let w: Vec<f64> = (0..1003).map(|i| f64::from(u8::from(i % 3 != 0))).collect();
        let (s, p) = sum_peak(&v, Some(&w));
        let s0: f64 = v.iter().zip(&w).map(|(a, b)| a * b).sum();
        let p0 = v
            .iter()
            .zip(&w)
            .map(|(a, b)| a.abs() * b)
            .fold(0.0, f64::max);
        assert!((s - s0).abs() < 1e-9 && p == p0);
        let mut out = vec![0.0; v.len()];
        let ss = center(&v, Some(&w), 1.5, &mut out);
        let ss0: f64 = v.iter().zip(&w).map(|(a, b)| ((a - 1.5) * b).powi(2)).sum();
        assert!((ss - ss0).abs() < 1e-9 * ss0);
        assert_eq!(out[0], 0.0);
        let u: Vec<f64> = v.iter().map(|x| 3.0 - x).collect();
        let [a, b] = sum_peak_two([&v, &u], Some(&w));
        assert!((a.0 - s0).abs() < 1e-9 && a.1 == p0);
        let (us, up) = sum_peak(&u, Some(&w));
        assert!((b.0 - us).abs() < 1e-9 && b.1 == up);
        let (d, q) = deviations(&v, 2.0);
        assert!((d - v.iter().map(|a| (a - 2.0).powi(2)).sum::<f64>()).abs() < 1e-8);
        assert!((q - v.iter().map(|a| a * a).sum::<f64>()).abs() < 1e-8);
        assert!(all_finite(&v) && !all_finite(&[1.0, f64::NAN]));
        assert!(all_binary(&w) && !all_binary(&[0.0, 0.5]));
    }

    #[test]
    fn pair_layout_kernels_agree_with_plain_loops() {
        let (l, m) = (6, 5);
        let v: Vec<f64> = (0..l * m).map(|i| ((i * 37) % 11) as f64 - 4.5).collect();
        let mut z = vec![Complex::default(); l / 2 * m];
        let mut z2 = vec![Complex::default(); z.len()];
        let mut z3 = vec![Complex::default(); z.len()];
        let ones = vec![1.0; v.len()];
        let zeros = vec![0.0; v.len()];
        let w: Vec<f64> = v.iter().map(|x| -2.0 * x).collect();
        let ((s, q), _, valid) =
            load_two_pairs_sums_if_valid([&v, &w], None, None, l, m, &mut z, &mut z3);
        assert!(valid);
        assert_eq!(s, v.iter().sum::<f64>());
        assert_eq!(q, v.iter().map(|x| x * x).sum::<f64>());
        assert_eq!(peak(&v), 5.5);
        for (i, x) in v.iter().enumerate() {
            let c = z[(i / 2) % (l / 2) * m + i / l];
            assert_eq!(if i % 2 == 0 { c.re } else { c.im }, *x, "sample {i}");
        }
        let (a, b, valid) = load_two_pairs_sums_if_valid(
            [&v, &w],
            Some(&ones),
            Some(&zeros),
            l,
            m,
            &mut z2,
            &mut z3,
        );
        assert!(valid && a == (s, q) && z2 == z);
        assert_eq!(b, (-2.0 * s, 4.0 * q));
        assert!(z3.iter().zip(&z).all(|(u, x)| *u == x * -2.0));
        let mut some_green = zeros.clone();
        some_green[17] = 1.0;
        let two = |lifted, green, z2: &mut [Complex<f64>], z3: &mut [Complex<f64>]| {
            load_two_pairs_sums_if_valid([&v, &w], lifted, green, l, m, z2, z3).2
        };
        assert!(!two(Some(&ones), Some(&some_green), &mut z2, &mut z3));
        let mut half = ones.clone();
        half[3] = 0.5;
        assert!(!two(Some(&half), None, &mut z2, &mut z3));
        assert!(two(None, None, &mut z2, &mut z3));
        let mean = s / v.len() as f64;
        let ss = subtract_mean_pairs(&mut z, mean);
        let want: f64 = v.iter().map(|x| (x - mean).powi(2)).sum();
        assert!((ss - want).abs() < 1e-12 * want);
    }
}
