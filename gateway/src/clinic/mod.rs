//! The clinic session API (`dyad.clinic.v1.Clinic`).
//!
//! A session is a block of ball-in-bowl trials (resonances x arms x repetitions) in a
//! seeded random order. Each trial is run on the device simulator, stored in records with
//! its raw samples, scored by assessment, and its score stored, before it is reported.
//! Trial ids are derived from the session id and the trial's position, so running a session
//! id again resumes it: trials that already have a stored score are not run again.
//!
//! [`plan`] turns a request into a block of trials, [`trial`] runs, scores and stores one,
//! [`session`] runs a block and resumes it; this module is the gRPC face.

mod plan;
mod session;
mod trial;

use plan::{arms, plan_block, validate_enrol};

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
