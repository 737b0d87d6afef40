//! Assist-as-needed and the streaming QADR estimator on simulated trials:
//! - the estimator equals the batch method (the assessment library's `score`) on every window
//!   of recorded moderate-severe stroke trials at 1.5 and 2.5 Hz;
//! - the controller runs in the trial loop: the rendered haptic force follows the logged level;
//! - it regulates the simulated participant: started away from the target, its metric error
//!   shrinks over the trial, while a fixed level's does not;
//! - `Interact` takes a per-period level and the controller's settings, and refuses bad ones
//!   by name.

use dyad_assessment::stream::{Estimator, StreamConfig};
use dyad_assessment::{Input, Method, Params, score};
use dyad_device_sim::Participant;
use dyad_device_sim::assist::AssistConfig;
use dyad_device_sim::trial::{TrialRun, run_trial_with_assist, simulated_setup};
use dyad_device_sim::{
    ArmRole, BallMotion, Conditions, Group, ParticipantSpec, Recording, Side, TaskKind, TrialSpec,
    run_trial,
};
use dyad_proto::common::v1 as common;
use dyad_proto::device::v1 as pb;
use tokio_stream::StreamExt;
use tonic::Code;

fn paretic(resonance_hz: f64, ue_fma: u32, haptics: bool, seed: u64) -> TrialSpec {
    TrialSpec::new(
        Conditions {
            task: TaskKind::BallInBowl,
            resonance_hz,
            haptics,
            ball: BallMotion::Moving,
            side: Side::Left,
            arm_role: ArmRole::Paretic,
            loading_fraction: 0.0,
            duration_s: 0.0,
        },
        ParticipantSpec {
            group: Group::Stroke,
            ue_fma,
            seed,
            person_seed: Some(seed ^ 0xA55),
        },
    )
}

fn channel<'a>(rec: &'a Recording, name: &str) -> &'a [f64] {
    rec.channel(name)
        .unwrap_or_else(|| panic!("no channel {name}"))
}

#[test]
fn the_estimator_equals_the_batch_method_on_every_window_of_simulated_trials() {
    let mut windows = 0;
    for (f0, fma, seed) in [(1.5, 30, 3), (2.5, 17, 4), (1.5, 9, 5), (2.5, 26, 6)] {
        let rec = run_trial(&paretic(f0, fma, true, seed)).unwrap();
        let (fx, fy) = (channel(&rec, "fx"), channel(&rec, "fy"));
        let (lifted, green) = (channel(&rec, "lifted"), channel(&rec, "green"));
        let fs = rec.sample_rate_hz;
        let params = Params::resonant(f0, 0.6);
        for (window, hop) in [(100, 1), (160, 4)] {
            let mut e = Estimator::new(StreamConfig {
                sample_rate_hz: fs,
                window_samples: window,
                hop_samples: hop,
                params,
            })
            .unwrap();
            let mut seen = 0;
            let mut excluded = 0;
            for i in 0..fx.len() {
                let valid = lifted[i] == 1.0 && green[i] == 0.0;
                let Some(u) = e.push(fx[i], fy[i], valid) else {
                    continue;
                };
                let (a, b) = (u.first_sample as usize, u.last_sample as usize + 1);
                let s = score(
                    &Input {
                        sample_rate_hz: fs,
                        fx: &fx[a..b],
                        fy: &fy[a..b],
                        lifted: Some(&lifted[a..b]),
                        green: Some(&green[a..b]),
                    },
                    &params,
                    Method::Standard,
                )
                .unwrap();
                assert_eq!(u.excluded, s.excluded, "{f0} Hz window {a}..{b}");
                assert_eq!(u.valid_samples, s.valid_samples);
                let d = (u.energy_at_resonance.unwrap() - s.energy_at_resonance.unwrap()).abs();
                assert!(d <= 1e-9, "{f0} Hz window {a}..{b}: {d}");
                assert!((u.median_frequency_hz - s.median_frequency_hz).abs() <= 1e-9);
                for (p, q) in u.energy_at_frequency.iter().zip(&s.energy_at_frequency) {
                    assert!((p.1 - q.1).abs() <= 1e-9);
                }
                seen += 1;
                excluded += usize::from(u.excluded.is_some());
            }
            assert_eq!(seen, (fx.len() - window) / hop + 1);
            assert!(excluded < seen, "some windows carry a metric");
            windows += seen;
        }
    }
    assert!(windows > 2000, "{windows}");
}

/// The streaming energy@resonance (window `window_s`, hop 1) of a recording: (end time s,
/// metric) of every window that carries one.
fn streaming_metric(rec: &Recording, f0: f64, window_s: f64) -> Vec<(f64, f64)> {
    let fs = rec.sample_rate_hz;
    let (fx, fy) = (channel(rec, "fx"), channel(rec, "fy"));
    let (lifted, green) = (channel(rec, "lifted"), channel(rec, "green"));
    let mut e = Estimator::new(StreamConfig {
        sample_rate_hz: fs,
        window_samples: (window_s * fs).round() as usize,
        hop_samples: 1,
        params: Params::resonant(f0, 0.6),
    })
    .unwrap();
    let mut out = Vec::new();
    for i in 0..fx.len() {
        if let Some(u) = e.push(fx[i], fy[i], lifted[i] == 1.0 && green[i] == 0.0)
            && u.excluded.is_none()
            && let Some(m) = u.energy_at_resonance
        {
            out.push(((i + 1) as f64 / fs, m));
        }
    }
    out
}

/// Mean |target - metric| over the windows ending in [from, to) s.
fn mean_error(m: &[(f64, f64)], target: f64, from: f64, to: f64) -> f64 {
    let e: Vec<f64> = m
        .iter()
        .filter(|(t, _)| *t >= from && *t < to)
        .map(|(_, v)| (target - v).abs())
        .collect();
    assert!(!e.is_empty(), "no window in [{from}, {to})");
    e.iter().sum::<f64>() / e.len() as f64
}

#[test]
fn the_controller_regulates_the_simulated_participant_where_a_fixed_level_does_not() {
    // A moderate-severe participant (UE-FMA 31) at 1.5 Hz, 60 s trials, one trial seed for
    // every run (common random numbers), the study's controller: 20 s window, integral gain
    // 2 per s, rate limit 0.5 per s, no feed-forward, so it starts where it is told to.
    let (f0, window_s) = (1.5, 20.0);
    let mut sp = paretic(f0, 31, true, 7000);
    sp.participant.person_seed = Some(9100);
    sp.conditions.duration_s = 60.0;
    let fixed = |level: f64| {
        let (mut participant, setup) = simulated_setup(&sp).unwrap();
        let mut run = TrialRun::new(&sp, setup, participant.describe()).unwrap();
        run.set_assistance(level).unwrap();
        while !run.is_done() {
            run.advance(&mut participant, None).unwrap();
        }
        streaming_metric(&run.finish(None).unwrap(), f0, window_s)
    };
    let (at0, at1) = (fixed(0.0), fixed(1.0));
    // The person's static map over the last 20 s (three full windows' worth of the trial).
    let (m0, m1) = (
        at0.iter()
            .filter(|(t, _)| *t >= 40.0)
            .map(|x| x.1)
            .sum::<f64>()
            / at0.iter().filter(|(t, _)| *t >= 40.0).count() as f64,
        at1.iter()
            .filter(|(t, _)| *t >= 40.0)
            .map(|x| x.1)
            .sum::<f64>()
            / at1.iter().filter(|(t, _)| *t >= 40.0).count() as f64,
    );
    assert!(
        m1 - m0 > 0.1,
        "the haptic cue must move this person's metric for the test to mean anything: \
         {m0:.3} at level 0, {m1:.3} at level 1"
    );
    // Up: a target a quarter of the range below full help, from level 0; down: midway, from
    // level 1. Each against the fixed level it started from. (Human model v4 gave the whole
    // benefit at any level above 0; since v5 the felt cue's share grows with the level.)
    for (target, start, fixed_run) in [
        (m1 - 0.25 * (m1 - m0), 0.0, &at0),
        (m0 + 0.5 * (m1 - m0), 1.0, &at1),
    ] {
        let cfg = AssistConfig {
            target,
            window_s,
            initial_level: start,
            gain_per_s: 2.0,
            ..AssistConfig::default()
        };
        let rec = run_trial_with_assist(&sp, cfg).unwrap();
        let m = streaming_metric(&rec, f0, window_s);
        let first = mean_error(&m, target, 20.0, 25.0);
        let late = mean_error(&m, target, 45.0, 60.1);
        let fixed_late = mean_error(fixed_run, target, 45.0, 60.1);
        let log = rec.summary.assist.expect("the controller's log");
        let moved = log
            .changes
            .iter()
            .map(|c| (c.new - start).abs())
            .fold(0.0, f64::max);
        assert!(
            late < 0.5 * first && late < 0.5 * fixed_late,
            "target {target:.3} from level {start}: error {first:.3} in the first windows, \
             {late:.3} in the last 15 s; fixed level {start}: {fixed_late:.3}"
        );
        assert!(moved > 0.5, "the level moved by {moved}");
    }
}

#[test]
fn the_controller_sets_the_rendered_haptic_level_and_logs_every_change() {
    let cfg = AssistConfig {
        target: 0.55,
        ..AssistConfig::default()
    };
    let rec = run_trial_with_assist(&paretic(1.5, 21, true, 8), cfg).unwrap();
    let log = rec.summary.assist.clone().expect("the controller's log");
    assert!(!log.changes.is_empty());
    let fs = rec.sample_rate_hz;
    let mut level = cfg.initial_level;
    let mut prev_t = 0.0;
    for c in &log.changes {
        assert_eq!(c.old, level, "changes chain");
        assert!((0.0..=1.0).contains(&c.new));
        assert!(
            (c.new - c.old).abs() <= cfg.max_rate_per_s / fs + 1e-12,
            "{c:?}"
        );
        // Up when the metric is below the target, down when above.
        assert_eq!(c.new > c.old, c.metric < cfg.target, "{c:?}");
        assert!(c.t_s >= cfg.window_s - 1e-9 && c.t_s >= prev_t);
        prev_t = c.t_s;
        level = c.new;
    }
    // The recorded haptic force (0.5 N at level 1) follows the level in effect: sample k
    // (period [k/fs, (k+1)/fs)) runs on the level set by changes up to time k/fs.
    let (hx, hy) = (channel(&rec, "haptic_fx"), channel(&rec, "haptic_fy"));
    let mut j = 0;
    let mut level = cfg.initial_level;
    let mut level_sum = 0.0;
    for k in 0..hx.len() {
        let t = k as f64 / fs;
        while j < log.changes.len() && log.changes[j].t_s <= t + 1e-9 {
            level = log.changes[j].new;
            j += 1;
        }
        level_sum += level;
        let m = hx[k].hypot(hy[k]);
        if m > 0.0 {
            assert!(
                (m - 0.5 * level).abs() < 1e-9,
                "sample {k}: {m} vs level {level}"
            );
        }
    }
    let mean = level_sum / hx.len() as f64;
    assert!((rec.summary.mean_assistance - mean).abs() < 1e-9);
    assert_eq!(log.mean_level, rec.summary.mean_assistance);
    assert!(log.updates > 0 && (0.0..=1.0).contains(&log.share_within_0_05));
    // Without the controller: full level with haptics on, none with haptics off.
    let on = run_trial(&paretic(1.5, 21, true, 8)).unwrap();
    assert_eq!(on.summary.mean_assistance, 1.0);
    assert!(on.summary.assist.is_none());
    let off = run_trial(&paretic(1.5, 21, false, 8)).unwrap();
    assert_eq!(off.summary.mean_assistance, 0.0);
    // The controller needs haptics on, and bad settings are refused by name.
    let e = run_trial_with_assist(&paretic(1.5, 21, false, 8), cfg).unwrap_err();
    assert!(e.to_string().contains("haptics on"), "{e}");
    let e = run_trial_with_assist(
        &paretic(1.5, 21, true, 8),
        AssistConfig { target: 1.2, ..cfg },
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("assist.target = 1.2"), "{e}");
}

async fn device() -> pb::device_simulator_client::DeviceSimulatorClient<tonic::transport::Channel> {
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap();
    tokio::spawn(async move {
        dyad_device_sim::serve(
            l,
            &dyad_kit::server::Limits::default(),
            std::future::pending(),
        )
        .await
    });
    for _ in 0..500 {
        if let Ok(ch) = tonic::transport::Channel::from_shared(format!("http://{addr}"))
            .unwrap()
            .connect()
            .await
        {
            return pb::device_simulator_client::DeviceSimulatorClient::new(ch);
        }
        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
    }
    panic!("cannot connect");
}

fn config(assist: Option<pb::AssistConfig>, haptics: bool) -> pb::InteractInput {
    pb::InteractInput {
        config: Some(pb::InteractConfig {
            conditions: Some(common::TrialConditions {
                task: common::Task::BallInBowl as i32,
                resonance_hz: 1.5,
                haptics,
                side: common::Side::Right as i32,
                arm_role: common::ArmRole::Unaffected as i32,
                duration_s: 10.0,
                ..Default::default()
            }),
            clock: pb::Clock::Lockstep as i32,
            seed: 3,
            assist,
            ..Default::default()
        }),
        ..Default::default()
    }
}

fn force(k: usize, assistance: Option<f64>) -> pb::InteractInput {
    let t = k as f64 / 20.0;
    pb::InteractInput {
        fx: 3.0 * (std::f64::consts::TAU * 1.5 * t).sin(),
        fy: 2.0 * (std::f64::consts::TAU * 1.5 * t).cos(),
        // A device that measures its height: the arm held lifted 5 cm above the table.
        z: Some(0.05),
        assistance,
        ..Default::default()
    }
}

async fn interact(
    msgs: Vec<pb::InteractInput>,
) -> (Vec<pb::InteractOutput>, Option<tonic::Status>) {
    let mut d = device().await;
    let mut out = match d.interact(tokio_stream::iter(msgs)).await {
        Ok(r) => r.into_inner(),
        Err(s) => return (Vec::new(), Some(s)),
    };
    let mut frames = Vec::new();
    while let Some(f) = out.next().await {
        match f {
            Ok(f) => frames.push(f),
            Err(s) => return (frames, Some(s)),
        }
    }
    (frames, None)
}

#[tokio::test]
async fn interact_takes_a_level_per_period_and_the_controller() {
    // A client-set level: 1 for 60 periods, then 0.25, then 0 (the output frames say which
    // level is in effect, and the haptic force they carry is scaled by it).
    let mut msgs = vec![config(None, true)];
    for k in 0..200 {
        let level = match k {
            60 => Some(0.25),
            140 => Some(0.0),
            _ => None,
        };
        msgs.push(force(k, level));
    }
    let (frames, err) = interact(msgs).await;
    assert!(err.is_none(), "{err:?}");
    let states: Vec<_> = frames.iter().filter(|f| f.frame.is_some()).collect();
    assert_eq!(states.len(), 200);
    let mut scaled = 0;
    for (k, f) in states.iter().enumerate() {
        let want = if k < 60 {
            1.0
        } else if k < 140 {
            0.25
        } else {
            0.0
        };
        assert_eq!(f.assistance, want, "frame {k}");
        let m = f.haptic_fx.hypot(f.haptic_fy);
        if m > 0.0 {
            assert!((m - 0.5 * want).abs() < 1e-9, "frame {k}: {m}");
            scaled += usize::from(want == 0.25);
        }
        if want == 0.0 {
            assert_eq!(m, 0.0);
        }
    }
    assert!(scaled > 0, "the 0.25 level was rendered");
    let summary = frames.last().unwrap().summary.clone().unwrap();
    assert_eq!(summary.status, pb::TrialStatus::Complete as i32);
    let mean = (60.0 + 0.25 * 80.0) / 200.0;
    assert!(
        (summary.mean_assistance - mean).abs() < 1e-12,
        "{}",
        summary.mean_assistance
    );
    assert!(summary.assist_json.is_empty());

    // The controller on: its log reaches the summary as JSON.
    let mut msgs = vec![config(
        Some(pb::AssistConfig {
            target: 0.5,
            ..Default::default()
        }),
        true,
    )];
    // The forces of a simulated person's trial of the same conditions (they shake the ball
    // out of the green, so the windows carry a metric).
    let person = TrialSpec::new(
        Conditions {
            task: TaskKind::BallInBowl,
            resonance_hz: 1.5,
            haptics: true,
            ball: BallMotion::Moving,
            side: Side::Right,
            arm_role: ArmRole::Unaffected,
            loading_fraction: 0.0,
            duration_s: 10.0,
        },
        ParticipantSpec {
            group: Group::AbleBodied,
            ue_fma: 66,
            seed: 3,
            person_seed: Some(3),
        },
    );
    let rec = run_trial(&person).unwrap();
    let (fx, fy, fz) = (
        channel(&rec, "fx"),
        channel(&rec, "fy"),
        channel(&rec, "fz"),
    );
    msgs.extend((0..200).map(|k| pb::InteractInput {
        fx: fx[k],
        fy: fy[k],
        fz: fz[k],
        ..Default::default()
    }));
    let (frames, err) = interact(msgs).await;
    assert!(err.is_none(), "{err:?}");
    let summary = frames.last().unwrap().summary.clone().unwrap();
    let log: serde_json::Value = serde_json::from_str(&summary.assist_json).unwrap();
    assert_eq!(log["config"]["target"], 0.5);
    let changes = log["changes"].as_array().unwrap();
    assert!(!changes.is_empty());
    for c in changes {
        for k in ["t_s", "old", "new", "metric"] {
            assert!(c[k].is_number(), "{c}");
        }
    }
    let last_level = changes.last().unwrap()["new"].as_f64().unwrap();
    assert_eq!(frames[frames.len() - 2].assistance, last_level);
}

#[tokio::test]
async fn interact_refuses_bad_levels_and_settings_by_name() {
    let cases: Vec<(Vec<pb::InteractInput>, Code, &str)> = vec![
        (
            vec![config(None, true), force(0, Some(1.5))],
            Code::InvalidArgument,
            "assistance = 1.5",
        ),
        (
            vec![
                config(
                    Some(pb::AssistConfig {
                        target: 0.5,
                        ..Default::default()
                    }),
                    true,
                ),
                force(0, Some(0.5)),
            ],
            Code::FailedPrecondition,
            "assistance: the assist-as-needed controller sets the level",
        ),
        (
            vec![config(
                Some(pb::AssistConfig {
                    target: 1.0,
                    ..Default::default()
                }),
                true,
            )],
            Code::InvalidArgument,
            "config.assist.target = 1",
        ),
        (
            vec![config(
                Some(pb::AssistConfig {
                    target: 0.0,
                    ..Default::default()
                }),
                true,
            )],
            Code::InvalidArgument,
            "config.assist.target = 0",
        ),
        (
            vec![config(
                Some(pb::AssistConfig {
                    target: 0.5,
                    window_s: 0.5,
                    ..Default::default()
                }),
                true,
            )],
            Code::InvalidArgument,
            "config.assist.window_s = 0.5",
        ),
        (
            vec![config(
                Some(pb::AssistConfig {
                    target: 0.5,
                    ..Default::default()
                }),
                false,
            )],
            Code::InvalidArgument,
            "haptics on",
        ),
    ];
    for (msgs, code, needle) in cases {
        let (_, err) = interact(msgs).await;
        let s = err.expect("an error");
        assert_eq!(s.code(), code, "{}", s.message());
        assert!(
            s.message().contains(needle),
            "{} does not contain {needle}",
            s.message()
        );
    }
}

fn run_trial_request(haptics: bool, assist: Option<pb::AssistConfig>) -> pb::RunTrialRequest {
    pb::RunTrialRequest {
        conditions: Some(common::TrialConditions {
            task: common::Task::BallInBowl as i32,
            resonance_hz: 2.5,
            haptics,
            side: common::Side::Left as i32,
            arm_role: common::ArmRole::Paretic as i32,
            duration_s: 30.0,
            ..Default::default()
        }),
        participant: Some(pb::SimulatedParticipant {
            group: common::Group::Stroke as i32,
            ue_fma: 20,
            seed: 12,
        }),
        chunk_samples: 0,
        assist,
    }
}

#[tokio::test]
async fn run_trial_runs_the_controller_and_refuses_bad_settings_by_name() {
    let mut d = device().await;
    let assist = pb::AssistConfig {
        target: 0.5,
        ..Default::default()
    };
    let mut out = d
        .run_trial(run_trial_request(true, Some(assist)))
        .await
        .unwrap()
        .into_inner();
    let mut summary = None;
    while let Some(c) = out.next().await {
        summary = c.unwrap().summary.or(summary);
    }
    let summary = summary.expect("a summary");
    let log: serde_json::Value = serde_json::from_str(&summary.assist_json).unwrap();
    assert_eq!(log["config"]["target"], 0.5);
    assert_eq!(log["config"]["window_s"], 5.0);
    assert!(!log["changes"].as_array().unwrap().is_empty());
    assert_eq!(log["mean_level"].as_f64().unwrap(), summary.mean_assistance);
    assert!(summary.mean_assistance > 0.0 && summary.mean_assistance < 1.0);
    // The proportional term and the feed-forward from a calibration map reach the controller:
    // the first level is the map's for the target, and both are in the log.
    let pi = pb::AssistConfig {
        target: 0.3,
        window_s: 20.0,
        proportional_gain: 1.0,
        feedforward: Some(pb::AssistStaticMap {
            metric_at_min: 0.2,
            metric_at_max: 0.4,
        }),
        ..Default::default()
    };
    let mut out = d
        .run_trial(run_trial_request(true, Some(pi)))
        .await
        .unwrap()
        .into_inner();
    let mut summary = None;
    while let Some(c) = out.next().await {
        summary = c.unwrap().summary.or(summary);
    }
    let log: serde_json::Value =
        serde_json::from_str(&summary.expect("a summary").assist_json).unwrap();
    assert_eq!(log["config"]["proportional_gain"], 1.0);
    assert_eq!(log["config"]["feedforward"]["metric_at_max"], 0.4);
    assert_eq!(log["config"]["window_s"], 20.0);
    let first = log["changes"][0]["old"].as_f64().expect("a level change");
    assert!(
        (first - 0.5).abs() < 1e-9,
        "starts at the map's level: {log}"
    );
    let cases = [
        (
            run_trial_request(
                true,
                Some(pb::AssistConfig {
                    feedforward: Some(pb::AssistStaticMap {
                        metric_at_min: f64::NAN,
                        metric_at_max: 0.4,
                    }),
                    ..pi
                }),
            ),
            "feedforward.metric_at_min",
        ),
        (
            run_trial_request(
                true,
                Some(pb::AssistConfig {
                    proportional_gain: -1.0,
                    ..pi
                }),
            ),
            "proportional_gain",
        ),
        (
            run_trial_request(
                true,
                Some(pb::AssistConfig {
                    target: 1.5,
                    ..Default::default()
                }),
            ),
            "assist.target = 1.5",
        ),
        (
            run_trial_request(
                true,
                Some(pb::AssistConfig {
                    target: 0.5,
                    window_s: 0.3,
                    ..Default::default()
                }),
            ),
            "assist.window_s = 0.3",
        ),
        (
            run_trial_request(
                true,
                Some(pb::AssistConfig {
                    target: 0.5,
                    max_level: Some(2.0),
                    ..Default::default()
                }),
            ),
            "assist.max_level = 2",
        ),
        (run_trial_request(false, Some(assist)), "haptics on"),
    ];
    for (req, needle) in cases {
        let s = match d.run_trial(req).await {
            Err(s) => s,
            Ok(r) => {
                let mut r = r.into_inner();
                loop {
                    match r.next().await {
                        Some(Err(s)) => break s,
                        Some(Ok(_)) => continue,
                        None => panic!("no error for {needle}"),
                    }
                }
            }
        };
        assert_eq!(s.code(), Code::InvalidArgument, "{}", s.message());
        assert!(s.message().contains(needle), "{}", s.message());
    }
}
