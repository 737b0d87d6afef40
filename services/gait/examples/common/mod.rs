//! What the gait examples share: the generated walk of one seed with its ground-truth events,
//! the per-kind event statistics they print, the `seed=N` argument and the
//! `BASIS:WINDOW:SELECTION:MIN_CLUSTER_SIZE:MIN_SAMPLES[:RIDGE]` settings they take on the
//! command line. Each example uses part of it.
#![allow(dead_code)]

use dyad_gait::cluster::Selection;
use dyad_gait::events::{self, Event, Kind, Side, Validation};
use dyad_gait::walking::{self, GaitKind, Walking, WalkingParams};
use dyad_gait::{Basis, NcdConfig, Series, ncd, plot};

/// 30 s of generated walking (the generator's defaults but rate, gait and seed) and its
/// events (pressure thresholded at 0.5).
pub fn walk_at(rate_hz: f64, kind: GaitKind, seed: u64) -> (Walking, Vec<Event>) {
    let w = walking::generate(&WalkingParams {
        rate_hz,
        kind,
        seed,
        ..WalkingParams::default()
    })
    .unwrap();
    let ev = events::detect(&w.heel, &w.toe, 0.5);
    (w, ev)
}

/// Normal walking at 500 Hz, seed `seed`, and its events.
pub fn walk(seed: u64) -> (Walking, Vec<Event>) {
    walk_at(500.0, GaitKind::Normal, seed)
}

/// Events of `kinds` matched by the transitions of `modes` within `tol_ms`.
pub fn validate(
    w: &Walking,
    ev: &[Event],
    modes: &[usize],
    kinds: &[Kind],
    tol_ms: f64,
) -> Validation {
    let tol = (tol_ms * w.series.rate_hz / 1000.0).round() as usize;
    events::validate(ev, &ncd::transitions(modes), kinds, tol, w.series.rate_hz)
}

/// Absolute offsets (ms) of the matched events of `kind`, with matched and total counts.
fn kind_offsets(v: &Validation, kind: Kind) -> (usize, usize, Vec<f64>) {
    let g: Vec<_> = v.groups.iter().filter(|g| g.kind == kind).collect();
    let events: usize = g.iter().map(|g| g.events).sum();
    let matched: usize = g.iter().map(|g| g.matched).sum();
    let abs = g
        .iter()
        .flat_map(|g| g.offsets_ms.iter().map(|v| v.abs()))
        .collect();
    (matched, events, abs)
}

/// `matched/events, mean ms` for one kind of event.
pub fn stats(v: &Validation, kind: Kind) -> String {
    let (matched, events, abs) = kind_offsets(v, kind);
    if abs.is_empty() {
        return format!("{matched}/{events}");
    }
    let m = abs.iter().sum::<f64>() / abs.len() as f64;
    format!("{matched}/{events}, {m:.1} ms")
}

/// `matched/events, mean ± sd ms` for one kind of event.
pub fn stats_sd(v: &Validation, kind: Kind) -> String {
    let (matched, events, abs) = kind_offsets(v, kind);
    if abs.is_empty() {
        return format!("{matched}/{events}");
    }
    let m = abs.iter().sum::<f64>() / abs.len() as f64;
    let sd =
        (abs.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (abs.len().max(2) - 1) as f64).sqrt();
    format!("{matched}/{events}, {m:.1} ± {sd:.1} ms")
}

/// Whether every event of `kind` (on both sides) was matched.
pub fn matched_all(v: &Validation, kind: Kind) -> bool {
    v.groups
        .iter()
        .filter(|g| g.kind == kind)
        .all(|g| g.matched == g.events && g.events > 0)
}

/// The `seed=N` argument (default 1).
pub fn seed_arg(args: &[String]) -> u64 {
    args.iter()
        .find_map(|a| a.strip_prefix("seed=").map(|n| n.parse().unwrap()))
        .unwrap_or(1)
}

/// A fit's settings read from `BASIS:WINDOW:SELECTION:MIN_CLUSTER_SIZE:MIN_SAMPLES[:RIDGE]`
/// (`-` for a default; SELECTION is eom, leaf or count-N, the `count:N` of the CLI with a
/// dash since `:` separates the fields).
pub fn parse_setting(a: &str) -> NcdConfig {
    let p: Vec<&str> = a.split(':').collect();
    assert!(
        p.len() == 5 || p.len() == 6,
        "expected BASIS:WINDOW:SELECTION:MCS:MS[:RIDGE], got {a}"
    );
    let opt = |s: &str| -> Option<usize> { (s != "-").then(|| s.parse().unwrap()) };
    NcdConfig {
        basis: Basis::parse(p[0]).unwrap(),
        window: opt(p[1]),
        cluster_selection: Selection::parse(&p[2].replace('-', ":")).unwrap(),
        min_cluster_size: opt(p[3]),
        min_samples: opt(p[4]),
        regularization: p
            .get(5)
            .map_or(NcdConfig::default().regularization, |r| r.parse().unwrap()),
        ..NcdConfig::default()
    }
}

/// The settings among the arguments (those with a `:`; `seed=N`, `seeds=A-B` and flags are
/// not settings); with the flag `--symmetric`, every setting is mirror-symmetric
/// (`NcdConfig.symmetric`), with `--mirror-windows` it also clusters the windows' mirror
/// images (`NcdConfig.mirror_windows`).
pub fn settings(args: &[String]) -> Vec<NcdConfig> {
    let symmetric = args.iter().any(|a| a == "--symmetric");
    let mirror_windows = args.iter().any(|a| a == "--mirror-windows");
    args.iter()
        .filter(|a| a.contains(':') && !a.contains('='))
        .map(|a| NcdConfig {
            symmetric,
            mirror_windows,
            ..parse_setting(a)
        })
        .collect()
}

/// Where sample `i` falls in the right leg's cycle (0 at right heel strike, 1 at the next),
/// from the events; `None` before the first or after the last right heel strike.
pub fn right_cycle(ev: &[Event]) -> impl Fn(usize) -> Option<f64> + '_ {
    let rhs: Vec<usize> = ev
        .iter()
        .filter(|e| e.side == Side::Right && e.kind == Kind::HeelStrike)
        .map(|e| e.index)
        .collect();
    move |i| {
        let j = rhs.partition_point(|&h| h <= i);
        if j == 0 || j >= rhs.len() {
            return None;
        }
        Some((i - rhs[j - 1]) as f64 / (rhs[j] - rhs[j - 1]) as f64)
    }
}

/// Prints the mean position of the left heel strike and both toe-offs in the right leg's
/// cycle, as a list.
pub fn print_event_positions(ev: &[Event]) {
    let phase_of = right_cycle(ev);
    println!("Events, as % of the right leg's cycle (0 = right heel strike):");
    for (side, kind) in [
        (Side::Left, Kind::ToeOff),
        (Side::Left, Kind::HeelStrike),
        (Side::Right, Kind::ToeOff),
    ] {
        let p: Vec<f64> = ev
            .iter()
            .filter(|e| e.side == side && e.kind == kind)
            .filter_map(|e| phase_of(e.index))
            .collect();
        println!(
            "- {side:?} {kind:?}: {:.1} %",
            100.0 * p.iter().sum::<f64>() / p.len().max(1) as f64
        );
    }
}

/// Markdown table of where each transition type (from → to) of `modes` falls in the right
/// leg's cycle (circular mean and sd, %), the events it matched in `v`, after the events'
/// own mean positions.
pub fn describe_transitions(ev: &[Event], modes: &[usize], v: &Validation) {
    let phase_of = right_cycle(ev);
    print_event_positions(ev);
    println!("\n| transition (from → to) | count | mean % of the right cycle | sd | matched as |");
    println!("|---|---|---|---|---|");
    let tr = ncd::transitions(modes);
    let mut types: Vec<(usize, usize)> = tr.iter().map(|t| (t.from, t.to)).collect();
    types.sort_unstable();
    types.dedup();
    for ty in types {
        let p: Vec<f64> = tr
            .iter()
            .filter(|t| (t.from, t.to) == ty)
            .filter_map(|t| phase_of(t.index).map(|x| 100.0 * x))
            .collect();
        let count = tr.iter().filter(|t| (t.from, t.to) == ty).count();
        // Circular mean, so a transition near 0 % / 100 % is not averaged to 50 %.
        let (s, c) = p.iter().fold((0.0, 0.0), |(s, c), x| {
            let a = x / 100.0 * std::f64::consts::TAU;
            (s + a.sin(), c + a.cos())
        });
        let mean = (s.atan2(c) / std::f64::consts::TAU * 100.0).rem_euclid(100.0);
        let sd = if p.is_empty() {
            0.0
        } else {
            let d: Vec<f64> = p
                .iter()
                .map(|x| {
                    let e = (x - mean).rem_euclid(100.0);
                    if e > 50.0 { e - 100.0 } else { e }
                })
                .collect();
            (d.iter().map(|e| e * e).sum::<f64>() / d.len() as f64).sqrt()
        };
        let matched: Vec<String> = v
            .groups
            .iter()
            .filter(|g| g.transition == Some(ty))
            .map(|g| format!("{:?} {:?} ({}/{})", g.side, g.kind, g.matched, g.events))
            .collect();
        println!(
            "| {} → {} | {count} | {mean:.1} | {sd:.1} | {} |",
            ty.0,
            ty.1,
            matched.join(", ")
        );
    }
}

/// The first `seconds` of a series.
pub fn excerpt(s: &Series, seconds: f64) -> Series {
    let n = ((seconds * s.rate_hz) as usize).min(s.len());
    Series {
        rate_hz: s.rate_hz,
        names: s.names.clone(),
        channels: s.channels.iter().map(|c| c[..n].to_vec()).collect(),
    }
}

/// Writes `dir/name`: the first 6 s of `w` with the phases of `modes` shaded and ticks at the
/// ground-truth events of `kinds`.
pub fn save_plot(
    dir: &std::path::Path,
    name: &str,
    w: &Walking,
    modes: &[usize],
    title: &str,
    kinds: &[Kind],
) {
    let ex = excerpt(&w.series, 6.0);
    let n = ex.len();
    let marks: Vec<usize> = events::detect(&w.heel, &w.toe, 0.5)
        .iter()
        .filter(|e| kinds.contains(&e.kind) && e.index < n)
        .map(|e| e.index)
        .collect();
    let svg = plot::segmentation_svg(&ex, &modes[..n], &marks, title);
    std::fs::write(dir.join(name), svg).unwrap();
}
