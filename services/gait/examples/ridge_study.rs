//! 4 and 6 phases against the ridge λ of the window operators (issue 11). The walking data of
//! the sweep (500 Hz, 30 s, seed 1), the linear basis, windows of 40 samples, excess of mass;
//! λ and HDBSCAN's min_cluster_size / min_samples vary. Then every setting that met the 4- or
//! 6-phase target on seed 1 is rerun on held-out seeds 2-5, and the best of each (most events
//! matched, then smallest mean offset) is described: where each transition type falls in the
//! gait cycle.
//!
//!     cargo run --release -p dyad-gait --example ridge_study
mod common;

use common::{matched_all, stats, walk};
use dyad_gait::events::{self, Event, Kind, Validation};
use dyad_gait::walking::Walking;
use dyad_gait::{Basis, NcdConfig, ncd};

const BASIS: &str = "linear";
const WINDOW: usize = 40;

struct Run {
    modes: usize,
    hs: Validation,
    both: Validation,
    fit_modes: Vec<usize>,
}

fn run(w: &Walking, ev: &[Event], cfg: &NcdConfig) -> Result<Run, String> {
    let tol = (50.0 * w.series.rate_hz / 1000.0).round() as usize;
    let fit = ncd::fit(&w.series, cfg).map_err(|e| e.to_string())?;
    let tr = ncd::transitions(&fit.modes);
    let hs = events::validate(ev, &tr, &[Kind::HeelStrike], tol, w.series.rate_hz);
    let both = events::validate(
        ev,
        &tr,
        &[Kind::HeelStrike, Kind::ToeOff],
        tol,
        w.series.rate_hz,
    );
    Ok(Run {
        modes: fit.mode_count,
        hs,
        both,
        fit_modes: fit.modes,
    })
}

fn config(ridge: f64, mcs: Option<usize>, ms: Option<usize>) -> NcdConfig {
    NcdConfig {
        basis: Basis::parse(BASIS).unwrap(),
        window: Some(WINDOW),
        regularization: ridge,
        min_cluster_size: mcs,
        min_samples: ms,
        ..NcdConfig::default()
    }
}

fn opt(v: Option<usize>) -> String {
    v.map_or("default".to_string(), |m| m.to_string())
}

fn main() {
    let (w, ev) = walk(1);
    println!("## Seed 1: {BASIS} basis, window {WINDOW}, excess of mass\n");
    println!(
        "| ridge λ | min_cluster_size | min_samples | modes | heel strikes | toe-offs | both, mean abs ± sd (ms) | 4 phases (≤ 25 ms) | 6 phases (≤ 40 ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    // (phases, ridge, min_cluster_size, min_samples, events matched, mean abs offset)
    type Met = (usize, f64, Option<usize>, Option<usize>, usize, f64);
    let mut met: Vec<Met> = Vec::new();
    for ridge in [1e-3, 0.1, 0.2, 0.3, 0.5] {
        for (mcs, ms) in [
            (None, None),
            (None, Some(5)),
            (Some(60), Some(5)),
            (Some(100), Some(5)),
            (Some(110), Some(5)),
            (Some(125), Some(5)),
        ] {
            match run(&w, &ev, &config(ridge, mcs, ms)) {
                Ok(r) => {
                    let four = r.modes == 4
                        && matched_all(&r.hs, Kind::HeelStrike)
                        && r.hs.mean_abs_offset_ms <= 25.0;
                    let six_met = r.modes == 6
                        && matched_all(&r.both, Kind::HeelStrike)
                        && matched_all(&r.both, Kind::ToeOff)
                        && r.both.mean_abs_offset_ms <= 40.0;
                    if four {
                        met.push((4, ridge, mcs, ms, r.hs.matched, r.hs.mean_abs_offset_ms));
                    }
                    if six_met {
                        met.push((6, ridge, mcs, ms, r.both.matched, r.both.mean_abs_offset_ms));
                    }
                    println!(
                        "| {ridge} | {} | {} | {} | {} | {} | {}/{}, {:.1} ± {:.1} | {} | {} |",
                        opt(mcs),
                        opt(ms),
                        r.modes,
                        stats(&r.both, Kind::HeelStrike),
                        stats(&r.both, Kind::ToeOff),
                        r.both.matched,
                        r.both.events,
                        r.both.mean_abs_offset_ms,
                        r.both.sd_abs_offset_ms,
                        if four { "met" } else { "" },
                        if six_met { "met" } else { "" },
                    );
                }
                Err(e) => println!("| {ridge} | {} | {} | {e} | | | | | |", opt(mcs), opt(ms)),
            }
        }
    }
    if met.is_empty() {
        println!("\nNo setting met the 4- or 6-phase target.");
        return;
    }
    println!("\n## The settings that met the 4- or 6-phase target, on held-out seeds 2-5\n");
    println!(
        "| phases (seed 1) | ridge λ | min_cluster_size | min_samples | seed | modes | heel strikes | toe-offs | both, mean abs ± sd (ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let held: Vec<(Walking, Vec<Event>)> = (2..=5).map(walk).collect();
    for &(phases, ridge, mcs, ms, _, _) in &met {
        for (seed, (hw, hev)) in (2..=5).zip(&held) {
            match run(hw, hev, &config(ridge, mcs, ms)) {
                Ok(r) => println!(
                    "| {phases} | {ridge} | {} | {} | {seed} | {} | {} | {} | {}/{}, {:.1} ± {:.1} |",
                    opt(mcs),
                    opt(ms),
                    r.modes,
                    stats(&r.both, Kind::HeelStrike),
                    stats(&r.both, Kind::ToeOff),
                    r.both.matched,
                    r.both.events,
                    r.both.mean_abs_offset_ms,
                    r.both.sd_abs_offset_ms
                ),
                Err(e) => println!(
                    "| {ridge} | {} | {} | {seed} | {e} | | | |",
                    opt(mcs),
                    opt(ms)
                ),
            }
        }
    }
    for phases in [4usize, 6] {
        // The described setting: most events matched on seed 1, then the smallest mean offset.
        let Some(&(_, ridge, mcs, ms, _, _)) = met
            .iter()
            .filter(|m| m.0 == phases)
            .min_by(|a, b| b.4.cmp(&a.4).then(a.5.total_cmp(&b.5)))
        else {
            continue;
        };
        describe(&w, &ev, phases, ridge, mcs, ms);
    }
}

fn describe(
    w: &Walking,
    ev: &[Event],
    phases: usize,
    ridge: f64,
    mcs: Option<usize>,
    ms: Option<usize>,
) {
    let r = run(w, ev, &config(ridge, mcs, ms)).unwrap();
    println!(
        "\n## {phases} phases: where the transitions of λ = {ridge}, min_cluster_size {}, min_samples {} fall (seed 1)\n",
        opt(mcs),
        opt(ms)
    );
    common::describe_transitions(ev, &r.fit_modes, &r.both);
}
