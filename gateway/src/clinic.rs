//! The clinic session API (`dyad.clinic.v1.Clinic`).
//!
//! A session is a block of ball-in-bowl trials (resonances x arms x repetitions) in a
//! seeded random order. Each trial is run on the device simulator, stored in records with
//! its raw samples, scored by assessment, and its score stored, before it is reported.
//! Trial ids are derived from the session id and the trial's position, so running a session
//! id again resumes it: trials that already have a stored score are not run again.

use std::collections::{HashMap, HashSet};
use std::future::Future;
use std::net::SocketAddr;
use std::pin::Pin;
use std::time::{Duration, Instant};

use dyad_kit::Error;
use dyad_kit::auth::{Caller, Role};
use dyad_kit::records::Records;
use dyad_kit::server::Limits;
use dyad_proto::assessment::v1 as apb;
use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{self as cpb, ArmRole, BallMotion, Group, Side, Task, TimeSeries};
use dyad_proto::device::v1 as dpb;
use dyad_proto::records::v1 as rpb;
use futures_util::Stream;
use tokio::net::TcpListener;
use tokio::sync::mpsc;
use tonic::transport::Channel;
use tonic::{Request, Response, Status};

type DeviceClient = dpb::device_simulator_client::DeviceSimulatorClient<Channel>;
type AssessmentClient = apb::assessment_client::AssessmentClient<Channel>;

use dyad_proto::study::{DEFAULT_WINDOW_HZ, MAX_RESONANCE_HZ, MAX_UE_FMA, RESONANCES_HZ};
/// Default repetitions of each (resonance, arm) condition.
pub const DEFAULT_REPETITIONS: u32 = 2;
/// Most repetitions a block may ask for.
pub const MAX_REPETITIONS: u32 = 10;
/// Protocol name stored with demo-block sessions.
pub const PROTOCOL: &str = "demo-block";

/// Where the gateway finds the services it orchestrates.
#[derive(Debug, Clone, Copy)]
pub struct Downstream {
    pub device: SocketAddr,
    pub records: SocketAddr,
    pub assessment: SocketAddr,
}

fn channel(addr: SocketAddr) -> Channel {
    // A trial's simulation, storage or scoring: bounded well above the slowest of them.
    dyad_kit::client::lazy_channel(addr, Duration::from_secs(300))
}

/// The clinic service.
#[derive(Clone)]
pub struct Clinic {
    device: DeviceClient,
    records: Records,
    assessment: AssessmentClient,
}

impl Clinic {
    pub fn new(down: Downstream) -> Self {
        Clinic {
            device: dyad_kit::with_message_limits!(DeviceClient::new(channel(down.device))),
            records: Records::connect(down.records),
            assessment: dyad_kit::with_message_limits!(AssessmentClient::new(channel(
                down.assessment
            ))),
        }
    }
}

use dyad_kit::client::request as down;

fn from_status(service: &str) -> impl Fn(Status) -> Error + '_ {
    move |s| Error::from_status(service, &s)
}

/// Status records stores for a trial the device simulator completed.
const COMPLETED: &str = "completed";

/// The stored status of a recording, from the simulator's own summary.
fn trial_status(summary: &dpb::TrialSummary) -> Result<&'static str, Error> {
    match dpb::TrialStatus::try_from(summary.status) {
        Ok(dpb::TrialStatus::Complete) => Ok(COMPLETED),
        Ok(dpb::TrialStatus::Aborted) => Ok("aborted"),
        _ => Err(Error::Unavailable(format!(
            "device simulator sent a trial summary with status {}",
            summary.status
        ))),
    }
}

/// The channels assessment scores: both forces and the two validity masks.
fn scoring_series(series: &TimeSeries) -> TimeSeries {
    let pick = ["fx", "fy", "lifted", "green"];
    TimeSeries {
        sample_rate_hz: series.sample_rate_hz,
        start_time_s: 0.0,
        channels: series
            .channels
            .iter()
            .filter(|c| pick.contains(&c.name.as_str()))
            .cloned()
            .collect(),
    }
}

/// The key under which the gateway adds what it knows of a trial to the stored metrics.
pub const TRIAL_METRICS_KEY: &str = "trial";

/// A score's `metrics_json` as stored: every metric assessment returned, unchanged, and
/// beside them, under [`TRIAL_METRICS_KEY`], the task's own outcome from the simulator
/// (targets collected, time lifted and green) and the spectrum's bin width.
fn score_metrics(score: &apb::TrialScore, summary: &dpb::TrialSummary) -> Result<String, Error> {
    let mut metrics = if score.metrics_json.is_empty() {
        serde_json::Map::new()
    } else {
        match serde_json::from_str::<serde_json::Value>(&score.metrics_json) {
            Ok(serde_json::Value::Object(m)) => m,
            _ => {
                return Err(Error::Internal(
                    "assessment returned metrics_json that is not a JSON object".into(),
                ));
            }
        }
    };
    if metrics.contains_key(TRIAL_METRICS_KEY) {
        return Err(Error::Internal(format!(
            "assessment's metrics already hold a {TRIAL_METRICS_KEY:?} key"
        )));
    }
    metrics.insert(
        TRIAL_METRICS_KEY.into(),
        serde_json::json!({
            "targets_collected": summary.task_score,
            "lifted_s": summary.lifted_s,
            "green_s": summary.green_s,
            "spectrum_bin_width_hz": score.spectrum.as_ref().map(|s| s.bin_width_hz),
        }),
    );
    Ok(serde_json::Value::Object(metrics).to_string())
}

/// The trial as records stores it, with its raw samples.
fn stored_trial(
    block: &Block,
    t: &PlannedTrial,
    id: &str,
    seed: u64,
    status: &str,
    rec: Recorded,
) -> rpb::Trial {
    rpb::Trial {
        trial_id: id.into(),
        session_id: block.session_id.clone(),
        ordinal: t.ordinal,
        conditions: rec.header.conditions,
        status: status.into(),
        excluded: false,
        exclusion_reason: String::new(),
        series: Some(rec.series),
        config_json: rec.header.config_json,
        seed,
        created_at: String::new(),
        task_score: rec.summary.task_score,
    }
}

/// One planned trial of a block.
#[derive(Debug, Clone, Copy)]
struct PlannedTrial {
    ordinal: u32,
    resonance_hz: f64,
    side: Side,
    role: ArmRole,
}

/// A validated RunSession request.
#[derive(Debug, Clone)]
struct Block {
    session_id: String,
    participant_id: String,
    seed: u64,
    window_hz: f64,
    haptics: bool,
    trials: Vec<PlannedTrial>,
}

fn validate_enrol(r: &pb::EnrolParticipantRequest) -> Result<(), Error> {
    dyad_kit::validate::client_id("participant_id", &r.participant_id)?;
    if r.ue_fma_total > MAX_UE_FMA {
        return Err(Error::invalid(
            "ue_fma_total",
            r.ue_fma_total,
            &format!("must be in 0-{MAX_UE_FMA}"),
        ));
    }
    match Group::try_from(r.group) {
        Ok(Group::AbleBodied | Group::Stroke) => Ok(()),
        _ => Err(Error::invalid(
            "group",
            r.group,
            "must be able-bodied (1) or stroke (2)",
        )),
    }
}

/// The arms a participant uses and each arm's role.
fn arms(group: Group, affected: Side) -> Result<[(Side, ArmRole); 2], Error> {
    Ok(match group {
        Group::Stroke => {
            let role = |s: Side| {
                if s == affected {
                    ArmRole::Paretic
                } else {
                    ArmRole::Nonparetic
                }
            };
            if affected == Side::Unspecified {
                return Err(Error::FailedPrecondition(
                    "participant is a stroke survivor with no affected side recorded".into(),
                ));
            }
            [
                (Side::Left, role(Side::Left)),
                (Side::Right, role(Side::Right)),
            ]
        }
        _ => [
            (Side::Left, ArmRole::Unaffected),
            (Side::Right, ArmRole::Unaffected),
        ],
    })
}

fn plan_block(r: &pb::RunSessionRequest, arms: [(Side, ArmRole); 2]) -> Result<Block, Error> {
    dyad_kit::validate::client_id("participant_id", &r.participant_id)?;
    dyad_kit::validate::client_id("session_id", &r.session_id)?;
    let session_id = r.session_id.clone();
    let repetitions = if r.repetitions == 0 {
        DEFAULT_REPETITIONS
    } else {
        r.repetitions
    };
    if repetitions > MAX_REPETITIONS {
        return Err(Error::invalid(
            "repetitions",
            repetitions,
            "must be at most 10",
        ));
    }
    let resonances = if r.resonances_hz.is_empty() {
        RESONANCES_HZ.to_vec()
    } else {
        r.resonances_hz.clone()
    };
    for (i, f) in resonances.iter().enumerate() {
        if !(f.is_finite() && *f > 0.0 && *f <= MAX_RESONANCE_HZ) {
            return Err(Error::invalid(
                &format!("resonances_hz[{i}]"),
                f,
                "must be in (0, 4] Hz",
            ));
        }
    }
    if resonances.len() > 16 {
        return Err(Error::invalid(
            "resonances_hz",
            resonances.len(),
            "at most 16 resonances",
        ));
    }
    let window_hz = if r.window_hz == 0.0 {
        DEFAULT_WINDOW_HZ
    } else {
        r.window_hz
    };
    if !(window_hz.is_finite() && window_hz > 0.0 && window_hz <= 8.0) {
        return Err(Error::invalid(
            "window_hz",
            window_hz,
            "must be in (0, 8] Hz",
        ));
    }
    let mut conditions = Vec::new();
    for _ in 0..repetitions {
        for (side, role) in arms {
            for f in &resonances {
                conditions.push((*f, side, role));
            }
        }
    }
    // Randomized trial order (the thesis's protocols randomize conditions), seeded.
    dyad_kit::rng::SplitMix64::new(r.seed).shuffle(&mut conditions);
    let trials = conditions
        .into_iter()
        .enumerate()
        .map(|(i, (resonance_hz, side, role))| PlannedTrial {
            ordinal: i as u32,
            resonance_hz,
            side,
            role,
        })
        .collect();
    Ok(Block {
        session_id,
        participant_id: r.participant_id.clone(),
        seed: r.seed,
        window_hz,
        haptics: r.haptics,
        trials,
    })
}

fn trial_id(session_id: &str, ordinal: u32) -> String {
    format!("{session_id}-t{ordinal:03}")
}

/// Appends a chunk's channels to the recording being assembled.
fn append(into: &mut TimeSeries, chunk: TimeSeries) -> Result<(), Error> {
    if into.channels.is_empty() {
        *into = chunk;
        return Ok(());
    }
    if chunk.channels.len() != into.channels.len() {
        return Err(Error::internal(
            "device simulator changed channels mid-recording",
        ));
    }
    for (dst, src) in into.channels.iter_mut().zip(chunk.channels) {
        if dst.name != src.name {
            return Err(Error::internal(
                "device simulator reordered channels mid-recording",
            ));
        }
        dst.values.extend(src.values);
    }
    Ok(())
}

/// What the simulator returned for one trial.
struct Recorded {
    header: dpb::TrialHeader,
    series: TimeSeries,
    summary: dpb::TrialSummary,
}

/// A participant's model parameters for the simulator.
#[derive(Debug, Clone, Copy)]
struct Who {
    group: Group,
    ue_fma: u32,
}

impl Clinic {
    async fn run_on_device(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        block: &Block,
        t: &PlannedTrial,
        who: Who,
        seed: u64,
    ) -> Result<Recorded, Error> {
        let req = dpb::RunTrialRequest {
            conditions: Some(cpb::TrialConditions {
                task: Task::BallInBowl as i32,
                resonance_hz: t.resonance_hz,
                haptics: block.haptics,
                ball: BallMotion::Moving as i32,
                side: t.side as i32,
                arm_role: t.role as i32,
                loading_fraction: 0.0,
                duration_s: 0.0,
            }),
            participant: Some(dpb::SimulatedParticipant {
                group: who.group as i32,
                ue_fma: who.ue_fma,
                seed,
            }),
            chunk_samples: 0,
        };
        let mut stream = self
            .device
            .clone()
            .run_trial(down(caller, deadline, req))
            .await
            .map_err(from_status("device simulator"))?
            .into_inner();
        let (mut header, mut summary, mut series) = (None, None, TimeSeries::default());
        while let Some(chunk) = stream
            .message()
            .await
            .map_err(from_status("device simulator"))?
        {
            if let Some(h) = chunk.header {
                header = Some(h);
            }
            if let Some(s) = chunk.samples {
                append(&mut series, s)?;
            }
            if let Some(s) = chunk.summary {
                summary = Some(s);
            }
        }
        match (header, summary) {
            (Some(header), Some(summary)) => {
                series.start_time_s = 0.0;
                Ok(Recorded {
                    header,
                    series,
                    summary,
                })
            }
            _ => Err(Error::Unavailable(
                "device simulator ended the recording without header or summary".into(),
            )),
        }
    }

    /// Runs, stores and scores one trial; returns its table row.
    async fn run_one(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        block: &Block,
        t: &PlannedTrial,
        who: Who,
    ) -> Result<pb::TrialRow, Error> {
        let id = trial_id(&block.session_id, t.ordinal);
        let seed = dyad_kit::rng::derive_seed(block.seed, u64::from(t.ordinal));
        let rec = self
            .run_on_device(caller, deadline, block, t, who, seed)
            .await?;

        let status = trial_status(&rec.summary)?;
        if status != COMPLETED {
            // An aborted recording is kept as what it is, and never scored as a trial.
            let reason = rec.summary.abort_reason.clone();
            self.records
                .store_trial(
                    caller,
                    deadline,
                    stored_trial(block, t, &id, seed, status, rec),
                )
                .await?;
            return Err(Error::Unavailable(format!(
                "trial {id} was aborted by the device simulator: {reason}"
            )));
        }
        let score = self
            .assessment
            .clone()
            .score_trial(down(
                caller,
                deadline,
                apb::ScoreTrialRequest {
                    source: Some(apb::score_trial_request::Source::Series(scoring_series(
                        &rec.series,
                    ))),
                    task_frequency_hz: t.resonance_hz,
                    window_hz: block.window_hz,
                    method: apb::Method::Standard as i32,
                    ..Default::default()
                },
            ))
            .await
            .map_err(from_status("assessment"))?
            .into_inner();
        let metrics_json = score_metrics(&score, &rec.summary)?;
        let targets_collected = rec.summary.task_score;
        self.records
            .store_trial(
                caller,
                deadline,
                stored_trial(block, t, &id, seed, status, rec),
            )
            .await?;
        // The exclusion is the scoring method's decision, so it lives on the score alone; a
        // trial's own `excluded` is left for a person's decision about the recording.
        self.records
            .store_score(
                caller,
                deadline,
                rpb::Score {
                    score_id: format!("{id}-{}", score.method),
                    trial_id: id.clone(),
                    method: score.method.clone(),
                    parameters_json: score.parameters_json.clone(),
                    code_version: score.code_version.clone(),
                    energy_at_resonance: score.energy_at_resonance,
                    valid_seconds: score.valid_seconds,
                    excluded: score.excluded,
                    exclusion_reason: score.exclusion_reason.clone(),
                    metrics_json,
                    created_at: String::new(),
                },
            )
            .await?;
        tracing::info!(trial_id = %id, resonance_hz = t.resonance_hz, excluded = score.excluded, "trial stored and scored");
        Ok(pb::TrialRow {
            trial_id: id,
            ordinal: t.ordinal,
            side: t.side as i32,
            arm_role: t.role as i32,
            resonance_hz: t.resonance_hz,
            energy_at_resonance: score.energy_at_resonance,
            targets_collected,
            excluded: score.excluded,
            exclusion_reason: score.exclusion_reason,
        })
    }

    /// Rows of a session's stored, scored trials, keyed by ordinal.
    async fn stored_rows(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<HashMap<u32, pb::TrialRow>, Error> {
        let stored = self
            .records
            .session_scores(caller, deadline, session_id)
            .await?;
        Ok(stored
            .iter()
            .filter_map(|(t, scores)| {
                let s = scores.iter().rev().find(|s| s.method == "standard")?;
                let c = t.conditions.unwrap_or_default();
                Some((
                    t.ordinal,
                    pb::TrialRow {
                        trial_id: t.trial_id.clone(),
                        ordinal: t.ordinal,
                        side: c.side,
                        arm_role: c.arm_role,
                        resonance_hz: c.resonance_hz,
                        energy_at_resonance: s.energy_at_resonance,
                        targets_collected: t.task_score,
                        excluded: s.excluded,
                        exclusion_reason: s.exclusion_reason.clone(),
                    },
                ))
            })
            .collect())
    }

    async fn who(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        participant_id: &str,
    ) -> Result<(Who, Side), Error> {
        let p = self
            .records
            .get_participant(
                caller,
                deadline,
                rpb::GetParticipantRequest {
                    participant_id: participant_id.into(),
                },
            )
            .await?;
        let assessments = self
            .records
            .list_assessments(
                caller,
                deadline,
                rpb::ListAssessmentsRequest {
                    participant_id: participant_id.into(),
                },
            )
            .await?
            .assessments;
        let group = Group::try_from(p.group).unwrap_or(Group::Unspecified);
        // The latest assessment describes the participant today; able-bodied default to the
        // maximum.
        let ue_fma = assessments.last().map_or(MAX_UE_FMA, |a| a.ue_fma_total);
        let affected = Side::try_from(p.affected_side).unwrap_or(Side::Unspecified);
        Ok((Who { group, ue_fma }, affected))
    }

    /// Runs a whole block, sending progress to `tx`. Stops early if the client goes away.
    async fn run_block(
        &self,
        caller: Caller,
        deadline: Option<Instant>,
        block: Block,
        who: Who,
        tx: mpsc::Sender<Result<pb::SessionEvent, Status>>,
    ) -> Result<(), Error> {
        self.records
            .create_session(
                &caller,
                deadline,
                rpb::Session {
                    session_id: block.session_id.clone(),
                    participant_id: block.participant_id.clone(),
                    protocol: PROTOCOL.into(),
                    status: String::new(),
                    created_at: String::new(),
                },
            )
            .await?;
        let mut done_rows = self
            .stored_rows(&caller, deadline, &block.session_id)
            .await?;
        let planned: HashSet<u32> = block.trials.iter().map(|t| t.ordinal).collect();
        done_rows.retain(|k, _| planned.contains(k));
        let total = block.trials.len() as u32;
        let mut rows = Vec::with_capacity(block.trials.len());
        if !done_rows.is_empty() {
            tracing::info!(session_id = %block.session_id, already = done_rows.len(), "resuming session");
        }
        for t in &block.trials {
            let row = match done_rows.remove(&t.ordinal) {
                Some(row) => row,
                None => self.run_one(&caller, deadline, &block, t, who).await?,
            };
            rows.push(row.clone());
            let event = pb::SessionEvent {
                event: Some(pb::session_event::Event::TrialStored(row)),
                done: rows.len() as u32,
                total,
            };
            if tx.send(Ok(event)).await.is_err() {
                tracing::warn!(session_id = %block.session_id, "client left; session stays open to resume");
                return Ok(());
            }
        }
        let session = self
            .records
            .update_session_status(
                &caller,
                deadline,
                rpb::UpdateSessionStatusRequest {
                    session_id: block.session_id.clone(),
                    status: "completed".into(),
                },
            )
            .await?;
        let summary = pb::SessionSummary {
            session_id: block.session_id,
            participant_id: block.participant_id,
            status: session.status,
            trials: rows,
        };
        let _ = tx
            .send(Ok(pb::SessionEvent {
                event: Some(pb::session_event::Event::Summary(summary)),
                done: total,
                total,
            }))
            .await;
        Ok(())
    }
}

fn caller_of<T>(req: &Request<T>) -> Result<(Caller, Option<Instant>), Status> {
    let caller = Caller::from_metadata(req.metadata())?;
    caller.require(
        &[Role::Clinician, Role::Researcher, Role::Admin],
        "run clinic sessions",
    )?;
    Ok((caller, dyad_kit::deadline::from_metadata(req.metadata())))
}

type EventStream = Pin<Box<dyn Stream<Item = Result<pb::SessionEvent, Status>> + Send>>;

#[tonic::async_trait]
impl pb::clinic_server::Clinic for Clinic {
    async fn enrol_participant(
        &self,
        req: Request<pb::EnrolParticipantRequest>,
    ) -> Result<Response<pb::EnrolParticipantResponse>, Status> {
        let (caller, deadline) = caller_of(&req)?;
        caller.require(&[Role::Clinician, Role::Admin], "enrol participants")?;
        let r = req.into_inner();
        validate_enrol(&r)?;
        let records = &self.records;
        let existed = match records
            .get_participant(
                &caller,
                deadline,
                rpb::GetParticipantRequest {
                    participant_id: r.participant_id.clone(),
                },
            )
            .await
        {
            Ok(_) => true,
            Err(Error::NotFound(_)) => false,
            Err(e) => return Err(e.into()),
        };
        records
            .create_participant(
                &caller,
                deadline,
                rpb::Participant {
                    participant_id: r.participant_id.clone(),
                    code: r.code.clone(),
                    age: r.age,
                    sex: r.sex.clone(),
                    dominant_hand: r.dominant_hand,
                    affected_side: r.affected_side,
                    years_since_stroke: r.years_since_stroke,
                    group: r.group,
                    created_at: String::new(),
                },
            )
            .await?;
        if r.ue_fma_total > 0 || r.group == Group::Stroke as i32 {
            // One enrolment assessment per participant: its id makes the repeat idempotent.
            records
                .record_assessment(
                    &caller,
                    deadline,
                    rpb::ClinicalAssessment {
                        assessment_id: format!("{}-enrolment", r.participant_id),
                        participant_id: r.participant_id.clone(),
                        assessed_on: dyad_kit::time::today_utc(),
                        ue_fma_total: r.ue_fma_total,
                        ue_fma_arm: 0,
                        knee_to_nose_left_s: 0.0,
                        knee_to_nose_right_s: 0.0,
                    },
                )
                .await?;
        }
        Ok(Response::new(pb::EnrolParticipantResponse {
            participant_id: r.participant_id,
            created: !existed,
        }))
    }

    type RunSessionStream = EventStream;

    async fn run_session(
        &self,
        req: Request<pb::RunSessionRequest>,
    ) -> Result<Response<Self::RunSessionStream>, Status> {
        let (caller, deadline) = caller_of(&req)?;
        let mut r = req.into_inner();
        if r.session_id.is_empty() {
            r.session_id = format!("S-{}", &uuid::Uuid::new_v4().simple().to_string()[..12]);
        }
        // Refuse bad requests and unknown participants before anything is written.
        plan_block(&r, arms(Group::AbleBodied, Side::Unspecified)?)?;
        let (who, affected) = self.who(&caller, deadline, &r.participant_id).await?;
        let block = plan_block(&r, arms(who.group, affected)?)?;
        tracing::info!(session_id = %block.session_id, trials = block.trials.len(), "session starting");
        let (tx, rx) = mpsc::channel(16);
        let this = self.clone();
        tokio::spawn(async move {
            let err_tx = tx.clone();
            if let Err(e) = this.run_block(caller, deadline, block, who, tx).await {
                tracing::warn!(error = %e, "session stopped");
                let _ = err_tx.send(Err(e.into())).await;
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }

    async fn get_session_summary(
        &self,
        req: Request<pb::GetSessionSummaryRequest>,
    ) -> Result<Response<pb::SessionSummary>, Status> {
        let (caller, deadline) = caller_of(&req)?;
        let r = req.into_inner();
        dyad_kit::validate::client_id("session_id", &r.session_id)?;
        let session = self
            .records
            .get_session(
                &caller,
                deadline,
                rpb::GetSessionRequest {
                    session_id: r.session_id.clone(),
                },
            )
            .await?;
        let mut rows: Vec<_> = self
            .stored_rows(&caller, deadline, &r.session_id)
            .await?
            .into_values()
            .collect();
        rows.sort_by_key(|r| r.ordinal);
        Ok(Response::new(pb::SessionSummary {
            session_id: session.session_id,
            participant_id: session.participant_id,
            status: session.status,
            trials: rows,
        }))
    }
}

/// Serves the clinic API on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    down: Downstream,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    dyad_kit::serve_service!(
        listener,
        dyad_proto::service_names::CLINIC,
        pb::clinic_server::ClinicServer::new(Clinic::new(down)),
        limits,
        shutdown,
    )
    .await
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req() -> pb::RunSessionRequest {
        pb::RunSessionRequest {
            session_id: "S1".into(),
            participant_id: "P1".into(),
            repetitions: 0,
            resonances_hz: vec![],
            seed: 3,
            window_hz: 0.0,
            haptics: false,
        }
    }

    const AB: [(Side, ArmRole); 2] = [
        (Side::Left, ArmRole::Unaffected),
        (Side::Right, ArmRole::Unaffected),
    ];

    #[test]
    fn default_block_is_4_resonances_by_2_arms_by_2() {
        let b = plan_block(&req(), AB).unwrap();
        assert_eq!(b.trials.len(), 16);
        for f in RESONANCES_HZ {
            for side in [Side::Left, Side::Right] {
                let n = b
                    .trials
                    .iter()
                    .filter(|t| t.resonance_hz == f && t.side == side)
                    .count();
                assert_eq!(n, 2);
            }
        }
        let again = plan_block(&req(), AB).unwrap();
        let order = |b: &Block| {
            b.trials
                .iter()
                .map(|t| (t.resonance_hz, t.side as i32))
                .collect::<Vec<_>>()
        };
        assert_eq!(order(&b), order(&again));
        assert_eq!(b.window_hz, 0.4);
    }

    #[test]
    fn bad_block_requests_name_the_field() {
        let mut r = req();
        r.resonances_hz = vec![1.0, 4.5];
        assert!(
            plan_block(&r, AB)
                .unwrap_err()
                .to_string()
                .starts_with("resonances_hz[1] = 4.5")
        );
        let mut r = req();
        r.repetitions = 11;
        assert!(
            plan_block(&r, AB)
                .unwrap_err()
                .to_string()
                .starts_with("repetitions = 11")
        );
        let mut r = req();
        r.session_id = "bad id".into();
        assert!(
            plan_block(&r, AB)
                .unwrap_err()
                .to_string()
                .starts_with("session_id")
        );
    }

    #[test]
    fn stroke_arms_follow_the_affected_side() {
        let a = arms(Group::Stroke, Side::Left).unwrap();
        assert_eq!(a[0], (Side::Left, ArmRole::Paretic));
        assert_eq!(a[1], (Side::Right, ArmRole::Nonparetic));
        assert!(arms(Group::Stroke, Side::Unspecified).is_err());
    }
}
