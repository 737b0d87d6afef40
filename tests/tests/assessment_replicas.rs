//! Assessment replicas (issue 14): the gateway balances scoring over two assessment replicas;
//! one is killed with SIGKILL mid-session, and the session still completes with every
//! planned trial stored and scored exactly once (the scores counted per trial in records).
//!
//! Replica A runs in this process; replica B is this test binary run again with
//! `DYAD_REPLICA_CHILD` set, serving assessment exactly as `dyad serve assessment` does (the
//! same `Service::serve`), so it can be killed outright. B prints its address on stdout once
//! bound. Records run on PostgreSQL when `DYAD_TEST_PG_URL` is set, as every harness does.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use dyad_cli::platform::{Context, Service};
use dyad_gateway::clinic::Downstream;
use dyad_kit::client::Replicas;
use dyad_kit::server::Limits;
use dyad_proto::clinic::v1 as pb;
use dyad_tests::kill::{
    As, assert_each_trial_once_scored, enrol_and_start, listener, serve, spawn_child, wait_for,
};
use dyad_tests::{PgDatabase, clinician, pg_server};
use tonic::transport::Channel;

/// 16 ball-in-bowl trials of one arm.
const BLOCK: &str = r#"name = "replica-block"
window_hz = 0.4
[[visit]]
max_minutes = 30
arms = "one-random"
[[visit.step]]
kind = "trials"
task = "ball-in-bowl"
duration_s = 30
resonances_hz = [0.5, 1.0, 1.5, 2.5]
sets = 1
per_set = 4
conditions = [ { ball = "moving", haptics = true } ]
"#;
const PLANNED: usize = 16;
/// Trials stored before replica B is killed.
const KILL_AFTER: u32 = 4;

const CHILD_ENV: &str = "DYAD_REPLICA_CHILD";

/// Replica B: serves assessment on 127.0.0.1:0 (its address on stdout) until killed.
#[test]
#[ignore = "the child process of session_completes_when_an_assessment_replica_is_killed"]
fn replica_child() {
    let Ok(args) = std::env::var(CHILD_ENV) else {
        panic!("run by session_completes_when_an_assessment_replica_is_killed only");
    };
    let a: Vec<&str> = args.split(' ').collect();
    let records: SocketAddr = a[0].parse().unwrap();
    let dir = PathBuf::from(a[1]);
    tokio::runtime::Runtime::new()
        .unwrap()
        .block_on(async move {
            dyad_kit::telemetry::init();
            let l = listener().await;
            println!("{}", l.local_addr().unwrap());
            let ctx = Context {
                data_dir: dir,
                // Assessment calls only records; the other addresses are not used.
                down: Downstream::new(records, records, Replicas::one(records)),
                records_database_url_file: None,
                records_database_url: None,
            };
            // Runs until killed.
            Service::Assessment
                .serve(l, &ctx, &Limits::default(), std::future::pending())
                .await
                .unwrap();
        });
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn session_completes_when_an_assessment_replica_is_killed() {
    dyad_kit::telemetry::init();
    let dir = tempfile::tempdir().unwrap();
    let pg = match pg_server() {
        Some(server) => Some(PgDatabase::create(&server).await.unwrap()),
        None => None,
    };
    let (ld, lr, la, lg) = (
        listener().await,
        listener().await,
        listener().await,
        listener().await,
    );
    let records = lr.local_addr().unwrap();
    // Replica B, in a child process.
    let child_args = format!("{records} {}", dir.path().display());
    let (mut child, b) = spawn_child("replica_child", (CHILD_ENV, &child_args));
    let a = la.local_addr().unwrap();
    let ctx = Context {
        data_dir: dir.path().to_path_buf(),
        down: Downstream::new(
            ld.local_addr().unwrap(),
            records,
            Replicas::new(&[a, b]).unwrap(),
        ),
        records_database_url_file: None,
        records_database_url: pg.as_ref().map(|d| d.url.clone()),
    };
    let gateway_addr = lg.local_addr().unwrap();
    let services = vec![
        serve(Service::DeviceSim, ld, &ctx, &Limits::default()),
        serve(Service::Records, lr, &ctx, &Limits::default()),
        serve(Service::Assessment, la, &ctx, &Limits::default()),
        serve(Service::Gateway, lg, &ctx, &Limits::default()),
    ];
    let ch = Channel::from_shared(format!("http://{gateway_addr}"))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut c = pb::clinic_client::ClinicClient::new(ch.clone());
    let clinician = clinician();
    let who = As::Caller(&clinician);
    let session = "S-REPLICA";
    let planned = enrol_and_start(&mut c, &who, "R01", session, BLOCK, 11).await;
    assert_eq!(planned, PLANNED);

    // Mid-session: SIGKILL replica B once a few trials are stored and scored.
    let mid = wait_for(&mut c, &who, session, Duration::from_secs(120), |s| {
        s.stored >= KILL_AFTER
    })
    .await;
    assert!(
        (mid.stored as usize) < PLANNED,
        "the session finished before the kill"
    );
    child.kill().unwrap();
    child.wait().unwrap();

    let done = wait_for(&mut c, &who, session, Duration::from_secs(240), |s| {
        matches!(s.state.as_str(), "finished" | "aborted" | "paused")
    })
    .await;
    assert_eq!(
        done.state, "finished",
        "the session completes on the surviving replica ({})",
        done.reason
    );
    assert_eq!(done.stored as usize, PLANNED);

    // Records: every planned trial once, each with exactly one score.
    assert_each_trial_once_scored(records, &who, session, PLANNED).await;

    drop(ch);
    for s in services {
        s.stop().await;
    }
    if let Some(db) = pg {
        db.drop_now().await.unwrap();
    }
}
