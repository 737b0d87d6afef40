//! End-to-end tests through real gRPC against every service started by the harness.

use dyad_proto::assessment::v1 as apb;
use dyad_proto::clinic::v1 as pb;
use dyad_proto::common::v1::{
    self as cpb, ArmRole, BallMotion, Channel, Group, Side, Task, TimeSeries,
};
use dyad_proto::device::v1 as dpb;
use dyad_proto::records::v1 as rpb;
use dyad_tests::{Harness, SERVICES, admin, clinician};
use tonic::Code;

fn enrol(id: &str, group: Group) -> pb::EnrolParticipantRequest {
    let stroke = group == Group::Stroke;
    pb::EnrolParticipantRequest {
        participant_id: id.into(),
        code: format!("C{id}"),
        group: group as i32,
        age: 61,
        sex: "female".into(),
        dominant_hand: Side::Right as i32,
        affected_side: if stroke { Side::Right as i32 } else { 0 },
        years_since_stroke: if stroke { 3.0 } else { 0.0 },
        ue_fma_total: if stroke { 38 } else { 0 },
    }
}

fn block(session: &str, participant: &str, reps: u32) -> pb::RunSessionRequest {
    pb::RunSessionRequest {
        session_id: session.into(),
        participant_id: participant.into(),
        repetitions: reps,
        resonances_hz: vec![],
        seed: 11,
        window_hz: 0.0,
        haptics: true,
        ..Default::default()
    }
}

/// Runs a session and returns its summary and every progress event.
async fn run(
    h: &Harness,
    req: pb::RunSessionRequest,
) -> Result<(pb::SessionSummary, Vec<pb::TrialRow>), tonic::Status> {
    let mut clinic = h.clinic().await.expect("gateway reachable");
    let mut stream = clinic
        .run_session(clinician().request(req))
        .await?
        .into_inner();
    let mut rows = Vec::new();
    while let Some(ev) = stream.message().await? {
        match ev.event {
            Some(pb::session_event::Event::TrialStored(t)) => {
                assert_eq!(ev.done as usize, rows.len() + 1);
                rows.push(t);
            }
            Some(pb::session_event::Event::Summary(s)) => return Ok((s, rows)),
            Some(
                pb::session_event::Event::StepDone(_) | pb::session_event::Event::StateChanged(_),
            ) => {}
            None => panic!("empty event"),
        }
    }
    panic!("stream ended without a summary");
}

/// Writes in records' audit log (records audits every read too: reads are left out, so a
/// check that nothing was written is not moved by the reads a refusal needed).
async fn audit_len(h: &Harness) -> usize {
    let mut rec = h.records().await.unwrap();
    rec.list_audit(admin().request(rpb::ListAuditRequest { limit: 10_000 }))
        .await
        .unwrap()
        .into_inner()
        .entries
        .iter()
        .filter(|e| {
            !["read_", "list_", "export_"]
                .iter()
                .any(|p| e.action.starts_with(p))
        })
        .count()
}

#[tokio::test]
async fn every_service_answers_health() {
    let h = Harness::start().await.unwrap();
    for name in SERVICES {
        let addr = h.platform.addr(name);
        dyad_cli::cli::healthcheck(addr, "", std::time::Duration::from_secs(5))
            .await
            .unwrap_or_else(|e| panic!("{name} at {addr}: {e}"));
    }
    // The named service is reported too, and an unknown one is not.
    let addr = h.platform.addr("records");
    dyad_cli::cli::healthcheck(
        addr,
        dyad_proto::service_names::RECORDS,
        std::time::Duration::from_secs(5),
    )
    .await
    .unwrap();
    assert!(
        dyad_cli::cli::healthcheck(addr, "dyad.nope.v1.Nope", std::time::Duration::from_secs(5))
            .await
            .is_err()
    );
    h.stop().await.unwrap();
}

#[tokio::test]
async fn demo_session_runs_end_to_end_through_the_gateway() {
    let h = Harness::start().await.unwrap();
    let mut clinic = h.clinic().await.unwrap();
    let r = clinic
        .enrol_participant(clinician().request(enrol("P01", Group::AbleBodied)))
        .await
        .unwrap();
    assert!(r.into_inner().created);
    // Enrolling again identically is an idempotent repeat.
    let again = clinic
        .enrol_participant(clinician().request(enrol("P01", Group::AbleBodied)))
        .await
        .unwrap();
    assert!(!again.into_inner().created);

    let (summary, rows) = run(&h, block("S01", "P01", 1)).await.unwrap();
    assert_eq!(summary.status, "completed");
    assert_eq!(
        summary.trials.len(),
        8,
        "4 resonances x 2 arms x 1 repetition"
    );
    assert_eq!(rows.len(), 8);
    for f in [0.5, 1.0, 1.5, 2.5] {
        for side in [Side::Left, Side::Right] {
            assert_eq!(
                summary
                    .trials
                    .iter()
                    .filter(|t| t.resonance_hz == f && t.side == side as i32)
                    .count(),
                1
            );
        }
    }
    // Every trial is in records with its raw samples and its score.
    let mut rec = h.records().await.unwrap();
    for row in &summary.trials {
        let t = rec
            .get_trial(clinician().request(rpb::GetTrialRequest {
                trial_id: row.trial_id.clone(),
            }))
            .await
            .unwrap()
            .into_inner();
        let series = t.series.unwrap();
        assert_eq!(series.sample_rate_hz, 20.0);
        let fx = series.channels.iter().find(|c| c.name == "fx").unwrap();
        assert_eq!(fx.values.len(), 600, "30 s at 20 Hz");
        assert_eq!(t.conditions.unwrap().resonance_hz, row.resonance_hz);
        let scores = rec
            .list_scores(clinician().request(rpb::ListScoresRequest {
                trial_id: row.trial_id.clone(),
                session_id: String::new(),
            }))
            .await
            .unwrap()
            .into_inner()
            .scores;
        assert_eq!(scores.len(), 1);
        assert_eq!(scores[0].method, "standard");
        assert_eq!(scores[0].energy_at_resonance, row.energy_at_resonance);
        assert!((0.0..=1.0 + 1e-9).contains(&row.energy_at_resonance));
        assert!(scores[0].parameters_json.contains("window_hz"));
    }
    assert!(
        summary.trials.iter().any(|t| !t.excluded),
        "some trials must be scored"
    );
    // The session summary can be read back from records through the gateway.
    let back = clinic
        .get_session_summary(clinician().request(pb::GetSessionSummaryRequest {
            session_id: "S01".into(),
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(back.trials.len(), 8);
    assert_eq!(back.status, "completed");
    let by_id = |s: &pb::SessionSummary, id: &str| {
        s.trials.iter().find(|t| t.trial_id == id).cloned().unwrap()
    };
    for t in &summary.trials {
        assert_eq!(by_id(&back, &t.trial_id), *t);
    }
    // Running the finished session again is refused: nothing is run or written twice.
    let before = audit_len(&h).await;
    let e = run(&h, block("S01", "P01", 1)).await.unwrap_err();
    assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
    assert!(e.message().contains("finished"), "{}", e.message());
    let after = audit_len(&h).await;
    assert!(
        after - before <= 2,
        "a refused resume wrote {} audit rows",
        after - before
    );
    h.stop().await.unwrap();
}

/// The statistic a researcher runs over what a gateway session stored: a paired t-test of
/// energy@frequency at 1.5 Hz between the left and right arm of three participants, read by
/// assessment from records, and the same t computed here from the stored metrics JSON.
#[tokio::test]
async fn statistics_over_energy_at_frequency_read_scores_stored_by_a_gateway_session() {
    let h = Harness::start().await.unwrap();
    let mut clinic = h.clinic().await.unwrap();
    let mut rec = h.records().await.unwrap();
    let mut sessions = Vec::new();
    for (i, p) in ["Q01", "Q02", "Q03"].into_iter().enumerate() {
        clinic
            .enrol_participant(clinician().request(enrol(p, Group::AbleBodied)))
            .await
            .unwrap();
        let session = format!("SQ{i}");
        let mut req = block(&session, p, 1);
        req.resonances_hz = vec![1.5];
        req.seed = 40 + i as u64;
        let (summary, _) = run(&h, req).await.unwrap();
        assert_eq!(summary.trials.len(), 2, "one trial per arm");
        sessions.push(session);
    }

    // What records holds: assessment's metrics unchanged, the gateway's beside them.
    let mut per_arm: std::collections::BTreeMap<(String, i32), f64> = Default::default();
    for (session, participant) in sessions.iter().zip(["Q01", "Q02", "Q03"]) {
        let trials = rec
            .list_trials(clinician().request(rpb::ListTrialsRequest {
                session_id: session.clone(),
            }))
            .await
            .unwrap()
            .into_inner()
            .trials;
        let scores = rec
            .list_scores(clinician().request(rpb::ListScoresRequest {
                trial_id: String::new(),
                session_id: session.clone(),
            }))
            .await
            .unwrap()
            .into_inner()
            .scores;
        assert_eq!((trials.len(), scores.len()), (2, 2));
        for t in &trials {
            assert_eq!(t.status, "completed", "from the simulator's summary");
            assert!(!t.excluded, "exclusion is the score's, not the trial's");
            let s = scores.iter().find(|s| s.trial_id == t.trial_id).unwrap();
            let m: serde_json::Value = serde_json::from_str(&s.metrics_json).unwrap();
            for key in [
                "energy_at_frequency",
                "median_frequency",
                "average_amplitude",
            ] {
                assert!(m.get(key).is_some(), "stored metrics lack {key}: {m}");
            }
            assert_eq!(m["trial"]["targets_collected"], t.task_score);
            assert!(m["trial"]["lifted_s"].as_f64().unwrap() > 0.0);
            let e = m["energy_at_frequency"]["1.5"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&e), "{e}");
            let side = t.conditions.unwrap().side;
            per_arm.insert((participant.to_string(), side), e);
        }
    }

    let mut stats =
        apb::statistics_client::StatisticsClient::new(h.channel("assessment").await.unwrap());
    let t = stats
        .t_test(clinician().request(apb::TTestRequest {
            data: Some(apb::StudyData {
                source: Some(apb::study_data::Source::Stored(apb::StoredScores {
                    session_ids: sessions.clone(),
                    value: "/energy_at_frequency/1.5".into(),
                    factors: vec![apb::ConditionFactor::Side as i32],
                    ..Default::default()
                })),
                duplicates: 0,
            }),
            factor: "side".into(),
            levels: vec!["left".into(), "right".into()],
            paired: true,
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(t.method, "paired");
    assert_eq!(t.data.unwrap().rows, 6);

    // The same paired t from the stored JSON, computed here.
    let d: Vec<f64> = ["Q01", "Q02", "Q03"]
        .iter()
        .map(|p| {
            per_arm[&(p.to_string(), Side::Left as i32)]
                - per_arm[&(p.to_string(), Side::Right as i32)]
        })
        .collect();
    let n = d.len() as f64;
    let mean = d.iter().sum::<f64>() / n;
    let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    let t_here = mean / (sd / n.sqrt());
    assert!(
        (t.mean_difference - mean).abs() < 1e-12,
        "{} vs {mean}",
        t.mean_difference
    );
    assert!(
        (t.t - t_here).abs() < 1e-9 * t_here.abs().max(1.0),
        "{} vs {t_here}",
        t.t
    );
    h.stop().await.unwrap();
}

#[tokio::test]
async fn unknown_participant_is_not_found_and_nothing_is_written() {
    let h = Harness::start().await.unwrap();
    let before = audit_len(&h).await;
    let e = run(&h, block("S9", "nobody", 1)).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    assert!(e.message().contains("nobody"), "{}", e.message());
    let mut rec = h.records().await.unwrap();
    let sessions = rec
        .list_sessions(clinician().request(rpb::ListSessionsRequest {
            participant_id: String::new(),
        }))
        .await
        .unwrap()
        .into_inner()
        .sessions;
    assert!(sessions.is_empty());
    assert_eq!(audit_len(&h).await, before);
    h.stop().await.unwrap();
}

#[tokio::test]
async fn bad_session_requests_are_refused_before_anything_is_written() {
    let h = Harness::start().await.unwrap();
    let mut clinic = h.clinic().await.unwrap();
    clinic
        .enrol_participant(clinician().request(enrol("P02", Group::Stroke)))
        .await
        .unwrap();
    let before = audit_len(&h).await;
    let mut bad = block("S02", "P02", 1);
    bad.resonances_hz = vec![1.0, 5.0];
    let e = run(&h, bad).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(
        e.message().contains("resonances_hz[1] = 5"),
        "{}",
        e.message()
    );
    let mut nan = block("S02", "P02", 1);
    nan.window_hz = f64::NAN;
    let e = run(&h, nan).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("window_hz"), "{}", e.message());
    // No role: unauthenticated.
    let e = clinic
        .run_session(tonic::Request::new(block("S02", "P02", 1)))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    assert_eq!(audit_len(&h).await, before);
    // Enrolment with an out-of-range enum and score.
    let mut e1 = enrol("P03", Group::AbleBodied);
    e1.group = 7;
    let e = clinic
        .enrol_participant(clinician().request(e1))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("group = 7"), "{}", e.message());
    let mut e2 = enrol("P03", Group::Stroke);
    e2.ue_fma_total = 67;
    let e = clinic
        .enrol_participant(clinician().request(e2))
        .await
        .unwrap_err();
    assert!(
        e.message().starts_with("ue_fma_total = 67"),
        "{}",
        e.message()
    );
    assert_eq!(audit_len(&h).await, before);
    h.stop().await.unwrap();
}

fn series(fs: f64, fx: Vec<f64>) -> TimeSeries {
    let fy = vec![0.0; fx.len()];
    TimeSeries {
        sample_rate_hz: fs,
        start_time_s: 0.0,
        channels: vec![
            Channel {
                name: "fx".into(),
                unit: "N".into(),
                values: fx,
            },
            Channel {
                name: "fy".into(),
                unit: "N".into(),
                values: fy,
            },
        ],
    }
}

fn sine(f: f64, fs: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| (2.0 * std::f64::consts::PI * f * i as f64 / fs).sin())
        .collect()
}

#[tokio::test]
async fn assessment_scores_a_sinusoid_and_refuses_bad_input_over_grpc() {
    let h = Harness::start().await.unwrap();
    let mut a = h.assessment().await.unwrap();
    let score = |s: TimeSeries, f0: f64| apb::ScoreTrialRequest {
        source: Some(apb::score_trial_request::Source::Series(s)),
        task_frequency_hz: f0,
        window_hz: 0.4,
        ..Default::default()
    };
    let ok = a
        .score_trial(score(series(20.0, sine(1.5, 20.0, 600)), 1.5))
        .await
        .unwrap()
        .into_inner();
    assert!((ok.energy_at_resonance - 1.0).abs() < 1e-9);
    let off = a
        .score_trial(score(series(20.0, sine(2.5, 20.0, 600)), 1.0))
        .await
        .unwrap()
        .into_inner();
    assert!(off.energy_at_resonance < 1e-9);

    let mut nan = sine(1.0, 20.0, 600);
    nan[3] = f64::NAN;
    let cases = [
        (
            score(series(20.0, sine(1.0, 20.0, 600)), 5.0),
            "task_frequency_hz = 5",
        ),
        (
            score(series(20.0, nan), 1.0),
            "series.channels[fx].values[3] = NaN",
        ),
        (score(series(20.0, vec![]), 1.0), "series is empty"),
        (
            score(series(0.0, sine(1.0, 20.0, 600)), 1.0),
            "series.sample_rate_hz = 0",
        ),
    ];
    for (req, needle) in cases {
        let e = a.score_trial(req).await.unwrap_err();
        assert_eq!(e.code(), Code::InvalidArgument);
        assert!(
            e.message().contains(needle),
            "{} lacks {needle}",
            e.message()
        );
    }
    h.stop().await.unwrap();
}

#[tokio::test]
async fn device_and_records_refuse_bad_input_and_write_nothing() {
    let h = Harness::start().await.unwrap();
    let mut dev = h.device().await.unwrap();
    let cond = |f: f64| cpb::TrialConditions {
        task: Task::BallInBowl as i32,
        resonance_hz: f,
        haptics: false,
        ball: BallMotion::Moving as i32,
        side: Side::Left as i32,
        arm_role: ArmRole::Unaffected as i32,
        loading_fraction: 0.0,
        duration_s: 0.0,
    };
    let who = Some(dpb::SimulatedParticipant {
        group: Group::AbleBodied as i32,
        ue_fma: 66,
        seed: 1,
    });
    let e = dev
        .run_trial(dpb::RunTrialRequest {
            conditions: Some(cond(4.5)),
            participant: who,
            chunk_samples: 0,
            assist: None,
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("resonance_hz"), "{}", e.message());

    let mut rec = h.records().await.unwrap();
    let e = rec
        .get_participant(clinician().request(rpb::GetParticipantRequest {
            participant_id: "ghost".into(),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    // A trial for an unknown session, and one with a NaN sample, are refused.
    let before = audit_len(&h).await;
    let trial = |session: &str, values: Vec<f64>| rpb::Trial {
        trial_id: "T1".into(),
        session_id: session.into(),
        ordinal: 0,
        conditions: Some(cond(1.0)),
        status: "completed".into(),
        series: Some(series(20.0, values)),
        ..Default::default()
    };
    let e = rec
        .store_trial(clinician().request(trial("ghost", sine(1.0, 20.0, 40))))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);
    let mut nan = sine(1.0, 20.0, 40);
    nan[7] = f64::NAN;
    let e = rec
        .store_trial(clinician().request(trial("ghost", nan)))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().contains("fx"), "{}", e.message());
    assert_eq!(audit_len(&h).await, before);
    h.stop().await.unwrap();
}
