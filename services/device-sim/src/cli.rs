//! `dyad simulate`: one simulated recording as CSV, for researchers who want synthetic data
//! (the same data `RunTrial` returns: one header row of channel names, one row per sample).
//!
//! ```text
//! dyad simulate --task ball-in-bowl|nail-and-hammer|object-hit|open-loop [--resonance HZ]
//!   [--haptics on|off] [--ball moving|still] --group able-bodied|stroke [--fma N]
//!   --arm paretic|nonparetic|left|right [--loading 0|0.35] --seed N --output FILE.csv
//! ```
//!
//! `--arm left|right` is an able-bodied participant's arm; `paretic|nonparetic` a stroke
//! survivor's (simulated with the paretic side on the left; the model is mirror-symmetric).
//! `--seed` seeds both the person's traits and the trial. `--population FILE.toml` draws the
//! person from a population fitted with `dyad simulate fit` instead of the shipped default;
//! its id is recorded in the recording's provenance (`config_json`).
//!
//! ```text
//! dyad simulate fit --data DIR --output PARAMS.toml [--seed N] [--evaluations N]
//!   [--trials N] [--seeds N] [--from PARAMS.toml] [--trends] [--name NAME] [--report REPORT.json]
//! dyad simulate compare --data DIR [--population PARAMS.toml] [--seed N] [--trials N]
//!   --output REPORT.json
//! dyad simulate cross-validate --data DIR [--seed N] [--evaluations N] [--trials N]
//!   [--check-trials N] [--seeds N] [--from PARAMS.toml] [--trends] --output FOLDS.json
//! ```
//!
//! `fit` estimates a population from the lab's recorded ball-in-bowl metrics (the
//! `dynamictasks` data directory: see `crate::fit`), deterministic given `--seed`;
//! `compare` simulates the data's design on fresh seeds and writes the comparison as JSON
//! (what `scripts/fidelity/plots.py` plots); `cross-validate` fits without each stroke
//! survivor in turn and reports the error on the person left out.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;

use dyad_proto::study::MAX_UE_FMA;

use crate::domain::{ArmRole, BallMotion, Group, Side, TaskKind};
use crate::fit::{self, FitOptions, data::LabData};
use crate::human::Population;
use crate::trial::{Conditions, ParticipantSpec, Recording, TrialSpec, run_trial};

// The flags' values are the shared display names (`dyad_proto::names`), through the domain
// enums: clap lists and parses exactly those spellings.
macro_rules! value_enum_by_name {
    ($t:ty) => {
        impl clap::ValueEnum for $t {
            fn value_variants<'a>() -> &'a [Self] {
                &<$t>::ALL
            }

            fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
                Some(clap::builder::PossibleValue::new(self.name()))
            }
        }
    };
}

value_enum_by_name!(TaskKind);
value_enum_by_name!(BallMotion);
value_enum_by_name!(Group);

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnOff {
    On,
    Off,
}

/// `--arm`: a stroke survivor's arm by its role, or an able-bodied participant's by its side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmArg {
    Role(ArmRole),
    Side(Side),
}

impl clap::ValueEnum for ArmArg {
    fn value_variants<'a>() -> &'a [Self] {
        &[
            ArmArg::Role(ArmRole::Paretic),
            ArmArg::Role(ArmRole::Nonparetic),
            ArmArg::Side(Side::Left),
            ArmArg::Side(Side::Right),
        ]
    }

    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        Some(clap::builder::PossibleValue::new(match self {
            ArmArg::Role(r) => r.name(),
            ArmArg::Side(s) => s.name(),
        }))
    }
}

/// Simulate one trial and write it as CSV, or fit or check a population (subcommands).
#[derive(Debug, Clone, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SimulateArgs {
    #[command(subcommand)]
    pub command: Option<PopulationCommand>,
    /// The task.
    #[arg(long, value_enum, required = true)]
    pub task: Option<TaskKind>,
    /// Ball-in-bowl resonance in Hz, in (0, 4].
    #[arg(long, default_value_t = 1.0)]
    pub resonance: f64,
    /// Haptic rendering.
    #[arg(long, value_enum, default_value_t = OnOff::On)]
    pub haptics: OnOff,
    /// Ball moving (kicked) or still.
    #[arg(long, value_enum, default_value_t = BallMotion::Moving)]
    pub ball: BallMotion,
    /// Participant group.
    #[arg(long, value_enum, required = true)]
    pub group: Option<Group>,
    /// UE-FMA 0-66 (required for stroke).
    #[arg(long)]
    pub fma: Option<u32>,
    /// The arm: left|right (able-bodied) or paretic|nonparetic (stroke).
    #[arg(long, value_enum, required = true)]
    pub arm: Option<ArmArg>,
    /// Shoulder-abduction loading as a fraction of the maximum (the studies: 0 or 0.35).
    #[arg(long, default_value_t = 0.0)]
    pub loading: f64,
    /// Seed of the person and the trial.
    #[arg(long, required = true)]
    pub seed: Option<u64>,
    /// A population file (`dyad simulate fit`); the shipped default when not given.
    #[arg(long)]
    pub population: Option<PathBuf>,
    /// Where to write the CSV.
    #[arg(long, required = true)]
    pub output: Option<PathBuf>,
}

/// `dyad simulate fit` and `dyad simulate compare`.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum PopulationCommand {
    /// Fit a population to the lab's recorded ball-in-bowl data.
    Fit(FitArgs),
    /// Simulate the data's design with a population on fresh seeds and compare.
    Compare(CompareArgs),
    /// Leave one stroke survivor out: fit on the others, predict them, for each in turn.
    CrossValidate(CrossValidateArgs),
}

/// `dyad simulate cross-validate`.
#[derive(Debug, Clone, clap::Args)]
pub struct CrossValidateArgs {
    /// The data directory.
    #[arg(long)]
    pub data: PathBuf,
    /// Seed of the folds' simulated people and trials.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Objective evaluations per fold (each starts from the hand-tuned constants, as the
    /// full fit does, so no fold starts from numbers that saw the person left out).
    #[arg(long, default_value_t = 60)]
    pub evaluations: usize,
    /// Simulated trials per person and condition while fitting a fold.
    #[arg(long, default_value_t = 1)]
    pub trials: usize,
    /// Simulated trials per condition for the person left out (fresh seeds).
    #[arg(long, default_value_t = 9)]
    pub check_trials: usize,
    /// Designs each fold's objective averages over (as `fit --seeds`).
    #[arg(long, default_value_t = 1)]
    pub seeds: usize,
    /// Start every fold from this population instead of the hand-tuned constants (one that
    /// saw no recording, so that no fold starts from numbers fitted to the person left out).
    #[arg(long)]
    pub from: Option<PathBuf>,
    /// Fit every fold to the thesis's trends too (as `fit --trends`).
    #[arg(long)]
    pub trends: bool,
    /// Where to write the folds (JSON).
    #[arg(long)]
    pub output: PathBuf,
}

/// `dyad simulate fit`.
#[derive(Debug, Clone, clap::Args)]
pub struct FitArgs {
    /// The data directory (stroke-energy-at-resonance.csv, stroke-spectra.csv,
    /// able-bodied-energy.csv).
    #[arg(long)]
    pub data: PathBuf,
    /// Where to write the fitted population (TOML).
    #[arg(long)]
    pub output: PathBuf,
    /// Seed of the simulated people and trials (common to every candidate).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Objective evaluations.
    #[arg(long, default_value_t = 150)]
    pub evaluations: usize,
    /// Simulated trials per person and condition while fitting.
    #[arg(long, default_value_t = 2)]
    pub trials: usize,
    /// Designs the objective averages over (seeds `--seed`, `--seed` + 1, ...: other
    /// simulated people and noise each); 1 is the single design of earlier fits.
    #[arg(long, default_value_t = 1)]
    pub seeds: usize,
    /// Start from this population (default: the hand-tuned constants).
    #[arg(long)]
    pub from: Option<PathBuf>,
    /// Also fit to the thesis's trends this data does not measure (chapter 2's open-loop
    /// peak in 3-5 Hz, chapter 3's percent loss bands), with room inside each band.
    #[arg(long)]
    pub trends: bool,
    /// Name of the fitted population.
    #[arg(long, default_value = "dynamictasks-fit")]
    pub name: String,
    /// Also write the fit's comparison on fresh seeds as JSON.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// `dyad simulate compare`.
#[derive(Debug, Clone, clap::Args)]
pub struct CompareArgs {
    /// The data directory.
    #[arg(long)]
    pub data: PathBuf,
    /// The population (default: the shipped one).
    #[arg(long)]
    pub population: Option<PathBuf>,
    /// Seed of the simulated people and trials (use one the fit did not).
    #[arg(long, default_value_t = 1001)]
    pub seed: u64,
    /// Simulated trials per person and condition (the lab recorded 9).
    #[arg(long, default_value_t = 9)]
    pub trials: usize,
    /// Where to write the comparison (JSON).
    #[arg(long)]
    pub output: PathBuf,
}

/// The trial `args` describe, validated.
pub fn spec_from_args(args: &SimulateArgs) -> anyhow::Result<TrialSpec> {
    let need = |flag: &str| anyhow::anyhow!("{flag}: required");
    let group = args.group.ok_or_else(|| need("--group"))?;
    let arm = args.arm.ok_or_else(|| need("--arm"))?;
    let seed = args.seed.ok_or_else(|| need("--seed"))?;
    let task = args.task.ok_or_else(|| need("--task"))?;
    // A stroke survivor is simulated with the paretic side on the left (the model is
    // mirror-symmetric).
    let (arm_role, side) = match (group, arm) {
        (Group::AbleBodied, ArmArg::Side(side)) => (ArmRole::Unaffected, side),
        (Group::Stroke, ArmArg::Role(ArmRole::Paretic)) => (ArmRole::Paretic, Side::Left),
        (Group::Stroke, ArmArg::Role(ArmRole::Nonparetic)) => (ArmRole::Nonparetic, Side::Right),
        (Group::AbleBodied, _) => {
            anyhow::bail!("--arm: an able-bodied participant's arm is left or right")
        }
        (Group::Stroke, _) => {
            anyhow::bail!("--arm: a stroke survivor's arm is paretic or nonparetic")
        }
    };
    let ue_fma = match (group, args.fma) {
        (Group::Stroke, None) => {
            anyhow::bail!("--fma: required for a stroke survivor (0-{MAX_UE_FMA})")
        }
        (_, Some(f)) => f,
        (Group::AbleBodied, None) => MAX_UE_FMA,
    };
    let mut spec = TrialSpec::new(
        Conditions {
            task,
            resonance_hz: if task == TaskKind::BallInBowl {
                args.resonance
            } else {
                0.0
            },
            haptics: args.haptics == OnOff::On,
            ball: args.ball,
            side,
            arm_role,
            loading_fraction: args.loading,
            duration_s: 0.0,
        },
        ParticipantSpec {
            group,
            ue_fma,
            seed,
            person_seed: Some(seed),
        },
    );
    if let Some(path) = &args.population {
        spec.population =
            Population::load(path).map_err(|e| anyhow::anyhow!("--population {e}"))?;
    }
    // Name the flag as well as the request field.
    spec.validated().map_err(|e| {
        let msg = e.to_string();
        let flag = [
            ("conditions.resonance_hz", "--resonance"),
            ("conditions.loading_fraction", "--loading"),
            ("participant.ue_fma", "--fma"),
        ]
        .into_iter()
        .find(|(field, _)| msg.starts_with(field));
        match flag {
            Some((_, flag)) => anyhow::anyhow!("{flag}: {msg}"),
            None => anyhow::anyhow!("{msg}"),
        }
    })
}

/// Writes `rec` as CSV: a header row of channel names, then one row per sample.
pub fn write_csv(rec: &Recording, out: &mut impl Write) -> std::io::Result<()> {
    let names: Vec<&str> = rec.channels.iter().map(|c| c.name).collect();
    writeln!(out, "{}", names.join(","))?;
    let mut line = String::new();
    for k in 0..rec.len() {
        line.clear();
        for (i, c) in rec.channels.iter().enumerate() {
            if i > 0 {
                line.push(',');
            }
            // f64's Display is the shortest string that reads back to the same value.
            line.push_str(&c.values[k].to_string());
        }
        writeln!(out, "{line}")?;
    }
    Ok(())
}

/// Runs `dyad simulate` (one trial, or the `fit` and `compare` subcommands).
pub fn simulate(args: &SimulateArgs) -> anyhow::Result<()> {
    match &args.command {
        Some(PopulationCommand::Fit(f)) => return fit_command(f),
        Some(PopulationCommand::Compare(c)) => return compare_command(c),
        Some(PopulationCommand::CrossValidate(c)) => return cross_validate_command(c),
        None => {}
    }
    let spec = spec_from_args(args)?;
    let output = args
        .output
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("--output: required"))?;
    let rec = run_trial(&spec).map_err(|e| anyhow::anyhow!("{e}"))?;
    write_file(output, |w| write_csv(&rec, w))?;
    tracing::info!(
        task = spec.conditions.task.name(),
        samples = rec.len(),
        score = rec.summary.score,
        population = spec.population.id(),
        output = %output.display(),
        "recording written"
    );
    Ok(())
}

/// Writes a whole file through `body` (a failure names the path).
fn write_file(
    path: &std::path::Path,
    body: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
) -> anyhow::Result<()> {
    let file = std::fs::File::create(path)
        .with_context(|| format!("--output {}: cannot create", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    body(&mut w).with_context(|| format!("--output {}: write failed", path.display()))?;
    w.flush()
        .with_context(|| format!("--output {}: write failed", path.display()))
}

fn load_data(dir: &std::path::Path) -> anyhow::Result<LabData> {
    LabData::load(dir).map_err(|e| anyhow::anyhow!("--data {}: {e}", dir.display()))
}

fn load_population(path: Option<&std::path::Path>, flag: &str) -> anyhow::Result<Population> {
    match path {
        Some(p) => Population::load(p).map_err(|e| anyhow::anyhow!("{flag} {e}")),
        None => Ok(Population::default()),
    }
}

/// `dyad simulate fit`.
pub fn fit_command(a: &FitArgs) -> anyhow::Result<()> {
    let data = load_data(&a.data)?;
    let start = match &a.from {
        Some(p) => load_population(Some(p), "--from")?,
        None => Population::thesis_tuned(),
    };
    if a.seeds == 0 {
        anyhow::bail!("--seeds 0: must be at least 1");
    }
    let options = FitOptions {
        seed: a.seed,
        max_evaluations: a.evaluations,
        stroke_trials: a.trials,
        trends: a.trends,
        seeds: a.seeds,
        ..FitOptions::default()
    };
    let started = std::time::Instant::now();
    let mut result = fit::fit(&data, &start, &options, &mut |i, loss| {
        tracing::info!(evaluation = i, loss, "fit");
    })
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    result.population.name = a.name.clone();
    result.population.source = format!(
        "dyad simulate fit --data {} --seed {} --evaluations {} --trials {}{}{}{} (loss {:.4} from {:.4}, {} evaluations, {:.0} s)",
        a.data.display(),
        a.seed,
        a.evaluations,
        a.trials,
        if a.seeds > 1 {
            format!(" --seeds {}", a.seeds)
        } else {
            String::new()
        },
        if a.trends { " --trends" } else { "" },
        a.from
            .as_ref()
            .map_or(String::new(), |p| format!(" --from {}", p.display())),
        result.loss,
        result.start_loss,
        result.evaluations,
        started.elapsed().as_secs_f64()
    );
    let text = result.population.to_toml();
    write_file(&a.output, |w| w.write_all(text.as_bytes()))?;
    println!(
        "population {} written to {} (loss {:.4}, start {:.4})",
        result.population.id(),
        a.output.display(),
        result.loss,
        result.start_loss
    );
    if let Some(report) = &a.report {
        let check = FitOptions {
            seed: a.seed.wrapping_add(1000),
            stroke_trials: 9,
            ..options.clone()
        };
        let comparison = fit::compare(&data, &result.population, &check);
        let json = serde_json::json!({
            "population": result.population.id(),
            "options": options,
            "loss": result.loss,
            "start_loss": result.start_loss,
            "comparison": comparison,
        });
        let text = serde_json::to_string_pretty(&json)?;
        write_file(report, |w| w.write_all(text.as_bytes()))?;
    }
    Ok(())
}

/// `dyad simulate cross-validate`.
pub fn cross_validate_command(a: &CrossValidateArgs) -> anyhow::Result<()> {
    let data = load_data(&a.data)?;
    if a.trials == 0 || a.check_trials == 0 {
        anyhow::bail!("--trials, --check-trials: must be at least 1");
    }
    if a.seeds == 0 {
        anyhow::bail!("--seeds 0: must be at least 1");
    }
    let fold = FitOptions {
        seed: a.seed,
        max_evaluations: a.evaluations,
        stroke_trials: a.trials,
        trends: a.trends,
        seeds: a.seeds,
        ..FitOptions::default()
    };
    let start = match &a.from {
        Some(p) => load_population(Some(p), "--from")?,
        None => Population::thesis_tuned(),
    };
    let check = FitOptions {
        seed: a.seed.wrapping_add(1000),
        stroke_trials: a.check_trials,
        trends: false,
        ..fold.clone()
    };
    let folds = fit::leave_one_out(&data, &start, &fold, &check, &mut |s, i, l| {
        tracing::info!(left_out = s, evaluation = i, loss = l, "fold")
    })
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let errors: Vec<f64> = folds.iter().map(|f| f.median_error).collect();
    let json = serde_json::json!({
        "options": fold,
        "check_trials": a.check_trials,
        "median_of_median_errors": fit::stats::quantile(&errors, 0.5),
        "worst_median_error": errors.iter().copied().fold(0.0, f64::max),
        "folds": folds,
    });
    let text = serde_json::to_string_pretty(&json)?;
    write_file(&a.output, |w| w.write_all(text.as_bytes()))?;
    for f in &folds {
        println!(
            "left out {} (UE-FMA {}): median error per group {:.3}",
            f.subject, f.ue_fma, f.median_error
        );
    }
    Ok(())
}

/// `dyad simulate compare`.
pub fn compare_command(a: &CompareArgs) -> anyhow::Result<()> {
    let data = load_data(&a.data)?;
    let population = load_population(a.population.as_deref(), "--population")?;
    if a.trials == 0 {
        anyhow::bail!("--trials: must be at least 1");
    }
    let options = FitOptions {
        seed: a.seed,
        stroke_trials: a.trials,
        able_trials: a.trials,
        // The trend trials run after the others and leave their seeds as they were.
        trends: true,
        ..FitOptions::default()
    };
    let (c, trends) = fit::compare_with_trends(&data, &population, &options);
    let json = serde_json::json!({
        "population": population.id(),
        "params": population.params,
        "seed": a.seed,
        "trials_per_condition": a.trials,
        "worst_median_error": c.worst_median_error(),
        "medians_within_0_04": c.medians_within(0.04),
        "worst_spectrum_error": c.worst_spectrum_error(),
        "peaks_off_by_more_than_a_bin": c.peaks_off_by_more_than_a_bin(),
        "worst_able_ratio_error": c.worst_able_ratio_error(),
        "comparison": c,
        "trends": trends,
    });
    let text = serde_json::to_string_pretty(&json)?;
    write_file(&a.output, |w| w.write_all(text.as_bytes()))?;
    println!(
        "{}: {}/{} group medians within 0.04 (worst {:.3}), worst spectrum error {:.1} %, {} peaks off by more than a bin, worst able-bodied ratio error {:.1} %",
        population.id(),
        c.medians_within(0.04),
        c.groups.len(),
        c.worst_median_error(),
        100.0 * c.worst_spectrum_error(),
        c.peaks_off_by_more_than_a_bin(),
        100.0 * c.worst_able_ratio_error()
    );
    println!(
        "open-loop peaks {:.2?} Hz; median percent loss at 1, 1.5, 2.5 Hz: moderate-severe {:.1?} %, mild {:.1?} %",
        trends.open_loop_peaks_hz, trends.loss_moderate_severe, trends.loss_mild
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: SimulateArgs,
    }

    fn parse(extra: &[&str], out: &std::path::Path) -> SimulateArgs {
        let mut argv = vec!["dyad-simulate"];
        argv.extend_from_slice(extra);
        let o = out.to_string_lossy().to_string();
        argv.extend_from_slice(&["--output", &o]);
        Cli::try_parse_from(argv)
            .map(|c| c.args)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    fn read(path: &std::path::Path) -> (Vec<String>, Vec<Vec<f64>>) {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let header = lines
            .next()
            .unwrap()
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .map(|l| l.split(',').map(|v| v.parse::<f64>().unwrap()).collect())
            .collect();
        (header, rows)
    }

    #[test]
    fn writes_a_header_and_one_row_per_sample_for_every_task() {
        let dir = tempfile::tempdir().unwrap();
        let cases: [(&[&str], usize, &str); 4] = [
            (
                &[
                    "--task",
                    "ball-in-bowl",
                    "--resonance",
                    "1.5",
                    "--haptics",
                    "off",
                    "--ball",
                    "moving",
                    "--group",
                    "able-bodied",
                    "--arm",
                    "right",
                    "--seed",
                    "3",
                ],
                600,
                "ball_energy",
            ),
            (
                &[
                    "--task",
                    "nail-and-hammer",
                    "--group",
                    "stroke",
                    "--fma",
                    "30",
                    "--arm",
                    "paretic",
                    "--loading",
                    "0.35",
                    "--seed",
                    "4",
                ],
                1000,
                "nail_angle_deg",
            ),
            (
                &[
                    "--task",
                    "open-loop",
                    "--group",
                    "able-bodied",
                    "--arm",
                    "left",
                    "--seed",
                    "5",
                ],
                3000,
                "effort",
            ),
            (
                &[
                    "--task",
                    "object-hit",
                    "--group",
                    "stroke",
                    "--fma",
                    "50",
                    "--arm",
                    "nonparetic",
                    "--seed",
                    "6",
                ],
                24000,
                "other_fx",
            ),
        ];
        for (i, (argv, rows_expected, own)) in cases.iter().enumerate() {
            let path = dir.path().join(format!("t{i}.csv"));
            let args = parse(argv, &path);
            simulate(&args).unwrap();
            let (header, rows) = read(&path);
            for must in ["t", "x", "y", "z", "fx", "fy", "lifted", "green", own] {
                assert!(
                    header.iter().any(|h| h == must),
                    "{argv:?}: no {must} in {header:?}"
                );
            }
            assert_eq!(rows.len(), *rows_expected, "{argv:?}");
            assert!(rows.iter().all(|r| r.len() == header.len()));
            // The same data RunTrial returns.
            let rec = run_trial(&spec_from_args(&args).unwrap()).unwrap();
            let fx_col = header.iter().position(|h| h == "fx").unwrap();
            let fx: Vec<f64> = rows.iter().map(|r| r[fx_col]).collect();
            assert_eq!(fx, rec.channel("fx").unwrap(), "{argv:?}: exact round trip");
        }
    }

    #[test]
    fn bad_flags_are_refused_with_the_flag_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.csv");
        let cases: [(&[&str], &str); 5] = [
            (
                &[
                    "--task",
                    "ball-in-bowl",
                    "--resonance",
                    "5",
                    "--group",
                    "able-bodied",
                    "--arm",
                    "left",
                    "--seed",
                    "1",
                ],
                "--resonance",
            ),
            (
                &[
                    "--task",
                    "ball-in-bowl",
                    "--group",
                    "stroke",
                    "--arm",
                    "paretic",
                    "--seed",
                    "1",
                ],
                "--fma",
            ),
            (
                &[
                    "--task",
                    "ball-in-bowl",
                    "--group",
                    "stroke",
                    "--fma",
                    "70",
                    "--arm",
                    "paretic",
                    "--seed",
                    "1",
                ],
                "--fma",
            ),
            (
                &[
                    "--task",
                    "ball-in-bowl",
                    "--group",
                    "able-bodied",
                    "--arm",
                    "paretic",
                    "--seed",
                    "1",
                ],
                "--arm",
            ),
            (
                &[
                    "--task",
                    "open-loop",
                    "--group",
                    "able-bodied",
                    "--arm",
                    "left",
                    "--loading",
                    "1.5",
                    "--seed",
                    "1",
                ],
                "--loading",
            ),
        ];
        for (argv, flag) in cases {
            let e = simulate(&parse(argv, &path)).unwrap_err().to_string();
            assert!(e.contains(flag), "{argv:?}: {e}");
        }
        assert!(!path.exists(), "nothing written on bad input");
        let mut argv = vec![
            "x", "--task", "juggling", "--group", "stroke", "--arm", "left", "--seed", "1",
            "--output", "o.csv",
        ];
        assert!(Cli::try_parse_from(&argv).is_err(), "unknown task");
        argv[2] = "open-loop";
        argv[8] = "-1";
        assert!(Cli::try_parse_from(&argv).is_err(), "negative seed");
    }
}
