//! The assist-as-needed study (docs/assist-results.md): 13 simulated moderate-severe stroke
//! participants (paretic arm, no loading, moving ball) play ball-in-bowl at 1.5 and 2.5 Hz
//! three ways: assist-as-needed (the controller of `dyad_device_sim::assist` sets the haptic
//! level from the streaming energy@resonance), haptics always on (level 1) and always off.
//!
//! `cargo run --release -p dyad-device-sim --example assist_study -- [OUT_DIR] [NOMINAL_1.5HZ]
//! [NOMINAL_2.5HZ] [DURATION_S] [WINDOW_S] [FRACTION] [KI] [KP] [COHORT] [PER_MAP_RANGE]
//! [FIXED] [DEADBAND] [RATE] [CTRL_WINDOW_S] [MAP] [MAP_TRIALS] [MAP_TRIAL_S] [FLAT] [HOLD]
//! [HINDSIGHT] [FORGET_S] [PRIOR_S] [FLOOR] [CEIL] [RUN_IN_S] [SERIES] [CEILING]
//! [CEILING_LEVEL]` (defaults `docs`, 0.5, 0.25, 60, 20, 0.75, 2, 0, 0, 0, 0, 0, 0.5, 0, 0, 2,
//! 60, 0.05, 0, 0, 0, 20, 0.05, 1, 0, 0, 0, 1).
//! `DEADBAND` and `RATE` are the controller's `deadband` and `max_rate_per_s`. `COHORT` shifts every
//! person and trial seed by 1000 x COHORT: another 13 simulated people with the same UE-FMA
//! scores (a held-out check of settings chosen on cohort 0). `PER_MAP_RANGE` 1 divides the
//! gains by the person's map slope (`AssistConfig::gain_per_map_range`); `FIXED` 1 gives
//! everyone the nominal targets instead of the per-person ones (the map still feeds forward).
//!
//! Each participant first plays a calibration block at each frequency: two 60 s trials with
//! haptics on at level 0 and at level 1 (their own seeds), whose mean streaming
//! energy@resonance over the controller's window is the person's static map. The person's
//! target is `FRACTION` of the way from the map's level-0 end to its level-1 end (thesis
//! §3.6.3: assistance as needed "based on individual performance"); the nominal targets are
//! only reported against the map (which people could reach them at all). The controller
//! runs PI (`KI` per s, `KP`) with the map as feed-forward, the window `WINDOW_S` s, an
//! update every sample.
//!
//! Variants of the controller's inputs (the scored metric, its `WINDOW_S` window and the
//! target rule stay as above): `CTRL_WINDOW_S` > 0 gives the controller a shorter window of
//! its own (its map and set-point are then the same rule on its window's metric); `MAP` 1
//! adds a multi-level calibration map (levels 0.125, 0.25 and 0.5 and `MAP_TRIALS` - 1 more
//! trials at 0 and 1, `MAP_TRIALS` trials of `MAP_TRIAL_S` s per level, pooled by level) and
//! sends the controller the segment holding the set-point: its bounds are the lowest
//! calibrated level whose mean reaches the set-point and the one below it, its map their
//! means (so the feed-forward is the piecewise-linear crossing and the gain schedule divides
//! by the local slope); `MAP` 2 the same with the lower bound at 0. A map whose calibrated
//! means span less than `FLAT` keeps the two-point map over [0, 1]; `HOLD` 1 pins such a
//! person's level at the feed-forward (bounds equal to it: no authority, so no control).
//! `HINDSIGHT` 1 also plays each study trial's seed at fixed levels 0, 0.125, 0.25, 0.5, 0.75
//! and 1 and reports the best of them per trial, known only afterwards: what a constant level
//! could have held on that trial's noise, a bound for reading the controller's misses.
//! `FORGET_S` > 0 turns on the online slope estimate (`AssistConfig::online_slope`:
//! forgetting `FORGET_S` s, the map as `PRIOR_S` s of prior, the gains' divisor clamped to
//! [`FLOOR`, `CEIL`]). `RUN_IN_S` > 0 is a protocol change: every study trial (all three
//! conditions) is `RUN_IN_S` longer and only its windows ending from `RUN_IN_S` + `WINDOW_S` on
//! are scored (the controller runs from the start). `SERIES` 1 writes every study trial's
//! metric and level timelines (and the `HINDSIGHT` trials') to `OUT_DIR/assist-series.json`.
//! `CEILING` N > 1 measures the noise ceiling of a fixed level on target: each person plays N
//! more trials at `CEILING_LEVEL` (their own trial seeds), each scored against the mean metric
//! of the other N - 1 (the target a fixed level at the person's own mean would have), and the
//! share of those trials held is printed per person.
//!
//! Writes `OUT_DIR/img/assist-timelines-1.5hz.svg`, `OUT_DIR/img/assist-timelines-2.5hz.svg`
//! (per participant: the assistance level beside the streaming metric, with the person's
//! target band) and `OUT_DIR/img/assist-summary.svg` (share of time within 0.05 of the target
//! and mean assistance per trial), and prints a JSON summary and Markdown tables on stdout.
//!
//! The streaming metric of every trial (all three conditions) is recomputed here from the
//! recorded fx, fy, lifted and green channels by the same estimator, so the on and off trials
//! are measured the same way as the controlled ones. "Share within" is the share of the
//! windows from the first full window to the end of the trial whose energy@resonance lies
//! within 0.05 of the target; an excluded window (too little valid time) counts as outside.

use std::fmt::Write as _;
use std::path::PathBuf;

use dyad_assessment::Params;
use dyad_assessment::stream::{Estimator, StreamConfig};
use dyad_device_sim::Participant;
use dyad_device_sim::assist::{AssistConfig, OnlineSlope, StaticMap};
use dyad_device_sim::trial::{
    ArmRole, BallMotion, Conditions, Group, ParticipantSpec, Recording, Side, TaskKind, TrialRun,
    TrialSpec, run_trial, run_trial_with_assist, simulated_setup,
};
use serde_json::json;

/// UE-FMA of the 13 simulated participants: the 9 moderate-severe scores of thesis Table 3.1
/// (7 to 32) and 4 more within the moderate-severe range (<= 45).
const UE_FMA: [u32; 13] = [31, 30, 17, 13, 32, 26, 7, 9, 21, 38, 44, 24, 11];
const BAND: f64 = 0.05;

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Assist,
    On,
    Off,
}

struct Trial {
    code: String,
    fma: u32,
    f0: f64,
    mode: Mode,
    /// The person's target.
    target: f64,
    /// (t, energy@resonance or None when excluded) per window.
    metric: Vec<(f64, Option<f64>)>,
    /// (t, level) step function: the level from t on.
    level: Vec<(f64, f64)>,
    share_within: f64,
    share_excluded: f64,
    mean_metric: f64,
    mean_assistance: f64,
    changes: usize,
    duration_s: f64,
    /// The controller's online slope estimate at the trial's end (with `online_slope`).
    final_slope: Option<f64>,
}

fn spec(f0: f64, fma: u32, haptics: bool, seed: u64, duration_s: f64) -> TrialSpec {
    spec_seeded(f0, fma, haptics, seed, 7000 + seed, duration_s)
}

/// The trial of participant `seed` with its own trial seed (the calibration block's trials).
fn spec_seeded(
    f0: f64,
    fma: u32,
    haptics: bool,
    seed: u64,
    trial_seed: u64,
    duration_s: f64,
) -> TrialSpec {
    TrialSpec::new(
        Conditions {
            task: TaskKind::BallInBowl,
            resonance_hz: f0,
            haptics,
            ball: BallMotion::Moving,
            side: if seed.is_multiple_of(2) {
                Side::Left
            } else {
                Side::Right
            },
            arm_role: ArmRole::Paretic,
            loading_fraction: 0.0,
            duration_s,
        },
        ParticipantSpec {
            group: Group::Stroke,
            ue_fma: fma,
            seed: trial_seed,
            person_seed: Some(9100 + seed),
        },
    )
}

/// A trial at a fixed assistance level (haptics on).
fn run_at_level(sp: &TrialSpec, level: f64) -> anyhow::Result<Recording> {
    let (mut participant, setup) = simulated_setup(sp)?;
    let mut run = TrialRun::new(sp, setup, participant.describe())?;
    run.set_assistance(level)?;
    while !run.is_done() {
        run.advance(&mut participant, None)?;
    }
    Ok(run.finish(None)?)
}

fn channel<'a>(rec: &'a Recording, name: &str) -> &'a [f64] {
    rec.channel(name).expect("ball-in-bowl channel")
}

fn measure(
    rec: &Recording,
    cfg: &AssistConfig,
    m: &Measure,
    f0: f64,
    mode: Mode,
    code: &str,
    fma: u32,
) -> Trial {
    let fs = rec.sample_rate_hz;
    let (fx, fy) = (channel(rec, "fx"), channel(rec, "fy"));
    let (lifted, green) = (channel(rec, "lifted"), channel(rec, "green"));
    let mut e = Estimator::new(StreamConfig {
        sample_rate_hz: fs,
        window_samples: (m.window_s * fs).round() as usize,
        hop_samples: cfg.hop_samples,
        params: Params::resonant(f0, cfg.window_hz),
    })
    .expect("stream config");
    let mut metric = Vec::new();
    for i in 0..fx.len() {
        if let Some(u) = e.push(fx[i], fy[i], lifted[i] == 1.0 && green[i] == 0.0) {
            let v = if u.excluded.is_some() {
                None
            } else {
                u.energy_at_resonance
            };
            // Windows from the first full one after the run-in (the first full one without).
            let t = (i + 1) as f64 / fs;
            if t >= m.from_s + m.window_s - 0.5 / fs {
                metric.push((t, v));
            }
        }
    }
    let n = metric.len().max(1) as f64;
    let within = metric
        .iter()
        .filter(|(_, v)| v.is_some_and(|v| (v - m.target).abs() <= BAND))
        .count() as f64;
    let excluded = metric.iter().filter(|(_, m)| m.is_none()).count() as f64;
    let scored: Vec<f64> = metric.iter().filter_map(|(_, m)| *m).collect();
    let mean_metric = scored.iter().sum::<f64>() / scored.len().max(1) as f64;
    let duration_s = fx.len() as f64 / fs;
    let (level, changes) = match (&rec.summary.assist, mode) {
        (Some(log), _) => {
            // The first level: the feed-forward's with a map, `initial_level` without.
            let c = &log.config;
            let first = c.feedforward.map_or(c.initial_level, |m| {
                m.level_for(c.target, c.min_level, c.max_level)
            });
            let mut l = vec![(0.0, first)];
            l.extend(log.changes.iter().map(|c| (c.t_s, c.new)));
            (l, log.changes.len())
        }
        (None, Mode::On) => (vec![(0.0, 1.0)], 0),
        (None, _) => (vec![(0.0, 0.0)], 0),
    };
    Trial {
        code: code.into(),
        fma,
        f0,
        mode,
        target: m.target,
        metric,
        level,
        share_within: within / n,
        share_excluded: excluded / n,
        mean_metric,
        mean_assistance: rec.summary.mean_assistance,
        changes,
        duration_s,
        final_slope: rec.summary.assist.as_ref().and_then(|l| l.final_slope),
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Timelines of one frequency: a panel per participant, assistance (orange, left half of the
/// scale is 0-1) and the streaming metric of the assist (blue), on (grey) and off (light)
/// trials, with the target band.
fn timelines_svg(trials: &[Trial], f0: f64) -> String {
    let codes: Vec<&str> = trials
        .iter()
        .filter(|t| t.f0 == f0 && t.mode == Mode::Assist)
        .map(|t| t.code.as_str())
        .collect();
    let (cols, pw, ph, pad) = (3usize, 300.0, 150.0, 40.0);
    let rows = codes.len().div_ceil(cols);
    let (w, h) = (
        cols as f64 * (pw + pad) + pad,
        rows as f64 * (ph + pad) + 70.0,
    );
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="11">
<rect width="100%" height="100%" fill="white"/>
<text x="{pad}" y="18" font-size="14">Assist-as-needed at {f0} Hz: assistance level (orange) beside the streaming energy@resonance (blue: assist-as-needed; grey: haptics always on; green dashed: always off); band: the person's target +- {BAND}</text>
"#
    );
    for (i, code) in codes.iter().enumerate() {
        let (cx, cy) = (
            pad + (i % cols) as f64 * (pw + pad),
            40.0 + (i / cols) as f64 * (ph + pad),
        );
        let get = |m: Mode| {
            trials
                .iter()
                .find(|t| t.f0 == f0 && t.code == *code && t.mode == m)
        };
        let a = get(Mode::Assist).expect("assist trial");
        let target = a.target;
        let dur = a.duration_s;
        let px = |t: f64| cx + pw * t / dur;
        let py = |v: f64| cy + ph * (1.0 - v.clamp(0.0, 1.0));
        let _ = write!(
            s,
            r##"<rect x="{cx}" y="{cy}" width="{pw}" height="{ph}" fill="none" stroke="#999"/>
<rect x="{cx}" y="{}" width="{pw}" height="{}" fill="#1f77b4" fill-opacity="0.12"/>
<text x="{cx}" y="{}">{code} (UE-FMA {}), target {target:.2}: within {:.0}% (on {:.0}%, off {:.0}%), mean level {:.2}</text>
<text x="{}" y="{}">0</text><text x="{}" y="{}">1</text><text x="{}" y="{}">{dur:.0} s</text>
"##,
            py(target + BAND),
            py(target - BAND) - py(target + BAND),
            cy - 4.0,
            a.fma,
            100.0 * a.share_within,
            100.0 * get(Mode::On).map_or(f64::NAN, |t| t.share_within),
            100.0 * get(Mode::Off).map_or(f64::NAN, |t| t.share_within),
            a.mean_assistance,
            cx - 10.0,
            cy + ph,
            cx - 10.0,
            cy + 8.0,
            cx + pw - 20.0,
            cy + ph + 12.0,
        );
        let metric_path = |t: &Trial| {
            let mut d = String::new();
            let mut pen = false;
            for (x, m) in &t.metric {
                match m {
                    Some(v) => {
                        let _ = write!(
                            d,
                            "{}{:.1},{:.1} ",
                            if pen { "L" } else { "M" },
                            px(*x),
                            py(*v)
                        );
                        pen = true;
                    }
                    None => pen = false,
                }
            }
            d
        };
        for (m, style) in [
            (Mode::Off, r##"stroke="#2ca02c" stroke-dasharray="3,2""##),
            (Mode::On, r##"stroke="#888""##),
            (Mode::Assist, r##"stroke="#1f77b4" stroke-width="1.5""##),
        ] {
            if let Some(t) = get(m) {
                let _ = writeln!(s, r#"<path d="{}" fill="none" {style}/>"#, metric_path(t));
            }
        }
        let mut d = String::new();
        let mut last = a.level[0].1;
        let _ = write!(d, "M{:.1},{:.1} ", px(0.0), py(last));
        for (t, l) in &a.level[1..] {
            let _ = write!(
                d,
                "L{:.1},{:.1} L{:.1},{:.1} ",
                px(*t),
                py(last),
                px(*t),
                py(*l)
            );
            last = *l;
        }
        let _ = write!(d, "L{:.1},{:.1}", px(dur), py(last));
        let _ = writeln!(
            s,
            r##"<path d="{d}" fill="none" stroke="#ff7f0e" stroke-width="1.5"/>"##
        );
    }
    s.push_str("</svg>\n");
    s
}

/// Per trial: share of time within the band (bars per participant, three conditions) and the
/// mean assistance (assist-as-needed against on), one panel per frequency.
fn summary_svg(trials: &[Trial]) -> String {
    let (pw, ph, pad) = (560.0, 170.0, 50.0);
    let (w, h) = (2.0 * (pw + pad) + pad, 2.0 * (ph + pad) + 60.0);
    let mut s = String::new();
    let _ = write!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="11">
<rect width="100%" height="100%" fill="white"/>
<text x="{pad}" y="18" font-size="14">Per trial: share of time with energy@resonance within {BAND} of the person's target (top) and mean assistance (bottom); blue assist-as-needed, grey always on, green always off</text>
"#
    );
    for (col, f0) in [1.5, 2.5].into_iter().enumerate() {
        let cx = pad + col as f64 * (pw + pad);
        let codes: Vec<&Trial> = trials
            .iter()
            .filter(|t| t.f0 == f0 && t.mode == Mode::Assist)
            .collect();
        let slot = pw / codes.len() as f64;
        for (row, what) in ["share within", "mean assistance"].into_iter().enumerate() {
            let cy = 40.0 + row as f64 * (ph + pad);
            let _ = write!(
                s,
                r##"<rect x="{cx}" y="{cy}" width="{pw}" height="{ph}" fill="none" stroke="#999"/>
<text x="{cx}" y="{}">{f0} Hz: {what}</text><text x="{}" y="{}">0</text><text x="{}" y="{}">1</text>
"##,
                cy - 4.0,
                cx - 12.0,
                cy + ph,
                cx - 12.0,
                cy + 8.0
            );
            for (i, a) in codes.iter().enumerate() {
                let modes: &[Mode] = if row == 0 {
                    &[Mode::Assist, Mode::On, Mode::Off]
                } else {
                    &[Mode::Assist, Mode::On]
                };
                let bw = slot * 0.8 / modes.len() as f64;
                for (j, m) in modes.iter().enumerate() {
                    let Some(t) = trials
                        .iter()
                        .find(|t| t.f0 == f0 && t.code == a.code && t.mode == *m)
                    else {
                        continue;
                    };
                    let v = if row == 0 {
                        t.share_within
                    } else {
                        t.mean_assistance
                    };
                    let color = match m {
                        Mode::Assist => "#1f77b4",
                        Mode::On => "#888",
                        Mode::Off => "#2ca02c",
                    };
                    let _ = writeln!(
                        s,
                        r#"<rect x="{:.1}" y="{:.1}" width="{bw:.1}" height="{:.1}" fill="{color}"/>"#,
                        cx + i as f64 * slot + 0.1 * slot + j as f64 * bw,
                        cy + ph * (1.0 - v),
                        ph * v
                    );
                }
                let _ = writeln!(
                    s,
                    r#"<text x="{:.1}" y="{}" font-size="9">{}</text>"#,
                    cx + i as f64 * slot + 0.1 * slot,
                    cy + ph + 11.0,
                    a.code
                );
            }
        }
    }
    s.push_str("</svg>\n");
    s
}

/// How a recording is scored: the window of the measured metric (the study's, whatever the
/// controller's own window) and the person's target.
struct Measure {
    window_s: f64,
    target: f64,
    /// Windows ending before `from_s + window_s` are not scored (a run-in; 0: every window).
    from_s: f64,
}

/// Mean of the windows' energy@resonance of a recording over `window_s` windows (excluded
/// windows left out).
fn mean_metric(rec: &Recording, cfg: &AssistConfig, window_s: f64, f0: f64) -> f64 {
    let m = Measure {
        window_s,
        target: 0.5,
        from_s: 0.0,
    };
    measure(rec, cfg, &m, f0, Mode::On, "", 0).mean_metric
}

/// Whether a target lay within reach of the person in the study itself: within the band
/// (0.05) of the span between their always-off and always-on trials' mean metric. Judged
/// after the fact from the study's own fixed-level trials, for reading the results only (the
/// controller never sees it).
fn reachable(target: f64, on: f64, off: f64) -> bool {
    target >= on.min(off) - BAND && target <= on.max(off) + BAND
}

/// A trial's timelines for `SERIES`: the metric per scored window and the level's steps.
fn series_json(t: &Trial, fixed_level: Option<f64>) -> serde_json::Value {
    let mode = match (t.mode, fixed_level) {
        (_, Some(_)) => "fixed",
        (Mode::Assist, _) => "assist",
        (Mode::On, _) => "on",
        (Mode::Off, _) => "off",
    };
    json!({"participant": t.code, "f0_hz": t.f0, "mode": mode, "fixed_level": fixed_level,
        "target": t.target, "share_within": t.share_within,
        "metric": t.metric, "level": t.level})
}

/// `CEILING` N: what a fixed level holds when its mean is exactly on the target. Each person
/// plays N trials at `level` (their own trial seeds); each trial is scored against the mean
/// of the other N - 1 trials' mean metric (leave one out), the target a fixed level at the
/// person's own mean would have. The share of trials with more than half of their windows
/// within 0.05 of it is the noise ceiling of a fixed level on target.
fn noise_ceiling(
    base: &AssistConfig,
    cohort: u64,
    n: u64,
    level: f64,
    // The study trials' scoring: window, run-in and scored length, s.
    (window_s, run_in_s, duration_s): (f64, f64, f64),
) -> anyhow::Result<()> {
    println!();
    println!(
        "| participant | UE-FMA | f0 (Hz) | noise ceiling at level {level}: trials > 50 % within 0.05 of the leave-one-out mean, of {n} | median share within | SD of the trial means |"
    );
    println!("|---|---|---|---|---|---|");
    for f0 in [1.5, 2.5] {
        let (mut held_all, mut p_all13) = (0, 1.0);
        for (i, fma) in UE_FMA.iter().enumerate() {
            let seed = i as u64 + 1000 * cohort;
            let probe = Measure {
                window_s,
                target: 0.5,
                from_s: run_in_s,
            };
            let runs: Vec<Trial> = (0..n)
                .map(|j| {
                    let sp = spec_seeded(
                        f0,
                        *fma,
                        true,
                        seed,
                        60_000 + 1000 * j + seed,
                        run_in_s + duration_s,
                    );
                    Ok(measure(
                        &run_at_level(&sp, level)?,
                        base,
                        &probe,
                        f0,
                        Mode::On,
                        "",
                        *fma,
                    ))
                })
                .collect::<anyhow::Result<_>>()?;
            let means: Vec<f64> = runs.iter().map(|t| t.mean_metric).collect();
            let total: f64 = means.iter().sum();
            let shares: Vec<f64> = runs
                .iter()
                .zip(&means)
                .map(|(t, m)| {
                    let loo = (total - m) / (n - 1) as f64;
                    let within = t
                        .metric
                        .iter()
                        .filter(|(_, v)| v.is_some_and(|v| (v - loo).abs() <= BAND))
                        .count();
                    within as f64 / t.metric.len().max(1) as f64
                })
                .collect();
            let held = shares.iter().filter(|s| **s > 0.5).count();
            held_all += held;
            p_all13 *= held as f64 / n as f64;
            let mu = total / n as f64;
            let sd = (means.iter().map(|m| (m - mu).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
            println!(
                "| P{} | {fma} | {f0} | {held} | {:.0}% | {sd:.3} |",
                i + 1,
                100.0 * median(shares)
            );
        }
        println!(
            "noise ceiling {f0} Hz: {held_all} of {} trials held; 13 of 13 expected for {:.1} % of cohorts (the product of the per-person rates)",
            13 * n,
            100.0 * p_all13
        );
    }
    Ok(())
}

/// Length of each calibration trial, s (as long as a study trial: a 30 s trial gives only 10 s
/// of 20 s windows, whose mean still carries the first kick).
const CALIBRATION_S: f64 = 60.0;

/// The levels between 0 and 1 of the multi-level calibration map.
const MAP_LEVELS: [f64; 3] = [0.125, 0.25, 0.5];

/// The fixed levels `HINDSIGHT` 1 plays on each study trial's seed.
const HINDSIGHT_LEVELS: [f64; 6] = [0.0, 0.125, 0.25, 0.5, 0.75, 1.0];

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, default: f64| -> anyhow::Result<f64> {
        Ok(args.get(i).map_or(Ok(default), |a| a.parse())?)
    };
    let out = PathBuf::from(args.first().map_or("docs", String::as_str));
    let nominal = [arg(1, 0.5)?, arg(2, 0.25)?];
    let duration_s = arg(3, 60.0)?;
    let window_s = arg(4, 20.0)?;
    let fraction = arg(5, 0.75)?;
    let ki = arg(6, 2.0)?;
    let kp = arg(7, 0.0)?;
    let cohort = arg(8, 0.0)? as u64;
    let per_map_range = arg(9, 0.0)? != 0.0;
    let fixed_targets = arg(10, 0.0)? != 0.0;
    let deadband = arg(11, 0.0)?;
    let max_rate_per_s = arg(12, AssistConfig::default().max_rate_per_s)?;
    let ctrl_window_s = match arg(13, 0.0)? {
        w if w > 0.0 => w,
        _ => window_s,
    };
    let map_mode = arg(14, 0.0)? as u32;
    let map_trials = arg(15, 2.0)? as u64;
    let map_trial_s = arg(16, CALIBRATION_S)?;
    let flat = arg(17, 0.05)?;
    let hold_flat = arg(18, 0.0)? != 0.0;
    let hindsight = arg(19, 0.0)? != 0.0;
    let slope_d = OnlineSlope::default();
    let online_slope = match arg(20, 0.0)? {
        f if f > 0.0 => Some(OnlineSlope {
            forgetting_s: f,
            prior_s: arg(21, slope_d.prior_s)?,
            slope_floor: arg(22, slope_d.slope_floor)?,
            slope_ceiling: arg(23, slope_d.slope_ceiling)?,
        }),
        _ => None,
    };
    let run_in_s = arg(24, 0.0)?;
    let series = arg(25, 0.0)? != 0.0;
    let ceiling_trials = arg(26, 0.0)? as u64;
    let ceiling_level = arg(27, 1.0)?;
    anyhow::ensure!(
        (0.0..=1.0).contains(&ceiling_level),
        "CEILING_LEVEL = {ceiling_level}: must be in [0, 1]"
    );
    anyhow::ensure!(run_in_s >= 0.0, "RUN_IN_S = {run_in_s}: must be >= 0");
    anyhow::ensure!(
        fraction > 0.0 && fraction < 1.0,
        "FRACTION = {fraction}: must be in (0, 1)"
    );
    let base = AssistConfig {
        window_s: ctrl_window_s,
        gain_per_s: ki,
        proportional_gain: kp,
        gain_per_map_range: per_map_range,
        deadband,
        max_rate_per_s,
        online_slope,
        ..AssistConfig::default()
    };
    std::fs::create_dir_all(out.join("img"))?;
    let started = std::time::Instant::now();
    let mut trials = Vec::new();
    // (f0, code, nominal target, map, target, feed-forward level) per participant and frequency.
    let mut maps = Vec::new();
    // (f0, code, best share within, its level) of the fixed levels in hindsight.
    let mut best_fixed = Vec::new();
    // With `SERIES` 1: every scored trial's metric and level timelines (the fixed levels in
    // hindsight included), for plotting.
    let mut dumped = Vec::new();
    for (fi, f0) in [1.5, 2.5].into_iter().enumerate() {
        for (i, fma) in UE_FMA.iter().enumerate() {
            let code = format!("P{}", i + 1);
            let seed = i as u64 + 1000 * cohort;
            // The calibration block: level 0 and level 1, each on its own trial seed.
            let probe = AssistConfig {
                target: 0.5,
                ..base
            };
            // (mean metric over the study's windows, over the controller's windows).
            let cal = |level: f64, trial_seed: u64, len: f64| -> anyhow::Result<(f64, f64)> {
                let sp = spec_seeded(f0, *fma, true, seed, trial_seed, len);
                let rec = run_at_level(&sp, level)?;
                Ok((
                    mean_metric(&rec, &probe, window_s, f0),
                    mean_metric(&rec, &probe, ctrl_window_s, f0),
                ))
            };
            let (c0, c1) = (
                cal(0.0, 8000 + seed, CALIBRATION_S)?,
                cal(1.0, 8500 + seed, CALIBRATION_S)?,
            );
            let map = StaticMap {
                metric_at_min: c0.0,
                metric_at_max: c1.0,
            };
            let target = if fixed_targets {
                nominal[fi]
            } else {
                (map.metric_at_min + fraction * (map.metric_at_max - map.metric_at_min))
                    .clamp(0.01, 0.99)
            };
            // The controller's set-point on its own window: the same rule on its window's map.
            let ctrl_target = if fixed_targets || ctrl_window_s == window_s {
                target
            } else {
                (c0.1 + fraction * (c1.1 - c0.1)).clamp(0.01, 0.99)
            };
            // The map the controller gets: the two-point one, or the multi-level one's segment.
            let mut points = vec![(0.0, vec![c0.1]), (1.0, vec![c1.1])];
            if map_mode > 0 {
                // `MAP_TRIALS` trials at `level` from trial `first` on (their own seeds), the
                // controller's window's mean metric of each.
                let more = |level: f64, seeds: u64, first: u64| -> anyhow::Result<Vec<f64>> {
                    (first..map_trials)
                        .map(|j| Ok(cal(level, seeds + 20_000 * j + seed, map_trial_s)?.1))
                        .collect()
                };
                for (k, l) in [0.0, 1.0].into_iter().enumerate() {
                    let v = more(l, 1_000_000 + 100_000 * k as u64, 1)?;
                    points[k].1.extend(v);
                }
                for (k, l) in MAP_LEVELS.into_iter().enumerate() {
                    points.push((l, more(l, 1_300_000 + 100_000 * k as u64, 0)?));
                }
                points.sort_by(|a, b| a.0.total_cmp(&b.0));
            }
            let pts: Vec<(f64, f64)> = points
                .iter()
                .map(|(l, v)| (*l, v.iter().sum::<f64>() / v.len() as f64))
                .collect();
            let (mut lo, mut hi, mut cmap) = (
                0.0,
                1.0,
                StaticMap {
                    metric_at_min: pts[0].1,
                    metric_at_max: pts[pts.len() - 1].1,
                },
            );
            let spread = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max)
                - pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
            if map_mode > 0 && spread >= flat {
                let n = pts.len();
                let i = pts
                    .iter()
                    .position(|p| p.1 >= ctrl_target)
                    .unwrap_or(n - 1)
                    .max(1);
                let a = if map_mode == 2 { 0 } else { i - 1 };
                lo = pts[a].0;
                hi = pts[i].0;
                cmap = StaticMap {
                    metric_at_min: pts[a].1,
                    metric_at_max: pts[i].1,
                };
            }
            let mut cfg = AssistConfig {
                target: ctrl_target,
                feedforward: Some(cmap),
                min_level: lo,
                max_level: hi,
                // Unused with a map (the controller starts at the feed-forward); set to it so
                // that the record's settings say where the level starts.
                initial_level: cmap.level_for(ctrl_target, lo, hi),
                ..base
            };
            if hold_flat && spread < flat {
                let ff = cfg.initial_level;
                cfg.min_level = ff;
                cfg.max_level = ff;
                cfg.initial_level = ff;
            }
            maps.push((
                f0,
                code.clone(),
                nominal[fi],
                map,
                target,
                cfg.initial_level,
            ));
            let scoring = Measure {
                window_s,
                target,
                from_s: run_in_s,
            };
            for mode in [Mode::Assist, Mode::On, Mode::Off] {
                let sp = spec(f0, *fma, mode != Mode::Off, seed, run_in_s + duration_s);
                let rec = match mode {
                    Mode::Assist => run_trial_with_assist(&sp, cfg)?,
                    _ => run_trial(&sp)?,
                };
                trials.push(measure(&rec, &cfg, &scoring, f0, mode, &code, *fma));
            }
            if hindsight {
                // The same trial seed at fixed levels: the best of them, known only afterwards.
                let mut best = (f64::NEG_INFINITY, 0.0);
                for l in HINDSIGHT_LEVELS {
                    let sp = spec(f0, *fma, true, seed, run_in_s + duration_s);
                    let t = measure(
                        &run_at_level(&sp, l)?,
                        &cfg,
                        &scoring,
                        f0,
                        Mode::On,
                        &code,
                        *fma,
                    );
                    if t.share_within > best.0 {
                        best = (t.share_within, l);
                    }
                    if series {
                        dumped.push(series_json(&t, Some(l)));
                    }
                }
                best_fixed.push((f0, code.clone(), best.0, best.1));
            }
        }
    }
    let cfg = base;
    let elapsed = started.elapsed().as_secs_f64();
    if series {
        dumped.extend(trials.iter().map(|t| series_json(t, None)));
        std::fs::write(
            out.join("assist-series.json"),
            serde_json::to_string(&dumped)?,
        )?;
    }
    std::fs::write(
        out.join("img/assist-timelines-1.5hz.svg"),
        timelines_svg(&trials, 1.5),
    )?;
    std::fs::write(
        out.join("img/assist-timelines-2.5hz.svg"),
        timelines_svg(&trials, 2.5),
    )?;
    std::fs::write(out.join("img/assist-summary.svg"), summary_svg(&trials))?;

    println!(
        "assist_study: {} trials of {duration_s} s and {} calibration trials of {CALIBRATION_S} s in {elapsed:.1} s; controller {} (feed-forward per person); targets {}; cohort {cohort}",
        trials.len(),
        2 * maps.len(),
        serde_json::to_string(&cfg)?,
        if fixed_targets {
            format!("fixed (the nominal {} and {})", nominal[0], nominal[1])
        } else {
            format!("per person, fraction {fraction} of the map")
        }
    );
    println!();
    println!(
        "| participant | UE-FMA | f0 (Hz) | calibration: level 0 | level 1 | range | target | feed-forward level | nominal target | nominal reachable (level 1 >= nominal - 0.05) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let mut calib = Vec::new();
    for (i, (f0, code, nom, map, target, ff)) in maps.iter().enumerate() {
        let reach = map.metric_at_max >= nom - BAND;
        println!(
            "| {code} | {} | {f0} | {:.3} | {:.3} | {:+.3} | {target:.3} | {ff:.2} | {nom} | {} |",
            UE_FMA[i % UE_FMA.len()],
            map.metric_at_min,
            map.metric_at_max,
            map.metric_at_max - map.metric_at_min,
            if reach { "yes" } else { "no" }
        );
        calib.push(
            json!({"participant": code, "f0_hz": f0, "metric_at_0": map.metric_at_min,
            "metric_at_1": map.metric_at_max, "target": target,
            "feedforward_level": ff, "nominal": nom, "nominal_reachable": reach}),
        );
    }
    println!();
    println!(
        "| participant | UE-FMA | f0 (Hz) | target | within 0.05, assist | on | off | excluded windows, assist | mean metric assist / on / off | reachable | mean assistance, assist | changes |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    let mut per = Vec::new();
    for a in trials.iter().filter(|t| t.mode == Mode::Assist) {
        let get = |m: Mode| {
            trials
                .iter()
                .find(|t| t.f0 == a.f0 && t.code == a.code && t.mode == m)
                .expect("trial")
        };
        let (on, off) = (get(Mode::On), get(Mode::Off));
        let reachable = reachable(a.target, on.mean_metric, off.mean_metric);
        println!(
            "| {} | {} | {} | {:.3} | {:.0}% | {:.0}% | {:.0}% | {:.0}% | {:.3} / {:.3} / {:.3} | {} | {:.2} | {} |",
            a.code,
            a.fma,
            a.f0,
            a.target,
            100.0 * a.share_within,
            100.0 * on.share_within,
            100.0 * off.share_within,
            100.0 * a.share_excluded,
            a.mean_metric,
            on.mean_metric,
            off.mean_metric,
            if reachable { "yes" } else { "no" },
            a.mean_assistance,
            a.changes
        );
        per.push(json!({
            "participant": a.code, "ue_fma": a.fma, "f0_hz": a.f0, "target": a.target,
            "share_within": {"assist": a.share_within, "on": on.share_within, "off": off.share_within},
            "share_excluded_assist": a.share_excluded,
            "mean_metric": {"assist": a.mean_metric, "on": on.mean_metric, "off": off.mean_metric},
            "mean_assistance_assist": a.mean_assistance, "changes": a.changes,
            "reachable": reachable,
        }));
    }
    if online_slope.is_some() {
        for f0 in [1.5, 2.5] {
            let v: Vec<String> = trials
                .iter()
                .filter(|t| t.f0 == f0 && t.mode == Mode::Assist)
                .map(|t| t.final_slope.map_or("-".into(), |b| format!("{b:+.3}")))
                .collect();
            println!("online slope at the end, {f0} Hz: {}", v.join(" "));
        }
    }
    println!();
    println!(
        "| f0 (Hz) | trials with >50% within, assist / on / off | median share within, assist / on / off | mean assistance assist (median, max) | trials with less assistance than on | reachable targets | reachable trials with >50% within, assist |"
    );
    println!("|---|---|---|---|---|---|---|");
    let mut summary = Vec::new();
    for f0 in [1.5, 2.5] {
        let sel = |m: Mode| -> Vec<&Trial> {
            trials
                .iter()
                .filter(|t| t.f0 == f0 && t.mode == m)
                .collect()
        };
        let most = |m: Mode| sel(m).iter().filter(|t| t.share_within > 0.5).count();
        let med = |m: Mode| median(sel(m).iter().map(|t| t.share_within).collect());
        let assist = sel(Mode::Assist);
        let levels: Vec<f64> = assist.iter().map(|t| t.mean_assistance).collect();
        let max = levels.iter().cloned().fold(f64::NAN, f64::max);
        let less = levels.iter().filter(|l| **l < 1.0).count();
        let reach: Vec<&&Trial> = assist
            .iter()
            .filter(|a| {
                let get = |m: Mode| {
                    trials
                        .iter()
                        .find(|t| t.f0 == f0 && t.code == a.code && t.mode == m)
                        .map_or(f64::NAN, |t| t.mean_metric)
                };
                reachable(a.target, get(Mode::On), get(Mode::Off))
            })
            .collect();
        let reach_held = reach.iter().filter(|t| t.share_within > 0.5).count();
        println!(
            "| {f0} | {} / {} / {} of {} | {:.0}% / {:.0}% / {:.0}% | {:.2}, {:.2} | {less} of {} | {} of {} | {reach_held} of {} |",
            most(Mode::Assist),
            most(Mode::On),
            most(Mode::Off),
            assist.len(),
            100.0 * med(Mode::Assist),
            100.0 * med(Mode::On),
            100.0 * med(Mode::Off),
            median(levels.clone()),
            max,
            assist.len(),
            reach.len(),
            assist.len(),
            reach.len()
        );
        summary.push(json!({"f0_hz": f0,
            "trials_over_half_within": {"assist": most(Mode::Assist), "on": most(Mode::On), "off": most(Mode::Off)},
            "median_share_within": {"assist": med(Mode::Assist), "on": med(Mode::On), "off": med(Mode::Off)},
            "mean_assistance_assist_median": median(levels), "mean_assistance_assist_max": max,
            "reachable_targets": reach.len(), "reachable_trials_over_half_within": reach_held}));
    }
    if hindsight {
        println!();
        println!("| participant | f0 (Hz) | best fixed level in hindsight | its share within |");
        println!("|---|---|---|---|");
        for (f0, code, share, level) in &best_fixed {
            println!("| {code} | {f0} | {level} | {:.0}% |", 100.0 * share);
        }
        for f0 in [1.5, 2.5] {
            let held = best_fixed.iter().filter(|b| b.0 == f0 && b.2 > 0.5).count();
            println!("hindsight {f0} Hz: {held} of 13 trials held by their best fixed level");
        }
    }
    if ceiling_trials > 1 {
        noise_ceiling(
            &base,
            cohort,
            ceiling_trials,
            ceiling_level,
            (window_s, run_in_s, duration_s),
        )?;
    }
    println!();
    println!(
        "{}",
        serde_json::to_string(
            &json!({"config": cfg, "cohort": cohort, "target_fraction": fraction, "duration_s": duration_s,
                "calibration_s": CALIBRATION_S, "calibration": calib, "per_trial": per,
                "summary": summary})
        )?
    );
    Ok(())
}
