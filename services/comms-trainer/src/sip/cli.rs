//! `dyad comms sip-study`: the sip-and-puff study on the library code, one JSON line on
//! stdout, a progress bar on stderr, and with `--output` the full results and the plots.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::json;

use super::study::{StudyConfig, StudyResult, UserTrace, run};
use super::{CLASSES, plot};

/// Arguments of `dyad comms sip-study`.
#[derive(Debug, Clone, clap::Args)]
pub struct SipStudyArgs {
    /// Simulated users.
    #[arg(long, value_name = "N", default_value_t = 5)]
    pub users: usize,
    /// Demos per symbol (and rests) each user gives for training.
    #[arg(long, value_name = "N", default_value_t = 5)]
    pub demos: usize,
    /// Seeds the users, their trials and the training.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,
    /// Directory for sip-study.json (with the confusion matrices) and the SVG plots.
    #[arg(long, value_name = "DIR")]
    pub output: Option<PathBuf>,
    /// Distortions per demo (1000 in the thesis).
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub augment: usize,
    /// Passes over the augmented set.
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub epochs: usize,
    /// Held-out trials per class.
    #[arg(long, value_name = "N", default_value_t = 40)]
    pub test_trials: usize,
    /// Commands in each user's continuous recording.
    #[arg(long, value_name = "N", default_value_t = 30)]
    pub stream_commands: usize,
    /// Scales the users' trial-to-trial variability and sensor noise (0-3; 1 as drawn).
    #[arg(long, value_name = "X", default_value_t = 1.0)]
    pub variability: f32,
}

impl SipStudyArgs {
    pub fn config(&self) -> StudyConfig {
        let mut c = StudyConfig {
            users: self.users,
            demos: self.demos,
            seed: self.seed,
            test_trials: self.test_trials,
            stream_commands: self.stream_commands,
            variability: self.variability,
            ..StudyConfig::default()
        };
        c.train.augment = self.augment;
        // Displaced copies for the rejection class in the default proportion (250 per 1000).
        c.train.displaced = self.augment.div_ceil(4);
        c.train.epochs = self.epochs;
        c
    }
}

/// The JSON summary: per user the CNN and DTW accuracy and the streaming counts.
pub fn summary(cfg: &StudyConfig, r: &StudyResult) -> serde_json::Value {
    let users: Vec<serde_json::Value> = r
        .users
        .iter()
        .map(|u| {
            json!({
                "user": u.user,
                "symbols": u.symbols,
                "cnn_accuracy": u.cnn_accuracy,
                "dtw_accuracy": u.dtw_accuracy,
                "cnn_rest_accuracy": u.cnn_rest_accuracy,
                "dtw_rest_accuracy": u.dtw_rest_accuracy,
                "stream": {
                    "commands": u.stream.commands,
                    "hits": u.stream.hits,
                    "misses": u.stream.misses,
                    "wrong": u.stream.wrong,
                    "false_alarms": u.stream.false_alarms,
                    "median_latency_s": u.stream.median_latency_s(),
                },
            })
        })
        .collect();
    let n = r.users.len().max(1) as f64;
    let mean = |f: fn(&super::study::UserResult) -> f64| r.users.iter().map(f).sum::<f64>() / n;
    json!({
        "users": users,
        "mean_cnn_accuracy": mean(|u| u.cnn_accuracy),
        "mean_dtw_accuracy": mean(|u| u.dtw_accuracy),
        "min_cnn_accuracy": r.users.iter().map(|u| u.cnn_accuracy).fold(1.0, f64::min),
        "demos": cfg.demos,
        "augment": cfg.train.augment,
        "seed": cfg.seed,
        "variability": cfg.variability,
        "seconds": r.seconds,
    })
}

/// Writes sip-study.json and the plots sip-symbols.svg, sip-accuracy.svg and sip-stream.svg
/// (the first user's first 40 s) to `dir`.
pub fn write_outputs(
    dir: &Path,
    cfg: &StudyConfig,
    r: &StudyResult,
    traces: &[UserTrace],
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let write = |name: &str, text: String| -> anyhow::Result<()> {
        let p = dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
    };
    let mut full = summary(cfg, r);
    full["classes"] = json!(CLASSES);
    full["results"] = serde_json::to_value(r)?;
    write("sip-study.json", serde_json::to_string_pretty(&full)?)?;
    write("sip-symbols.svg", plot::symbols_svg(traces))?;
    write("sip-accuracy.svg", plot::accuracy_svg(r))?;
    if let Some(t) = traces.first() {
        write("sip-stream.svg", plot::stream_svg(t, 40.0))?;
    }
    Ok(())
}

/// Runs the study as `dyad comms sip-study` does and returns the JSON line it prints.
pub fn study(args: &SipStudyArgs) -> anyhow::Result<serde_json::Value> {
    let cfg = args.config();
    let bar = std::io::stderr().is_terminal();
    let mut last = u32::MAX;
    let (r, traces) = run(&cfg, &mut |user, f| {
        let pct = (f * 100.0) as u32;
        if pct != last {
            last = pct;
            let filled = (pct / 4).min(25) as usize;
            let line = format!(
                "[{}{}] {pct:3}% {user}",
                "#".repeat(filled),
                " ".repeat(25 - filled)
            );
            if bar {
                eprint!("\r{line}");
            } else if pct.is_multiple_of(10) {
                eprintln!("{line}");
            }
        }
    })
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    if bar {
        eprintln!();
    }
    if let Some(dir) = &args.output {
        write_outputs(dir, &cfg, &r, &traces)?;
    }
    Ok(summary(&cfg, &r))
}

/// `dyad comms sip-study`: prints the summary as one JSON line.
pub fn main(args: &SipStudyArgs) -> anyhow::Result<()> {
    let s = study(args)?;
    writeln!(std::io::stdout().lock(), "{s}")?;
    Ok(())
}
