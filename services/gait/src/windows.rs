//! Windows over a series (thesis Algorithm 2, step 1): equal lengths, a fixed step set by the
//! overlap, and exact bounds. Windows never run past the end; the samples after the last
//! window (fewer than one step) and those only covered by noise windows are labelled by the
//! classifier, so every sample gets a label.

use dyad_kit::Error;

/// Window length and step, both in samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Windows {
    /// Samples per window.
    pub len: usize,
    /// Samples between window starts (>= 1).
    pub step: usize,
}

impl Windows {
    /// `len` samples with `overlap` in [0, 1) as a fraction of the window shared with the
    /// next: step = round(len · (1 - overlap)), at least 1.
    pub fn new(len: usize, overlap: f64) -> Result<Windows, Error> {
        if len < 2 {
            return Err(Error::invalid("window", len, "must be at least 2 samples"));
        }
        if !(0.0..1.0).contains(&overlap) {
            return Err(Error::invalid("overlap", overlap, "must be in [0, 1)"));
        }
        let step = ((len as f64) * (1.0 - overlap)).round().max(1.0) as usize;
        Ok(Windows { len, step })
    }

    /// `[start, end)` of every window over `n` samples, in order; empty when n < len.
    pub fn bounds(&self, n: usize) -> Vec<(usize, usize)> {
        if n < self.len {
            return Vec::new();
        }
        (0..=(n - self.len) / self.step)
            .map(|i| (i * self.step, i * self.step + self.len))
            .collect()
    }

    /// For each sample, the index of the covering window whose centre is nearest (the earlier
    /// one on a tie), or `None` for the tail after the last window.
    pub fn nearest_window(&self, n: usize) -> Vec<Option<usize>> {
        let bounds = self.bounds(n);
        let mut out = vec![None; n];
        let Some(&(_, last_end)) = bounds.last() else {
            return out;
        };
        for (i, slot) in out.iter_mut().enumerate().take(last_end) {
            // Window w covers [w·step, w·step + len); its centre is w·step + (len-1)/2.
            let half = (self.len as f64 - 1.0) / 2.0;
            let ideal = ((i as f64 - half) / self.step as f64).round().max(0.0) as usize;
            let w = ideal.min(bounds.len() - 1);
            // Clamp to a window that covers i (the rounding can step one past either end).
            let lo = (i + 1).saturating_sub(self.len).div_ceil(self.step);
            let hi = (i / self.step).min(bounds.len() - 1);
            *slot = Some(w.clamp(lo, hi));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_bounds() {
        let w = Windows::new(10, 0.5).unwrap();
        assert_eq!(w.step, 5);
        assert_eq!(w.bounds(27), vec![(0, 10), (5, 15), (10, 20), (15, 25)]);
        assert_eq!(w.bounds(25).last(), Some(&(15, 25)));
        assert!(w.bounds(9).is_empty());
        let w0 = Windows::new(4, 0.0).unwrap();
        assert_eq!(w0.bounds(8), vec![(0, 4), (4, 8)]);
        assert!(Windows::new(10, 1.0).is_err());
        assert!(Windows::new(1, 0.0).is_err());
        assert_eq!(Windows::new(10, 0.99).unwrap().step, 1);
    }

    #[test]
    fn nearest_window_covers_its_sample() {
        for (len, overlap, n) in [(10, 0.5, 27), (7, 0.8, 50), (5, 0.0, 23), (30, 0.9, 301)] {
            let w = Windows::new(len, overlap).unwrap();
            let b = w.bounds(n);
            let near = w.nearest_window(n);
            let end = b.last().unwrap().1;
            for (i, nw) in near.iter().enumerate() {
                match nw {
                    Some(k) => {
                        let (s, e) = b[*k];
                        assert!(s <= i && i < e, "sample {i} window {k} {:?}", b[*k]);
                        let c = (s + e - 1) as f64 / 2.0;
                        for (s2, e2) in &b {
                            if *s2 <= i && i < *e2 {
                                let c2 = (s2 + e2 - 1) as f64 / 2.0;
                                assert!((c - i as f64).abs() <= (c2 - i as f64).abs() + 1e-9);
                            }
                        }
                    }
                    None => assert!(i >= end),
                }
            }
        }
    }
}
