//! Benchmark behind the `## Gait` section of docs/benchmarks.md: fitting NCD on 30 s of
//! 12-channel walking at 500 Hz, and per-sample streaming classification latency, against
//! the Python reference (scripts/reference/gait_ncd.py: numpy EDMD, `hdbscan`, scikit-learn
//! LinearSVC) on the same file, settings and window bounds, one thread each, in one run.
//!
//!     cargo run --release -p dyad-gait --example gait_bench -- 5

use std::process::Command;
use std::time::Instant;

use dyad_gait::walking::{self, WalkingParams};
use dyad_gait::{NcdConfig, cli, ncd};

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn main() {
    let runs: usize = std::env::args().nth(1).map_or(5, |s| s.parse().unwrap());
    let w = walking::generate(&WalkingParams::default()).unwrap();
    let dir = std::env::temp_dir().join(format!("gait-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("walk.csv");
    std::fs::write(&csv, cli::walking_csv(&w).0).unwrap();
    let cfg = NcdConfig::default();
    let resolved = cfg.resolve(w.series.len(), 12, 500.0).unwrap();
    let mut rust = Vec::new();
    let mut modes = 0;
    let mut model = None;
    for _ in 0..runs {
        let t0 = Instant::now();
        let fit = ncd::fit(&w.series, &cfg).unwrap();
        rust.push(t0.elapsed().as_secs_f64());
        modes = fit.mode_count;
        model = Some(fit.model);
    }
    let model = model.unwrap();
    // Streaming: one push per sample, timed one by one, over the whole recording three times.
    let mut lat = Vec::new();
    for _ in 0..3 {
        let mut cl = model.classifier();
        let mut x = vec![0.0; 12];
        for i in 0..w.series.len() {
            for (v, c) in x.iter_mut().zip(&w.series.channels) {
                *v = c[i];
            }
            let t0 = Instant::now();
            let step = cl.push(&x).unwrap();
            lat.push(t0.elapsed().as_secs_f64() * 1e6);
            std::hint::black_box(step);
        }
    }
    lat.sort_by(f64::total_cmp);
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scripts/reference/gait_ncd.py"
    );
    let out = Command::new("python3")
        .arg(script)
        .arg(&csv)
        .arg("500")
        .arg(resolved.windows.len.to_string())
        .arg(resolved.windows.step.to_string())
        .arg(resolved.cluster.min_cluster_size.to_string())
        .arg(runs.to_string())
        .env("OPENBLAS_NUM_THREADS", "1")
        .env("OMP_NUM_THREADS", "1")
        .env("MKL_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let pyfit: Vec<f64> = serde_json::from_value(py["fit_s"].clone()).unwrap();
    let med = |v: &[f64]| {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        s[s.len() / 2]
    };
    let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "settings: window {} step {} windows {} min_cluster_size {}; {runs} runs each",
        resolved.windows.len,
        resolved.windows.step,
        resolved.windows.bounds(w.series.len()).len(),
        resolved.cluster.min_cluster_size
    );
    println!("| what | Rust (dyad-gait) | Python reference | ratio |");
    println!("|---|---|---|---|");
    println!(
        "| fit NCD, 30 s × 12 ch at 500 Hz: median (min) | {:.2} s ({:.2} s), {modes} modes | {:.2} s ({:.2} s), {} modes | {:.1}x |",
        med(&rust),
        min(&rust),
        med(&pyfit),
        min(&pyfit),
        py["modes"],
        med(&pyfit) / med(&rust)
    );
    let p = &py["stream_us"];
    println!(
        "| classify one sample: p50 / p99 / max | {:.2} / {:.2} / {:.1} µs | {:.2} / {:.2} / {:.1} µs | {:.1}x (p99) |",
        percentile(&lat, 50.0),
        percentile(&lat, 99.0),
        lat.last().unwrap(),
        p["p50"].as_f64().unwrap(),
        p["p99"].as_f64().unwrap(),
        p["max"].as_f64().unwrap(),
        p["p99"].as_f64().unwrap() / percentile(&lat, 99.0)
    );
    let _ = std::fs::remove_dir_all(&dir);
}
