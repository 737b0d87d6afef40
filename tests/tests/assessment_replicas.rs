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

use dyad_cli::platform::{Context, Service};
use dyad_gateway::clinic::Downstream;
use dyad_kit::client::Replicas;
use dyad_tests::kill::{
    ANY_PORT, As, Clinic, assert_each_trial_once_scored, enrol_and_start, kill_mid_session,
    listeners, serve_child, spawn_child,
};
use dyad_tests::{ball_in_bowl_block, clinician, pg_database};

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
    serve_child(Service::Assessment, ANY_PORT, move |_| Context {
        data_dir: dir,
        // Assessment calls only records; the other addresses are not used.
        down: Downstream::new(records, records, Replicas::one(records)),
        records_database_url_file: None,
        records_database_url: None,
    });
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn session_completes_when_an_assessment_replica_is_killed() {
    dyad_kit::telemetry::init();
    let dir = tempfile::tempdir().unwrap();
    let pg = pg_database().await.unwrap();
    let [ld, lr, la, lg] = listeners().await;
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
    let mut clinic = Clinic::serve([ld, lr, la, lg], &ctx).await;
    let c = &mut clinic.client;
    let clinician = clinician();
    let who = As::Caller(&clinician);
    let session = "S-REPLICA";
    let block = ball_in_bowl_block("replica-block", None, 4);
    let planned = enrol_and_start(c, &who, "R01", session, &block, 11).await;
    assert_eq!(planned, 16);

    // Mid-session: SIGKILL replica B once a few trials are stored and scored; the session
    // completes on the surviving replica.
    let limits = (KILL_AFTER, planned);
    kill_mid_session(c, &who, session, limits, &mut child, "replica B").await;

    // Records: every planned trial once, each with exactly one score.
    assert_each_trial_once_scored(records, &who, session, planned).await;

    clinic.stop().await;
    if let Some(db) = pg {
        db.drop_now().await.unwrap();
    }
}
