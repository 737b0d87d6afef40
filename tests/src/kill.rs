//! What the kill tests share (`session_faults`, `assessment_replicas`, `device_replicas`,
//! `gait_tasks_replicas`): services started in this process with their own stop switch, a
//! service run as a child process of the test binary so that it can be killed with SIGKILL,
//! polling a session's summary, a session killed into mid-way, and the check that every
//! planned trial is stored and scored exactly once.

#![allow(
    clippy::unwrap_used,
    reason = "test support: a failed step fails the calling test, as an assert does"
)]

use std::collections::BTreeSet;
use std::io::BufRead as _;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use dyad_cli::platform::{Context, Service};
use dyad_kit::auth::{Caller, bearer_request};
use dyad_kit::server::Limits;
use dyad_kit::tokens::Secret;
use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{Group, Side};
use dyad_proto::records::v1 as rpb;
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tonic::transport::Channel;

/// One in-process service with its own stop switch.
pub struct Running {
    stop: watch::Sender<bool>,
    task: JoinHandle<anyhow::Result<()>>,
}

impl Running {
    /// Stops the service and waits for it; panics if it failed.
    pub async fn stop(self) {
        let _ = self.stop.send(true);
        self.task.await.unwrap().unwrap();
    }
}

/// Serves `service` on `listener` in this process, as `dyad serve` does.
pub fn serve(
    service: Service,
    listener: tokio::net::TcpListener,
    ctx: &Context,
    limits: &Limits,
) -> Running {
    let (stop, mut rx) = watch::channel(false);
    let (ctx, limits) = (ctx.clone(), limits.clone());
    let task = tokio::spawn(async move {
        let shutdown = async move {
            let _ = rx.wait_for(|s| *s).await;
        };
        service.serve(listener, &ctx, &limits, shutdown).await
    });
    Running { stop, task }
}

/// 127.0.0.1 with port 0: any free port.
pub const ANY_PORT: SocketAddr =
    SocketAddr::new(std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST), 0);

/// A listener on 127.0.0.1 and a free port.
pub async fn listener() -> tokio::net::TcpListener {
    dyad_kit::server::bind(ANY_PORT).await.unwrap()
}

/// `N` listeners on 127.0.0.1, each on a free port.
pub async fn listeners<const N: usize>() -> [tokio::net::TcpListener; N] {
    let mut all = Vec::with_capacity(N);
    for _ in 0..N {
        all.push(listener().await);
    }
    match all.try_into() {
        Ok(all) => all,
        Err(_) => unreachable!("N listeners were bound"),
    }
}

/// Runs the ignored test `child_test` of this test binary as a child process, with
/// `env` set (its only way to know it was asked), and returns it with the address it
/// prints on stdout once bound. The child's stderr is dropped.
pub fn spawn_child(child_test: &str, env: (&str, &str)) -> (std::process::Child, SocketAddr) {
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", child_test, "--ignored", "--nocapture"])
        .args(["--test-threads", "1", "-q"])
        .env(env.0, env.1)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
    let addr = loop {
        let mut line = String::new();
        assert!(
            out.read_line(&mut line).unwrap() > 0,
            "{child_test} exited before printing its address"
        );
        if let Ok(a) = line.trim().parse() {
            break a;
        }
    };
    (child, addr)
}

/// Serves `service` in this (child) process on `addr` (port 0 for any free port), prints
/// the bound address on stdout for [`spawn_child`], and runs until killed. `ctx` gets the
/// bound address (for services that call nothing, it stands in for every downstream).
pub fn serve_child(
    service: Service,
    addr: SocketAddr,
    ctx: impl FnOnce(SocketAddr) -> Context + Send + 'static,
) {
    tokio::runtime::Runtime::new()
        .unwrap()
        .block_on(async move {
            dyad_kit::telemetry::init();
            let l = dyad_kit::server::bind(addr).await.unwrap();
            let addr = l.local_addr().unwrap();
            println!("{addr}");
            let ctx = ctx(addr);
            service
                .serve(l, &ctx, &Limits::default(), std::future::pending())
                .await
                .unwrap();
        });
}

/// Device simulator, records, assessment and the gateway served in this process, with a
/// clinic client on the gateway.
pub struct Clinic {
    pub client: pb::clinic_client::ClinicClient<Channel>,
    services: Vec<Running>,
}

impl Clinic {
    /// Serves the four services on their listeners (device, records, assessment, gateway,
    /// in that order) with `ctx`, and connects to the gateway.
    pub async fn serve(listeners: [tokio::net::TcpListener; 4], ctx: &Context) -> Self {
        let gateway = listeners[3].local_addr().unwrap();
        let services = [
            Service::DeviceSim,
            Service::Records,
            Service::Assessment,
            Service::Gateway,
        ]
        .into_iter()
        .zip(listeners)
        .map(|(service, l)| serve(service, l, ctx, &Limits::default()))
        .collect();
        let ch = Channel::from_shared(format!("http://{gateway}"))
            .unwrap()
            .connect()
            .await
            .unwrap();
        let client = pb::clinic_client::ClinicClient::new(ch);
        Self { client, services }
    }

    /// Drops the client, then stops every service.
    pub async fn stop(self) {
        drop(self.client);
        for s in self.services {
            s.stop().await;
        }
    }
}

/// Waits until `session` has `kill_after` trials stored, kills `child` (SIGKILL) while the
/// session is still under way, and waits for the session to end; asserts that it finished
/// with `planned` trials stored and returns its summary. `what` names the killed service in
/// the failure messages.
pub async fn kill_mid_session(
    c: &mut pb::clinic_client::ClinicClient<Channel>,
    who: &As<'_>,
    session: &str,
    (kill_after, planned): (u32, usize),
    child: &mut std::process::Child,
    what: &str,
) -> pb::SessionSummary {
    let mid = wait_for(c, who, session, Duration::from_secs(120), |s| {
        s.stored >= kill_after
    })
    .await;
    assert!(
        (mid.stored as usize) < planned,
        "the session finished before {what} was killed"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    let done = wait_for(c, who, session, Duration::from_secs(240), |s| {
        matches!(s.state.as_str(), "finished" | "aborted" | "paused")
    })
    .await;
    assert_eq!(
        done.state, "finished",
        "the session completes without {what} ({})",
        done.reason
    );
    assert_eq!(done.stored as usize, planned);
    done
}

/// Who a test calls as: a test caller (the harness's trusted metadata) or a bearer token.
pub enum As<'a> {
    Caller(&'a Caller),
    Token(&'a Secret),
}

impl As<'_> {
    pub fn request<T>(&self, msg: T) -> tonic::Request<T> {
        match self {
            As::Caller(c) => c.request(msg),
            As::Token(t) => bearer_request(t, msg),
        }
    }
}

/// The session's summary as `who` reads it.
pub async fn summary(
    c: &mut pb::clinic_client::ClinicClient<Channel>,
    who: &As<'_>,
    id: &str,
) -> Result<pb::SessionSummary, tonic::Status> {
    c.get_session_summary(who.request(pb::GetSessionSummaryRequest {
        session_id: id.into(),
        include_plan: false,
    }))
    .await
    .map(tonic::Response::into_inner)
}

/// Polls the summary until `done` holds, or panics after `within`. A failed read (a
/// service restarting) is retried until then.
pub async fn wait_for(
    c: &mut pb::clinic_client::ClinicClient<Channel>,
    who: &As<'_>,
    id: &str,
    within: Duration,
    done: impl Fn(&pb::SessionSummary) -> bool,
) -> pb::SessionSummary {
    let until = Instant::now() + within;
    loop {
        match summary(c, who, id).await {
            Ok(s) if done(&s) => return s,
            Ok(s) => assert!(
                Instant::now() < until,
                "gave up waiting: {} {} stored {}/{}",
                s.state,
                s.reason,
                s.stored,
                s.planned
            ),
            Err(e) => assert!(Instant::now() < until, "gave up waiting for a summary: {e}"),
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Enrols the able-bodied participant `participant` and starts `session` of `protocol_toml`
/// for them with `seed`; returns the number of planned trials.
pub async fn enrol_and_start(
    c: &mut pb::clinic_client::ClinicClient<Channel>,
    who: &As<'_>,
    participant: &str,
    session: &str,
    protocol_toml: &str,
    seed: u64,
) -> usize {
    c.enrol_participant(who.request(pb::EnrolParticipantRequest {
        participant_id: participant.into(),
        code: format!("C-{participant}"),
        group: Group::AbleBodied as i32,
        age: 40,
        sex: String::new(),
        dominant_hand: Side::Right as i32,
        affected_side: 0,
        years_since_stroke: 0.0,
        ue_fma_total: 0,
    }))
    .await
    .unwrap();
    let s = c
        .start_session(who.request(pb::RunSessionRequest {
            session_id: session.into(),
            participant_id: participant.into(),
            seed,
            protocol_toml: protocol_toml.into(),
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    s.planned as usize
}

/// Asserts that records at `records` holds `planned` trials of `session`, each ordinal
/// once and each trial with exactly one score; returns the trials.
pub async fn assert_each_trial_once_scored(
    records: SocketAddr,
    who: &As<'_>,
    session: &str,
    planned: usize,
) -> Vec<rpb::Trial> {
    let mut rec = rpb::records_client::RecordsClient::new(
        Channel::from_shared(format!("http://{records}"))
            .unwrap()
            .connect()
            .await
            .unwrap(),
    )
    .max_decoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES);
    let trials = rec
        .list_trials(who.request(rpb::ListTrialsRequest {
            session_id: session.into(),
        }))
        .await
        .unwrap()
        .into_inner()
        .trials;
    let scores = rec
        .list_scores(who.request(rpb::ListScoresRequest {
            trial_id: String::new(),
            session_id: session.into(),
        }))
        .await
        .unwrap()
        .into_inner()
        .scores;
    assert_eq!(trials.len(), planned, "every planned trial is in records");
    let ordinals: BTreeSet<u32> = trials.iter().map(|t| t.ordinal).collect();
    assert_eq!(ordinals, (0..planned as u32).collect(), "each ordinal once");
    for t in &trials {
        let n = scores.iter().filter(|s| s.trial_id == t.trial_id).count();
        assert_eq!(n, 1, "trial {} has {n} scores", t.trial_id);
    }
    assert_eq!(scores.len(), planned);
    trials
}
