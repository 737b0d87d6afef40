//! The dynamic-time-warping nearest-neighbour baseline: a trial takes the label of the demo
//! (preprocessed the same way as for the CNN) it is closest to under DTW with the absolute
//! difference as the local cost, within a Sakoe-Chiba band.

use super::{Example, SipError, bail, check_signal};

/// DTW distance between `a` and `b`: the least sum of |a_i - b_j| over monotone warping
/// paths from (0, 0) to (n-1, m-1) with steps (1,0), (0,1), (1,1). With `band`, cells with
/// |i - j| > band (after the band is widened to cover |n - m|) are excluded.
pub fn dtw(a: &[f32], b: &[f32], band: Option<usize>) -> f64 {
    let (n, m) = (a.len(), b.len());
    if n == 0 || m == 0 {
        return if n == m { 0.0 } else { f64::INFINITY };
    }
    let band = band.map_or(usize::MAX, |w| w.max(n.abs_diff(m)));
    let inf = f64::INFINITY;
    let mut prev = vec![inf; m];
    let mut cur = vec![inf; m];
    for (i, &ai) in a.iter().enumerate() {
        cur.iter_mut().for_each(|v| *v = inf);
        let lo = i.saturating_sub(band);
        let hi = i.saturating_add(band).saturating_add(1).min(m);
        for j in lo..hi {
            let c = (ai - b[j]).abs() as f64;
            let best = if i == 0 && j == 0 {
                0.0
            } else {
                let up = if i > 0 { prev[j] } else { inf };
                let left = if j > 0 { cur[j - 1] } else { inf };
                let diag = if i > 0 && j > 0 { prev[j - 1] } else { inf };
                up.min(left).min(diag)
            };
            cur[j] = c + best;
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[m - 1]
}

/// A nearest-neighbour classifier under [`dtw`].
#[derive(Debug, Clone)]
pub struct DtwNearest {
    pub demos: Vec<Example>,
    pub band: Option<usize>,
}

impl DtwNearest {
    /// Keeps the (preprocessed) demos; refuses none, or a non-finite sample.
    pub fn new(demos: Vec<Example>, band: Option<usize>) -> Result<Self, SipError> {
        if demos.is_empty() {
            bail!("demos: none given to the DTW baseline");
        }
        for (i, d) in demos.iter().enumerate() {
            check_signal(&format!("demos[{i}]"), &d.x)?;
        }
        Ok(DtwNearest { demos, band })
    }

    /// The label of the nearest demo.
    pub fn classify(&self, x: &[f32]) -> Result<usize, SipError> {
        check_signal("trial", x)?;
        let mut best = (f64::INFINITY, 0);
        for d in &self.demos {
            let dist = dtw(x, &d.x, self.band);
            if dist < best.0 {
                best = (dist, d.label);
            }
        }
        Ok(best.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn dtw_of_a_signal_with_itself_is_zero() {
        let mut rng = Rng::new(1);
        let x: Vec<f32> = (0..50).map(|_| rng.normal()).collect();
        assert_eq!(dtw(&x, &x, None), 0.0);
        assert_eq!(dtw(&x, &x, Some(3)), 0.0);
    }

    #[test]
    fn dtw_matches_hand_computed_cases() {
        // a = [0, 1, 2], b = [0, 2]: cost matrix rows [0 2], [1 1], [2 0];
        // accumulated: [0 2], [1 1], [3 1] -> 1 (the path (0,0) (1,0) (2,1)).
        assert_eq!(dtw(&[0.0, 1.0, 2.0], &[0.0, 2.0], None), 1.0);
        // A repeated sample warps away: [1, 2, 3] against [1, 2, 2, 3] is 0.
        assert_eq!(dtw(&[1.0, 2.0, 3.0], &[1.0, 2.0, 2.0, 3.0], None), 0.0);
        // [0, 0, 4] against [4, 0]: the path must start at (0, 0) (cost 4) and end at
        // (2, 1) (cost 4); through (1, 1) (cost 0) the total is 8.
        assert_eq!(dtw(&[0.0, 0.0, 4.0], &[4.0, 0.0], None), 8.0);
        // Symmetric, and a band of 0 on equal lengths is the L1 distance.
        let a = [0.5, -1.0, 2.0, 0.0];
        let b = [1.0, 1.0, -2.0, 0.5];
        assert_eq!(dtw(&a, &b, None), dtw(&b, &a, None));
        assert_eq!(dtw(&a, &b, Some(0)), 0.5 + 2.0 + 4.0 + 0.5);
    }

    #[test]
    fn dtw_matches_the_numpy_fixture() {
        // fixtures/dtw_reference.py: the textbook cost matrix in numpy (float64) on these two
        // sequences, full and within a band of 1.
        let a = [0.0f32, 0.8, 1.5, 0.9, -0.3, -1.2, -0.4, 0.2];
        let b = [0.1f32, 0.2, 0.1, 1.0, 1.6, 0.7, -0.8, -1.0, 0.3];
        let (full, banded) = include!("fixtures/dtw_reference.txt");
        assert!(
            (dtw(&a, &b, None) - full).abs() < 1e-5,
            "{}",
            dtw(&a, &b, None)
        );
        assert!((dtw(&a, &b, Some(1)) - banded).abs() < 1e-5);
    }

    #[test]
    fn nearest_neighbour_takes_the_closest_demo() {
        let demos = vec![
            Example {
                x: vec![0.0, 1.0, 0.0, 0.0],
                label: 0,
            },
            Example {
                x: vec![0.0, -1.0, 0.0, 0.0],
                label: 3,
            },
        ];
        let nn = DtwNearest::new(demos, None).unwrap();
        assert_eq!(nn.classify(&[0.0, 0.0, -0.9, 0.0]).unwrap(), 3);
        assert_eq!(nn.classify(&[0.9, 0.0, 0.0, 0.0]).unwrap(), 0);
        assert!(nn.classify(&[f32::NAN]).unwrap_err().0.contains("NaN"));
        assert!(nn.classify(&[]).unwrap_err().0.contains("empty"));
        assert!(DtwNearest::new(vec![], None).is_err());
    }
}
