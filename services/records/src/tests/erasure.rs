//! Erasure of one participant: admin only, one transaction, nothing of theirs left in any
//! table, and the audit log keeping that it happened and the rows per table, never a code or
//! a detail (the service's logs are checked in `tests/logs.rs`).

use std::collections::HashMap;

use super::calibrations::calibration;
use super::*;

/// Two participants, each with an assessment, two sessions, two trials per session, two
/// scores per trial and a calibration per session.
async fn two_participants(svc: &RecordsService) {
    for (p, code) in [("P1", "S07"), ("P2", "S08")] {
        svc.create_participant(clinician().request(participant(p, code)))
            .await
            .unwrap();
        svc.record_assessment(clinician().request(assessment(&format!("A-{p}"), p, "2025-03-04")))
            .await
            .unwrap();
        for s in 0..2 {
            let sid = format!("S-{p}-{s}");
            svc.create_session(clinician().request(session(&sid, p)))
                .await
                .unwrap();
            svc.record_calibration(clinician().request(calibration(&format!("K-{sid}"), p, &sid)))
                .await
                .unwrap();
            for t in 0..2 {
                let tid = format!("T-{sid}-{t}");
                svc.store_trial(clinician().request(trial(&tid, &sid, t)))
                    .await
                    .unwrap();
                for m in ["standard", "dynamictasks"] {
                    let mut s = score(&format!("C-{tid}-{m}"), &tid);
                    s.method = m.into();
                    svc.store_score(clinician().request(s)).await.unwrap();
                }
            }
        }
    }
}

/// Rows of every data table that belong to `participant`, found by their ids (every id in the
/// fixture names its participant) and by the joins, so a row orphaned by a missed cascade
/// would be counted too.
async fn rows_of(svc: &RecordsService, participant: &str) -> HashMap<&'static str, i64> {
    let like = format!("%-{participant}%");
    let queries: [(&str, String); 7] = [
        ("participants", "SELECT count(*) FROM participants WHERE participant_id = $1 OR participant_id LIKE $2".into()),
        ("clinical_assessments", "SELECT count(*) FROM clinical_assessments WHERE participant_id = $1 OR assessment_id LIKE $2".into()),
        ("sessions", "SELECT count(*) FROM sessions WHERE participant_id = $1 OR session_id LIKE $2".into()),
        ("calibrations", "SELECT count(*) FROM calibrations WHERE participant_id = $1 OR session_id LIKE $2 OR calibration_id LIKE $2".into()),
        ("trials", "SELECT count(*) FROM trials WHERE session_id LIKE $2 OR trial_id LIKE $2".into()),
        ("trial_channels", "SELECT count(*) FROM trial_channels WHERE trial_id LIKE $2".into()),
        ("scores", "SELECT count(*) FROM scores WHERE trial_id LIKE $2 OR score_id LIKE $2".into()),
    ];
    let mut out = HashMap::new();
    for (table, sql) in queries {
        let n: i64 = sqlx::query_scalar(&sql)
            .bind(participant)
            .bind(&like)
            .fetch_one(svc.store().pool())
            .await
            .unwrap();
        out.insert(table, n);
    }
    out
}

fn erase(pid: &str) -> pb::EraseParticipantRequest {
    pb::EraseParticipantRequest {
        participant_id: pid.into(),
    }
}

#[tokio::test]
async fn erasure_leaves_nothing_of_the_participant_and_audits_what_went() {
    let f = fixture().await;
    let svc = &f.svc;
    two_participants(svc).await;
    let p2_before = rows_of(svc, "P2").await;
    let expected: HashMap<String, u64> = [
        ("participants", 1),
        ("clinical_assessments", 1),
        ("sessions", 2),
        ("calibrations", 2),
        ("trials", 4),
        // three channels per trial
        ("trial_channels", 12),
        ("scores", 8),
    ]
    .into_iter()
    .map(|(t, n)| (t.to_string(), n))
    .collect();
    let as_i64 = |m: &HashMap<String, u64>| -> HashMap<&'static str, i64> {
        TABLES
            .iter()
            .filter_map(|t| m.get(*t).map(|n| (*t, i64::try_from(*n).unwrap())))
            .collect()
    };
    assert_eq!(rows_of(svc, "P1").await, as_i64(&expected));

    let report = svc
        .erase_participant(admin().request(erase("P1")))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(report.participant_id, "P1");
    assert_eq!(report.rows_erased, expected);
    assert_rfc3339(&report.erased_at);

    // Nothing of P1 is left in any table; P2 is untouched.
    assert!(
        rows_of(svc, "P1").await.values().all(|n| *n == 0),
        "{:?}",
        rows_of(svc, "P1").await
    );
    assert_eq!(rows_of(svc, "P2").await, p2_before);
    // Every table but the audit log holds exactly P2's rows now.
    for table in TABLES.iter().filter(|t| **t != "audit_log") {
        assert_eq!(
            svc.store().count_rows(table).await,
            p2_before[table],
            "{table}"
        );
    }
    let t = svc
        .get_trial(clinician().request(pb::GetTrialRequest {
            trial_id: "T-S-P2-1-1".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(t.series.unwrap().channels.len(), 3);

    // The audit log keeps the erasure with its counts, not the data; earlier rows stay.
    let entries = svc
        .list_audit(admin().request(pb::ListAuditRequest { limit: 10_000 }))
        .await
        .unwrap()
        .into_inner()
        .entries;
    let erased: Vec<_> = entries
        .iter()
        .filter(|e| e.action == "erase_participant")
        .collect();
    assert_eq!(erased.len(), 1);
    let e = erased[0];
    assert_eq!(
        (
            e.actor.as_str(),
            e.role.as_str(),
            e.entity.as_str(),
            e.entity_id.as_str()
        ),
        ("staff-a1", "admin", "participant", "P1")
    );
    assert_eq!(e.at, report.erased_at);
    let details: HashMap<String, u64> = serde_json::from_str(&e.details_json).unwrap();
    assert_eq!(details, expected);
    assert!(
        entries
            .iter()
            .any(|e| e.action == "create_participant" && e.entity_id == "P1")
    );
    for e in &entries {
        let text = format!("{e:?}");
        assert!(!text.contains("S07") && !text.contains("female"), "{text}");
    }

    // P1 is gone for every reader, and a second erasure says when the first happened.
    let e = svc
        .get_participant(clinician().request(pb::GetParticipantRequest {
            participant_id: "P1".into(),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let e = svc
        .erase_participant(admin().request(erase("P1")))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    assert!(e.message().contains("was erased at"), "{}", e.message());
    // The code is free again (a re-enrolment is a new participant).
    svc.create_participant(clinician().request(participant("P1b", "S07")))
        .await
        .unwrap();
}

#[tokio::test]
async fn only_admins_erase_and_bad_requests_erase_nothing() {
    let f = fixture().await;
    let svc = &f.svc;
    two_participants(svc).await;
    let before = counts(svc).await;
    for caller in [clinician(), researcher()] {
        let e = svc
            .erase_participant(caller.request(erase("P1")))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::PermissionDenied);
    }
    let e = svc
        .erase_participant(Request::new(erase("P1")))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    for (id, code) in [
        ("P9", Code::NotFound),
        ("", Code::InvalidArgument),
        ("P 1", Code::InvalidArgument),
    ] {
        let e = svc
            .erase_participant(admin().request(erase(id)))
            .await
            .unwrap_err();
        assert_eq!(e.code(), code, "{id:?}");
    }
    assert_eq!(counts(svc).await, before);
}

#[tokio::test]
async fn a_failed_erasure_removes_nothing() {
    let f = fixture().await;
    let svc = &f.svc;
    two_participants(svc).await;
    let before = counts(svc).await;
    // Fail the erasure at its fifth table, after channels, scores, trials and calibrations
    // are already deleted inside the transaction.
    super::fail_every(svc.store(), "DELETE", "sessions", "no").await;
    let e = svc
        .erase_participant(admin().request(erase("P1")))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Internal);
    assert_eq!(
        counts(svc).await,
        before,
        "rolled back as a whole, audit row included"
    );
}
