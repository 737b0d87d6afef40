//! End-to-end tests of the device simulator's device-in-the-loop API over real gRPC:
//! Interact in lockstep reproduces RunReplay exactly, Interact in real time keeps pace, bad
//! input is refused with a status naming the field, and a client that stops early gets an
//! aborted (never a complete) trial.

use std::time::Instant;

use dyad_proto::common::v1::{self as cpb, ArmRole, BallMotion, Group, Side, Task};
use dyad_proto::device::v1 as dpb;
use dyad_tests::Harness;
use tonic::Code;

/// The tests of this file run one at a time: the real-time one measures pacing, and the
/// machine has 2 cores.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

type Device = dpb::device_simulator_client::DeviceSimulatorClient<tonic::transport::Channel>;

fn conditions(task: Task, f0: f64, duration_s: f64) -> cpb::TrialConditions {
    cpb::TrialConditions {
        task: task as i32,
        resonance_hz: f0,
        haptics: true,
        ball: BallMotion::Moving as i32,
        side: Side::Right as i32,
        arm_role: ArmRole::Unaffected as i32,
        loading_fraction: 0.0,
        duration_s,
    }
}

fn config(c: cpb::TrialConditions, clock: dpb::Clock, seed: u64) -> dpb::InteractInput {
    dpb::InteractInput {
        config: Some(dpb::InteractConfig {
            conditions: Some(c),
            clock: clock as i32,
            seed,
            calibration: None,
            physics_rate_hz: 0.0,
            assist: None,
        }),
        ..Default::default()
    }
}

fn force(frame: Option<u64>, fx: f64, fy: f64, fz: f64) -> dpb::InteractInput {
    dpb::InteractInput {
        fx,
        fy,
        fz,
        frame,
        ..Default::default()
    }
}

/// Sends `inputs` (all at once) and collects the outputs and the closing status, if any.
async fn interact(
    dev: &mut Device,
    inputs: Vec<dpb::InteractInput>,
) -> Result<(Vec<dpb::InteractOutput>, Option<tonic::Status>), tonic::Status> {
    let mut stream = dev
        .interact(futures_util::stream::iter(inputs))
        .await?
        .into_inner();
    let mut out = Vec::new();
    loop {
        match stream.message().await {
            Ok(Some(m)) => out.push(m),
            Ok(None) => return Ok((out, None)),
            Err(s) => return Ok((out, Some(s))),
        }
    }
}

/// Opens a real-time Interact call configured for `c`: the sender for further inputs and the
/// output stream.
async fn open_realtime(
    dev: &mut Device,
    c: cpb::TrialConditions,
) -> (
    tokio::sync::mpsc::Sender<dpb::InteractInput>,
    tonic::Streaming<dpb::InteractOutput>,
) {
    let (tx, rx) = tokio::sync::mpsc::channel::<dpb::InteractInput>(16);
    tx.send(config(c, dpb::Clock::Realtime, 1)).await.unwrap();
    let inputs =
        futures_util::stream::unfold(rx, |mut rx| async move { rx.recv().await.map(|m| (m, rx)) });
    let stream = dev.interact(inputs).await.unwrap().into_inner();
    (tx, stream)
}

async fn collect_chunks(
    mut s: tonic::Streaming<dpb::TrialChunk>,
) -> (dpb::TrialHeader, Vec<cpb::Channel>, dpb::TrialSummary) {
    let (mut header, mut summary) = (None, None);
    let mut channels: Vec<cpb::Channel> = Vec::new();
    while let Some(c) = s.message().await.unwrap() {
        header = c.header.or(header);
        summary = c.summary.or(summary);
        if let Some(ts) = c.samples {
            if channels.is_empty() {
                channels = ts.channels;
            } else {
                for (a, b) in channels.iter_mut().zip(ts.channels) {
                    a.values.extend(b.values);
                }
            }
        }
    }
    (header.unwrap(), channels, summary.unwrap())
}

#[tokio::test]
async fn interact_lockstep_with_30_s_of_recorded_forces_equals_run_replay() {
    let _serial = SERIAL.lock().await;
    let h = Harness::start().await.unwrap();
    let mut dev = h.device().await.unwrap();
    // 30 s of forces recorded from a simulated participant.
    let recorded = dev
        .run_trial(dpb::RunTrialRequest {
            conditions: Some(conditions(Task::BallInBowl, 1.5, 0.0)),
            participant: Some(dpb::SimulatedParticipant {
                group: Group::AbleBodied as i32,
                ue_fma: 66,
                seed: 11,
            }),
            chunk_samples: 0,
            assist: None,
        })
        .await
        .unwrap()
        .into_inner();
    let (_, rec_channels, _) = collect_chunks(recorded).await;
    let col =
        |chs: &[cpb::Channel], n: &str| chs.iter().find(|c| c.name == n).unwrap().values.clone();
    let (fx, fy, fz) = (
        col(&rec_channels, "fx"),
        col(&rec_channels, "fy"),
        col(&rec_channels, "fz"),
    );
    assert_eq!(fx.len(), 600);

    // The replay participant plays them.
    let replay = dev
        .run_replay(dpb::RunReplayRequest {
            conditions: Some(conditions(Task::BallInBowl, 1.5, 0.0)),
            forces: Some(dpb::ReplayForces {
                fx: fx.clone(),
                fy: fy.clone(),
                fz: fz.clone(),
                ..Default::default()
            }),
            seed: 42,
            calibration: None,
            chunk_samples: 250,
        })
        .await
        .unwrap()
        .into_inner();
    let (header, replay_channels, replay_summary) = collect_chunks(replay).await;
    assert_eq!(header.total_samples, 600);
    assert_eq!(replay_summary.status, dpb::TrialStatus::Complete as i32);

    // The same forces through Interact in lockstep.
    let mut inputs = vec![config(
        conditions(Task::BallInBowl, 1.5, 0.0),
        dpb::Clock::Lockstep,
        42,
    )];
    for k in 0..600 {
        inputs.push(force(Some(k as u64), fx[k], fy[k], fz[k]));
    }
    let (out, status) = interact(&mut dev, inputs).await.unwrap();
    assert!(status.is_none(), "{status:?}");
    assert_eq!(out.len(), 602, "header, 600 periods, summary");
    let names = out[0].channel_names.clone();
    assert_eq!(out[0].header.as_ref().unwrap().total_samples, 600);
    let summary = out[601].summary.clone().unwrap();
    assert_eq!(summary.status, dpb::TrialStatus::Complete as i32);
    assert_eq!(summary.task_score, replay_summary.task_score);
    assert_eq!(summary.samples, 600);
    let mut worst: f64 = 0.0;
    for (i, name) in names.iter().enumerate() {
        let replayed = col(&replay_channels, name);
        for k in 0..600 {
            let frame = &out[k + 1];
            assert_eq!(frame.frame, Some(k as u64));
            worst = worst.max((frame.sample[i] - replayed[k]).abs());
        }
    }
    assert!(worst <= 1e-9, "largest difference {worst}");
    h.stop().await.unwrap();
}

#[tokio::test]
async fn interact_in_real_time_keeps_the_task_rate() {
    let _serial = SERIAL.lock().await;
    let h = Harness::start().await.unwrap();
    let mut dev = h.device().await.unwrap();
    // Open loop records at 100 Hz: 2 s is 200 periods.
    let (tx, mut stream) = open_realtime(&mut dev, conditions(Task::OpenLoop, 0.0, 2.0)).await;
    let header = stream.message().await.unwrap().unwrap();
    assert_eq!(header.header.unwrap().sample_rate_hz, 100.0);
    let started = Instant::now();
    let mut arrivals = Vec::new();
    let mut summary = None;
    let mut frames = 0u64;
    while let Some(m) = stream.message().await.unwrap() {
        if let Some(s) = m.summary {
            summary = Some(s);
            break;
        }
        arrivals.push(Instant::now());
        frames += 1;
        // A device answers each state with its next force (a sine push on x).
        let fx = (std::f64::consts::TAU * 3.0 * m.t).sin();
        let _ = tx.send(force(Some(frames), fx, 0.0, 0.0)).await;
    }
    let elapsed = started.elapsed().as_secs_f64();
    // After the summary the server ends the call even though this client still holds its
    // side of the stream open (`tx` is alive here).
    let end = tokio::time::timeout(std::time::Duration::from_secs(10), stream.message()).await;
    assert!(
        matches!(end, Ok(Ok(None))),
        "the call did not end after the summary: {end:?}"
    );
    let summary = summary.unwrap();
    assert_eq!(
        summary.status,
        dpb::TrialStatus::Complete as i32,
        "{summary:?}"
    );
    assert_eq!(summary.samples, 200);
    assert_eq!(frames, 200);
    // The pace holds on average even when the machine is busy (an overdue period runs as
    // soon as it can; the clock does not drift). The 2 ms p99 jitter claim is measured by the
    // release benchmark on a quiet machine (docs/benchmarks.md): a debug test sharing
    // 2 cores with other builds cannot promise it.
    assert!(
        (1.8..3.0).contains(&elapsed),
        "200 periods at 100 Hz took {elapsed} s"
    );
    assert!(
        summary.period_jitter_p99_s > 0.0
            && summary.period_jitter_max_s >= summary.period_jitter_p99_s
    );
    // And as the client sees it: the median period is 10 ms.
    let mut periods: Vec<f64> = arrivals
        .windows(2)
        .map(|w| (w[1] - w[0]).as_secs_f64())
        .collect();
    periods.sort_by(f64::total_cmp);
    let median = periods[periods.len() / 2];
    assert!((median - 0.010).abs() < 0.003, "median period {median}");
    // The first period had no input yet: it ran on the held (zero) force and was counted.
    assert!(summary.missed_inputs >= 1, "{summary:?}");
    // The server lets go of the call once the trial is over, so it stops promptly (well
    // inside its drain timeout) while this client still holds its input stream open.
    let stopped = tokio::time::timeout(std::time::Duration::from_secs(5), h.stop()).await;
    assert!(
        matches!(stopped, Ok(Ok(()))),
        "stop with an open input stream: {stopped:?}"
    );
    drop(tx);
}

#[tokio::test]
async fn bad_interact_input_is_refused_naming_the_field() {
    let _serial = SERIAL.lock().await;
    let h = Harness::start().await.unwrap();
    let mut dev = h.device().await.unwrap();
    let ok = || {
        config(
            conditions(Task::BallInBowl, 1.0, 0.0),
            dpb::Clock::Lockstep,
            1,
        )
    };

    // Errors in the configuring message are refused before the stream starts.
    let mut bad_f0 = ok();
    bad_f0
        .config
        .as_mut()
        .unwrap()
        .conditions
        .as_mut()
        .unwrap()
        .resonance_hz = 4.5;
    let mut bad_duration = ok();
    bad_duration
        .config
        .as_mut()
        .unwrap()
        .conditions
        .as_mut()
        .unwrap()
        .duration_s = -1.0;
    let mut bad_task = ok();
    bad_task
        .config
        .as_mut()
        .unwrap()
        .conditions
        .as_mut()
        .unwrap()
        .task = 42;
    let mut bad_clock = ok();
    bad_clock.config.as_mut().unwrap().clock = 0;
    let cases = [
        (
            vec![force(None, 1.0, 0.0, 0.0)],
            Code::InvalidArgument,
            "config = none",
        ),
        (vec![], Code::InvalidArgument, "config = none"),
        (
            vec![bad_f0],
            Code::InvalidArgument,
            "config.conditions.resonance_hz = 4.5",
        ),
        (
            vec![bad_duration],
            Code::InvalidArgument,
            "config.conditions.duration_s = -1",
        ),
        (
            vec![bad_task],
            Code::InvalidArgument,
            "config.conditions.task = 42",
        ),
        (
            vec![bad_clock],
            Code::InvalidArgument,
            "config.clock = CLOCK_UNSPECIFIED",
        ),
    ];
    for (inputs, code, prefix) in cases {
        let e = match interact(&mut dev, inputs).await {
            Err(e) => e,
            Ok((_, Some(e))) => e,
            Ok((out, None)) => panic!("{prefix}: accepted, {} frames", out.len()),
        };
        assert_eq!(e.code(), code, "{prefix}: {}", e.message());
        assert!(e.message().starts_with(prefix), "{prefix}: {}", e.message());
    }

    // Errors mid-stream: an aborted summary, then the status.
    let mid = [
        (
            vec![
                ok(),
                force(Some(0), 0.0, 0.0, 0.0),
                force(Some(1), f64::NAN, 0.0, 0.0),
            ],
            Code::InvalidArgument,
            "fx = NaN",
        ),
        (
            vec![ok(), force(Some(0), 0.0, 0.0, 0.0), ok()],
            Code::FailedPrecondition,
            "config = present",
        ),
        (
            vec![
                ok(),
                force(Some(0), 0.0, 0.0, 0.0),
                force(Some(1), 0.0, 0.0, 0.0),
                force(Some(0), 0.0, 0.0, 0.0),
            ],
            Code::InvalidArgument,
            "frame = 0: out of order",
        ),
        (
            vec![ok(), force(Some(3), 0.0, 0.0, 0.0)],
            Code::InvalidArgument,
            "frame = 3: out of order",
        ),
    ];
    for (inputs, code, prefix) in mid {
        let sent = inputs.len();
        let (out, status) = interact(&mut dev, inputs).await.unwrap();
        let e = status.unwrap_or_else(|| panic!("{prefix}: no error"));
        assert_eq!(e.code(), code, "{prefix}: {}", e.message());
        assert!(e.message().starts_with(prefix), "{prefix}: {}", e.message());
        let summary = out.last().and_then(|m| m.summary.clone()).unwrap();
        assert_eq!(summary.status, dpb::TrialStatus::Aborted as i32, "{prefix}");
        assert!(summary.samples < sent as u64, "{prefix}");
        assert!(
            summary.abort_reason.starts_with(prefix),
            "{prefix}: {}",
            summary.abort_reason
        );
    }

    // RunTrial and RunReplay refuse the same way.
    let mut c = conditions(Task::BallInBowl, 1.0, -1.0);
    let e = dev
        .run_trial(dpb::RunTrialRequest {
            conditions: Some(c),
            participant: Some(dpb::SimulatedParticipant {
                group: Group::AbleBodied as i32,
                ue_fma: 66,
                seed: 1,
            }),
            chunk_samples: 0,
            assist: None,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(
        e.message().starts_with("conditions.duration_s = -1"),
        "{}",
        e.message()
    );
    c.duration_s = 1.0;
    let mut fx = vec![0.0; 20];
    fx[3] = f64::NAN;
    let e = dev
        .run_replay(dpb::RunReplayRequest {
            conditions: Some(c),
            forces: Some(dpb::ReplayForces {
                fx,
                fy: vec![0.0; 20],
                fz: vec![0.0; 20],
                ..Default::default()
            }),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(
        e.message().starts_with("forces.fx[3] = NaN"),
        "{}",
        e.message()
    );
    h.stop().await.unwrap();
}

#[tokio::test]
async fn a_client_that_leaves_mid_stream_never_gets_a_complete_trial() {
    let _serial = SERIAL.lock().await;
    let h = Harness::start().await.unwrap();
    let mut dev = h.device().await.unwrap();
    // Lockstep: 10 of 600 periods, then the client ends its stream.
    let mut inputs = vec![config(
        conditions(Task::BallInBowl, 1.0, 0.0),
        dpb::Clock::Lockstep,
        1,
    )];
    inputs.extend((0..10).map(|k| force(Some(k), 0.0, 0.0, 10.0)));
    let (out, status) = interact(&mut dev, inputs).await.unwrap();
    assert!(status.is_none());
    let summary = out.last().and_then(|m| m.summary.clone()).unwrap();
    assert_eq!(summary.status, dpb::TrialStatus::Aborted as i32);
    assert_eq!((summary.samples, summary.total_samples), (10, 600));
    assert!(
        summary.abort_reason.contains("after 10 of 600"),
        "{}",
        summary.abort_reason
    );

    // Real time: the client half-closes after a few frames.
    let (tx, mut stream) = open_realtime(&mut dev, conditions(Task::NailAndHammer, 0.0, 0.0)).await;
    let mut tx = Some(tx);
    let mut frames = 0;
    let summary = loop {
        let m = stream.message().await.unwrap().unwrap();
        if let Some(s) = m.summary {
            break s;
        }
        frames += 1;
        if frames == 5 {
            // The input stream ends.
            tx.take();
        }
    };
    assert_eq!(
        summary.status,
        dpb::TrialStatus::Aborted as i32,
        "{summary:?}"
    );
    // Five frames were the header and four periods.
    assert!(
        summary.samples >= 4 && summary.samples < summary.total_samples,
        "{summary:?}"
    );

    // A client that vanishes outright (the call dropped mid-trial) does not take the server
    // down: the next trial runs.
    let (tx2, mut stream) = open_realtime(&mut dev, conditions(Task::BallInBowl, 1.0, 0.0)).await;
    let _ = stream.message().await.unwrap();
    drop(stream);
    drop(tx2);
    let (out, status) = interact(
        &mut dev,
        vec![
            config(
                conditions(Task::BallInBowl, 1.0, 0.05),
                dpb::Clock::Lockstep,
                1,
            ),
            force(Some(0), 0.0, 0.0, 0.0),
        ],
    )
    .await
    .unwrap();
    assert!(status.is_none());
    assert_eq!(
        out.last().and_then(|m| m.summary.clone()).map(|s| s.status),
        Some(dpb::TrialStatus::Complete as i32)
    );
    h.stop().await.unwrap();
}
