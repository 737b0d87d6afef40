//! The agents' Q-networks behind a small trait, so the numeric backend can be swapped.
//!
//! Speaker (thesis section 4.5 and fig. C.1): a 2-layer CNN over its 9x9x3 view (3x3
//! convolutions without padding, 8 channels each, ReLU: 9x9 -> 7x7 -> 5x5), a dense layer to
//! the `features`-wide representation s (8 or 16), then a fully connected head. In the
//! situated regime one extra input joins s before the head: whether the listener asked
//! (stayed) on the previous step, i.e. whether this message will be delivered.
//!
//! Listener: its view is at most 3 pixels (9 numbers), too small for a 3x3 convolution, so
//! its encoder is one dense layer over the view concatenated with the one-hot message(s),
//! then the same fully connected head.
//!
//! Listener with memory ([`LstmNet`]): the same dense encoder, an LSTM layer over the
//! episode's steps, then the head; its recurrent state is carried from step to step and
//! zeroed at each episode's start.

use crate::nn::{Adam, Conv3x3, Dense, Layer, Lstm, Relu, Sequential};
use crate::rng::Rng;

/// A Q-function over batches of observations: what the trainer needs from a backend.
pub trait QNetwork: Send {
    fn n_actions(&self) -> usize;
    /// Q values (batch x n_actions) of `obs` (batch x obs size) with `extra` inputs
    /// (batch x extra size) joined to the encoder's output.
    fn q_values(&mut self, obs: &[f32], extra: &[f32], batch: usize) -> Vec<f32>;
    /// One Adam step on the mean of 0.5 (Q(s, a) - target)^2 over the batch; returns that
    /// loss before the step.
    fn train_batch(
        &mut self,
        obs: &[f32],
        extra: &[f32],
        batch: usize,
        actions: &[usize],
        targets: &[f32],
        lr: f32,
    ) -> f32;
    /// Every parameter and optimizer moment, for checkpoints.
    fn save(&self) -> Vec<f32>;
    /// Diagnostics: per hidden layer, the share of units dead over these inputs (none for
    /// backends without hidden layers).
    fn dead_units(&mut self, _obs: &[f32], _extra: &[f32], _batch: usize) -> Vec<f32> {
        Vec::new()
    }
    fn load(&mut self, data: &[f32]) -> anyhow::Result<()>;
    /// Numbers of recurrent state per sample (0: a network without memory).
    fn state_size(&self) -> usize {
        0
    }
    /// One step of `batch` sequences from their recurrent states (`state`, batch x
    /// `state_size`, updated in place); without memory the same as `q_values`.
    fn q_step(&mut self, obs: &[f32], extra: &[f32], batch: usize, _state: &mut [f32]) -> Vec<f32> {
        self.q_values(obs, extra, batch)
    }
    /// Q values of every step of `seq`; without memory the same as `q_values` over all
    /// its rows.
    fn q_sequence(&mut self, seq: Sequences) -> Vec<f32> {
        self.q_values(seq.obs, &[], seq.steps * seq.batch)
    }
    /// One Adam step on the mean of 0.5 (Q(s, a) - target)^2 over every step of `seq`,
    /// backpropagated through time (without memory: `train_batch` over its rows).
    fn train_sequence(
        &mut self,
        seq: Sequences,
        actions: &[usize],
        targets: &[f32],
        lr: f32,
    ) -> f32 {
        let rows = seq.steps * seq.batch;
        self.train_batch(seq.obs, &[], rows, actions, targets, lr)
    }
}

/// `steps` steps of `batch` sequences of observations (step-major: step, then sequence),
/// each starting from its recurrent state in `state0` (batch x `state_size`; empty: zeros)
/// and restarting from zero at the steps where `reset` (steps x batch; empty: none) is set.
#[derive(Debug, Clone, Copy)]
pub struct Sequences<'a> {
    pub obs: &'a [f32],
    pub steps: usize,
    pub batch: usize,
    pub state0: &'a [f32],
    pub reset: &'a [bool],
}

impl<'a> Sequences<'a> {
    /// One step of `batch` sequences from a zero state (episodes' first steps).
    pub fn first_steps(obs: &'a [f32], batch: usize) -> Self {
        Sequences {
            obs,
            steps: 1,
            batch,
            state0: &[],
            reset: &[],
        }
    }
}

/// The squared TD loss's gradient at the Q values: (Q(s, a) - target) / batch at the taken
/// action, 0 elsewhere; returns it with the mean loss.
fn td_gradient(q: &[f32], n_actions: usize, actions: &[usize], targets: &[f32]) -> (Vec<f32>, f32) {
    let batch = actions.len();
    let mut dq = vec![0.0; batch * n_actions];
    let mut loss = 0.0;
    for b in 0..batch {
        let err = q[b * n_actions + actions[b]] - targets[b];
        loss += 0.5 * err * err;
        dq[b * n_actions + actions[b]] = err / batch as f32;
    }
    (dq, loss / batch.max(1) as f32)
}

/// The global gradient norm's clip factor, then one Adam step over `layers`' parameters.
fn clipped_adam_step<'a>(
    adam: &mut Adam,
    lr: f32,
    clip: f32,
    grads: impl Iterator<Item = (&'a mut [f32], &'a mut [f32])>,
) {
    let pairs: Vec<(&mut [f32], &mut [f32])> = grads.collect();
    let sq: f64 = pairs
        .iter()
        .map(|(_, g)| g.iter().map(|&x| x as f64 * x as f64).sum::<f64>())
        .sum();
    let norm = sq.sqrt() as f32;
    let scale = if norm > clip { clip / norm } else { 1.0 };
    adam.step(lr, scale, pairs.into_iter());
}

/// Every parameter, then Adam's moments and its step count (two exact 24-bit halves).
fn save_params<'a>(params: impl Iterator<Item = &'a [f32]>, adam: &Adam) -> Vec<f32> {
    let mut out = Vec::new();
    for p in params {
        out.extend_from_slice(p);
    }
    out.extend_from_slice(&adam.m);
    out.extend_from_slice(&adam.v);
    out.push((adam.t & 0xFF_FFFF) as f32);
    out.push((adam.t >> 24) as f32);
    out
}

/// The inverse of [`save_params`]; refuses data of the wrong length.
fn load_params<'a>(
    data: &[f32],
    params: impl Iterator<Item = &'a mut [f32]>,
    adam: &mut Adam,
) -> anyhow::Result<()> {
    let n = adam.m.len();
    anyhow::ensure!(
        data.len() == 3 * n + 2,
        "checkpoint holds {} numbers, this network needs {}",
        data.len(),
        3 * n + 2
    );
    let mut off = 0;
    for p in params {
        p.copy_from_slice(&data[off..off + p.len()]);
        off += p.len();
    }
    adam.m.copy_from_slice(&data[n..2 * n]);
    adam.v.copy_from_slice(&data[2 * n..3 * n]);
    adam.t = data[3 * n] as u64 | ((data[3 * n + 1] as u64) << 24);
    Ok(())
}

/// Optional encoder, then the head, on the hand-written backend.
#[derive(Debug)]
pub struct HandNet {
    encoder: Sequential,
    head: Sequential,
    obs_size: usize,
    extra_size: usize,
    n_actions: usize,
    adam: Adam,
    grad_clip: f32,
    joined: Vec<f32>,
    /// Message-gated head (listener): the last `gate` inputs are the message's one-hot, and
    /// the head sees the outer product of (s, 1) with (message one-hot, nothing-received),
    /// so each message has its own head weights over the view's representation. 0: off.
    gate: usize,
    gates: Vec<f32>,
    view: Vec<f32>,
}

impl HandNet {
    /// The speaker's network: CNN encoder over 9x9x3, head to `n_actions`.
    pub fn speaker(
        features: usize,
        hidden: usize,
        extra: usize,
        n_actions: usize,
        rng: &mut Rng,
    ) -> Self {
        Self::speaker_with(features, hidden, extra, n_actions, 0.0, rng)
    }

    /// The speaker's network with ReLUs of slope `leak` below 0 (0: plain ReLU).
    pub fn speaker_with(
        features: usize,
        hidden: usize,
        extra: usize,
        n_actions: usize,
        leak: f32,
        rng: &mut Rng,
    ) -> Self {
        let c = 8;
        let encoder = Sequential::new(vec![
            Box::new(Conv3x3::new(9, 9, 3, c, rng)),
            Box::new(Relu::leaky(7 * 7 * c, leak)),
            Box::new(Conv3x3::new(7, 7, c, c, rng)),
            Box::new(Relu::leaky(5 * 5 * c, leak)),
            Box::new(Dense::new(5 * 5 * c, features, 1.0, rng)),
            Box::new(Relu::leaky(features, leak)),
        ]);
        Self::build(
            encoder,
            9 * 9 * 3,
            features,
            hidden,
            extra,
            n_actions,
            leak,
            rng,
        )
    }

    /// Diagnostics: for each ReLU layer (encoder, then head), the share of its units that
    /// are not positive for any of the `batch` inputs (dead units: no gradient reaches
    /// them), after a forward pass over `obs`.
    pub fn dead_units(&mut self, obs: &[f32], extra: &[f32], batch: usize) -> Vec<f32> {
        self.forward(obs, extra, batch);
        let mut out = Vec::new();
        for seq in [&self.encoder, &self.head] {
            for (i, l) in seq.layers.iter().enumerate() {
                if l.params().is_empty() && i > 0 {
                    let n = l.out_size();
                    let y = seq.activation(i + 1);
                    let dead = (0..n)
                        .filter(|&u| (0..batch).all(|b| y[b * n + u] <= 0.0))
                        .count();
                    out.push(dead as f32 / n as f32);
                }
            }
        }
        out
    }

    /// The listener's network: dense encoder over its inputs, head to `n_actions`.
    pub fn listener(
        inputs: usize,
        features: usize,
        hidden: usize,
        n_actions: usize,
        rng: &mut Rng,
    ) -> Self {
        Self::listener_with(inputs, 0, features, hidden, n_actions, 0.0, rng)
    }

    /// The listener's network with ReLUs of slope `leak` below 0 (0: plain ReLU) and, if
    /// `gate` > 0, a message-gated head over the last `gate` inputs (see [`HandNet`]'s
    /// `gate`); the encoder then sees the view only.
    pub fn listener_with(
        inputs: usize,
        gate: usize,
        features: usize,
        hidden: usize,
        n_actions: usize,
        leak: f32,
        rng: &mut Rng,
    ) -> Self {
        assert!(gate <= inputs, "gate {gate} > inputs {inputs}");
        let encoder = Sequential::new(vec![
            Box::new(Dense::new(inputs - gate, features, 1.0, rng)),
            Box::new(Relu::leaky(features, leak)),
        ]);
        let head_in = if gate > 0 {
            (features + 1) * (gate + 1)
        } else {
            features
        };
        let mut net = Self::build(encoder, inputs, head_in, hidden, 0, n_actions, leak, rng);
        net.gate = gate;
        net
    }

    #[allow(clippy::too_many_arguments)]
    fn build(
        encoder: Sequential,
        obs_size: usize,
        features: usize,
        hidden: usize,
        extra: usize,
        n_actions: usize,
        leak: f32,
        rng: &mut Rng,
    ) -> Self {
        let head = Sequential::new(vec![
            Box::new(Dense::new(features + extra, hidden, 1.0, rng)),
            Box::new(Relu::leaky(hidden, leak)),
            // A small last layer: Q starts near 0 everywhere, below the reward of 1.
            Box::new(Dense::new(hidden, n_actions, 0.1, rng)),
        ]);
        let n = encoder.n_params() + head.n_params();
        HandNet {
            encoder,
            head,
            obs_size,
            extra_size: extra,
            n_actions,
            adam: Adam::new(n),
            grad_clip: 10.0,
            joined: Vec::new(),
            gate: 0,
            gates: Vec::new(),
            view: Vec::new(),
        }
    }

    /// The width of the head's input that comes from the encoder (s, or its outer
    /// product with the message gates).
    fn joined_width(&self) -> usize {
        let f = self.encoder.out_size();
        if self.gate > 0 {
            (f + 1) * (self.gate + 1)
        } else {
            f
        }
    }

    fn forward(&mut self, obs: &[f32], extra: &[f32], batch: usize) -> Vec<f32> {
        let f = self.encoder.out_size();
        let e = self.extra_size;
        let o = self.obs_size;
        if self.gate == 0 {
            let s = self.encoder.forward(&obs[..batch * o], batch);
            self.joined.clear();
            for b in 0..batch {
                self.joined.extend_from_slice(&s[b * f..(b + 1) * f]);
                self.joined.extend_from_slice(&extra[b * e..(b + 1) * e]);
            }
            return self.head.forward(&self.joined, batch).to_vec();
        }
        let (g, vw) = (self.gate, o - self.gate);
        let k = g + 1;
        self.view.clear();
        self.gates.clear();
        for b in 0..batch {
            let row = &obs[b * o..(b + 1) * o];
            self.view.extend_from_slice(&row[..vw]);
            let start = self.gates.len();
            self.gates
                .extend(row[vw..].iter().map(|&x| f32::from(u8::from(x > 0.5))));
            let none = self.gates[start..].iter().all(|&x| x == 0.0);
            self.gates.push(f32::from(u8::from(none)));
        }
        let s = self.encoder.forward(&self.view, batch);
        self.joined.clear();
        for b in 0..batch {
            let gb = &self.gates[b * k..(b + 1) * k];
            for fi in 0..=f {
                let sv = if fi < f { s[b * f + fi] } else { 1.0 };
                self.joined.extend(gb.iter().map(|&x| sv * x));
            }
            self.joined.extend_from_slice(&extra[b * e..(b + 1) * e]);
        }
        self.head.forward(&self.joined, batch).to_vec()
    }

    /// Adam's epsilon (1e-8 by default): a larger one damps the steps of parameters whose
    /// gradients are small and noisy, below it Adam moves like momentum SGD at lr / eps.
    pub fn with_adam_eps(mut self, eps: f32) -> Self {
        self.adam.eps = eps;
        self
    }

    fn layers_mut(&mut self) -> impl Iterator<Item = &mut Box<dyn Layer>> {
        self.encoder
            .layers
            .iter_mut()
            .chain(self.head.layers.iter_mut())
    }
}

impl QNetwork for HandNet {
    fn n_actions(&self) -> usize {
        self.n_actions
    }

    fn q_values(&mut self, obs: &[f32], extra: &[f32], batch: usize) -> Vec<f32> {
        self.forward(obs, extra, batch)
    }

    fn dead_units(&mut self, obs: &[f32], extra: &[f32], batch: usize) -> Vec<f32> {
        HandNet::dead_units(self, obs, extra, batch)
    }

    fn train_batch(
        &mut self,
        obs: &[f32],
        extra: &[f32],
        batch: usize,
        actions: &[usize],
        targets: &[f32],
        lr: f32,
    ) -> f32 {
        let q = self.forward(obs, extra, batch);
        let (dq, loss) = td_gradient(&q, self.n_actions, &actions[..batch], &targets[..batch]);
        self.encoder.zero_grads();
        self.head.zero_grads();
        let dj = self.head.backward(&dq, batch).to_vec();
        let f = self.encoder.out_size();
        let w = self.joined_width() + self.extra_size;
        let mut ds = Vec::with_capacity(batch * f);
        for b in 0..batch {
            if self.gate == 0 {
                ds.extend_from_slice(&dj[b * w..b * w + f]);
            } else {
                // d s_i = sum_j d joined_(i, j) gate_j.
                let k = self.gate + 1;
                let gb = &self.gates[b * k..(b + 1) * k];
                for fi in 0..f {
                    let d = &dj[b * w + fi * k..b * w + (fi + 1) * k];
                    ds.push(d.iter().zip(gb).map(|(x, y)| x * y).sum());
                }
            }
        }
        self.encoder.backward(&ds, batch);
        // Clip the global gradient norm (a guard against rare large TD errors).
        let mut adam = std::mem::replace(&mut self.adam, Adam::new(0));
        let clip = self.grad_clip;
        clipped_adam_step(
            &mut adam,
            lr,
            clip,
            self.layers_mut().map(|l| l.params_and_grads()),
        );
        self.adam = adam;
        loss
    }

    fn save(&self) -> Vec<f32> {
        save_params(
            self.encoder
                .layers
                .iter()
                .chain(self.head.layers.iter())
                .map(|l| l.params()),
            &self.adam,
        )
    }

    fn load(&mut self, data: &[f32]) -> anyhow::Result<()> {
        let mut adam = std::mem::replace(&mut self.adam, Adam::new(0));
        let r = load_params(
            data,
            self.layers_mut().map(|l| l.params_and_grads().0),
            &mut adam,
        );
        self.adam = adam;
        r
    }
}

/// The listener with memory: a dense encoder over its inputs (leaky ReLU), an LSTM layer of
/// `memory` units over the episode's steps, then the fully connected head. Its recurrent
/// state per sample is the LSTM's h then c (2 x `memory` numbers); `q_values` is one step
/// from a zero state (an episode's first step).
#[derive(Debug)]
pub struct LstmNet {
    encoder: Sequential,
    lstm: Lstm,
    head: Sequential,
    obs_size: usize,
    n_actions: usize,
    adam: Adam,
    grad_clip: f32,
}

impl LstmNet {
    pub fn new(
        inputs: usize,
        features: usize,
        memory: usize,
        hidden: usize,
        n_actions: usize,
        leak: f32,
        rng: &mut Rng,
    ) -> Self {
        let encoder = Sequential::new(vec![
            Box::new(Dense::new(inputs, features, 1.0, rng)),
            Box::new(Relu::leaky(features, leak)),
        ]);
        let lstm = Lstm::new(features, memory, rng);
        let head = Sequential::new(vec![
            Box::new(Dense::new(memory, hidden, 1.0, rng)),
            Box::new(Relu::leaky(hidden, leak)),
            Box::new(Dense::new(hidden, n_actions, 0.1, rng)),
        ]);
        let n = encoder.n_params() + lstm.p.len() + head.n_params();
        LstmNet {
            encoder,
            lstm,
            head,
            obs_size: inputs,
            n_actions,
            adam: Adam::new(n),
            grad_clip: 10.0,
        }
    }

    pub fn with_adam_eps(mut self, eps: f32) -> Self {
        self.adam.eps = eps;
        self
    }

    /// The state's h and c halves of `batch` samples (empty: zeros).
    fn split_state(&self, state: &[f32], batch: usize) -> (Vec<f32>, Vec<f32>) {
        let m = self.lstm.n_hidden;
        let (mut h, mut c) = (vec![0.0; batch * m], vec![0.0; batch * m]);
        if state.len() >= batch * 2 * m {
            for b in 0..batch {
                h[b * m..(b + 1) * m].copy_from_slice(&state[b * 2 * m..b * 2 * m + m]);
                c[b * m..(b + 1) * m].copy_from_slice(&state[b * 2 * m + m..(b + 1) * 2 * m]);
            }
        }
        (h, c)
    }

    /// Q values of the sequences, and their last h and c.
    fn forward_seq(&mut self, seq: Sequences) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let Sequences {
            obs,
            steps,
            batch,
            state0,
            reset,
        } = seq;
        let rows = steps * batch;
        let feats = self
            .encoder
            .forward(&obs[..rows * self.obs_size], rows)
            .to_vec();
        let (mut h, mut c) = self.split_state(state0, batch);
        let hs = self
            .lstm
            .forward_seq(&feats, steps, batch, &mut h, &mut c, reset);
        let q = self.head.forward(&hs, rows).to_vec();
        (q, h, c)
    }

    fn params_and_grads(&mut self) -> impl Iterator<Item = (&mut [f32], &mut [f32])> {
        let lstm = std::iter::once((&mut self.lstm.p[..], &mut self.lstm.g[..]));
        self.encoder
            .layers
            .iter_mut()
            .map(|l| l.params_and_grads())
            .chain(lstm)
            .chain(self.head.layers.iter_mut().map(|l| l.params_and_grads()))
    }
}

impl QNetwork for LstmNet {
    fn n_actions(&self) -> usize {
        self.n_actions
    }

    fn q_values(&mut self, obs: &[f32], _extra: &[f32], batch: usize) -> Vec<f32> {
        self.forward_seq(Sequences::first_steps(obs, batch)).0
    }

    fn train_batch(
        &mut self,
        obs: &[f32],
        _extra: &[f32],
        batch: usize,
        actions: &[usize],
        targets: &[f32],
        lr: f32,
    ) -> f32 {
        self.train_sequence(Sequences::first_steps(obs, batch), actions, targets, lr)
    }

    fn save(&self) -> Vec<f32> {
        let lstm = std::iter::once(&self.lstm.p[..]);
        save_params(
            self.encoder
                .layers
                .iter()
                .map(|l| l.params())
                .chain(lstm)
                .chain(self.head.layers.iter().map(|l| l.params())),
            &self.adam,
        )
    }

    fn load(&mut self, data: &[f32]) -> anyhow::Result<()> {
        let mut adam = std::mem::replace(&mut self.adam, Adam::new(0));
        let r = load_params(data, self.params_and_grads().map(|(p, _)| p), &mut adam);
        self.adam = adam;
        r
    }

    fn state_size(&self) -> usize {
        2 * self.lstm.n_hidden
    }

    fn q_step(&mut self, obs: &[f32], _extra: &[f32], batch: usize, state: &mut [f32]) -> Vec<f32> {
        let seq = Sequences {
            state0: state,
            ..Sequences::first_steps(obs, batch)
        };
        let (q, h, c) = self.forward_seq(seq);
        let m = self.lstm.n_hidden;
        for b in 0..batch.min(state.len() / (2 * m)) {
            state[b * 2 * m..b * 2 * m + m].copy_from_slice(&h[b * m..(b + 1) * m]);
            state[b * 2 * m + m..(b + 1) * 2 * m].copy_from_slice(&c[b * m..(b + 1) * m]);
        }
        q
    }

    fn q_sequence(&mut self, seq: Sequences) -> Vec<f32> {
        self.forward_seq(seq).0
    }

    fn train_sequence(
        &mut self,
        seq: Sequences,
        actions: &[usize],
        targets: &[f32],
        lr: f32,
    ) -> f32 {
        let rows = seq.steps * seq.batch;
        let (q, _, _) = self.forward_seq(seq);
        let (dq, loss) = td_gradient(&q, self.n_actions, &actions[..rows], &targets[..rows]);
        self.encoder.zero_grads();
        self.head.zero_grads();
        self.lstm.g.iter_mut().for_each(|g| *g = 0.0);
        let dhs = self.head.backward(&dq, rows).to_vec();
        let dfeat = self.lstm.backward_seq(&dhs);
        self.encoder.backward(&dfeat, rows);
        let mut adam = std::mem::replace(&mut self.adam, Adam::new(0));
        let clip = self.grad_clip;
        clipped_adam_step(&mut adam, lr, clip, self.params_and_grads());
        self.adam = adam;
        loss
    }
}

/// A lookup table behind the same trait: one row of Q values per distinct binary input
/// (observation and extra inputs thresholded at 0.5), moved towards each target by
/// `q += lr (target - q)`. The diagnostic that separates the joint Q(lambda) dynamics from
/// function approximation (every input of these worlds is binary and their number small).
#[derive(Debug, Clone, Default)]
pub struct TableNet {
    n_actions: usize,
    obs_size: usize,
    extra_size: usize,
    table: std::collections::BTreeMap<Vec<u8>, Vec<f32>>,
}

impl TableNet {
    pub fn new(obs_size: usize, extra_size: usize, n_actions: usize) -> Self {
        TableNet {
            n_actions,
            obs_size,
            extra_size,
            table: Default::default(),
        }
    }

    /// The row's key: the inputs as bits, packed 8 to a byte.
    fn key(&self, obs: &[f32], extra: &[f32], b: usize) -> Vec<u8> {
        let o = &obs[b * self.obs_size..(b + 1) * self.obs_size];
        let e = &extra[b * self.extra_size..(b + 1) * self.extra_size];
        let mut key = vec![0u8; (self.obs_size + self.extra_size).div_ceil(8)];
        for (k, &x) in o.iter().chain(e).enumerate() {
            if x > 0.5 {
                key[k / 8] |= 1 << (k % 8);
            }
        }
        key
    }
}

impl QNetwork for TableNet {
    fn n_actions(&self) -> usize {
        self.n_actions
    }

    fn q_values(&mut self, obs: &[f32], extra: &[f32], batch: usize) -> Vec<f32> {
        let mut out = Vec::with_capacity(batch * self.n_actions);
        for b in 0..batch {
            match self.table.get(&self.key(obs, extra, b)) {
                Some(row) => out.extend_from_slice(row),
                None => out.extend(std::iter::repeat_n(0.0, self.n_actions)),
            }
        }
        out
    }

    fn train_batch(
        &mut self,
        obs: &[f32],
        extra: &[f32],
        batch: usize,
        actions: &[usize],
        targets: &[f32],
        lr: f32,
    ) -> f32 {
        let mut loss = 0.0;
        for b in 0..batch {
            let key = self.key(obs, extra, b);
            let n = self.n_actions;
            let q = &mut self.table.entry(key).or_insert_with(|| vec![0.0; n])[actions[b]];
            let err = *q - targets[b];
            loss += 0.5 * err * err;
            *q -= lr * err;
        }
        loss / batch.max(1) as f32
    }

    /// Rows in key order: the key's bytes as numbers, then the row (both lengths fixed).
    fn save(&self) -> Vec<f32> {
        let mut out = Vec::new();
        for (k, row) in &self.table {
            out.extend(k.iter().map(|&b| f32::from(b)));
            out.extend_from_slice(row);
        }
        out
    }

    fn load(&mut self, data: &[f32]) -> anyhow::Result<()> {
        let kb = (self.obs_size + self.extra_size).div_ceil(8);
        let w = kb + self.n_actions;
        anyhow::ensure!(
            data.len().is_multiple_of(w),
            "table checkpoint of {} numbers is not whole rows of {w}",
            data.len()
        );
        self.table.clear();
        for row in data.chunks(w) {
            let key = row[..kb].iter().map(|&x| x as u8).collect();
            self.table.insert(key, row[kb..].to_vec());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The dead-unit probe (what showed the speaker's CNN dying): units whose input is
    /// negative for every sample count as dead; pushing the representation's biases far
    /// below 0 kills that layer whole, and a leaky unit still passes a gradient there.
    #[test]
    fn dead_units_are_counted_per_layer() {
        let mut rng = Rng::new(5);
        let batch = 6;
        let obs: Vec<f32> = (0..batch * 243)
            .map(|_| f32::from(u8::from(rng.uniform() < 0.5)))
            .collect();
        for leak in [0.0, 0.1] {
            let mut net = HandNet::speaker_with(16, 32, 0, 5, leak, &mut Rng::new(7));
            let fresh = net.dead_units(&obs, &[], batch);
            // conv, conv, representation (encoder), then the head's hidden layer.
            assert_eq!(fresh.len(), 4);
            assert!(fresh.iter().all(|&d| d < 1.0), "{fresh:?}");
            // The representation layer: Dense(200 -> 16), its bias after the weights.
            let dense = &mut net.encoder.layers[4];
            let (p, _) = dense.params_and_grads();
            let n = p.len();
            p[n - 16..].iter_mut().for_each(|b| *b = -1e3);
            let dead = net.dead_units(&obs, &[], batch);
            assert_eq!(dead[2], 1.0, "{dead:?}");
            assert_eq!(dead[..2], fresh[..2]);
            // Gradients still reach the convolutions through leaky units only.
            net.train_batch(&obs, &[], batch, &[0; 6], &[1.0; 6], 1e-3);
            let (_, g) = net.encoder.layers[0].params_and_grads();
            let reached = g.iter().any(|&x| x != 0.0);
            assert_eq!(reached, leak > 0.0, "leak {leak}");
        }
    }

    /// Central differences of the mean squared TD loss through the gated listener: the
    /// backward pass through the outer product matches them, for every parameter.
    #[test]
    fn gated_listener_gradients_match_finite_differences() {
        let mut rng = Rng::new(3);
        let (vw, g) = (9, 5);
        let mut net = HandNet::listener_with(vw + g, g, 6, 8, 5, 0.0, &mut rng);
        let batch = 3;
        let mut obs = vec![0.0f32; batch * (vw + g)];
        for (b, row) in obs.chunks_mut(vw + g).enumerate() {
            for (i, x) in row[..vw].iter_mut().enumerate() {
                *x = ((i + b) % 3 == 0) as u8 as f32;
            }
            if b > 0 {
                row[vw + b] = 1.0; // row 0: nothing received
            }
        }
        let actions = [0, 2, 4];
        let targets = [0.7f32, -0.3, 0.2];
        let loss = |net: &mut HandNet| -> f64 {
            let q = net.q_values(&obs, &[], batch);
            (0..batch)
                .map(|b| 0.5 * f64::from(q[b * 5 + actions[b]] - targets[b]).powi(2))
                .sum::<f64>()
                / batch as f64
        };
        // Analytic gradients: one step of plain gradient descent would need access to
        // them, so recompute them by the layers' backward pass as train_batch does.
        let q = net.forward(&obs, &[], batch);
        let mut dq = vec![0.0; batch * 5];
        for b in 0..batch {
            dq[b * 5 + actions[b]] = (q[b * 5 + actions[b]] - targets[b]) / batch as f32;
        }
        net.encoder.zero_grads();
        net.head.zero_grads();
        let dj = net.head.backward(&dq, batch).to_vec();
        let (f, k) = (6, g + 1);
        let w = net.joined_width();
        let mut ds = Vec::new();
        for b in 0..batch {
            let gb = net.gates[b * k..(b + 1) * k].to_vec();
            for fi in 0..f {
                ds.push((0..k).map(|j| dj[b * w + fi * k + j] * gb[j]).sum::<f32>());
            }
        }
        net.encoder.backward(&ds, batch);
        let mut analytic = Vec::new();
        for l in net.layers_mut() {
            analytic.extend_from_slice(l.params_and_grads().1);
        }
        let mut idx = 0;
        let n_layers = net.encoder.layers.len() + net.head.layers.len();
        let mut checked = 0;
        for li in 0..n_layers {
            let n = net.layers_mut().nth(li).unwrap().params().len();
            for pi in 0..n {
                let h = 1e-3f32;
                let orig = net.layers_mut().nth(li).unwrap().params()[pi];
                net.layers_mut().nth(li).unwrap().params_and_grads().0[pi] = orig + h;
                let up = loss(&mut net);
                net.layers_mut().nth(li).unwrap().params_and_grads().0[pi] = orig - h;
                let down = loss(&mut net);
                net.layers_mut().nth(li).unwrap().params_and_grads().0[pi] = orig;
                let numeric = (up - down) / (2.0 * f64::from(h));
                let a = f64::from(analytic[idx]);
                assert!(
                    (a - numeric).abs() < 2e-3 * (1.0 + numeric.abs()),
                    "layer {li} param {pi}: analytic {a} numeric {numeric}"
                );
                idx += 1;
                checked += 1;
            }
        }
        assert_eq!(checked, analytic.len());
        // Each message has its own head weights: changing only the message changes Q.
        let q = net.q_values(&obs, &[], batch);
        assert_ne!(q[5..10], q[10..15]);
    }

    /// The memory listener's squared TD loss over 4 steps of 2 sequences (one reset),
    /// from a non-zero state: the gradient backpropagated through time matches central
    /// differences for every parameter (encoder, LSTM, head), and one step of train_sequence
    /// lowers the loss. A recall task: a cue at step 0 only, the target at step 3 its sign.
    #[test]
    fn lstm_listener_gradients_and_recall() {
        let mut rng = Rng::new(21);
        let (inputs, steps, batch) = (4, 4, 2);
        let mut net = LstmNet::new(inputs, 5, 6, 7, 3, 0.1, &mut rng);
        let obs: Vec<f32> = (0..steps * batch * inputs).map(|_| rng.normal()).collect();
        let state0: Vec<f32> = (0..batch * 12).map(|_| 0.5 * rng.normal()).collect();
        let mut reset = vec![false; steps * batch];
        reset[2 * batch] = true;
        let actions: Vec<usize> = (0..steps * batch).map(|k| k % 3).collect();
        let targets: Vec<f32> = (0..steps * batch).map(|_| rng.normal()).collect();
        let seq = Sequences {
            obs: &obs,
            steps,
            batch,
            state0: &state0,
            reset: &reset,
        };
        let loss = |net: &mut LstmNet| -> f64 {
            let q = net.q_sequence(seq);
            (0..steps * batch)
                .map(|k| 0.5 * f64::from(q[k * 3 + actions[k]] - targets[k]).powi(2))
                .sum::<f64>()
                / (steps * batch) as f64
        };
        // The analytic gradient: train_sequence's, read back before its Adam step is undone.
        let before = net.save();
        net.train_sequence(seq, &actions, &targets, 1e-9);
        let analytic: Vec<f32> = net
            .params_and_grads()
            .flat_map(|(_, g)| g.to_vec())
            .collect();
        net.load(&before).unwrap();
        let n = analytic.len();
        let h = 1e-3f32;
        for i in 0..n {
            let set = |net: &mut LstmNet, v: f32| {
                let mut k = i;
                for (p, _) in net.params_and_grads() {
                    if k < p.len() {
                        p[k] = v;
                        return;
                    }
                    k -= p.len();
                }
            };
            let p0 = before[i];
            set(&mut net, p0 + h);
            let up = loss(&mut net);
            set(&mut net, p0 - h);
            let down = loss(&mut net);
            set(&mut net, p0);
            let numeric = (up - down) / (2.0 * f64::from(h));
            let a = f64::from(analytic[i]);
            assert!(
                (a - numeric).abs() < 5e-3 * (1.0 + numeric.abs()),
                "param {i} of {n}: analytic {a} numeric {numeric}"
            );
        }
        // Recall: the cue (+1 or -1 on input 0) comes at step 0, the Q target of action 0
        // at step 3 is the cue; only the recurrent state can carry it.
        let mut net = LstmNet::new(2, 8, 8, 8, 1, 0.1, &mut Rng::new(2));
        let (steps, batch) = (4, 8);
        let mut obs = vec![0.0f32; steps * batch * 2];
        let mut targets = vec![0.0f32; steps * batch];
        for b in 0..batch {
            let cue = if b % 2 == 0 { 1.0 } else { -1.0 };
            obs[b * 2] = cue;
            for t in 0..steps {
                obs[(t * batch + b) * 2 + 1] = 1.0;
            }
            targets[3 * batch + b] = cue;
        }
        let actions = vec![0usize; steps * batch];
        let seq = Sequences {
            obs: &obs,
            steps,
            batch,
            state0: &[],
            reset: &[],
        };
        let first = net.train_sequence(seq, &actions, &targets, 1e-2);
        let mut last = first;
        for _ in 0..400 {
            last = net.train_sequence(seq, &actions, &targets, 1e-2);
        }
        assert!(last < 0.02 * first, "loss {first} -> {last}");
        // Stepping one step at a time with the carried state gives the sequence's Q values.
        let q_seq = net.q_sequence(seq);
        let mut state = vec![0.0; batch * net.state_size()];
        let mut q_steps = Vec::new();
        for t in 0..steps {
            q_steps.extend(net.q_step(&obs[t * batch * 2..], &[], batch, &mut state));
        }
        assert_eq!(q_seq, q_steps);
    }

    #[test]
    fn speaker_gradients_reach_the_encoder_and_fit_targets() {
        let mut rng = Rng::new(1);
        let mut net = HandNet::speaker(8, 16, 1, 5, &mut rng);
        let batch = 4;
        let obs: Vec<f32> = (0..batch * 243)
            .map(|i| ((i * 7) % 3 == 0) as u8 as f32)
            .collect();
        let extra = vec![1.0, 0.0, 1.0, 0.0];
        let actions = [0, 1, 2, 3];
        let targets = [1.0, -1.0, 0.5, 0.25];
        let first = net.train_batch(&obs, &extra, batch, &actions, &targets, 1e-2);
        let mut last = first;
        for _ in 0..300 {
            last = net.train_batch(&obs, &extra, batch, &actions, &targets, 1e-2);
        }
        assert!(last < 0.01 * first, "loss {first} -> {last}");
        // Save and load restore the same Q values.
        let saved = net.save();
        let q = net.q_values(&obs, &extra, batch);
        let mut other = HandNet::speaker(8, 16, 1, 5, &mut Rng::new(9));
        assert_ne!(other.q_values(&obs, &extra, batch), q);
        other.load(&saved).unwrap();
        assert_eq!(other.q_values(&obs, &extra, batch), q);
        assert!(other.load(&saved[1..]).is_err());
    }
}
