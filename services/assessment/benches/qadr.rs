//! QADR scoring benchmark, side by side with the numpy reference in one run.
//!
//! `cargo bench -p dyad-assessment --bench qadr` (release profile) builds a study's worth of
//! trials (1500 ball-in-bowl trials of 30 s at 20 Hz with lifted/green masks, plus 200
//! object-hit trials of 2 min at 200 Hz), scores them with both methods on one thread and on
//! every core, writes the same data to a temporary directory and times
//! `python3 scripts/reference/qadr_numpy.py --bench DIR` on it (the checksums of
//! energy@resonance must agree), then streams trials through ScoreTrials over loopback gRPC.
//! Rust and numpy take turns (rounds), so both sample the same states of a shared machine.
//! Prints a Markdown report. Environment: `QADR_BENCH_ROUNDS` (default 5), `QADR_BENCH_REPS`
//! (Rust runs per round and mode, default 5), `QADR_BENCH_NUMPY_REPS` (numpy runs per round,
//! default 2), `QADR_BENCH_STREAM_TRIALS` (default 30000), `QADR_BENCH_SKIP_NUMPY=1`.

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
    let reps = env_count("QADR_BENCH_REPS", 5);
    let np_reps = env_count("QADR_BENCH_NUMPY_REPS", 2);
    let skip_numpy = std::env::var("QADR_BENCH_SKIP_NUMPY").is_ok();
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

    // Rust and numpy take turns, `rounds` times, so both sample the same states of a shared
    // machine; each keeps its best (least disturbed) run over all rounds.
    let runs = groups.len() * 2;
    let mut rust_all = vec![(f64::MAX, 0.0); runs];
    let mut rust_one = vec![(f64::MAX, 0.0); runs];
    let mut numpy: Vec<Option<(f64, f64)>> = vec![None; runs];
    let mut numpy_version = String::new();
    let mut numpy_huge_mib = 0.0;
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
            let Some(dir) = &dir else { continue };
            eprintln!("round {} of {rounds}: numpy", round + 1);
            let o = std::process::Command::new("python3")
                .arg(format!("{root}/scripts/reference/qadr_numpy.py"))
                .arg("--bench")
                .arg(dir)
                .arg("--repeat")
                .arg(np_reps.to_string())
                .output()?;
            if !o.status.success() {
                anyhow::bail!(
                    "numpy reference failed: {}",
                    String::from_utf8_lossy(&o.stderr)
                );
            }
            let v: serde_json::Value = serde_json::from_slice(&o.stdout)?;
            numpy_version = v["numpy"].as_str().unwrap_or("?").to_string();
            numpy_huge_mib = v["huge_page_mib"].as_f64().unwrap_or(0.0);
            for gi in 0..groups.len() {
                for (mi, m) in [Method::Standard, Method::DynamicTasks]
                    .into_iter()
                    .enumerate()
                {
                    let r = &v["groups"][gi][m.as_str()];
                    let (Some(sec), Some(sum)) = (r["seconds"].as_f64(), r["checksum"].as_f64())
                    else {
                        anyhow::bail!("numpy reference printed no result for group {gi} {m}");
                    };
                    let i = gi * 2 + mi;
                    if numpy[i].is_none_or(|(best, _)| sec < best) {
                        numpy[i] = Some((sec, sum));
                    }
                }
            }
        }
        Ok(())
    })?;
    if let Some(dir) = &dir {
        let _ = std::fs::remove_dir_all(dir);
    }

    out += "### Scoring a study: Rust vs the numpy reference (one run)\n\n";
    out += &format!(
        "{rounds} rounds; in each, Rust scores every group {reps} times on all {cores} cores \
         (workers take trials from a shared queue, four at a time) and {reps} times on one thread, then the numpy reference \
         (numpy {numpy_version}, one thread: its FFT is single-threaded) scores the same data \
         {np_reps} times. Each column is the best run over all rounds: taking turns, both sample \
         the same states of a shared machine, and the best run is the least disturbed. Both \
         hold each group in one float64 buffer (trials x [fx, fy, lifted, green] x samples) on \
         transparent huge pages, as numpy does for large arrays by default: {:.0} MiB of the \
         Rust process's study and {:.0} MiB of numpy's were on huge pages.\n\n",
        rust_huge_mib, numpy_huge_mib
    );
    out += "| trials | method | Rust, all cores (ms) | Rust, 1 thread (ms) | numpy, 1 thread (ms) | speed-up, all cores | speed-up, 1 thread |\n|---|---|---:|---:|---:|---:|---:|\n";
    // (Rust all cores, Rust one thread, numpy) per method.
    let mut totals = [(0.0, 0.0, 0.0); 2];
    let ms = |x: f64| format!("{:.1}", x * 1e3);
    for (gi, g) in groups.iter().enumerate() {
        for (mi, m) in [Method::Standard, Method::DynamicTasks]
            .into_iter()
            .enumerate()
        {
            let i = gi * 2 + mi;
            let (all, one) = (rust_all[i], rust_one[i]);
            if let Some((_, sum)) = numpy[i] {
                for rust_sum in [all.1, one.1] {
                    let rel = (sum - rust_sum).abs() / sum.abs().max(1e-300);
                    if rel > 1e-9 {
                        anyhow::bail!("{} {m}: checksum {rust_sum} vs numpy {sum}", g.name);
                    }
                }
            }
            let nw = numpy[i].map_or(f64::NAN, |x| x.0);
            let t = &mut totals[mi];
            t.0 += all.0;
            t.1 += one.0;
            t.2 += nw;
            out += &format!(
                "| {} x {} | {m} | {} | {} | {} | {:.1}x | {:.1}x |\n",
                g.trials.count,
                g.name,
                ms(all.0),
                ms(one.0),
                ms(nw),
                nw / all.0,
                nw / one.0,
            );
        }
    }
    for (mi, m) in [Method::Standard, Method::DynamicTasks]
        .into_iter()
        .enumerate()
    {
        let (ra, ro, nw) = totals[mi];
        out += &format!(
            "| **whole study (1700 trials)** | {m} | **{}** | **{}** | {} | **{:.1}x** | **{:.1}x** |\n",
            ms(ra),
            ms(ro),
            ms(nw),
            nw / ra,
            nw / ro
        );
    }
    out += if skip_numpy {
        "\nnumpy skipped (QADR_BENCH_SKIP_NUMPY).\n\n"
    } else {
        "\nThe checksums (sum of energy@resonance over each group) of Rust and numpy agree to 1e-9.\n\n"
    };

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
