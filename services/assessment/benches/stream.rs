//! Streaming QADR latency (issue 13): time per update of the incremental estimator (push a
//! hop of samples, read the window's metrics) against the batch method run on each window
//! (what a client without the estimator would do) and a numpy reference doing the same per
//! window (`scripts/reference/stream_numpy.py`), one thread each, the same updates on each
//! side, in one run.
//!
//! `cargo bench -p dyad-assessment --bench stream` (env `STREAM_BENCH_UPDATES`, default
//! 20000 updates per case). Prints a Markdown table.

use std::time::Instant;

use dyad_assessment::stream::{Estimator, StreamConfig};
use dyad_assessment::{Input, Method, Params, score};

/// A force recording: a rhythm at the task frequency, a second one, noise, an offset, and
/// rests with the arm down (3 s of every 17).
fn recording(n: usize, fs: f64, f0: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut s = 0xBE7Cu64;
    let mut noise = move || {
        s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = s;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let tau = std::f64::consts::TAU;
    let (mut fx, mut fy, mut lifted) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..n {
        let t = i as f64 / fs;
        fx.push(3.0 + 2.0 * (tau * f0 * t).sin() + 0.7 * (tau * 0.8 * t).sin() + noise());
        fy.push(-2.0 + (tau * f0 * t + 0.4).cos() + 0.5 * noise());
        lifted.push(if t % 17.0 < 3.0 { 0.0 } else { 1.0 });
    }
    (fx, fy, lifted)
}

/// (p50, p99, max) in microseconds.
fn quantiles(mut us: Vec<f64>) -> (f64, f64, f64) {
    us.sort_by(f64::total_cmp);
    let q = |p: f64| us[((us.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.99), us[us.len() - 1])
}

struct Case {
    name: &'static str,
    fs: f64,
    window: usize,
    hop: usize,
    f0: f64,
}

fn main() -> anyhow::Result<()> {
    let updates: usize = std::env::var("STREAM_BENCH_UPDATES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let cases = [
        Case {
            name: "ball-in-bowl rate: 20 Hz, 5 s window, hop 1 (20 updates/s)",
            fs: 20.0,
            window: 100,
            hop: 1,
            f0: 1.5,
        },
        Case {
            name: "device loop: 1 kHz, 5 s window, hop 50 (20 updates/s)",
            fs: 1000.0,
            window: 5000,
            hop: 50,
            f0: 1.5,
        },
        Case {
            name: "device loop: 1 kHz, 10 s window, hop 50 (20 updates/s)",
            fs: 1000.0,
            window: 10_000,
            hop: 50,
            f0: 2.5,
        },
    ];
    let dir = tempfile::tempdir()?;
    println!(
        "| case | updates | Rust streaming p50 / p99 / max (us) | Rust batch per window p50 / p99 / max (us) | numpy per window p50 / p99 / max (us) | largest streaming-batch difference |"
    );
    println!("|---|---|---|---|---|---|");
    for c in &cases {
        let n = c.window + (updates - 1) * c.hop;
        let (fx, fy, lifted) = recording(n, c.fs, c.f0);
        let params = Params::resonant(c.f0, 0.6);
        let cfg = StreamConfig {
            sample_rate_hz: c.fs,
            window_samples: c.window,
            hop_samples: c.hop,
            params,
        };
        // Streaming: the first window fills untimed; then each update is timed from its
        // hop's first sample to its metrics.
        let mut e = Estimator::new(cfg)?;
        let mut stream_e = Vec::with_capacity(updates);
        for i in 0..c.window - 1 {
            std::hint::black_box(e.push(fx[i], fy[i], lifted[i] == 1.0));
        }
        let mut stream_us = Vec::with_capacity(updates);
        let mut i = c.window - 1;
        while i < n {
            let end = if stream_e.is_empty() {
                i + 1
            } else {
                i + c.hop
            };
            let t0 = Instant::now();
            let mut last = None;
            for j in i..end {
                if let Some(u) = e.push(fx[j], fy[j], lifted[j] == 1.0) {
                    last = Some(u);
                }
            }
            let el = t0.elapsed().as_secs_f64() * 1e6;
            let u = last.ok_or_else(|| anyhow::anyhow!("no update at sample {end}"))?;
            stream_us.push(el);
            stream_e.push(u.energy_at_resonance.unwrap_or(0.0));
            i = end;
        }
        // Batch on each window.
        let mut batch_us = Vec::with_capacity(updates);
        let mut max_diff = 0.0f64;
        for (k, se) in stream_e.iter().enumerate() {
            let (a, b) = (k * c.hop, k * c.hop + c.window);
            let t0 = Instant::now();
            let s = score(
                &Input {
                    sample_rate_hz: c.fs,
                    fx: &fx[a..b],
                    fy: &fy[a..b],
                    lifted: Some(&lifted[a..b]),
                    green: None,
                },
                &params,
                Method::Standard,
            )?;
            batch_us.push(t0.elapsed().as_secs_f64() * 1e6);
            max_diff = max_diff.max((s.energy_at_resonance.unwrap_or(0.0) - se).abs());
        }
        // numpy on the same windows.
        let path = dir.path().join("stream.f64");
        let bytes: Vec<u8> = fx
            .iter()
            .chain(&fy)
            .chain(&lifted)
            .flat_map(|v| v.to_le_bytes())
            .collect();
        std::fs::write(&path, bytes)?;
        let mut cmd = std::process::Command::new("python3");
        cmd.arg(format!("{root}/scripts/reference/stream_numpy.py"))
            .arg(&path)
            .args([
                c.fs.to_string(),
                c.window.to_string(),
                c.hop.to_string(),
                c.f0.to_string(),
                "0.6".into(),
            ]);
        for var in ["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"] {
            cmd.env(var, "1");
        }
        let o = cmd.output()?;
        if !o.status.success() {
            anyhow::bail!(
                "stream_numpy.py failed: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        let v: serde_json::Value = serde_json::from_slice(&o.stdout)?;
        let np_us: Vec<f64> = v["us"]
            .as_array()
            .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
            .unwrap_or_default();
        let np_e: Vec<f64> = v["energy_at_resonance"]
            .as_array()
            .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
            .unwrap_or_default();
        if np_e.len() != stream_e.len() {
            anyhow::bail!("numpy gave {} updates, Rust {}", np_e.len(), stream_e.len());
        }
        let np_diff = np_e
            .iter()
            .zip(&stream_e)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f64, f64::max);
        let f = |(a, b, m): (f64, f64, f64)| format!("{a:.2} / {b:.2} / {m:.1}");
        println!(
            "| {} | {} | {} | {} | {} | {:.1e} (batch), {:.1e} (numpy) |",
            c.name,
            stream_us.len(),
            f(quantiles(stream_us)),
            f(quantiles(batch_us)),
            f(quantiles(np_us)),
            max_diff,
            np_diff
        );
    }
    println!(
        "\nload average: {}",
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
    );
    Ok(())
}
