//! A small hand-written numeric backend: dense and 3x3 convolution layers, ReLU, an LSTM
//! layer over sequences, a sequential container and Adam, all on f32 batches in row-major order (images height by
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

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// One LSTM layer over sequences (Hochreiter and Schmidhuber 1997, with a forget gate):
/// for each step t, gates a = W x_t + U h_(t-1) + b in the order input, forget, cell,
/// output, then c_t = f c_(t-1) + i g and h_t = o tanh(c_t). Inputs and outputs are
/// step-major (t, then the batch); a sequence whose `reset` is set at step t starts that
/// step from a zero state (an episode's first step). Parameters: W (4H x in), U (4H x H),
/// then b (4H; the forget gate's starts at 1). `backward_seq` is backpropagation through
/// the whole sequence of the last `forward_seq` (truncated at its start and at resets).
#[derive(Debug, Clone)]
pub struct Lstm {
    pub n_in: usize,
    pub n_hidden: usize,
    pub p: Vec<f32>,
    pub g: Vec<f32>,
    // The last forward pass, per step: inputs, the state entering it, gates, c and tanh(c).
    x: Vec<f32>,
    h_prev: Vec<f32>,
    c_prev: Vec<f32>,
    gates: Vec<f32>,
    c: Vec<f32>,
    tc: Vec<f32>,
    reset: Vec<bool>,
    steps: usize,
    batch: usize,
}

impl Lstm {
    pub fn new(n_in: usize, n_hidden: usize, rng: &mut Rng) -> Self {
        let h4 = 4 * n_hidden;
        let sx = (1.0 / n_in.max(1) as f32).sqrt();
        let sh = (1.0 / n_hidden as f32).sqrt();
        let mut p: Vec<f32> = (0..h4 * n_in).map(|_| rng.normal() * sx).collect();
        p.extend((0..h4 * n_hidden).map(|_| rng.normal() * sh));
        p.extend((0..h4).map(|k| {
            if (n_hidden..2 * n_hidden).contains(&k) {
                1.0
            } else {
                0.0
            }
        }));
        Lstm {
            n_in,
            n_hidden,
            g: vec![0.0; p.len()],
            p,
            x: Vec::new(),
            h_prev: Vec::new(),
            c_prev: Vec::new(),
            gates: Vec::new(),
            c: Vec::new(),
            tc: Vec::new(),
            reset: Vec::new(),
            steps: 0,
            batch: 0,
        }
    }

    /// Runs `steps` steps of `batch` sequences from the states `h0`, `c0` (batch x H each;
    /// empty: zeros), `reset` (steps x batch; empty: none) zeroing a sequence's state before
    /// a step; returns every step's h (steps x batch x H) and leaves the last h and c in
    /// `h0` and `c0`.
    pub fn forward_seq(
        &mut self,
        x: &[f32],
        steps: usize,
        batch: usize,
        h0: &mut Vec<f32>,
        c0: &mut Vec<f32>,
        reset: &[bool],
    ) -> Vec<f32> {
        let (hn, ni) = (self.n_hidden, self.n_in);
        let h4 = 4 * hn;
        let bh = batch * hn;
        h0.resize(bh, 0.0);
        c0.resize(bh, 0.0);
        self.x.clear();
        self.x.extend_from_slice(&x[..steps * batch * ni]);
        self.reset.clear();
        self.reset
            .extend((0..steps * batch).map(|k| reset.get(k).copied().unwrap_or(false)));
        self.h_prev.resize(steps * bh, 0.0);
        self.c_prev.resize(steps * bh, 0.0);
        self.gates.resize(steps * batch * h4, 0.0);
        self.c.resize(steps * bh, 0.0);
        self.tc.resize(steps * bh, 0.0);
        self.steps = steps;
        self.batch = batch;
        let mut out = vec![0.0; steps * bh];
        let zero_bias = vec![0.0; h4];
        let mut rec = vec![0.0; batch * h4];
        let (mut h, mut c) = (h0.clone(), c0.clone());
        for t in 0..steps {
            for b in 0..batch {
                if self.reset[t * batch + b] {
                    h[b * hn..(b + 1) * hn].iter_mut().for_each(|v| *v = 0.0);
                    c[b * hn..(b + 1) * hn].iter_mut().for_each(|v| *v = 0.0);
                }
            }
            self.h_prev[t * bh..(t + 1) * bh].copy_from_slice(&h);
            self.c_prev[t * bh..(t + 1) * bh].copy_from_slice(&c);
            let (w, rest) = self.p.split_at(h4 * ni);
            let (u, bias) = rest.split_at(h4 * hn);
            let a = &mut self.gates[t * batch * h4..(t + 1) * batch * h4];
            affine_forward(&x[t * batch * ni..], w, bias, ni, batch, a);
            affine_forward(&h, u, &zero_bias, hn, batch, &mut rec);
            for b in 0..batch {
                let ab = &mut a[b * h4..(b + 1) * h4];
                let rb = &rec[b * h4..(b + 1) * h4];
                for k in 0..hn {
                    let i = sigmoid(ab[k] + rb[k]);
                    let f = sigmoid(ab[hn + k] + rb[hn + k]);
                    let g = (ab[2 * hn + k] + rb[2 * hn + k]).tanh();
                    let o = sigmoid(ab[3 * hn + k] + rb[3 * hn + k]);
                    ab[k] = i;
                    ab[hn + k] = f;
                    ab[2 * hn + k] = g;
                    ab[3 * hn + k] = o;
                    let j = b * hn + k;
                    let cj = f * c[j] + i * g;
                    c[j] = cj;
                    let tcj = cj.tanh();
                    h[j] = o * tcj;
                    self.c[t * bh + j] = cj;
                    self.tc[t * bh + j] = tcj;
                }
            }
            out[t * bh..(t + 1) * bh].copy_from_slice(&h);
        }
        *h0 = h;
        *c0 = c;
        out
    }

    /// Gradients of the last `forward_seq` given `dh` (steps x batch x H, the loss's
    /// gradient at every step's output): parameter gradients are added to `g`; returns the
    /// gradient at the inputs (steps x batch x in).
    pub fn backward_seq(&mut self, dh: &[f32]) -> Vec<f32> {
        let (hn, ni, steps, batch) = (self.n_hidden, self.n_in, self.steps, self.batch);
        let h4 = 4 * hn;
        let bh = batch * hn;
        let mut dx = vec![0.0; steps * batch * ni];
        let (mut dh_next, mut dc_next) = (vec![0.0; bh], vec![0.0; bh]);
        let mut da = vec![0.0; batch * h4];
        let mut dh_prev = vec![0.0; bh];
        let mut scratch = vec![0.0; h4];
        let nw = h4 * ni;
        let nu = h4 * hn;
        for t in (0..steps).rev() {
            let gt = &self.gates[t * batch * h4..(t + 1) * batch * h4];
            for b in 0..batch {
                for k in 0..hn {
                    let j = b * hn + k;
                    let gb = &gt[b * h4..(b + 1) * h4];
                    let (i, f, g, o) = (gb[k], gb[hn + k], gb[2 * hn + k], gb[3 * hn + k]);
                    let tc = self.tc[t * bh + j];
                    let dhj = dh[t * bh + j] + dh_next[j];
                    let dc = dhj * o * (1.0 - tc * tc) + dc_next[j];
                    let dab = &mut da[b * h4..(b + 1) * h4];
                    dab[k] = dc * g * i * (1.0 - i);
                    dab[hn + k] = dc * self.c_prev[t * bh + j] * f * (1.0 - f);
                    dab[2 * hn + k] = dc * i * (1.0 - g * g);
                    dab[3 * hn + k] = dhj * tc * o * (1.0 - o);
                    dc_next[j] = dc * f;
                }
            }
            let (w, rest) = self.p.split_at(nw);
            let u = &rest[..nu];
            let (gw, grest) = self.g.split_at_mut(nw);
            let (gu, gb) = grest.split_at_mut(nu);
            affine_backward(
                &self.x[t * batch * ni..(t + 1) * batch * ni],
                w,
                &da,
                ni,
                h4,
                batch,
                gw,
                gb,
                &mut dx[t * batch * ni..(t + 1) * batch * ni],
            );
            scratch.iter_mut().for_each(|v| *v = 0.0);
            affine_backward(
                &self.h_prev[t * bh..(t + 1) * bh],
                u,
                &da,
                hn,
                h4,
                batch,
                gu,
                &mut scratch,
                &mut dh_prev,
            );
            for b in 0..batch {
                let cut = self.reset[t * batch + b];
                for k in 0..hn {
                    let j = b * hn + k;
                    dh_next[j] = if cut { 0.0 } else { dh_prev[j] };
                    if cut {
                        dc_next[j] = 0.0;
                    }
                }
            }
        }
        dx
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

    /// Central differences of L = sum(c * h_t) over 5 steps of 3 sequences (one reset in
    /// the middle, a non-zero starting state) against `backward_seq`: every parameter (the
    /// input weights, the recurrent weights and the biases of all four gates) and every input.
    #[test]
    #[allow(clippy::needless_range_loop)]
    fn lstm_gradients_through_time() {
        let mut rng = Rng::new(11);
        let (ni, hn, steps, batch) = (3, 4, 5, 3);
        let mut l = Lstm::new(ni, hn, &mut rng);
        l.p.iter_mut().for_each(|p| *p += 0.05 * rng.normal());
        let x = random_input(steps * batch * ni, &mut rng);
        let h0 = random_input(batch * hn, &mut rng);
        let c0 = random_input(batch * hn, &mut rng);
        let mut reset = vec![false; steps * batch];
        reset[2 * batch + 1] = true;
        let c: Vec<f32> = random_input(steps * batch * hn, &mut rng);
        let loss = |l: &mut Lstm, x: &[f32]| -> f64 {
            let (mut h, mut cc) = (h0.clone(), c0.clone());
            let y = l.forward_seq(x, steps, batch, &mut h, &mut cc, &reset);
            y.iter().zip(&c).map(|(&a, &b)| a as f64 * b as f64).sum()
        };
        let (mut h, mut cc) = (h0.clone(), c0.clone());
        l.forward_seq(&x, steps, batch, &mut h, &mut cc, &reset);
        l.g.iter_mut().for_each(|v| *v = 0.0);
        let dx = l.backward_seq(&c);
        let analytic = l.g.clone();
        let h = 1e-2f32;
        let close = |num: f64, ana: f64, what: &str| {
            assert!(
                (num - ana).abs() < 1e-2 * (1.0 + num.abs().max(ana.abs())),
                "{what}: numeric {num} analytic {ana}"
            );
        };
        for i in 0..l.p.len() {
            let p0 = l.p[i];
            l.p[i] = p0 + h;
            let lp = loss(&mut l, &x);
            l.p[i] = p0 - h;
            let lm = loss(&mut l, &x);
            l.p[i] = p0;
            close(
                (lp - lm) / (2.0 * h as f64),
                analytic[i] as f64,
                &format!("dp[{i}]"),
            );
        }
        let mut xp = x.clone();
        for i in 0..x.len() {
            let x0 = xp[i];
            xp[i] = x0 + h;
            let lp = loss(&mut l, &xp);
            xp[i] = x0 - h;
            let lm = loss(&mut l, &xp);
            xp[i] = x0;
            close(
                (lp - lm) / (2.0 * h as f64),
                dx[i] as f64,
                &format!("dx[{i}]"),
            );
        }
        // Every gate's block of W, U and b gets a gradient, and the recurrent weights
        // matter: the gradient reaches step 0's input from the loss at later steps only.
        let (nw, nu) = (4 * hn * ni, 4 * hn * hn);
        for gate in 0..4 {
            for (off, n_cols) in [(0, ni), (nw, hn)] {
                let block = &analytic[off + gate * hn * n_cols..off + (gate + 1) * hn * n_cols];
                assert!(block.iter().any(|&v| v.abs() > 1e-4), "gate {gate}");
            }
            let bias = &analytic[nw + nu + gate * hn..nw + nu + (gate + 1) * hn];
            assert!(bias.iter().any(|&v| v.abs() > 1e-4), "gate {gate} bias");
        }
        let mut only_last = vec![0.0; c.len()];
        only_last[(steps - 1) * batch * hn..].copy_from_slice(&c[(steps - 1) * batch * hn..]);
        let (mut h, mut cc) = (h0.clone(), c0.clone());
        l.forward_seq(&x, steps, batch, &mut h, &mut cc, &reset);
        let dx_last = l.backward_seq(&only_last);
        assert!(dx_last[..ni].iter().any(|&v| v.abs() > 1e-6), "{dx_last:?}");
        // Sequence 1 was reset at step 2: nothing flows back past it.
        assert!(dx_last[ni..2 * ni].iter().all(|&v| v == 0.0), "{dx_last:?}");
        // The state is carried: two calls of 2 and 3 steps equal one of 5.
        let (mut h1, mut c1) = (h0.clone(), c0.clone());
        let full = l.forward_seq(&x, steps, batch, &mut h1, &mut c1, &reset);
        let (mut h2, mut c2) = (h0.clone(), c0.clone());
        let a = l.forward_seq(&x, 2, batch, &mut h2, &mut c2, &reset[..2 * batch]);
        let b = l.forward_seq(
            &x[2 * batch * ni..],
            3,
            batch,
            &mut h2,
            &mut c2,
            &reset[2 * batch..],
        );
        assert_eq!([a, b].concat(), full);
        assert_eq!((h1, c1), (h2, c2));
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
