//! `dyad stats ...`: the study statistics for researchers who bring their own CSV files. The
//! same library code as the gRPC service; every command prints one JSON object. The key
//! names of `anova`, `pairwise-t` and `correlate` are a contract (issue 4) and do not change.

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::{Value, json};

use super::anova::{RmAnova, rm_anova};
use super::bootstrap::{BootstrapCi, CorrelationKind, correlation_ci, percent_loss_ci};
use super::correlation::{pearson, spearman};
use super::lmm::{Contrasts, LmmOptions, fit_csv, lmm_json};
use super::pairwise::{Adjust, pairwise_t};
use super::table::{Csv, Duplicates, WithinDesign, parse_csv};
use super::ttest::TTestKind;

/// Largest CSV file read (a study's long table is a few MB).
pub const MAX_CSV_BYTES: u64 = 512 * 1024 * 1024;

/// The `dyad stats` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum StatsCommand {
    /// Repeated-measures ANOVA (fully within-subject), as rstatix::anova_test / ez::ezANOVA.
    Anova(AnovaArgs),
    /// Pairwise t-tests between the levels of one factor, as pairwise.t.test.
    PairwiseT(PairwiseArgs),
    /// Pearson and Spearman correlation tests of two columns, as cor.test.
    Correlate(CorrelateArgs),
    /// A t-test between two levels of a factor, as t.test (paired, Welch or pooled).
    TTest(TTestArgs),
    /// Percentile bootstrap interval of the mean percent loss in function.
    PercentLoss(PercentLossArgs),
    /// A linear mixed model, as lme4's lmer, with Type II Wald chi-square tests as
    /// car::Anova(type = "II").
    Lmm(LmmArgs),
}

/// `dyad stats lmm --csv FILE --formula "E ~ Arm*Loading + (1+Arm*Loading|Subject)" [--ml] [--contrasts sum|treatment]`
#[derive(Debug, Clone, clap::Args)]
pub struct LmmArgs {
    /// CSV with a header row and one row per observation (trial).
    #[arg(long)]
    pub csv: PathBuf,
    /// The model in lme4's syntax; the response column is numeric, every other column it
    /// names is a factor.
    #[arg(long)]
    pub formula: String,
    /// Fit by REML (the default, as lmer).
    #[arg(long, conflicts_with = "ml")]
    pub reml: bool,
    /// Fit by maximum likelihood instead of REML.
    #[arg(long)]
    pub ml: bool,
    /// Factor coding: sum (contr.sum, the lab's setting) or treatment (contr.treatment).
    #[arg(long, default_value = "sum")]
    pub contrasts: String,
}

/// `dyad stats anova --csv FILE --subject COL --within COL[,COL] --value COL`
#[derive(Debug, Clone, clap::Args)]
pub struct AnovaArgs {
    /// Long-format CSV with a header row.
    #[arg(long)]
    pub csv: PathBuf,
    /// Column identifying the participant.
    #[arg(long)]
    pub subject: String,
    /// Within-subject factor columns, comma-separated; their order names the interactions.
    #[arg(long, value_delimiter = ',', required = true)]
    pub within: Vec<String>,
    /// Column of the measured value.
    #[arg(long)]
    pub value: String,
    /// Average a subject's repeated rows in one cell instead of refusing them.
    #[arg(long)]
    pub average_duplicates: bool,
}

/// `dyad stats pairwise-t --csv FILE --subject COL --factor COL --value COL [--paired] --adjust bonferroni`
#[derive(Debug, Clone, clap::Args)]
pub struct PairwiseArgs {
    #[arg(long)]
    pub csv: PathBuf,
    #[arg(long)]
    pub subject: String,
    /// The factor whose levels are compared.
    #[arg(long)]
    pub factor: String,
    #[arg(long)]
    pub value: String,
    /// Paired tests (observations paired by subject).
    #[arg(long)]
    pub paired: bool,
    /// Pool the SD over all groups; defaults to not --paired, as in R.
    #[arg(long)]
    pub pool_sd: Option<bool>,
    /// p-value adjustment: bonferroni, holm or none.
    #[arg(long, default_value = "bonferroni")]
    pub adjust: String,
    #[arg(long)]
    pub average_duplicates: bool,
}

/// `dyad stats correlate --csv FILE --x COL --y COL`
#[derive(Debug, Clone, clap::Args)]
pub struct CorrelateArgs {
    /// CSV with one row per pair.
    #[arg(long)]
    pub csv: PathBuf,
    #[arg(long)]
    pub x: String,
    #[arg(long)]
    pub y: String,
    /// Confidence level of the Pearson interval (and the bootstrap intervals).
    #[arg(long, default_value_t = 0.95)]
    pub conf_level: f64,
    /// Bootstrap resamples for percentile intervals of r and rho; 0 = none.
    #[arg(long, default_value_t = 0)]
    pub bootstrap: usize,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// `dyad stats t-test --csv FILE --subject COL --factor COL --value COL [--levels A,B] [--paired] [--var-equal]`
#[derive(Debug, Clone, clap::Args)]
pub struct TTestArgs {
    #[arg(long)]
    pub csv: PathBuf,
    #[arg(long)]
    pub subject: String,
    #[arg(long)]
    pub factor: String,
    #[arg(long)]
    pub value: String,
    /// The two levels compared (x first); defaults to the factor's two levels in order.
    #[arg(long, value_delimiter = ',')]
    pub levels: Vec<String>,
    #[arg(long)]
    pub paired: bool,
    /// Pooled-variance test instead of Welch's (unpaired only).
    #[arg(long)]
    pub var_equal: bool,
    #[arg(long, default_value_t = 0.95)]
    pub conf_level: f64,
    #[arg(long)]
    pub average_duplicates: bool,
}

/// `dyad stats percent-loss --csv FILE --subject COL --factor COL --reference LEVEL --test LEVEL --value COL`
#[derive(Debug, Clone, clap::Args)]
pub struct PercentLossArgs {
    #[arg(long)]
    pub csv: PathBuf,
    #[arg(long)]
    pub subject: String,
    /// The factor holding the arm, e.g. `arm`.
    #[arg(long)]
    pub factor: String,
    /// Reference level (the nonparetic arm).
    #[arg(long)]
    pub reference: String,
    /// Tested level (the paretic arm).
    #[arg(long)]
    pub test: String,
    #[arg(long)]
    pub value: String,
    /// Bootstrap resamples; 0 = 2000.
    #[arg(long, default_value_t = 0)]
    pub resamples: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, default_value_t = 0.95)]
    pub conf_level: f64,
    #[arg(long)]
    pub average_duplicates: bool,
}

fn read_csv(path: &Path) -> anyhow::Result<Csv> {
    let len = std::fs::metadata(path)
        .with_context(|| format!("reading {}", path.display()))?
        .len();
    if len > MAX_CSV_BYTES {
        anyhow::bail!("{}: {len} bytes; at most {MAX_CSV_BYTES}", path.display());
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse_csv(&text).with_context(|| format!("parsing {}", path.display()))
}

fn dups(average: bool) -> Duplicates {
    if average {
        Duplicates::Mean
    } else {
        Duplicates::Refuse
    }
}

/// The ANOVA as JSON: `effects`, `mauchly`, `sphericity` (contract key names).
pub fn anova_json(a: &RmAnova) -> Value {
    json!({
        "subjects": a.subjects,
        "effects": a.effects.iter().map(|e| json!({
            "effect": e.effect, "dfn": e.dfn, "dfd": e.dfd, "f": e.f, "p": e.p, "ges": e.ges,
            "ssn": e.ssn, "ssd": e.ssd,
        })).collect::<Vec<_>>(),
        "mauchly": a.mauchly.iter().map(|m| json!({"effect": m.effect, "w": m.w, "p": m.p})).collect::<Vec<_>>(),
        "sphericity": a.sphericity.iter().map(|s| json!({
            "effect": s.effect, "gg_epsilon": s.gg_epsilon, "p_gg": s.p_gg,
            "hf_epsilon": s.hf_epsilon, "p_hf": s.p_hf,
        })).collect::<Vec<_>>(),
    })
}

fn ci_json(c: &BootstrapCi) -> Value {
    json!({
        "estimate": c.estimate, "lower": c.lower, "upper": c.upper, "conf_level": c.conf_level,
        "resamples": c.resamples, "used": c.used, "seed": c.seed, "method": "percentile (quantile type 7)",
    })
}

/// Runs one `dyad stats` command and returns what it prints.
pub fn run(cmd: &StatsCommand) -> anyhow::Result<Value> {
    match cmd {
        StatsCommand::Anova(a) => {
            let csv = read_csv(&a.csv)?;
            let table = csv.long_table(&a.subject, &a.within, &a.value)?;
            let design = WithinDesign::from_table(&table, dups(a.average_duplicates))?;
            Ok(anova_json(&rm_anova(&design)?))
        }
        StatsCommand::PairwiseT(a) => {
            let csv = read_csv(&a.csv)?;
            let table = csv.long_table(&a.subject, std::slice::from_ref(&a.factor), &a.value)?;
            let adjust = Adjust::parse(&a.adjust)?;
            let r = pairwise_t(
                &table,
                &a.factor,
                a.paired,
                a.pool_sd,
                adjust,
                dups(a.average_duplicates),
            )?;
            Ok(json!({
                "method": r.method,
                "adjust": r.adjust.as_str(),
                "levels": r.levels,
                "comparisons": r.comparisons.iter().map(|c| json!({
                    "a": c.a, "b": c.b, "p": c.p, "p_unadjusted": c.p_unadjusted,
                })).collect::<Vec<_>>(),
            }))
        }
        StatsCommand::Correlate(a) => {
            let csv = read_csv(&a.csv)?;
            let x = csv.numeric_column(&a.x)?;
            let y = csv.numeric_column(&a.y)?;
            let p = pearson(&x, &y, a.conf_level)?;
            let s = spearman(&x, &y)?;
            let mut out = json!({
                "n": p.n,
                "pearson": {
                    "r": p.r, "p": p.p, "t": p.t, "df": p.df,
                    "conf_int": p.conf_int.map(|(l, u)| vec![l, u]), "conf_level": p.conf_level,
                },
                "spearman": { "rho": s.rho, "p": s.p, "s": s.s, "method": s.method.as_str() },
            });
            if a.bootstrap > 0 {
                let bp = correlation_ci(
                    &x,
                    &y,
                    CorrelationKind::Pearson,
                    a.bootstrap,
                    a.seed,
                    a.conf_level,
                )?;
                let bs = correlation_ci(
                    &x,
                    &y,
                    CorrelationKind::Spearman,
                    a.bootstrap,
                    a.seed,
                    a.conf_level,
                )?;
                out["bootstrap"] = json!({ "pearson": ci_json(&bp), "spearman": ci_json(&bs) });
            }
            Ok(out)
        }
        StatsCommand::TTest(a) => {
            let csv = read_csv(&a.csv)?;
            let table = csv.long_table(&a.subject, std::slice::from_ref(&a.factor), &a.value)?;
            let kind = match (a.paired, a.var_equal) {
                (true, true) => anyhow::bail!("--var-equal applies to unpaired tests only"),
                (true, false) => TTestKind::Paired,
                (false, true) => TTestKind::Pooled,
                (false, false) => TTestKind::Welch,
            };
            let (lx, ly, r) = super::t_test_table(
                &table,
                &a.factor,
                &a.levels,
                kind,
                a.conf_level,
                dups(a.average_duplicates),
            )?;
            Ok(json!({
                "method": r.kind.as_str(), "x": lx, "y": ly, "t": r.t, "df": r.df, "p": r.p,
                "conf_int": [r.conf_int.0, r.conf_int.1], "conf_level": r.conf_level,
                "mean_difference": r.mean_difference, "mean_x": r.mean_x, "mean_y": r.mean_y,
                "stderr": r.stderr, "n_x": r.n_x, "n_y": r.n_y,
            }))
        }
        StatsCommand::PercentLoss(a) => {
            let csv = read_csv(&a.csv)?;
            let table = csv.long_table(&a.subject, std::slice::from_ref(&a.factor), &a.value)?;
            let (subjects, reference, test) = super::paired_by_subject(
                &table,
                &a.factor,
                &a.reference,
                &a.test,
                dups(a.average_duplicates),
            )?;
            let ci = percent_loss_ci(&reference, &test, a.resamples, a.seed, a.conf_level)?;
            Ok(json!({ "subjects": subjects.len(), "percent_loss": ci_json(&ci) }))
        }
        StatsCommand::Lmm(a) => {
            let csv = read_csv(&a.csv)?;
            let opts = LmmOptions {
                reml: !a.ml,
                contrasts: Contrasts::parse(&a.contrasts)?,
            };
            Ok(lmm_json(&fit_csv(&csv, &a.formula, opts)?))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn file(text: &str) -> tempfile::NamedTempFile {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(text.as_bytes()).unwrap();
        f
    }

    #[derive(clap::Parser)]
    struct Cli {
        #[command(subcommand)]
        cmd: StatsCommand,
    }

    fn parse(args: &[&str]) -> StatsCommand {
        use clap::Parser;
        Cli::try_parse_from(std::iter::once("stats").chain(args.iter().copied()))
            .unwrap()
            .cmd
    }

    /// `stats anova` on a CSV with columns subject and value, within `within`.
    fn anova(csv: &str, within: &str) -> StatsCommand {
        parse(&[
            "anova",
            "--csv",
            csv,
            "--subject",
            "subject",
            "--within",
            within,
            "--value",
            "value",
        ])
    }

    /// `stats correlate` of columns x and y of a CSV.
    fn correlate(csv: &str) -> StatsCommand {
        parse(&["correlate", "--csv", csv, "--x", "x", "--y", "y"])
    }

    const ONEWAY: &str = "subject,res,value\n\
        s1,0.5,1.0\ns1,1,2.0\ns1,1.5,4.0\n\
        s2,0.5,2.0\ns2,1,2.5\ns2,1.5,5.0\n\
        s3,0.5,0.5\ns3,1,2.0\ns3,1.5,3.0\n\
        s4,0.5,1.5\ns4,1,3.5\ns4,1.5,3.0\n";

    #[test]
    fn anova_prints_contract_keys() {
        let f = file(ONEWAY);
        let path = f.path().to_str().unwrap();
        let cmd = anova(path, "res");
        let v = run(&cmd).unwrap();
        let e = &v["effects"][0];
        for k in ["effect", "dfn", "dfd", "f", "p", "ges"] {
            assert!(!e[k].is_null(), "{k} in {v}");
        }
        assert_eq!(e["effect"], "res");
        for k in ["effect", "w", "p"] {
            assert!(!v["mauchly"][0][k].is_null(), "{k}");
        }
        for k in ["effect", "gg_epsilon", "p_gg", "hf_epsilon", "p_hf"] {
            assert!(!v["sphericity"][0][k].is_null(), "{k}");
        }
    }

    #[test]
    fn pairwise_and_correlate_print_contract_keys() {
        let f = file(ONEWAY);
        let path = f.path().to_str().unwrap();
        let cmd = parse(&[
            "pairwise-t",
            "--csv",
            path,
            "--subject",
            "subject",
            "--factor",
            "res",
            "--value",
            "value",
            "--paired",
            "--adjust",
            "bonferroni",
        ]);
        let v = run(&cmd).unwrap();
        let c = v["comparisons"].as_array().unwrap();
        assert_eq!(c.len(), 3);
        assert_eq!(
            (c[0]["a"].as_str(), c[0]["b"].as_str()),
            (Some("0.5"), Some("1"))
        );
        assert!(c[0]["p"].as_f64().unwrap() <= 1.0);

        let g = file("x,y\n1,2\n2,1\n3,4\n4,3.5\n5,6\n");
        let cmd = correlate(g.path().to_str().unwrap());
        let v = run(&cmd).unwrap();
        assert!(v["pearson"]["r"].as_f64().unwrap() > 0.8);
        assert!(v["pearson"]["p"].as_f64().is_some());
        assert!((v["spearman"]["rho"].as_f64().unwrap() - 0.8).abs() < 1e-12);
        assert!(v["spearman"]["p"].as_f64().is_some());
    }

    #[test]
    fn bad_input_names_the_problem() {
        let f = file(ONEWAY);
        let path = f.path().to_str().unwrap();
        let cmd = anova(path, "arm");
        let e = run(&cmd).unwrap_err();
        assert!(
            format!("{e:#}").contains("\"arm\": unknown column"),
            "{e:#}"
        );
        let g = file(&ONEWAY.replace("s4,1.5,3.0\n", ""));
        let cmd = anova(g.path().to_str().unwrap(), "res");
        let e = run(&cmd).unwrap_err();
        assert!(
            format!("{e:#}").contains("subject \"s4\" has no value at res=1.5"),
            "{e:#}"
        );
        let cmd = correlate("/nonexistent/x.csv");
        assert!(format!("{:#}", run(&cmd).unwrap_err()).contains("/nonexistent/x.csv"));
    }

    #[test]
    fn t_test_and_percent_loss() {
        let f = file(
            "subject,arm,e\na,np,10\na,p,7\nb,np,12\nb,p,9\nc,np,9.5\nc,p,8\nd,np,11\nd,p,6.5\n",
        );
        let path = f.path().to_str().unwrap();
        let cmd = parse(&[
            "t-test",
            "--csv",
            path,
            "--subject",
            "subject",
            "--factor",
            "arm",
            "--value",
            "e",
            "--paired",
        ]);
        let v = run(&cmd).unwrap();
        assert_eq!(v["method"], "paired");
        assert_eq!(v["df"], 3.0);
        let cmd = parse(&[
            "percent-loss",
            "--csv",
            path,
            "--subject",
            "subject",
            "--factor",
            "arm",
            "--reference",
            "np",
            "--test",
            "p",
            "--value",
            "e",
            "--resamples",
            "200",
            "--seed",
            "9",
        ]);
        let v = run(&cmd).unwrap();
        let pl = &v["percent_loss"];
        assert!(pl["lower"].as_f64().unwrap() <= pl["estimate"].as_f64().unwrap());
        assert_eq!(run(&cmd).unwrap(), v, "same seed, same interval");
    }
}
