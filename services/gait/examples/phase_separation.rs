//! Whether the window operators of generated walking change at each gait event, seed by seed
//! (issue 11: on some seeds the 6-phase fits lost one side's toe-offs). For each event type
//! (side × heel strike / toe-off), the windows that end within one window length before an
//! event and those that start within one window length after it are pooled over the
//! recording; the distance between the two groups' mean standardized operator features,
//! divided by the root-mean-square distance of a window to its group's mean, says how far
//! apart the dynamics before and after the event are against their spread (0: no change).
//! The same ratio for two groups one window length apart in the middle of single support
//! (40 % of the right cycle, no event) is the baseline. Foot clearance is taken at 73 % of
//! each leg's own cycle, where the generator puts the swing knee's peak flexion.
//!
//!     cargo run --release -p dyad-gait --example phase_separation -- [SETTING] [seeds=1-5]
//!
//! SETTING as in phases_study (default linear:40:eom:-:-:0.3; only basis, window and ridge
//! matter here).
mod common;

use dyad_gait::events::{Event, Kind, Side};
use dyad_gait::ncd;
use nalgebra::DMatrix;

/// Separation of the windows in `before` from those in `after` (indices into `f`'s rows).
fn separation(f: &DMatrix<f64>, before: &[usize], after: &[usize]) -> f64 {
    let mean = |rows: &[usize]| -> Vec<f64> {
        let mut m = vec![0.0; f.ncols()];
        for &r in rows {
            for (j, v) in m.iter_mut().enumerate() {
                *v += f[(r, j)];
            }
        }
        m.iter_mut().for_each(|v| *v /= rows.len().max(1) as f64);
        m
    };
    let (mb, ma) = (mean(before), mean(after));
    let between: f64 = mb
        .iter()
        .zip(&ma)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let spread = |rows: &[usize], m: &[f64]| -> f64 {
        rows.iter()
            .map(|&r| {
                (0..f.ncols())
                    .map(|j| (f[(r, j)] - m[j]).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
    };
    let within = ((spread(before, &mb) + spread(after, &ma))
        / (before.len() + after.len()).max(1) as f64)
        .sqrt();
    between / within
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let cfg = common::settings(&args)
        .into_iter()
        .next()
        .unwrap_or_else(|| common::parse_setting("linear:40:eom:-:-:0.3"));
    let seeds: Vec<u64> =
        args.iter()
            .find_map(|a| a.strip_prefix("seeds="))
            .map_or(vec![1, 2, 3, 4, 5], |s| {
                let (a, b) = s.split_once('-').unwrap();
                (a.parse().unwrap()..=b.parse().unwrap()).collect()
            });
    println!(
        "basis {}, window {:?}, ridge λ {}",
        cfg.basis.name(),
        cfg.window,
        cfg.regularization
    );
    println!(
        "| seed | strides (right) | stride mean ± sd (s) | L heel strike | R heel strike | L toe-off | R toe-off | L foot clearance | R foot clearance | mid single support (no event) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for seed in seeds {
        let (w, ev) = common::walk(seed);
        let (f, bounds) = ncd::clustering_features(&w.series, &cfg).unwrap();
        let len = bounds[0].1 - bounds[0].0;
        let groups = |at: &[usize]| -> (Vec<usize>, Vec<usize>) {
            let mut before = Vec::new();
            let mut after = Vec::new();
            for (k, &(s, e)) in bounds.iter().enumerate() {
                if at.iter().any(|&t| e <= t && e + len > t) {
                    before.push(k);
                }
                if at.iter().any(|&t| s >= t && s < t + len) {
                    after.push(k);
                }
            }
            (before, after)
        };
        let of = |side: Side, kind: Kind| -> Vec<usize> {
            ev.iter()
                .filter(|e: &&Event| e.side == side && e.kind == kind)
                .map(|e| e.index)
                .collect()
        };
        let mut cells = Vec::new();
        for (side, kind) in [
            (Side::Left, Kind::HeelStrike),
            (Side::Right, Kind::HeelStrike),
            (Side::Left, Kind::ToeOff),
            (Side::Right, Kind::ToeOff),
        ] {
            let (b, a) = groups(&of(side, kind));
            cells.push(format!("{:.2}", separation(&f, &b, &a)));
        }
        // Foot clearance: 73 % of each leg's own cycle (its swing knee peak; the swing leg
        // passes the stance leg), then the no-event baseline.
        let at = |hs: &[usize], frac: f64| -> Vec<usize> {
            hs.windows(2)
                .map(|p| p[0] + (frac * (p[1] - p[0]) as f64) as usize)
                .collect()
        };
        let rhs = of(Side::Right, Kind::HeelStrike);
        for side in [Side::Left, Side::Right] {
            let (b, a) = groups(&at(&of(side, Kind::HeelStrike), 0.73));
            cells.push(format!("{:.2}", separation(&f, &b, &a)));
        }
        let (b, a) = groups(&at(&rhs, 0.4));
        cells.push(format!("{:.2}", separation(&f, &b, &a)));
        let strides: Vec<f64> = rhs
            .windows(2)
            .map(|p| (p[1] - p[0]) as f64 / w.series.rate_hz)
            .collect();
        let m = strides.iter().sum::<f64>() / strides.len() as f64;
        let sd = (strides.iter().map(|s| (s - m).powi(2)).sum::<f64>()
            / (strides.len() - 1) as f64)
            .sqrt();
        println!(
            "| {seed} | {} | {m:.3} ± {sd:.3} | {} |",
            strides.len(),
            cells.join(" | ")
        );
    }
}
