//! Reading a finished session's report (issue 12): it is built once, when the session ends,
//! and later reads serve the stored file (or its copy in memory) instead of building it again
//! from records. Every read is still audited by records, each role gets its own view, and an
//! erased participant's stored reports are deleted, not served.

use dyad_gateway::report::{Reports, report_path};
use dyad_kit::auth::{Caller, Role};
use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{Group, Side};
use dyad_proto::records::v1 as rpb;
use dyad_tests::{Harness, admin, ball_in_bowl_block, clinician};
use pb::reports_server::Reports as _;
use tonic::Code;
use tonic::codec::CompressionEncoding;

/// 4 ball-in-bowl trials of one arm.
fn short() -> String {
    ball_in_bowl_block("short-block", Some("Four ball-in-bowl trials (tests)"), 1)
}

/// Concurrent report reads in the burst check (under the 64 a connection may have in flight).
const BURST: usize = 60;

fn researcher() -> Caller {
    Caller {
        actor: "test-researcher".into(),
        role: Role::Researcher,
    }
}

fn ask(session: &str, format: pb::ReportFormat, rebuild: bool) -> pb::GetSessionReportRequest {
    pb::GetSessionReportRequest {
        session_id: session.into(),
        format: format as i32,
        rebuild,
    }
}

/// Runs the short protocol for a new stroke participant and waits for the session's end.
async fn finished_session(h: &Harness, participant: &str, session: &str) {
    let mut clinic = h.clinic().await.unwrap();
    clinic
        .enrol_participant(clinician().request(pb::EnrolParticipantRequest {
            participant_id: participant.into(),
            code: format!("CODE-{participant}"),
            group: Group::Stroke as i32,
            age: 63,
            dominant_hand: Side::Right as i32,
            affected_side: Side::Left as i32,
            years_since_stroke: 2.5,
            ue_fma_total: 35,
            ..Default::default()
        }))
        .await
        .unwrap();
    let mut events = clinic
        .run_session(clinician().request(pb::RunSessionRequest {
            session_id: session.into(),
            participant_id: participant.into(),
            seed: 3,
            protocol_toml: short(),
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    let mut last = None;
    while let Some(ev) = events.message().await.unwrap() {
        if let Some(pb::session_event::Event::Summary(s)) = ev.event {
            last = Some(s);
        }
    }
    let s = last.expect("a summary at the end");
    assert_eq!((s.state.as_str(), s.stored), ("finished", 4));
}

/// A Reports service of its own over the platform's records, assessment and report files:
/// what a restarted gateway starts with (nothing in memory).
fn fresh_reports(h: &Harness) -> Reports {
    Reports::connect(
        h.platform.addr("records"),
        h.platform.addr("assessment"),
        Some(h.dir.path().to_path_buf()),
    )
}

/// The `grpc-encoding` a reply was sent with.
fn reply_encoding(md: &tonic::metadata::MetadataMap) -> Option<&str> {
    md.get("grpc-encoding").and_then(|v| v.to_str().ok())
}

async fn read_audit(h: &Harness) -> Vec<rpb::AuditEntry> {
    h.records()
        .await
        .unwrap()
        .list_audit(admin().request(rpb::ListAuditRequest { limit: 10_000 }))
        .await
        .unwrap()
        .into_inner()
        .entries
}

#[tokio::test]
async fn a_finished_sessions_report_is_served_as_stored_audited_by_view_and_gone_after_erasure() {
    let h = Harness::start().await.unwrap();
    finished_session(&h, "RR01", "S-RR01").await;
    let html_path = report_path(h.dir.path(), "S-RR01");
    let json_path = html_path.with_extension("json");
    let stored_json = std::fs::read_to_string(&json_path).unwrap();

    // Through the platform's gateway: the reply is the stored report, byte for byte.
    let mut client = pb::reports_client::ReportsClient::new(h.channel("gateway").await.unwrap())
        .max_decoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES);
    let r = client
        .get_session_report(clinician().request(ask("S-RR01", pb::ReportFormat::Json, false)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.json, stored_json);
    assert!(r.html.is_empty(), "only the JSON was asked for");
    assert_eq!((r.trials, r.included), (4, 4));

    // A caller that accepts gzip, as grpcio and gRPC C-core clients do, gets each reply
    // gzip-compressed, and it decodes to the same message; a refused read is still a status.
    let mut zipped = client.clone().accept_compressed(CompressionEncoding::Gzip);
    for format in [
        pb::ReportFormat::Unspecified,
        pb::ReportFormat::Json,
        pb::ReportFormat::Html,
    ] {
        let plain = client
            .get_session_report(clinician().request(ask("S-RR01", format, false)))
            .await
            .unwrap();
        assert_eq!(plain.metadata().get("grpc-encoding"), None, "{format:?}");
        // Twice: the compressed copy made at the first read is the one served again.
        for _ in 0..2 {
            let z = zipped
                .get_session_report(clinician().request(ask("S-RR01", format, false)))
                .await
                .unwrap();
            assert_eq!(reply_encoding(z.metadata()), Some("gzip"), "{format:?}");
            assert_eq!(&z.into_inner(), plain.get_ref(), "{format:?}");
        }
    }
    let mut clinic = h.clinic().await.unwrap();
    let ask_summary = || {
        clinician().request(pb::GetSessionSummaryRequest {
            session_id: "S-RR01".into(),
            include_plan: false,
        })
    };
    let plain = clinic.get_session_summary(ask_summary()).await.unwrap();
    let z = clinic
        .clone()
        .accept_compressed(CompressionEncoding::Gzip)
        .get_session_summary(ask_summary())
        .await
        .unwrap();
    assert_eq!(reply_encoding(z.metadata()), Some("gzip"));
    assert_eq!(z.get_ref(), plain.get_ref());
    assert_eq!(z.get_ref().stored, 4);
    let e = zipped
        .get_session_report(clinician().request(ask("S-NONE", pb::ReportFormat::Json, false)))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");

    // A gateway with nothing in memory serves the file: a mark put into the stored page
    // comes back, so the report was not built again.
    let marked = format!(
        "<!-- stored -->{}",
        std::fs::read_to_string(&html_path).unwrap()
    );
    std::fs::write(&html_path, &marked).unwrap();
    let fresh = fresh_reports(&h);
    let r = fresh
        .get_session_report(clinician().request(ask("S-RR01", pb::ReportFormat::Html, false)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.html, marked);
    assert_eq!((r.trials, r.included), (4, 4));
    // Asked to rebuild, it builds from records again and replaces the stored files.
    let r = fresh
        .get_session_report(clinician().request(ask("S-RR01", pb::ReportFormat::Unspecified, true)))
        .await
        .unwrap()
        .into_inner();
    assert!(!r.html.contains("<!-- stored -->") && r.html.contains("<svg"));
    assert_eq!(std::fs::read_to_string(&html_path).unwrap(), r.html);
    assert_eq!(std::fs::read_to_string(&json_path).unwrap(), r.json);

    // Each role gets its own view: the researcher's has no study code; the clinician's, read
    // after it from the same gateway, still has it.
    let seen_by = |r: &pb::Report| -> String {
        let v: serde_json::Value = serde_json::from_str(&r.json).unwrap();
        v["participant"]["code"].as_str().unwrap().to_string()
    };
    for _ in 0..2 {
        let r = client
            .get_session_report(researcher().request(ask("S-RR01", pb::ReportFormat::Json, false)))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(seen_by(&r), "", "researcher's view");
        let r = client
            .get_session_report(clinician().request(ask("S-RR01", pb::ReportFormat::Json, false)))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(seen_by(&r), "CODE-RR01", "clinician's view");
    }

    // Every read was audited by records, the served ones too: by whom, of which session.
    let audit = read_audit(&h).await;
    let reads_by = |actor: &str| {
        audit
            .iter()
            .filter(|e| e.actor == actor && e.action == "read_session" && e.entity_id == "S-RR01")
            .count()
    };
    assert!(reads_by("test-researcher") >= 2, "{audit:#?}");
    assert!(reads_by("test-clinician") >= 5, "{audit:#?}");

    // Many reads at once share records calls (GetSessions), and each is still audited once.
    let burst = Caller {
        actor: "burst-reader".into(),
        role: Role::Clinician,
    };
    let reads: Vec<_> = (0..BURST)
        .map(|_| {
            let mut c = client.clone();
            let req = burst.request(ask("S-RR01", pb::ReportFormat::Json, false));
            tokio::spawn(async move { c.get_session_report(req).await })
        })
        .collect();
    for read in reads {
        let r = read.await.unwrap().unwrap().into_inner();
        assert_eq!((r.trials, r.included), (4, 4));
        assert_eq!(seen_by(&r), "CODE-RR01");
    }
    let audit = read_audit(&h).await;
    let burst_reads = audit
        .iter()
        .filter(|e| e.actor == "burst-reader" && e.action == "read_session")
        .count();
    assert_eq!(burst_reads, BURST, "one audit row per read");

    // The clinic API's reads served from the gateway's memory are audited by records too.
    let summary_reader = Caller {
        actor: "summary-reader".into(),
        role: Role::Researcher,
    };
    let mut clinic = h.clinic().await.unwrap();
    for _ in 0..3 {
        let s = clinic
            .get_session_summary(summary_reader.request(pb::GetSessionSummaryRequest {
                session_id: "S-RR01".into(),
                include_plan: false,
            }))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(s.stored, 4);
    }
    let mut watch = clinic
        .watch_session(summary_reader.request(pb::WatchSessionRequest {
            session_id: "S-RR01".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    while watch.message().await.unwrap().is_some() {}
    let audit = read_audit(&h).await;
    let summary_reads = audit
        .iter()
        .filter(|e| {
            e.actor == "summary-reader" && e.action == "read_session" && e.entity_id == "S-RR01"
        })
        .count();
    assert_eq!(
        summary_reads, 4,
        "three summaries and a watch, one row each"
    );

    // Bad input and unknown ids.
    let e = client
        .get_session_report(clinician().request(pb::GetSessionReportRequest {
            session_id: "S-RR01".into(),
            format: 9,
            rebuild: false,
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert!(e.message().contains("format"), "{}", e.message());
    let e = client
        .get_session_report(clinician().request(ask("S-NONE", pb::ReportFormat::Json, false)))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");

    // Erased: the report is not served from memory or from the file, and the files go.
    h.records()
        .await
        .unwrap()
        .erase_participant(admin().request(rpb::EraseParticipantRequest {
            participant_id: "RR01".into(),
        }))
        .await
        .unwrap();
    let e = client
        .get_session_report(clinician().request(ask("S-RR01", pb::ReportFormat::Json, false)))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    assert!(
        !html_path.exists() && !json_path.exists(),
        "stored report deleted"
    );
}

async fn erase(
    h: &Harness,
    who: Caller,
    participant: &str,
) -> Result<pb::EraseParticipantResponse, tonic::Status> {
    h.clinic()
        .await
        .unwrap()
        .erase_participant(who.request(pb::EraseParticipantRequest {
            participant_id: participant.into(),
        }))
        .await
        .map(tonic::Response::into_inner)
}

#[tokio::test]
async fn erasing_through_the_gateway_leaves_nothing_of_the_participant_in_records_or_the_gateway() {
    let h = Harness::start().await.unwrap();
    finished_session(&h, "ER01", "S-ER01").await;
    let html_path = report_path(h.dir.path(), "S-ER01");
    assert!(html_path.exists());

    // Only an admin may erase; an unknown participant is named.
    let e = erase(&h, clinician(), "ER01").await.unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied, "{e:?}");
    let e = erase(&h, admin(), "NOBODY").await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");

    // A session under way is not erased from under its runner.
    let mut clinic = h.clinic().await.unwrap();
    clinic
        .enrol_participant(clinician().request(pb::EnrolParticipantRequest {
            participant_id: "ER02".into(),
            code: "CODE-ER02".into(),
            group: Group::AbleBodied as i32,
            dominant_hand: Side::Right as i32,
            ..Default::default()
        }))
        .await
        .unwrap();
    clinic
        .start_session(clinician().request(pb::RunSessionRequest {
            session_id: "S-ER02".into(),
            participant_id: "ER02".into(),
            seed: 5,
            protocol: "able-bodied-validation".into(),
            ..Default::default()
        }))
        .await
        .unwrap();
    let e = erase(&h, admin(), "ER02").await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("S-ER02"), "{}", e.message());
    clinic
        .abort_session(clinician().request(pb::SessionControlRequest {
            session_id: "S-ER02".into(),
            reason: "test".into(),
        }))
        .await
        .unwrap();

    // The finished one: erased in records and in the gateway, with what was removed.
    let done = erase(&h, admin(), "ER01").await.unwrap();
    let rows = &done.records.as_ref().expect("records' report").rows_erased;
    assert_eq!(rows.get("trials"), Some(&4), "{rows:?}");
    assert_eq!(
        (done.gateway_sessions, done.gateway_steps, done.report_files),
        (1, 4, 2)
    );
    assert!(!html_path.exists() && !html_path.with_extension("json").exists());
    let e = clinic
        .get_session_summary(clinician().request(pb::GetSessionSummaryRequest {
            session_id: "S-ER01".into(),
            include_plan: true,
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    let mut records = h.records().await.unwrap();
    let e = records
        .list_trials(clinician().request(rpb::ListTrialsRequest {
            session_id: "S-ER01".into(),
        }))
        .await;
    assert!(
        e.as_ref().map_or(true, |r| r.get_ref().trials.is_empty()),
        "{e:?}"
    );
    // The erasure is in the audit log, with who did it.
    assert!(
        read_audit(&h)
            .await
            .iter()
            .any(|e| e.action == "erase_participant"
                && e.entity_id == "ER01"
                && e.actor == "test-admin")
    );

    // Once the aborted session has stopped, its participant can be erased too.
    let t0 = std::time::Instant::now();
    let erased = loop {
        match erase(&h, admin(), "ER02").await {
            Ok(r) => break r,
            Err(e) if e.code() == Code::FailedPrecondition && t0.elapsed().as_secs() < 120 => {
                tokio::time::sleep(std::time::Duration::from_millis(100)).await
            }
            Err(e) => panic!("{e:?}"),
        }
    };
    assert_eq!(erased.gateway_sessions, 1);
}
