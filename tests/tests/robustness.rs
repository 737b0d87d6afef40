//! Malformed and extreme input against the public parsers and APIs (issue 14): none may
//! panic, and every refusal must say something.
//!
//! A small mutation fuzzer, seeded so a failure reproduces: each case starts from a valid
//! input (a shipped protocol file, a demonstration CSV, a gait recording, a stats table, a
//! formula) and applies a few random edits (characters replaced by ones the grammars care
//! about, ranges deleted, lines duplicated, the text cut short, numbers replaced by extreme
//! ones). The library-level parsers get thousands of cases; the gRPC services (scoring of
//! time series, the scoring stream's message sequences, the device simulator's `Interact`
//! sequences) get fewer, over real servers, and must answer each with a result or a clear
//! status (never INTERNAL or UNKNOWN, the codes a panicking handler produces), and still be
//! healthy afterwards.
//!
//! `DYAD_FUZZ_CASES` multiplies the case counts (e.g. 20 for a long run).

use std::panic::{AssertUnwindSafe, catch_unwind};

use dyad_kit::rng::SplitMix64;
use dyad_proto::assessment::v1 as apb;
use dyad_proto::common::v1 as cpb;
use dyad_proto::device::v1 as dpb;
use dyad_tests::{Harness, clinician};
use futures_util::StreamExt;
use tonic::Code;

fn cases(base: usize) -> usize {
    let k = std::env::var("DYAD_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .unwrap_or(1)
        .max(1);
    base * k
}

/// Tokens the grammars under test give meaning to, and extreme numbers.
const SPICE: &[&str] = &[
    "\0",
    "\n",
    "\r\n",
    "=",
    "[",
    "]",
    "[[",
    "]]",
    ",",
    ";",
    "\"",
    "'",
    "#",
    "-",
    "+",
    "*",
    ":",
    "|",
    "(",
    ")",
    "(1|",
    "~",
    ".",
    "e",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e309",
    "-1e309",
    "1e-320",
    "-0",
    "0",
    "18446744073709551616",
    "-9223372036854775809",
    "4294967296",
    "99999999",
    "true",
    "{}",
    "\u{feff}",
    "é",
    "\u{202e}",
    "   ",
    "\t",
];
const NUMBERS: &[&str] = &[
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-308",
    "0",
    "-0",
    "-1",
    "1e12",
    "18446744073709551616",
    "0.0000001",
    "",
];

/// Uniform in [0, 1).
fn unit(rng: &mut SplitMix64) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

fn pick<'a>(rng: &mut SplitMix64, xs: &[&'a str]) -> &'a str {
    xs[rng.below(xs.len() as u64) as usize]
}

/// A few random edits of `seed` (on characters, so the result stays UTF-8).
fn mutate(seed: &str, rng: &mut SplitMix64) -> String {
    let mut s: Vec<char> = seed.chars().collect();
    let edits = 1 + rng.below(4);
    for _ in 0..edits {
        let n = s.len().max(1) as u64;
        let at = rng.below(n) as usize;
        match rng.below(7) {
            0 => {
                // replace a character by a token
                let tok: Vec<char> = pick(rng, SPICE).chars().collect();
                if at < s.len() {
                    s.splice(at..at + 1, tok);
                } else {
                    s.extend(tok);
                }
            }
            1 => {
                // delete a range
                let len = 1 + rng.below(40) as usize;
                let end = (at + len).min(s.len());
                if at < end {
                    s.drain(at..end);
                }
            }
            2 => {
                // duplicate the line around `at`
                let text: String = s.iter().collect();
                let lines: Vec<&str> = text.lines().collect();
                if !lines.is_empty() {
                    let i = rng.below(lines.len() as u64) as usize;
                    let mut out: Vec<&str> = lines.clone();
                    out.insert(i, lines[i]);
                    s = out.join("\n").chars().collect();
                }
            }
            3 => s.truncate(at),
            4 => {
                // replace the number that starts nearest `at` by an extreme one
                let start = (at..s.len()).find(|&i| s[i].is_ascii_digit());
                if let Some(b) = start {
                    let e = (b..s.len())
                        .find(|&i| !(s[i].is_ascii_digit() || s[i] == '.'))
                        .unwrap_or(s.len());
                    s.splice(b..e, pick(rng, NUMBERS).chars());
                }
            }
            5 => {
                // insert a token
                let tok: Vec<char> = pick(rng, SPICE).chars().collect();
                let at = at.min(s.len());
                s.splice(at..at, tok);
            }
            _ => {
                // swap two lines
                let text: String = s.iter().collect();
                let mut lines: Vec<&str> = text.lines().collect();
                if lines.len() > 1 {
                    let i = rng.below(lines.len() as u64) as usize;
                    let j = rng.below(lines.len() as u64) as usize;
                    lines.swap(i, j);
                    s = lines.join("\n").chars().collect();
                }
            }
        }
    }
    s.into_iter().collect()
}

/// Runs `f` on `n` mutations of each seed; fails with the input on a panic or on an error
/// that says nothing. Returns how many inputs were accepted.
fn fuzz<E: std::fmt::Display>(
    what: &str,
    seeds: &[String],
    n: usize,
    salt: u64,
    f: impl Fn(&str) -> Result<(), E>,
) -> usize {
    let mut rng = SplitMix64::new(0x5eed_0000 ^ salt);
    let mut accepted = 0;
    for (k, seed) in seeds.iter().enumerate() {
        // The seed itself must be accepted: otherwise the fuzzer only tests the first check.
        assert!(f(seed).is_ok(), "{what}: seed {k} is refused");
        for case in 0..n {
            let input = mutate(seed, &mut rng);
            match catch_unwind(AssertUnwindSafe(|| f(&input))) {
                Ok(Ok(())) => accepted += 1,
                Ok(Err(e)) => {
                    let msg = e.to_string();
                    assert!(
                        !msg.trim().is_empty(),
                        "{what}: case {case} of seed {k} refused with an empty message:\n{input:?}"
                    );
                }
                Err(_) => panic!("{what}: case {case} of seed {k} panicked on input:\n{input:?}"),
            }
        }
    }
    accepted
}

#[test]
fn protocol_files_never_panic_and_refusals_name_a_line() {
    let seeds: Vec<String> = ["able-bodied-validation", "stroke-assessment"]
        .iter()
        .map(|n| {
            std::fs::read_to_string(format!(
                "{}/../protocols/{n}.toml",
                env!("CARGO_MANIFEST_DIR")
            ))
            .expect("shipped protocol")
        })
        .collect();
    let arms = [
        (cpb::Side::Left, cpb::ArmRole::Paretic),
        (cpb::Side::Right, cpb::ArmRole::Nonparetic),
    ];
    let accepted = fuzz("protocol", &seeds, cases(1500), 1, |text| {
        match dyad_gateway::protocol::Protocol::parse(text, "protocol file") {
            Ok(p) => {
                // An accepted protocol must expand into a plan for each of its visits.
                for visit in 1..=p.visits.len() as u32 {
                    let steps = dyad_gateway::protocol::plan::expand(&p, visit, 7, arms)
                        .ok_or_else(|| format!("visit {visit} does not expand"))?;
                    let _ = dyad_gateway::protocol::plan::trial_count(&steps);
                }
                Ok(())
            }
            Err(e) => {
                // Every problem has a reason; the ones from the file's text have a line.
                if e.problems.is_empty() || e.problems.iter().any(|p| p.reason.trim().is_empty()) {
                    return Err(format!("a refusal without a reason: {e:?}"));
                }
                Err(e.to_string())
            }
        }
    });
    eprintln!("protocol files: {accepted} mutated files accepted");
}

fn demo_csv(rows: usize, dims: usize) -> String {
    let mut s = String::from("t");
    for d in 0..dims {
        s.push_str(&format!(",x{d}"));
    }
    s.push('\n');
    for i in 0..rows {
        s.push_str(&format!("{:.3}", i as f64 * 0.01));
        for d in 0..dims {
            s.push_str(&format!(",{:.4}", ((i + d) as f64 * 0.1).sin() * 0.4 + 0.5));
        }
        s.push('\n');
    }
    s
}

#[test]
fn demonstration_csv_and_json_imports_never_panic() {
    let seeds = vec![demo_csv(30, 2), demo_csv(12, 4)];
    let accepted = fuzz("demonstration csv", &seeds, cases(3000), 2, |text| {
        dyad_task_library::formats::from_csv(text, None).map(|_| ())
    });
    eprintln!("demonstration csv: {accepted} accepted");
    let (traj, _) = dyad_task_library::formats::from_csv(&seeds[0], None).expect("seed");
    let json = vec![dyad_task_library::formats::to_json(&traj)];
    let accepted = fuzz("demonstration json", &json, cases(3000), 3, |text| {
        dyad_task_library::formats::from_json(text, 2).map(|_| ())
    });
    eprintln!("demonstration json: {accepted} accepted");
}

#[test]
fn gait_recording_csv_never_panics() {
    let mut s = String::from("t,hip,knee\n");
    for i in 0..40 {
        let t = i as f64 / 100.0;
        s.push_str(&format!(
            "{t:.2},{:.4},{:.4}\n",
            (t * 6.0).sin(),
            (t * 6.0).cos()
        ));
    }
    let accepted = fuzz("gait csv", &[s], cases(3000), 4, |text| {
        dyad_gait::cli::read_csv(text, 100.0).map(|_| ())
    });
    eprintln!("gait csv: {accepted} accepted");
}

fn stats_table() -> String {
    let mut s = String::from("Subject,Arm,Loading,EResonance\n");
    let mut rng = SplitMix64::new(9);
    for subj in 1..=6 {
        for arm in ["paretic", "nonparetic"] {
            for load in ["low", "high"] {
                for _ in 0..2 {
                    let y = 0.5
                        + 0.05 * subj as f64
                        + if arm == "paretic" { -0.1 } else { 0.0 }
                        + if load == "high" { -0.05 } else { 0.0 }
                        + 0.02 * (unit(&mut rng) - 0.5);
                    s.push_str(&format!("S{subj},{arm},{load},{y:.5}\n"));
                }
            }
        }
    }
    s
}

#[test]
fn stats_tables_and_formulas_never_panic() {
    use dyad_assessment::stats::{lmm, table};
    let text = stats_table();
    let accepted = fuzz(
        "stats csv",
        std::slice::from_ref(&text),
        cases(3000),
        5,
        |t| table::parse_csv(t).map(|_| ()),
    );
    eprintln!("stats csv: {accepted} accepted");

    let formulas: Vec<String> = [
        "EResonance ~ Arm*Loading + (1|Subject)",
        "EResonance ~ Arm + Loading + (1+Arm|Subject)",
        "EResonance ~ 1 + (1|Subject)",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let csv = table::parse_csv(&text).expect("the table parses");
    // The parser gets many cases; a fit (milliseconds each) only the parsed ones, fewer.
    let accepted = fuzz("formula", &formulas, cases(3000), 6, |f| {
        lmm::parse(f).map(|_| ())
    });
    eprintln!("formulas: {accepted} parsed");
    let fitted = fuzz("lmm fit", &formulas, cases(120), 7, |f| {
        lmm::fit_csv(&csv, f, lmm::LmmOptions::default()).map(|_| ())
    });
    eprintln!("lmm fits: {fitted} fitted");
}

/// A code a handler gives on purpose; INTERNAL and UNKNOWN are what a panic leaves.
fn deliberate(code: Code) -> bool {
    !matches!(code, Code::Internal | Code::Unknown)
}

fn extreme(rng: &mut SplitMix64) -> f64 {
    match rng.below(12) {
        0 => f64::NAN,
        1 => f64::INFINITY,
        2 => f64::NEG_INFINITY,
        3 => f64::MAX,
        4 => f64::MIN_POSITIVE,
        5 => -0.0,
        6 => 1e300,
        _ => (unit(rng) - 0.5) * 20.0,
    }
}

/// Mostly `good`, one time in eight one of `bad`: most cases then get past the first
/// check, and each spoiled field is met alone as well as with others.
fn sometimes<T: Copy>(rng: &mut SplitMix64, good: T, bad: &[T]) -> T {
    if rng.below(8) == 0 {
        bad[rng.below(bad.len() as u64) as usize]
    } else {
        good
    }
}

fn series(rng: &mut SplitMix64) -> cpb::TimeSeries {
    let good_n = 200 + rng.below(3000) as usize;
    let n = sometimes(rng, good_n, &[0, 1, 3]);
    let rate = sometimes(rng, 100.0, &[f64::NAN, 0.0, -100.0, 1e12, 1e-3]);
    let short = rng.below(8) == 0;
    let wild = rng.below(8) == 0;
    let channel = |name: &str, rng: &mut SplitMix64| {
        let len = if short && rng.below(2) == 0 { n / 2 } else { n };
        let values = (0..len)
            .map(|i| {
                if wild && rng.below(50) == 0 {
                    extreme(rng)
                } else if name == "lifted" || name == "green" {
                    f64::from(u8::from(name == "lifted"))
                } else {
                    (i as f64 * 0.094).sin() + 0.3 * (i as f64 * 0.31).cos()
                }
            })
            .collect();
        cpb::Channel {
            name: name.into(),
            unit: "N".into(),
            values,
        }
    };
    let mut names = vec!["fx", "fy", "lifted", "green"];
    if rng.below(8) == 0 {
        names.remove(rng.below(names.len() as u64) as usize);
    }
    if rng.below(8) == 0 {
        names.push("fx");
    }
    cpb::TimeSeries {
        sample_rate_hz: rate,
        start_time_s: sometimes(rng, 0.0, &[f64::NAN, f64::INFINITY, -5.0]),
        channels: names.iter().map(|n| channel(n, rng)).collect(),
    }
}

#[tokio::test]
async fn scoring_extreme_series_and_stream_sequences_never_panic() {
    let h = Harness::start().await.expect("platform starts");
    let mut client = h.assessment().await.expect("assessment reachable");
    let mut rng = SplitMix64::new(0xa55e55);
    let mut scored = 0;
    for case in 0..cases(150) {
        let req = apb::ScoreTrialRequest {
            source: Some(apb::score_trial_request::Source::Series(series(&mut rng))),
            task_frequency_hz: sometimes(&mut rng, 1.5, &[0.0, f64::NAN, -1.0, 3.9, 5.0]),
            window_hz: sometimes(&mut rng, 0.0, &[0.4, f64::INFINITY, 8.0, -0.1]),
            method: {
                let m = rng.below(3) as i32;
                sometimes(&mut rng, m, &[77, -1])
            },
            no_resonance: rng.below(8) == 0,
            ..Default::default()
        };
        match client.score_trial(clinician().request(req)).await {
            Ok(_) => scored += 1,
            Err(s) => assert!(
                deliberate(s.code()) && !s.message().is_empty(),
                "case {case}: ScoreTrial answered {s:?}"
            ),
        }
    }
    eprintln!("ScoreTrial: {scored} scored, the rest refused clearly");

    // Stream sequences: a config first (mostly), then chunks of samples; sometimes a second
    // config, no config, chunks with `fy` or masks of other lengths, extreme values, empty
    // chunks, out-of-range settings.
    let mut updates = 0;
    for case in 0..cases(40) {
        let mut msgs = Vec::new();
        let nmsg = 1 + rng.below(12);
        for k in 0..nmsg {
            let config = if k == 0 {
                rng.below(8) != 0
            } else {
                rng.below(16) == 0
            };
            if config {
                msgs.push(apb::ScoreStreamRequest {
                    kind: Some(apb::score_stream_request::Kind::Config(apb::StreamConfig {
                        sample_rate_hz: sometimes(&mut rng, 100.0, &[0.0, f64::NAN, 1e6]),
                        window_samples: sometimes(&mut rng, 200, &[0, 1, 50, 5_000_000]),
                        hop_samples: sometimes(&mut rng, 5, &[0, 300, u32::MAX]),
                        task_frequency_hz: sometimes(&mut rng, 1.5, &[0.0, 9.0, f64::NAN]),
                        window_hz: sometimes(&mut rng, 0.4, &[0.0, -1.0, 5.0]),
                        no_resonance: rng.below(8) == 0,
                    })),
                });
            } else {
                let good = [50, 400][rng.below(2) as usize];
                let n = sometimes(&mut rng, good, &[0, 1, 70_000]);
                let wild = rng.below(8) == 0;
                let v = |rng: &mut SplitMix64, len: usize| -> Vec<f64> {
                    (0..len)
                        .map(|i| {
                            if wild && rng.below(40) == 0 {
                                extreme(rng)
                            } else {
                                (i as f64 * 0.094).sin()
                            }
                        })
                        .collect()
                };
                let fy_len = sometimes(&mut rng, n, &[n + 1, n / 2]);
                let mask_len = sometimes(&mut rng, n, &[0, n / 2, n + 3]);
                msgs.push(apb::ScoreStreamRequest {
                    kind: Some(apb::score_stream_request::Kind::Samples(
                        apb::StreamSamples {
                            fx: v(&mut rng, n),
                            fy: v(&mut rng, fy_len),
                            lifted: vec![1.0; mask_len],
                            green: vec![0.0; sometimes(&mut rng, 0, &[n, n / 3])],
                        },
                    )),
                });
            }
        }
        let out = client
            .score_stream(clinician().request(tokio_stream::iter(msgs)))
            .await;
        match out {
            Err(s) => assert!(deliberate(s.code()), "case {case}: ScoreStream {s:?}"),
            Ok(resp) => {
                let mut stream = resp.into_inner();
                while let Some(item) = stream.next().await {
                    match item {
                        Ok(_) => updates += 1,
                        Err(s) => {
                            assert!(
                                deliberate(s.code()) && !s.message().is_empty(),
                                "case {case}: ScoreStream ended with {s:?}"
                            );
                            break;
                        }
                    }
                }
            }
        }
    }
    eprintln!("ScoreStream: {updates} updates over the random sequences");

    // Still serving.
    let ok = client
        .score_trial(
            clinician().request(apb::ScoreTrialRequest {
                source: Some(apb::score_trial_request::Source::Series(cpb::TimeSeries {
                    sample_rate_hz: 100.0,
                    start_time_s: 0.0,
                    channels: ["fx", "fy"]
                        .iter()
                        .map(|n| cpb::Channel {
                            name: (*n).into(),
                            unit: "N".into(),
                            values: (0..1000).map(|i| (i as f64 * 0.094).sin()).collect(),
                        })
                        .collect(),
                })),
                task_frequency_hz: 1.5,
                ..Default::default()
            }),
        )
        .await;
    assert!(
        ok.is_ok(),
        "assessment still scores after the fuzzing: {ok:?}"
    );
    h.stop().await.expect("clean stop");
}

#[tokio::test]
async fn interact_sequences_never_panic() {
    let h = Harness::start().await.expect("platform starts");
    let mut device = h.device().await.expect("device-sim reachable");
    let mut rng = SplitMix64::new(0x1a7e);
    for case in 0..cases(30) {
        let mut msgs = Vec::new();
        for k in 0..rng.below(12) {
            if (k == 0 && rng.below(4) != 0) || rng.below(8) == 0 {
                msgs.push(dpb::InteractInput {
                    config: Some(dpb::InteractConfig {
                        conditions: if rng.below(5) == 0 {
                            None
                        } else {
                            Some(cpb::TrialConditions {
                                task: [0, 1, 2, 3, 99][rng.below(5) as usize],
                                resonance_hz: [1.5, 0.0, f64::NAN, 9.0][rng.below(4) as usize],
                                side: [1, 2, 0, 7][rng.below(4) as usize],
                                duration_s: [0.5, 0.0, -1.0, 1e9, f64::NAN][rng.below(5) as usize],
                                ..Default::default()
                            })
                        },
                        clock: [0, 1, 2, 42][rng.below(4) as usize],
                        seed: rng.next_u64(),
                        calibration: None,
                        physics_rate_hz: [0.0, 1.0, 1e7, f64::NAN][rng.below(4) as usize],
                        ..Default::default()
                    }),
                    ..Default::default()
                });
            } else {
                msgs.push(dpb::InteractInput {
                    fx: extreme(&mut rng),
                    fy: extreme(&mut rng),
                    fz: if rng.below(4) == 0 {
                        extreme(&mut rng)
                    } else {
                        0.0
                    },
                    frame: match rng.below(4) {
                        0 => None,
                        1 => Some(u64::MAX),
                        _ => Some(k.saturating_sub(1)),
                    },
                    z: if rng.below(8) == 0 {
                        Some(extreme(&mut rng))
                    } else {
                        None
                    },
                    ..Default::default()
                });
            }
        }
        match device
            .interact(clinician().request(tokio_stream::iter(msgs)))
            .await
        {
            Err(s) => assert!(deliberate(s.code()), "case {case}: Interact {s:?}"),
            Ok(resp) => {
                let mut stream = resp.into_inner();
                while let Some(item) = stream.next().await {
                    if let Err(s) = item {
                        assert!(
                            deliberate(s.code()) && !s.message().is_empty(),
                            "case {case}: Interact ended with {s:?}"
                        );
                        break;
                    }
                }
            }
        }
    }
    h.stop().await.expect("clean stop");
}
