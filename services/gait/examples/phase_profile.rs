//! Where the window operators of generated walking are dense and where they change (issue 11,
//! 6 phases): for one basis and window, each window's core distance (distance to its k-th
//! nearest window in the standardized operator features, k = min_cluster_size, what HDBSCAN's
//! density is built from), averaged in 2 % bins of the right leg's gait cycle (0 = right heel
//! strike). Dense stretches separated by high core distances are what HDBSCAN can split.
//!
//!     cargo run --release -p dyad-gait --example phase_profile -- [BASIS WINDOW [RIDGE]]
mod common;

use dyad_gait::{Basis, NcdConfig, cluster, ncd};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let basis = args.first().map_or("linear", |s| s.as_str());
    let window: usize = args.get(1).map_or(40, |s| s.parse().unwrap());
    let (w, ev) = common::walk(1);
    let cfg = NcdConfig {
        basis: Basis::parse(basis).unwrap(),
        window: Some(window),
        regularization: args.get(2).map_or(1e-3, |s| s.parse().unwrap()),
        ..NcdConfig::default()
    };
    let (f, bounds) = ncd::clustering_features(&w.series, &cfg).unwrap();
    let d = cluster::distance_matrix(&f);
    let k = (bounds.len() / 100).max(5);
    let core: Vec<f64> = d
        .iter()
        .map(|row| {
            let mut r: Vec<f32> = row.clone();
            r.sort_by(|a, b| a.partial_cmp(b).unwrap());
            r[k] as f64
        })
        .collect();
    let phase_of = common::right_cycle(&ev);
    common::print_event_positions(&ev);
    let bins = 50;
    let mut sum = vec![0.0; bins];
    let mut cnt = vec![0usize; bins];
    let mut step = vec![0.0; bins];
    for (wi, &(s, e)) in bounds.iter().enumerate() {
        let c = (s + e) / 2;
        if let Some(p) = phase_of(c) {
            let b = ((p * bins as f64) as usize).min(bins - 1);
            sum[b] += core[wi];
            cnt[b] += 1;
            if wi + 1 < bounds.len() {
                step[b] += d[wi][wi + 1] as f64;
            }
        }
    }
    println!("{basis}/{window}: k = {k}");
    println!("| % cycle | core distance | step to the next window |");
    for b in 0..bins {
        let n = cnt[b].max(1) as f64;
        let bar = "#".repeat((sum[b] / n * 4.0).min(60.0) as usize);
        println!(
            "| {:>3} | {:6.2} | {:6.2} | {bar}",
            2 * b,
            sum[b] / n,
            step[b] / n
        );
    }
}
