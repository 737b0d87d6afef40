//! The gRPC face of the clinic service: requests checked, sessions started, controlled,
//! watched and summarized.

use super::*;

use super::trial::Who;
use crate::report::wire::{BoxFuture, Encoded, FastMethod};

type EventStream = Pin<Box<dyn Stream<Item = Result<pb::SessionEvent, Status>> + Send>>;
type GatewayStream = Pin<Box<dyn Stream<Item = Result<pb::GatewayMessage, Status>> + Send>>;

/// Events buffered per watcher (a slow watcher holds the log's position, not the runner).
const WATCH_BUFFER: usize = 64;

/// Roles that may start, steer and stop sessions and attach devices (researchers read).
const STAFF: [Role; 2] = [Role::Clinician, Role::Admin];

/// Longest a session's run may be given, s.
const MAX_DEADLINE_S: f64 = 24.0 * 3600.0;

impl Clinic {
    async fn who(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        participant_id: &str,
    ) -> Result<(Who, Side), Error> {
        let (p, latest) = self
            .records
            .participant_today(caller, deadline, participant_id)
            .await?;
        let group = Group::try_from(p.group).unwrap_or(Group::Unspecified);
        // Able-bodied participants, never assessed, default to the maximum.
        let ue_fma = latest.map_or(MAX_UE_FMA, |a| a.ue_fma_total);
        let affected = Side::try_from(p.affected_side).unwrap_or(Side::Unspecified);
        Ok((Who { group, ue_fma }, affected))
    }

    /// Erases a participant in records, then what the gateway keeps of their sessions. No
    /// session can start meanwhile (the start lock is held), and none may be under way.
    async fn erase(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        participant_id: &str,
    ) -> Result<pb::EraseParticipantResponse, Error> {
        let _no_starts = self.start_lock.lock().await;
        let theirs: Vec<Arc<Live>> = self
            .registry
            .all()
            .into_iter()
            .filter(|l| l.row.participant_id == participant_id)
            .collect();
        if let Some(l) = theirs
            .iter()
            .find(|l| l.state().is_active() || l.lock().running)
        {
            return Err(Error::FailedPrecondition(format!(
                "session {} of participant {participant_id} is {}: pause or abort it before \
                 erasing",
                l.row.session_id,
                l.state().as_str()
            )));
        }
        let records = self
            .records
            .erase_participant(
                caller,
                deadline,
                rpb::EraseParticipantRequest {
                    participant_id: participant_id.into(),
                },
            )
            .await?;
        let (sessions, steps) = self.store.delete_participant(participant_id).await?;
        let mut report_files = 0;
        for l in &theirs {
            self.registry.remove(&l.row.session_id);
            report_files += self.reports.forget(&l.row.session_id).await;
        }
        tracing::info!(participant_id, sessions, steps, report_files, actor = %caller.actor,
            "participant erased from the gateway");
        Ok(pb::EraseParticipantResponse {
            records: Some(records),
            gateway_sessions: sessions as u32,
            gateway_steps: steps as u32,
            report_files,
        })
    }

    /// Starts a new session, or resumes the stored one with this id.
    async fn start(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        mut r: pb::RunSessionRequest,
    ) -> Result<Arc<Live>, Error> {
        if r.session_id.is_empty() {
            r.session_id = format!("S-{}", &uuid::Uuid::new_v4().simple().to_string()[..12]);
        }
        dyad_kit::validate::client_id("session_id", &r.session_id)?;
        if !r.device_id.is_empty() {
            dyad_kit::validate::client_id("device_id", &r.device_id)?;
        }
        let _one_at_a_time = self.start_lock.lock().await;
        if let Some(live) = self.registry.get(&r.session_id) {
            if !r.participant_id.is_empty() && r.participant_id != live.row.participant_id {
                return Err(Error::invalid(
                    "participant_id",
                    &r.participant_id,
                    &format!("session {} belongs to another participant", r.session_id),
                ));
            }
            self.resume(&live, "")?;
            return Ok(live);
        }
        dyad_kit::validate::client_id("participant_id", &r.participant_id)?;
        // The protocol is checked before anything is read or written.
        let protocol = if !r.protocol_toml.is_empty() {
            Protocol::parse(&r.protocol_toml, "protocol file")?
        } else if !r.protocol.is_empty() {
            Protocol::shipped(&r.protocol).ok_or_else(|| {
                Error::invalid(
                    "protocol",
                    &r.protocol,
                    &format!(
                        "no such protocol; shipped: {}",
                        Protocol::shipped_names().join(", ")
                    ),
                )
            })??
        } else {
            demo_protocol(&r)?
        };
        let visit_n = r.visit.max(1);
        let Some(visit) = protocol.visits.get(visit_n as usize - 1) else {
            return Err(Error::invalid(
                "visit",
                visit_n,
                &format!(
                    "protocol {} has {} visit(s)",
                    protocol.name,
                    protocol.visits.len()
                ),
            ));
        };
        let deadline_s = if r.deadline_s == 0.0 {
            visit.max_minutes * 60.0
        } else {
            r.deadline_s
        };
        if !(deadline_s.is_finite() && deadline_s > 0.0 && deadline_s <= MAX_DEADLINE_S) {
            return Err(Error::invalid(
                "deadline_s",
                deadline_s,
                "must be in (0, 86400] s",
            ));
        }
        let (who, affected) = self.who(caller, deadline, &r.participant_id).await?;
        if let Some(g) = protocol.group.filter(|g| *g != who.group) {
            return Err(Error::FailedPrecondition(format!(
                "protocol {} is for {} participants; {} is {}",
                protocol.name,
                g.name(),
                r.participant_id,
                who.group.name()
            )));
        }
        let plan = expand(&protocol, visit_n, r.seed, arms(who.group, affected)?)
            .ok_or_else(|| Error::internal("visit checked above"))?;
        if let Some(other) = self.registry.busy_device(&r.device_id, &r.session_id) {
            return Err(Error::FailedPrecondition(format!(
                "device {} is running session {other}",
                r.device_id
            )));
        }
        let row = SessionRow {
            session_id: r.session_id.clone(),
            participant_id: r.participant_id.clone(),
            protocol: protocol.name.clone(),
            protocol_toml: protocol.source.clone(),
            visit: visit_n,
            seed: r.seed,
            device_id: r.device_id.clone(),
            wait_breaks: r.wait_breaks,
            window_hz: protocol.window_hz,
            deadline_s,
            actor: caller.actor.clone(),
            role: caller.role.as_str().into(),
            group: who.group as i32,
            ue_fma: who.ue_fma,
            plan,
            state: State::Scheduled,
            reason: String::new(),
        };
        self.store.insert_session(&row).await?;
        let live = self.registry.insert(Arc::new(Live::new(row, &[])));
        tracing::info!(session_id = %r.session_id, protocol = %protocol.name, visit = visit_n, trials = live.planned, "session scheduled");
        if !r.schedule_only {
            self.spawn_runner(live.clone());
        }
        Ok(live)
    }

    /// Lets a paused or scheduled session run again (or a break end early).
    fn resume(&self, live: &Arc<Live>, _why: &str) -> Result<(), Error> {
        let state = live.state();
        if state.is_terminal() {
            return Err(Error::FailedPrecondition(format!(
                "session {} is {}: it cannot be resumed",
                live.row.session_id,
                state.as_str()
            )));
        }
        if let Some(other) = self
            .registry
            .busy_device(&live.row.device_id, &live.row.session_id)
        {
            return Err(Error::FailedPrecondition(format!(
                "device {} is running session {other}",
                live.row.device_id
            )));
        }
        if live.lock().running {
            // Replaces a pending pause or abort; ends a break.
            live.request(Control::Resume);
        } else {
            self.spawn_runner(live.clone());
        }
        Ok(())
    }

    /// A watcher's stream: what happened so far (stored trials, the state), then every event
    /// until the session ends. With `until_paused`, a pause ends the stream with UNAVAILABLE.
    fn watch(&self, live: Arc<Live>, until_paused: bool) -> EventStream {
        let (tx, rx) = mpsc::channel(WATCH_BUFFER);
        tokio::spawn(async move {
            let mut changed = live.subscribe();
            // Read together under one lock, so no event falls between the two.
            let (summary, mut seen, state) = live.snapshot();
            let total = summary.planned;
            let mut first = Vec::new();
            for (i, row) in summary.trials.iter().enumerate() {
                first.push(pb::SessionEvent {
                    event: Some(pb::session_event::Event::TrialStored(row.clone())),
                    done: i as u32 + 1,
                    total,
                });
            }
            let done = summary.trials.len() as u32;
            first.push(pb::SessionEvent {
                event: Some(pb::session_event::Event::StateChanged(pb::StateChanged {
                    state: summary.state.clone(),
                    reason: summary.reason.clone(),
                })),
                done,
                total,
            });
            if state == State::Finished {
                first.push(pb::SessionEvent {
                    event: Some(pb::session_event::Event::Summary((*summary).clone())),
                    done,
                    total,
                });
            }
            for ev in first {
                if tx.send(Ok(ev)).await.is_err() {
                    return;
                }
            }
            if state.is_terminal() {
                return;
            }
            loop {
                let (events, _) = live.events_from(seen);
                seen += events.len();
                for ev in events {
                    let end = match &ev.event {
                        Some(pb::session_event::Event::Summary(_)) => Some(None),
                        Some(pb::session_event::Event::StateChanged(c)) => match c.state.as_str() {
                            "aborted" => Some(until_paused.then(|| {
                                Status::failed_precondition(format!(
                                    "session {} was aborted: {}",
                                    live.row.session_id, c.reason
                                ))
                            })),
                            "paused" if until_paused => Some(Some(Status::unavailable(format!(
                                "session {} paused: {}",
                                live.row.session_id, c.reason
                            )))),
                            _ => None,
                        },
                        _ => None,
                    };
                    if tx.send(Ok(ev)).await.is_err() {
                        return;
                    }
                    if let Some(status) = end {
                        if let Some(s) = status {
                            let _ = tx.send(Err(s)).await;
                        }
                        return;
                    }
                }
                if changed.changed().await.is_err() {
                    return;
                }
            }
        });
        Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))
    }

    /// A session the gateway does not run (created before its store): read from records.
    /// A read of a session that the gateway serves from memory (its summary, a watch) is
    /// still a read of participant data: records audits and role-checks it, one row per read,
    /// through the report reads' coalesced `GetSessions`. Records not knowing the session
    /// means it was erased, unless the session is yet to be opened there (scheduled, its
    /// runner not yet started): NOT_FOUND then only for a session that had ended.
    async fn audit_live_read(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        live: &Live,
    ) -> Result<(), Error> {
        match self
            .reports
            .read_session(caller, deadline, &live.row.session_id)
            .await
        {
            Ok(_) => Ok(()),
            Err(Error::NotFound(_)) if !live.state().is_terminal() => Ok(()),
            Err(e) => Err(e),
        }
    }

    /// What a GetSessionSummary call answers, once its read is audited: a session the gateway
    /// runs from memory, any other from records.
    async fn summary_for(
        &self,
        req: Request<pb::GetSessionSummaryRequest>,
    ) -> Result<Summary, Status> {
        let (caller, deadline) = caller_of(&req)?;
        let r = req.into_inner();
        dyad_kit::validate::client_id("session_id", &r.session_id)?;
        Ok(match self.registry.get(&r.session_id) {
            Some(live) => {
                self.audit_live_read(&caller, deadline, &live).await?;
                if r.include_plan {
                    Summary::Message(Box::new(live.summary_with_plan()))
                } else {
                    Summary::Live(live)
                }
            }
            None => Summary::Message(Box::new(
                self.summary_from_records(&caller, deadline, &r.session_id)
                    .await?,
            )),
        })
    }

    async fn summary_from_records(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<pb::SessionSummary, Error> {
        let session = self
            .records
            .get_session(
                caller,
                deadline,
                rpb::GetSessionRequest {
                    session_id: session_id.into(),
                },
            )
            .await?;
        let stored = self
            .records
            .session_scores(caller, deadline, session_id)
            .await?;
        let trials: Vec<pb::TrialRow> = stored
            .iter()
            .filter_map(|(t, scores)| {
                let s = scores.iter().rev().find(|s| s.method == trial::STANDARD)?;
                let c = t.conditions.unwrap_or_default();
                let cond = crate::protocol::plan::Conditions {
                    task: c.task,
                    resonance_hz: c.resonance_hz,
                    haptics: c.haptics,
                    ball: c.ball,
                    side: c.side,
                    arm_role: c.arm_role,
                    loading_fraction: c.loading_fraction,
                    duration_s: c.duration_s,
                };
                Some(trial::trial_row(
                    &t.trial_id,
                    t.ordinal,
                    &cond,
                    c.task != Task::BallInBowl as i32,
                    t.task_score,
                    s,
                ))
            })
            .collect();
        Ok(pb::SessionSummary {
            session_id: session.session_id,
            participant_id: session.participant_id,
            status: session.status,
            stored: trials.len() as u32,
            trials,
            protocol: session.protocol,
            ..Default::default()
        })
    }
}

/// A summary to answer with: a live session's current one (shared, with its encoding made
/// once per version) or one built for this call.
enum Summary {
    Live(Arc<Live>),
    Message(Box<pb::SessionSummary>),
}

impl Summary {
    fn message(self) -> pb::SessionSummary {
        match self {
            Summary::Live(live) => (*live.summary()).clone(),
            Summary::Message(m) => *m,
        }
    }

    fn encoded(self) -> Encoded {
        match self {
            Summary::Live(live) => live.summary_encoded(),
            Summary::Message(m) => Encoded::of(&*m),
        }
    }
}

/// GetSessionSummary on the gRPC listener, answered from the summary's shared encoding
/// ([`crate::report::wire`]); the same checks and audited read as the generated method.
#[derive(Clone)]
pub(crate) struct SummaryRoute(pub(crate) Clinic);

impl FastMethod for SummaryRoute {
    type Req = pb::GetSessionSummaryRequest;
    const SERVICE: &'static str = dyad_proto::service_names::CLINIC;
    const PATH: &'static str = "/dyad.clinic.v1.Clinic/GetSessionSummary";

    fn call(&self, req: Request<Self::Req>) -> BoxFuture<Result<Response<Encoded>, Status>> {
        let clinic = self.0.clone();
        Box::pin(async move { Ok(Response::new(clinic.summary_for(req).await?.encoded())) })
    }
}

fn staff<T>(req: &Request<T>, action: &str) -> Result<(Caller, Option<Instant>), Status> {
    let (caller, deadline) = caller_of(req)?;
    caller.require(&STAFF, action)?;
    Ok((caller, deadline))
}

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
        let live = self.start(&caller, deadline, req.into_inner()).await?;
        Ok(Response::new(self.watch(live, true)))
    }

    async fn start_session(
        &self,
        req: Request<pb::RunSessionRequest>,
    ) -> Result<Response<pb::SessionSummary>, Status> {
        let (caller, deadline) = staff(&req, "start sessions")?;
        let live = self.start(&caller, deadline, req.into_inner()).await?;
        Ok(Response::new((*live.summary()).clone()))
    }

    type WatchSessionStream = EventStream;

    async fn watch_session(
        &self,
        req: Request<pb::WatchSessionRequest>,
    ) -> Result<Response<Self::WatchSessionStream>, Status> {
        let (caller, deadline) = caller_of(&req)?;
        let live = self.session(&req.get_ref().session_id)?;
        self.audit_live_read(&caller, deadline, &live).await?;
        Ok(Response::new(self.watch(live, false)))
    }

    async fn pause_session(
        &self,
        req: Request<pb::SessionControlRequest>,
    ) -> Result<Response<pb::SessionSummary>, Status> {
        let (caller, _) = staff(&req, "pause sessions")?;
        let r = req.into_inner();
        let live = self.session(&r.session_id)?;
        let state = live.state();
        if state.is_terminal() {
            return Err(Error::FailedPrecondition(format!(
                "session {} is {}: it cannot be paused",
                r.session_id,
                state.as_str()
            ))
            .into());
        }
        let why = if r.reason.is_empty() {
            format!("paused by {}", caller.actor)
        } else {
            r.reason
        };
        if live.lock().running {
            live.request(Control::Pause(why));
        } else if state != State::Paused {
            self.set_state(&live, State::Paused, &why).await?;
        }
        Ok(Response::new((*live.summary()).clone()))
    }

    async fn resume_session(
        &self,
        req: Request<pb::SessionControlRequest>,
    ) -> Result<Response<pb::SessionSummary>, Status> {
        staff(&req, "resume sessions")?;
        let r = req.into_inner();
        let live = self.session(&r.session_id)?;
        {
            let _one_at_a_time = self.start_lock.lock().await;
            self.resume(&live, &r.reason)?;
        }
        Ok(Response::new((*live.summary()).clone()))
    }

    async fn abort_session(
        &self,
        req: Request<pb::SessionControlRequest>,
    ) -> Result<Response<pb::SessionSummary>, Status> {
        let (caller, deadline) = staff(&req, "abort sessions")?;
        let r = req.into_inner();
        let live = self.session(&r.session_id)?;
        let state = live.state();
        if state == State::Finished {
            return Err(Error::FailedPrecondition(format!(
                "session {} is finished: it cannot be aborted",
                r.session_id
            ))
            .into());
        }
        let why = if r.reason.is_empty() {
            format!("aborted by {}", caller.actor)
        } else {
            r.reason
        };
        if live.lock().running {
            live.request(Control::Abort(why));
        } else if state != State::Aborted {
            self.set_state(&live, State::Aborted, &why).await?;
            self.records
                .update_session_status(
                    &caller,
                    deadline,
                    rpb::UpdateSessionStatusRequest {
                        session_id: r.session_id.clone(),
                        status: State::Aborted.records_status().into(),
                    },
                )
                .await
                .map(drop)
                .or_else(|e| match e {
                    // Never opened in records (aborted before it ran).
                    Error::NotFound(_) => Ok(()),
                    e => Err(e),
                })?;
        }
        Ok(Response::new((*live.summary()).clone()))
    }

    async fn erase_participant(
        &self,
        req: Request<pb::EraseParticipantRequest>,
    ) -> Result<Response<pb::EraseParticipantResponse>, Status> {
        let caller = Caller::from_metadata(req.metadata())?;
        caller.require(&[Role::Admin], "erase a participant")?;
        let deadline = dyad_kit::deadline::from_metadata(req.metadata());
        let r = req.into_inner();
        dyad_kit::validate::client_id("participant_id", &r.participant_id)?;
        Ok(Response::new(
            self.erase(&caller, deadline, &r.participant_id).await?,
        ))
    }

    async fn get_session_summary(
        &self,
        req: Request<pb::GetSessionSummaryRequest>,
    ) -> Result<Response<pb::SessionSummary>, Status> {
        Ok(Response::new(self.summary_for(req).await?.message()))
    }

    async fn list_protocols(
        &self,
        req: Request<pb::ListProtocolsRequest>,
    ) -> Result<Response<pb::ListProtocolsResponse>, Status> {
        caller_of(&req)?;
        let mut protocols = Vec::new();
        for name in Protocol::shipped_names() {
            let p = Protocol::shipped(name)
                .ok_or_else(|| Error::internal("shipped name listed"))?
                .map_err(Error::from)?;
            protocols.push(pb::ProtocolInfo {
                name: p.name.clone(),
                title: p.title.clone(),
                group: p.group.map_or(0, |g| g as i32),
                trials_per_visit: p.visits.iter().map(|v| v.trials()).collect(),
                toml: p.source.clone(),
            });
        }
        Ok(Response::new(pb::ListProtocolsResponse { protocols }))
    }

    type AttachDeviceStream = GatewayStream;

    async fn attach_device(
        &self,
        req: Request<tonic::Streaming<pb::DeviceMessage>>,
    ) -> Result<Response<Self::AttachDeviceStream>, Status> {
        staff(&req, "attach devices")?;
        let inbound = req.into_inner();
        let (tx, rx) = mpsc::channel(256);
        let this = self.clone();
        tokio::spawn(async move {
            let err_tx = tx.clone();
            if let Err(e) = this.attach(inbound, tx).await {
                let _ = err_tx.send(Err(e.into())).await;
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(rx),
        )))
    }
}

/// Serves the clinic API on `listener` until `shutdown` resolves, with the gateway's store at
/// `db`; sessions a previous gateway left running resume at once.
pub async fn serve(
    listener: TcpListener,
    down: Downstream,
    db: &Path,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let clinic = Clinic::open(down, db).await?;
    clinic.resume_all();
    let r = dyad_kit::serve_service!(
        listener,
        dyad_proto::service_names::CLINIC,
        pb::clinic_server::ClinicServer::new(clinic.clone()),
        limits,
        shutdown,
    )
    .await;
    clinic.store.close().await;
    r
}
