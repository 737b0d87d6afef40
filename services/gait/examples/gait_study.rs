//! The study behind docs/gait-results.md: NCD on generated walking data (2-, 4- and
//! 6-phase decompositions by basis and window, a hemiparetic gait, the CLI defaults at 100 and
//! 500 Hz), validated against the generator's heel and toe pressure. Prints markdown and
//! writes SVG plots to the directory given (default docs/gait).
//!
//!     cargo run --release -p dyad-gait --example gait_study -- docs/gait

mod common;

use std::path::PathBuf;

use dyad_gait::cli::{self, SegmentArgs};
use dyad_gait::cluster::Selection;
use dyad_gait::events::{self, Kind, Validation};
use dyad_gait::walking::{GaitKind, Walking};
use dyad_gait::{Basis, NcdConfig, ncd};

fn walk(rate: f64, kind: GaitKind, seed: u64) -> Walking {
    common::walk_at(rate, kind, seed).0
}

fn validate(w: &Walking, modes: &[usize], kinds: &[Kind], tol_ms: f64) -> Validation {
    let ev = events::detect(&w.heel, &w.toe, 0.5);
    common::validate(w, &ev, modes, kinds, tol_ms)
}

use common::stats_sd as kind_stats;

use common::save_plot;

fn main() {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "docs/gait".into()),
    );
    std::fs::create_dir_all(&dir).unwrap();
    let both = [Kind::HeelStrike, Kind::ToeOff];

    println!("## Sweep: normal gait, 500 Hz, 30 s, seed 1\n");
    println!(
        "| basis | window (samples) | modes | noise windows | heel strikes within 50 ms | toe-offs within 50 ms | fit (s) |"
    );
    println!("|---|---|---|---|---|---|---|");
    let w500 = walk(500.0, GaitKind::Normal, 1);
    // (modes, basis, window, setting beyond basis and window, sample modes, validation)
    type Candidate = (usize, String, usize, String, Vec<usize>, Validation);
    let mut by_modes: Vec<Candidate> = Vec::new();
    for basis in [
        "linear",
        "quadratic",
        "cubic",
        "trig",
        "quadratic+trig",
        "cubic+trig",
    ] {
        for window in [40usize, 75, 100] {
            let cfg = NcdConfig {
                basis: Basis::parse(basis).unwrap(),
                window: Some(window),
                ..NcdConfig::default()
            };
            let t0 = std::time::Instant::now();
            let fit = match ncd::fit(&w500.series, &cfg) {
                Ok(f) => f,
                Err(e) => {
                    println!("| {basis} | {window} | refused: {e} | | | | |");
                    continue;
                }
            };
            let secs = t0.elapsed().as_secs_f64();
            let v = validate(&w500, &fit.modes, &both, 50.0);
            let noise = fit.window_labels.iter().filter(|&&l| l < 0).count();
            println!(
                "| {basis} | {window} | {} | {noise}/{} | {} | {} | {secs:.2} |",
                fit.mode_count,
                fit.window_labels.len(),
                kind_stats(&v, Kind::HeelStrike),
                kind_stats(&v, Kind::ToeOff)
            );
            by_modes.push((
                fit.mode_count,
                basis.to_string(),
                window,
                "defaults".to_string(),
                fit.modes.clone(),
                v,
            ));
        }
    }

    // Settings beyond the main sweep, also candidates for the decompositions below: HDBSCAN's
    // leaf selection (examples/phases_study) and a larger ridge λ with larger clusters
    // (examples/ridge_study), window 40.
    println!("\n## Beyond the sweep: leaf selection and the ridge (500 Hz, seed 1, window 40)\n");
    println!(
        "| basis | selection | ridge λ | min_cluster_size | min_samples | modes | noise windows | heel strikes within 50 ms | toe-offs within 50 ms | fit (s) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    // (basis, selection, ridge, min_cluster_size, min_samples)
    type Extra<'a> = (&'a str, Selection, f64, Option<usize>, Option<usize>);
    let mut extra: Vec<Extra> = vec![
        ("linear", Selection::Leaf, 1e-3, None, None),
        ("cubic", Selection::Leaf, 1e-3, None, None),
    ];
    for ridge in [0.2, 0.3, 0.5] {
        for mcs in [110, 125] {
            extra.push(("linear", Selection::ExcessOfMass, ridge, Some(mcs), Some(5)));
        }
    }
    for (basis, selection, ridge, mcs, ms) in extra {
        let window = 40;
        let cfg = NcdConfig {
            basis: Basis::parse(basis).unwrap(),
            window: Some(window),
            cluster_selection: selection,
            regularization: ridge,
            min_cluster_size: mcs,
            min_samples: ms,
            ..NcdConfig::default()
        };
        let t0 = std::time::Instant::now();
        let fit = ncd::fit(&w500.series, &cfg).unwrap();
        let secs = t0.elapsed().as_secs_f64();
        let v = validate(&w500, &fit.modes, &both, 50.0);
        let noise = fit.window_labels.iter().filter(|&&l| l < 0).count();
        let ms_name = ms.map_or("= min_cluster_size".to_string(), |m| m.to_string());
        println!(
            "| {basis} | {} | {ridge} | {} | {ms_name} | {} | {noise}/{} | {} | {} | {secs:.2} |",
            selection.name(),
            fit.resolved.cluster.min_cluster_size,
            fit.mode_count,
            fit.window_labels.len(),
            kind_stats(&v, Kind::HeelStrike),
            kind_stats(&v, Kind::ToeOff)
        );
        by_modes.push((
            fit.mode_count,
            basis.to_string(),
            window,
            format!(
                "{}, λ {ridge}, min_cluster_size {}, min_samples {ms_name}",
                selection.name(),
                fit.resolved.cluster.min_cluster_size
            ),
            fit.modes.clone(),
            v,
        ));
    }

    println!("\n## 2-, 4- and 6-phase decompositions\n");
    println!(
        "For each number of phases, the setting of the two tables above with that many modes that matches the most events, then with the smallest mean offset (the ground truth picks among the settings, as the thesis chose a basis per decomposition), validated against heel strikes (and toe-offs for 6 phases) with a 50 ms tolerance.\n"
    );
    println!(
        "| phases | basis | window | setting | events | classification | mean abs offset ± sd (ms) | target |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (k, target) in [(2usize, 15.0), (4, 25.0), (6, 40.0)] {
        let kinds: &[Kind] = if k == 6 { &both } else { &[Kind::HeelStrike] };
        // Among the settings with k modes: most events matched, then smallest mean offset.
        let best = by_modes
            .iter()
            .filter(|(m, ..)| *m == k)
            .map(|(_, basis, window, setting, modes, _)| {
                (
                    basis,
                    window,
                    setting,
                    modes,
                    validate(&w500, modes, kinds, 50.0),
                )
            })
            .min_by(|a, b| {
                b.4.matched
                    .cmp(&a.4.matched)
                    .then(a.4.mean_abs_offset_ms.total_cmp(&b.4.mean_abs_offset_ms))
            });
        match best {
            Some((basis, window, setting, modes, v)) => {
                let ok = v.classification_rate >= 1.0 && v.mean_abs_offset_ms <= target;
                println!(
                    "| {k} | {basis} | {window} | {setting} | {} | {:.1} % | {:.1} ± {:.1} | 100 %, ≤ {target} ms: {} |",
                    if k == 6 {
                        "heel strike + toe-off"
                    } else {
                        "heel strike"
                    },
                    100.0 * v.classification_rate,
                    v.mean_abs_offset_ms,
                    v.sd_abs_offset_ms,
                    if ok { "met" } else { "missed" }
                );
                save_plot(
                    &dir,
                    &format!("phases-{k}.svg"),
                    &w500,
                    modes,
                    &format!(
                        "{k} phases: basis {basis}, window {window}, {setting} (first 6 s; ticks: {})",
                        if k == 6 {
                            "heel strikes and toe-offs"
                        } else {
                            "heel strikes"
                        }
                    ),
                    kinds,
                );
            }
            None => println!("| {k} | none of the settings | | | | | | missed |"),
        }
    }

    println!("\n## Hemiparetic gait (500 Hz, seed 1), defaults but the basis\n");
    println!("| basis | modes | heel strikes (left, paretic / right) | toe-offs (left / right) |");
    println!("|---|---|---|---|");
    let wh = walk(500.0, GaitKind::Hemiparetic, 1);
    for basis in ["linear", "quadratic", "cubic"] {
        let cfg = NcdConfig {
            basis: Basis::parse(basis).unwrap(),
            ..NcdConfig::default()
        };
        let fit = ncd::fit(&wh.series, &cfg).unwrap();
        let v = validate(&wh, &fit.modes, &both, 50.0);
        let side = |kind: Kind| -> String {
            v.groups
                .iter()
                .filter(|g| g.kind == kind)
                .map(|g| {
                    let m = g.offsets_ms.iter().map(|x| x.abs()).sum::<f64>()
                        / g.offsets_ms.len().max(1) as f64;
                    format!("{}/{} ({m:.1} ms)", g.matched, g.events)
                })
                .collect::<Vec<_>>()
                .join(" / ")
        };
        println!(
            "| {basis} | {} | {} | {} |",
            fit.mode_count,
            side(Kind::HeelStrike),
            side(Kind::ToeOff)
        );
        if basis == "linear" {
            save_plot(
                &dir,
                "hemiparetic.svg",
                &wh,
                &fit.modes,
                &format!(
                    "hemiparetic, {} modes (defaults; ticks: heel strikes)",
                    fit.mode_count
                ),
                &[Kind::HeelStrike],
            );
        }
    }

    println!("\n## `dyad gait segment` defaults (only --input and --rate), seeds 1-5\n");
    println!(
        "| rate (Hz) | seed | modes | heel strikes within 50 ms | mean abs offset ± sd (ms) | segment (s) |"
    );
    println!("|---|---|---|---|---|---|");
    let tmp = std::env::temp_dir().join(format!("gait-study-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    for rate in [100.0, 500.0] {
        let (mut matched, mut total) = (0, 0);
        for seed in 1..=5u64 {
            let w = walk(rate, GaitKind::Normal, seed);
            let path = tmp.join(format!("walk-{rate}-{seed}.csv"));
            std::fs::write(&path, cli::walking_csv(&w).0).unwrap();
            let args = SegmentArgs {
                input: path,
                rate,
                basis: "linear".into(),
                window: None,
                overlap: 0.9,
                min_cluster_size: None,
                min_samples: None,
                cluster_selection: "eom".into(),
                regularization: 1e-3,
                symmetric: false,
                plot: None,
            };
            let t0 = std::time::Instant::now();
            let out = cli::segment(&args).unwrap();
            let secs = t0.elapsed().as_secs_f64();
            let modes: Vec<usize> = serde_json::from_value(out["modes"].clone()).unwrap();
            let v = validate(&w, &modes, &[Kind::HeelStrike], 50.0);
            matched += v.matched;
            total += v.events;
            println!(
                "| {rate} | {seed} | {} | {}/{} ({:.1} %) | {:.1} ± {:.1} | {secs:.2} |",
                out["mode_count"],
                v.matched,
                v.events,
                100.0 * v.classification_rate,
                v.mean_abs_offset_ms,
                v.sd_abs_offset_ms
            );
            if seed == 1 {
                save_plot(
                    &dir,
                    &format!("cli-{rate}hz.svg"),
                    &w,
                    &modes,
                    &format!(
                        "dyad gait segment defaults at {rate} Hz: {} modes",
                        out["mode_count"]
                    ),
                    &[Kind::HeelStrike],
                );
            }
        }
        println!(
            "| {rate} | all | | {matched}/{total} ({:.1} %) | | |",
            100.0 * matched as f64 / total as f64
        );
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
