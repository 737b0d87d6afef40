//! Candidate defaults of `dyad gait segment` (issue 11): basis and window length (seconds)
//! on normal gait at 100 and 500 Hz (seeds 1-5) and on the hemiparetic gait (seed 1), heel
//! strikes within 50 ms per side. Every other setting is the default.
//!
//!     cargo run --release -p dyad-gait --example defaults_study [-- [--held-out] basis:seconds ...]
//!
//! `--held-out` uses seeds the default window was not chosen on (normal 6-10, hemiparetic
//! 2-5).
use dyad_gait::events::{self, Kind, Side};
use dyad_gait::walking::{self, GaitKind, WalkingParams};
use dyad_gait::{Basis, NcdConfig, ncd};

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    // --held-out: seeds the defaults were not chosen on (normal 6-10, hemiparetic 2-5).
    let held_out = args.first().is_some_and(|a| a == "--held-out");
    if held_out {
        args.remove(0);
    }
    let (normal, hemi) = if held_out {
        (6..=10u64, 2..=5u64)
    } else {
        (1..=5, 1..=1)
    };
    let candidates: Vec<(String, f64)> = if args.is_empty() {
        vec![
            ("linear".into(), 0.15),
            ("cubic".into(), 0.08),
            ("cubic".into(), 0.15),
        ]
    } else {
        args.iter()
            .map(|a| {
                let (b, s) = a.split_once(':').unwrap();
                (b.to_string(), s.parse().unwrap())
            })
            .collect()
    };
    println!(
        "| basis | window (s) | gait | rate (Hz) | seeds | modes | heel strikes left | right | mean abs offset (ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (basis, secs) in &candidates {
        for (kind, rate, seeds) in [
            (GaitKind::Normal, 100.0, normal.clone()),
            (GaitKind::Normal, 500.0, normal.clone()),
            (GaitKind::Hemiparetic, 100.0, hemi.clone()),
            (GaitKind::Hemiparetic, 500.0, hemi.clone()),
        ] {
            let (mut m, mut e) = ([0usize; 2], [0usize; 2]);
            let mut abs = Vec::new();
            let mut modes = Vec::new();
            let nseeds = seeds.clone().count();
            for seed in seeds {
                let w = walking::generate(&WalkingParams {
                    rate_hz: rate,
                    kind,
                    seed,
                    ..WalkingParams::default()
                })
                .unwrap();
                let b = Basis::parse(basis).unwrap();
                let cfg = NcdConfig {
                    basis: b,
                    window: Some(((secs * rate).round() as usize).max(b.len(12) + 2)),
                    ..NcdConfig::default()
                };
                let fit = match ncd::fit(&w.series, &cfg) {
                    Ok(f) => f,
                    Err(err) => {
                        modes.push(format!("{err}"));
                        continue;
                    }
                };
                modes.push(fit.mode_count.to_string());
                let ev = events::detect(&w.heel, &w.toe, 0.5);
                let tol = (50.0 * rate / 1000.0).round() as usize;
                let v = events::validate(
                    &ev,
                    &ncd::transitions(&fit.modes),
                    &[Kind::HeelStrike],
                    tol,
                    rate,
                );
                for g in &v.groups {
                    let s = usize::from(g.side == Side::Right);
                    m[s] += g.matched;
                    e[s] += g.events;
                    abs.extend(g.offsets_ms.iter().map(|x| x.abs()));
                }
            }
            let mean = abs.iter().sum::<f64>() / abs.len().max(1) as f64;
            println!(
                "| {basis} | {secs} | {} | {rate} | {nseeds} | {} | {}/{} | {}/{} | {mean:.1} |",
                kind.name(),
                modes.join(", "),
                m[0],
                e[0],
                m[1],
                e[1]
            );
        }
    }
}
