//! Parity of the study statistics with R. The fixtures are written by
//! `scripts/reference/stats_r.R` (R 4.2.2, car 3.1-1, rstatix 0.7.2) with every double at 17
//! significant digits, so CI needs no R.
//!
//! Tolerance: 1e-9 relative on every reported quantity (F, p, ges, W, epsilons, t, df, CIs,
//! r, rho, adjusted p), against R's full-precision values; our special functions are accurate
//! to ~1e-13, so this leaves room for summation order only. A value R gives as exactly 0 must
//! be 0 (or below 1e-300). On top, every ANOVA quantity must round to what rstatix prints
//! (3 decimals, or 3 significant digits below 0.001) - "agreement to R's printed digits".

use std::path::PathBuf;

use dyad_assessment::stats::anova::rm_anova;
use dyad_assessment::stats::cli::{self, StatsCommand};
use dyad_assessment::stats::correlation::{SpearmanMethod, pearson, spearman};
use dyad_assessment::stats::pairwise::{Adjust, pairwise_t};
use dyad_assessment::stats::special;
use dyad_assessment::stats::table::{Duplicates, LongTable, Row, WithinDesign};
use dyad_assessment::stats::ttest::{TTestKind, t_test};
use serde_json::Value;

const REL: f64 = 1e-9;

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn load() -> Value {
    let text =
        std::fs::read_to_string(fixtures().join("stats_r.json")).expect("fixture stats_r.json");
    serde_json::from_str(&text).expect("fixture is JSON")
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn nums(v: &Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(num).collect()
}

/// Relative agreement; records the worst relative error seen.
#[track_caller]
fn check(what: &str, ours: f64, r: f64, worst: &mut f64) {
    let err = if r == 0.0 {
        ours.abs()
    } else {
        ((ours - r) / r).abs()
    };
    let ok = if r == 0.0 {
        ours.abs() < 1e-300
    } else {
        err <= REL
    };
    assert!(ok, "{what}: ours {ours:e}, R {r:e}, relative error {err:e}");
    if r != 0.0 {
        if err > 1e-13 && std::env::var_os("STATS_PARITY_VERBOSE").is_some() {
            eprintln!("{what}: relative error {err:e}");
        }
        *worst = worst.max(err);
    }
}

/// `check` for each (what, ours, R's) of one case, labelled with the case's name.
#[track_caller]
fn check_each(name: &str, rows: &[(&str, f64, f64)], worst: &mut f64) {
    for &(what, ours, r) in rows {
        check(&format!("{name} {what}"), ours, r, worst);
    }
}

/// rstatix's `round_value(x, 3)`: round to 3 decimals, or 3 significant digits below 0.001.
fn rstatix_round(x: f64) -> f64 {
    if x.abs() > 1e-3 {
        (x * 1e3).round() / 1e3
    } else if x == 0.0 {
        0.0
    } else {
        let mag = 10f64.powi(x.abs().log10().floor() as i32 - 2);
        (x / mag).round() * mag
    }
}

#[track_caller]
fn check_printed(what: &str, ours: f64, printed: f64) {
    let r = rstatix_round(ours);
    assert!(
        (r - printed).abs() <= 1e-12 * printed.abs().max(1e-300),
        "{what}: ours {ours} rounds to {r}, rstatix prints {printed}"
    );
}

/// Checks every case of one fixture table: `computed` gives, per case, what we computed as
/// (label, our value, the key of R's value in that case).
fn check_cases(
    section: &Value,
    name: &str,
    worst: &mut f64,
    computed: impl Fn(&Value) -> Vec<(String, f64, &'static str)>,
) {
    for c in cases(section, name) {
        for (what, ours, key) in computed(c) {
            check(&what, ours, num(&c[key]), worst);
        }
    }
}

#[test]
fn distribution_functions_match_r() {
    let f = load();
    let d = &f["distributions"];
    let mut worst = 0.0f64;
    check_cases(&d["pt"], "pt", &mut worst, |c| {
        let (x, df) = (num(&c["x"]), num(&c["df"]));
        let (lo, up) = special::pt(x, df);
        vec![
            (format!("pt({x}, {df})"), lo, "lower"),
            (format!("pt({x}, {df}, upper)"), up, "upper"),
        ]
    });
    check_cases(&d["pf"], "pf", &mut worst, |c| {
        let (x, a, b) = (num(&c["x"]), num(&c["df1"]), num(&c["df2"]));
        let up = special::pf_upper(x, a, b);
        vec![(format!("pf({x}, {a}, {b}, upper)"), up, "upper")]
    });
    check_cases(&d["pchisq"], "pchisq", &mut worst, |c| {
        let (x, k) = (num(&c["x"]), num(&c["df"]));
        let up = special::pchisq_upper(x, k);
        vec![(format!("pchisq({x}, {k}, upper)"), up, "upper")]
    });
    check_cases(&d["pnorm"], "pnorm", &mut worst, |c| {
        let x = num(&c["x"]);
        vec![(format!("pnorm({x})"), special::pnorm(x).0, "lower")]
    });
    check_cases(&d["qt"], "qt", &mut worst, |c| {
        let (p, df) = (num(&c["p"]), num(&c["df"]));
        vec![(format!("qt({p}, {df})"), special::qt(p, df), "q")]
    });
    check_cases(&d["qnorm"], "qnorm", &mut worst, |c| {
        let p = num(&c["p"]);
        vec![(format!("qnorm({p})"), special::qnorm(p), "q")]
    });
    eprintln!("distribution functions: worst relative error {worst:e}");
}

#[test]
fn correlations_match_cor_test() {
    let f = load();
    let mut worst = 0.0f64;
    for c in cases(&f["correlations"], "correlations") {
        let name = c["name"].as_str().unwrap();
        let (x, y) = (nums(&c["x"]), nums(&c["y"]));
        let p = pearson(&x, &y, 0.95).unwrap();
        let rp = &c["pearson"];
        let pearson_rows = [
            ("r", p.r, num(&rp["r"])),
            ("t", p.t, num(&rp["t"])),
            ("pearson p", p.p, num(&rp["p"])),
        ];
        check_each(name, &pearson_rows, &mut worst);
        match (p.conf_int, rp["conf_int"][0].as_f64()) {
            (Some((lo, hi)), Some(_)) => {
                let ci = nums(&rp["conf_int"]);
                check(&format!("{name} ci low"), lo, ci[0], &mut worst);
                check(&format!("{name} ci high"), hi, ci[1], &mut worst);
            }
            (None, None) => {}
            other => panic!("{name}: conf_int presence differs: {other:?}"),
        }
        let s = spearman(&x, &y).unwrap();
        let rs = &c["spearman"];
        let spearman_rows = [
            ("rho", s.rho, num(&rs["rho"])),
            ("S", s.s, num(&rs["s"])),
            ("spearman p", s.p, num(&rs["p"])),
        ];
        check_each(name, &spearman_rows, &mut worst);
        assert_eq!(s.ties, rs["ties"].as_bool().unwrap(), "{name} ties");
        assert_eq!(
            s.method != SpearmanMethod::TApproximation,
            rs["exact"].as_bool().unwrap(),
            "{name} method"
        );
    }
    eprintln!("correlations: worst relative error {worst:e}");
}

#[test]
fn t_tests_match_t_test() {
    let f = load();
    let mut worst = 0.0f64;
    for c in cases(&f["t_tests"], "t_tests") {
        let name = c["name"].as_str().unwrap();
        let kind = match (
            c["paired"].as_bool().unwrap(),
            c["var_equal"].as_bool().unwrap(),
        ) {
            (true, _) => TTestKind::Paired,
            (false, true) => TTestKind::Pooled,
            (false, false) => TTestKind::Welch,
        };
        let r = t_test(kind, &nums(&c["x"]), &nums(&c["y"]), 0.95).unwrap();
        let ci = nums(&c["conf_int"]);
        let rows = [
            ("t", r.t, num(&c["t"])),
            ("df", r.df, num(&c["df"])),
            ("p", r.p, num(&c["p"])),
            ("ci low", r.conf_int.0, ci[0]),
            ("ci high", r.conf_int.1, ci[1]),
            ("stderr", r.stderr, num(&c["stderr"])),
        ];
        check_each(name, &rows, &mut worst);
        let est = nums(&c["estimate"]);
        if kind == TTestKind::Paired {
            check(
                &format!("{name} mean difference"),
                r.mean_difference,
                est[0],
                &mut worst,
            );
        } else {
            check(&format!("{name} mean x"), r.mean_x, est[0], &mut worst);
            check(&format!("{name} mean y"), r.mean_y, est[1], &mut worst);
        }
    }
    eprintln!("t-tests: worst relative error {worst:e}");
}

fn design_table(c: &Value) -> LongTable {
    let within: Vec<String> = c["within"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    let rows = c["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| Row {
            subject: r["subject"].as_str().unwrap().to_string(),
            levels: within
                .iter()
                .map(|w| r[w].as_str().unwrap().to_string())
                .collect(),
            value: num(&r["value"]),
        })
        .collect();
    LongTable::new(within, rows).unwrap()
}

/// The cases of a fixture section; an empty or missing section fails instead of checking
/// nothing.
fn cases<'a>(section: &'a Value, name: &str) -> &'a [Value] {
    let cases = section
        .as_array()
        .unwrap_or_else(|| panic!("fixture has no {name} section"));
    assert!(!cases.is_empty(), "fixture section {name} is empty");
    cases
}

/// Our rows beside R's, one to one: a result with fewer (or no) rows than R's must fail, not
/// pass by zipping nothing.
fn paired<'a, A, B>(
    what: &str,
    ours: &'a [A],
    theirs: &'a [B],
) -> std::iter::Zip<std::slice::Iter<'a, A>, std::slice::Iter<'a, B>> {
    assert_eq!(
        ours.len(),
        theirs.len(),
        "{what}: {} rows here, {} in R",
        ours.len(),
        theirs.len()
    );
    ours.iter().zip(theirs)
}

/// Checks `keys` of our JSON rows against R's rows, one to one.
fn check_rows(what: &str, ours: &[Value], theirs: &[&Value], keys: &[&str], worst: &mut f64) {
    for (i, (o, r)) in paired(what, ours, theirs).enumerate() {
        for k in keys {
            check(
                &format!("{what} row {i} {k}"),
                num(&o[*k]),
                num(&r[*k]),
                worst,
            );
        }
    }
}

#[test]
fn repeated_measures_anova_matches_rstatix() {
    let f = load();
    let mut worst = 0.0f64;
    for c in cases(&f["anova"], "anova") {
        let name = c["name"].as_str().unwrap();
        let d = WithinDesign::from_table(&design_table(c), Duplicates::Refuse).unwrap();
        let a = rm_anova(&d).unwrap();
        // R's table starts with the intercept row; ours has only the effects.
        let effects: Vec<&Value> = c["effects"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["effect"] != "(Intercept)")
            .collect();
        assert_eq!(a.effects.len(), effects.len(), "{name}: number of effects");
        for (ours, r) in a.effects.iter().zip(&effects) {
            let what = format!("{name} {}", ours.effect);
            assert_eq!(
                ours.effect,
                r["effect"].as_str().unwrap(),
                "{name}: effect order"
            );
            check(&format!("{what} DFn"), ours.dfn, num(&r["dfn"]), &mut worst);
            check(&format!("{what} DFd"), ours.dfd, num(&r["dfd"]), &mut worst);
            check(&format!("{what} SSn"), ours.ssn, num(&r["ssn"]), &mut worst);
            check(&format!("{what} SSd"), ours.ssd, num(&r["ssd"]), &mut worst);
            check(&format!("{what} F"), ours.f, num(&r["f"]), &mut worst);
            check(&format!("{what} p"), ours.p, num(&r["p"]), &mut worst);
            check(&format!("{what} ges"), ours.ges, num(&r["ges"]), &mut worst);
        }
        let rm = c["mauchly"].as_array().unwrap();
        assert_eq!(a.mauchly.len(), rm.len(), "{name}: mauchly rows");
        for (ours, r) in a.mauchly.iter().zip(rm) {
            assert_eq!(ours.effect, r["effect"].as_str().unwrap());
            check(
                &format!("{name} {} W", ours.effect),
                ours.w,
                num(&r["w"]),
                &mut worst,
            );
            check(
                &format!("{name} {} Mauchly p", ours.effect),
                ours.p,
                num(&r["p"]),
                &mut worst,
            );
        }
        let rs = c["sphericity"].as_array().unwrap();
        assert_eq!(a.sphericity.len(), rs.len(), "{name}: sphericity rows");
        for (ours, r) in a.sphericity.iter().zip(rs) {
            let what = format!("{name} {}", ours.effect);
            assert_eq!(ours.effect, r["effect"].as_str().unwrap());
            check(
                &format!("{what} GGe"),
                ours.gg_epsilon,
                num(&r["gg_epsilon"]),
                &mut worst,
            );
            check(
                &format!("{what} p[GG]"),
                ours.p_gg,
                num(&r["p_gg"]),
                &mut worst,
            );
            check(
                &format!("{what} HFe"),
                ours.hf_epsilon,
                num(&r["hf_epsilon"]),
                &mut worst,
            );
            check(
                &format!("{what} p[HF]"),
                ours.p_hf,
                num(&r["p_hf"]),
                &mut worst,
            );
        }
        // What rstatix prints.
        let pr = &c["printed"];
        for (ours, r) in paired(
            &format!("{name} printed effects"),
            &a.effects,
            pr["effects"].as_array().unwrap(),
        ) {
            let what = format!("{name} printed {}", ours.effect);
            check_printed(&format!("{what} F"), ours.f, num(&r["f"]));
            check_printed(&format!("{what} p"), ours.p, num(&r["p"]));
            check_printed(&format!("{what} ges"), ours.ges, num(&r["ges"]));
        }
        for (ours, r) in paired(
            &format!("{name} printed mauchly"),
            &a.mauchly,
            pr["mauchly"].as_array().unwrap(),
        ) {
            check_printed(
                &format!("{name} printed {} W", ours.effect),
                ours.w,
                num(&r["w"]),
            );
            check_printed(
                &format!("{name} printed {} p", ours.effect),
                ours.p,
                num(&r["p"]),
            );
        }
        for (ours, r) in paired(
            &format!("{name} printed sphericity"),
            &a.sphericity,
            pr["sphericity"].as_array().unwrap(),
        ) {
            let what = format!("{name} printed {}", ours.effect);
            check_printed(
                &format!("{what} GGe"),
                ours.gg_epsilon,
                num(&r["gg_epsilon"]),
            );
            check_printed(&format!("{what} p[GG]"), ours.p_gg, num(&r["p_gg"]));
            check_printed(
                &format!("{what} HFe"),
                ours.hf_epsilon,
                num(&r["hf_epsilon"]),
            );
            check_printed(&format!("{what} p[HF]"), ours.p_hf, num(&r["p_hf"]));
        }
    }
    eprintln!("anova: worst relative error {worst:e}");
}

#[test]
fn fixtures_cover_the_hard_cases() {
    // The R script picks seeds so that these cases exist; make sure they still do.
    let f = load();
    let sph: Vec<&Value> = f["anova"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|c| c["sphericity"].as_array().unwrap())
        .collect();
    assert!(
        sph.iter().any(|s| num(&s["hf_epsilon"]) > 1.0),
        "a case with HF epsilon > 1"
    );
    let m: Vec<&Value> = f["anova"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|c| c["mauchly"].as_array().unwrap())
        .collect();
    assert!(
        m.iter().any(|s| num(&s["p"]) < 0.01),
        "a case with sphericity violated"
    );
}

#[test]
fn pairwise_t_tests_match_pairwise_t_test() {
    let f = load();
    let mut worst = 0.0f64;
    for c in cases(&f["pairwise"], "pairwise") {
        let name = c["name"].as_str().unwrap();
        let factor = c["factor"].as_str().unwrap();
        let rows = c["rows"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| Row {
                subject: r["subject"].as_str().unwrap().to_string(),
                levels: vec![r["level"].as_str().unwrap().to_string()],
                value: num(&r["value"]),
            })
            .collect();
        let t = LongTable::new(vec![factor.to_string()], rows).unwrap();
        let adjust = Adjust::parse(c["adjust"].as_str().unwrap()).unwrap();
        let r = pairwise_t(
            &t,
            factor,
            c["paired"].as_bool().unwrap(),
            Some(c["pool_sd"].as_bool().unwrap()),
            adjust,
            Duplicates::Refuse,
        )
        .unwrap();
        let expected = c["comparisons"].as_array().unwrap();
        assert_eq!(r.comparisons.len(), expected.len(), "{name}");
        for (ours, e) in r.comparisons.iter().zip(expected) {
            assert_eq!(
                (ours.a.as_str(), ours.b.as_str()),
                (e["a"].as_str().unwrap(), e["b"].as_str().unwrap()),
                "{name}"
            );
            check(
                &format!("{name} {}-{}", ours.a, ours.b),
                ours.p,
                num(&e["p"]),
                &mut worst,
            );
        }
    }
    eprintln!("pairwise: worst relative error {worst:e}");
}

#[derive(clap::Parser)]
struct Cli {
    #[command(subcommand)]
    cmd: StatsCommand,
}

fn run_cli(args: &[&str]) -> Value {
    use clap::Parser;
    let cmd = Cli::try_parse_from(std::iter::once("stats").chain(args.iter().copied()))
        .unwrap()
        .cmd;
    cli::run(&cmd).unwrap()
}

#[test]
fn cli_matches_r_on_the_csv_fixtures() {
    let f = load();
    let mut worst = 0.0f64;
    let csv = fixtures().join("stats_r_anova_2x4.csv");
    let v = run_cli(&[
        "anova",
        "--csv",
        csv.to_str().unwrap(),
        "--subject",
        "subject",
        "--within",
        "arm,resonance",
        "--value",
        "value",
    ]);
    let c = f["anova"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "twoway_2x4")
        .unwrap();
    let effects: Vec<&Value> = c["effects"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["effect"] != "(Intercept)")
        .collect();
    for (ours, r) in paired("cli effects", v["effects"].as_array().unwrap(), &effects) {
        assert_eq!(ours["effect"], r["effect"]);
    }
    check_rows(
        "cli effects",
        v["effects"].as_array().unwrap(),
        &effects,
        &["dfn", "dfd", "f", "p", "ges"],
        &mut worst,
    );
    for (what, keys) in [
        ("mauchly", &["w", "p"][..]),
        (
            "sphericity",
            &["gg_epsilon", "p_gg", "hf_epsilon", "p_hf"][..],
        ),
    ] {
        let theirs: Vec<&Value> = c[what].as_array().unwrap().iter().collect();
        let label = format!("cli {what}");
        check_rows(
            &label,
            v[what].as_array().unwrap(),
            &theirs,
            keys,
            &mut worst,
        );
    }

    let csv = fixtures().join("stats_r_corr.csv");
    let v = run_cli(&[
        "correlate",
        "--csv",
        csv.to_str().unwrap(),
        "--x",
        "x",
        "--y",
        "y",
    ]);
    let c = f["correlations"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "n24_edgeworth")
        .unwrap();
    for (test, key) in [
        ("pearson", "r"),
        ("pearson", "p"),
        ("spearman", "rho"),
        ("spearman", "p"),
    ] {
        let (ours, r) = (num(&v[test][key]), num(&c[test][key]));
        check(&format!("cli {test} {key}"), ours, r, &mut worst);
    }
    eprintln!("cli: worst relative error {worst:e}");
}
