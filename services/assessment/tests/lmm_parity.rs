//! Parity of the linear mixed models with lme4 and car. The fixtures are written by
//! `scripts/reference/lmm_r.R` (R 4.2.2, lme4 1.1-31, car 3.1-1) on data it makes, so CI
//! needs no R.
//!
//! Where R's fit is not singular: the REML criterion (ML deviance for the ML case) and every
//! Type II Wald chi-square agree to 1e-4 relative (the issue's bar), and so do the fixed
//! effects (relative to their standard error for the estimates), their standard errors and
//! the random-effect standard deviations. Where R's fit is singular, Dyad's criterion is no
//! worse than R's by more than 1e-6, and Dyad reports the fit singular too. Set
//! LMM_PARITY_VERBOSE=1 to print the worst relative errors of each case.

use std::path::PathBuf;

use dyad_assessment::stats::cli::{self, StatsCommand};
use dyad_assessment::stats::lmm::{Contrasts, LmmFit, LmmOptions, fit_csv, fit_table};
use dyad_assessment::stats::table::{LongTable, Row, parse_csv};
use serde_json::Value;

#[path = "support/lmm_fixture.rs"]
mod lmm_fixture;
use lmm_fixture::csv_text;

const REL: f64 = 1e-4;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn load() -> Value {
    let text = std::fs::read_to_string(lmm_fixture::path()).expect("fixture lmm_r.json");
    serde_json::from_str(&text).expect("fixture is JSON")
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn fit_case(case: &Value) -> LmmFit {
    let csv = parse_csv(&csv_text(case)).expect("csv");
    let opts = LmmOptions {
        reml: case["reml"].as_bool().expect("reml"),
        contrasts: Contrasts::parse(case["contrasts"].as_str().expect("contrasts")).unwrap(),
    };
    fit_csv(&csv, case["formula"].as_str().expect("formula"), opts)
        .unwrap_or_else(|e| panic!("{}: {e}", case["name"]))
}

fn rel(ours: f64, r: f64) -> f64 {
    ((ours - r) / r).abs()
}

struct Worst {
    name: String,
    items: Vec<(&'static str, f64)>,
}

impl Worst {
    #[track_caller]
    fn check(&mut self, what: &'static str, detail: &str, err: f64, tol: f64) {
        assert!(
            err <= tol,
            "{}: {what} {detail}: relative error {err:e} > {tol:e}",
            self.name
        );
        match self.items.iter_mut().find(|(w, _)| *w == what) {
            Some((_, e)) => *e = e.max(err),
            None => self.items.push((what, err)),
        }
    }
}

impl Drop for Worst {
    fn drop(&mut self) {
        if std::env::var_os("LMM_PARITY_VERBOSE").is_some() {
            eprintln!("{}: {:?}", self.name, self.items);
        }
    }
}

fn compare(case: &Value, fit: &LmmFit) {
    let name = case["name"].as_str().unwrap_or("?").to_string();
    let r = &case["r"];
    let mut w = Worst {
        name: name.clone(),
        items: Vec::new(),
    };
    assert_eq!(fit.nobs as u64, r["nobs"].as_u64().unwrap(), "{name}: nobs");
    let r_crit = num(&r["criterion"]);
    let r_singular = r["singular"].as_bool().unwrap();
    assert_eq!(
        fit.singular, r_singular,
        "{name}: singular flag (theta {:?})",
        fit.theta
    );
    assert!(fit.converged, "{name}: optimizer did not converge");
    if r_singular {
        assert!(
            fit.criterion <= r_crit + 1e-6,
            "{name}: criterion {} worse than R's {r_crit}",
            fit.criterion
        );
        w.check(
            "criterion (singular, ours - R)",
            "",
            (fit.criterion - r_crit).max(0.0),
            1e-6,
        );
        return;
    }
    w.check("criterion", "", rel(fit.criterion, r_crit), REL);
    let rw = r["wald"].as_array().unwrap();
    assert_eq!(fit.wald.len(), rw.len(), "{name}: Wald rows");
    for (ours, theirs) in fit.wald.iter().zip(rw) {
        assert_eq!(
            ours.term,
            theirs["term"].as_str().unwrap(),
            "{name}: term order"
        );
        assert_eq!(
            ours.df as f64,
            num(&theirs["df"]),
            "{name}: df of {}",
            ours.term
        );
        w.check(
            "wald chisq",
            &ours.term,
            rel(ours.chisq, num(&theirs["chisq"])),
            REL,
        );
        // p follows chisq; its relative error scales with chisq / 2 (d log p / d chisq).
        let scale = 1.0 + ours.chisq / 2.0;
        w.check(
            "wald p (relative error / (1 + chisq/2))",
            &ours.term,
            rel(ours.p, num(&theirs["p"])) / scale,
            REL,
        );
    }
    let rf = r["fixed"].as_array().unwrap();
    assert_eq!(fit.fixed.len(), rf.len(), "{name}: fixed effects");
    for (ours, theirs) in fit.fixed.iter().zip(rf) {
        assert_eq!(
            ours.term,
            theirs["term"].as_str().unwrap(),
            "{name}: coefficient names"
        );
        let se = num(&theirs["std_error"]);
        w.check(
            "estimate (in SEs)",
            &ours.term,
            ((ours.estimate - num(&theirs["estimate"])) / se).abs(),
            REL,
        );
        w.check("std error", &ours.term, rel(ours.std_error, se), REL);
    }
    w.check("sigma", "", rel(fit.sigma, num(&r["sigma"])), REL);
    for theirs in r["random"].as_array().unwrap() {
        let g = theirs["group"].as_str().unwrap();
        let ours = fit
            .random
            .iter()
            .find(|x| x.group == g)
            .unwrap_or_else(|| panic!("{name}: no random term for {g}"));
        let terms: Vec<&str> = theirs["terms"]
            .as_array()
            .map(|a| a.iter().filter_map(Value::as_str).collect())
            .unwrap_or_else(|| vec![theirs["terms"].as_str().unwrap()]);
        assert_eq!(ours.terms, terms, "{name}: random-effect names of {g}");
        let sds: Vec<f64> = match &theirs["sd"] {
            Value::Array(a) => a.iter().map(num).collect(),
            v => vec![num(v)],
        };
        for (o, t) in ours.sd.iter().zip(&sds) {
            w.check("random sd", g, rel(*o, *t), 1e-3);
        }
    }
}

#[test]
fn every_case_matches_lme4_and_car() {
    let fx = load();
    let cases = fx["cases"].as_array().unwrap();
    let names: Vec<&str> = cases.iter().filter_map(|c| c["name"].as_str()).collect();
    for required in ["intercepts", "slopes_2x2", "arm_by_resonance", "singular"] {
        assert!(names.contains(&required), "fixture lacks {required}");
    }
    for case in cases {
        let fit = fit_case(case);
        compare(case, &fit);
    }
}

#[test]
fn the_default_lme4_fit_stops_short_of_the_optimum_we_reach() {
    // lme4's default tolerances stop within ~1e-6 of the optimum; ours is never worse.
    for case in load()["cases"].as_array().unwrap() {
        let fit = fit_case(case);
        let default = num(&case["default_fit"]["criterion"]);
        assert!(
            fit.criterion <= default + 1e-7,
            "{}: {} vs default lmer {default}",
            case["name"],
            fit.criterion
        );
    }
}

#[test]
fn a_long_table_fits_like_the_csv() {
    let fx = load();
    let case = fx["cases"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "slopes_2x2")
        .unwrap();
    let cols = &case["columns"];
    let n = cols["E"].as_array().unwrap().len();
    let rows = (0..n)
        .map(|i| Row {
            subject: cols["Subject"][i].as_str().unwrap().into(),
            levels: vec![
                cols["Arm"][i].as_str().unwrap().into(),
                cols["Loading"][i].as_str().unwrap().into(),
            ],
            value: num(&cols["E"][i]),
        })
        .collect();
    let t = LongTable::new(vec!["arm".into(), "loading".into()], rows).unwrap();
    let fit = fit_table(
        &t,
        "energy_at_resonance ~ arm*loading + (1 + arm*loading | subject)",
        LmmOptions::default(),
    )
    .unwrap();
    let r = num(&case["r"]["criterion"]);
    assert!(rel(fit.criterion, r) < REL, "{} vs {r}", fit.criterion);
    assert_eq!(fit.wald[2].term, "arm:loading");
    assert!(rel(fit.wald[2].chisq, num(&case["r"]["wald"][2]["chisq"])) < REL);
}

#[test]
fn cli_prints_the_contract_keys() {
    use clap::Parser;
    #[derive(clap::Parser)]
    struct Cli {
        #[command(subcommand)]
        cmd: StatsCommand,
    }
    let path = fixtures().join("lmm_slopes_2x2.csv");
    let cmd = Cli::try_parse_from([
        "stats",
        "lmm",
        "--csv",
        path.to_str().unwrap(),
        "--formula",
        "E ~ Arm*Loading + (1+Arm*Loading|Subject)",
    ])
    .unwrap()
    .cmd;
    let v = cli::run(&cmd).unwrap();
    let fx = load();
    let case = &fx["cases"][1];
    assert_eq!(case["name"], "slopes_2x2");
    assert!(
        rel(num(&v["reml"]), num(&case["r"]["criterion"])) < REL,
        "{v}"
    );
    assert_eq!(v["singular"], false);
    let w = v["wald_type2"].as_array().unwrap();
    let terms: Vec<&str> = w.iter().map(|t| t["term"].as_str().unwrap()).collect();
    assert_eq!(terms, ["Arm", "Loading", "Arm:Loading"]);
    for (ours, theirs) in w.iter().zip(case["r"]["wald"].as_array().unwrap()) {
        assert!(rel(num(&ours["chisq"]), num(&theirs["chisq"])) < REL);
        assert_eq!(ours["df"], 1);
        assert!(num(&ours["p"]) > 0.0);
    }
    let fe = &v["fixed_effects"][1];
    assert_eq!(fe["term"], "Arm1");
    assert!(num(&fe["std_error"]) > 0.0);
    assert_eq!(v["random_effects"][0]["group"], "Subject");
    assert_eq!(v["random_effects"][0]["terms"][3], "Arm1:Loading1");

    // --ml and treatment contrasts.
    let cmd = Cli::try_parse_from([
        "stats",
        "lmm",
        "--csv",
        path.to_str().unwrap(),
        "--formula",
        "E ~ Arm*Loading + (1+Arm*Loading|Subject)",
        "--contrasts",
        "treatment",
        "--ml",
    ])
    .unwrap()
    .cmd;
    let v = cli::run(&cmd).unwrap();
    assert_eq!(v["method"], "ML");
    assert!(v["reml"].is_null() && num(&v["deviance"]).is_finite());
    assert_eq!(v["fixed_effects"][1]["term"], "Armparetic");
}
