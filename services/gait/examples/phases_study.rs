//! 4 and 6 phases (issue 11): HDBSCAN's leaf selection and min_samples on generated
//! walking (500 Hz, 30 s, seed 1), heel strikes and toe-offs within 50 ms.
//!
//!     cargo run --release -p dyad-gait --example phases_study [seed=N] [BASIS:WINDOW:SELECTION:MCS:MS[:RIDGE] ...]
mod common;

use dyad_gait::cluster::Selection;
use dyad_gait::events::Kind;
use dyad_gait::{Basis, NcdConfig, ncd};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    // `seed=N` among the arguments: walking seed N instead of 1.
    let (w, ev) = common::walk(common::seed_arg(&args));
    println!(
        "| basis | window | selection | min_cluster_size | min_samples | ridge λ | modes | noise windows | heel strikes | toe-offs |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    // Settings BASIS:WINDOW:SELECTION:MIN_CLUSTER_SIZE:MIN_SAMPLES[:RIDGE] ("-" for the
    // default) on the command line replace the grid.
    let mut grid = common::settings(&args);
    if grid.is_empty() {
        for basis in ["linear", "quadratic", "cubic"] {
            for window in [40usize, 60, 75] {
                for selection in [Selection::ExcessOfMass, Selection::Leaf] {
                    for (mcs, ms) in [
                        (None, None),
                        (None, Some(1)),
                        (None, Some(5)),
                        (Some(60), Some(5)),
                    ] {
                        grid.push(NcdConfig {
                            basis: Basis::parse(basis).unwrap(),
                            window: Some(window),
                            cluster_selection: selection,
                            min_cluster_size: mcs,
                            min_samples: ms,
                            ..NcdConfig::default()
                        });
                    }
                }
            }
        }
    }
    for cfg in grid {
        let (basis, window, ridge) = (cfg.basis.name(), cfg.window, cfg.regularization);
        let (selection, mcs, ms) = (cfg.cluster_selection, cfg.min_cluster_size, cfg.min_samples);
        match ncd::fit(&w.series, &cfg) {
            Ok(fit) => {
                let v =
                    common::validate(&w, &ev, &fit.modes, &[Kind::HeelStrike, Kind::ToeOff], 50.0);
                let noise = fit.window_labels.iter().filter(|&&l| l < 0).count();
                println!(
                    "| {basis} | {} | {} | {} | {} | {ridge} | {} | {noise}/{} | {} | {} |",
                    fit.resolved.windows.len,
                    selection.name(),
                    fit.resolved.cluster.min_cluster_size,
                    ms.map_or("= min_cluster_size".to_string(), |m| m.to_string()),
                    fit.mode_count,
                    fit.window_labels.len(),
                    common::stats(&v, Kind::HeelStrike),
                    common::stats(&v, Kind::ToeOff)
                );
            }
            Err(e) => println!(
                "| {basis} | {window:?} | {} | {mcs:?} | {ms:?} | {ridge} | {e} | | | |",
                selection.name()
            ),
        }
    }
}
