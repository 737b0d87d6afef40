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
//! `--seed` seeds both the person's traits and the trial.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;

use dyad_proto::study::MAX_UE_FMA;

use crate::domain::{ArmRole, BallMotion, Group, Side, TaskKind};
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

/// Simulate one trial and write it as CSV.
#[derive(Debug, Clone, clap::Args)]
pub struct SimulateArgs {
    /// The task.
    #[arg(long, value_enum)]
    pub task: TaskKind,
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
    #[arg(long, value_enum)]
    pub group: Group,
    /// UE-FMA 0-66 (required for stroke).
    #[arg(long)]
    pub fma: Option<u32>,
    /// The arm: left|right (able-bodied) or paretic|nonparetic (stroke).
    #[arg(long, value_enum)]
    pub arm: ArmArg,
    /// Shoulder-abduction loading as a fraction of the maximum (the studies: 0 or 0.35).
    #[arg(long, default_value_t = 0.0)]
    pub loading: f64,
    /// Seed of the person and the trial.
    #[arg(long)]
    pub seed: u64,
    /// Where to write the CSV.
    #[arg(long)]
    pub output: PathBuf,
}

/// The trial `args` describe, validated.
pub fn spec_from_args(args: &SimulateArgs) -> anyhow::Result<TrialSpec> {
    let group = args.group;
    // A stroke survivor is simulated with the paretic side on the left (the model is
    // mirror-symmetric).
    let (arm_role, side) = match (group, args.arm) {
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
    let task = args.task;
    let spec = TrialSpec::new(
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
            seed: args.seed,
            person_seed: Some(args.seed),
        },
    );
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

/// Runs `dyad simulate`.
pub fn simulate(args: &SimulateArgs) -> anyhow::Result<()> {
    let spec = spec_from_args(args)?;
    let rec = run_trial(&spec).map_err(|e| anyhow::anyhow!("{e}"))?;
    let file = std::fs::File::create(&args.output)
        .with_context(|| format!("--output {}: cannot create", args.output.display()))?;
    let mut w = std::io::BufWriter::new(file);
    write_csv(&rec, &mut w)
        .with_context(|| format!("--output {}: write failed", args.output.display()))?;
    w.flush()
        .with_context(|| format!("--output {}: write failed", args.output.display()))?;
    tracing::info!(
        task = spec.conditions.task.name(),
        samples = rec.len(),
        score = rec.summary.score,
        output = %args.output.display(),
        "recording written"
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
