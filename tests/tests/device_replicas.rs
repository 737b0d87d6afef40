//! Device simulator replicas (issue 14): the gateway balances a session's trials over two
//! device-sim replicas; one is killed with SIGKILL mid-session (a recording on it is cut
//! mid-stream, or a call finds it gone), and the session still completes with every planned
//! trial stored exactly once, scored once, and recorded as an undisturbed session records it
//! (the same task scores: a recording is deterministic given its seed, whichever replica
//! made it).
//!
//! Replica A runs in this process; replica B is this test binary run again with
//! `DYAD_DEVICE_REPLICA_CHILD` set, serving the device simulator exactly as `dyad serve
//! device-sim` does (the same `Service::serve`), so it can be killed outright. B prints its
//! address on stdout once bound. Records run on PostgreSQL when `DYAD_TEST_PG_URL` is set.

use std::time::Duration;

use dyad_cli::platform::{Context, Service};
use dyad_gateway::clinic::Downstream;
use dyad_kit::client::Replicas;
use dyad_proto::clinic::v1 as pb;
use dyad_tests::kill::{
    ANY_PORT, As, Clinic, assert_each_trial_once_scored, enrol_and_start, kill_mid_session,
    listeners, serve_child, spawn_child, wait_for,
};
use dyad_tests::{ball_in_bowl_block, clinician, pg_database};

/// Trials stored before replica B is killed.
const KILL_AFTER: u32 = 4;

const CHILD_ENV: &str = "DYAD_DEVICE_REPLICA_CHILD";

/// Replica B: serves the device simulator on 127.0.0.1:0 (its address on stdout) until
/// killed.
#[test]
#[ignore = "the child process of session_completes_when_a_device_replica_is_killed"]
fn device_replica_child() {
    if std::env::var(CHILD_ENV).is_err() {
        panic!("run by session_completes_when_a_device_replica_is_killed only");
    }
    let dir = tempfile::tempdir().unwrap();
    serve_child(Service::DeviceSim, ANY_PORT, move |any| Context {
        data_dir: dir.keep(),
        // The device simulator calls nothing.
        down: Downstream::new(any, any, Replicas::one(any)),
        records_database_url_file: None,
        records_database_url: None,
    });
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn session_completes_when_a_device_replica_is_killed() {
    dyad_kit::telemetry::init();
    let dir = tempfile::tempdir().unwrap();
    let pg = pg_database().await.unwrap();
    let [ld, lr, la, lg] = listeners().await;
    let records = lr.local_addr().unwrap();
    // Replica B, in a child process.
    let (mut child, b) = spawn_child("device_replica_child", (CHILD_ENV, "1"));
    let a = ld.local_addr().unwrap();
    let ctx = Context {
        data_dir: dir.path().to_path_buf(),
        down: Downstream::new(a, records, Replicas::one(la.local_addr().unwrap()))
            .with_device_replicas(Replicas::new(&[a, b]).unwrap()),
        records_database_url_file: None,
        records_database_url: pg.as_ref().map(|d| d.url.clone()),
    };
    let mut clinic = Clinic::serve([ld, lr, la, lg], &ctx).await;
    let c = &mut clinic.client;
    let clinician = clinician();
    let who = As::Caller(&clinician);
    let session = "S-DEVICE-REPLICA";
    let block = ball_in_bowl_block("device-replica-block", None, 4);
    let planned = enrol_and_start(c, &who, "V01", session, &block, 11).await;
    assert_eq!(planned, 16);

    // Mid-session: SIGKILL replica B once a few trials are stored and scored (B plays about
    // half of the recordings, so one is likely under way on it); the session completes on
    // the surviving device replica.
    let limits = (KILL_AFTER, planned);
    let done = kill_mid_session(c, &who, session, limits, &mut child, "device replica B").await;

    // Records: every planned trial once, each with exactly one score.
    assert_each_trial_once_scored(records, &who, session, planned).await;

    // The same session undisturbed (same participant and seed, so the same trials and
    // seeds), on replica A alone: every trial's outcome is the same.
    let reference = "S-DEVICE-REFERENCE";
    c.start_session(who.request(pb::RunSessionRequest {
        session_id: reference.into(),
        participant_id: "V01".into(),
        seed: 11,
        protocol_toml: block,
        ..Default::default()
    }))
    .await
    .unwrap();
    let undisturbed = wait_for(c, &who, reference, Duration::from_secs(240), |s| {
        matches!(s.state.as_str(), "finished" | "aborted" | "paused")
    })
    .await;
    assert_eq!(undisturbed.state, "finished", "{}", undisturbed.reason);
    assert_eq!(undisturbed.trials.len(), done.trials.len());
    for (got, want) in done.trials.iter().zip(&undisturbed.trials) {
        assert_eq!(got.ordinal, want.ordinal);
        assert_eq!(got.resonance_hz, want.resonance_hz);
        assert_eq!(
            got.targets_collected, want.targets_collected,
            "trial {}",
            got.ordinal
        );
        assert_eq!(
            got.energy_at_resonance.to_bits(),
            want.energy_at_resonance.to_bits(),
            "trial {}: {} vs {}",
            got.ordinal,
            got.energy_at_resonance,
            want.energy_at_resonance
        );
    }

    clinic.stop().await;
    if let Some(db) = pg {
        db.drop_now().await.unwrap();
    }
}
