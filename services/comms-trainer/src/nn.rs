//! A small hand-written numeric backend: dense and 3x3 convolution layers, ReLU, a
//! sequential container and Adam, all on f32 batches in row-major order (images height by
//! width by channel). Written by hand instead of burn or candle to keep the build small;
//! every layer's backward pass is checked against central finite differences in the tests.

use crate::rng::Rng;

/// A differentiable layer over a batch. `forward` keeps what `backward` needs;
/// `backward` adds parameter gradients to `grads` and writes the input gradient.
pub trait Layer: Send + std::fmt::Debug {
    fn in_size(&self) -> usize;
    fn out_size(&self) -> usize;
    fn forward(&mut self, x: &[f32], batch: usize, y: &mut Vec<f32>);
    fn backward(&mut self, dy: &[f32], batch: usize, dx: &mut Vec<f32>);
    fn params(&self) -> &[f32] {
        &[]
    }
    fn params_and_grads(&mut self) -> (&mut [f32], &mut [f32]) {
        (&mut [], &mut [])
    }
    fn zero_grads(&mut self) {
        let (_, g) = self.params_and_grads();
        g.iter_mut().for_each(|x| *x = 0.0);
    }
}

/// Dot product with 8 independent accumulators, so the compiler can keep them in one
/// vector register (a single running sum would serialise on the add latency).
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 8];
    let mut ca = a.chunks_exact(8);
    let mut cb = b.chunks_exact(8);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        s += x * y;
    }
    s
}

#[inline]
fn axpy(alpha: f32, x: &[f32], y: &mut [f32]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

/// y[b] = W x[b] + bias for rows of `x` (batch x in); W is out x in, row-major.
fn affine_forward(x: &[f32], w: &[f32], bias: &[f32], n_in: usize, rows: usize, y: &mut [f32]) {
    let n_out = bias.len();
    for r in 0..rows {
        let xr = &x[r * n_in..(r + 1) * n_in];
        let yr = &mut y[r * n_out..(r + 1) * n_out];
        for o in 0..n_out {
            yr[o] = dot(xr, &w[o * n_in..(o + 1) * n_in]) + bias[o];
        }
    }
}

/// Gradients of `affine_forward`: dW += dy^T x, dbias += sum dy, dx = dy W.
#[allow(clippy::too_many_arguments)]
fn affine_backward(
    x: &[f32],
    w: &[f32],
    dy: &[f32],
    n_in: usize,
    n_out: usize,
    rows: usize,
    dw: &mut [f32],
    dbias: &mut [f32],
    dx: &mut [f32],
) {
    dx[..rows * n_in].iter_mut().for_each(|v| *v = 0.0);
    for r in 0..rows {
        let xr = &x[r * n_in..(r + 1) * n_in];
        let dyr = &dy[r * n_out..(r + 1) * n_out];
        let dxr = &mut dx[r * n_in..(r + 1) * n_in];
        for o in 0..n_out {
            let g = dyr[o];
            if g == 0.0 {
                continue;
            }
            dbias[o] += g;
            axpy(g, xr, &mut dw[o * n_in..(o + 1) * n_in]);
            axpy(g, &w[o * n_in..(o + 1) * n_in], dxr);
        }
    }
}

/// A fully connected layer; parameters are W (out x in) then the bias.
#[derive(Debug, Clone)]
pub struct Dense {
    pub n_in: usize,
    pub n_out: usize,
    pub p: Vec<f32>,
    pub g: Vec<f32>,
    x: Vec<f32>,
}

impl Dense {
    /// He-normal weights (scaled by `gain`), zero bias.
    pub fn new(n_in: usize, n_out: usize, gain: f32, rng: &mut Rng) -> Self {
        let sd = gain * (2.0 / n_in as f32).sqrt();
        let mut p: Vec<f32> = (0..n_in * n_out).map(|_| rng.normal() * sd).collect();
        p.extend(std::iter::repeat_n(0.0, n_out));
        Dense {
            n_in,
            n_out,
            g: vec![0.0; p.len()],
            p,
            x: Vec::new(),
        }
    }
}

impl Layer for Dense {
    fn in_size(&self) -> usize {
        self.n_in
    }
    fn out_size(&self) -> usize {
        self.n_out
    }
    fn forward(&mut self, x: &[f32], batch: usize, y: &mut Vec<f32>) {
        self.x.clear();
        self.x.extend_from_slice(&x[..batch * self.n_in]);
        y.resize(batch * self.n_out, 0.0);
        let (w, b) = self.p.split_at(self.n_in * self.n_out);
        affine_forward(x, w, b, self.n_in, batch, y);
    }
    fn backward(&mut self, dy: &[f32], batch: usize, dx: &mut Vec<f32>) {
        dx.resize(batch * self.n_in, 0.0);
        let (w, _) = self.p.split_at(self.n_in * self.n_out);
        let (dw, db) = self.g.split_at_mut(self.n_in * self.n_out);
        affine_backward(&self.x, w, dy, self.n_in, self.n_out, batch, dw, db, dx);
    }
    fn params(&self) -> &[f32] {
        &self.p
    }
    fn params_and_grads(&mut self) -> (&mut [f32], &mut [f32]) {
        (&mut self.p, &mut self.g)
    }
}

/// A 3x3 convolution without padding, stride 1 (an h x w x cin image becomes
/// (h-2) x (w-2) x cout), computed as im2col then an affine map per output pixel.
/// Weights are cout x (3 x 3 x cin) in (ky, kx, ci) order, then the bias.
#[derive(Debug, Clone)]
pub struct Conv3x3 {
    pub h: usize,
    pub w: usize,
    pub cin: usize,
    pub cout: usize,
    pub p: Vec<f32>,
    pub g: Vec<f32>,
    patches: Vec<f32>,
    dpatches: Vec<f32>,
}

impl Conv3x3 {
    pub fn new(h: usize, w: usize, cin: usize, cout: usize, rng: &mut Rng) -> Self {
        let k = 9 * cin;
        let sd = (2.0 / k as f32).sqrt();
        let mut p: Vec<f32> = (0..k * cout).map(|_| rng.normal() * sd).collect();
        p.extend(std::iter::repeat_n(0.0, cout));
        Conv3x3 {
            h,
            w,
            cin,
            cout,
            g: vec![0.0; p.len()],
            p,
            patches: Vec::new(),
            dpatches: Vec::new(),
        }
    }
    fn out_hw(&self) -> (usize, usize) {
        (self.h - 2, self.w - 2)
    }
}

impl Layer for Conv3x3 {
    fn in_size(&self) -> usize {
        self.h * self.w * self.cin
    }
    fn out_size(&self) -> usize {
        let (oh, ow) = self.out_hw();
        oh * ow * self.cout
    }
    fn forward(&mut self, x: &[f32], batch: usize, y: &mut Vec<f32>) {
        let (oh, ow) = self.out_hw();
        let k = 9 * self.cin;
        let run = 3 * self.cin; // one kernel row is contiguous in an HWC image
        let rows = batch * oh * ow;
        self.patches.resize(rows * k, 0.0);
        let img = self.in_size();
        for b in 0..batch {
            let xb = &x[b * img..(b + 1) * img];
            for oy in 0..oh {
                for ox in 0..ow {
                    let r = (b * oh + oy) * ow + ox;
                    let dst = &mut self.patches[r * k..(r + 1) * k];
                    for ky in 0..3 {
                        let src = ((oy + ky) * self.w + ox) * self.cin;
                        dst[ky * run..(ky + 1) * run].copy_from_slice(&xb[src..src + run]);
                    }
                }
            }
        }
        y.resize(rows * self.cout, 0.0);
        let (w, bias) = self.p.split_at(k * self.cout);
        affine_forward(&self.patches, w, bias, k, rows, y);
    }
    fn backward(&mut self, dy: &[f32], batch: usize, dx: &mut Vec<f32>) {
        let (oh, ow) = self.out_hw();
        let k = 9 * self.cin;
        let run = 3 * self.cin;
        let rows = batch * oh * ow;
        self.dpatches.resize(rows * k, 0.0);
        let (w, _) = self.p.split_at(k * self.cout);
        let (dw, db) = self.g.split_at_mut(k * self.cout);
        affine_backward(
            &self.patches,
            w,
            dy,
            k,
            self.cout,
            rows,
            dw,
            db,
            &mut self.dpatches,
        );
        let img = self.in_size();
        dx.clear();
        dx.resize(batch * img, 0.0);
        for b in 0..batch {
            let dxb = &mut dx[b * img..(b + 1) * img];
            for oy in 0..oh {
                for ox in 0..ow {
                    let r = (b * oh + oy) * ow + ox;
                    let src = &self.dpatches[r * k..(r + 1) * k];
                    for ky in 0..3 {
                        let d = ((oy + ky) * self.w + ox) * self.cin;
                        for (t, v) in dxb[d..d + run]
                            .iter_mut()
                            .zip(&src[ky * run..(ky + 1) * run])
                        {
                            *t += v;
                        }
                    }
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

/// max(0, x) elementwise.
#[derive(Debug, Clone)]
pub struct Relu {
    pub n: usize,
    /// The slope below 0: 0 for the plain ReLU, a small positive value for the leaky one
    /// (a unit whose input is negative for every sample still gets a gradient).
    pub slope: f32,
    x: Vec<f32>,
}

impl Relu {
    pub fn new(n: usize) -> Self {
        Self::leaky(n, 0.0)
    }
    pub fn leaky(n: usize, slope: f32) -> Self {
        Relu {
            n,
            slope,
            x: Vec::new(),
        }
    }
}

impl Layer for Relu {
    fn in_size(&self) -> usize {
        self.n
    }
    fn out_size(&self) -> usize {
        self.n
    }
    fn forward(&mut self, x: &[f32], batch: usize, y: &mut Vec<f32>) {
        let n = batch * self.n;
        self.x.clear();
        self.x.extend_from_slice(&x[..n]);
        y.clear();
        let a = self.slope;
        y.extend(x[..n].iter().map(|&v| if v > 0.0 { v } else { a * v }));
    }
    fn backward(&mut self, dy: &[f32], batch: usize, dx: &mut Vec<f32>) {
        let n = batch * self.n;
        dx.clear();
        dx.extend(
            dy[..n]
                .iter()
                .zip(&self.x)
                .map(|(&g, &x)| if x > 0.0 { g } else { self.slope * g }),
        );
    }
}

/// Layers applied in order.
#[derive(Debug, Default)]
pub struct Sequential {
    pub layers: Vec<Box<dyn Layer>>,
    acts: Vec<Vec<f32>>,
    grads: Vec<Vec<f32>>,
}

impl Sequential {
    pub fn new(layers: Vec<Box<dyn Layer>>) -> Self {
        let n = layers.len();
        Sequential {
            layers,
            acts: vec![Vec::new(); n + 1],
            grads: vec![Vec::new(); n + 1],
        }
    }
    pub fn in_size(&self) -> usize {
        self.layers.first().map_or(0, |l| l.in_size())
    }
    pub fn out_size(&self) -> usize {
        self.layers.last().map_or(0, |l| l.out_size())
    }
    pub fn forward(&mut self, x: &[f32], batch: usize) -> &[f32] {
        let n = batch * self.in_size();
        self.acts[0].clear();
        self.acts[0].extend_from_slice(&x[..n]);
        for i in 0..self.layers.len() {
            let (lo, hi) = self.acts.split_at_mut(i + 1);
            self.layers[i].forward(&lo[i], batch, &mut hi[0]);
        }
        &self.acts[self.layers.len()]
    }
    /// Back-propagates `dy` (the loss gradient at the output of the last forward) and
    /// returns the gradient at the input.
    pub fn backward(&mut self, dy: &[f32], batch: usize) -> &[f32] {
        let n = self.layers.len();
        self.grads[n].clear();
        self.grads[n].extend_from_slice(dy);
        for i in (0..n).rev() {
            let (lo, hi) = self.grads.split_at_mut(i + 1);
            self.layers[i].backward(&hi[0], batch, &mut lo[i]);
        }
        &self.grads[0]
    }
    pub fn zero_grads(&mut self) {
        self.layers.iter_mut().for_each(|l| l.zero_grads());
    }
    /// The output of layer `i - 1` of the last forward pass (0: the input).
    pub fn activation(&self, i: usize) -> &[f32] {
        &self.acts[i]
    }
    pub fn n_params(&self) -> usize {
        self.layers.iter().map(|l| l.params().len()).sum()
    }
}

/// Adam (Kingma and Ba 2015) over any list of parameter slices, with its moments in one
/// flat vector in the order the slices are visited.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub t: u64,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
}

impl Adam {
    pub fn new(n_params: usize) -> Self {
        Adam {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
            m: vec![0.0; n_params],
            v: vec![0.0; n_params],
        }
    }
    /// One update with learning rate `lr`, the gradients first scaled by `scale` (used to
    /// clip the global norm).
    pub fn step<'a>(
        &mut self,
        lr: f32,
        scale: f32,
        params: impl Iterator<Item = (&'a mut [f32], &'a mut [f32])>,
    ) {
        self.t += 1;
        let bc1 = 1.0 - self.beta1.powi(self.t.min(i32::MAX as u64) as i32);
        let bc2 = 1.0 - self.beta2.powi(self.t.min(i32::MAX as u64) as i32);
        let step = lr * bc2.sqrt() / bc1;
        let mut off = 0;
        for (p, g) in params {
            let n = p.len();
            let m = &mut self.m[off..off + n];
            let v = &mut self.v[off..off + n];
            for i in 0..n {
                let gi = g[i] * scale;
                m[i] = self.beta1 * m[i] + (1.0 - self.beta1) * gi;
                v[i] = self.beta2 * v[i] + (1.0 - self.beta2) * gi * gi;
                p[i] -= step * m[i] / (v[i].sqrt() + self.eps);
            }
            off += n;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Checks a layer's input and parameter gradients of L = sum(c * y) against central
    /// differences, in f64 sums of f32 evaluations.
    #[allow(clippy::needless_range_loop)]
    pub(crate) fn grad_check(layer: &mut dyn Layer, batch: usize, x: &[f32], rng: &mut Rng) {
        let mut y = Vec::new();
        layer.forward(x, batch, &mut y);
        let c: Vec<f32> = (0..y.len()).map(|_| rng.normal()).collect();
        layer.zero_grads();
        let mut dx = Vec::new();
        layer.backward(&c, batch, &mut dx);
        let analytic_p: Vec<f32> = {
            let (_, g) = layer.params_and_grads();
            g.to_vec()
        };
        let loss = |layer: &mut dyn Layer, x: &[f32]| -> f64 {
            let mut y = Vec::new();
            layer.forward(x, batch, &mut y);
            y.iter().zip(&c).map(|(&a, &b)| a as f64 * b as f64).sum()
        };
        let h = 1e-2f32;
        let close = |num: f64, ana: f64, what: &str| {
            let tol = 2e-2 * (1.0 + num.abs().max(ana.abs()));
            assert!(
                (num - ana).abs() < tol,
                "{what}: numeric {num} analytic {ana}"
            );
        };
        let mut xp = x.to_vec();
        for i in 0..x.len() {
            let x0 = xp[i];
            xp[i] = x0 + h;
            let lp = loss(layer, &xp);
            xp[i] = x0 - h;
            let lm = loss(layer, &xp);
            xp[i] = x0;
            close(
                (lp - lm) / (2.0 * h as f64),
                dx[i] as f64,
                &format!("dx[{i}]"),
            );
        }
        let np = layer.params().len();
        for i in 0..np {
            let p0 = layer.params()[i];
            layer.params_and_grads().0[i] = p0 + h;
            let lp = loss(layer, x);
            layer.params_and_grads().0[i] = p0 - h;
            let lm = loss(layer, x);
            layer.params_and_grads().0[i] = p0;
            close(
                (lp - lm) / (2.0 * h as f64),
                analytic_p[i] as f64,
                &format!("dp[{i}]"),
            );
        }
    }

    fn random_input(n: usize, rng: &mut Rng) -> Vec<f32> {
        (0..n).map(|_| rng.normal()).collect()
    }

    #[test]
    fn dense_gradients() {
        let mut rng = Rng::new(1);
        let mut l = Dense::new(7, 5, 1.0, &mut rng);
        l.p.iter_mut().for_each(|p| *p += 0.1); // non-zero bias
        let x = random_input(3 * 7, &mut rng);
        grad_check(&mut l, 3, &x, &mut rng);
    }

    #[test]
    fn conv_gradients() {
        let mut rng = Rng::new(2);
        let mut l = Conv3x3::new(5, 6, 2, 3, &mut rng);
        let x = random_input(2 * 5 * 6 * 2, &mut rng);
        grad_check(&mut l, 2, &x, &mut rng);
    }

    #[test]
    fn conv_matches_a_direct_sum() {
        let mut rng = Rng::new(3);
        let mut l = Conv3x3::new(4, 5, 2, 3, &mut rng);
        l.p.iter_mut().skip(9 * 2 * 3).for_each(|b| *b = 0.5);
        let x = random_input(4 * 5 * 2, &mut rng);
        let mut y = Vec::new();
        l.forward(&x, 1, &mut y);
        for oy in 0..2 {
            for ox in 0..3 {
                for co in 0..3 {
                    let mut s = 0.5f64;
                    for ky in 0..3 {
                        for kx in 0..3 {
                            for ci in 0..2 {
                                let w = l.p[co * 18 + (ky * 3 + kx) * 2 + ci] as f64;
                                s += w * x[((oy + ky) * 5 + ox + kx) * 2 + ci] as f64;
                            }
                        }
                    }
                    let got = y[(oy * 3 + ox) * 3 + co] as f64;
                    assert!((got - s).abs() < 1e-5, "{got} {s}");
                }
            }
        }
    }

    #[test]
    fn relu_gradients() {
        let mut rng = Rng::new(4);
        let mut l = Relu::new(11);
        // Keep inputs away from the kink at 0, where the derivative is undefined.
        let x: Vec<f32> = random_input(2 * 11, &mut rng)
            .into_iter()
            .map(|v| if v.abs() < 0.1 { v.signum() * 0.5 } else { v })
            .collect();
        grad_check(&mut l, 2, &x, &mut rng);
        let mut leaky = Relu::leaky(11, 0.05);
        grad_check(&mut leaky, 2, &x, &mut rng);
        // Below 0 the leaky unit passes slope x, and its gradient is not zero there.
        let mut y = Vec::new();
        leaky.forward(&[-2.0; 11], 1, &mut y);
        assert!(y.iter().all(|&v| (v + 0.1).abs() < 1e-7), "{y:?}");
        let mut dx = Vec::new();
        leaky.backward(&[1.0; 11], 1, &mut dx);
        assert!(dx.iter().all(|&g| (g - 0.05).abs() < 1e-7), "{dx:?}");
    }

    #[test]
    fn sequential_gradients_through_conv_relu_dense() {
        let mut rng = Rng::new(5);
        let mut net = Sequential::new(vec![
            Box::new(Conv3x3::new(5, 5, 3, 4, &mut rng)),
            Box::new(Relu::new(3 * 3 * 4)),
            Box::new(Dense::new(36, 3, 1.0, &mut rng)),
        ]);
        let x = random_input(2 * 75, &mut rng);
        let y = net.forward(&x, 2).to_vec();
        let c: Vec<f32> = (0..y.len()).map(|_| rng.normal()).collect();
        net.zero_grads();
        let dx = net.backward(&c, 2).to_vec();
        let loss = |net: &mut Sequential, x: &[f32]| -> f64 {
            let y = net.forward(x, 2);
            y.iter().zip(&c).map(|(&a, &b)| a as f64 * b as f64).sum()
        };
        let h = 1e-3f32;
        let mut xp = x.clone();
        let mut checked = 0;
        for i in 0..x.len() {
            let x0 = xp[i];
            xp[i] = x0 + h;
            let lp = loss(&mut net, &xp);
            xp[i] = x0 - h;
            let lm = loss(&mut net, &xp);
            xp[i] = x0;
            let num = (lp - lm) / (2.0 * h as f64);
            assert!(
                (num - dx[i] as f64).abs() < 2e-2 * (1.0 + num.abs()),
                "dx[{i}] {num} {}",
                dx[i]
            );
            checked += 1;
        }
        assert_eq!(checked, 150);
    }

    #[test]
    fn adam_minimises_a_quadratic() {
        // f(p) = sum (p - 3)^2: Adam with lr 0.1 reaches p = 3.
        let mut p = vec![0.0f32, 10.0, -4.0];
        let mut adam = Adam::new(3);
        for _ in 0..500 {
            let mut g: Vec<f32> = p.iter().map(|&x| 2.0 * (x - 3.0)).collect();
            adam.step(0.1, 1.0, std::iter::once((&mut p[..], &mut g[..])));
        }
        assert!(p.iter().all(|&x| (x - 3.0).abs() < 1e-2), "{p:?}");
        // The first step moves every parameter by lr, whatever its gradient's scale.
        let mut q = vec![0.0f32, 0.0];
        let mut g = [1e-3f32, 1e3];
        let mut a = Adam::new(2);
        a.step(0.01, 1.0, std::iter::once((&mut q[..], &mut g[..])));
        assert!(q.iter().all(|&x| (x + 0.01).abs() < 1e-4), "{q:?}");
    }
}
