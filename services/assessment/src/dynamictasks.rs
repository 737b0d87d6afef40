//! The `dynamictasks` method: parity with the lab's published analysis (MurpheyLab
//! DynamicTasks, MIT), exactly as SPEC §3 describes it.
//!
//! Drop the masked rows and concatenate the rest (no mean removal); fs is the nominal rate;
//! `|fft(y, norm="ortho")|` over the first `n // 2` bins with numpy's `fftfreq` frequencies
//! (`k * (1 / (n * (1 / fs)))`, computed in that order so bin membership matches bit for bit);
//! average those magnitudes into 25 bins centred at `w_j` (0, 0.15, ... by repeated addition
//! in floating point), bin j taking frequencies in `[w_j - 0.075, w_j + 0.075)` (an empty bin
//! stays 0, as in the lab's code); normalize so `sum_{j>=1} A_j^2 * 0.15 = 1` (bin 0, the
//! unremoved mean, is excluded from the energy); add the x and y amplitude spectra and
//! renormalize the same way. A trial with 25 or fewer remaining rows is excluded.
//!
//! The reported spectrum is bins 1..24 (0.15 to 3.6 Hz): bin 0 carries no energy by
//! definition, and leaving it out keeps `sum A^2 df = 1` over the reported bins for both
//! methods.

use dyad_kit::Error;

use crate::Method;
use crate::input::{Input, NO_BAND_ENERGY_RATIO, check_finite, no_motion, with_valid};
use crate::spectrum::Spectrum;
use crate::standard::{Analysis, magnitude, with_low_bins};

/// Number of bins, including bin 0 at 0 Hz (SPEC §3).
pub const BINS: usize = 25;

/// Spacing of the bin centres in Hz (SPEC §3).
pub const BIN_SPACING_HZ: f64 = 0.15;

/// A trial needs more than this many remaining rows (SPEC §3; the lab's `len(df) > 25`).
pub const MAX_EXCLUDED_ROWS: usize = 25;

/// Bin centres `w_j`, built by adding 0.15 repeatedly from 0 in floating point (SPEC §3), so
/// they carry the same rounding as the lab's.
pub fn bin_centers() -> [f64; BINS] {
    let mut w = [0.0; BINS];
    for j in 1..BINS {
        w[j] = w[j - 1] + BIN_SPACING_HZ;
    }
    w
}

/// The binned, normalized amplitude of one axis (all 25 bins), or `None` when the axis
/// carries no motion in bins 1..24. `n` is the number of kept rows (`weights` 0/1, `None` =
/// all rows).
fn axis_binned(
    name: &str,
    values: &[f64],
    weights: Option<&[f64]>,
    n: usize,
    fs: f64,
    w: &[f64; BINS],
) -> Result<Option<[f64; BINS]>, Error> {
    // numpy: fftfreq(n, d=1/fs) = arange(...) * (1.0 / (n * d)).
    let val = 1.0 / (n as f64 * (1.0 / fs));
    let ortho = (n as f64).sqrt().recip();
    // The bin width the lab's code uses is w[1] - w[0]; its half is exact.
    let dw = w[1] - w[0];
    let half = dw / 2.0;
    let lo: [f64; BINS] = std::array::from_fn(|j| w[j] - half);
    let hi: [f64; BINS] = std::array::from_fn(|j| w[j] + half);
    // Only the bins below the last bin's upper edge (plus a margin) are read.
    let end = hi[BINS - 1] + dw;
    let k = (0..n / 2)
        .take_while(|k| (*k as f64 * val) < end)
        .count()
        .max(1);
    let mut total = 0.0;
    let mut finite = true;
    let binned = with_low_bins(
        n,
        k,
        |buf| {
            // Drop the masked rows and concatenate the rest (checking every value, masked or
            // not, is finite).
            match weights {
                None => buf.extend_from_slice(values),
                Some(wt) => {
                    let mut ok = true;
                    for (v, w) in values.iter().zip(wt) {
                        ok &= v.is_finite();
                        if *w != 0.0 {
                            buf.push(*v);
                        }
                    }
                    finite = ok;
                }
            }
            let (sum, peak) = crate::kernels::sum_peak(buf, None);
            if !(finite && sum.is_finite()) {
                finite = false;
                return false;
            }
            let mean = sum / n as f64;
            let (ss, sq) = crate::kernels::deviations(buf, mean);
            total = sq;
            !no_motion(n, ss, peak)
        },
        |spec| {
            let mut sums = [0.0f64; BINS];
            let mut counts = [0usize; BINS];
            for (k, c) in spec.iter().enumerate().take(n / 2) {
                let f = k as f64 * val;
                if f >= hi[BINS - 1] + dw {
                    break;
                }
                // Candidate bins around f/dw; adjacent bins' edges are computed separately
                // and may differ by an ulp, so a frequency can sit in two bins or none, as in
                // the lab's double loop.
                let j0 = ((f + half) / dw).floor() as usize;
                for j in j0.saturating_sub(1)..(j0 + 2).min(BINS) {
                    if f >= lo[j] && f < hi[j] {
                        sums[j] += magnitude(c) * ortho;
                        counts[j] += 1;
                    }
                }
            }
            (sums, counts)
        },
    )?;
    if !finite {
        check_finite(name, values)?;
        return Err(Error::invalid(
            &format!("series.channels[{name}].values"),
            "overflow",
            "forces are too large to sum",
        ));
    }
    let Some((sums, counts)) = binned else {
        return Ok(None);
    };
    let mut a = [0.0f64; BINS];
    for j in 0..BINS {
        if counts[j] > 0 {
            a[j] = sums[j] / counts[j] as f64;
        }
    }
    let band: f64 = a[1..].iter().map(|v| v * v).sum();
    // Ortho norm: the full DFT carries sum y^2 (Parseval). A band holding only rounding noise
    // of that (e.g. a constant force, all at DC) is no motion.
    if band <= NO_BAND_ENERGY_RATIO * total || band.is_nan() {
        return Ok(None);
    }
    normalize(&mut a, dw);
    Ok(Some(a))
}

/// Scales so that `sum_{j>=1} A_j^2 dw = 1` (bin 0 excluded), as the lab's
/// `normalize_spectrum`.
fn normalize(a: &mut [f64; BINS], dw: f64) -> bool {
    let e: f64 = a[1..].iter().map(|v| v * v).sum::<f64>() * dw;
    if !(e > 0.0 && e.is_finite()) {
        return false;
    }
    let s = (1.0 / e).sqrt();
    for v in a.iter_mut() {
        *v *= s;
    }
    true
}

/// The dynamictasks spectrum of a trial of checked shape (values are checked here).
pub fn analyse(x: &Input<'_>) -> Result<Analysis, Error> {
    with_valid(x, |weights, n| analyse_weighted(x, weights, n))?
}

fn analyse_weighted(x: &Input<'_>, weights: Option<&[f64]>, n: usize) -> Result<Analysis, Error> {
    let fs = x.sample_rate_hz;
    let done = |spectrum| {
        Ok(Analysis {
            valid_samples: n,
            valid_seconds: n as f64 / fs,
            spectrum,
        })
    };
    if n <= MAX_EXCLUDED_ROWS {
        check_finite("fx", x.fx)?;
        check_finite("fy", x.fy)?;
        return done(Err(format!(
            "{MAX_EXCLUDED_ROWS} or fewer valid rows remain ({n}): dynamictasks needs at least {}",
            MAX_EXCLUDED_ROWS + 1
        )));
    }
    let w = bin_centers();
    let dw = w[1] - w[0];
    let ax = axis_binned("fx", x.fx, weights, n, fs, &w)?;
    let ay = axis_binned("fy", x.fy, weights, n, fs, &w)?;
    let mut a = match (ax, ay) {
        (None, None) => {
            return done(Err(
                "no motion energy in the 0.15-3.6 Hz bins: force is constant over the valid rows"
                    .into(),
            ));
        }
        (Some(a), None) | (None, Some(a)) => a,
        (Some(a), Some(b)) => {
            let mut s = [0.0; BINS];
            for j in 0..BINS {
                s[j] = a[j] + b[j];
            }
            s
        }
    };
    if !normalize(&mut a, dw) {
        return Err(Error::internal("dynamictasks spectrum lost its energy"));
    }
    done(Ok(Spectrum {
        method: Method::DynamicTasks,
        frequencies: w[1..].to_vec(),
        amplitude: a[1..].to_vec(),
        bin_width_hz: dw,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bin_centres_carry_accumulated_rounding() {
        let w = bin_centers();
        assert_eq!(w[0], 0.0);
        assert_eq!(w[1], 0.15);
        // Accumulation differs from multiplication in the last bits.
        assert!((w[24] - 3.6).abs() < 1e-12);
        assert_ne!(w[10], 1.5);
        assert_eq!(w[10], 1.4999999999999998);
    }
}
