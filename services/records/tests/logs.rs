//! The service's log lines carry ids, never a participant's code or details. Its own test
//! binary, because it installs the process-wide subscriber (a thread-local one misses
//! callsites that other tests running in parallel registered first).

use std::sync::{Arc, Mutex};

use dyad_kit::auth::{Caller, Role};
use dyad_proto::common::v1 as common;
use dyad_proto::records::v1 as pb;
use dyad_records::{RecordsService, Store};
use pb::records_server::Records as _;

/// A writer the log lines go to.
#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl std::io::Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[tokio::test]
async fn logs_carry_ids_never_codes_or_details() {
    let captured = Captured::default();
    let writer = captured.clone();
    tracing::subscriber::set_global_default(
        tracing_subscriber::fmt()
            .with_max_level(tracing::Level::TRACE)
            .with_ansi(false)
            .with_writer(move || writer.clone())
            .finish(),
    )
    .unwrap();

    let dir = tempfile::tempdir().unwrap();
    let svc = RecordsService::new(Store::open(&dir.path().join("records.db")).await.unwrap());
    let clinician = Caller {
        actor: "staff-c1".into(),
        role: Role::Clinician,
    };
    let admin = Caller {
        actor: "staff-a1".into(),
        role: Role::Admin,
    };
    svc.create_participant(clinician.request(pb::Participant {
        participant_id: "P1".into(),
        code: "S07".into(),
        age: 61,
        sex: "female".into(),
        years_since_stroke: 4.5,
        group: common::Group::Stroke as i32,
        ..Default::default()
    }))
    .await
    .unwrap();
    svc.create_session(clinician.request(pb::Session {
        session_id: "S1".into(),
        participant_id: "P1".into(),
        protocol: "stroke".into(),
        ..Default::default()
    }))
    .await
    .unwrap();
    svc.get_participant(clinician.request(pb::GetParticipantRequest {
        participant_id: "P1".into(),
    }))
    .await
    .unwrap();
    // A refused enrolment: its error names the field, and the log must still not carry the code.
    let refused = svc
        .create_participant(clinician.request(pb::Participant {
            participant_id: "P2".into(),
            code: "S07".into(),
            group: common::Group::Stroke as i32,
            ..Default::default()
        }))
        .await;
    assert!(refused.is_err());
    svc.erase_participant(admin.request(pb::EraseParticipantRequest {
        participant_id: "P1".into(),
    }))
    .await
    .unwrap();

    let logs = String::from_utf8(captured.0.lock().unwrap().clone()).unwrap();
    for line in [
        "participant enrolled",
        "session opened",
        "participant erased",
    ] {
        assert!(logs.contains(line), "{line:?} not logged:\n{logs}");
    }
    // Values are bound, never spliced into SQL, so sqlx's statement lines cannot carry
    // them either; the schema's own text (CHECK (sex IN ('', 'female', ...))) is left out.
    assert!(!logs.contains("S07"), "the code was logged:\n{logs}");
    let ours: Vec<&str> = logs
        .lines()
        .filter(|l| !l.contains("sqlx::query"))
        .collect();
    // Digits could match a timestamp, so the details are looked for by their field names.
    for detail in ["female", "age=", "sex=", "years_since_stroke", "code="] {
        for line in &ours {
            assert!(!line.contains(detail), "{detail} logged: {line}");
        }
    }
}
