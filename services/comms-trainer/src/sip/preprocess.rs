//! Preprocessing as in thesis section 4.8.2: smooth the signal to reduce noise, centre it
//! (remove the sensor's baseline, scale by the user's own strength, and for demonstrations
//! and segmented trials centre the symbol in time), then decimate to the network's rate.

use super::{DECIMATE, Example, NET_LEN, REJECT, SipError, WINDOW, bail, check_signal};

/// Width of the centred moving average (samples at 100 Hz: 50 ms), which is also the
/// anti-aliasing filter of the decimation.
pub const SMOOTH: usize = 5;

/// Samples at each end of a window whose median is taken as the sensor's baseline (0.3 s):
/// a symbol centred in the window leaves them at rest.
pub const EDGE: usize = 30;

/// Scaled level below which a sample does not count as activity when centring in time.
pub const ACTIVITY: f32 = 0.15;

/// Centred moving average of width `w` (odd); the window shrinks at the ends.
pub fn smooth(x: &[f32], w: usize) -> Vec<f32> {
    let h = w / 2;
    let n = x.len();
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0f64);
    for &v in x {
        prefix.push(prefix.last().copied().unwrap_or(0.0) + v as f64);
    }
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(h);
            let hi = (i + h + 1).min(n);
            ((prefix[hi] - prefix[lo]) / (hi - lo) as f64) as f32
        })
        .collect()
}

fn median(v: &mut [f32]) -> f32 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The median of the first and last [`EDGE`] samples.
pub fn baseline(x: &[f32]) -> f32 {
    let e = EDGE.min(x.len() / 2).max(1).min(x.len());
    let mut v: Vec<f32> = x[..e].iter().chain(&x[x.len() - e..]).copied().collect();
    median(&mut v)
}

/// Shifts `x` by `s` samples (positive: later), filling with zeros.
pub fn shift(x: &[f32], s: i64) -> Vec<f32> {
    let n = x.len() as i64;
    (0..n)
        .map(|i| {
            let j = i - s;
            if (0..n).contains(&j) {
                x[j as usize]
            } else {
                0.0
            }
        })
        .collect()
}

/// The centre of activity: the mean time of samples above [`ACTIVITY`], weighted by how
/// far above; `None` when nothing is active (a rest).
pub fn activity_centre(x: &[f32]) -> Option<f32> {
    let (mut sw, mut st) = (0.0f64, 0.0f64);
    for (i, &v) in x.iter().enumerate() {
        let w = (v.abs() - ACTIVITY).max(0.0) as f64;
        sw += w;
        st += w * i as f64;
    }
    (sw > 1e-3).then(|| (st / sw) as f32)
}

/// Moves the centre of activity to the middle of the window (a rest is left as it is).
pub fn centre_in_time(x: &[f32]) -> Vec<f32> {
    match activity_centre(x) {
        Some(c) => shift(x, (x.len() as f32 / 2.0 - c).round() as i64),
        None => x.to_vec(),
    }
}

/// Mean of each run of [`DECIMATE`] samples.
pub fn decimate(x: &[f32]) -> Vec<f32> {
    x.chunks(DECIMATE)
        .map(|c| c.iter().sum::<f32>() / c.len() as f32)
        .collect()
}

/// A user's preprocessing: smoothing, baseline removal and their own scale, fitted on
/// their demonstrations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preprocessor {
    /// Divides the baseline-free signal: the median peak of the user's command demos, so a
    /// typical symbol peaks near 1 (sips negative, puffs positive).
    pub scale: f32,
}

impl Preprocessor {
    /// Fits the scale on raw demos of [`WINDOW`] samples; refuses no demos, no command
    /// demos, a demo of the wrong length, a non-finite sample or flat demos.
    pub fn fit(demos: &[Example]) -> Result<Self, SipError> {
        if demos.is_empty() {
            bail!("demos: none given (at least one per class is needed)");
        }
        let mut peaks = Vec::new();
        for (i, d) in demos.iter().enumerate() {
            check_demo(i, d)?;
            if d.label != REJECT {
                let s = smooth(&d.x, SMOOTH);
                let b = baseline(&s);
                peaks.push(s.iter().map(|v| (v - b).abs()).fold(0.0, f32::max));
            }
        }
        if peaks.is_empty() {
            bail!("demos: none of the {} demos is a command", demos.len());
        }
        let scale = median(&mut peaks);
        if scale.is_nan() || scale <= 1e-6 {
            bail!("demos: the command demos are flat (median peak {scale})");
        }
        Ok(Preprocessor { scale })
    }

    /// Smoothed, baseline removed and scaled, at the full rate.
    pub fn normalise(&self, x: &[f32]) -> Vec<f32> {
        let s = smooth(x, SMOOTH);
        let b = baseline(&s);
        s.iter().map(|v| (v - b) / self.scale).collect()
    }

    /// A demo or a segmented trial as augmentation takes it: normalised and centred in
    /// time, at the full rate.
    pub fn demo(&self, x: &[f32]) -> Result<Vec<f32>, SipError> {
        check_window("trial", x)?;
        Ok(centre_in_time(&self.normalise(x)))
    }

    /// A segmented trial as the network and the DTW baseline see it.
    pub fn trial(&self, x: &[f32]) -> Result<Vec<f32>, SipError> {
        Ok(decimate(&self.demo(x)?))
    }

    /// One window of a continuous signal, as the streaming classifier sees it: normalised
    /// but not centred in time (where the symbol sits is what the rejection class learns).
    pub fn window(&self, x: &[f32]) -> Result<Vec<f32>, SipError> {
        check_window("window", x)?;
        let y = decimate(&self.normalise(x));
        debug_assert_eq!(y.len(), NET_LEN);
        Ok(y)
    }
}

fn check_window(what: &str, x: &[f32]) -> Result<(), SipError> {
    check_signal(what, x)?;
    if x.len() != WINDOW {
        bail!(
            "{what}: {} samples, but a window has {WINDOW} (2 s at 100 Hz)",
            x.len()
        );
    }
    Ok(())
}

/// Refuses demo `i` when its label is unknown, its length is not a window or a sample is
/// not finite.
pub fn check_demo(i: usize, d: &Example) -> Result<(), SipError> {
    if d.label > REJECT {
        bail!("demos[{i}].label = {}: must be 0-{REJECT}", d.label);
    }
    check_window(&format!("demos[{i}]"), &d.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothing_is_a_centred_moving_average() {
        let x = [0.0, 0.0, 5.0, 0.0, 0.0, 10.0];
        let y = smooth(&x, 3);
        let want = [0.0, 5.0 / 3.0, 5.0 / 3.0, 5.0 / 3.0, 10.0 / 3.0, 5.0];
        for (a, b) in y.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{y:?}");
        }
    }

    #[test]
    fn centring_moves_a_pulse_to_the_middle_and_leaves_rest() {
        let mut x = vec![0.0f32; WINDOW];
        x[20..30].iter_mut().for_each(|v| *v = 1.0);
        let y = centre_in_time(&x);
        let c = activity_centre(&y).unwrap();
        assert!((c - WINDOW as f32 / 2.0).abs() <= 0.5, "{c}");
        assert_eq!(y.iter().sum::<f32>(), 10.0);
        let rest = vec![0.05f32; WINDOW];
        assert_eq!(centre_in_time(&rest), rest);
    }

    #[test]
    fn normalising_removes_the_baseline_and_scales() {
        let mut x = vec![3.0f32; WINDOW];
        x[90..110].iter_mut().for_each(|v| *v = 5.0);
        let demos = vec![Example {
            x: x.clone(),
            label: 0,
        }];
        let p = Preprocessor::fit(&demos).unwrap();
        assert!((p.scale - 2.0).abs() < 1e-5);
        let y = p.window(&x).unwrap();
        assert_eq!(y.len(), NET_LEN);
        assert!(y[0].abs() < 1e-6 && (y[NET_LEN / 2] - 1.0).abs() < 1e-5);
    }

    #[test]
    fn bad_input_is_refused_by_name() {
        let e = Preprocessor::fit(&[]).unwrap_err();
        assert!(e.0.contains("demos: none given"), "{e}");
        let mut x = vec![0.0f32; WINDOW];
        x[7] = f32::NAN;
        let e = Preprocessor::fit(&[Example { x, label: 0 }]).unwrap_err();
        assert!(e.0.contains("demos[0]: sample 7 is NaN"), "{e}");
        let p = Preprocessor { scale: 1.0 };
        let e = p.window(&[]).unwrap_err();
        assert!(e.0.contains("empty"), "{e}");
        let e = p.trial(&[0.0; 10]).unwrap_err();
        assert!(e.0.contains("10 samples"), "{e}");
        let e = Preprocessor::fit(&[Example {
            x: vec![1.0; WINDOW],
            label: 9,
        }])
        .unwrap_err();
        assert!(e.0.contains("label = 9"), "{e}");
    }
}
