//! The 1D layers of the sip-and-puff CNN, on the crate's [`Layer`] trait: a convolution
//! over time with zero padding, max pooling over time, and the softmax cross-entropy loss.
//! Signals are laid out time by channel (`x[t * channels + c]`), as the crate's images are
//! height by width by channel.

use crate::nn::{Layer, dot};
use crate::rng::Rng;

/// A 1D convolution with odd kernel `k`, stride 1 and `k / 2` zeros of padding at each end
/// (the output keeps the input's length): `len x cin` becomes `len x cout`. Weights are
/// `cout x (k x cin)` in (tap, ci) order, then the bias.
#[derive(Debug, Clone)]
pub struct Conv1d {
    pub len: usize,
    pub cin: usize,
    pub cout: usize,
    pub k: usize,
    pub p: Vec<f32>,
    pub g: Vec<f32>,
    patches: Vec<f32>,
}

impl Conv1d {
    /// He-normal weights, zero bias; `k` must be odd.
    pub fn new(len: usize, cin: usize, cout: usize, k: usize, rng: &mut Rng) -> Self {
        assert!(k % 2 == 1, "Conv1d: the kernel must be odd, got {k}");
        let fan = k * cin;
        let sd = (2.0 / fan as f32).sqrt();
        let mut p: Vec<f32> = (0..fan * cout).map(|_| rng.normal() * sd).collect();
        p.extend(std::iter::repeat_n(0.0, cout));
        Conv1d {
            len,
            cin,
            cout,
            k,
            g: vec![0.0; p.len()],
            p,
            patches: Vec::new(),
        }
    }
}

impl Layer for Conv1d {
    fn in_size(&self) -> usize {
        self.len * self.cin
    }
    fn out_size(&self) -> usize {
        self.len * self.cout
    }
    fn forward(&mut self, x: &[f32], batch: usize, y: &mut Vec<f32>) {
        let (len, cin, k) = (self.len, self.cin, self.k);
        let fan = k * cin;
        let half = k / 2;
        self.patches.clear();
        self.patches.resize(batch * len * fan, 0.0);
        for b in 0..batch {
            let xb = &x[b * len * cin..(b + 1) * len * cin];
            for t in 0..len {
                let dst = &mut self.patches[(b * len + t) * fan..(b * len + t + 1) * fan];
                // Taps t - half .. t + half that fall inside the signal; the rest stay 0.
                let lo = half.saturating_sub(t);
                let hi = k.min(len + half - t);
                let src = (t + lo - half) * cin;
                dst[lo * cin..hi * cin].copy_from_slice(&xb[src..src + (hi - lo) * cin]);
            }
        }
        let rows = batch * len;
        y.clear();
        y.resize(rows * self.cout, 0.0);
        let (w, bias) = self.p.split_at(fan * self.cout);
        for r in 0..rows {
            let pr = &self.patches[r * fan..(r + 1) * fan];
            for o in 0..self.cout {
                y[r * self.cout + o] = dot(pr, &w[o * fan..(o + 1) * fan]) + bias[o];
            }
        }
    }
    fn backward(&mut self, dy: &[f32], batch: usize, dx: &mut Vec<f32>) {
        let (len, cin, k, cout) = (self.len, self.cin, self.k, self.cout);
        let fan = k * cin;
        let half = k / 2;
        let (w, _) = self.p.split_at(fan * cout);
        let (dw, db) = self.g.split_at_mut(fan * cout);
        dx.clear();
        dx.resize(batch * len * cin, 0.0);
        let mut dpatch = vec![0.0f32; fan];
        for b in 0..batch {
            for t in 0..len {
                let r = b * len + t;
                let pr = &self.patches[r * fan..(r + 1) * fan];
                dpatch.iter_mut().for_each(|v| *v = 0.0);
                for o in 0..cout {
                    let gy = dy[r * cout + o];
                    if gy == 0.0 {
                        continue;
                    }
                    db[o] += gy;
                    let wo = &w[o * fan..(o + 1) * fan];
                    for ((d, &pv), (dp, &wv)) in dw[o * fan..(o + 1) * fan]
                        .iter_mut()
                        .zip(pr)
                        .zip(dpatch.iter_mut().zip(wo))
                    {
                        *d += gy * pv;
                        *dp += gy * wv;
                    }
                }
                let lo = half.saturating_sub(t);
                let hi = k.min(len + half - t);
                let dst = (b * len + t + lo - half) * cin;
                for (d, v) in dx[dst..dst + (hi - lo) * cin]
                    .iter_mut()
                    .zip(&dpatch[lo * cin..hi * cin])
                {
                    *d += v;
                }
            }
        }
    }
    fn params(&self) -> &[f32] {
        &self.p
    }
    fn params_and_grads(&mut self) -> (&mut [f32], &mut [f32]) {
        (&mut self.p, &mut self.g)
    }
}

/// Max pooling over time by `size` (stride `size`): `len x c` becomes `(len / size) x c`;
/// samples past the last whole run are dropped.
#[derive(Debug, Clone)]
pub struct MaxPool1d {
    pub len: usize,
    pub c: usize,
    pub size: usize,
    argmax: Vec<usize>,
}

impl MaxPool1d {
    pub fn new(len: usize, c: usize, size: usize) -> Self {
        MaxPool1d {
            len,
            c,
            size: size.max(1),
            argmax: Vec::new(),
        }
    }
    fn out_len(&self) -> usize {
        self.len / self.size
    }
}

impl Layer for MaxPool1d {
    fn in_size(&self) -> usize {
        self.len * self.c
    }
    fn out_size(&self) -> usize {
        self.out_len() * self.c
    }
    fn forward(&mut self, x: &[f32], batch: usize, y: &mut Vec<f32>) {
        let (ol, c, s) = (self.out_len(), self.c, self.size);
        let n_in = self.in_size();
        y.clear();
        self.argmax.clear();
        for b in 0..batch {
            for t in 0..ol {
                for ch in 0..c {
                    let mut best = b * n_in + (t * s) * c + ch;
                    for j in 1..s {
                        let i = b * n_in + (t * s + j) * c + ch;
                        if x[i] > x[best] {
                            best = i;
                        }
                    }
                    y.push(x[best]);
                    self.argmax.push(best);
                }
            }
        }
    }
    fn backward(&mut self, dy: &[f32], batch: usize, dx: &mut Vec<f32>) {
        dx.clear();
        dx.resize(batch * self.in_size(), 0.0);
        for (&i, &g) in self.argmax.iter().zip(dy) {
            dx[i] += g;
        }
    }
}

/// Softmax of each row of `logits` (`batch x n`), in place.
pub fn softmax_rows(logits: &mut [f32], n: usize) {
    for row in logits.chunks_mut(n) {
        let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut s = 0.0;
        for v in row.iter_mut() {
            *v = (*v - m).exp();
            s += *v;
        }
        row.iter_mut().for_each(|v| *v /= s);
    }
}

/// Mean softmax cross-entropy of `logits` (`labels.len() x n`) against `labels`, and its
/// gradient with respect to the logits in `dlogits` ((softmax - one-hot) / batch).
pub fn softmax_cross_entropy(
    logits: &[f32],
    labels: &[usize],
    n: usize,
    dlogits: &mut Vec<f32>,
) -> f32 {
    let batch = labels.len();
    dlogits.clear();
    dlogits.extend_from_slice(&logits[..batch * n]);
    softmax_rows(dlogits, n);
    let mut loss = 0.0f64;
    for (b, &l) in labels.iter().enumerate() {
        let row = &mut dlogits[b * n..(b + 1) * n];
        loss -= (row[l].max(1e-30) as f64).ln();
        row[l] -= 1.0;
        row.iter_mut().for_each(|v| *v /= batch as f32);
    }
    (loss / batch as f64) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::tests::grad_check;
    use crate::nn::{Dense, Relu, Sequential};

    #[test]
    fn conv1d_gradients() {
        let mut rng = Rng::new(11);
        let mut l = Conv1d::new(9, 2, 3, 5, &mut rng);
        l.p.iter_mut().rev().take(3).for_each(|b| *b = 0.3);
        let x: Vec<f32> = (0..2 * 9 * 2).map(|_| rng.normal()).collect();
        grad_check(&mut l, 2, &x, &mut rng);
    }

    #[test]
    fn conv1d_matches_a_direct_sum_with_zero_padding() {
        let mut rng = Rng::new(12);
        let (len, cin, cout, k) = (6, 2, 3, 5);
        let mut l = Conv1d::new(len, cin, cout, k, &mut rng);
        let x: Vec<f32> = (0..len * cin).map(|_| rng.normal()).collect();
        let mut y = Vec::new();
        l.forward(&x, 1, &mut y);
        for t in 0..len {
            for o in 0..cout {
                let mut s = l.p[k * cin * cout + o] as f64;
                for j in 0..k {
                    let src = t as i64 + j as i64 - 2;
                    if !(0..len as i64).contains(&src) {
                        continue;
                    }
                    for c in 0..cin {
                        s += l.p[o * k * cin + j * cin + c] as f64
                            * x[src as usize * cin + c] as f64;
                    }
                }
                let got = y[t * cout + o] as f64;
                assert!((got - s).abs() < 1e-5, "t {t} o {o}: {got} {s}");
            }
        }
    }

    #[test]
    fn maxpool_gradients_and_values() {
        let mut rng = Rng::new(13);
        // Distinct values 0.1 apart, so a finite-difference step never changes the argmax.
        let n = 2 * 7 * 3;
        let mut x: Vec<f32> = (0..n).map(|i| 0.1 * i as f32 - 2.0).collect();
        for i in (1..n).rev() {
            x.swap(i, rng.below(i + 1));
        }
        let mut l = MaxPool1d::new(7, 3, 2);
        let mut y = Vec::new();
        l.forward(&x, 2, &mut y);
        assert_eq!(y.len(), 2 * 3 * 3);
        assert_eq!(y[0], x[0].max(x[3]));
        assert_eq!(y[3 * 3 + 2], x[21 + 2].max(x[21 + 5]));
        // grad_check uses a step of 1e-2, below half the spacing.
        grad_check(&mut l, 2, &x, &mut rng);
    }

    #[test]
    fn softmax_cross_entropy_gradient_matches_finite_differences() {
        let mut rng = Rng::new(14);
        let (batch, n) = (3, 5);
        let logits: Vec<f32> = (0..batch * n).map(|_| 2.0 * rng.normal()).collect();
        let labels = [4usize, 0, 2];
        let mut d = Vec::new();
        let loss = softmax_cross_entropy(&logits, &labels, n, &mut d);
        // Against a direct computation in f64.
        let direct: f64 = labels
            .iter()
            .enumerate()
            .map(|(b, &l)| {
                let row = &logits[b * n..(b + 1) * n];
                let lse = row.iter().map(|&v| (v as f64).exp()).sum::<f64>().ln();
                lse - row[l] as f64
            })
            .sum::<f64>()
            / batch as f64;
        assert!((loss as f64 - direct).abs() < 1e-5, "{loss} {direct}");
        let h = 1e-2f32;
        let mut scratch = Vec::new();
        for i in 0..logits.len() {
            let mut lp = logits.clone();
            lp[i] += h;
            let up = softmax_cross_entropy(&lp, &labels, n, &mut scratch) as f64;
            lp[i] -= 2.0 * h;
            let dn = softmax_cross_entropy(&lp, &labels, n, &mut scratch) as f64;
            let num = (up - dn) / (2.0 * h as f64);
            assert!((num - d[i] as f64).abs() < 1e-3, "d[{i}]: {num} {}", d[i]);
        }
    }

    #[test]
    fn the_whole_sip_network_back_propagates() {
        let mut rng = Rng::new(15);
        let mut net = Sequential::new(vec![
            Box::new(Conv1d::new(8, 1, 2, 3, &mut rng)),
            Box::new(Relu::new(16)),
            Box::new(MaxPool1d::new(8, 2, 2)),
            Box::new(Conv1d::new(4, 2, 3, 3, &mut rng)),
            Box::new(Relu::new(12)),
            Box::new(Dense::new(12, 5, 1.0, &mut rng)),
        ]);
        let x: Vec<f32> = (0..2 * 8).map(|_| rng.normal()).collect();
        let labels = [1usize, 4];
        let mut d = Vec::new();
        let logits = net.forward(&x, 2).to_vec();
        softmax_cross_entropy(&logits, &labels, 5, &mut d);
        net.zero_grads();
        let dx = net.backward(&d, 2).to_vec();
        let loss = |net: &mut Sequential, x: &[f32]| -> f64 {
            let lg = net.forward(x, 2).to_vec();
            softmax_cross_entropy(&lg, &labels, 5, &mut Vec::new()) as f64
        };
        let h = 1e-3f32;
        let mut bad = 0;
        for i in 0..x.len() {
            let mut xp = x.clone();
            xp[i] += h;
            let up = loss(&mut net, &xp);
            xp[i] -= 2.0 * h;
            let dn = loss(&mut net, &xp);
            let num = (up - dn) / (2.0 * h as f64);
            // A ReLU or max kink inside the step can spoil one coordinate; allow one.
            if (num - dx[i] as f64).abs() > 1e-2 * (1.0 + num.abs()) {
                bad += 1;
            }
        }
        assert!(bad <= 1, "{bad} input gradients off");
    }
}
