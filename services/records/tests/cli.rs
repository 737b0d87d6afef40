//! `dyad records export|erase` on a data directory: the clap surface the lead wires, a CSV
//! file that appears whole, the audit rows, and refusals that leave no file behind.

use clap::Parser;
use dyad_kit::auth::{Caller, Role};
use dyad_proto::common::v1 as common;
use dyad_proto::records::v1 as pb;
use dyad_records::cli::{Command, DB_FILE, run};
use dyad_records::{RecordsService, Store};
use pb::records_server::Records as _;

#[derive(Debug, Parser)]
struct Dyad {
    #[command(subcommand)]
    records: Command,
}

fn parse(args: &[&str]) -> Result<Command, clap::Error> {
    Dyad::try_parse_from(std::iter::once("records").chain(args.iter().copied())).map(|d| d.records)
}

async fn seeded(dir: &std::path::Path) {
    let svc = RecordsService::new(Store::open(&dir.join(DB_FILE)).await.unwrap());
    let c = Caller {
        actor: "staff-c1".into(),
        role: Role::Clinician,
    };
    svc.create_participant(c.request(pb::Participant {
        participant_id: "P1".into(),
        code: "S07".into(),
        group: common::Group::Stroke as i32,
        ..Default::default()
    }))
    .await
    .unwrap();
    svc.create_session(c.request(pb::Session {
        session_id: "S1".into(),
        participant_id: "P1".into(),
        protocol: "stroke".into(),
        ..Default::default()
    }))
    .await
    .unwrap();
    for i in 0..3 {
        svc.store_trial(c.request(pb::Trial {
            trial_id: format!("T{i}"),
            session_id: "S1".into(),
            ordinal: i,
            conditions: Some(common::TrialConditions {
                task: common::Task::BallInBowl as i32,
                resonance_hz: 1.0,
                ball: common::BallMotion::Still as i32,
                side: common::Side::Right as i32,
                arm_role: common::ArmRole::Nonparetic as i32,
                duration_s: 1.0,
                ..Default::default()
            }),
            status: "completed".into(),
            excluded: i == 2,
            exclusion_reason: if i == 2 {
                "seemed tired".into()
            } else {
                String::new()
            },
            series: Some(common::TimeSeries {
                sample_rate_hz: 10.0,
                start_time_s: 0.0,
                channels: vec![common::Channel {
                    name: "fx".into(),
                    unit: "N".into(),
                    values: vec![0.5; 10],
                }],
            }),
            ..Default::default()
        }))
        .await
        .unwrap();
    }
    svc.store().close().await;
}

#[tokio::test]
async fn export_writes_the_csv_whole_and_erase_reports_the_rows() {
    let dir = tempfile::tempdir().unwrap();
    seeded(dir.path()).await;
    let data = dir.path().to_str().unwrap();
    let out = dir.path().join("s1.csv");

    let cmd = parse(&[
        "export",
        "--data-dir",
        data,
        "--session",
        "S1",
        "--what",
        "trials",
        "--output",
        out.to_str().unwrap(),
        "--actor",
        "staff-r9",
        "--role",
        "researcher",
    ])
    .unwrap();
    run(cmd).await.unwrap();
    let csv = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = csv.split("\r\n").collect();
    assert!(
        lines[0].starts_with("participant_id,session_id,trial_id,ordinal,task,"),
        "{}",
        lines[0]
    );
    assert_eq!(
        lines.len(),
        5,
        "header, three trials, and the final CRLF: {csv:?}"
    );
    assert!(
        lines[1].starts_with("P1,S1,T0,0,ball-in-bowl,1,0,still,right,nonparetic,"),
        "{}",
        lines[1]
    );
    // The researcher's view: the free-text reason is not exported.
    assert!(!csv.contains("tired"), "{csv}");
    assert!(!dir.path().join("s1.csv.partial").exists());

    // The export is in the audit log under the actor given.
    let store = Store::open(&dir.path().join(DB_FILE)).await.unwrap();
    let admin = Caller {
        actor: "staff-a1".into(),
        role: Role::Admin,
    };
    let audit = store.list_audit(&admin, 10).await.unwrap();
    assert!(
        audit.iter().any(|e| e.actor == "staff-r9"
            && e.role == "researcher"
            && e.action == "export_trials_csv"
            && e.entity_id == "S1"),
        "{audit:?}"
    );
    store.close().await;

    // Unknown session: refused, and no file appears.
    let missing = dir.path().join("none.csv");
    let cmd = parse(&[
        "export",
        "--data-dir",
        data,
        "--session",
        "S9",
        "--what",
        "scores",
        "--output",
        missing.to_str().unwrap(),
    ])
    .unwrap();
    let e = run(cmd).await.unwrap_err();
    assert!(format!("{e:#}").contains("S9"), "{e:#}");
    assert!(!missing.exists());

    let cmd = parse(&[
        "erase",
        "--data-dir",
        data,
        "--participant",
        "P1",
        "--actor",
        "staff-a1",
    ])
    .unwrap();
    run(cmd).await.unwrap();
    let store = Store::open(&dir.path().join(DB_FILE)).await.unwrap();
    let e = store.get_participant(&admin, "P1").await.unwrap_err();
    assert!(e.to_string().contains("P1"), "{e}");
    store.close().await;
}

#[test]
fn the_command_line_is_checked() {
    // Exactly one of --session and --participant, and --what is trials or scores.
    assert!(parse(&["export", "--data-dir", "d", "--what", "trials"]).is_err());
    assert!(
        parse(&[
            "export",
            "--data-dir",
            "d",
            "--session",
            "S1",
            "--participant",
            "P1",
            "--what",
            "trials"
        ])
        .is_err()
    );
    assert!(
        parse(&[
            "export",
            "--data-dir",
            "d",
            "--session",
            "S1",
            "--what",
            "samples"
        ])
        .is_err()
    );
    assert!(
        parse(&[
            "export",
            "--data-dir",
            "d",
            "--participant",
            "P1",
            "--what",
            "scores"
        ])
        .is_ok()
    );
    assert!(parse(&["erase", "--data-dir", "d"]).is_err());
}

#[tokio::test]
async fn a_missing_database_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().to_str().unwrap();
    let cmd = parse(&[
        "export",
        "--data-dir",
        data,
        "--session",
        "S1",
        "--what",
        "trials",
    ])
    .unwrap();
    let e = run(cmd).await.unwrap_err();
    assert!(e.to_string().contains("no records database"), "{e}");
    assert!(
        !dir.path().join(DB_FILE).exists(),
        "a mistyped directory gets no new database"
    );
}
