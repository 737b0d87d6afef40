//! 4 and 6 phases (issue 11): HDBSCAN's leaf selection and min_samples on generated
//! walking (500 Hz, 30 s, seed 1), heel strikes and toe-offs within 50 ms.
//!
//!     cargo run --release -p dyad-gait --example phases_study [seed=N] [BASIS:WINDOW:SELECTION:MCS:MS[:RIDGE] ...]
use dyad_gait::cluster::Selection;
use dyad_gait::events::{self, Kind, Validation};
use dyad_gait::walking::{self, WalkingParams};
use dyad_gait::{Basis, NcdConfig, ncd};

fn stats(v: &Validation, kind: Kind) -> String {
    let g: Vec<_> = v.groups.iter().filter(|g| g.kind == kind).collect();
    let events: usize = g.iter().map(|g| g.events).sum();
    let matched: usize = g.iter().map(|g| g.matched).sum();
    let abs: Vec<f64> = g
        .iter()
        .flat_map(|g| g.offsets_ms.iter().map(|v| v.abs()))
        .collect();
    if abs.is_empty() {
        return format!("{matched}/{events}");
    }
    let m = abs.iter().sum::<f64>() / abs.len() as f64;
    format!("{matched}/{events}, {m:.1} ms")
}

fn main() {
    // `seed=N` among the arguments: walking seed N instead of 1.
    let seed: u64 = std::env::args()
        .skip(1)
        .find_map(|a| a.strip_prefix("seed=").map(|n| n.parse().unwrap()))
        .unwrap_or(1);
    let w = walking::generate(&WalkingParams {
        seed,
        ..WalkingParams::default()
    })
    .unwrap();
    let ev = events::detect(&w.heel, &w.toe, 0.5);
    let tol = (50.0 * w.series.rate_hz / 1000.0).round() as usize;
    println!(
        "| basis | window | selection | min_cluster_size | min_samples | ridge λ | modes | noise windows | heel strikes | toe-offs |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    // Settings BASIS:WINDOW:SELECTION:MIN_CLUSTER_SIZE:MIN_SAMPLES[:RIDGE] ("-" for the
    // default) on the command line replace the grid.
    let args: Vec<String> = std::env::args().skip(1).collect();
    type Setting = (String, usize, Selection, Option<usize>, Option<usize>, f64);
    let mut grid: Vec<Setting> = Vec::new();
    let ridge_default = NcdConfig::default().regularization;
    let opt = |s: &str| -> Option<usize> {
        if s == "-" {
            None
        } else {
            Some(s.parse().unwrap())
        }
    };
    for a in args.iter().filter(|a| !a.starts_with("seed=")) {
        let p: Vec<&str> = a.split(':').collect();
        assert!(
            p.len() == 5 || p.len() == 6,
            "expected BASIS:WINDOW:SELECTION:MCS:MS[:RIDGE], got {a}"
        );
        grid.push((
            p[0].to_string(),
            p[1].parse().unwrap(),
            Selection::parse(p[2]).unwrap(),
            opt(p[3]),
            opt(p[4]),
            p.get(5).map_or(ridge_default, |r| r.parse().unwrap()),
        ));
    }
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
                        grid.push((basis.to_string(), window, selection, mcs, ms, ridge_default));
                    }
                }
            }
        }
    }
    {
        for (basis, window, selection, mcs, ms, ridge) in grid {
            let basis = basis.as_str();
            {
                {
                    let cfg = NcdConfig {
                        basis: Basis::parse(basis).unwrap(),
                        window: Some(window),
                        cluster_selection: selection,
                        min_cluster_size: mcs,
                        min_samples: ms,
                        regularization: ridge,
                        ..NcdConfig::default()
                    };
                    match ncd::fit(&w.series, &cfg) {
                        Ok(fit) => {
                            let v = events::validate(
                                &ev,
                                &ncd::transitions(&fit.modes),
                                &[Kind::HeelStrike, Kind::ToeOff],
                                tol,
                                w.series.rate_hz,
                            );
                            let noise = fit.window_labels.iter().filter(|&&l| l < 0).count();
                            println!(
                                "| {basis} | {window} | {} | {} | {} | {ridge} | {} | {noise}/{} | {} | {} |",
                                selection.name(),
                                fit.resolved.cluster.min_cluster_size,
                                ms.map_or("= min_cluster_size".to_string(), |m| m.to_string()),
                                fit.mode_count,
                                fit.window_labels.len(),
                                stats(&v, Kind::HeelStrike),
                                stats(&v, Kind::ToeOff)
                            );
                        }
                        Err(e) => println!(
                            "| {basis} | {window} | {} | {mcs:?} | {ms:?} | {ridge} | {e} | | | |",
                            selection.name()
                        ),
                    }
                }
            }
        }
    }
}
