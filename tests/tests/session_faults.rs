//! Clinic sessions survive faults (issue 12): the gateway killed with SIGKILL mid-session and
//! restarted, and the assessment service stopped for a while mid-session. Either way the
//! session finishes with every planned trial stored and scored exactly once.
//!
//! The gateway of the first test runs in a child process: this test binary run again with
//! `DYAD_FAULT_GATEWAY` set, which serves the gateway exactly as `dyad serve gateway` does
//! (tokens from the data directory, the same `Service::serve`). The other services run in
//! this process on 127.0.0.1:0 over the same data directory, requiring the same tokens.

use std::collections::BTreeSet;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use dyad_cli::platform::{self, Context, Service};
use dyad_gateway::clinic::Downstream;
use dyad_kit::auth::{Role, bearer_request};
use dyad_kit::server::Limits;
use dyad_kit::tokens::Secret;
use dyad_proto::clinic::v1 as pb;
use dyad_proto::records::v1 as rpb;
use dyad_tests::ball_in_bowl_block;
use dyad_tests::kill::{As, Running, enrol_and_start, listener, serve, summary, wait_for};
use tonic::transport::Channel;

/// 12 ball-in-bowl trials of one arm.
fn block() -> String {
    ball_in_bowl_block("fault-block", None, 3)
}
const PLANNED: usize = 12;

const CHILD_ENV: &str = "DYAD_FAULT_GATEWAY";

/// Device simulator, records and assessment over `dir`, requiring its tokens.
struct Backends {
    ctx: Context,
    limits: Limits,
    device: Running,
    records: Running,
    assessment: Option<Running>,
    clinician: Secret,
}

async fn backends(dir: &Path) -> Backends {
    dyad_kit::telemetry::init();
    let mut limits = Limits::default();
    platform::require_tokens(&mut limits, dir).unwrap();
    let (_, clinician) = dyad_kit::tokens::local_token(
        dir,
        "fault-clinician.token",
        Role::Clinician,
        "fault-clinician",
    )
    .unwrap();
    // The limits loaded the token store before the clinician's token existed: load it again.
    let mut limits = Limits::default();
    platform::require_tokens(&mut limits, dir).unwrap();
    let (d, r, a) = (listener().await, listener().await, listener().await);
    let ctx = Context {
        data_dir: dir.to_path_buf(),
        down: Downstream::new(
            d.local_addr().unwrap(),
            r.local_addr().unwrap(),
            dyad_kit::client::Replicas::one(a.local_addr().unwrap()),
        ),
        records_database_url_file: None,
        records_database_url: None,
    };
    Backends {
        device: serve(Service::DeviceSim, d, &ctx, &limits),
        records: serve(Service::Records, r, &ctx, &limits),
        assessment: Some(serve(Service::Assessment, a, &ctx, &limits)),
        ctx,
        limits,
        clinician,
    }
}

impl Backends {
    async fn stop(mut self) {
        if let Some(a) = self.assessment.take() {
            a.stop().await;
        }
        self.device.stop().await;
        self.records.stop().await;
    }

    async fn records(&self) -> rpb::records_client::RecordsClient<Channel> {
        let ch = Channel::from_shared(format!("http://{}", self.ctx.down.records))
            .unwrap()
            .connect()
            .await
            .unwrap();
        rpb::records_client::RecordsClient::new(ch)
            .max_decoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES)
    }

    /// The session's trials in records and how many scores each has. Records answers
    /// UNAVAILABLE while its database is busy (as it can be just after the gateway's
    /// restart); clients are told to retry then, and so does this check.
    async fn stored(&self, session: &str) -> Vec<(u32, usize)> {
        let mut rec = self.records().await;
        let mut attempt = 0;
        loop {
            attempt += 1;
            match Self::stored_once(&mut rec, &self.clinician, session).await {
                Ok(stored) => return stored,
                Err(s) if s.code() == tonic::Code::Unavailable && attempt < 20 => {
                    tokio::time::sleep(Duration::from_millis(250)).await;
                }
                Err(s) => panic!("reading session {session} from records: {s}"),
            }
        }
    }

    async fn stored_once(
        rec: &mut rpb::records_client::RecordsClient<Channel>,
        clinician: &Secret,
        session: &str,
    ) -> Result<Vec<(u32, usize)>, tonic::Status> {
        let trials = rec
            .list_trials(bearer_request(
                clinician,
                rpb::ListTrialsRequest {
                    session_id: session.into(),
                },
            ))
            .await?
            .into_inner()
            .trials;
        let scores = rec
            .list_scores(bearer_request(
                clinician,
                rpb::ListScoresRequest {
                    trial_id: String::new(),
                    session_id: session.into(),
                },
            ))
            .await?
            .into_inner()
            .scores;
        Ok(trials
            .iter()
            .map(|t| {
                (
                    t.ordinal,
                    scores.iter().filter(|s| s.trial_id == t.trial_id).count(),
                )
            })
            .collect())
    }

    fn assert_each_once(&self, stored: &[(u32, usize)]) {
        assert_eq!(
            stored.len(),
            PLANNED,
            "every planned trial is in records: {stored:?}"
        );
        let ordinals: BTreeSet<u32> = stored.iter().map(|(o, _)| *o).collect();
        assert_eq!(ordinals, (0..PLANNED as u32).collect(), "each ordinal once");
        assert!(
            stored.iter().all(|(_, n)| *n == 1),
            "one score per trial: {stored:?}"
        );
    }
}

async fn clinic(addr: SocketAddr) -> pb::clinic_client::ClinicClient<Channel> {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        match Channel::from_shared(format!("http://{addr}"))
            .unwrap()
            .connect()
            .await
        {
            Ok(ch) => return pb::clinic_client::ClinicClient::new(ch),
            Err(e) if Instant::now() < deadline => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(e) => panic!("gateway at {addr} not reachable: {e}"),
        }
    }
}

/// The gateway as `dyad serve gateway` runs it, in a child process (see the module docs).
#[test]
#[ignore = "the child process of gateway_killed_mid_session_resumes_after_restart"]
fn fault_gateway_child() {
    let Ok(args) = std::env::var(CHILD_ENV) else {
        panic!("run by gateway_killed_mid_session_resumes_after_restart only");
    };
    let a: Vec<&str> = args.split(' ').collect();
    let (addr, dir) = (a[0].parse::<SocketAddr>().unwrap(), PathBuf::from(a[4]));
    let down = Downstream::new(
        a[1].parse().unwrap(),
        a[2].parse().unwrap(),
        dyad_kit::client::Replicas::one(a[3].parse().unwrap()),
    );
    tokio::runtime::Runtime::new()
        .unwrap()
        .block_on(async move {
            dyad_kit::telemetry::init();
            let mut limits = Limits::default();
            platform::require_tokens(&mut limits, &dir).unwrap();
            let listener = dyad_kit::server::bind(addr).await.unwrap();
            let ctx = Context {
                data_dir: dir,
                down,
                records_database_url_file: None,
                records_database_url: None,
            };
            // Runs until killed.
            Service::Gateway
                .serve(listener, &ctx, &limits, std::future::pending())
                .await
                .unwrap();
        });
}

fn spawn_gateway(addr: SocketAddr, b: &Backends) -> std::process::Child {
    let d = &b.ctx.down;
    // This process's services share one service token (the first test to start sets it);
    // the child gateway must carry the same one, as separate `dyad serve` processes on one
    // data directory do.
    let token_file = b.ctx.data_dir.join("parent-service.token");
    std::fs::write(&token_file, dyad_kit::tokens::service_token().expose()).unwrap();
    std::process::Command::new(std::env::current_exe().unwrap())
        .env(dyad_kit::tokens::SERVICE_TOKEN_ENV, &token_file)
        .args([
            "fault_gateway_child",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(
            CHILD_ENV,
            format!(
                "{addr} {} {} {} {}",
                d.device,
                d.records,
                d.assessment,
                b.ctx.data_dir.display()
            ),
        )
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gateway_killed_mid_session_resumes_after_restart() {
    let dir = tempfile::tempdir().unwrap();
    let b = backends(dir.path()).await;
    let addr = listener().await.local_addr().unwrap();
    let mut child = spawn_gateway(addr, &b);
    let mut c = clinic(addr).await;
    let token = b.clinician.clone();
    assert_eq!(
        enrol_and_start(&mut c, &As::Token(&token), "F01", "S-KILL", &block(), 5).await,
        PLANNED
    );
    let before = wait_for(
        &mut c,
        &As::Token(&token),
        "S-KILL",
        Duration::from_secs(120),
        |s| s.stored >= 4,
    )
    .await;
    assert!(before.stored < PLANNED as u32, "killed mid-session");
    // SIGKILL: no shutdown, no flush; whatever step was under way is cut.
    child.kill().unwrap();
    child.wait().unwrap();
    let at_kill = b.stored("S-KILL").await;
    assert!(at_kill.len() < PLANNED && at_kill.len() >= 4, "{at_kill:?}");
    let mut child = spawn_gateway(addr, &b);
    let mut c = clinic(addr).await;
    let after = wait_for(
        &mut c,
        &As::Token(&token),
        "S-KILL",
        Duration::from_secs(180),
        |s| s.state == "finished",
    )
    .await;
    assert_eq!(
        (after.stored as usize, after.planned as usize),
        (PLANNED, PLANNED)
    );
    assert_eq!(after.status, "completed");
    let ordinals: Vec<u32> = after.trials.iter().map(|t| t.ordinal).collect();
    assert_eq!(ordinals, (0..PLANNED as u32).collect::<Vec<_>>());
    b.assert_each_once(&b.stored("S-KILL").await);
    assert!(dyad_gateway::report::report_path(dir.path(), "S-KILL").exists());
    child.kill().unwrap();
    child.wait().unwrap();
    b.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn assessment_stopped_mid_session_the_session_completes_once_it_is_back() {
    let dir = tempfile::tempdir().unwrap();
    let mut b = backends(dir.path()).await;
    let gl = listener().await;
    let addr = gl.local_addr().unwrap();
    let gateway = serve(Service::Gateway, gl, &b.ctx, &b.limits);
    let mut c = clinic(addr).await;
    let token = b.clinician.clone();
    assert_eq!(
        enrol_and_start(&mut c, &As::Token(&token), "F01", "S-ASSESS", &block(), 5).await,
        PLANNED
    );
    wait_for(
        &mut c,
        &As::Token(&token),
        "S-ASSESS",
        Duration::from_secs(120),
        |s| s.stored >= 3,
    )
    .await;
    let assessment_addr = b.ctx.down.assessment;
    b.assessment.take().unwrap().stop().await;
    let stopped_at = summary(&mut c, &As::Token(&token), "S-ASSESS")
        .await
        .unwrap()
        .stored;
    // Down for 4 s: no trial can be scored, so none is reported done; the session retries.
    tokio::time::sleep(Duration::from_secs(4)).await;
    let during = summary(&mut c, &As::Token(&token), "S-ASSESS")
        .await
        .unwrap();
    assert!(
        during.stored <= stopped_at + 1,
        "{} stored while assessment was down",
        during.stored
    );
    assert_ne!(
        during.state, "paused",
        "retried within the deadline: {}",
        during.reason
    );
    assert_ne!(during.state, "finished");
    let again = dyad_kit::server::bind(assessment_addr).await.unwrap();
    b.assessment = Some(serve(Service::Assessment, again, &b.ctx, &b.limits));
    let done = wait_for(
        &mut c,
        &As::Token(&token),
        "S-ASSESS",
        Duration::from_secs(180),
        |s| s.state == "finished",
    )
    .await;
    assert_eq!(
        (done.stored as usize, done.planned as usize),
        (PLANNED, PLANNED)
    );
    b.assert_each_once(&b.stored("S-ASSESS").await);
    gateway.stop().await;
    b.stop().await;
}
