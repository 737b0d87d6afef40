//! `dyad gait`: NCD on anyone's kinematics from a CSV file, and the walking-data generator,
//! on the same library code as the service. Output is JSON on stdout.
//!
//! `dyad gait segment --input FILE.csv --rate HZ` fits NCD on every numeric column (a `t`
//! column is ignored; non-numeric columns are skipped) and prints `modes` (one label per
//! sample) and `transitions` (each `{"index", "from", "to"}`), with the settings used.

use std::path::PathBuf;

use anyhow::{Context, bail};
use serde_json::{Value, json};

use crate::basis::Basis;
use crate::events;
use crate::ncd::{self, NcdConfig, Series};
use crate::walking::{self, GaitKind, WalkingParams};

/// Largest CSV read (bytes).
pub const MAX_CSV_BYTES: u64 = 1024 * 1024 * 1024;

/// The `dyad gait` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Fit NCD on a CSV file's numeric columns and print the modes and transitions as JSON.
    Segment(SegmentArgs),
    /// Write generated walking data (12 kinematic channels and heel/toe pressure) as CSV.
    Generate(GenerateArgs),
}

/// Arguments of `dyad gait segment`.
#[derive(Debug, Clone, clap::Args)]
pub struct SegmentArgs {
    /// CSV with a header row; every numeric column is a channel, a `t` column is ignored.
    #[arg(long, value_name = "FILE.csv")]
    pub input: PathBuf,
    /// Sample rate of the file in Hz.
    #[arg(long, value_name = "HZ")]
    pub rate: f64,
    /// Basis functions: linear, quadratic, cubic, trig or a combination (quadratic+trig).
    #[arg(long, default_value = "linear")]
    pub basis: String,
    /// Samples per window (default: 0.12 s, at least N + 2 for N basis functions).
    #[arg(long, value_name = "N")]
    pub window: Option<usize>,
    /// Fraction of a window shared with the next, in [0, 1).
    #[arg(long, value_name = "X", default_value_t = 0.9)]
    pub overlap: f64,
    /// HDBSCAN's smallest cluster in windows (default: 1 % of the windows, at least 5).
    #[arg(long = "min-cluster-size", value_name = "N")]
    pub min_cluster_size: Option<usize>,
    /// HDBSCAN's min_samples (default: equal to the smallest cluster).
    #[arg(long = "min-samples", value_name = "N")]
    pub min_samples: Option<usize>,
    /// HDBSCAN's cluster selection: eom (excess of mass), leaf (the condensed tree's
    /// leaves) or count:N (exactly N phases: the N clusters that cover the condensed tree
    /// with the most stability; docs/gait-results.md uses it for the 4- and 6-phase
    /// decompositions).
    #[arg(
        long = "cluster-selection",
        value_name = "eom|leaf|count:N",
        default_value = "eom"
    )]
    pub cluster_selection: String,
    /// Ridge λ on each window's normalized G (K = A (G + λI)^-1), finite and >= 0; a
    /// larger λ damps the poorly excited directions of short windows (with --window 40
    /// --min-cluster-size 110 --min-samples 5 and λ 0.2-0.5 at 500 Hz it gave the 6-phase
    /// decomposition of docs/gait-results.md).
    #[arg(long, value_name = "LAMBDA", default_value_t = 1e-3)]
    pub regularization: f64,
    /// Treat the legs alike: channels whose names differ only in a side marker (_l/_r,
    /// _left/_right, or as a prefix) share one scaling and each window-operator entry is
    /// standardized with its mirror image, so swapping the legs' columns changes no
    /// distance (refused if a channel with a side marker has no partner).
    #[arg(long)]
    pub symmetric: bool,
    /// Also draw the channels with the phases shaded to this SVG file.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
}

/// Arguments of `dyad gait generate`.
#[derive(Debug, Clone, clap::Args)]
pub struct GenerateArgs {
    /// Where to write the kinematics CSV (t and the 12 channels).
    #[arg(long, value_name = "FILE.csv")]
    pub output: PathBuf,
    /// Where to write the ground-truth pressure CSV (t, heel_l, heel_r, toe_l, toe_r).
    #[arg(long, value_name = "FILE.csv")]
    pub pressure: Option<PathBuf>,
    /// Sample rate in Hz.
    #[arg(long, value_name = "HZ", default_value_t = 500.0)]
    pub rate: f64,
    /// Duration in seconds.
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    pub duration: f64,
    /// normal, hemiparetic or stiff-knee.
    #[arg(long, default_value = "normal")]
    pub gait: String,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Runs a subcommand, printing its JSON on stdout.
pub fn run(cmd: &Command) -> anyhow::Result<()> {
    let out = match cmd {
        Command::Segment(a) => segment(a)?,
        Command::Generate(a) => generate(a)?,
    };
    println!("{}", serde_json::to_string(&out)?);
    Ok(())
}

/// A CSV read into a series: numeric columns in file order, `t` dropped.
pub fn read_csv(text: &str, rate_hz: f64) -> anyhow::Result<Series> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        bail!("the CSV is empty: a header row and data rows are needed");
    };
    let names: Vec<String> = header
        .split(',')
        .map(|h| h.trim().trim_matches('"').to_string())
        .collect();
    let rows: Vec<(usize, Vec<&str>)> = lines
        .map(|(i, l)| (i + 1, l.split(',').map(str::trim).collect()))
        .collect();
    if rows.is_empty() {
        bail!("the CSV has a header but no data rows");
    }
    for (line, r) in &rows {
        if r.len() != names.len() {
            bail!(
                "line {line} has {} fields; the header has {} (every column needs a value in every row)",
                r.len(),
                names.len()
            );
        }
    }
    // A column is numeric when its first data row parses as a number; after that, a value
    // that does not parse is an error (not a silent skip).
    let mut out_names = Vec::new();
    let mut channels = Vec::new();
    for (c, name) in names.iter().enumerate() {
        if name.eq_ignore_ascii_case("t") || rows[0].1[c].parse::<f64>().is_err() {
            continue;
        }
        let mut v = Vec::with_capacity(rows.len());
        for (line, r) in &rows {
            let x: f64 = r[c].parse().with_context(|| {
                format!("line {line}, column {name:?}: {:?} is not a number", r[c])
            })?;
            if !x.is_finite() {
                bail!(
                    "line {line}, column {name:?}: {x} (every value must be finite; NaN and infinity are refused)"
                );
            }
            v.push(x);
        }
        out_names.push(name.clone());
        channels.push(v);
    }
    if channels.is_empty() {
        bail!(
            "no numeric column in the CSV (columns: {}; `t` is ignored)",
            names.join(", ")
        );
    }
    Ok(Series {
        rate_hz,
        names: out_names,
        channels,
    })
}

/// `dyad gait segment` without the printing: the JSON it prints.
pub fn segment(a: &SegmentArgs) -> anyhow::Result<Value> {
    if !(a.rate.is_finite() && a.rate > 0.0) {
        bail!("--rate {}: must be a positive number of Hz", a.rate);
    }
    if !(a.regularization.is_finite() && a.regularization >= 0.0) {
        bail!(
            "--regularization {}: must be finite and >= 0",
            a.regularization
        );
    }
    let size = std::fs::metadata(&a.input)
        .with_context(|| format!("reading {}", a.input.display()))?
        .len();
    if size > MAX_CSV_BYTES {
        bail!(
            "{} is {size} bytes; at most {MAX_CSV_BYTES}",
            a.input.display()
        );
    }
    let text = std::fs::read_to_string(&a.input)
        .with_context(|| format!("reading {}", a.input.display()))?;
    let series = read_csv(&text, a.rate).with_context(|| format!("{}", a.input.display()))?;
    let config = NcdConfig {
        basis: Basis::parse(&a.basis).map_err(|e| anyhow::anyhow!("--{e}"))?,
        window: a.window,
        overlap: a.overlap,
        min_cluster_size: a.min_cluster_size,
        min_samples: a.min_samples,
        regularization: a.regularization,
        symmetric: a.symmetric,
        cluster_selection: crate::cluster::Selection::parse(&a.cluster_selection).map_err(
            |_| {
                anyhow::anyhow!(
                    "--cluster-selection {:?}: expected eom, leaf or count:N (N >= 1)",
                    a.cluster_selection
                )
            },
        )?,
        ..NcdConfig::default()
    };
    let fit = ncd::fit(&series, &config).map_err(|e| anyhow::anyhow!("{e}"))?;
    let transitions = ncd::transitions(&fit.modes);
    if let Some(p) = &a.plot {
        let svg = crate::plot::segmentation_svg(
            &series,
            &fit.modes,
            &[],
            &format!(
                "{}: {} modes (basis {})",
                a.input.display(),
                fit.mode_count,
                config.basis.name()
            ),
        );
        std::fs::write(p, svg).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(json!({
        "modes": fit.modes,
        "transitions": transitions,
        "mode_count": fit.mode_count,
        "channels": series.names,
        "basis": config.basis.name(),
        "window": fit.resolved.windows.len,
        "step": fit.resolved.windows.step,
        "min_cluster_size": fit.resolved.cluster.min_cluster_size,
        "min_samples": fit.resolved.cluster.min_samples,
        "cluster_selection": config.cluster_selection.name(),
        "regularization": config.regularization,
        "symmetric": config.symmetric,
        "windows": fit.window_labels.len(),
        "noise_windows": fit.window_labels.iter().filter(|&&l| l < 0).count(),
        "min_dwell": fit.resolved.min_dwell,
    }))
}

fn generate(a: &GenerateArgs) -> anyhow::Result<Value> {
    let w = walking::generate(&WalkingParams {
        rate_hz: a.rate,
        duration_s: a.duration,
        kind: GaitKind::parse(&a.gait).map_err(|e| anyhow::anyhow!("--{e}"))?,
        seed: a.seed,
        ..WalkingParams::default()
    })
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let (kin, pressure) = walking_csv(&w);
    std::fs::write(&a.output, kin).with_context(|| format!("writing {}", a.output.display()))?;
    if let Some(p) = &a.pressure {
        std::fs::write(p, pressure).with_context(|| format!("writing {}", p.display()))?;
    }
    let ev = events::detect(&w.heel, &w.toe, 0.5);
    Ok(json!({
        "output": a.output.display().to_string(),
        "samples": w.series.len(),
        "channels": w.series.names,
        "events": ev,
    }))
}

/// Walking data as two CSV texts: kinematics (`t` and the 12 channels) and pressure
/// (`t`, heel_l, heel_r, toe_l, toe_r).
pub fn walking_csv(w: &walking::Walking) -> (String, String) {
    use std::fmt::Write as _;
    let mut k = String::from("t");
    for n in &w.series.names {
        k.push(',');
        k.push_str(n);
    }
    k.push('\n');
    let mut p = String::from("t,heel_l,heel_r,toe_l,toe_r\n");
    for i in 0..w.series.len() {
        let t = i as f64 / w.series.rate_hz;
        let _ = write!(k, "{t}");
        for c in &w.series.channels {
            let _ = write!(k, ",{}", c[i]);
        }
        k.push('\n');
        let _ = writeln!(
            p,
            "{t},{},{},{},{}",
            w.heel[0][i], w.heel[1][i], w.toe[0][i], w.toe[1][i]
        );
    }
    (k, p)
}
