//! Clinic sessions benchmark (docs/benchmarks.md, "Clinic sessions"); not in the default
//! suite. Run it as `scripts/bench/clinic_sessions.sh` (a release build):
//!
//! 1. 20 simulated sessions of the chapter 3 protocol (visit 1) run concurrently through one
//!    gateway; prints each session's wall time.
//! 2. h2load at 64 concurrent streams (4 connections x 16 streams) on the clinic API's read
//!    calls (GetSessionSummary, Reports/GetSessionReport) and, in the same run, on
//!    grpc.health.v1.Health/Check; prints requests/s and latency percentiles computed from
//!    h2load's per-request log. The report reads run twice: as before, and with
//!    `grpc-accept-encoding: gzip` (what grpcio and gRPC C-core clients send), which the
//!    gateway answers gzip-compressed.
//!
//! `DYAD_BENCH_LOG_DIR=DIR` keeps each phase's h2load log there (`<phase>.log`: start time in
//! µs since the epoch, HTTP status, µs to the end of the reply), for latency over time.
//! `DYAD_BENCH_REQUESTS=N` runs N requests per phase instead of 20,000. h2load runs under
//! `/usr/bin/time` when it is installed, and each phase prints h2load's own CPU time a request.
//!
//! The platform requires bearer tokens, as `dyad up` does; h2load sends a clinician's.

use std::path::Path;
use std::time::{Duration, Instant};

use dyad_cli::platform;
use dyad_kit::auth::{Role, bearer_request};
use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{Group, Side};

const SESSIONS: usize = 20;

/// [`SESSIONS`], or `DYAD_BENCH_SESSIONS` when set (e.g. 1 to measure the reads alone).
fn sessions() -> usize {
    std::env::var("DYAD_BENCH_SESSIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&n: &usize| n > 0)
        .unwrap_or(SESSIONS)
}

/// Whether the h2load phase of the call named `key` runs: all of them unless
/// `DYAD_BENCH_CALLS` names some, comma-separated (`health`, `summary`, `report`,
/// `report_json`, `report_html`, `report_gzip`, `report_json_gzip`, `report_html_gzip`,
/// `records`), e.g. `DYAD_BENCH_CALLS=summary` to profile one.
fn call_selected(key: &str) -> bool {
    match std::env::var("DYAD_BENCH_CALLS") {
        Ok(v) if !v.trim().is_empty() => v.split(',').any(|k| k.trim() == key),
        _ => true,
    }
}
const STREAMS: (u32, u32) = (4, 16);
/// Requests per h2load run, unless `DYAD_BENCH_REQUESTS` says otherwise (a longer phase, e.g.
/// 100000, gives a steadier p99: one descheduling of the host moves the p99 of a 1 s phase).
const REQUESTS: u32 = 20_000;

fn requests() -> u32 {
    std::env::var("DYAD_BENCH_REQUESTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|n| *n > 0)
        .unwrap_or(REQUESTS)
}

/// One gRPC message frame (uncompressed flag, big-endian length, the message) of a request
/// whose only field is string field 1 (`session_id`; empty: the empty message).
fn frame(field_1: &str) -> Vec<u8> {
    frame_with(field_1, 0)
}

/// The same, with varint field 2 (a report's `format`) when it is not zero.
fn frame_with(field_1: &str, field_2: u8) -> Vec<u8> {
    let mut body = Vec::new();
    if !field_1.is_empty() {
        assert!(field_1.len() < 128, "one-byte length");
        body.push(0x0a); // field 1, length-delimited
        body.push(field_1.len() as u8);
        body.extend_from_slice(field_1.as_bytes());
    }
    if field_2 != 0 {
        assert!(field_2 < 128, "one-byte varint");
        body.push(0x10); // field 2, varint
        body.push(field_2);
    }
    let mut f = vec![0u8];
    f.extend_from_slice(&(body.len() as u32).to_be_bytes());
    f.extend_from_slice(&body);
    f
}

/// The audit rows of session reads in the records database of `dir`: every answered
/// summary, report or records read writes one, a refused or shed one none. h2load counts HTTP
/// statuses, and a gRPC error travels in an HTTP 200's trailers, so this is what shows that
/// every request of a run was served.
fn audited_session_reads(dir: &Path) -> i64 {
    let url = dyad_kit::db_url::sqlite_url(&dir.join(dyad_cli::platform::RECORDS_DB));
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(async move {
            use sqlx::ConnectOptions as _;
            let mut c = url
                .parse::<sqlx::sqlite::SqliteConnectOptions>()
                .unwrap()
                .read_only(true)
                .connect()
                .await
                .unwrap();
            sqlx::query_scalar("SELECT count(*) FROM audit_log WHERE action = 'read_session'")
                .fetch_one(&mut c)
                .await
                .unwrap()
        })
}

struct H2 {
    rps: f64,
    ok: u64,
    /// Requests answered with gRPC OK (counted in the audit log; the health check: all).
    served: u64,
    p50_ms: f64,
    p99_ms: f64,
    mean_ms: f64,
    /// Bytes of DATA frames per reply (h2load's "data" traffic over the requests).
    reply_bytes: u64,
    /// h2load's own CPU time (user + system) per request, in microseconds, as `/usr/bin/time`
    /// measured it (it shares the machine's cores with the servers); `None` without it.
    client_cpu_us: Option<f64>,
}

/// A report phase's label: which formats, and how the reply is sent.
fn report_label(formats: &str, how: &str) -> String {
    format!("dyad.clinic.v1.Reports/GetSessionReport (80 trials, {formats}{how})")
}

/// One h2load phase: its key, label, path, request body and extra request headers.
type Phase = (
    &'static str,
    String,
    &'static str,
    Vec<u8>,
    &'static [&'static str],
);

/// The request header of a caller that accepts gzip-compressed replies.
const ACCEPT_GZIP: &str = "grpc-accept-encoding: gzip";

/// Runs h2load against `path` with `body` (and `extra` request headers); the rate from its
/// summary, the latencies from its per-request log (written as `<key>.log`).
fn h2load(
    dir: &Path,
    key: &str,
    (url, path, body): (&str, &str, &[u8]),
    extra: &[&str],
    token: &str,
    n: u32,
) -> H2 {
    let data = dir.join(format!("{key}.bin"));
    let log = dir.join(format!("{key}.log"));
    std::fs::write(&data, body).unwrap();
    // h2load under /usr/bin/time when there is one, for the client's CPU time per phase.
    let timed = Path::new(TIME).exists();
    let mut cmd = if timed {
        let mut c = std::process::Command::new(TIME);
        c.args(["-f", "h2load-cpu %U %S", "h2load"]);
        c
    } else {
        std::process::Command::new("h2load")
    };
    for h in extra {
        cmd.args(["-H", h]);
    }
    let out = cmd
        .args([
            "-n",
            &n.to_string(),
            "-c",
            &STREAMS.0.to_string(),
            "-m",
            &STREAMS.1.to_string(),
        ])
        .args(["-H", "content-type: application/grpc", "-H", "te: trailers"])
        .args(["-H", &format!("authorization: Bearer {token}")])
        .arg("-d")
        .arg(&data)
        .arg(format!("--log-file={}", log.display()))
        .arg(format!("{url}{path}"))
        .output()
        .expect("h2load (Debian's nghttp2-client) installed");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "h2load failed: {text}");
    // "h2load-cpu 0.52 0.31": user and system seconds.
    let client_cpu_us = String::from_utf8_lossy(&out.stderr)
        .lines()
        .find_map(|l| l.strip_prefix("h2load-cpu "))
        .and_then(|l| {
            let mut t = l.split_whitespace().map(|x| x.parse::<f64>().ok());
            Some(t.next()?? + t.next()??)
        })
        .map(|s| s * 1e6 / f64::from(n.max(1)));
    let rps = text
        .lines()
        .find(|l| l.starts_with("finished in"))
        .and_then(|l| l.split(", ").nth(1))
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no rate in {text}"));
    let ok = text
        .lines()
        .find(|l| l.starts_with("status codes:"))
        .and_then(|l| l.split_whitespace().nth(2))
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    // "traffic: ... total, ... headers (...), 2.44MB (2560000) data"
    let data_bytes: u64 = text
        .lines()
        .find(|l| l.starts_with("traffic:"))
        .and_then(|l| l.rsplit_once('(')?.1.split_once(')')?.0.parse().ok())
        .unwrap_or(0);
    // Log lines: start time (µs), HTTP status, elapsed (µs).
    let mut us: Vec<f64> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .filter_map(|l| l.split_whitespace().nth(2)?.parse().ok())
        .collect();
    us.sort_by(f64::total_cmp);
    let pct = |p: f64| us[((us.len() as f64 - 1.0) * p).round() as usize] / 1000.0;
    H2 {
        rps,
        ok,
        served: ok,
        p50_ms: pct(0.50),
        p99_ms: pct(0.99),
        mean_ms: us.iter().sum::<f64>() / us.len() as f64 / 1000.0,
        reply_bytes: data_bytes / u64::from(n.max(1)),
        client_cpu_us,
    }
}

/// GNU time, for h2load's CPU time.
const TIME: &str = "/usr/bin/time";

/// h2load's CPU time a request, or "-" when it was not measured.
fn cpu(us: Option<f64>) -> String {
    us.map_or_else(|| "-".into(), |us| format!("{us:.1}"))
}

/// The benchmarked session's report in both formats, read through `client`.
async fn read_report(
    mut client: pb::reports_client::ReportsClient<tonic::transport::Channel>,
    token: &dyad_kit::tokens::Secret,
) -> tonic::Response<pb::Report> {
    client
        .get_session_report(bearer_request(
            token,
            pb::GetSessionReportRequest {
                session_id: "S-B00".into(),
                format: pb::ReportFormat::Unspecified as i32,
                rebuild: false,
            },
        ))
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "benchmark: scripts/bench/clinic_sessions.sh"]
async fn bench_clinic_sessions() {
    let dir = tempfile::tempdir().unwrap();
    let p = platform::start(
        platform::Config::loopback(dir.path())
            .with_tokens()
            .unwrap(),
    )
    .await
    .unwrap();
    let (_, token) =
        dyad_kit::tokens::local_token(dir.path(), "bench.token", Role::Clinician, "bench").unwrap();
    let ch = tonic::transport::Channel::from_shared(p.url("gateway"))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let clinic = pb::clinic_client::ClinicClient::new(ch.clone());
    let t0 = Instant::now();
    let mut tasks = Vec::new();
    let n_sessions = sessions();
    for i in 0..n_sessions {
        let mut c = clinic.clone();
        let token = token.clone();
        tasks.push(tokio::spawn(async move {
            let id = format!("B{i:02}");
            c.enrol_participant(bearer_request(
                &token,
                pb::EnrolParticipantRequest {
                    participant_id: id.clone(),
                    code: format!("C-{id}"),
                    group: Group::Stroke as i32,
                    age: 60,
                    sex: String::new(),
                    dominant_hand: Side::Right as i32,
                    affected_side: Side::Left as i32,
                    years_since_stroke: 2.0,
                    ue_fma_total: 20 + i as u32,
                },
            ))
            .await
            .unwrap();
            let start = Instant::now();
            let mut s = c
                .run_session(bearer_request(
                    &token,
                    pb::RunSessionRequest {
                        session_id: format!("S-{id}"),
                        participant_id: id,
                        seed: i as u64,
                        protocol: "stroke-assessment".into(),
                        visit: 1,
                        ..Default::default()
                    },
                ))
                .await
                .unwrap()
                .into_inner();
            let mut stored = 0;
            while let Some(ev) = s.message().await.unwrap() {
                if let Some(pb::session_event::Event::Summary(sum)) = ev.event {
                    stored = sum.stored;
                }
            }
            assert_eq!(stored, 80);
            start.elapsed()
        }));
    }
    let mut times: Vec<Duration> = Vec::new();
    for t in tasks {
        times.push(t.await.unwrap());
    }
    let wall = t0.elapsed();
    times.sort();
    let secs: Vec<f64> = times.iter().map(Duration::as_secs_f64).collect();
    println!(
        "sessions: {n_sessions} x stroke-assessment visit 1 (80 trials of 30 s, 10 training attempts, 2 calibrations) concurrently: wall {:.1} s; per session min {:.1} s, median {:.1} s, max {:.1} s; {:.2} s of wall time per session",
        wall.as_secs_f64(),
        secs[0],
        secs[n_sessions / 2],
        secs[n_sessions - 1],
        wall.as_secs_f64() / n_sessions as f64
    );
    // The read calls under load, beside the health check, on the gateway above.
    let url = p.url("gateway");
    // GetSessionSummaryRequest and GetSessionReportRequest {session_id}; HealthCheckRequest {}.
    let summary = frame("S-B00");
    let report_body = frame("S-B00");
    let report_json = frame_with("S-B00", pb::ReportFormat::Json as u8);
    let report_html = frame_with("S-B00", pb::ReportFormat::Html as u8);
    let health = frame("");
    // The audited read of records that every report read makes first, on its own.
    let records_url = p.url("records");
    let records_read = frame("S-B00");
    let secret = token.expose().to_string();
    let d = dir.path().to_path_buf();
    let keep_logs = std::env::var_os("DYAD_BENCH_LOG_DIR").map(std::path::PathBuf::from);
    let rows = tokio::task::spawn_blocking(move || {
        let report = "/dyad.clinic.v1.Reports/GetSessionReport";
        let phases: [Phase; 9] = [
            (
                "health",
                "grpc.health.v1.Health/Check".into(),
                "/grpc.health.v1.Health/Check",
                health,
                &[],
            ),
            (
                "summary",
                "dyad.clinic.v1.Clinic/GetSessionSummary (80 trials)".into(),
                "/dyad.clinic.v1.Clinic/GetSessionSummary",
                summary,
                &[],
            ),
            (
                "report",
                report_label("JSON and HTML", ""),
                report,
                report_body.clone(),
                &[],
            ),
            (
                "report_json",
                report_label("JSON only", ""),
                report,
                report_json.clone(),
                &[],
            ),
            (
                "report_html",
                report_label("HTML only", ""),
                report,
                report_html.clone(),
                &[],
            ),
            (
                "report_gzip",
                report_label("JSON and HTML", ", gzip"),
                report,
                report_body,
                &[ACCEPT_GZIP],
            ),
            (
                "report_json_gzip",
                report_label("JSON only", ", gzip"),
                report,
                report_json,
                &[ACCEPT_GZIP],
            ),
            (
                "report_html_gzip",
                report_label("HTML only", ", gzip"),
                report,
                report_html,
                &[ACCEPT_GZIP],
            ),
            (
                "records",
                "dyad.records.v1.Records/GetSession (the audited read behind a report read)"
                    .into(),
                "/dyad.records.v1.Records/GetSession",
                records_read,
                &[],
            ),
        ];
        phases
            .into_iter()
            .filter(|(key, ..)| call_selected(key))
            .map(|(key, label, path, body, extra)| {
                let n = requests();
                let target = if path.contains("records") { &records_url } else { &url };
                let before = audited_session_reads(&d);
                let mut r = h2load(&d, key, (target, path, &body), extra, &secret, n);
                let audited = (audited_session_reads(&d) - before) as u64;
                if !path.contains("Health") {
                    r.served = audited;
                }
                if let Some(to) = &keep_logs {
                    std::fs::create_dir_all(to).unwrap();
                    std::fs::copy(d.join(format!("{key}.log")), to.join(format!("{key}.log")))
                        .unwrap();
                }
                // Printed as it comes, so a slow call still leaves the others' numbers.
                println!(
                    "h2load -n {n}: {label}: {:.0} req/s, {} HTTP 200, {} served (audited), mean {:.2} ms, p50 {:.2} ms, p99 {:.2} ms, {} reply bytes, h2load CPU {} us a request",
                    r.rps, r.ok, r.served, r.mean_ms, r.p50_ms, r.p99_ms, r.reply_bytes,
                    cpu(r.client_cpu_us)
                );
                (label, r)
            })
            .collect::<Vec<_>>()
    })
    .await
    .unwrap();
    println!(
        "h2load -c {} -m {} (64 concurrent streams), loopback:",
        STREAMS.0, STREAMS.1
    );
    println!(
        "| call | req/s | HTTP 200 | served (gRPC OK) | mean ms | p50 ms | p99 ms | bytes a reply | h2load CPU us a request |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (label, r) in &rows {
        println!(
            "| {label} | {:.0} | {} | {} | {:.2} | {:.2} | {:.2} | {} | {} |",
            r.rps,
            r.ok,
            r.served,
            r.mean_ms,
            r.p50_ms,
            r.p99_ms,
            r.reply_bytes,
            cpu(r.client_cpu_us)
        );
    }
    // The same call through tonic answers OK (h2load sees HTTP status, not grpc-status).
    let s = clinic
        .clone()
        .get_session_summary(bearer_request(
            &token,
            pb::GetSessionSummaryRequest {
                session_id: "S-B00".into(),
                include_plan: false,
            },
        ))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(s.stored, 80);
    let reports = pb::reports_client::ReportsClient::new(ch.clone())
        .max_decoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES);
    let r = read_report(reports.clone(), &token).await.into_inner();
    assert_eq!(r.trials, 80);
    println!(
        "report reply: {} bytes of JSON, {} bytes of HTML",
        r.json.len(),
        r.html.len()
    );
    // Asked with gzip accepted, as h2load's gzip phases asked: the same report, compressed.
    let z = read_report(
        reports.accept_compressed(tonic::codec::CompressionEncoding::Gzip),
        &token,
    )
    .await;
    assert_eq!(
        z.metadata()
            .get("grpc-encoding")
            .and_then(|v| v.to_str().ok()),
        Some("gzip")
    );
    assert_eq!(z.get_ref(), &r);
    p.stop().await.unwrap();
}
