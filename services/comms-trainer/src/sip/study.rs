//! The study of `dyad comms sip-study` and `examples/sip_study.rs`: for each simulated user,
//! train a CNN on 5 demos per symbol (and 5 rests), classify held-out trials with it and with
//! the DTW baseline, and run the streaming classifier over a continuous recording with
//! commands among rests.

use std::time::Instant;

use serde::Serialize;

use super::cnn::{Classifier, TrainConfig, train};
use super::dtw::DtwNearest;
use super::stream::{Detection, Matching, Rule, detect, match_detections};
use super::user::{TrueCommand, User};
use super::{CLASSES, COMMANDS, Example, NET_LEN, REJECT, SipError, bail};
use crate::rng::Rng;

/// What the study runs.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyConfig {
    pub users: usize,
    /// Demos per symbol (and rests) for training.
    pub demos: usize,
    /// Seeds the users, their trials and the training.
    pub seed: u64,
    /// Held-out trials per class.
    pub test_trials: usize,
    /// Commands in each user's continuous recording.
    pub stream_commands: usize,
    /// A detection matches a command ending at most this long before it (s).
    pub tolerance_s: f32,
    /// Sakoe-Chiba band of the DTW baseline (samples at the network's rate).
    pub dtw_band: Option<usize>,
    /// Scales every user's trial-to-trial variability and noise ([`User::with_variability`]).
    pub variability: f32,
    pub train: TrainConfig,
    pub rule: Rule,
}

impl Default for StudyConfig {
    fn default() -> Self {
        StudyConfig {
            users: 5,
            demos: 5,
            seed: 1,
            test_trials: 40,
            stream_commands: 30,
            tolerance_s: 1.5,
            dtw_band: Some(NET_LEN / 5),
            variability: 1.0,
            train: TrainConfig::default(),
            rule: Rule::default(),
        }
    }
}

impl StudyConfig {
    pub fn check(&self) -> Result<(), SipError> {
        if self.users == 0 {
            bail!("users = 0: the study needs at least one user");
        }
        if self.users > 99 {
            bail!("users = {}: at most 99", self.users);
        }
        if self.demos == 0 {
            bail!("demos = 0: at least one demo per symbol is needed");
        }
        if self.test_trials == 0 {
            bail!("test_trials = 0: at least one held-out trial per class is needed");
        }
        if !(self.variability.is_finite() && (0.0..=3.0).contains(&self.variability)) {
            bail!("variability = {}: must be in [0, 3]", self.variability);
        }
        if self.stream_commands == 0 {
            bail!("stream_commands = 0: the streaming test needs at least one command");
        }
        Ok(())
    }
}

/// One user's results.
#[derive(Debug, Clone, Serialize)]
pub struct UserResult {
    pub user: String,
    /// The user's symbols for forward, left, right, stop (P/S puff/sip, upper case long).
    pub symbols: Vec<String>,
    /// Held-out command trials classified correctly (a "none" counts as an error).
    pub cnn_accuracy: f64,
    pub dtw_accuracy: f64,
    /// Held-out rests classified as "none".
    pub cnn_rest_accuracy: f64,
    pub dtw_rest_accuracy: f64,
    /// Rows: true class, columns: predicted class, in the order of [`CLASSES`].
    pub cnn_confusion: Vec<Vec<usize>>,
    pub dtw_confusion: Vec<Vec<usize>>,
    pub stream: Matching,
    pub train_size: usize,
    pub final_loss: f32,
    pub train_seconds: f64,
}

/// What the plots need of a user.
#[derive(Debug, Clone)]
pub struct UserTrace {
    pub user: User,
    /// The first raw demo of each command.
    pub demos: Vec<Vec<f32>>,
    pub signal: Vec<f32>,
    pub truth: Vec<TrueCommand>,
    pub detections: Vec<Detection>,
    pub frames: Vec<super::stream::Frame>,
}

/// The whole study.
#[derive(Debug, Clone, Serialize)]
pub struct StudyResult {
    pub users: Vec<UserResult>,
    pub seconds: f64,
}

fn accuracy(conf: &[Vec<usize>], rows: std::ops::Range<usize>) -> f64 {
    let (mut ok, mut all) = (0usize, 0usize);
    for r in rows {
        ok += conf[r][r];
        all += conf[r].iter().sum::<usize>();
    }
    ok as f64 / all.max(1) as f64
}

/// Raw trials, `n` per class, from `rng`.
fn trials(user: &User, n: usize, rng: &mut Rng) -> Vec<Example> {
    (0..=REJECT)
        .flat_map(|label| (0..n).map(move |_| label))
        .map(|label| Example {
            x: user.trial(label, rng),
            label,
        })
        .collect()
}

/// Runs one user: returns their results and trace.
pub fn run_user(
    cfg: &StudyConfig,
    index: usize,
    progress: &mut dyn FnMut(f32),
) -> Result<(UserResult, UserTrace), SipError> {
    let user = User::new(cfg.seed, index).with_variability(cfg.variability)?;
    let mut rng = Rng::new(cfg.seed.wrapping_mul(1_000_003) ^ (index as u64 + 1));
    let demos = trials(&user, cfg.demos, &mut rng);
    let test = trials(&user, cfg.test_trials, &mut rng);
    let t0 = Instant::now();
    let mut tc = cfg.train.clone();
    tc.seed = cfg.train.seed ^ (cfg.seed << 8) ^ index as u64;
    let mut clf: Classifier = train(&demos, &tc, &mut |f| progress(0.9 * f))?;
    let train_seconds = t0.elapsed().as_secs_f64();
    let pre_demos: Vec<Example> = demos
        .iter()
        .map(|d| {
            Ok(Example {
                x: clf.pre.trial(&d.x)?,
                label: d.label,
            })
        })
        .collect::<Result<_, SipError>>()?;
    let baseline = DtwNearest::new(pre_demos, cfg.dtw_band)?;
    let n = CLASSES.len();
    let mut cnn_conf = vec![vec![0usize; n]; n];
    let mut dtw_conf = vec![vec![0usize; n]; n];
    for t in &test {
        let x = clf.pre.trial(&t.x)?;
        let p = clf.probs(&x, 1);
        cnn_conf[t.label][super::cnn::argmax(&p)] += 1;
        dtw_conf[t.label][baseline.classify(&x)?] += 1;
    }
    progress(0.95);
    let (signal, truth) = user.stream(cfg.stream_commands, &mut rng)?;
    let (detections, frames) = detect(&mut clf, &signal, &cfg.rule)?;
    let stream = match_detections(&truth, &detections, cfg.tolerance_s);
    progress(1.0);
    let result = UserResult {
        user: user.code.clone(),
        symbols: user.symbols.iter().map(|s| s.code()).collect(),
        cnn_accuracy: accuracy(&cnn_conf, 0..COMMANDS),
        dtw_accuracy: accuracy(&dtw_conf, 0..COMMANDS),
        cnn_rest_accuracy: accuracy(&cnn_conf, REJECT..REJECT + 1),
        dtw_rest_accuracy: accuracy(&dtw_conf, REJECT..REJECT + 1),
        cnn_confusion: cnn_conf,
        dtw_confusion: dtw_conf,
        stream,
        train_size: clf.train_size,
        final_loss: clf.final_loss,
        train_seconds,
    };
    let trace = UserTrace {
        demos: (0..COMMANDS)
            .map(|c| demos[c * cfg.demos].x.clone())
            .collect(),
        user,
        signal,
        truth,
        detections,
        frames,
    };
    Ok((result, trace))
}

/// Runs every user in turn; `progress` gets the user's code and the share of the study done.
pub fn run(
    cfg: &StudyConfig,
    progress: &mut dyn FnMut(&str, f32),
) -> Result<(StudyResult, Vec<UserTrace>), SipError> {
    cfg.check()?;
    let t0 = Instant::now();
    let mut users = Vec::with_capacity(cfg.users);
    let mut traces = Vec::with_capacity(cfg.users);
    for i in 0..cfg.users {
        let code = format!("sim-{:02}", i + 1);
        let (r, t) = run_user(cfg, i, &mut |f| {
            progress(&code, (i as f32 + f) / cfg.users as f32)
        })?;
        users.push(r);
        traces.push(t);
    }
    Ok((
        StudyResult {
            users,
            seconds: t0.elapsed().as_secs_f64(),
        },
        traces,
    ))
}

/// The confusion matrix as a Markdown table (rows true, columns predicted).
pub fn confusion_markdown(conf: &[Vec<usize>]) -> String {
    let mut s = String::from("| true \\ predicted |");
    for c in CLASSES {
        s += &format!(" {c} |");
    }
    s += "\n|---|";
    s += &"---:|".repeat(CLASSES.len());
    s += "\n";
    for (r, row) in conf.iter().enumerate() {
        s += &format!("| {} |", CLASSES[r]);
        for v in row {
            s += &format!(" {v} |");
        }
        s += "\n";
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_study_settings_are_refused() {
        let mut none = |_: &str, _: f32| {};
        for (cfg, want) in [
            (
                StudyConfig {
                    users: 0,
                    ..StudyConfig::default()
                },
                "users = 0",
            ),
            (
                StudyConfig {
                    demos: 0,
                    ..StudyConfig::default()
                },
                "demos = 0",
            ),
            (
                StudyConfig {
                    stream_commands: 0,
                    ..StudyConfig::default()
                },
                "stream_commands = 0",
            ),
        ] {
            let e = run(&cfg, &mut none).unwrap_err();
            assert!(e.0.contains(want), "{e}");
        }
    }
}
