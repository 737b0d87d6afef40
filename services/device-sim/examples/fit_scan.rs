//! The population fit's objective along one fitted parameter, the others held: whether the
//! loss is flat, rising or falling where a fit left a parameter (docs/sim-fidelity.md).
//! `cargo run --release -p dyad-device-sim --example fit_scan -- DATA_DIR POPULATION.toml
//!  PARAM V1 V2 ... [--seed N] [--trials N] [--set PARAM=V ...]`
//! prints, per value, the objective by kind (medians, spectra, able-bodied ratios) and its
//! total on the fit's own design (the same people and noise as `simulate fit --seed N
//! --trials N`), and how many of the 16 group medians lie within 0.04 there.

use dyad_device_sim::fit::{self, FITTED, FitOptions, data::LabData, stats};
use dyad_device_sim::human::Population;

fn fail(msg: String) -> ! {
    eprintln!("{msg}");
    std::process::exit(2)
}

fn set(pop: &mut Population, name: &str, v: f64) {
    let Some(f) = FITTED.iter().find(|f| f.name == name) else {
        fail(format!("{name}: not a fitted parameter"))
    };
    (f.set)(&mut pop.params, v);
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        fail("usage: fit_scan DATA_DIR POPULATION.toml PARAM V1 [V2 ...] [--seed N] [--trials N] [--set PARAM=V]".into());
    }
    let data = LabData::load(std::path::Path::new(&args[0])).unwrap_or_else(|e| fail(e));
    let mut base = Population::load(std::path::Path::new(&args[1])).unwrap_or_else(|e| fail(e));
    let param = args[2].clone();
    let mut values = Vec::new();
    let mut o = FitOptions::default();
    let mut it = args[3..].iter();
    while let Some(a) = it.next() {
        let mut next = |flag: &str| {
            it.next()
                .cloned()
                .unwrap_or_else(|| fail(format!("{flag}: needs a value")))
        };
        match a.as_str() {
            "--seed" => {
                o.seed = next("--seed")
                    .parse()
                    .unwrap_or_else(|_| fail("--seed".into()))
            }
            "--trials" => {
                o.stroke_trials = next("--trials")
                    .parse()
                    .unwrap_or_else(|_| fail("--trials".into()))
            }
            "--set" => {
                let kv = next("--set");
                let Some((k, v)) = kv.split_once('=') else {
                    fail(format!("--set {kv}: want PARAM=V"))
                };
                let v = v.parse().unwrap_or_else(|_| fail(format!("--set {kv}")));
                set(&mut base, k, v);
            }
            v => values.push(
                v.parse::<f64>()
                    .unwrap_or_else(|_| fail(format!("not a value: {v}"))),
            ),
        }
    }
    let real = stats::Observed::from_lab(&data);
    let design = fit::design(data.subjects(), &o);
    println!(
        "{} seed {} trials {}: {param} | medians spectra able | total | medians within 0.04",
        base.id(),
        o.seed,
        o.stroke_trials
    );
    for v in values {
        let mut pop = base.clone();
        set(&mut pop, &param, v);
        if let Err(e) = pop.params.check() {
            fail(format!("{param} = {v}: {e}"));
        }
        let sim = design.run(&pop);
        let parts = stats::loss_parts(&real, &sim, &|_| true);
        let c = stats::Comparison::new(&real, &sim, &|_| true);
        println!(
            "{param} = {v:.4} | {:.4} {:.4} {:.4} | {:.4} | {}/{} (worst {:.3})",
            parts.medians,
            parts.spectra,
            parts.able,
            parts.total(),
            c.medians_within(0.04),
            c.groups.len(),
            c.worst_median_error()
        );
    }
}
