//! Every read of participant data is audited before it is answered: who (actor), with what
//! role, what (action, entity, id) and when; never a code or a detail of the participant.

use tokio_stream::StreamExt as _;

use super::calibrations::calibration;
use super::*;

/// The audit rows after `after_id`, oldest first, as (actor, role, action, entity, id).
async fn audit_since(
    svc: &RecordsService,
    after_id: i64,
) -> Vec<(String, String, String, String, String)> {
    sqlx::query_as(
        "SELECT actor, role, action, entity, entity_id FROM audit_log WHERE id > $1 ORDER BY id",
    )
    .bind(after_id)
    .fetch_all(svc.store().pool())
    .await
    .unwrap()
}

async fn last_audit_id(svc: &RecordsService) -> i64 {
    sqlx::query_scalar("SELECT coalesce(max(id), 0) FROM audit_log")
        .fetch_one(svc.store().pool())
        .await
        .unwrap()
}

#[tokio::test]
async fn every_read_is_audited_with_who_what_and_when() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    svc.store_score(researcher().request(score("C1", "T1")))
        .await
        .unwrap();
    svc.record_calibration(clinician().request(calibration("K1", "P1", "S1")))
        .await
        .unwrap();
    let start = last_audit_id(svc).await;

    let r = researcher();
    let c = clinician();
    svc.get_participant(r.request(pb::GetParticipantRequest {
        participant_id: "P1".into(),
    }))
    .await
    .unwrap();
    svc.list_assessments(c.request(pb::ListAssessmentsRequest {
        participant_id: "P1".into(),
    }))
    .await
    .unwrap();
    svc.get_session(r.request(pb::GetSessionRequest {
        session_id: "S1".into(),
    }))
    .await
    .unwrap();
    svc.list_sessions(r.request(pb::ListSessionsRequest {
        participant_id: "P1".into(),
    }))
    .await
    .unwrap();
    svc.list_sessions(c.request(pb::ListSessionsRequest::default()))
        .await
        .unwrap();
    svc.get_trial(r.request(pb::GetTrialRequest {
        trial_id: "T1".into(),
    }))
    .await
    .unwrap();
    svc.list_trials(r.request(pb::ListTrialsRequest {
        session_id: "S1".into(),
    }))
    .await
    .unwrap();
    svc.list_scores(r.request(pb::ListScoresRequest {
        trial_id: "T1".into(),
        session_id: String::new(),
    }))
    .await
    .unwrap();
    svc.list_scores(c.request(pb::ListScoresRequest {
        trial_id: String::new(),
        session_id: "S1".into(),
    }))
    .await
    .unwrap();
    svc.list_calibrations(r.request(pb::ListCalibrationsRequest {
        participant_id: "P1".into(),
        session_id: String::new(),
    }))
    .await
    .unwrap();
    let mut csv = svc
        .export_csv(r.request(pb::ExportCsvRequest {
            session_id: String::new(),
            participant_id: "P1".into(),
            what: "trials".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    while let Some(chunk) = csv.next().await {
        chunk.unwrap();
    }
    // A read of something that does not exist is audited too: the attempt is what matters.
    let e = svc
        .get_trial(c.request(pb::GetTrialRequest {
            trial_id: "T404".into(),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);

    let row = |who: &Caller, action: &str, entity: &str, id: &str| {
        (
            who.actor.clone(),
            who.role.as_str().to_string(),
            action.to_string(),
            entity.to_string(),
            id.to_string(),
        )
    };
    assert_eq!(
        audit_since(svc, start).await,
        [
            row(&r, "read_participant", "participant", "P1"),
            row(&c, "list_assessments", "participant", "P1"),
            row(&r, "read_session", "session", "S1"),
            row(&r, "list_sessions", "participant", "P1"),
            row(&c, "list_sessions", "session", "*"),
            row(&r, "read_trial", "trial", "T1"),
            row(&r, "list_trials", "session", "S1"),
            row(&r, "list_scores", "trial", "T1"),
            row(&c, "list_scores", "session", "S1"),
            row(&r, "list_calibrations", "participant", "P1"),
            row(&r, "export_trials_csv", "participant", "P1"),
            row(&c, "read_trial", "trial", "T404"),
        ]
    );
    // Each with its server time, and never the participant's code or details.
    let rows: Vec<(String, String)> = sqlx::query_as(
        "SELECT at, actor || role || action || entity || entity_id || details_json FROM audit_log",
    )
    .fetch_all(svc.store().pool())
    .await
    .unwrap();
    for (at, text) in rows {
        assert_rfc3339(&at);
        for detail in ["S07", "female", "61"] {
            assert!(!text.contains(detail), "{detail} in audit row {text}");
        }
    }
}

#[tokio::test]
async fn refused_and_malformed_reads_are_not_answered_and_write_nothing() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    let before = counts(svc).await;

    // No identity: refused before anything is read or logged.
    let e = svc
        .get_participant(Request::new(pb::GetParticipantRequest {
            participant_id: "P1".into(),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    // A malformed id never reaches the audit log (it could carry anything, a name included).
    let e = svc
        .get_participant(clinician().request(pb::GetParticipantRequest {
            participant_id: "Jane Doe".into(),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("participant_id"), "{}", e.message());
    let e = svc
        .list_trials(clinician().request(pb::ListTrialsRequest {
            session_id: String::new(),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert_eq!(counts(svc).await, before);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_reads_are_each_audited_once() {
    let f = fixture().await;
    seed_p1_s1_t1(&f.svc).await;
    let start = last_audit_id(&f.svc).await;
    let mut tasks = tokio::task::JoinSet::new();
    for i in 0..300 {
        let svc = f.svc.clone();
        tasks.spawn(async move {
            let who = Caller {
                actor: format!("staff-{i}"),
                role: Role::Researcher,
            };
            svc.list_trials(who.request(pb::ListTrialsRequest {
                session_id: "S1".into(),
            }))
            .await
            .map(|r| r.into_inner().trials.len())
        });
    }
    while let Some(r) = tasks.join_next().await {
        assert_eq!(r.unwrap().unwrap(), 1);
    }
    let mut actors: Vec<String> = audit_since(&f.svc, start)
        .await
        .into_iter()
        .map(|(actor, _, action, _, _)| {
            assert_eq!(action, "list_trials");
            actor
        })
        .collect();
    actors.sort();
    let mut expected: Vec<String> = (0..300).map(|i| format!("staff-{i}")).collect();
    expected.sort();
    assert_eq!(actors, expected);
}

#[tokio::test]
async fn a_read_that_cannot_be_audited_is_refused() {
    let f = fixture().await;
    seed_p1_s1_t1(&f.svc).await;
    // Make every audit insert fail, as a full or read-only disk would.
    super::fail_every(f.svc.store(), "INSERT", "audit_log", "disk full").await;
    let e = f
        .svc
        .get_trial(clinician().request(pb::GetTrialRequest {
            trial_id: "T1".into(),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unavailable, "{e:?}");
    assert!(e.message().contains("audit"), "{}", e.message());
}

#[tokio::test]
async fn get_sessions_reads_many_sessions_in_one_call_and_audits_each_read() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    let start = last_audit_id(svc).await;
    let r = researcher();
    let got = svc
        .get_sessions(r.request(pb::GetSessionsRequest {
            session_ids: vec!["S1".into(), "S404".into(), "S1".into()],
        }))
        .await
        .unwrap()
        .into_inner();
    // Each session once, each unknown id once ...
    assert_eq!(got.sessions.len(), 1);
    assert_eq!(got.sessions[0].session_id, "S1");
    assert_eq!(got.sessions[0].participant_id, "P1");
    assert_eq!(got.not_found, ["S404"]);
    // ... and the same session as GetSession answers.
    let one = svc
        .get_session(r.request(pb::GetSessionRequest {
            session_id: "S1".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(got.sessions[0], one);
    // Every id given is one audited read, the repeated and the unknown ones too.
    let read = |id: &str| {
        (
            r.actor.clone(),
            "researcher".to_string(),
            "read_session".to_string(),
            "session".to_string(),
            id.to_string(),
        )
    };
    assert_eq!(
        audit_since(svc, start).await,
        [read("S1"), read("S404"), read("S1"), read("S1")]
    );
}

#[tokio::test]
async fn get_sessions_refuses_no_ids_too_many_ids_and_a_malformed_id_and_audits_nothing() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    let start = last_audit_id(svc).await;
    let too_many = vec!["S1".to_string(); crate::store::MAX_SESSIONS_PER_READ + 1];
    for (ids, says) in [
        (vec![], "session_ids = []"),
        (too_many, "session_ids = 1025 ids"),
        (vec!["S1".into(), "no spaces".into()], "session_ids"),
    ] {
        let e = svc
            .get_sessions(clinician().request(pb::GetSessionsRequest { session_ids: ids }))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
        assert!(e.message().contains(says), "{e:?}");
    }
    assert!(audit_since(svc, start).await.is_empty());
}

#[tokio::test]
async fn a_store_that_has_served_session_reads_closes_and_then_refuses_reads() {
    // The read-audit worker keeps a connection between batches; closing the store must not
    // wait for it, and a read after the close is refused (never answered unaudited).
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    let r = researcher();
    let read = || {
        svc.get_session(r.request(pb::GetSessionRequest {
            session_id: "S1".into(),
        }))
    };
    assert_eq!(read().await.unwrap().into_inner().session_id, "S1");
    let before = last_audit_id(svc).await;
    tokio::time::timeout(std::time::Duration::from_secs(10), svc.store().close())
        .await
        .expect("close waits for no connection the audit worker kept");
    let e = tokio::time::timeout(std::time::Duration::from_secs(10), read())
        .await
        .expect("a read after close is answered")
        .unwrap_err();
    assert_eq!(e.code(), Code::Unavailable, "{e:?}");
    let reopened = RecordsService::new(Store::connect(&f.url).await.expect("reopen"));
    assert_eq!(
        last_audit_id(&reopened).await,
        before,
        "no row for the refused read"
    );
}
