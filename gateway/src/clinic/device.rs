//! Devices in the loop: a robot's client attaches to the gateway (AttachDevice) and plays the
//! trials of the sessions run on it. For each trial the gateway opens the device simulator's
//! Interact, forwards the client's measured forces to it and its frames (robot state, haptic
//! force to render) back, and assembles the recording from the frames' samples: the same
//! channels a simulated trial has, stored and scored the same way.

use super::*;

use super::trial::Recorded;
use crate::protocol::plan::{Assist, Conditions};
use dyad_proto::common::v1::Channel as SeriesChannel;
use std::sync::Mutex;
use tokio::sync::oneshot;

/// Frames buffered each way between the client and the simulator.
const FRAME_BUFFER: usize = 256;

/// A trial for the attached device to play.
struct Job {
    start: pb::DeviceTrialStart,
    seed: u64,
    /// Assist-as-needed settings of the trial's block, if any.
    assist: Option<Assist>,
    caller: Caller,
    deadline: Option<Instant>,
    reply: oneshot::Sender<Result<Recorded, Error>>,
}

struct Attached {
    hello: pb::DeviceHello,
    jobs: mpsc::Sender<Job>,
    /// Distinguishes this attachment from a later one under the same id.
    generation: u64,
}

/// The attached devices, by id.
#[derive(Default)]
pub(super) struct Devices {
    attached: Mutex<HashMap<String, Attached>>,
    generations: std::sync::atomic::AtomicU64,
}

impl std::fmt::Debug for Devices {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Devices")
    }
}

type Inbound = tonic::Streaming<pb::DeviceMessage>;
type Outbound = mpsc::Sender<Result<pb::GatewayMessage, Status>>;

fn msg(m: pb::gateway_message::Message) -> Result<pb::GatewayMessage, Status> {
    Ok(pb::GatewayMessage { message: Some(m) })
}

impl Devices {
    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Attached>> {
        self.attached.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// The lab calibration the device sent for one side.
    pub(super) fn calibration(&self, device_id: &str, side: i32) -> Option<dpb::Calibration> {
        let g = self.lock();
        let hello = &g.get(device_id)?.hello;
        if side == Side::Left as i32 {
            hello.left.clone()
        } else {
            hello.right.clone()
        }
    }

    /// Plays one trial on the attached device. UNAVAILABLE while no client is attached under
    /// `device_id` (the session retries, then pauses).
    #[allow(clippy::too_many_arguments)]
    pub(super) async fn record(
        &self,
        device_id: &str,
        session_id: &str,
        trial_id: &str,
        c: &Conditions,
        seed: u64,
        assist: Option<Assist>,
        caller: &Caller,
        deadline: Option<Instant>,
    ) -> Result<Recorded, Error> {
        let jobs = self
            .lock()
            .get(device_id)
            .map(|a| a.jobs.clone())
            .ok_or_else(|| Error::Unavailable(format!("device {device_id} is not attached")))?;
        let (reply, rx) = oneshot::channel();
        let job = Job {
            start: pb::DeviceTrialStart {
                session_id: session_id.into(),
                trial_id: trial_id.into(),
                conditions: Some(c.to_proto()),
                periods: 0,
            },
            seed,
            assist,
            caller: caller.clone(),
            deadline,
            reply,
        };
        jobs.send(job)
            .await
            .map_err(|_| Error::Unavailable(format!("device {device_id} detached")))?;
        rx.await
            .map_err(|_| Error::Unavailable(format!("device {device_id} detached mid-trial")))?
    }
}

impl Clinic {
    /// Serves one attached device's client until it leaves.
    pub(super) async fn attach(&self, mut inbound: Inbound, out: Outbound) -> Result<(), Error> {
        let hello = match inbound.message().await {
            Ok(Some(pb::DeviceMessage {
                message: Some(pb::device_message::Message::Hello(h)),
            })) => h,
            Ok(_) => {
                return Err(Error::invalid(
                    "message",
                    "input",
                    "the first message must be a hello with the device id",
                ));
            }
            Err(s) => return Err(Error::from_status("device client", &s)),
        };
        dyad_kit::validate::client_id("hello.device_id", &hello.device_id)?;
        let clock = dpb::Clock::try_from(hello.clock).unwrap_or(dpb::Clock::Unspecified);
        if clock == dpb::Clock::Unspecified {
            return Err(Error::invalid(
                "hello.clock",
                hello.clock,
                "required: CLOCK_REALTIME or CLOCK_LOCKSTEP",
            ));
        }
        let (jobs, mut job_rx) = mpsc::channel::<Job>(1);
        let id = hello.device_id.clone();
        let generation = self
            .devices
            .generations
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        {
            let mut g = self.devices.lock();
            if g.contains_key(&id) {
                return Err(Error::AlreadyExists(format!(
                    "device {id} is already attached"
                )));
            }
            g.insert(
                id.clone(),
                Attached {
                    hello,
                    jobs,
                    generation,
                },
            );
        }
        tracing::info!(device_id = %id, "device attached");
        let r = self
            .serve_device(&id, clock, &mut inbound, &out, &mut job_rx)
            .await;
        {
            let mut g = self.devices.lock();
            if g.get(&id).is_some_and(|a| a.generation == generation) {
                g.remove(&id);
            }
        }
        tracing::info!(device_id = %id, "device detached");
        r
    }

    async fn serve_device(
        &self,
        id: &str,
        clock: dpb::Clock,
        inbound: &mut Inbound,
        out: &Outbound,
        jobs: &mut mpsc::Receiver<Job>,
    ) -> Result<(), Error> {
        loop {
            tokio::select! {
                job = jobs.recv() => {
                    let Some(job) = job else { return Ok(()) };
                    let side = job.start.conditions.as_ref().map_or(0, |c| c.side);
                    let calibration = self.devices.calibration(id, side);
                    let (result, gone) = self.play(clock, calibration, job.start.clone(), job.seed, job.assist, &job.caller, job.deadline, inbound, out).await;
                    let end = pb::DeviceTrialEnd {
                        trial_id: job.start.trial_id.clone(),
                        complete: result.as_ref().is_ok_and(|r| r.summary.status == dpb::TrialStatus::Complete as i32),
                        reason: result.as_ref().err().map(ToString::to_string).unwrap_or_default(),
                    };
                    let _ = job.reply.send(result);
                    if gone || out.send(msg(pb::gateway_message::Message::End(end))).await.is_err() {
                        return Ok(());
                    }
                }
                m = inbound.message() => match m {
                    // Inputs between trials have no period to go to.
                    Ok(Some(_)) => {}
                    Ok(None) | Err(_) => return Ok(()),
                },
            }
        }
    }

    /// Plays one trial: returns the recording (or why not) and whether the client is gone.
    #[allow(clippy::too_many_arguments)]
    async fn play(
        &self,
        clock: dpb::Clock,
        calibration: Option<dpb::Calibration>,
        mut start: pb::DeviceTrialStart,
        seed: u64,
        assist: Option<Assist>,
        caller: &Caller,
        deadline: Option<Instant>,
        inbound: &mut Inbound,
        out: &Outbound,
    ) -> (Result<Recorded, Error>, bool) {
        let (itx, irx) = mpsc::channel::<dpb::InteractInput>(FRAME_BUFFER);
        let config = dpb::InteractInput {
            config: Some(dpb::InteractConfig {
                conditions: start.conditions,
                clock: clock as i32,
                seed,
                calibration,
                physics_rate_hz: 0.0,
                assist: assist.map(Assist::to_proto),
            }),
            ..Default::default()
        };
        if itx.send(config).await.is_err() {
            return (Err(Error::internal("interact input closed")), false);
        }
        let outputs = self
            .device
            .clone()
            .interact(down(
                caller,
                deadline,
                tokio_stream::wrappers::ReceiverStream::new(irx),
            ))
            .await;
        let mut outputs = match outputs {
            Ok(o) => o.into_inner(),
            Err(s) => return (Err(Error::from_status("device simulator", &s)), false),
        };
        let first = match outputs.message().await {
            Ok(Some(f)) => f,
            Ok(None) => {
                return (
                    Err(Error::Unavailable("device simulator sent no header".into())),
                    false,
                );
            }
            Err(s) => return (Err(Error::from_status("device simulator", &s)), false),
        };
        let Some(header) = first.header.clone() else {
            return (
                Err(Error::Unavailable(
                    "device simulator's first frame has no header".into(),
                )),
                false,
            );
        };
        let names = first.channel_names.clone();
        start.periods = header.total_samples;
        if out
            .send(msg(pb::gateway_message::Message::Start(start)))
            .await
            .is_err()
            || out
                .send(msg(pb::gateway_message::Message::Output(first)))
                .await
                .is_err()
        {
            return (Err(Error::Unavailable("device client left".into())), true);
        }
        let mut columns: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
        loop {
            tokio::select! {
                m = inbound.message() => match m {
                    Ok(Some(pb::DeviceMessage { message: Some(pb::device_message::Message::Input(i)) })) => {
                        // The simulator ends the stream on a bad input; its status says why.
                        let _ = itx.send(i).await;
                    }
                    Ok(Some(_)) => {}
                    // The client left: the simulator sees its input end and aborts the trial.
                    Ok(None) | Err(_) => {
                        return (Err(Error::Unavailable("device client left mid-trial".into())), true);
                    }
                },
                o = outputs.message() => match o {
                    Ok(Some(frame)) => {
                        if frame.frame.is_some() {
                            for (col, v) in columns.iter_mut().zip(&frame.sample) {
                                col.push(*v);
                            }
                        }
                        let summary = frame.summary.clone();
                        let gone = out.send(msg(pb::gateway_message::Message::Output(frame))).await.is_err();
                        if let Some(summary) = summary {
                            let series = TimeSeries {
                                sample_rate_hz: header.sample_rate_hz,
                                start_time_s: 0.0,
                                channels: names
                                    .iter()
                                    .zip(columns)
                                    .map(|(name, values)| SeriesChannel { name: name.clone(), unit: String::new(), values })
                                    .collect(),
                            };
                            return (Ok(Recorded { header, series, summary }), gone);
                        }
                        if gone {
                            return (Err(Error::Unavailable("device client left".into())), true);
                        }
                    }
                    Ok(None) => return (Err(Error::Unavailable("device simulator ended the trial without a summary".into())), false),
                    Err(s) => return (Err(Error::from_status("device simulator", &s)), false),
                },
            }
        }
    }
}
