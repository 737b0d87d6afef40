//! QADR scoring benchmark, side by side with two numpy baselines in one run.
//!
//! `cargo bench -p dyad-assessment --bench qadr` (release profile) builds a study's worth of
//! trials (1500 ball-in-bowl trials of 30 s at 20 Hz with lifted/green masks, plus 200
//! object-hit trials of 2 min at 200 Hz), writes it to a temporary directory, and then takes
//! turns (rounds) between: Rust on one thread and on every core; the batched numpy baseline
//! (`scripts/reference/qadr_numpy_batched.py --bench DIR`, whole study arrays, one FFT call
//! per axis and group); the per-trial numpy reference in the lab's style
//! (`scripts/reference/qadr_numpy.py --bench DIR`); and a read of the whole study from memory
//! on one thread and on every core (the bandwidth floor). Every side runs the same number of
//! times; each keeps its best run. numpy runs with one BLAS thread (its FFT is
//! single-threaded), so the headline compares one thread with one thread. The checksums of
//! energy@resonance must agree to 1e-9. Last it streams trials through ScoreTrials over
//! loopback gRPC. Prints a Markdown report with the load average before and after.
//! Environment: `QADR_BENCH_ROUNDS` (default 5), `QADR_BENCH_REPS` (runs per round of every
//! side, default 3), `QADR_BENCH_STREAM_TRIALS` (default 30000), `QADR_BENCH_SKIP_NUMPY=1`,
//! `QADR_BENCH_SKIP_PER_TRIAL=1` (keep the batched baseline, skip the slow per-trial one),
//! `QADR_BENCH_KEEP_STUDY=1` (leave the study files for `qadr_numpy_batched.py --compare`).

use std::io::Write as _;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use dyad_assessment::{Input, Method, Params};
use dyad_proto::assessment::v1 as pb;
use dyad_proto::common::v1::{Channel, TimeSeries};

/// Uniform [-1, 1) from splitmix64 (the same generator as the fixtures).
fn uniform(seed: u64, n: usize) -> Vec<f64> {
    (1..=n as u64)
        .map(|i| {
            let mut z = seed.wrapping_add(i.wrapping_mul(0x9E37_79B9_7F4A_7C15));
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64) * 2.0 - 1.0
        })
        .collect()
}

/// One trial's channels, borrowed from its group's buffer.
struct Trial<'a> {
    fx: &'a [f64],
    fy: &'a [f64],
    lifted: &'a [f64],
    green: &'a [f64],
}

/// One synthetic trial, `[fx, fy, lifted, green]`: a tone at the task frequency, a
/// target-reaching rhythm near 1 Hz, a random walk and noise; masks as runs.
fn trial(seed: u64, n: usize, fs: f64, f0: f64, masks: bool) -> [Vec<f64>; 4] {
    let ch = |s: u64, phase: f64| -> Vec<f64> {
        let noise = uniform(s, n);
        let steps = uniform(s ^ 0x5555, n);
        let mut walk = 0.0;
        (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                walk += steps[i];
                2.0 * (2.0 * std::f64::consts::PI * f0 * t + phase).sin()
                    + (2.0 * std::f64::consts::PI * 1.05 * t).sin()
                    + 0.05 * walk
                    + 0.3 * noise[i]
            })
            .collect()
    };
    let u = uniform(seed ^ 0xAAAA, n);
    let (mut lifted, mut green) = (vec![1.0; n], vec![0.0; n]);
    if masks {
        // Rest on the table for the first 1.5 s; the ball settles green in a few stretches.
        for (i, v) in lifted.iter_mut().enumerate().take((1.5 * fs) as usize) {
            *v = if i % 7 == 0 { 1.0 } else { 0.0 };
        }
        let mut i = 0;
        while i < n {
            let len = (u[i].abs() * 3.0 * fs) as usize + 1;
            if u[(i + 1) % n] > 0.4 {
                for g in green.iter_mut().skip(i).take(len) {
                    *g = 1.0;
                }
            }
            i += len + (2.0 * fs) as usize;
        }
    }
    [
        ch(seed, 0.0),
        ch(seed.wrapping_mul(31).wrapping_add(7), 1.1),
        lifted,
        green,
    ]
}

/// A group's trials in one buffer, `trials x [fx, fy, lifted, green] x samples` float64: the
/// layout of the study file the numpy reference loads into one array. The buffer asks the
/// kernel for transparent huge pages, which numpy does for its large arrays by default
/// (`numpy._core.multiarray._get_madvise_hugepage()`); with 4 KiB pages the page walks of a
/// 150 MB group, dear in a VM, would be charged to the Rust side only.
struct Study {
    map: memmap2::MmapMut,
    samples: usize,
    count: usize,
}

impl Study {
    fn new(trials: impl ExactSizeIterator<Item = [Vec<f64>; 4]>, samples: usize) -> Study {
        let count = trials.len();
        let mut map =
            memmap2::MmapMut::map_anon((count * 4 * samples).max(1) * 8).expect("study buffer");
        // Only a hint: without huge pages the benchmark still runs (the report says which).
        let _ = map.advise(memmap2::Advice::HugePage);
        let values: &mut [f64] = bytemuck::cast_slice_mut(&mut map[..]);
        for (t, channels) in trials.enumerate() {
            for (c, v) in channels.iter().enumerate() {
                let at = (t * 4 + c) * samples;
                values[at..at + samples].copy_from_slice(v);
            }
        }
        Study {
            map,
            samples,
            count,
        }
    }

    fn values(&self) -> &[f64] {
        bytemuck::cast_slice(&self.map[..])
    }

    fn trial(&self, i: usize) -> Trial<'_> {
        let n = self.samples;
        let v = &self.values()[i * 4 * n..(i + 1) * 4 * n];
        Trial {
            fx: &v[..n],
            fy: &v[n..2 * n],
            lifted: &v[2 * n..3 * n],
            green: &v[3 * n..],
        }
    }
}

/// This process's anonymous memory on transparent huge pages, in MiB (Linux; 0 elsewhere).
fn huge_page_mib() -> f64 {
    std::fs::read_to_string("/proc/self/smaps_rollup")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("AnonHugePages:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

struct Group {
    name: &'static str,
    rate: f64,
    f0: f64,
    window: f64,
    trials: Study,
}

fn study() -> Vec<Group> {
    let freqs = dyad_assessment::TASK_FREQUENCIES_HZ;
    let short = Study::new(
        (0..1500).map(|i| trial(1000 + i as u64, 600, 20.0, freqs[i % 4], true)),
        600,
    );
    let long = Study::new(
        (0..200).map(|i| trial(9000 + i as u64, 24_000, 200.0, 1.5, false)),
        24_000,
    );
    vec![
        Group {
            name: "ball-in-bowl 30 s @ 20 Hz",
            rate: 20.0,
            f0: 1.5,
            window: 0.6,
            trials: short,
        },
        Group {
            name: "object hit 2 min @ 200 Hz",
            rate: 200.0,
            f0: 1.5,
            window: 0.6,
            trials: long,
        },
    ]
}

/// Sums energy@resonance over the included trials `trials` of the group.
fn score_trials(g: &Group, trials: std::ops::Range<usize>, m: Method) -> f64 {
    let p = Params::resonant(g.f0, g.window);
    let mut sum = 0.0;
    for i in trials {
        let t = g.trials.trial(i);
        let x = Input {
            sample_rate_hz: g.rate,
            fx: t.fx,
            fy: t.fy,
            lifted: Some(t.lifted),
            green: Some(t.green),
        };
        let sc = dyad_assessment::score(&x, &p, m).expect("valid trial");
        if !sc.is_excluded() {
            sum += sc.energy_at_resonance.unwrap_or(0.0);
        }
    }
    sum
}

/// Worker threads that live through the whole benchmark, as a service's blocking pool does
/// (threads spawned per run would pay for fresh FFT buffers every time). Trials are handed
/// out a few at a time from a shared cursor, so a worker whose vCPU the host slows down
/// takes fewer of them instead of holding up the run (a fixed split waits for the slowest).
struct Pool<'a> {
    jobs: Vec<std::sync::mpsc::Sender<Job<'a>>>,
    done: std::sync::mpsc::Receiver<f64>,
}

/// A group to score with a method, and the cursor the workers share.
type Job<'a> = (&'a Group, Method, Arc<AtomicUsize>);

/// Trials a worker takes from the cursor at a time: enough to keep the cursor's cache line
/// quiet, few enough to even out the end of a run.
const POOL_CHUNK: usize = 4;

impl<'a> Pool<'a> {
    fn new(s: &'a std::thread::Scope<'a, '_>, threads: usize) -> Pool<'a> {
        let (done_tx, done) = std::sync::mpsc::channel();
        let jobs = (0..threads)
            .map(|_| {
                let (tx, rx) = std::sync::mpsc::channel::<Job<'a>>();
                let done_tx = done_tx.clone();
                s.spawn(move || {
                    while let Ok((g, m, cursor)) = rx.recv() {
                        let mut sum = 0.0;
                        loop {
                            let a = cursor.fetch_add(POOL_CHUNK, Ordering::Relaxed);
                            if a >= g.trials.count {
                                break;
                            }
                            let b = (a + POOL_CHUNK).min(g.trials.count);
                            sum += score_trials(g, a..b, m);
                        }
                        let _ = done_tx.send(sum);
                    }
                });
                tx
            })
            .collect();
        Pool { jobs, done }
    }

    /// Scores a group on all the workers; returns (seconds, checksum).
    fn score(&self, g: &'a Group, m: Method) -> (f64, f64) {
        let t0 = Instant::now();
        let cursor = Arc::new(AtomicUsize::new(0));
        let sent = self
            .jobs
            .iter()
            .filter(|tx| tx.send((g, m, cursor.clone())).is_ok())
            .count();
        let sum: f64 = (0..sent).filter_map(|_| self.done.recv().ok()).sum();
        (t0.elapsed().as_secs_f64(), sum)
    }
}

/// Best of `reps` runs (the machine is shared; the minimum is the least disturbed).
fn best(reps: usize, f: impl Fn() -> (f64, f64)) -> (f64, f64) {
    (0..reps)
        .map(|_| f())
        .fold((f64::MAX, 0.0), |a, b| if b.0 < a.0 { b } else { a })
}

fn write_study(dir: &std::path::Path, groups: &[Group]) -> std::io::Result<()> {
    let mut manifest = Vec::new();
    for (gi, g) in groups.iter().enumerate() {
        let file = format!("group{gi}.f64");
        let mut w = std::io::BufWriter::new(std::fs::File::create(dir.join(&file))?);
        for v in g.trials.values() {
            w.write_all(&v.to_le_bytes())?;
        }
        w.flush()?;
        manifest.push(serde_json::json!({
            "name": g.name, "file": file, "trials": g.trials.count, "samples": g.trials.samples,
            "rate_hz": g.rate, "task_frequency_hz": g.f0, "window_hz": g.window,
        }));
    }
    std::fs::write(
        dir.join("manifest.json"),
        serde_json::json!({ "groups": manifest }).to_string(),
    )
}

fn series(t: &Trial<'_>, rate: f64) -> TimeSeries {
    let c = |name: &str, unit: &str, v: &[f64]| Channel {
        name: name.into(),
        unit: unit.into(),
        values: v.to_vec(),
    };
    TimeSeries {
        sample_rate_hz: rate,
        start_time_s: 0.0,
        channels: vec![
            c("fx", "N", t.fx),
            c("fy", "N", t.fy),
            c("lifted", "1", t.lifted),
            c("green", "1", t.green),
        ],
    }
}

/// Streams `total` trials through ScoreTrials; returns (seconds, replies, scored ok).
async fn stream(
    url: String,
    reqs: Vec<pb::ScoreTrialRequest>,
    total: usize,
) -> anyhow::Result<(f64, usize, usize)> {
    let mut client = pb::assessment_client::AssessmentClient::connect(url)
        .await?
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20);
    let outbound = futures_util::stream::iter((0..total).map(move |i| {
        let mut r = reqs[i % reqs.len()].clone();
        r.request_id = i.to_string();
        r
    }));
    let t0 = Instant::now();
    let mut inbound = client.score_trials(outbound).await?.into_inner();
    let (mut n, mut ok) = (0, 0);
    while let Some(r) = inbound.message().await? {
        if r.index as usize != n {
            anyhow::bail!("reply {n} has index {}", r.index);
        }
        n += 1;
        if matches!(r.result, Some(pb::score_trials_response::Result::Score(_))) {
            ok += 1;
        }
    }
    Ok((t0.elapsed().as_secs_f64(), n, ok))
}

/// The numpy baselines, in the order of the report's columns.
const NUMPY_SCRIPTS: [(&str, &str); 2] = [
    ("batched", "qadr_numpy_batched.py"),
    ("per-trial", "qadr_numpy.py"),
];

/// Runs one numpy baseline on the study in `dir`, `reps` times, with one BLAS thread.
fn run_numpy(
    root: &str,
    script: &str,
    dir: &std::path::Path,
    reps: usize,
) -> anyhow::Result<serde_json::Value> {
    let mut cmd = std::process::Command::new("python3");
    cmd.arg(format!("{root}/scripts/reference/{script}"))
        .arg("--bench")
        .arg(dir)
        .arg("--repeat")
        .arg(reps.to_string());
    for var in ["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"] {
        cmd.env(var, "1");
    }
    let o = cmd.output()?;
    if !o.status.success() {
        anyhow::bail!("{script} failed: {}", String::from_utf8_lossy(&o.stderr));
    }
    Ok(serde_json::from_slice(&o.stdout)?)
}

/// Sum of every value, eight independent accumulators: a read of the buffer at the speed
/// memory delivers it (the floor any scoring of the study is bounded by).
fn read_sum(values: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let chunks = values.chunks_exact(8);
    let rest: f64 = chunks.remainder().iter().sum();
    for c in chunks {
        for l in 0..8 {
            acc[l] += c[l];
        }
    }
    acc.iter().sum::<f64>() + rest
}

/// Seconds to read every group's buffer once with `threads` threads, each a contiguous part.
fn read_study(groups: &[Group], threads: usize) -> f64 {
    let t0 = Instant::now();
    let mut total = 0.0;
    for g in groups {
        let v = g.trials.values();
        let part = v.len().div_ceil(threads.max(1)).max(1);
        total += std::thread::scope(|s| {
            let handles: Vec<_> = v
                .chunks(part)
                .map(|c| s.spawn(move || read_sum(c)))
                .collect();
            handles
                .into_iter()
                .filter_map(|h| h.join().ok())
                .sum::<f64>()
        });
    }
    std::hint::black_box(total);
    t0.elapsed().as_secs_f64()
}

/// The 1-, 5- and 15-minute load averages (Linux; "?" elsewhere).
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg").map_or_else(
        |_| "?".into(),
        |s| s.split_whitespace().take(3).collect::<Vec<_>>().join(", "),
    )
}

fn main() -> anyhow::Result<()> {
    // `cargo bench` passes `--bench`; nothing else is expected.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let env_count = |name: &str, default: usize| -> usize {
        std::env::var(name)
            .ok()
            .and_then(|v| v.parse().ok())
            .filter(|n| *n > 0)
            .unwrap_or(default)
    };
    let rounds = env_count("QADR_BENCH_ROUNDS", 5);
    let reps = env_count("QADR_BENCH_REPS", 3);
    let skip_numpy = std::env::var("QADR_BENCH_SKIP_NUMPY").is_ok();
    let skip_per_trial = std::env::var("QADR_BENCH_SKIP_PER_TRIAL").is_ok();
    let load_before = load_average();
    let started = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let started = format!("{:02}:{:02} UTC", started / 3600 % 24, started / 60 % 60);
    eprintln!("building the study...");
    let groups = study();
    let rust_huge_mib = huge_page_mib();
    let mut out = String::new();
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let dir = if skip_numpy {
        None
    } else {
        let dir = tempfile_dir()?;
        write_study(&dir, &groups)?;
        Some(dir)
    };
    let scripts: Vec<(&str, &str)> = NUMPY_SCRIPTS
        .iter()
        .copied()
        .filter(|(style, _)| !(skip_per_trial && *style == "per-trial"))
        .collect();

    // Every side takes its turn in each of `rounds` rounds, `reps` runs each, so all sample the
    // same states of a shared machine; each keeps its best (least disturbed) run.
    let runs = groups.len() * 2;
    let mut rust_all = vec![(f64::MAX, 0.0); runs];
    let mut rust_one = vec![(f64::MAX, 0.0); runs];
    // numpy[style][group * 2 + method]
    let mut numpy: Vec<Vec<Option<(f64, f64)>>> = vec![vec![None; runs]; NUMPY_SCRIPTS.len()];
    let mut numpy_version = String::new();
    let mut numpy_huge_mib = 0.0f64;
    let (mut read_one, mut read_all) = (f64::MAX, f64::MAX);
    std::thread::scope(|s| -> anyhow::Result<()> {
        let pool = Pool::new(s, cores);
        // Warm the FFT plans and buffers once, as a long-running service would be.
        for g in &groups {
            for m in [Method::Standard, Method::DynamicTasks] {
                pool.score(g, m);
                score_trials(g, 0..g.trials.count, m);
            }
        }
        for round in 0..rounds {
            eprintln!("round {} of {rounds}: Rust", round + 1);
            for (gi, g) in groups.iter().enumerate() {
                for (mi, m) in [Method::Standard, Method::DynamicTasks]
                    .into_iter()
                    .enumerate()
                {
                    let i = gi * 2 + mi;
                    let all = best(reps, || pool.score(g, m));
                    let one = best(reps, || {
                        let t0 = Instant::now();
                        let sum = score_trials(g, 0..g.trials.count, m);
                        (t0.elapsed().as_secs_f64(), sum)
                    });
                    if all.0 < rust_all[i].0 {
                        rust_all[i] = all;
                    }
                    if one.0 < rust_one[i].0 {
                        rust_one[i] = one;
                    }
                }
            }
            eprintln!("round {} of {rounds}: memory reads", round + 1);
            for _ in 0..reps {
                read_one = read_one.min(read_study(&groups, 1));
                read_all = read_all.min(read_study(&groups, cores));
            }
            let Some(dir) = &dir else { continue };
            for (si, (style, script)) in NUMPY_SCRIPTS.iter().enumerate() {
                if !scripts.iter().any(|(s, _)| s == style) {
                    continue;
                }
                eprintln!("round {} of {rounds}: numpy {style}", round + 1);
                let v = run_numpy(root, script, dir, reps)?;
                numpy_version = v["numpy"].as_str().unwrap_or("?").to_string();
                numpy_huge_mib = numpy_huge_mib.max(v["huge_page_mib"].as_f64().unwrap_or(0.0));
                for gi in 0..groups.len() {
                    for (mi, m) in [Method::Standard, Method::DynamicTasks]
                        .into_iter()
                        .enumerate()
                    {
                        let r = &v["groups"][gi][m.as_str()];
                        let (Some(sec), Some(sum)) =
                            (r["seconds"].as_f64(), r["checksum"].as_f64())
                        else {
                            anyhow::bail!("{script} printed no result for group {gi} {m}");
                        };
                        let i = gi * 2 + mi;
                        if numpy[si][i].is_none_or(|(best, _)| sec < best) {
                            numpy[si][i] = Some((sec, sum));
                        }
                    }
                }
            }
        }
        Ok(())
    })?;
    if let Some(dir) = &dir {
        if std::env::var("QADR_BENCH_KEEP_STUDY").is_ok() {
            eprintln!("study kept in {}", dir.display());
        } else {
            let _ = std::fs::remove_dir_all(dir);
        }
    }

    // Checksums: every side's sum of energy@resonance over each group agrees to 1e-9.
    for (gi, g) in groups.iter().enumerate() {
        for (mi, m) in [Method::Standard, Method::DynamicTasks]
            .into_iter()
            .enumerate()
        {
            let i = gi * 2 + mi;
            for (si, (style, _)) in NUMPY_SCRIPTS.iter().enumerate() {
                let Some((_, sum)) = numpy[si][i] else {
                    continue;
                };
                for rust_sum in [rust_all[i].1, rust_one[i].1] {
                    let rel = (sum - rust_sum).abs() / sum.abs().max(1e-300);
                    if rel > 1e-9 {
                        anyhow::bail!("{} {m}: checksum {rust_sum} vs numpy {style} {sum}", g.name);
                    }
                }
            }
        }
    }

    let ms = |x: f64| {
        if x.is_finite() {
            format!("{:.1}", x * 1e3)
        } else {
            "-".into()
        }
    };
    let ratio = |a: f64, b: f64| {
        if (a / b).is_finite() {
            format!("{:.1}x", a / b)
        } else {
            "-".into()
        }
    };
    let np_secs = |si: usize, i: usize| numpy[si][i].map_or(f64::NAN, |x| x.0);
    let study_bytes: usize = groups.iter().map(|g| g.trials.values().len() * 8).sum();
    let (bw_one, bw_all) = (
        study_bytes as f64 / read_one / 1e9,
        study_bytes as f64 / read_all / 1e9,
    );

    out += "### Scoring a study, one thread against one thread (one run)\n\n";
    out += &format!(
        "Started at {started}; load average (1, 5, 15 min) {load_before} \
         before the run and {} after it, on {cores} cores. {rounds} rounds; in each, every \
         side runs {reps} times: Rust on one thread and on all {cores} cores (workers take \
         trials from a shared queue, four at a time), the batched numpy baseline \
         (`qadr_numpy_batched.py`), the per-trial numpy reference in the lab's style \
         (`qadr_numpy.py`), and a read of the whole study from memory. numpy {numpy_version} \
         runs with one BLAS thread (its FFT is single-threaded). Each column is the best of \
         its {} runs: taking turns, all sides sample the same states of the machine. Both \
         languages hold each group in one float64 buffer (trials x [fx, fy, lifted, green] x \
         samples) on transparent huge pages, as numpy does for large arrays by default: \
         {rust_huge_mib:.0} MiB of the Rust process's study and {numpy_huge_mib:.0} MiB of \
         numpy's were on huge pages.\n\n",
        load_average(),
        rounds * reps,
    );
    out += "| trials | method | Rust, 1 thread (ms) | numpy batched, 1 thread (ms) | numpy per-trial, 1 thread (ms) | Rust vs batched numpy | Rust vs per-trial numpy |\n|---|---|---:|---:|---:|---:|---:|\n";
    // (Rust all cores, Rust one thread, numpy batched, numpy per-trial) per method.
    let mut totals = [(0.0, 0.0, 0.0, 0.0); 2];
    for (gi, g) in groups.iter().enumerate() {
        for (mi, m) in [Method::Standard, Method::DynamicTasks]
            .into_iter()
            .enumerate()
        {
            let i = gi * 2 + mi;
            let (nb, nt) = (np_secs(0, i), np_secs(1, i));
            let t = &mut totals[mi];
            t.0 += rust_all[i].0;
            t.1 += rust_one[i].0;
            t.2 += nb;
            t.3 += nt;
            out += &format!(
                "| {} x {} | {m} | {} | {} | {} | {} | {} |\n",
                g.trials.count,
                g.name,
                ms(rust_one[i].0),
                ms(nb),
                ms(nt),
                ratio(nb, rust_one[i].0),
                ratio(nt, rust_one[i].0),
            );
        }
    }
    for (mi, m) in [Method::Standard, Method::DynamicTasks]
        .into_iter()
        .enumerate()
    {
        let (_, ro, nb, nt) = totals[mi];
        out += &format!(
            "| **whole study (1700 trials)** | {m} | **{}** | {} | {} | **{}** | **{}** |\n",
            ms(ro),
            ms(nb),
            ms(nt),
            ratio(nb, ro),
            ratio(nt, ro),
        );
    }
    out += if skip_numpy {
        "\nnumpy skipped (QADR_BENCH_SKIP_NUMPY).\n\n"
    } else {
        "\nThe checksums (sum of energy@resonance over each group) of Rust and of every numpy \
         side that ran agree to 1e-9.\n\n"
    };

    out += &format!(
        "### The same study on all {cores} cores (Rust) against one numpy thread\n\n\
         numpy has no parallel FFT; a numpy user would need processes to use more cores. \
         Rust's all-cores time against the batched baseline:\n\n\
         | method | Rust, all cores (ms) | Rust, 1 thread (ms) | numpy batched, 1 thread (ms) | Rust all cores vs batched numpy | all cores vs 1 thread |\n\
         |---|---:|---:|---:|---:|---:|\n"
    );
    for (mi, m) in [Method::Standard, Method::DynamicTasks]
        .into_iter()
        .enumerate()
    {
        let (ra, ro, nb, _) = totals[mi];
        out += &format!(
            "| {m} | {} | {} | {} | {} | {} |\n",
            ms(ra),
            ms(ro),
            ms(nb),
            ratio(nb, ra),
            ratio(ro, ra),
        );
    }

    out += &format!(
        "\n### Distance from the memory-bandwidth floor\n\n\
         Reading the whole study once ({:.0} MB, both groups, a sum with eight accumulators) \
         took at best {} ms on one thread ({bw_one:.1} GB/s) and {} ms on {cores} threads \
         ({bw_all:.1} GB/s), in the same rounds. No scoring of the study can be faster than \
         that read; the ratio is how far above it each side is.\n\n\
         | method | Rust, 1 thread / floor | Rust, all cores / floor | numpy batched / floor (1 thread) |\n\
         |---|---:|---:|---:|\n",
        study_bytes as f64 / 1e6,
        ms(read_one),
        ms(read_all),
    );
    for (mi, m) in [Method::Standard, Method::DynamicTasks]
        .into_iter()
        .enumerate()
    {
        let (ra, ro, nb, _) = totals[mi];
        out += &format!(
            "| {m} | {} | {} | {} |\n",
            ratio(ro, read_one),
            ratio(ra, read_all),
            ratio(nb, read_one),
        );
    }
    out += "\n";

    // Streaming over loopback gRPC.
    let total: usize = std::env::var("QADR_BENCH_STREAM_TRIALS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(30_000);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let short = &groups[0];
    let reqs = |omit: bool, m: pb::Method| -> Vec<pb::ScoreTrialRequest> {
        (0..64)
            .map(|i| pb::ScoreTrialRequest {
                source: Some(pb::score_trial_request::Source::Series(series(
                    &short.trials.trial(i),
                    short.rate,
                ))),
                task_frequency_hz: dyad_assessment::TASK_FREQUENCIES_HZ[i % 4],
                window_hz: 0.6,
                method: m as i32,
                omit_spectrum: omit,
                ..Default::default()
            })
            .collect()
    };
    out += &format!(
        "### ScoreTrials streaming over loopback gRPC\n\n{total} trials of 30 s at 20 Hz (fx, fy, lifted, green: 4 x 600 samples, about 19 KB per request) streamed by one client in the same process; server and client share the {cores} cores.\n\n| method | reply | seconds | trials/s |\n|---|---|---:|---:|\n"
    );
    let results = rt.block_on(async {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let addr = listener.local_addr()?;
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(async move {
            dyad_assessment::serve(
                listener,
                &dyad_assessment::Config::default(),
                &dyad_kit::server::Limits::default(),
                async {
                    let _ = stopped.await;
                },
            )
            .await
        });
        let url = format!("http://{addr}");
        // Warm-up.
        stream(url.clone(), reqs(true, pb::Method::Standard), 2000).await?;
        let mut res = Vec::new();
        for (m, omit) in [
            (pb::Method::Standard, true),
            (pb::Method::Standard, false),
            (pb::Method::Dynamictasks, false),
        ] {
            let (secs, n, ok) = stream(url.clone(), reqs(omit, m), total).await?;
            if n != total || ok != total {
                anyhow::bail!("streamed {total}, got {n} replies, {ok} scores");
            }
            res.push((m, omit, secs));
        }
        let _ = stop.send(());
        server.await??;
        anyhow::Ok(res)
    })?;
    for (m, omit, secs) in results {
        out += &format!(
            "| {} | {} | {:.2} | **{:.0}** |\n",
            if m == pb::Method::Standard {
                "standard"
            } else {
                "dynamictasks"
            },
            if omit {
                "metrics only (omit_spectrum)"
            } else {
                "metrics + spectrum"
            },
            secs,
            total as f64 / secs
        );
    }
    println!("{out}");
    Ok(())
}

/// A fresh temporary directory (std only: the bench has no tempfile dependency).
fn tempfile_dir() -> std::io::Result<std::path::PathBuf> {
    let d = std::env::temp_dir().join(format!("qadr-bench-{}", std::process::id()));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}
