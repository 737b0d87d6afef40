//! Streaming recognition over a continuous signal: every `hop` samples the last window is
//! preprocessed (not centred in time) and classified; the probabilities are averaged over
//! a few frames, and a command is emitted when one command class stays above a threshold
//! for `min_frames` frames in a row, at least `refractory_s` after the last emission. The
//! rejection class ("no command") covers rests and symbols not yet (or no longer) centred.

use super::cnn::{Classifier, argmax};
use super::user::TrueCommand;
use super::{CLASSES, NET_LEN, REJECT, SAMPLE_RATE_HZ, SipError, WINDOW, bail, check_signal};

/// The decision rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rule {
    /// Samples between classified windows.
    pub hop: usize,
    /// Frames averaged.
    pub smooth: usize,
    /// Averaged probability a command must reach.
    pub threshold: f32,
    /// Frames in a row above the threshold before the command is emitted.
    pub min_frames: usize,
    /// Least time between two emitted commands (s).
    pub refractory_s: f32,
}

impl Default for Rule {
    fn default() -> Self {
        Rule {
            hop: 5,
            smooth: 3,
            threshold: 0.7,
            min_frames: 3,
            refractory_s: 1.2,
        }
    }
}

impl Rule {
    fn check(&self) -> Result<(), SipError> {
        if self.hop == 0 || self.smooth == 0 || self.min_frames == 0 {
            bail!(
                "hop = {}, smooth = {}, min_frames = {}: all must be at least 1",
                self.hop,
                self.smooth,
                self.min_frames
            );
        }
        if !(self.threshold > 0.0 && self.threshold < 1.0) {
            bail!("threshold = {}: must be in (0, 1)", self.threshold);
        }
        if !(self.refractory_s.is_finite() && self.refractory_s >= 0.0) {
            bail!("refractory_s = {}: must be 0 or more", self.refractory_s);
        }
        Ok(())
    }
}

/// An emitted command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    pub label: usize,
    /// The sample at which it was emitted (the end of the window that decided).
    pub sample: usize,
}

/// One classified window: its end sample and the 5 class probabilities.
pub type Frame = (usize, [f32; 5]);

/// The probabilities of each frame (window end sample, 5 probabilities) and the commands
/// emitted over `x`. Refuses a signal shorter than a window or with a non-finite sample.
pub fn detect(
    clf: &mut Classifier,
    x: &[f32],
    rule: &Rule,
) -> Result<(Vec<Detection>, Vec<Frame>), SipError> {
    rule.check()?;
    check_signal("stream", x)?;
    if x.len() < WINDOW {
        bail!(
            "stream: {} samples, shorter than one window ({WINDOW})",
            x.len()
        );
    }
    let ends: Vec<usize> = (WINDOW..=x.len()).step_by(rule.hop).collect();
    let mut frames = Vec::with_capacity(ends.len());
    // Classify in batches of 64 windows.
    for chunk in ends.chunks(64) {
        let mut inputs = Vec::with_capacity(chunk.len() * NET_LEN);
        for &e in chunk {
            inputs.extend(clf.pre.window(&x[e - WINDOW..e])?);
        }
        let p = clf.probs(&inputs, chunk.len());
        for (k, &e) in chunk.iter().enumerate() {
            let mut q = [0.0f32; 5];
            q.copy_from_slice(&p[k * CLASSES.len()..(k + 1) * CLASSES.len()]);
            frames.push((e, q));
        }
    }
    let refractory = (rule.refractory_s * SAMPLE_RATE_HZ).round() as usize;
    let mut dets: Vec<Detection> = Vec::new();
    let mut run = (REJECT, 0usize);
    for i in 0..frames.len() {
        let lo = (i + 1).saturating_sub(rule.smooth);
        let mut avg = [0.0f32; 5];
        for f in &frames[lo..=i] {
            for (a, p) in avg.iter_mut().zip(f.1) {
                *a += p / (i + 1 - lo) as f32;
            }
        }
        let c = argmax(&avg);
        if c == REJECT || avg[c] < rule.threshold {
            run = (REJECT, 0);
            continue;
        }
        run = if run.0 == c { (c, run.1 + 1) } else { (c, 1) };
        let end = frames[i].0;
        let free = dets.last().is_none_or(|d| end >= d.sample + refractory);
        if run.1 == rule.min_frames && free {
            dets.push(Detection {
                label: c,
                sample: end,
            });
        }
    }
    Ok((dets, frames))
}

/// Detections matched to the true commands.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Matching {
    pub commands: usize,
    /// Matched with the right label.
    pub hits: usize,
    /// True commands with no detection in their tolerance.
    pub misses: usize,
    /// Matched in time but with another label.
    pub wrong: usize,
    /// Detections matched to no true command.
    pub false_alarms: usize,
    /// Time from the end of each hit's symbol to its detection (s).
    pub latencies_s: Vec<f32>,
}

impl Matching {
    pub fn median_latency_s(&self) -> Option<f32> {
        let mut v = self.latencies_s.clone();
        v.sort_by(|a, b| a.total_cmp(b));
        (!v.is_empty()).then(|| v[v.len() / 2])
    }
    pub fn max_latency_s(&self) -> Option<f32> {
        self.latencies_s.iter().copied().reduce(f32::max)
    }
    /// Adds another matching's counts to this one.
    pub fn add(&mut self, o: &Matching) {
        self.commands += o.commands;
        self.hits += o.hits;
        self.misses += o.misses;
        self.wrong += o.wrong;
        self.false_alarms += o.false_alarms;
        self.latencies_s.extend(&o.latencies_s);
    }
}

/// Matches each detection, in time order, to the earliest unmatched true command whose
/// symbol started before it and ended at most `tolerance_s` before it.
pub fn match_detections(truth: &[TrueCommand], dets: &[Detection], tolerance_s: f32) -> Matching {
    let tol = (tolerance_s * SAMPLE_RATE_HZ).round() as usize;
    let mut used = vec![false; truth.len()];
    let mut m = Matching {
        commands: truth.len(),
        ..Matching::default()
    };
    for d in dets {
        let hit = truth
            .iter()
            .enumerate()
            .find(|(k, t)| !used[*k] && t.start <= d.sample && d.sample <= t.end + tol);
        match hit {
            Some((k, t)) => {
                used[k] = true;
                if t.label == d.label {
                    m.hits += 1;
                    m.latencies_s
                        .push((d.sample as f32 - t.end as f32) / SAMPLE_RATE_HZ);
                } else {
                    m.wrong += 1;
                }
            }
            None => m.false_alarms += 1,
        }
    }
    m.misses = used.iter().filter(|u| !**u).count();
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matching_counts_hits_misses_wrong_and_false_alarms() {
        let truth = [
            TrueCommand {
                label: 0,
                start: 100,
                end: 150,
            },
            TrueCommand {
                label: 1,
                start: 400,
                end: 450,
            },
            TrueCommand {
                label: 2,
                start: 800,
                end: 850,
            },
        ];
        let dets = [
            Detection {
                label: 0,
                sample: 200,
            },
            Detection {
                label: 3,
                sample: 300,
            },
            Detection {
                label: 2,
                sample: 500,
            },
        ];
        let m = match_detections(&truth, &dets, 1.0);
        assert_eq!((m.hits, m.wrong, m.false_alarms, m.misses), (1, 1, 1, 1));
        assert_eq!(m.latencies_s, vec![0.5]);
    }
}
