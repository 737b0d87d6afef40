//! The per-user 1D CNN: three convolution + ReLU + max-pool stages over time, a dense
//! hidden layer and 5 logits (forward, left, right, stop, no command), trained with Adam on
//! softmax cross-entropy over the augmented demos.

use super::augment::{Ranges, augment};
use super::layers::{Conv1d, MaxPool1d, softmax_cross_entropy, softmax_rows};
use super::preprocess::{Preprocessor, decimate};
use super::{CLASSES, Example, NET_LEN, SipError, bail};
use crate::nn::{Adam, Dense, Relu, Sequential};
use crate::rng::Rng;

/// How a user's classifier is trained.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainConfig {
    /// Distortions per demo (1000 in the thesis).
    pub augment: usize,
    /// Displaced copies of each command demo for the rejection class.
    pub displaced: usize,
    pub ranges: Ranges,
    /// Passes over the augmented set.
    pub epochs: usize,
    pub batch: usize,
    /// Adam learning rate, decayed by a cosine to a tenth over the run.
    pub lr: f32,
    /// Channels of the first convolution, and of the second and third.
    pub channels: (usize, usize),
    /// Width of the dense hidden layer.
    pub hidden: usize,
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            augment: 1000,
            displaced: 250,
            ranges: Ranges::default(),
            epochs: 3,
            batch: 32,
            lr: 2e-3,
            channels: (8, 16),
            hidden: 32,
            seed: 1,
        }
    }
}

impl TrainConfig {
    fn check(&self) -> Result<(), SipError> {
        if self.epochs == 0 {
            bail!("epochs = 0: training needs at least one pass");
        }
        if self.batch == 0 {
            bail!("batch = 0: must be at least 1");
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            bail!("lr = {}: must be a positive number", self.lr);
        }
        if self.channels.0 == 0 || self.channels.1 == 0 || self.hidden == 0 {
            bail!(
                "channels = {:?}, hidden = {}: all must be at least 1",
                self.channels,
                self.hidden
            );
        }
        Ok(())
    }
}

/// The network for inputs of [`NET_LEN`] samples.
pub fn network(channels: (usize, usize), hidden: usize, rng: &mut Rng) -> Sequential {
    let (c1, c2) = channels;
    let l1 = NET_LEN;
    let l2 = l1 / 2;
    let l3 = l2 / 2;
    let l4 = l3 / 2;
    Sequential::new(vec![
        Box::new(Conv1d::new(l1, 1, c1, 7, rng)),
        Box::new(Relu::new(l1 * c1)),
        Box::new(MaxPool1d::new(l1, c1, 2)),
        Box::new(Conv1d::new(l2, c1, c2, 5, rng)),
        Box::new(Relu::new(l2 * c2)),
        Box::new(MaxPool1d::new(l2, c2, 2)),
        Box::new(Conv1d::new(l3, c2, c2, 5, rng)),
        Box::new(Relu::new(l3 * c2)),
        Box::new(MaxPool1d::new(l3, c2, 2)),
        Box::new(Dense::new(l4 * c2, hidden, 1.0, rng)),
        Box::new(Relu::new(hidden)),
        Box::new(Dense::new(hidden, CLASSES.len(), 1.0, rng)),
    ])
}

/// A user's trained classifier with the preprocessing fitted on their demos.
#[derive(Debug)]
pub struct Classifier {
    pub pre: Preprocessor,
    pub net: Sequential,
    /// Mean training loss of the last epoch.
    pub final_loss: f32,
    /// Size of the augmented training set.
    pub train_size: usize,
}

/// Refuses a demo set without a demo of every class.
pub fn check_classes(demos: &[Example]) -> Result<(), SipError> {
    if demos.is_empty() {
        bail!("demos: none given (at least one per class is needed)");
    }
    for (c, name) in CLASSES.iter().enumerate() {
        if !demos.iter().any(|d| d.label == c) {
            bail!("demos: no demo of class {c} ({name}); each class needs at least one");
        }
    }
    Ok(())
}

/// Trains a user's classifier on their raw demos (windows of [`super::WINDOW`] samples,
/// every class including "none"). `progress` gets the share done, 0 to 1.
pub fn train(
    raw_demos: &[Example],
    cfg: &TrainConfig,
    progress: &mut dyn FnMut(f32),
) -> Result<Classifier, SipError> {
    cfg.check()?;
    let pre = Preprocessor::fit(raw_demos)?;
    check_classes(raw_demos)?;
    let demos: Vec<Example> = raw_demos
        .iter()
        .map(|d| {
            Ok(Example {
                x: pre.demo(&d.x)?,
                label: d.label,
            })
        })
        .collect::<Result<_, SipError>>()?;
    let mut rng = Rng::new(cfg.seed);
    let data: Vec<Example> = augment(&demos, cfg.augment, cfg.displaced, &cfg.ranges, &mut rng)?
        .into_iter()
        .map(|e| Example {
            x: decimate(&e.x),
            label: e.label,
        })
        .collect();
    let mut net = network(cfg.channels, cfg.hidden, &mut rng);
    let mut adam = Adam::new(net.n_params());
    let n = data.len();
    let mut order: Vec<usize> = (0..n).collect();
    let steps_total = cfg.epochs * n.div_ceil(cfg.batch);
    let mut step = 0usize;
    let mut xb = Vec::with_capacity(cfg.batch * NET_LEN);
    let mut yb = Vec::with_capacity(cfg.batch);
    let mut dlogits = Vec::new();
    let mut final_loss = f32::NAN;
    for _ in 0..cfg.epochs {
        for i in (1..n).rev() {
            order.swap(i, rng.below(i + 1));
        }
        let (mut sum, mut count) = (0.0f64, 0usize);
        for chunk in order.chunks(cfg.batch) {
            xb.clear();
            yb.clear();
            for &i in chunk {
                xb.extend_from_slice(&data[i].x);
                yb.push(data[i].label);
            }
            let logits = net.forward(&xb, chunk.len());
            let loss = softmax_cross_entropy(logits, &yb, CLASSES.len(), &mut dlogits);
            net.zero_grads();
            net.backward(&dlogits, chunk.len());
            let frac = step as f32 / steps_total.max(1) as f32;
            let lr = cfg.lr * (0.1 + 0.9 * 0.5 * (1.0 + (std::f32::consts::PI * frac).cos()));
            adam.step(lr, 1.0, net.layers.iter_mut().map(|l| l.params_and_grads()));
            sum += loss as f64 * chunk.len() as f64;
            count += chunk.len();
            step += 1;
            if step.is_multiple_of(64) {
                progress(step as f32 / steps_total as f32);
            }
        }
        final_loss = (sum / count.max(1) as f64) as f32;
        if !final_loss.is_finite() {
            bail!(
                "training diverged (loss {final_loss}); lower lr = {}",
                cfg.lr
            );
        }
    }
    progress(1.0);
    Ok(Classifier {
        pre,
        net,
        final_loss,
        train_size: n,
    })
}

impl Classifier {
    /// Class probabilities of network inputs (rows of [`NET_LEN`] samples).
    pub fn probs(&mut self, inputs: &[f32], batch: usize) -> Vec<f32> {
        let mut p = self.net.forward(inputs, batch).to_vec();
        softmax_rows(&mut p, CLASSES.len());
        p
    }

    /// The class of a raw segmented trial (a window with the symbol somewhere near its
    /// centre): preprocessed and centred as the demos were.
    pub fn classify_trial(&mut self, raw: &[f32]) -> Result<usize, SipError> {
        let x = self.pre.trial(raw)?;
        let p = self.probs(&x, 1);
        Ok(argmax(&p))
    }
}

/// Index of the largest value (the first of equals).
pub fn argmax(p: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in p.iter().enumerate() {
        if v > p[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sip::{REJECT, WINDOW};

    #[test]
    fn the_network_maps_a_window_to_five_logits() {
        let mut rng = Rng::new(1);
        let mut net = network((4, 8), 16, &mut rng);
        assert_eq!(net.in_size(), NET_LEN);
        assert_eq!(net.out_size(), 5);
        let y = net.forward(&vec![0.1; 3 * NET_LEN], 3);
        assert_eq!(y.len(), 15);
    }

    #[test]
    fn training_refuses_bad_input() {
        let mut none = |_| {};
        let e = train(&[], &TrainConfig::default(), &mut none).unwrap_err();
        assert!(e.0.contains("none given"), "{e}");
        let mut x = vec![0.0; WINDOW];
        x[100] = 1.0;
        let only_one = [Example { x, label: 0 }];
        let e = train(&only_one, &TrainConfig::default(), &mut none).unwrap_err();
        assert!(e.0.contains("class 1 (left)"), "{e}");
        let cfg = TrainConfig {
            epochs: 0,
            ..TrainConfig::default()
        };
        assert!(
            train(&only_one, &cfg, &mut none)
                .unwrap_err()
                .0
                .contains("epochs = 0")
        );
        let cfg = TrainConfig {
            augment: 0,
            ..TrainConfig::default()
        };
        let demos: Vec<Example> = (0..=REJECT)
            .map(|label| {
                let mut x = vec![0.0; WINDOW];
                if label < REJECT {
                    x[80 + 10 * label] = 1.0;
                }
                Example { x, label }
            })
            .collect();
        assert!(
            train(&demos, &cfg, &mut none)
                .unwrap_err()
                .0
                .contains("augment = 0")
        );
    }
}
