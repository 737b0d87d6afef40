//! The research services through the gateway: `dyad.gait.v1.Gait` and
//! `dyad.tasks.v1.TaskLibrary` served on the gateway's gRPC port as authenticated
//! pass-throughs to balanced channels over their replicas.
//!
//! Who may call: the gateway's token gate admits these services for researchers and admins
//! only ([`dyad_kit::auth::service_roles`], the same roles the services themselves accept;
//! a clinician's token gets PERMISSION_DENIED before anything is forwarded), and each call
//! checks the role again, for harnesses that trust metadata. A call is forwarded with the
//! caller's identity (the service token and `x-dyad-actor`/`x-dyad-role`), so the replica
//! checks it too, and the gateway logs one line per call (target `dyad::audit`: actor, role,
//! RPC, tries, outcome; never a token, never a payload).
//!
//! Deadlines: a client's `grpc-timeout` bounds every try (each gets what remains, never more
//! than [`RESEARCH_TIMEOUT`]), and the gateway answers DEADLINE_EXCEEDED itself, naming the
//! service, when it runs out. A stream runs within the deadline too.
//!
//! What is moved to another replica when a call fails (see [`Repeat`]):
//! - pure computations and reads, and the writes the stores dedupe by content (CreateTask,
//!   AddDemonstration, GetDefinition: each looks for the same content inside its write
//!   transaction, which is `BEGIN IMMEDIATE` on SQLite and holds an advisory lock on
//!   PostgreSQL, so two replicas on one store cannot both insert it): when the call was
//!   refused, unreachable, or cut mid-call;
//! - `Gait/Fit`, which stores a new version of the model each time it runs: only when it
//!   never reached a replica, or the replica answered UNAVAILABLE (which gait answers only
//!   before its store changed); a Fit cut mid-call is not repeated (it may have stored a
//!   version) and the caller gets UNAVAILABLE saying so;
//! - `TaskLibrary/Plan` (server streaming): only until its first step reached the caller;
//! - `Gait/Classify` (bidirectional): only until its first response reached the caller, by
//!   replaying the messages the caller had sent (at most [`REPLAY_LIMIT`] of them) to another
//!   replica; classifying is a pure function of the messages.

use std::future::Future;
use std::time::{Duration, Instant};

use dyad_kit::auth::{Caller, Role};
use dyad_kit::client::{Replicas, balanced_channel, cut_by_transport, request_within};
use dyad_proto::gait::v1 as gpb;
use dyad_proto::tasks::v1 as tpb;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::Channel;
use tonic::{Request, Response, Status, Streaming};

type GaitClient = gpb::gait_client::GaitClient<Channel>;
type TasksClient = tpb::task_library_client::TaskLibraryClient<Channel>;

/// The gateway's bound on one call to gait or the task library (a fit of a long series, a
/// long plan), when the client set no shorter deadline.
pub const RESEARCH_TIMEOUT: Duration = Duration::from_secs(300);

/// Most tries of one call (the first and the repeats), when its deadline allows them.
pub const MAX_TRIES: u32 = 5;

/// The wait before the first repeat; it doubles, to at most [`MAX_BACKOFF`]. The first is
/// long enough for the balancer's health probe (every 200 ms) to take out a dead replica.
pub const FIRST_BACKOFF: Duration = Duration::from_millis(100);
/// The longest wait between two tries.
pub const MAX_BACKOFF: Duration = Duration::from_secs(1);

/// Most messages of a Classify stream the gateway keeps to replay on another replica before
/// the stream's first response; a stream with more is not moved.
pub const REPLAY_LIMIT: usize = 64;

/// Messages buffered per stream direction.
const STREAM_BUFFER: usize = 16;

/// Roles that may call the research services (as [`dyad_kit::auth::service_roles`] says for
/// `dyad.gait.` and `dyad.tasks.`).
const ROLES: &[Role] = &[Role::Researcher, Role::Admin];

/// When a failed call may run again on another replica.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Repeat {
    /// Pure, a read, or a write the store dedupes: refused, unreachable, or cut mid-call.
    Idempotent,
    /// A write that is not idempotent: only UNAVAILABLE (it never reached a replica, or the
    /// replica refused it before changing anything).
    IfNotStarted,
}

impl Repeat {
    /// Whether a try that failed with `s` may be made again.
    pub fn allows(self, s: &Status) -> bool {
        match self {
            Repeat::IfNotStarted => s.code() == tonic::Code::Unavailable,
            Repeat::Idempotent => s.code() == tonic::Code::Unavailable || cut(s),
        }
    }
}

/// A call cut by its transport: [`cut_by_transport`], or hyper's "operation was canceled"
/// (the connection closed under a queued request).
fn cut(s: &Status) -> bool {
    cut_by_transport(s)
        || (s.code() == tonic::Code::Cancelled && s.message().contains("operation was canceled"))
}

/// What the caller gets for a downstream failure: the status as the replica answered it,
/// except a transport cut, which becomes UNAVAILABLE saying whether it was repeated.
fn outgoing(service: &str, rpc: &str, s: Status, repeatable: bool) -> Status {
    if dyad_kit::deadline::is_expired(&s) {
        return Status::deadline_exceeded(format!(
            "{service}: {rpc} did not answer within the deadline"
        ));
    }
    if cut(&s) {
        let what = if repeatable {
            "it was tried on every replica the deadline and tries allowed"
        } else {
            "it was not repeated, since it may have taken effect; check before calling again"
        };
        return Status::unavailable(format!(
            "{service}: {rpc} was cut by a failing replica ({}); {what}",
            s.message()
        ));
    }
    s
}

fn admit<T>(req: &Request<T>, service: &str) -> Result<(Caller, Option<Instant>), Status> {
    let caller = Caller::from_metadata(req.metadata())?;
    caller.require(ROLES, &format!("call {service}"))?;
    Ok((caller, dyad_kit::deadline::from_metadata(req.metadata())))
}

fn audit(service: &str, rpc: &str, caller: &Caller, tries: u32, outcome: &Result<(), Status>) {
    match outcome {
        Ok(()) => tracing::info!(
            target: "dyad::audit", service, rpc, actor = %caller.actor,
            role = caller.role.as_str(), tries, code = "OK", "research call"
        ),
        Err(s) => tracing::info!(
            target: "dyad::audit", service, rpc, actor = %caller.actor,
            role = caller.role.as_str(), tries, code = ?s.code(), "research call"
        ),
    }
}

/// Whether another try fits before `deadline` after waiting `backoff`.
fn time_left(deadline: Option<Instant>, backoff: Duration) -> bool {
    deadline.is_none_or(|d| Instant::now() + backoff < d)
}

/// Runs a unary call with the repeats `repeat` allows.
async fn unary<Q, R, F, Fut>(
    service: &'static str,
    rpc: &'static str,
    req: Request<Q>,
    repeat: Repeat,
    mut call: F,
) -> Result<Response<R>, Status>
where
    Q: Clone,
    F: FnMut(Request<Q>) -> Fut,
    Fut: Future<Output = Result<Response<R>, Status>>,
{
    let (caller, deadline) = admit(&req, service)?;
    let msg = req.into_inner();
    let mut backoff = FIRST_BACKOFF;
    let mut tries = 0;
    let out = loop {
        tries += 1;
        let r = request_within(&caller, deadline, RESEARCH_TIMEOUT, msg.clone());
        let s =
            match dyad_kit::deadline::bounded(service, deadline, RESEARCH_TIMEOUT, call(r)).await {
                Ok(Ok(resp)) => break Ok(Response::new(resp.into_inner())),
                Ok(Err(s)) => s,
                Err(e) => break Err(Status::from(e)),
            };
        let again = repeat.allows(&s) && tries < MAX_TRIES && time_left(deadline, backoff);
        if !again {
            break Err(outgoing(service, rpc, s, repeat == Repeat::Idempotent));
        }
        tracing::warn!(service, rpc, tries, error = %s.message(), "repeating on another replica");
        tokio::time::sleep(backoff).await;
        backoff = (backoff * 2).min(MAX_BACKOFF);
    };
    audit(
        service,
        rpc,
        &caller,
        tries,
        &out.as_ref().map(|_| ()).map_err(|s| s.clone()),
    );
    out
}

/// The gait pass-through.
#[derive(Clone)]
pub struct GaitProxy {
    client: GaitClient,
}

impl GaitProxy {
    /// Over the gait replicas at `replicas` (health checked, balanced).
    pub fn new(replicas: Replicas) -> Self {
        GaitProxy {
            client: dyad_kit::with_message_limits!(GaitClient::new(balanced_channel(
                replicas,
                RESEARCH_TIMEOUT
            ))),
        }
    }
}

const GAIT: &str = "gait";
const TASKS: &str = "task library";

macro_rules! forward {
    ($self:ident, $service:expr, $rpc:literal, $method:ident, $req:ident, $repeat:expr) => {{
        let client = $self.client.clone();
        unary($service, $rpc, $req, $repeat, move |r| {
            let mut c = client.clone();
            async move { c.$method(r).await }
        })
        .await
    }};
}

#[tonic::async_trait]
impl gpb::gait_server::Gait for GaitProxy {
    async fn fit(
        &self,
        req: Request<gpb::FitRequest>,
    ) -> Result<Response<gpb::FitResponse>, Status> {
        // Not idempotent: every fit that runs stores a new version of the model.
        forward!(self, GAIT, "Fit", fit, req, Repeat::IfNotStarted)
    }

    async fn get_model(
        &self,
        req: Request<gpb::GetModelRequest>,
    ) -> Result<Response<gpb::ModelInfo>, Status> {
        forward!(self, GAIT, "GetModel", get_model, req, Repeat::Idempotent)
    }

    type ClassifyStream = ReceiverStream<Result<gpb::ClassifyResponse, Status>>;

    async fn classify(
        &self,
        req: Request<Streaming<gpb::ClassifyRequest>>,
    ) -> Result<Response<Self::ClassifyStream>, Status> {
        let (caller, deadline) = admit(&req, GAIT)?;
        let input = req.into_inner();
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        let client = self.client.clone();
        tokio::spawn(async move {
            let relay = classify_relay(client, &caller, deadline, input, tx.clone());
            let (tries, outcome) = match deadline {
                Some(d) => match tokio::time::timeout_at(d.into(), relay).await {
                    Ok(r) => r,
                    Err(_) => {
                        let s = Status::deadline_exceeded(
                            "gait: Classify ran past the deadline".to_string(),
                        );
                        let _ = tx.send(Err(s.clone())).await;
                        (0, Err(s))
                    }
                },
                None => relay.await,
            };
            audit(GAIT, "Classify", &caller, tries, &outcome);
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    async fn validate_events(
        &self,
        req: Request<gpb::ValidateEventsRequest>,
    ) -> Result<Response<gpb::ValidateEventsResponse>, Status> {
        forward!(
            self,
            GAIT,
            "ValidateEvents",
            validate_events,
            req,
            Repeat::Idempotent
        )
    }

    async fn generate_walking(
        &self,
        req: Request<gpb::GenerateWalkingRequest>,
    ) -> Result<Response<gpb::GenerateWalkingResponse>, Status> {
        forward!(
            self,
            GAIT,
            "GenerateWalking",
            generate_walking,
            req,
            Repeat::Idempotent
        )
    }
}

/// Relays one Classify stream between the caller (`input`, `out`) and a replica; before the
/// first response reached the caller, a failed replica's stream is replayed on another.
/// Returns the tries and the outcome (sent to the caller already).
async fn classify_relay(
    client: GaitClient,
    caller: &Caller,
    deadline: Option<Instant>,
    mut input: Streaming<gpb::ClassifyRequest>,
    out: mpsc::Sender<Result<gpb::ClassifyResponse, Status>>,
) -> (u32, Result<(), Status>) {
    // What the caller has sent, kept until the first response reaches it (then no replay is
    // possible or needed); `None` once over REPLAY_LIMIT.
    let mut sent: Option<Vec<gpb::ClassifyRequest>> = Some(Vec::new());
    let mut answered = false;
    let mut input_done = false;
    let mut tries = 0;
    let mut backoff = FIRST_BACKOFF;
    'attempt: loop {
        tries += 1;
        let (up_tx, up_rx) = mpsc::channel(REPLAY_LIMIT + STREAM_BUFFER);
        // Replay what this stream already carried (fits the channel: at most REPLAY_LIMIT).
        for m in sent.iter().flatten() {
            let _ = up_tx.try_send(m.clone());
        }
        let mut up_tx = (!input_done).then_some(up_tx);
        let mut c = client.clone();
        let r = request_within(
            caller,
            deadline,
            RESEARCH_TIMEOUT,
            ReceiverStream::new(up_rx),
        );
        let mut call = std::pin::pin!(c.classify(r));
        let mut upstream: Option<Streaming<gpb::ClassifyResponse>> = None;
        let mut pending: Option<gpb::ClassifyRequest> = None;
        let failure = loop {
            tokio::select! {
                r = &mut call, if upstream.is_none() => match r {
                    Ok(resp) => upstream = Some(resp.into_inner()),
                    Err(s) => break s,
                },
                permit = async {
                    match up_tx.clone() {
                        Some(t) => t.reserve_owned().await.ok(),
                        None => None,
                    }
                }, if pending.is_some() => {
                    match (permit, pending.take()) {
                        (Some(p), Some(m)) => {
                            p.send(m);
                        }
                        // The replica's side closed: its status comes on the response side.
                        _ => up_tx = None,
                    }
                }
                m = input.message(), if !input_done && pending.is_none() => match m {
                    Ok(Some(m)) => {
                        if let Some(v) = sent.as_mut() {
                            if v.len() < REPLAY_LIMIT {
                                v.push(m.clone());
                            } else {
                                sent = None;
                            }
                        }
                        pending = Some(m);
                    }
                    Ok(None) => {
                        input_done = true;
                        up_tx = None;
                    }
                    // The caller went away: nothing to answer.
                    Err(_) => return (tries, Err(Status::cancelled("the caller ended the stream"))),
                },
                r = async { upstream.as_mut()?.message().await.transpose() }, if upstream.is_some() => match r {
                    Some(Ok(resp)) => {
                        answered = true;
                        sent = None;
                        if out.send(Ok(resp)).await.is_err() {
                            return (tries, Err(Status::cancelled("the caller ended the stream")));
                        }
                    }
                    None => return (tries, Ok(())),
                    Some(Err(s)) => break s,
                },
            }
        };
        let replayable = !answered && sent.is_some();
        let again = replayable
            && Repeat::Idempotent.allows(&failure)
            && tries < MAX_TRIES
            && time_left(deadline, backoff);
        if again {
            tracing::warn!(service = GAIT, rpc = "Classify", tries, error = %failure.message(), "replaying the stream on another replica");
            tokio::time::sleep(backoff).await;
            backoff = (backoff * 2).min(MAX_BACKOFF);
            continue 'attempt;
        }
        let s = outgoing(GAIT, "Classify", failure, replayable);
        let _ = out.send(Err(s.clone())).await;
        return (tries, Err(s));
    }
}

/// The task library pass-through.
#[derive(Clone)]
pub struct TasksProxy {
    client: TasksClient,
}

impl TasksProxy {
    /// Over the task library replicas at `replicas` (health checked, balanced).
    pub fn new(replicas: Replicas) -> Self {
        TasksProxy {
            client: dyad_kit::with_message_limits!(TasksClient::new(balanced_channel(
                replicas,
                RESEARCH_TIMEOUT
            ))),
        }
    }
}

#[tonic::async_trait]
impl tpb::task_library_server::TaskLibrary for TasksProxy {
    async fn create_task(
        &self,
        req: Request<tpb::CreateTaskRequest>,
    ) -> Result<Response<tpb::Task>, Status> {
        // Deduped by content under the task id, inside the write transaction.
        forward!(
            self,
            TASKS,
            "CreateTask",
            create_task,
            req,
            Repeat::Idempotent
        )
    }

    async fn get_task(
        &self,
        req: Request<tpb::GetTaskRequest>,
    ) -> Result<Response<tpb::Task>, Status> {
        forward!(self, TASKS, "GetTask", get_task, req, Repeat::Idempotent)
    }

    async fn list_tasks(
        &self,
        req: Request<tpb::ListTasksRequest>,
    ) -> Result<Response<tpb::ListTasksResponse>, Status> {
        forward!(
            self,
            TASKS,
            "ListTasks",
            list_tasks,
            req,
            Repeat::Idempotent
        )
    }

    async fn add_demonstration(
        &self,
        req: Request<tpb::AddDemonstrationRequest>,
    ) -> Result<Response<tpb::Demonstration>, Status> {
        // Content-addressed: the id is a digest of the content, looked up inside the write
        // transaction, so a repeat returns the stored demonstration.
        forward!(
            self,
            TASKS,
            "AddDemonstration",
            add_demonstration,
            req,
            Repeat::Idempotent
        )
    }

    async fn get_demonstration(
        &self,
        req: Request<tpb::GetDemonstrationRequest>,
    ) -> Result<Response<tpb::Demonstration>, Status> {
        forward!(
            self,
            TASKS,
            "GetDemonstration",
            get_demonstration,
            req,
            Repeat::Idempotent
        )
    }

    async fn list_demonstrations(
        &self,
        req: Request<tpb::ListDemonstrationsRequest>,
    ) -> Result<Response<tpb::ListDemonstrationsResponse>, Status> {
        forward!(
            self,
            TASKS,
            "ListDemonstrations",
            list_demonstrations,
            req,
            Repeat::Idempotent
        )
    }

    async fn export_demonstration(
        &self,
        req: Request<tpb::ExportDemonstrationRequest>,
    ) -> Result<Response<tpb::ExportDemonstrationResponse>, Status> {
        forward!(
            self,
            TASKS,
            "ExportDemonstration",
            export_demonstration,
            req,
            Repeat::Idempotent
        )
    }

    async fn get_definition(
        &self,
        req: Request<tpb::GetDefinitionRequest>,
    ) -> Result<Response<tpb::TaskDefinition>, Status> {
        // A set of demonstrations seen before returns its version (looked up by content key
        // inside the write transaction); a new set gets the next version once.
        forward!(
            self,
            TASKS,
            "GetDefinition",
            get_definition,
            req,
            Repeat::Idempotent
        )
    }

    type PlanStream = ReceiverStream<Result<tpb::PlanStep, Status>>;

    async fn plan(
        &self,
        req: Request<tpb::PlanRequest>,
    ) -> Result<Response<Self::PlanStream>, Status> {
        let (caller, deadline) = admit(&req, TASKS)?;
        let msg = req.into_inner();
        // Open the stream and wait for its first step, repeating on another replica until a
        // step arrives; after that nothing is repeated.
        let mut backoff = FIRST_BACKOFF;
        let mut tries = 0;
        let (mut stream, first) = loop {
            tries += 1;
            let mut c = self.client.clone();
            let r = request_within(&caller, deadline, RESEARCH_TIMEOUT, msg.clone());
            let opened = dyad_kit::deadline::bounded(TASKS, deadline, RESEARCH_TIMEOUT, async {
                let mut s = c.plan(r).await?.into_inner();
                let first = s.message().await?;
                Ok::<_, Status>((s, first))
            })
            .await;
            let s = match opened {
                Ok(Ok(v)) => break v,
                Ok(Err(s)) => s,
                Err(e) => {
                    let s = Status::from(e);
                    audit(TASKS, "Plan", &caller, tries, &Err(s.clone()));
                    return Err(s);
                }
            };
            if !(Repeat::Idempotent.allows(&s) && tries < MAX_TRIES && time_left(deadline, backoff))
            {
                let s = outgoing(TASKS, "Plan", s, true);
                audit(TASKS, "Plan", &caller, tries, &Err(s.clone()));
                return Err(s);
            }
            tracing::warn!(service = TASKS, rpc = "Plan", tries, error = %s.message(), "repeating on another replica");
            tokio::time::sleep(backoff).await;
            backoff = (backoff * 2).min(MAX_BACKOFF);
        };
        let (tx, rx) = mpsc::channel(STREAM_BUFFER);
        tokio::spawn(async move {
            let relay = async {
                let Some(first) = first else {
                    return Ok(());
                };
                let mut steps = 1u32;
                if tx.send(Ok(first)).await.is_err() {
                    return Ok(());
                }
                loop {
                    match stream.message().await {
                        Ok(Some(step)) => {
                            steps += 1;
                            if tx.send(Ok(step)).await.is_err() {
                                return Ok(());
                            }
                        }
                        Ok(None) => return Ok(()),
                        Err(s) => {
                            let s = outgoing(TASKS, "Plan", s, false);
                            let s = Status::new(
                                s.code(),
                                format!("{} (after {steps} steps reached the caller)", s.message()),
                            );
                            let _ = tx.send(Err(s.clone())).await;
                            return Err(s);
                        }
                    }
                }
            };
            let outcome = match deadline {
                Some(d) => match tokio::time::timeout_at(d.into(), relay).await {
                    Ok(r) => r,
                    Err(_) => {
                        let s =
                            Status::deadline_exceeded("task library: Plan ran past the deadline");
                        let _ = tx.send(Err(s.clone())).await;
                        Err(s)
                    }
                },
                None => relay.await,
            };
            audit(TASKS, "Plan", &caller, tries, &outcome);
        });
        Ok(Response::new(ReceiverStream::new(rx)))
    }

    async fn evaluate(
        &self,
        req: Request<tpb::EvaluateRequest>,
    ) -> Result<Response<tpb::EvaluateResponse>, Status> {
        forward!(self, TASKS, "Evaluate", evaluate, req, Repeat::Idempotent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_repeats_only_what_never_started() {
        let refused = Status::unavailable("tcp connect error: Connection refused");
        let cut = Status::unknown("transport error");
        let h2 = Status::internal("h2 protocol error: error reading a body from connection");
        for s in [&refused, &cut, &h2] {
            assert!(Repeat::Idempotent.allows(s), "{s:?}");
        }
        assert!(Repeat::IfNotStarted.allows(&refused));
        assert!(!Repeat::IfNotStarted.allows(&cut));
        assert!(!Repeat::IfNotStarted.allows(&h2));
        // What a service answers is never repeated.
        for s in [
            Status::invalid_argument("name"),
            Status::not_found("model"),
            Status::internal("internal error"),
            Status::deadline_exceeded("late"),
            Status::cancelled("Timeout expired"),
        ] {
            assert!(!Repeat::Idempotent.allows(&s), "{s:?}");
            assert!(!Repeat::IfNotStarted.allows(&s), "{s:?}");
        }
    }

    #[test]
    fn a_cut_fit_says_it_was_not_repeated() {
        let s = outgoing("gait", "Fit", Status::unknown("transport error"), false);
        assert_eq!(s.code(), tonic::Code::Unavailable);
        assert!(s.message().contains("not repeated"), "{}", s.message());
        let s = outgoing("gait", "Fit", Status::cancelled("Timeout expired"), false);
        assert_eq!(s.code(), tonic::Code::DeadlineExceeded);
        let s = outgoing(
            "gait",
            "Fit",
            Status::invalid_argument("name = \"\""),
            false,
        );
        assert_eq!(s.code(), tonic::Code::InvalidArgument);
    }
}
