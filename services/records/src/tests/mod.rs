//! Service tests through the gRPC trait methods, on a real SQLite file in a temporary
//! directory (no network except `serves_over_grpc`, which uses 127.0.0.1:0); or, when
//! `DYAD_TEST_PG_URL` is set (`scripts/pg-test.sh cargo test -p dyad-records`), the same tests
//! on a fresh PostgreSQL database each.

use std::path::PathBuf;

use dyad_kit::auth::{Caller, Role};
use dyad_proto::common::v1 as common;
use dyad_proto::records::v1 as pb;
use pb::records_server::Records as _;
use tonic::{Code, Request};

use crate::{RecordsService, Store};

use crate::store::TABLES;

mod calibrations;
mod erasure;
mod export;
#[path = "../../tests/support/pg.rs"]
pub(crate) mod pg;
mod postgres;
mod reads;

struct Fixture {
    // Kept alive for the test's duration: dropping it deletes the database.
    _dir: tempfile::TempDir,
    /// A SQLite file in the temporary directory (the served one of `serves_over_grpc`).
    path: PathBuf,
    /// What [`Store::connect`] opens again: `path`, or the test's PostgreSQL database.
    url: String,
    svc: RecordsService,
}

/// Whether this run's fixtures are on PostgreSQL (`DYAD_TEST_PG_URL` set).
fn on_postgres() -> bool {
    pg::suite_on_postgres()
}

async fn fixture() -> Fixture {
    let dir = tempfile::tempdir().expect("temp dir");
    // A parent that does not exist yet: open must create it.
    let path = dir.path().join("nested").join("records.db");
    let url = if on_postgres() {
        pg::fresh_database("fixture")
            .await
            .expect("DYAD_TEST_PG_URL is set")
    } else {
        path.to_str().expect("UTF-8 temp dir").to_string()
    };
    let store = Store::connect(&url).await.expect("open store");
    Fixture {
        _dir: dir,
        path,
        url,
        svc: RecordsService::new(store),
    }
}

/// Makes every `event` (DELETE, INSERT) on `table` fail with `message`, as a broken disk or
/// a full one would: a trigger, in each engine's own dialect.
async fn fail_every(store: &Store, event: &str, table: &str, message: &str) {
    let statements = match store.backend() {
        crate::store::Backend::Sqlite => vec![format!(
            "CREATE TRIGGER fail_{table} BEFORE {event} ON {table} \
             BEGIN SELECT RAISE(ABORT, '{message}'); END"
        )],
        crate::store::Backend::Postgres => vec![
            format!(
                "CREATE FUNCTION fail_{table}() RETURNS trigger LANGUAGE plpgsql \
                 AS $$ BEGIN RAISE EXCEPTION '{message}'; END $$"
            ),
            format!(
                "CREATE TRIGGER fail_{table} BEFORE {event} ON {table} \
                 FOR EACH ROW EXECUTE FUNCTION fail_{table}()"
            ),
        ],
    };
    for sql in statements {
        sqlx::query(&sql)
            .execute(store.pool())
            .await
            .expect("create trigger");
    }
}

fn clinician() -> Caller {
    Caller {
        actor: "staff-c1".into(),
        role: Role::Clinician,
    }
}
fn researcher() -> Caller {
    Caller {
        actor: "staff-r1".into(),
        role: Role::Researcher,
    }
}
fn admin() -> Caller {
    Caller {
        actor: "staff-a1".into(),
        role: Role::Admin,
    }
}

pub(crate) fn participant(id: &str, code: &str) -> pb::Participant {
    pb::Participant {
        participant_id: id.into(),
        code: code.into(),
        age: 61,
        sex: "female".into(),
        dominant_hand: common::Side::Right as i32,
        affected_side: common::Side::Left as i32,
        years_since_stroke: 4.5,
        group: common::Group::Stroke as i32,
        created_at: String::new(),
    }
}

pub(crate) fn assessment(id: &str, pid: &str, on: &str) -> pb::ClinicalAssessment {
    pb::ClinicalAssessment {
        assessment_id: id.into(),
        participant_id: pid.into(),
        assessed_on: on.into(),
        ue_fma_total: 38,
        ue_fma_arm: 24,
        knee_to_nose_left_s: 7.25,
        knee_to_nose_right_s: 0.0,
    }
}

pub(crate) fn session(id: &str, pid: &str) -> pb::Session {
    pb::Session {
        session_id: id.into(),
        participant_id: pid.into(),
        protocol: "stroke".into(),
        status: String::new(),
        created_at: String::new(),
    }
}

/// 30 s at 20 Hz, three channels, with values whose bits are easy to lose (-0, subnormals,
/// values with no short decimal form).
fn series(n: usize) -> common::TimeSeries {
    let fx = (0..n)
        .map(|i| (i as f64 * 0.1).sin() * 3.7 + 1.0 / 3.0)
        .collect();
    let mut fy: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).cos() * 1e-7).collect();
    if let Some(v) = fy.first_mut() {
        *v = -0.0;
    }
    if let Some(v) = fy.get_mut(1) {
        *v = 5e-324;
    }
    let lifted = (0..n).map(|i| f64::from(u8::from(i % 7 != 0))).collect();
    common::TimeSeries {
        sample_rate_hz: 20.0,
        start_time_s: 0.05,
        channels: vec![
            common::Channel {
                name: "fx".into(),
                unit: "N".into(),
                values: fx,
            },
            common::Channel {
                name: "fy".into(),
                unit: "N".into(),
                values: fy,
            },
            common::Channel {
                name: "lifted".into(),
                unit: "1".into(),
                values: lifted,
            },
        ],
    }
}

pub(crate) fn trial(id: &str, sid: &str, ordinal: u32) -> pb::Trial {
    pb::Trial {
        trial_id: id.into(),
        session_id: sid.into(),
        ordinal,
        conditions: Some(common::TrialConditions {
            task: common::Task::BallInBowl as i32,
            resonance_hz: 1.5,
            haptics: true,
            ball: common::BallMotion::Moving as i32,
            side: common::Side::Left as i32,
            arm_role: common::ArmRole::Paretic as i32,
            loading_fraction: 0.35,
            duration_s: 30.0,
        }),
        status: "completed".into(),
        excluded: false,
        exclusion_reason: String::new(),
        series: Some(series(600)),
        config_json: r#"{"h": 0.111, "rate_hz": 20}"#.into(),
        // Above i64::MAX: must survive storage exactly.
        seed: u64::MAX - 6,
        created_at: String::new(),
        task_score: 17,
    }
}

pub(crate) fn score(id: &str, tid: &str) -> pb::Score {
    pb::Score {
        score_id: id.into(),
        trial_id: tid.into(),
        method: "standard".into(),
        parameters_json: r#"{"w_f": 0.6, "f0": 1.5}"#.into(),
        code_version: "0.1.0".into(),
        energy_at_resonance: 0.4321,
        valid_seconds: 22.5,
        excluded: false,
        exclusion_reason: String::new(),
        metrics_json: r#"{"median_frequency_hz": 1.7}"#.into(),
        created_at: String::new(),
    }
}

async fn counts(svc: &RecordsService) -> Vec<(&'static str, i64)> {
    let mut out = Vec::new();
    for t in TABLES {
        out.push((t, svc.store().count_rows(t).await));
    }
    out
}

fn bits(values: &[f64]) -> Vec<u64> {
    values.iter().map(|v| v.to_bits()).collect()
}

fn assert_rfc3339(ts: &str) {
    let b = ts.as_bytes();
    assert_eq!(b.len(), 24, "{ts}");
    assert!(
        ts.ends_with('Z') && b[10] == b'T' && b[4] == b'-' && b[19] == b'.',
        "{ts}"
    );
}

/// Enrols P1, records an assessment, opens S1 and stores T1 (ordinal 0).
async fn seed_p1_s1_t1(svc: &RecordsService) {
    svc.create_participant(clinician().request(participant("P1", "S07")))
        .await
        .expect("enrol");
    svc.record_assessment(clinician().request(assessment("A1", "P1", "2025-03-04")))
        .await
        .expect("assess");
    svc.create_session(researcher().request(session("S1", "P1")))
        .await
        .expect("session");
    svc.store_trial(researcher().request(trial("T1", "S1", 0)))
        .await
        .expect("trial");
}

#[tokio::test]
async fn records_round_trip() {
    let f = fixture().await;
    let svc = &f.svc;

    let p = svc
        .create_participant(clinician().request(participant("P1", "S07")))
        .await
        .unwrap();
    let p = p.into_inner();
    assert_rfc3339(&p.created_at);
    assert_eq!(
        p,
        pb::Participant {
            created_at: p.created_at.clone(),
            ..participant("P1", "S07")
        }
    );
    let got = svc
        .get_participant(researcher().request(pb::GetParticipantRequest {
            participant_id: "P1".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    // Researchers get the pseudonymous view (crate::view): no code, the age's 5-year band,
    // whole years since stroke.
    assert_eq!(
        got,
        pb::Participant {
            code: String::new(),
            age: 60,
            years_since_stroke: 4.0,
            ..p.clone()
        }
    );
    let got = svc
        .get_participant(clinician().request(pb::GetParticipantRequest {
            participant_id: "P1".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(got, p);

    // Recorded out of date order; listed oldest first.
    for (id, on) in [("A2", "2025-06-01"), ("A1", "2025-03-04")] {
        let a = svc
            .record_assessment(clinician().request(assessment(id, "P1", on)))
            .await
            .unwrap();
        assert_eq!(a.into_inner(), assessment(id, "P1", on));
    }
    let listed = svc
        .list_assessments(researcher().request(pb::ListAssessmentsRequest {
            participant_id: "P1".into(),
        }))
        .await
        .unwrap()
        .into_inner()
        .assessments;
    assert_eq!(
        listed,
        vec![
            assessment("A1", "P1", "2025-03-04"),
            assessment("A2", "P1", "2025-06-01")
        ]
    );

    let s = svc
        .create_session(researcher().request(session("S1", "P1")))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(s.status, "open");
    assert_rfc3339(&s.created_at);
    let got = svc
        .get_session(clinician().request(pb::GetSessionRequest {
            session_id: "S1".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(got, s);

    // Stored out of ordinal order; listed in ordinal order.
    let sent = trial("T1", "S1", 1);
    let r = svc
        .store_trial(researcher().request(sent.clone()))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        r,
        pb::TrialRef {
            trial_id: "T1".into(),
            samples: 600,
            created: true
        }
    );
    let mut other = trial("T0", "S1", 0);
    if let Some(c) = other.conditions.as_mut() {
        c.task = common::Task::NailAndHammer as i32;
        c.resonance_hz = 0.0;
    }
    svc.store_trial(researcher().request(other)).await.unwrap();

    let got = svc
        .get_trial(researcher().request(pb::GetTrialRequest {
            trial_id: "T1".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_rfc3339(&got.created_at);
    let got_series = got.series.clone().expect("series returned");
    let sent_series = sent.series.clone().expect("series sent");
    assert_eq!(got_series.channels.len(), 3);
    for (g, s) in got_series.channels.iter().zip(&sent_series.channels) {
        assert_eq!(
            (&g.name, &g.unit),
            (&s.name, &s.unit),
            "channels in stored order"
        );
        assert_eq!(
            bits(&g.values),
            bits(&s.values),
            "channel {} bit-identical",
            g.name
        );
    }
    assert_eq!(
        got,
        pb::Trial {
            created_at: got.created_at.clone(),
            ..sent.clone()
        }
    );

    let listed = svc
        .list_trials(clinician().request(pb::ListTrialsRequest {
            session_id: "S1".into(),
        }))
        .await
        .unwrap()
        .into_inner()
        .trials;
    assert_eq!(
        listed
            .iter()
            .map(|t| t.trial_id.as_str())
            .collect::<Vec<_>>(),
        ["T0", "T1"]
    );
    assert!(
        listed.iter().all(|t| t.series.is_none()),
        "listing leaves series out"
    );
    assert_eq!(
        listed[1],
        pb::Trial {
            series: None,
            ..got.clone()
        }
    );

    let sc = svc
        .store_score(researcher().request(score("C1", "T1")))
        .await
        .unwrap()
        .into_inner();
    assert_rfc3339(&sc.created_at);
    assert_eq!(
        sc,
        pb::Score {
            created_at: sc.created_at.clone(),
            ..score("C1", "T1")
        }
    );
    svc.store_score(researcher().request(score("C0", "T0")))
        .await
        .unwrap();
    let by_trial = svc
        .list_scores(researcher().request(pb::ListScoresRequest {
            trial_id: "T1".into(),
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner()
        .scores;
    assert_eq!(by_trial, vec![sc.clone()]);
    let by_session = svc
        .list_scores(researcher().request(pb::ListScoresRequest {
            session_id: "S1".into(),
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner()
        .scores;
    assert_eq!(
        by_session
            .iter()
            .map(|s| s.score_id.as_str())
            .collect::<Vec<_>>(),
        ["C0", "C1"]
    );

    let sessions = svc
        .list_sessions(clinician().request(pb::ListSessionsRequest {
            participant_id: "P1".into(),
        }))
        .await
        .unwrap()
        .into_inner()
        .sessions;
    assert_eq!(sessions, vec![s.clone()]);
    let all = svc
        .list_sessions(clinician().request(pb::ListSessionsRequest::default()))
        .await
        .unwrap()
        .into_inner()
        .sessions;
    assert_eq!(all, vec![s]);

    // One row per channel, stored as exactly n * 8 bytes.
    assert_eq!(svc.store().count_rows("trial_channels").await, 6);
}

#[tokio::test]
async fn idempotent_repeats_return_the_stored_record_and_write_nothing() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    let first_p = svc
        .get_participant(admin().request(pb::GetParticipantRequest {
            participant_id: "P1".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    let sc = svc
        .store_score(researcher().request(score("C1", "T1")))
        .await
        .unwrap()
        .into_inner();
    let before = counts(svc).await;

    // A different caller repeating the same content is still a repeat.
    let p = svc
        .create_participant(admin().request(participant("P1", "S07")))
        .await
        .unwrap();
    assert_eq!(
        p.into_inner(),
        first_p,
        "the stored record, with its original created_at"
    );
    let a = svc
        .record_assessment(clinician().request(assessment("A1", "P1", "2025-03-04")))
        .await;
    assert_eq!(
        a.unwrap().into_inner(),
        assessment("A1", "P1", "2025-03-04")
    );
    // Output-only fields the client fills in do not make a request different.
    let s = pb::Session {
        status: "open".into(),
        created_at: "whatever".into(),
        ..session("S1", "P1")
    };
    let s = svc
        .create_session(clinician().request(s))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(s.session_id, "S1");
    let r = svc
        .store_trial(researcher().request(trial("T1", "S1", 0)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        r,
        pb::TrialRef {
            trial_id: "T1".into(),
            samples: 600,
            created: false
        }
    );
    let again = svc
        .store_score(researcher().request(score("C1", "T1")))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(again, sc);

    assert_eq!(
        counts(svc).await,
        before,
        "no row and no audit entry for a repeat"
    );
}

#[tokio::test]
async fn same_id_with_other_content_is_already_exists() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    svc.store_score(researcher().request(score("C1", "T1")))
        .await
        .unwrap();
    let before = counts(svc).await;

    let expect = |r: std::result::Result<(), tonic::Status>, needle: &str| {
        let e = r.expect_err("must conflict");
        assert_eq!(e.code(), Code::AlreadyExists, "{e:?}");
        assert!(
            e.message().contains(needle),
            "{:?} should name {needle}",
            e.message()
        );
    };
    let older = pb::Participant {
        age: 62,
        ..participant("P1", "S07")
    };
    expect(
        svc.create_participant(clinician().request(older))
            .await
            .map(drop),
        "\"P1\"",
    );
    // Another id with a code already enrolled.
    expect(
        svc.create_participant(clinician().request(participant("P2", "S07")))
            .await
            .map(drop),
        "\"S07\"",
    );
    let a = pb::ClinicalAssessment {
        ue_fma_total: 40,
        ..assessment("A1", "P1", "2025-03-04")
    };
    expect(
        svc.record_assessment(clinician().request(a))
            .await
            .map(drop),
        "\"A1\"",
    );
    let s = pb::Session {
        protocol: "validation".into(),
        ..session("S1", "P1")
    };
    expect(
        svc.create_session(clinician().request(s)).await.map(drop),
        "\"S1\"",
    );
    let mut t = trial("T1", "S1", 0);
    if let Some(ch) = t.series.as_mut().and_then(|s| s.channels.get_mut(0)) {
        ch.values[599] += 1e-12;
    }
    expect(
        svc.store_trial(researcher().request(t)).await.map(drop),
        "\"T1\"",
    );
    // Another trial id at an ordinal already used in the session.
    expect(
        svc.store_trial(researcher().request(trial("T2", "S1", 0)))
            .await
            .map(drop),
        "\"T1\"",
    );
    let sc = pb::Score {
        method: "dynamictasks".into(),
        ..score("C1", "T1")
    };
    expect(
        svc.store_score(researcher().request(sc)).await.map(drop),
        "\"C1\"",
    );

    assert_eq!(counts(svc).await, before, "a conflict writes nothing");
}

#[tokio::test]
async fn unknown_parents_are_not_found_and_write_nothing() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    let before = counts(svc).await;

    let expect = |r: std::result::Result<(), tonic::Status>, message: &str| {
        let e = r.expect_err("must be not found");
        assert_eq!(e.code(), Code::NotFound, "{e:?}");
        assert_eq!(e.message(), message);
    };
    expect(
        svc.record_assessment(clinician().request(assessment("A9", "P9", "2025-01-01")))
            .await
            .map(drop),
        "participant \"P9\" not found",
    );
    expect(
        svc.create_session(clinician().request(session("S9", "P9")))
            .await
            .map(drop),
        "participant \"P9\" not found",
    );
    expect(
        svc.store_trial(clinician().request(trial("T9", "S9", 0)))
            .await
            .map(drop),
        "session \"S9\" not found",
    );
    expect(
        svc.store_score(clinician().request(score("C9", "T9")))
            .await
            .map(drop),
        "trial \"T9\" not found",
    );
    assert_eq!(counts(svc).await, before);

    // Reads of unknown ids, too.
    let c = researcher();
    expect(
        svc.get_participant(c.request(pb::GetParticipantRequest {
            participant_id: "P9".into(),
        }))
        .await
        .map(drop),
        "participant \"P9\" not found",
    );
    expect(
        svc.get_session(c.request(pb::GetSessionRequest {
            session_id: "S9".into(),
        }))
        .await
        .map(drop),
        "session \"S9\" not found",
    );
    expect(
        svc.get_trial(c.request(pb::GetTrialRequest {
            trial_id: "T9".into(),
        }))
        .await
        .map(drop),
        "trial \"T9\" not found",
    );
    expect(
        svc.list_trials(c.request(pb::ListTrialsRequest {
            session_id: "S9".into(),
        }))
        .await
        .map(drop),
        "session \"S9\" not found",
    );
    expect(
        svc.list_assessments(c.request(pb::ListAssessmentsRequest {
            participant_id: "P9".into(),
        }))
        .await
        .map(drop),
        "participant \"P9\" not found",
    );
    expect(
        svc.list_sessions(c.request(pb::ListSessionsRequest {
            participant_id: "P9".into(),
        }))
        .await
        .map(drop),
        "participant \"P9\" not found",
    );
    expect(
        svc.list_scores(c.request(pb::ListScoresRequest {
            trial_id: "T9".into(),
            ..Default::default()
        }))
        .await
        .map(drop),
        "trial \"T9\" not found",
    );
}

/// Asserts INVALID_ARGUMENT whose message starts with `field = `.
fn assert_invalid(r: std::result::Result<(), tonic::Status>, field: &str) {
    let e = r.expect_err("must be refused");
    assert_eq!(e.code(), Code::InvalidArgument, "{e:?}");
    assert!(
        e.message().starts_with(&format!("{field} = ")),
        "{:?} should name {field}",
        e.message()
    );
}

#[tokio::test]
async fn invalid_trials_are_refused_naming_the_field_and_write_nothing() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    let before = counts(svc).await;
    let store = |t: pb::Trial| async { svc.store_trial(researcher().request(t)).await.map(drop) };

    let mut nan = trial("T2", "S1", 1);
    if let Some(ch) = nan.series.as_mut().and_then(|s| s.channels.get_mut(1)) {
        ch.values[5] = f64::NAN;
    }
    let e = store(nan).await;
    assert_invalid(e.clone(), "series.channels[fy].values[5]");
    assert!(e.unwrap_err().message().contains("NaN"));

    let mut inf = trial("T2", "S1", 1);
    if let Some(ch) = inf.series.as_mut().and_then(|s| s.channels.get_mut(0)) {
        ch.values[0] = f64::NEG_INFINITY;
    }
    assert_invalid(store(inf).await, "series.channels[fx].values[0]");

    let no_channels = pb::Trial {
        series: Some(common::TimeSeries {
            channels: vec![],
            ..series(1)
        }),
        ..trial("T2", "S1", 1)
    };
    assert_invalid(store(no_channels).await, "series.channels");

    let no_samples = pb::Trial {
        series: Some(series(0)),
        ..trial("T2", "S1", 1)
    };
    assert_invalid(store(no_samples).await, "series.channels[fx].values");

    assert_invalid(
        store(pb::Trial {
            series: None,
            ..trial("T2", "S1", 1)
        })
        .await,
        "series",
    );

    let rate0 = pb::Trial {
        series: Some(common::TimeSeries {
            sample_rate_hz: 0.0,
            ..series(10)
        }),
        ..trial("T2", "S1", 1)
    };
    assert_invalid(store(rate0).await, "series.sample_rate_hz");

    let mut r5 = trial("T2", "S1", 1);
    if let Some(c) = r5.conditions.as_mut() {
        c.resonance_hz = 5.0;
    }
    assert_invalid(store(r5).await, "conditions.resonance_hz");

    let mut no_task = trial("T2", "S1", 1);
    if let Some(c) = no_task.conditions.as_mut() {
        c.task = common::Task::Unspecified as i32;
    }
    assert_invalid(store(no_task).await, "conditions.task");
    assert_invalid(
        store(pb::Trial {
            conditions: None,
            ..trial("T2", "S1", 1)
        })
        .await,
        "conditions",
    );
    assert_invalid(
        store(pb::Trial {
            status: "done".into(),
            ..trial("T2", "S1", 1)
        })
        .await,
        "status",
    );
    assert_invalid(
        store(pb::Trial {
            trial_id: "T 2".into(),
            ..trial("T2", "S1", 1)
        })
        .await,
        "trial_id",
    );
    assert_invalid(
        store(pb::Trial {
            config_json: "{".into(),
            ..trial("T2", "S1", 1)
        })
        .await,
        "config_json",
    );

    // Validation runs before the session is looked up: a bad trial for an unknown session is
    // INVALID_ARGUMENT, not NOT_FOUND.
    let mut both = trial("T2", "S9", 1);
    if let Some(c) = both.conditions.as_mut() {
        c.resonance_hz = 5.0;
    }
    assert_invalid(store(both).await, "conditions.resonance_hz");

    assert_eq!(counts(svc).await, before);
}

#[tokio::test]
async fn invalid_records_are_refused_naming_the_field_and_write_nothing() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    let before = counts(svc).await;
    let c = clinician();

    let enrol = |p: pb::Participant| async {
        svc.create_participant(clinician().request(p))
            .await
            .map(drop)
    };
    assert_invalid(
        enrol(pb::Participant {
            age: 121,
            ..participant("P2", "S08")
        })
        .await,
        "age",
    );
    assert_invalid(
        enrol(pb::Participant {
            sex: "f".into(),
            ..participant("P2", "S08")
        })
        .await,
        "sex",
    );
    assert_invalid(
        enrol(pb::Participant {
            group: 0,
            ..participant("P2", "S08")
        })
        .await,
        "group",
    );
    assert_invalid(
        enrol(pb::Participant {
            group: 7,
            ..participant("P2", "S08")
        })
        .await,
        "group",
    );
    assert_invalid(enrol(participant("P2", "Jane Doe")).await, "code");
    assert_invalid(enrol(participant("P2", "")).await, "code");
    assert_invalid(enrol(participant("", "S08")).await, "participant_id");
    assert_invalid(
        enrol(pb::Participant {
            dominant_hand: 3,
            ..participant("P2", "S08")
        })
        .await,
        "dominant_hand",
    );
    assert_invalid(
        enrol(pb::Participant {
            years_since_stroke: f64::NAN,
            ..participant("P2", "S08")
        })
        .await,
        "years_since_stroke",
    );

    let assess = |a: pb::ClinicalAssessment| async {
        svc.record_assessment(clinician().request(a))
            .await
            .map(drop)
    };
    let a = || assessment("A2", "P1", "2025-05-05");
    assert_invalid(
        assess(pb::ClinicalAssessment {
            ue_fma_total: 67,
            ..a()
        })
        .await,
        "ue_fma_total",
    );
    assert_invalid(
        assess(pb::ClinicalAssessment {
            ue_fma_arm: 43,
            ..a()
        })
        .await,
        "ue_fma_arm",
    );
    assert_invalid(
        assess(pb::ClinicalAssessment {
            assessed_on: "05/05/2025".into(),
            ..a()
        })
        .await,
        "assessed_on",
    );
    assert_invalid(
        assess(pb::ClinicalAssessment {
            assessed_on: "2025-02-30".into(),
            ..a()
        })
        .await,
        "assessed_on",
    );
    assert_invalid(
        assess(pb::ClinicalAssessment {
            knee_to_nose_left_s: -1.0,
            ..a()
        })
        .await,
        "knee_to_nose_left_s",
    );

    let s = pb::Session {
        status: "completed".into(),
        ..session("S2", "P1")
    };
    assert_invalid(svc.create_session(c.request(s)).await.map(drop), "status");
    let s = pb::Session {
        protocol: String::new(),
        ..session("S2", "P1")
    };
    assert_invalid(svc.create_session(c.request(s)).await.map(drop), "protocol");
    let u = pb::UpdateSessionStatusRequest {
        session_id: "S1".into(),
        status: "done".into(),
    };
    assert_invalid(
        svc.update_session_status(c.request(u)).await.map(drop),
        "status",
    );

    let put = |s: pb::Score| async { svc.store_score(researcher().request(s)).await.map(drop) };
    assert_invalid(
        put(pb::Score {
            method: String::new(),
            ..score("C2", "T1")
        })
        .await,
        "method",
    );
    assert_invalid(
        put(pb::Score {
            energy_at_resonance: f64::NAN,
            ..score("C2", "T1")
        })
        .await,
        "energy_at_resonance",
    );
    assert_invalid(
        put(pb::Score {
            valid_seconds: f64::INFINITY,
            ..score("C2", "T1")
        })
        .await,
        "valid_seconds",
    );
    assert_invalid(
        put(pb::Score {
            parameters_json: "w_f=0.4".into(),
            ..score("C2", "T1")
        })
        .await,
        "parameters_json",
    );
    assert_invalid(
        put(pb::Score {
            metrics_json: "[1,".into(),
            ..score("C2", "T1")
        })
        .await,
        "metrics_json",
    );

    let both = pb::ListScoresRequest {
        trial_id: "T1".into(),
        session_id: "S1".into(),
    };
    assert_invalid(
        svc.list_scores(c.request(both)).await.map(drop),
        "trial_id, session_id",
    );
    assert_invalid(
        svc.list_scores(c.request(pb::ListScoresRequest::default()))
            .await
            .map(drop),
        "trial_id, session_id",
    );

    assert_eq!(counts(svc).await, before);
}

#[tokio::test]
async fn roles_are_enforced() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    let before = counts(svc).await;

    let code = |r: std::result::Result<(), tonic::Status>| r.map_err(|e| e.code()).err();
    // Researchers run sessions but do not enrol or record clinical scores.
    assert_eq!(
        code(
            svc.create_participant(researcher().request(participant("P2", "S08")))
                .await
                .map(drop)
        ),
        Some(Code::PermissionDenied)
    );
    assert_eq!(
        code(
            svc.record_assessment(researcher().request(assessment("A2", "P1", "2025-05-05")))
                .await
                .map(drop)
        ),
        Some(Code::PermissionDenied)
    );
    // Only admins read the audit log.
    for caller in [clinician(), researcher()] {
        let e = svc
            .list_audit(caller.request(pb::ListAuditRequest::default()))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::PermissionDenied);
        assert!(e.message().contains("audit log"), "{}", e.message());
    }
    assert!(
        svc.list_audit(admin().request(pb::ListAuditRequest::default()))
            .await
            .is_ok()
    );

    // No identity at all: UNAUTHENTICATED, for writes and reads alike.
    let anonymous = svc
        .create_participant(Request::new(participant("P2", "S08")))
        .await
        .unwrap_err();
    assert_eq!(anonymous.code(), Code::Unauthenticated);
    let anonymous = svc
        .store_trial(Request::new(trial("T2", "S1", 1)))
        .await
        .unwrap_err();
    assert_eq!(anonymous.code(), Code::Unauthenticated);
    let anonymous = svc
        .get_trial(Request::new(pb::GetTrialRequest {
            trial_id: "T1".into(),
        }))
        .await
        .unwrap_err();
    assert_eq!(anonymous.code(), Code::Unauthenticated);
    // A role without an actor is no identity either.
    let mut no_actor = Request::new(pb::ListAuditRequest::default());
    no_actor
        .metadata_mut()
        .insert(dyad_kit::auth::ROLE_KEY, "admin".parse().expect("ascii"));
    assert_eq!(
        svc.list_audit(no_actor).await.unwrap_err().code(),
        Code::Unauthenticated
    );
    let mut bad_role = Request::new(pb::GetSessionRequest {
        session_id: "S1".into(),
    });
    bad_role
        .metadata_mut()
        .insert(dyad_kit::auth::ROLE_KEY, "root".parse().expect("ascii"));
    bad_role
        .metadata_mut()
        .insert(dyad_kit::auth::ACTOR_KEY, "x".parse().expect("ascii"));
    assert_eq!(
        svc.get_session(bad_role).await.unwrap_err().code(),
        Code::Unauthenticated
    );

    // The admin's read of the log is audited (one row); refused callers write nothing.
    let mut expected = before.clone();
    for (table, n) in &mut expected {
        if *table == "audit_log" {
            *n += 1;
        }
    }
    assert_eq!(counts(svc).await, expected, "refused callers write nothing");

    // Every role reads; clinicians, researchers and admins all store trials and scores.
    for (i, caller) in [clinician(), researcher(), admin()].into_iter().enumerate() {
        let get = pb::GetTrialRequest {
            trial_id: "T1".into(),
        };
        assert!(svc.get_trial(caller.request(get)).await.is_ok());
        let id = format!("T{}", i + 2);
        let ordinal = u32::try_from(i + 1).expect("small");
        assert!(
            svc.store_trial(caller.request(trial(&id, "S1", ordinal)))
                .await
                .is_ok()
        );
        assert!(
            svc.store_score(caller.request(score(&format!("C{i}"), &id)))
                .await
                .is_ok()
        );
    }
    assert!(
        svc.create_participant(admin().request(participant("P2", "S08")))
            .await
            .is_ok()
    );
}

#[tokio::test]
async fn every_write_is_audited_with_actor_and_role() {
    let f = fixture().await;
    let svc = &f.svc;
    seed_p1_s1_t1(svc).await;
    svc.store_score(admin().request(score("C1", "T1")))
        .await
        .unwrap();
    let done = pb::UpdateSessionStatusRequest {
        session_id: "S1".into(),
        status: "completed".into(),
    };
    let s = svc
        .update_session_status(researcher().request(done.clone()))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(s.status, "completed");
    // Setting the same status again changes nothing, so it is not audited.
    svc.update_session_status(researcher().request(done))
        .await
        .unwrap();

    let entries = svc
        .list_audit(admin().request(pb::ListAuditRequest::default()))
        .await
        .unwrap()
        .into_inner()
        .entries;
    let seen: Vec<_> = entries
        .iter()
        .map(|e| {
            (
                e.actor.as_str(),
                e.role.as_str(),
                e.action.as_str(),
                e.entity.as_str(),
                e.entity_id.as_str(),
            )
        })
        .collect();
    // Newest first; reading the log is itself a read, audited before it is answered.
    assert_eq!(
        seen,
        [
            ("staff-a1", "admin", "read_audit", "audit_log", "*"),
            (
                "staff-r1",
                "researcher",
                "update_session_status",
                "session",
                "S1"
            ),
            ("staff-a1", "admin", "store_score", "score", "C1"),
            ("staff-r1", "researcher", "store_trial", "trial", "T1"),
            ("staff-r1", "researcher", "create_session", "session", "S1"),
            (
                "staff-c1",
                "clinician",
                "record_assessment",
                "clinical_assessment",
                "A1"
            ),
            (
                "staff-c1",
                "clinician",
                "create_participant",
                "participant",
                "P1"
            ),
        ]
    );
    assert!(entries.windows(2).all(|w| w[0].id > w[1].id));
    for e in &entries {
        assert_rfc3339(&e.at);
        // The pseudonymous code never reaches the audit log.
        assert!(
            ![&e.actor, &e.action, &e.entity, &e.entity_id]
                .iter()
                .any(|s| s.contains("S07"))
        );
    }
    // A session created after a status change returns that status on a repeat.
    let again = svc
        .create_session(clinician().request(session("S1", "P1")))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(again.status, "completed");

    let two = svc
        .list_audit(admin().request(pb::ListAuditRequest { limit: 2 }))
        .await
        .unwrap()
        .into_inner()
        .entries;
    // The second read of the log is audited first, so it sees itself, then the first read.
    assert_eq!(two.len(), 2);
    assert_eq!(two[0].action, "read_audit");
    assert!(two[0].id > entries[0].id);
    assert_eq!(two[1], entries[0]);
}

#[tokio::test]
async fn reopened_store_has_everything() {
    let f = fixture().await;
    seed_p1_s1_t1(&f.svc).await;
    f.svc
        .store_score(researcher().request(score("C1", "T1")))
        .await
        .unwrap();
    let before = counts(&f.svc).await;
    f.svc.store().close().await;
    drop(f.svc);

    let svc = RecordsService::new(Store::connect(&f.url).await.expect("reopen"));
    assert_eq!(counts(&svc).await, before);
    let t = svc
        .get_trial(researcher().request(pb::GetTrialRequest {
            trial_id: "T1".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    let sent = trial("T1", "S1", 0);
    assert_eq!(
        pb::Trial {
            created_at: String::new(),
            ..t.clone()
        },
        sent
    );
    for (g, s) in t
        .series
        .iter()
        .flat_map(|s| &s.channels)
        .zip(sent.series.iter().flat_map(|s| &s.channels))
    {
        assert_eq!(bits(&g.values), bits(&s.values));
    }
    // Idempotency survives the restart: the digest was stored with the trial.
    let r = svc
        .store_trial(researcher().request(sent))
        .await
        .unwrap()
        .into_inner();
    assert!(!r.created);
    let p = svc
        .get_participant(clinician().request(pb::GetParticipantRequest {
            participant_id: "P1".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(p.code, "S07");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_writers_all_succeed() {
    let f = fixture().await;
    seed_p1_s1_t1(&f.svc).await;
    // A second store on the same file stands in for another process: its writers meet the
    // first store's at SQLite's lock (BEGIN IMMEDIATE + busy timeout), not at its queue.
    let other = RecordsService::new(Store::connect(&f.url).await.expect("second store"));

    let mut tasks = tokio::task::JoinSet::new();
    for i in 1..=8u32 {
        let svc = if i % 2 == 0 {
            f.svc.clone()
        } else {
            other.clone()
        };
        tasks.spawn(async move {
            let t = trial(&format!("W{i}"), "S1", i);
            svc.store_trial(researcher().request(t))
                .await
                .map(|r| r.into_inner())
        });
    }
    let mut stored = Vec::new();
    while let Some(joined) = tasks.join_next().await {
        let r = joined.expect("task ran").expect("stored");
        assert!(r.created);
        stored.push(r.trial_id);
    }
    assert_eq!(stored.len(), 8);

    let listed = f
        .svc
        .list_trials(researcher().request(pb::ListTrialsRequest {
            session_id: "S1".into(),
        }))
        .await
        .unwrap()
        .into_inner()
        .trials;
    let ordinals: Vec<u32> = listed.iter().map(|t| t.ordinal).collect();
    assert_eq!(ordinals, (0..=8).collect::<Vec<_>>());
    assert_eq!(f.svc.store().count_rows("trial_channels").await, 9 * 3);
    let audit = f
        .svc
        .list_audit(admin().request(pb::ListAuditRequest::default()))
        .await
        .unwrap()
        .into_inner()
        .entries;
    assert_eq!(
        audit.iter().filter(|e| e.action == "store_trial").count(),
        9
    );
}

#[tokio::test]
async fn pragmas_and_cascade() {
    if on_postgres() {
        eprintln!(
            "pragmas_and_cascade: SQLite's pragmas; postgres::postgres_round_trip_cascade_and_two_services covers PostgreSQL"
        );
        return;
    }
    let f = fixture().await;
    seed_p1_s1_t1(&f.svc).await;
    f.svc
        .store_score(researcher().request(score("C1", "T1")))
        .await
        .unwrap();
    let pool = f.svc.store().pool();

    let pragma = |name: &'static str| async move {
        let v: String = sqlx::query_scalar(&format!("SELECT CAST(({name}) AS TEXT)"))
            .fetch_one(pool)
            .await
            .expect("pragma");
        v
    };
    assert_eq!(
        pragma("SELECT journal_mode FROM pragma_journal_mode").await,
        "wal"
    );
    assert_eq!(
        pragma("SELECT synchronous FROM pragma_synchronous").await,
        "2",
        "FULL"
    );
    assert_eq!(
        pragma("SELECT foreign_keys FROM pragma_foreign_keys").await,
        "1"
    );
    assert_eq!(
        pragma("SELECT timeout FROM pragma_busy_timeout").await,
        "5000"
    );

    // Deleting a participant removes all of their data; the audit log stays.
    let audit_before = f.svc.store().count_rows("audit_log").await;
    sqlx::query("DELETE FROM participants WHERE participant_id = 'P1'")
        .execute(pool)
        .await
        .expect("delete");
    for t in [
        "participants",
        "clinical_assessments",
        "sessions",
        "trials",
        "trial_channels",
        "scores",
    ] {
        assert_eq!(f.svc.store().count_rows(t).await, 0, "{t} cascades");
    }
    assert_eq!(f.svc.store().count_rows("audit_log").await, audit_before);
}

#[tokio::test]
async fn serves_over_grpc() {
    use pb::records_client::RecordsClient;

    let f = fixture().await;
    let db = f.path.with_file_name("served.db");
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().expect("addr");
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(async move {
        crate::serve(listener, &db, &dyad_kit::server::Limits::default(), async {
            let _ = stopped.await;
        })
        .await
    });

    let mut client = RecordsClient::connect(format!("http://{addr}"))
        .await
        .expect("connect");
    let p = client
        .create_participant(clinician().request(participant("P1", "S07")))
        .await
        .unwrap();
    assert_eq!(p.into_inner().participant_id, "P1");
    client
        .create_session(clinician().request(session("S1", "P1")))
        .await
        .unwrap();
    let r = client
        .store_trial(clinician().request(trial("T1", "S1", 0)))
        .await
        .unwrap()
        .into_inner();
    assert!(r.created);
    let t = client
        .get_trial(clinician().request(pb::GetTrialRequest {
            trial_id: "T1".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        pb::Trial {
            created_at: String::new(),
            ..t
        },
        trial("T1", "S1", 0)
    );
    let e = client
        .list_audit(clinician().request(pb::ListAuditRequest::default()))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::PermissionDenied);

    let _ = stop.send(());
    server.await.expect("server task").expect("server ran");
}

#[tokio::test]
async fn a_two_minute_200_hz_recording_round_trips() {
    // The largest recording SPEC.md names: object hit, about 2 minutes at 200 Hz; 20 channels.
    let f = fixture().await;
    seed_p1_s1_t1(&f.svc).await;
    let n = 2 * 60 * 200;
    let channels = (0..20)
        .map(|c| common::Channel {
            name: format!("ch{c:02}"),
            unit: "N".into(),
            values: (0..n)
                .map(|i| ((i * (c + 1)) as f64 * 1e-3).sin())
                .collect(),
        })
        .collect();
    let series = common::TimeSeries {
        sample_rate_hz: 200.0,
        start_time_s: 0.0,
        channels,
    };
    let mut t = trial("BIG", "S1", 1);
    t.series = Some(series);
    if let Some(c) = t.conditions.as_mut() {
        c.task = common::Task::ObjectHit as i32;
        c.resonance_hz = 0.0;
    }
    let r = f
        .svc
        .store_trial(researcher().request(t.clone()))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.samples, 24_000);
    let back = f
        .svc
        .get_trial(researcher().request(pb::GetTrialRequest {
            trial_id: "BIG".into(),
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        pb::Trial {
            created_at: String::new(),
            ..back
        },
        t
    );
}
