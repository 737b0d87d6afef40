//! 4 and 6 phases with the number of phases asked for (issue 11): HDBSCAN's `count:N`
//! selection (the N clusters that cover the condensed tree with the most stability), the same
//! rule on every seed. For each setting and seed: modes, heel strikes and toe-offs within
//! 50 ms, and whether the target is met (N = 4: 4 modes, every heel strike, mean offset
//! ≤ 25 ms; N = 6: 6 modes, every heel strike and toe-off, mean offset over both ≤ 40 ms).
//! With `--describe`, where each transition of the first seed's fit falls in the cycle.
//!
//!     cargo run --release -p dyad-gait --example phase_count_study -- [seeds=A-B] [--describe] [--symmetric] [--mirror-windows] [plot=DIR] SETTING...
//!
//! `--symmetric` fits every setting with mirror-symmetric scaling and features
//! (`NcdConfig.symmetric`; the basis column then reads e.g. `quadratic (symmetric)`);
//! `--mirror-windows` also clusters each window's mirror image (`NcdConfig.mirror_windows`,
//! `quadratic (mirrored windows)`).
//!
//! `plot=DIR` writes DIR/phases-N-count.svg (the first 6 s of the first seed, phases shaded,
//! ticks at the target's events).
//!
//! SETTING is BASIS:WINDOW:SELECTION:MIN_CLUSTER_SIZE:MIN_SAMPLES[:RIDGE] with SELECTION
//! count-4 or count-6 (`-` for a default), e.g. quadratic:40:count-6:-:5:0.5.
mod common;

use std::time::Instant;

use dyad_gait::cluster::Selection;
use dyad_gait::events::Kind;
use dyad_gait::ncd;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seeds: Vec<u64> =
        args.iter()
            .find_map(|a| a.strip_prefix("seeds="))
            .map_or(vec![1, 2, 3, 4, 5], |s| {
                let (a, b) = s.split_once('-').unwrap_or((s, s));
                (a.parse().unwrap()..=b.parse().unwrap()).collect()
            });
    let describe = args.iter().any(|a| a == "--describe");
    let plot_dir = args.iter().find_map(|a| a.strip_prefix("plot="));
    let walks: Vec<_> = seeds.iter().map(|&s| common::walk(s)).collect();
    println!(
        "| basis | window | selection | min_cluster_size | min_samples | ridge λ | seed | modes | noise windows | heel strikes | toe-offs | mean abs ± sd over the target's events (ms) | target | fit (s) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut summary = Vec::new();
    for cfg in common::settings(&args) {
        let phases = match cfg.cluster_selection {
            Selection::Count(k) => k,
            _ => 0,
        };
        let kinds: &[Kind] = if phases >= 6 {
            &[Kind::HeelStrike, Kind::ToeOff]
        } else {
            &[Kind::HeelStrike]
        };
        let limit = if phases >= 6 { 40.0 } else { 25.0 };
        let label = format!(
            "{} | {} | {} | {} | {} | {}",
            cfg.basis.name(),
            cfg.window.map_or("default".into(), |w| w.to_string()),
            cfg.cluster_selection.name(),
            cfg.min_cluster_size
                .map_or("default".into(), |m| m.to_string()),
            cfg.min_samples
                .map_or("= min_cluster_size".into(), |m| m.to_string()),
            cfg.regularization
        );
        let label = match (cfg.symmetric, cfg.mirror_windows) {
            (_, true) => label.replacen(" |", " (mirrored windows) |", 1),
            (true, false) => label.replacen(" |", " (symmetric) |", 1),
            _ => label,
        };
        let mut met_seeds = Vec::new();
        for (&seed, (w, ev)) in seeds.iter().zip(&walks) {
            let t0 = Instant::now();
            match ncd::fit(&w.series, &cfg) {
                Ok(fit) => {
                    let secs = t0.elapsed().as_secs_f64();
                    let all = common::validate(
                        w,
                        ev,
                        &fit.modes,
                        &[Kind::HeelStrike, Kind::ToeOff],
                        50.0,
                    );
                    let target = common::validate(w, ev, &fit.modes, kinds, 50.0);
                    let met = fit.mode_count == phases
                        && kinds.iter().all(|&k| common::matched_all(&target, k))
                        && target.mean_abs_offset_ms <= limit;
                    if met {
                        met_seeds.push(seed);
                    }
                    let noise = fit.window_labels.iter().filter(|&&l| l < 0).count();
                    println!(
                        "| {label} | {seed} | {} | {noise}/{} | {} | {} | {}/{}, {:.1} ± {:.1} | {} | {secs:.2} |",
                        fit.mode_count,
                        fit.window_labels.len(),
                        common::stats(&all, Kind::HeelStrike),
                        common::stats(&all, Kind::ToeOff),
                        target.matched,
                        target.events,
                        target.mean_abs_offset_ms,
                        target.sd_abs_offset_ms,
                        if met { "met" } else { "missed" }
                    );
                    if describe {
                        // Events too close to either end for a transition of the dwell
                        // filter (20 ms) to be found around them.
                        let n = w.series.len();
                        let edge = (0.05 * w.series.rate_hz) as usize;
                        let near: Vec<String> = ev
                            .iter()
                            .filter(|e| kinds.contains(&e.kind))
                            .filter(|e| e.index < edge || e.index + edge >= n)
                            .map(|e| format!("{:?} {:?} at sample {}", e.side, e.kind, e.index))
                            .collect();
                        println!(
                            "\nseed {seed}: events within 50 ms of the recording's ends: {near:?}"
                        );
                    }
                    if let Some(dir) = plot_dir.filter(|_| seed == seeds[0]) {
                        let title = format!(
                            "{phases} phases, count:{phases} ({}, window {}, λ {}), seed {seed}: {} modes",
                            cfg.basis.name(),
                            fit.resolved.windows.len,
                            cfg.regularization,
                            fit.mode_count
                        );
                        let name = format!("phases-{phases}-count.svg");
                        common::save_plot(
                            std::path::Path::new(dir),
                            &name,
                            w,
                            &fit.modes,
                            &title,
                            kinds,
                        );
                    }
                    if describe && seed == seeds[0] {
                        println!();
                        common::describe_transitions(ev, &fit.modes, &all);
                        println!();
                    }
                }
                Err(e) => println!("| {label} | {seed} | {e} | | | | | missed | |"),
            }
        }
        summary.push(format!(
            "- {label}: {phases} phases met on seeds {:?} ({} of {})",
            met_seeds,
            met_seeds.len(),
            seeds.len()
        ));
    }
    println!();
    for s in summary {
        println!("{s}");
    }
}
