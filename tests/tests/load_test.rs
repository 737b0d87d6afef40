//! Load test (issue 14; docs/benchmarks.md, "Load test (issue 14)"); not in the default
//! suite. Run it as `scripts/bench/load_test.sh` (a release build, four runs: records on
//! SQLite and on PostgreSQL, one and two assessment replicas).
//!
//! One platform in this process (every service on its own loopback port, real gRPC), then,
//! all at once and bounded in count:
//! - `LOAD_SESSIONS` (default 50) clinic sessions of the chapter 3 protocol, visit 1 (80
//!   trials of 30 s each), started together through the gateway's RunSession;
//! - one sustained ScoreStream stream against assessment, paced in real time (1000 Hz
//!   samples in chunks of 50, so 20 updates a second) for as long as the sessions run;
//! - h2load on grpc.health.v1.Health/Check at the gateway, once the sessions are under way;
//! - `perf record` of this process for `LOAD_PROFILE_S` seconds (default 15) mid-run, when
//!   perf is installed, the samples then summed per crate (the bottleneck).
//!
//! Reported: trials stored per second, the time from one stored trial to the next within a
//! session (p50, p99), ScoreStream update latency (chunk sent to update received), peak RSS
//! (VmHWM of the process, services and load clients together), CPU time over wall time,
//! errors (anything but RESOURCE_EXHAUSTED, which would be deliberate shedding, and is counted
//! apart). The environment: `LOAD_REPLICAS` (assessment replicas, default 1),
//! `DYAD_TEST_PG_URL` (records on a fresh database there, else SQLite).

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use dyad_proto::assessment::v1 as apb;
use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{Group, Side};
use dyad_tests::{Harness, clinician};
use tokio_stream::StreamExt as _;

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn pct(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

/// A line of /proc/self/status, in kB.
fn status_kb(key: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .unwrap_or_default()
        .lines()
        .find(|l| l.starts_with(key))
        .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        .unwrap_or(0)
}

/// User plus system CPU time of this process, s.
fn cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // The fields after the command's closing parenthesis, from field 3 (state); utime and
    // stime are fields 14 and 15. Some fields can be negative (tpgid -1), so index the
    // fields themselves, not only those that parse.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let field = |n: usize| {
        f.get(n - 3)
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0)
    };
    (field(14) + field(15)) as f64 / 100.0
}

/// On-CPU and runnable-but-waiting time of this process's live threads, s
/// (/proc/self/task/*/schedstat): the wait is time lost to other processes on the machine.
fn sched_s() -> (f64, f64) {
    let mut run = 0u64;
    let mut wait = 0u64;
    if let Ok(tasks) = std::fs::read_dir("/proc/self/task") {
        for t in tasks.flatten() {
            let text = std::fs::read_to_string(t.path().join("schedstat")).unwrap_or_default();
            let f: Vec<u64> = text
                .split_whitespace()
                .filter_map(|v| v.parse().ok())
                .collect();
            run += f.first().copied().unwrap_or(0);
            wait += f.get(1).copied().unwrap_or(0);
        }
    }
    (run as f64 / 1e9, wait as f64 / 1e9)
}

#[derive(Default)]
struct Errors {
    shed: AtomicU64,
    other: AtomicU64,
}

impl Errors {
    fn count(&self, what: &str, s: &tonic::Status) {
        if s.code() == tonic::Code::ResourceExhausted {
            self.shed.fetch_add(1, Ordering::Relaxed);
        } else {
            self.other.fetch_add(1, Ordering::Relaxed);
            eprintln!("error: {what}: {:?} {}", s.code(), s.message());
        }
    }
}

/// One session: enrol, RunSession, the gaps between stored trials (s).
async fn session(
    mut c: pb::clinic_client::ClinicClient<tonic::transport::Channel>,
    i: usize,
    errors: Arc<Errors>,
) -> (u32, Vec<f64>, f64) {
    let id = format!("L{i:02}");
    if let Err(s) = c
        .enrol_participant(clinician().request(pb::EnrolParticipantRequest {
            participant_id: id.clone(),
            code: format!("C-{id}"),
            group: Group::Stroke as i32,
            age: 60,
            sex: String::new(),
            dominant_hand: Side::Right as i32,
            affected_side: Side::Left as i32,
            years_since_stroke: 2.0,
            ue_fma_total: 20 + i as u32 % 40,
        }))
        .await
    {
        errors.count("EnrolParticipant", &s);
        return (0, Vec::new(), 0.0);
    }
    let start = Instant::now();
    let mut gaps = Vec::new();
    let mut stored = 0;
    let mut last = start;
    let s = c
        .run_session(clinician().request(pb::RunSessionRequest {
            session_id: format!("S-{id}"),
            participant_id: id,
            seed: i as u64,
            protocol: "stroke-assessment".into(),
            visit: 1,
            ..Default::default()
        }))
        .await;
    let mut s = match s {
        Ok(r) => r.into_inner(),
        Err(s) => {
            errors.count("RunSession", &s);
            return (0, gaps, 0.0);
        }
    };
    loop {
        match s.message().await {
            Ok(Some(ev)) => match ev.event {
                Some(pb::session_event::Event::TrialStored(_)) => {
                    let now = Instant::now();
                    gaps.push((now - last).as_secs_f64());
                    last = now;
                }
                Some(pb::session_event::Event::Summary(sum)) => stored = sum.stored,
                _ => {}
            },
            Ok(None) => break,
            Err(e) => {
                errors.count("RunSession stream", &e);
                break;
            }
        }
    }
    (stored, gaps, start.elapsed().as_secs_f64())
}

/// The sustained ScoreStream stream until `stop`: update latencies (s) and the update count.
async fn score_stream(
    ch: tonic::transport::Channel,
    stop: tokio::sync::watch::Receiver<bool>,
    errors: Arc<Errors>,
) -> Vec<f64> {
    const RATE: f64 = 1000.0;
    const CHUNK: usize = 50;
    let mut client = apb::assessment_client::AssessmentClient::new(ch);
    let (tx, rx) = tokio::sync::mpsc::channel::<apb::ScoreStreamRequest>(16);
    // Send time of each chunk, by index (the k-th update follows the chunk that completes it).
    let sent: Arc<std::sync::Mutex<Vec<Instant>>> = Arc::default();
    let sent_w = sent.clone();
    let mut stop_w = stop.clone();
    let writer = tokio::spawn(async move {
        let cfg = apb::StreamConfig {
            sample_rate_hz: RATE,
            window_samples: 2000,
            hop_samples: CHUNK as u32,
            task_frequency_hz: 1.0,
            window_hz: 0.4,
            no_resonance: false,
        };
        if tx
            .send(apb::ScoreStreamRequest {
                kind: Some(apb::score_stream_request::Kind::Config(cfg)),
            })
            .await
            .is_err()
        {
            return;
        }
        let mut tick = tokio::time::interval(Duration::from_secs_f64(CHUNK as f64 / RATE));
        let mut n = 0u64;
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = stop_w.wait_for(|s| *s) => return,
            }
            let t0 = n as f64 / RATE;
            let fx: Vec<f64> = (0..CHUNK)
                .map(|k| {
                    let t = t0 + k as f64 / RATE;
                    (std::f64::consts::TAU * t).sin()
                        + 0.1 * (std::f64::consts::TAU * 3.1 * t).sin()
                })
                .collect();
            let fy: Vec<f64> = fx.iter().map(|v| 0.5 * v).collect();
            n += CHUNK as u64;
            sent_w.lock().unwrap().push(Instant::now());
            let msg = apb::ScoreStreamRequest {
                kind: Some(apb::score_stream_request::Kind::Samples(
                    apb::StreamSamples {
                        fx,
                        fy,
                        lifted: Vec::new(),
                        green: Vec::new(),
                    },
                )),
            };
            if tx.send(msg).await.is_err() {
                return;
            }
        }
    });
    let mut lat = Vec::new();
    match client
        .score_stream(clinician().request(tokio_stream::wrappers::ReceiverStream::new(rx)))
        .await
    {
        Err(s) => errors.count("ScoreStream", &s),
        Ok(resp) => {
            let mut updates = resp.into_inner();
            while let Some(u) = updates.next().await {
                match u {
                    Ok(u) => {
                        // The update of the window ending at last_sample follows chunk
                        // last_sample / CHUNK.
                        let k = (u.last_sample as usize) / CHUNK;
                        if let Some(t) = sent.lock().unwrap().get(k) {
                            lat.push(t.elapsed().as_secs_f64());
                        }
                    }
                    Err(s) => {
                        errors.count("ScoreStream update", &s);
                        break;
                    }
                }
            }
        }
    }
    writer.abort();
    lat
}

fn h2load_health(dir: &Path, url: &str, n: u32) -> String {
    let data = dir.join("health.bin");
    // HealthCheckRequest {}: one empty gRPC frame.
    std::fs::write(&data, [0u8, 0, 0, 0, 0]).unwrap();
    let out = std::process::Command::new("h2load")
        .args(["-n", &n.to_string(), "-c", "4", "-m", "16"])
        .args(["-H", "content-type: application/grpc", "-H", "te: trailers"])
        .arg("-d")
        .arg(&data)
        .arg(format!("{url}/grpc.health.v1.Health/Check"))
        .output();
    let Ok(out) = out else {
        return "h2load not installed (Debian: nghttp2-client)".into();
    };
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let line = |p: &str| {
        text.lines()
            .find(|l| l.trim_start().starts_with(p))
            .unwrap_or("")
            .trim()
            .to_string()
    };
    format!(
        "{}; {}; {}",
        line("finished in"),
        line("status codes:"),
        line("time for request:")
    )
}

/// perf samples of this process for `secs`, summed per crate (from the symbol's path).
fn profile(dir: &Path, secs: u64) -> String {
    let data = dir.join("perf.data");
    let rec = std::process::Command::new("perf")
        .args(["record", "-q", "-F", "199", "-o"])
        .arg(&data)
        .args(["-p", &std::process::id().to_string(), "--", "sleep"])
        .arg(secs.to_string())
        .output();
    match rec {
        Ok(o) if o.status.success() => {}
        Ok(o) => return format!("perf record failed: {}", String::from_utf8_lossy(&o.stderr)),
        Err(e) => return format!("perf not run: {e}"),
    }
    let rep = std::process::Command::new("perf")
        .args([
            "report",
            "--stdio",
            "--no-children",
            "-q",
            "--sort",
            "sym",
            "-i",
        ])
        .arg(&data)
        .output();
    let Ok(rep) = rep else {
        return "perf report failed".into();
    };
    let text = String::from_utf8_lossy(&rep.stdout);
    let top: Vec<String> = text
        .lines()
        .filter(|l| l.contains('%'))
        .take(8)
        .map(|l| l.split_whitespace().collect::<Vec<_>>().join(" "))
        .collect();
    let mut by: std::collections::BTreeMap<&'static str, f64> = Default::default();
    for l in text.lines() {
        let l = l.trim();
        let Some((pc, rest)) = l.split_once('%') else {
            continue;
        };
        let Ok(pc) = pc.trim().parse::<f64>() else {
            continue;
        };
        let group = classify(rest);
        *by.entry(group).or_default() += pc;
    }
    let mut v: Vec<_> = by.into_iter().collect();
    v.sort_by(|a, b| b.1.total_cmp(&a.1));
    let groups = v
        .iter()
        .map(|(g, p)| format!("{g} {p:.1}%"))
        .collect::<Vec<_>>()
        .join(", ");
    format!("{groups}\n  top symbols: {}", top.join(" | "))
}

fn classify(sym: &str) -> &'static str {
    const GROUPS: [(&str, &str); 14] = [
        ("dyad_device_sim", "device-sim"),
        ("dyad_assessment", "assessment"),
        ("rustfft", "assessment (FFT)"),
        ("dyad_records", "records"),
        ("sqlite", "SQLite"),
        ("sqlx", "sqlx"),
        ("dyad_gateway", "gateway"),
        ("prost", "protobuf"),
        ("h2::", "HTTP/2 (h2, hyper, tonic)"),
        ("hyper", "HTTP/2 (h2, hyper, tonic)"),
        ("tonic", "HTTP/2 (h2, hyper, tonic)"),
        ("tokio", "tokio"),
        ("[k]", "kernel"),
        ("dyad_tests", "load clients"),
    ];
    for (needle, g) in GROUPS {
        if sym.contains(needle) {
            return g;
        }
    }
    if sym.contains("memcpy")
        || sym.contains("malloc")
        || sym.contains("free")
        || sym.contains("memmove")
    {
        return "allocation and copies (libc)";
    }
    "other"
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "load test: scripts/bench/load_test.sh"]
async fn load_test() {
    let sessions = env_or("LOAD_SESSIONS", 50) as usize;
    let replicas = env_or("LOAD_REPLICAS", 1) as usize;
    let profile_s = env_or("LOAD_PROFILE_S", 15);
    let h = Harness::start_with(|c| c.assessment_replicas = replicas)
        .await
        .unwrap();
    let engine = if h.on_postgres() {
        "PostgreSQL"
    } else {
        "SQLite"
    };
    println!(
        "load test: records on {engine}, {replicas} assessment replica(s), {sessions} sessions of stroke-assessment visit 1, {} cores, load {}",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        std::fs::read_to_string("/proc/loadavg")
            .unwrap_or_default()
            .trim()
    );
    let errors = Arc::new(Errors::default());
    let gw = h.channel("gateway").await.unwrap();
    let clinic = pb::clinic_client::ClinicClient::new(gw);
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let stream = tokio::spawn(score_stream(
        h.channel("assessment").await.unwrap(),
        stop_rx,
        errors.clone(),
    ));
    let cpu0 = cpu_s();
    let sched0 = sched_s();
    let t0 = Instant::now();
    let tasks: Vec<_> = (0..sessions)
        .map(|i| tokio::spawn(session(clinic.clone(), i, errors.clone())))
        .collect();
    // Once the sessions are under way: the health check's rate, then the profile.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let url = h.platform.url("gateway");
    let d = h.dir.path().to_path_buf();
    let side = tokio::task::spawn_blocking(move || {
        let health = h2load_health(&d, &url, 20_000);
        let prof = profile(&d, profile_s);
        (health, prof)
    });
    let mut stored = 0u64;
    let mut gaps = Vec::new();
    let mut durations = Vec::new();
    for t in tasks {
        let (n, g, secs) = t.await.unwrap();
        stored += u64::from(n);
        gaps.extend(g);
        durations.push(secs);
    }
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu_s() - cpu0;
    let sched = sched_s();
    let (on_cpu, waiting) = (sched.0 - sched0.0, sched.1 - sched0.1);
    let _ = stop_tx.send(true);
    let mut lat = stream.await.unwrap();
    let (health, prof) = side.await.unwrap();
    gaps.sort_by(f64::total_cmp);
    lat.sort_by(f64::total_cmp);
    durations.sort_by(f64::total_cmp);
    let hwm_mb = status_kb("VmHWM:") as f64 / 1024.0;
    let shed = errors.shed.load(Ordering::Relaxed);
    let other = errors.other.load(Ordering::Relaxed);
    println!(
        "sessions: {sessions} in {wall:.1} s wall (per session median {:.1} s, max {:.1} s); {stored} of {} trials stored and scored: {:.1} trials/s",
        pct(&durations, 0.5),
        pct(&durations, 1.0),
        sessions * 80,
        stored as f64 / wall
    );
    println!(
        "trial to trial within a session: p50 {:.0} ms, p99 {:.0} ms ({} gaps)",
        pct(&gaps, 0.5) * 1e3,
        pct(&gaps, 0.99) * 1e3,
        gaps.len()
    );
    println!(
        "ScoreStream: {} updates ({:.1}/s), chunk-to-update latency p50 {:.2} ms, p99 {:.2} ms",
        lat.len(),
        lat.len() as f64 / wall,
        pct(&lat, 0.5) * 1e3,
        pct(&lat, 0.99) * 1e3
    );
    println!("health (h2load -c 4 -m 16, during the sessions): {health}");
    println!(
        "peak RSS (VmHWM, whole process): {hwm_mb:.0} MB; CPU {cpu:.1} s over {wall:.1} s wall ({:.2} cores)",
        cpu / wall
    );
    println!(
        "threads (live at the end, /proc/self/task/*/schedstat): {on_cpu:.1} s on a CPU, {waiting:.1} s runnable but waiting for one"
    );
    println!("profile (perf, {profile_s} s mid-run, share of samples by crate): {prof}");
    println!("errors: {other} (shed with RESOURCE_EXHAUSTED: {shed})");
    println!(
        "| {engine} | {replicas} | {sessions} | {wall:.1} | {:.1} | {:.0} | {:.0} | {:.2} | {:.2} | {hwm_mb:.0} | {:.2} | {other} ({shed} shed) |",
        stored as f64 / wall,
        pct(&gaps, 0.5) * 1e3,
        pct(&gaps, 0.99) * 1e3,
        pct(&lat, 0.5) * 1e3,
        pct(&lat, 0.99) * 1e3,
        cpu / wall
    );
    h.stop().await.unwrap();
    assert_eq!(other, 0, "errors other than shedding");
    assert_eq!(stored, (sessions * 80) as u64, "every planned trial stored");
}
