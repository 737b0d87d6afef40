//! `Interact`: a device or a person in the loop (SPEC §1: "a bidirectional stream (forces
//! in, haptic force + game state out) is the contract").
//!
//! The first input configures the trial; every later input carries one period's forces.
//! Two clocks:
//! - **Lockstep**: each input advances exactly one recording period. The force is held over
//!   the period's physics substeps, exactly as [`ReplayParticipant`](crate::ReplayParticipant)
//!   holds a recorded sample, so lockstep and `RunReplay` give identical recordings.
//! - **Real time**: a dedicated OS thread paces the periods at the task's rate against
//!   absolute deadlines (`std::thread::sleep` has ~0.1 ms slack on Linux; tokio's timer
//!   wheel has 1 ms granularity, too coarse for a 2 ms p99 jitter budget at 100 Hz). A reader
//!   task forwards inputs to it. A period with no new input holds the last force
//!   (`missed_inputs`); an input for a period already run is applied to the next one
//!   (`late_inputs`). If the thread falls behind (the machine stalls), it runs the overdue
//!   periods back to back rather than skipping them, so the recording keeps its timing.
//!
//! Every stream ends with a summary frame. It is COMPLETE only when every period ran; a
//! client that stops early, disconnects or sends something invalid gets (if still there)
//! an ABORTED summary, followed by the error status in the invalid case. The simulator
//! stores nothing itself.

use std::time::{Duration, Instant};

use dyad_kit::Error;
use dyad_proto::device::v1 as pb;
use tokio::sync::mpsc;
use tonic::{Response, Status, Streaming};

use crate::assist::check_level;
use crate::participant::{HandForces, Observation, Participant};
use crate::server::convert::{
    assist_from_proto, conditions_from_proto, external_spec, header_to_proto, setup_from_proto,
    summary_to_proto,
};
use crate::server::stream::BoxStream;
use crate::trial::TrialRun;

/// Output frames buffered for a slow client; beyond this the trial is aborted rather than
/// the clock blocked (about 10 s at 100 Hz).
pub const OUTPUT_QUEUE_FRAMES: usize = 1024;
/// Inputs buffered for the real-time clock; a client that sends faster than the clock takes
/// them is slowed down by gRPC flow control, not buffered without bound.
pub const INPUT_QUEUE_FRAMES: usize = 1024;

/// A participant that returns one force for every step of a period (the held input).
struct Held(HandForces);

impl Participant for Held {
    fn force(&mut self, _obs: &Observation<'_>) -> HandForces {
        self.0
    }
}

/// One period's input, checked.
#[derive(Debug, Clone, Copy)]
struct Frame {
    index: Option<u64>,
    forces: HandForces,
    z: Option<f64>,
    /// The haptic assistance level from this period on, when the client sets it.
    assistance: Option<f64>,
}

/// Checks a force message (not the first one).
fn frame_from_input(msg: &pb::InteractInput) -> Result<Frame, Error> {
    if msg.config.is_some() {
        return Err(Error::FailedPrecondition(
            "config = present: the trial is already configured; only the first message carries a config"
                .into(),
        ));
    }
    for (name, v) in [
        ("fx", msg.fx),
        ("fy", msg.fy),
        ("fz", msg.fz),
        ("other_fx", msg.other_fx),
        ("other_fy", msg.other_fy),
    ] {
        dyad_kit::validate::finite(name, v)?;
    }
    if let Some(z) = msg.z
        && !(z.is_finite() && z.abs() <= 1.0)
    {
        return Err(Error::invalid(
            "z",
            z,
            "must be finite, within 1 m of the table",
        ));
    }
    Ok(Frame {
        index: msg.frame,
        forces: HandForces {
            primary: [msg.fx, msg.fy, msg.fz],
            other: [msg.other_fx, msg.other_fy],
        },
        z: msg.z,
        assistance: msg.assistance.map(check_level).transpose()?,
    })
}

/// The output frame after a period (or the header frame before any, with `frame` None).
fn state_frame(run: &TrialRun, frame: Option<u64>, held: bool) -> pb::InteractOutput {
    let s = run.robot().state();
    let h = run.haptic_force();
    pb::InteractOutput {
        t: run.time(),
        x: s.position[0],
        y: s.position[1],
        z: s.position[2],
        haptic_fx: h[0],
        haptic_fy: h[1],
        frame,
        vx: s.velocity[0],
        vy: s.velocity[1],
        vz: s.velocity[2],
        lifted: run.robot().lifted(),
        sample: if frame.is_some() {
            run.last_row().to_vec()
        } else {
            Vec::new()
        },
        held_input: held,
        header: None,
        channel_names: Vec::new(),
        summary: None,
        assistance: run.assistance(),
    }
}

fn header_frame(run: &TrialRun) -> pb::InteractOutput {
    let mut out = state_frame(run, None, false);
    out.header = Some(header_to_proto(
        run.spec(),
        run.total_samples(),
        run.config_json(),
    ));
    out.channel_names = run.channels().iter().map(|c| c.0.to_string()).collect();
    out
}

/// The closing frame: the summary (complete, or aborted with `reason`).
fn summary_frame(run: TrialRun, reason: Option<String>, jitter: &[f64]) -> pb::InteractOutput {
    let mut out = state_frame(&run, None, false);
    let mut summary = match run.finish(reason.clone()) {
        Ok(rec) => summary_to_proto(&rec.summary),
        Err(e) => {
            tracing::error!(error = %e, "interact recording failed its final check");
            pb::TrialSummary {
                status: pb::TrialStatus::Aborted as i32,
                abort_reason: "internal error".into(),
                ..Default::default()
            }
        }
    };
    if !jitter.is_empty() {
        let mut j = jitter.to_vec();
        j.sort_by(f64::total_cmp);
        let p99 = j[((j.len() as f64 * 0.99).ceil() as usize).clamp(1, j.len()) - 1];
        summary.period_jitter_p99_s = p99;
        summary.period_jitter_max_s = j[j.len() - 1];
    }
    if let Some(r) = &reason {
        tracing::warn!(reason = %r, samples = summary.samples, "interact trial aborted");
    }
    out.summary = Some(summary);
    out
}

/// Reads the configuring message and starts the trial; the response streams its frames.
pub async fn start(
    mut inputs: Streaming<pb::InteractInput>,
) -> Result<Response<BoxStream<pb::InteractOutput>>, Status> {
    let first = inputs.message().await?.ok_or_else(|| {
        Error::invalid(
            "config",
            "none",
            "the stream ended before the configuring first message",
        )
    })?;
    let config = first.config.as_ref().ok_or_else(|| {
        Error::invalid(
            "config",
            "none",
            "the first message must configure the trial",
        )
    })?;
    let conditions = conditions_from_proto(config.conditions.as_ref(), "config.conditions")?;
    dyad_kit::validate::finite("config.physics_rate_hz", config.physics_rate_hz)?;
    let spec =
        external_spec(conditions, config.seed, config.physics_rate_hz).map_err(|e| match e {
            Error::InvalidArgument(m) if !m.starts_with("config.") => {
                Error::InvalidArgument(format!("config.{m}"))
            }
            other => other,
        })?;
    let setup = setup_from_proto(&spec, config.calibration.as_ref(), "config.calibration")?;
    let clock = pb::Clock::try_from(config.clock);
    let mut run = TrialRun::new(
        &spec,
        setup,
        serde_json::json!({ "model": "interact", "clock": clock.map(|c| c.as_str_name()).unwrap_or("?") }),
    )?;
    if let Some(a) = &config.assist {
        run.enable_assist(assist_from_proto(a))
            .map_err(|e| match e {
                Error::InvalidArgument(m) => Error::InvalidArgument(format!("config.{m}")),
                other => other,
            })?;
    }
    let (tx, rx) = mpsc::channel(OUTPUT_QUEUE_FRAMES);
    match clock {
        Ok(pb::Clock::Lockstep) => {
            tokio::spawn(lockstep(run, inputs, tx));
        }
        Ok(pb::Clock::Realtime) => realtime(run, inputs, tx),
        Ok(pb::Clock::Unspecified) => {
            return Err(Error::invalid(
                "config.clock",
                "CLOCK_UNSPECIFIED",
                "required: CLOCK_REALTIME or CLOCK_LOCKSTEP",
            )
            .into());
        }
        Err(_) => return Err(Error::invalid("config.clock", config.clock, "unknown clock").into()),
    }
    Ok(Response::new(Box::pin(
        tokio_stream::wrappers::ReceiverStream::new(rx),
    )))
}

type Tx = mpsc::Sender<Result<pb::InteractOutput, Status>>;

/// Lockstep: one period per input.
async fn lockstep(mut run: TrialRun, mut inputs: Streaming<pb::InteractInput>, tx: Tx) {
    if tx.send(Ok(header_frame(&run))).await.is_err() {
        return;
    }
    loop {
        if run.is_done() {
            let _ = tx.send(Ok(summary_frame(run, None, &[]))).await;
            return;
        }
        let msg = match inputs.message().await {
            Ok(Some(m)) => m,
            Ok(None) => {
                let why = format!(
                    "the client ended the stream after {} of {} periods",
                    run.samples(),
                    run.total_samples()
                );
                let _ = tx.send(Ok(summary_frame(run, Some(why), &[]))).await;
                return;
            }
            Err(status) => {
                let why = format!("the client stream failed: {}", status.message());
                let _ = tx.send(Ok(summary_frame(run, Some(why), &[]))).await;
                return;
            }
        };
        let step = frame_from_input(&msg).and_then(|f| {
            let expected = run.samples() as u64;
            if let Some(i) = f.index
                && i != expected
            {
                return Err(Error::invalid(
                    "frame",
                    i,
                    &format!("out of order: lockstep expects frame {expected} next"),
                ));
            }
            if let Some(level) = f.assistance {
                run.set_assistance(level)?;
            }
            run.advance(&mut Held(f.forces), f.z)?;
            Ok(f.index.unwrap_or(expected))
        });
        match step {
            Ok(index) => {
                if tx
                    .send(Ok(state_frame(&run, Some(index), false)))
                    .await
                    .is_err()
                {
                    tracing::warn!(
                        samples = run.samples(),
                        "interact client left mid-trial; trial aborted"
                    );
                    return;
                }
            }
            Err(e) => {
                let _ = tx
                    .send(Ok(summary_frame(run, Some(e.to_string()), &[])))
                    .await;
                let _ = tx.send(Err(e.into())).await;
                return;
            }
        }
    }
}

/// What the reader task tells the clock thread.
enum Event {
    Input(Frame),
    /// The client half-closed its stream.
    End,
    /// The client's stream failed (disconnect, cancel).
    Gone(String),
    /// The client sent something invalid.
    Invalid(Error),
}

/// Real time: a reader task and a clock thread.
fn realtime(run: TrialRun, mut inputs: Streaming<pb::InteractInput>, tx: Tx) {
    let (ev_tx, ev_rx) = mpsc::channel::<Event>(INPUT_QUEUE_FRAMES);
    tokio::spawn(async move {
        let mut last_index: Option<u64> = None;
        loop {
            // When the clock thread is done (trial complete or aborted) the request stream is
            // dropped too, so a client that keeps its side open does not hold the call.
            let next = tokio::select! {
                m = inputs.message() => m,
                _ = ev_tx.closed() => return,
            };
            let ev = match next {
                Ok(Some(m)) => match frame_from_input(&m) {
                    Ok(f) => match (f.index, last_index) {
                        (Some(i), Some(last)) if i <= last => Event::Invalid(Error::invalid(
                            "frame",
                            i,
                            &format!("out of order: frames must increase (the last was {last})"),
                        )),
                        _ => {
                            last_index = f.index.or(last_index);
                            Event::Input(f)
                        }
                    },
                    Err(e) => Event::Invalid(e),
                },
                Ok(None) => Event::End,
                Err(s) => Event::Gone(s.message().to_string()),
            };
            let stop = !matches!(ev, Event::Input(_));
            if ev_tx.send(ev).await.is_err() || stop {
                return;
            }
        }
    });
    let spawned = std::thread::Builder::new()
        .name("interact-clock".into())
        .spawn(move || clock_thread(run, ev_rx, tx));
    if let Err(e) = spawned {
        tracing::error!(error = %e, "could not start the interact clock thread");
    }
}

fn clock_thread(mut run: TrialRun, mut events: mpsc::Receiver<Event>, tx: Tx) {
    let send = |msg: Result<pb::InteractOutput, Status>| -> Result<(), String> {
        tx.try_send(msg).map_err(|e| match e {
            mpsc::error::TrySendError::Full(_) => {
                format!(
                    "the client is not reading its output ({OUTPUT_QUEUE_FRAMES} frames queued)"
                )
            }
            mpsc::error::TrySendError::Closed(_) => "the client left".to_string(),
        })
    };
    if send(Ok(header_frame(&run))).is_err() {
        return;
    }
    let period = Duration::from_secs_f64(1.0 / run.spec().sample_rate_hz());
    let start = Instant::now();
    let mut held = HandForces::default();
    let mut held_z: Option<f64> = None;
    let mut level: Option<f64> = None;
    let mut pending: Option<Frame> = None;
    let mut last_tick: Option<Instant> = None;
    let mut jitter = Vec::with_capacity(run.total_samples());
    let mut abort: Option<(String, Option<Error>)> = None;
    let mut ended = false;
    while !run.is_done() {
        let k = run.samples() as u64;
        let deadline = start + period * (k as u32 + 1);
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
        let tick = Instant::now();
        if let Some(prev) = last_tick {
            jitter.push(((tick - prev).as_secs_f64() - period.as_secs_f64()).abs());
        }
        last_tick = Some(tick);
        // Take everything that arrived; the newest input due by now wins.
        let mut fresh = false;
        loop {
            if let Some(f) = pending
                && f.index.is_none_or(|i| i <= k)
            {
                if f.index.is_some_and(|i| i < k) {
                    run.count_late_input();
                }
                held = f.forces;
                held_z = f.z;
                level = f.assistance.or(level);
                fresh = true;
                pending = None;
            }
            if pending.is_some() || ended {
                break;
            }
            match events.try_recv() {
                Ok(Event::Input(f)) => pending = Some(f),
                Ok(Event::End) => ended = true,
                Ok(Event::Gone(why)) => {
                    abort = Some((format!("the client stream failed: {why}"), None));
                    break;
                }
                Ok(Event::Invalid(e)) => {
                    abort = Some((e.to_string(), Some(e)));
                    break;
                }
                Err(mpsc::error::TryRecvError::Empty) => break,
                Err(mpsc::error::TryRecvError::Disconnected) => {
                    ended = true;
                    break;
                }
            }
        }
        if abort.is_some() {
            break;
        }
        if ended && !fresh && pending.is_none() {
            abort = Some((
                format!(
                    "the client ended the stream after {} of {} periods",
                    run.samples(),
                    run.total_samples()
                ),
                None,
            ));
            break;
        }
        if !fresh {
            run.count_missed_input();
        }
        if let Some(l) = level.take()
            && let Err(e) = run.set_assistance(l)
        {
            abort = Some((e.to_string(), Some(e)));
            break;
        }
        if let Err(e) = run.advance(&mut Held(held), held_z) {
            abort = Some((e.to_string(), Some(e)));
            break;
        }
        if let Err(why) = send(Ok(state_frame(&run, Some(k), !fresh))) {
            tracing::warn!(reason = %why, samples = run.samples(), "interact trial aborted");
            return;
        }
    }
    match abort {
        None => {
            let _ = send(Ok(summary_frame(run, None, &jitter)));
        }
        Some((why, err)) => {
            let _ = send(Ok(summary_frame(run, Some(why), &jitter)));
            if let Some(e) = err {
                let _ = send(Err(e.into()));
            }
        }
    }
}
