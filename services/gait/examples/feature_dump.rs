//! Writes the standardized window-operator features NCD clusters (issue 11), for a look at the
//! condensed tree outside the fit (scripts/reference/gait_halves.py): for one setting and
//! seed, DIR/features-SEED.f64 (windows by features, row-major little-endian f64) and
//! DIR/features-SEED.json (rows, columns, window bounds, where each window's centre falls in
//! the right leg's cycle, the events). The cycle positions come from the ground truth and are
//! for reading the clusters only; nothing here feeds back into a fit.
//!
//!     cargo run --release -p dyad-gait --example feature_dump -- DIR seeds=A-B SETTING
//!
//! SETTING is BASIS:WINDOW:SELECTION:MIN_CLUSTER_SIZE:MIN_SAMPLES[:RIDGE] (the selection and
//! HDBSCAN fields are not used here).
mod common;

use std::io::Write;

use dyad_gait::ncd;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let dir = std::path::PathBuf::from(&args[0]);
    std::fs::create_dir_all(&dir).unwrap();
    let (a, b) = args
        .iter()
        .find_map(|a| a.strip_prefix("seeds="))
        .map_or(("1", "1"), |s| s.split_once('-').unwrap_or((s, s)));
    let cfg = common::settings(&args)
        .into_iter()
        .next()
        .expect("a setting");
    for seed in a.parse::<u64>().unwrap()..=b.parse().unwrap() {
        let (w, ev) = common::walk(seed);
        let (f, bounds) = ncd::clustering_features(&w.series, &cfg).unwrap();
        let mut out = std::io::BufWriter::new(
            std::fs::File::create(dir.join(format!("features-{seed}.f64"))).unwrap(),
        );
        for i in 0..f.nrows() {
            for v in f.row(i).iter() {
                out.write_all(&v.to_le_bytes()).unwrap();
            }
        }
        out.flush().unwrap();
        let phase_of = common::right_cycle(&ev);
        let centre: Vec<Option<f64>> = bounds.iter().map(|&(s, e)| phase_of((s + e) / 2)).collect();
        let meta = serde_json::json!({
            "seed": seed,
            "rows": f.nrows(),
            "cols": f.ncols(),
            "bounds": bounds,
            "right_cycle": centre,
            "events": ev,
        });
        std::fs::write(dir.join(format!("features-{seed}.json")), meta.to_string()).unwrap();
        println!(
            "seed {seed}: {} windows x {} features",
            f.nrows(),
            f.ncols()
        );
    }
}
