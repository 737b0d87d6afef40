//! The population fit's objective along one fitted parameter, the others held: whether the
//! loss is flat, rising or falling where a fit left a parameter (docs/sim-fidelity.md).
//! `cargo run --release -p dyad-device-sim --example fit_scan -- DATA_DIR POPULATION.toml
//!  PARAM V1 V2 ... [--seed N] [--trials N] [--seeds N] [--set PARAM=V ...]`
//! prints, per value, the objective by kind (medians, spectra, able-bodied ratios) and its
//! total on the fit's own design (the same people and noise as `simulate fit --seed N
//! --trials N`), and how many of the 16 group medians lie within 0.04 there; then the
//! spectra: the mean and worst group spectrum error, and where the error lies (the mean over
//! groups of `stats::spectrum_error_bands`: below the resonance, at it, at its third harmonic,
//! above; signed, so + is more simulated force there).

use dyad_device_sim::fit::data::{LabData, SPECTRUM_BINS};
use dyad_device_sim::fit::{self, FITTED, FitOptions, stats};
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

/// The mean group spectrum error, and the mean signed error per band (below, peak, third
/// harmonic, above) over the groups that have both spectra.
fn spectrum_summary(c: &stats::Comparison) -> (f64, [f64; 4]) {
    let mut errs = Vec::new();
    let mut bands = [0.0; 4];
    for g in &c.groups {
        let (Ok(real), Ok(sim)) = (
            <[f64; SPECTRUM_BINS]>::try_from(g.real_spectrum.as_slice()),
            <[f64; SPECTRUM_BINS]>::try_from(g.sim_spectrum.as_slice()),
        ) else {
            continue;
        };
        errs.push(g.spectrum_error);
        let b = stats::spectrum_error_bands(&sim, &real, g.resonance_hz, false).as_array();
        for (acc, x) in bands.iter_mut().zip(b) {
            *acc += x;
        }
    }
    let n = errs.len().max(1) as f64;
    (stats::mean(&errs), bands.map(|x| x / n))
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
            "--seeds" => {
                o.seeds = next("--seeds")
                    .parse()
                    .ok()
                    .filter(|n| *n >= 1)
                    .unwrap_or_else(|| fail("--seeds: at least 1".into()))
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
    let designs = fit::designs(&data.subjects(), &o);
    println!(
        "{} seed {} trials {} seeds {}: {param} | medians spectra able | total | medians within 0.04",
        base.id(),
        o.seed,
        o.stroke_trials,
        designs.len()
    );
    for v in values {
        let mut pop = base.clone();
        set(&mut pop, &param, v);
        if let Err(e) = pop.params.check() {
            fail(format!("{param} = {v}: {e}"));
        }
        // One line per design (seed, seed + 1, ...: the fit's `--seeds`), then their mean,
        // the objective a fit with `--seeds` sees.
        let mut totals = Vec::new();
        for d in &designs {
            let sim = d.run(&pop);
            totals.push(report(&real, &sim, &param, v, d.seed));
        }
        if totals.len() > 1 {
            let m = stats::mean(&totals);
            let sd = (totals.iter().map(|t| (t - m) * (t - m)).sum::<f64>()
                / (totals.len() - 1) as f64)
                .sqrt();
            println!(
                "{param} = {v:.4} | objective over {} seeds: mean {m:.4}, sd {sd:.4}",
                totals.len()
            );
        }
    }
}

/// Prints one design's objective by kind and its spectra summary; returns the objective.
fn report(real: &stats::Observed, sim: &stats::Observed, param: &str, v: f64, seed: u64) -> f64 {
    let parts = stats::loss_parts(real, sim, &|_| true);
    let c = stats::Comparison::new(real, sim, &|_| true);
    let (mean_err, bands) = spectrum_summary(&c);
    println!(
        "{param} = {v:.4} seed {seed} | {:.4} {:.4} {:.4} | {:.4} | {}/{} (worst {:.3}) | spectra {:.1} % mean, {:.1} % worst | below {:+.1} peak {:+.1} 3f0 {:+.1} above {:+.1} %",
        parts.medians,
        parts.spectra,
        parts.able,
        parts.total(),
        c.medians_within(0.04),
        c.groups.len(),
        c.worst_median_error(),
        100.0 * mean_err,
        100.0 * c.worst_spectrum_error(),
        100.0 * bands[0],
        100.0 * bands[1],
        100.0 * bands[2],
        100.0 * bands[3],
    );
    parts.total()
}
