//! Mixed-model fit time, Dyad against R's `lmer`, side by side in one run.
//!
//! `cargo bench -p dyad-assessment --bench lmm` (release profile) fits every case of the
//! parity fixtures (`tests/fixtures/lmm_r.json`: the lab's designs, 83 to 373 trials)
//! `LMM_BENCH_RUNS` times (default 20) after one warm-up fit, on one thread, then runs
//! `Rscript scripts/reference/lmm_r.R --bench RUNS FIXTURE` in the same run, which fits
//! the same data the same number of times with lmer (one BLAS thread), both with lmer's
//! default control and with the tight control the fixtures use. Each side reports its best
//! and median time of one fit; Dyad's time starts from the parsed CSV (building the model
//! matrices included), R's from the data frame (lmer's model frame included). Prints a
//! Markdown table with the load average before and after. `LMM_BENCH_SKIP_R=1` skips R.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use dyad_assessment::stats::lmm::{Contrasts, LmmOptions, fit_csv};
use dyad_assessment::stats::table::parse_csv;
use serde_json::Value;

#[path = "../tests/support/lmm_fixture.rs"]
mod lmm_fixture;
use lmm_fixture::csv_text;

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

fn best_median(mut t: Vec<f64>) -> (f64, f64) {
    t.sort_by(f64::total_cmp);
    (t[0], t[t.len() / 2])
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let fixture = lmm_fixture::path();
    let runs: usize = std::env::var("LMM_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let fx: Value =
        serde_json::from_str(&std::fs::read_to_string(&fixture).expect("fixture")).expect("json");
    let load_before = loadavg();
    let started = Instant::now();
    struct Row {
        name: String,
        formula: String,
        nobs: usize,
        theta: usize,
        evaluations: usize,
        best: f64,
        median: f64,
        crit_diff: f64,
    }
    let mut rows = Vec::new();
    for case in fx["cases"].as_array().expect("cases") {
        let csv = parse_csv(&csv_text(case)).expect("csv");
        let formula = case["formula"].as_str().expect("formula");
        let opts = LmmOptions {
            reml: case["reml"].as_bool().expect("reml"),
            contrasts: Contrasts::parse(case["contrasts"].as_str().expect("contrasts"))
                .expect("contrasts"),
        };
        let warm = fit_csv(&csv, formula, opts).expect("fit");
        let times: Vec<f64> = (0..runs)
            .map(|_| {
                let t0 = Instant::now();
                let f = fit_csv(&csv, formula, opts).expect("fit");
                let dt = t0.elapsed().as_secs_f64();
                std::hint::black_box(f);
                dt
            })
            .collect();
        let (best, median) = best_median(times);
        rows.push(Row {
            name: case["name"].as_str().unwrap_or("?").into(),
            formula: formula.into(),
            nobs: warm.nobs,
            theta: warm.theta.len(),
            evaluations: warm.evaluations,
            best,
            median,
            crit_diff: warm.criterion - case["r"]["criterion"].as_f64().unwrap_or(f64::NAN),
        });
    }
    let dyad_secs = started.elapsed().as_secs_f64();
    let r: Option<Value> = if std::env::var_os("LMM_BENCH_SKIP_R").is_some() {
        None
    } else {
        let out = Command::new("Rscript")
            .arg(root.join("../../scripts/reference/lmm_r.R"))
            .arg("--bench")
            .arg(runs.to_string())
            .arg(&fixture)
            .env("OPENBLAS_NUM_THREADS", "1")
            .env("OMP_NUM_THREADS", "1")
            .output();
        match out {
            Ok(o) if o.status.success() => serde_json::from_slice(&o.stdout).ok(),
            Ok(o) => {
                eprintln!("Rscript failed: {}", String::from_utf8_lossy(&o.stderr));
                None
            }
            Err(e) => {
                eprintln!("Rscript not run: {e}");
                None
            }
        }
    };
    let total = started.elapsed().as_secs_f64();
    println!(
        "runs per side and case: {runs}; load average before {load_before}, after {}; \
         Dyad {dyad_secs:.1} s, all {total:.1} s",
        loadavg()
    );
    if let Some(r) = &r {
        println!(
            "R: {}, lme4 {}",
            r["r"].as_str().unwrap_or("?"),
            r["lme4"].as_str().unwrap_or("?")
        );
    }
    println!();
    println!(
        "| case | formula | trials | theta | Dyad evaluations | Dyad best / median (ms) | lmer default best / median (ms) | lmer tight best / median (ms) | lmer default / Dyad (best) | Dyad criterion - R's |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for row in &rows {
        let rc = r.as_ref().map(|r| &r["cases"][&row.name]);
        let get = |which: &str, k: &str| {
            rc.and_then(|c| c[which][k].as_f64())
                .map_or(f64::NAN, |v| v * 1e3)
        };
        let (db, dm, tb, tm) = (
            get("default", "best"),
            get("default", "median"),
            get("tight", "best"),
            get("tight", "median"),
        );
        println!(
            "| {} | `{}` | {} | {} | {} | {:.2} / {:.2} | {db:.0} / {dm:.0} | {tb:.0} / {tm:.0} | {:.0}x | {:.1e} |",
            row.name,
            row.formula,
            row.nobs,
            row.theta,
            row.evaluations,
            row.best * 1e3,
            row.median * 1e3,
            db / (row.best * 1e3),
            row.crit_diff,
        );
    }
}
