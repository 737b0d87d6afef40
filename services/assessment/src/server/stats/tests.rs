//! Unit tests of the Statistics service over inline tables and a real records server.

use super::*;

fn table(rows: &[(&str, &str, f64)]) -> pb::StudyData {
    pb::StudyData {
        source: Some(pb::study_data::Source::Table(pb::StudyTable {
            factors: vec!["resonance".into()],
            rows: rows
                .iter()
                .map(|(s, l, v)| pb::StudyRow {
                    subject: (*s).into(),
                    levels: vec![(*l).into()],
                    value: *v,
                })
                .collect(),
        })),
        duplicates: 0,
    }
}

fn oneway() -> pb::StudyData {
    table(&[
        ("a", "0.5", 1.0),
        ("a", "1", 2.0),
        ("a", "1.5", 4.0),
        ("b", "0.5", 2.0),
        ("b", "1", 2.5),
        ("b", "1.5", 5.0),
        ("c", "0.5", 0.5),
        ("c", "1", 2.0),
        ("c", "1.5", 3.0),
        ("d", "0.5", 1.5),
        ("d", "1", 3.5),
        ("d", "1.5", 3.0),
    ])
}

#[test]
fn service_name_matches_generated_code() {
    use tonic::server::NamedService;
    assert_eq!(
        SERVICE_NAME,
        <StatisticsServer<StatsService> as NamedService>::NAME
    );
}

#[tokio::test]
async fn anova_and_pairwise_over_an_inline_table() {
    let svc = StatsService::default();
    let a = svc
        .repeated_measures_anova(Request::new(pb::RepeatedMeasuresAnovaRequest {
            data: Some(oneway()),
            within: vec![],
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(a.effects[0].effect, "resonance");
    assert_eq!((a.effects[0].dfn, a.effects[0].dfd), (2.0, 6.0));
    assert_eq!(a.sphericity.len(), 1);
    assert_eq!(a.data.unwrap().subjects, 4);
    let p = svc
        .pairwise_t_test(Request::new(pb::PairwiseTTestRequest {
            data: Some(oneway()),
            factor: "resonance".into(),
            paired: true,
            pool_sd: None,
            adjust: 0,
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(p.adjust, "bonferroni");
    assert_eq!(p.comparisons.len(), 3);
    assert_eq!(
        (p.comparisons[2].a.as_str(), p.comparisons[2].b.as_str()),
        ("1", "1.5")
    );
}

#[tokio::test]
async fn correlate_t_test_and_percent_loss_inline() {
    let svc = StatsService::default();
    let c = svc
        .correlate(Request::new(pb::CorrelateRequest {
            x: vec![1.0, 2.0, 3.0, 4.0, 5.0],
            y: vec![2.0, 1.0, 4.0, 3.5, 6.0],
            bootstrap_resamples: 200,
            seed: 3,
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(c.n, 5);
    assert!(c.pearson.unwrap().has_conf_int);
    assert_eq!(c.spearman.unwrap().method, "exact");
    assert!(c.pearson_bootstrap.is_some());
    let t = svc
        .t_test(Request::new(pb::TTestRequest {
            data: Some(oneway()),
            factor: "resonance".into(),
            levels: vec!["0.5".into(), "1.5".into()],
            paired: true,
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((t.method.as_str(), t.df), ("paired", 3.0));
    let ci = svc
        .percent_loss_interval(Request::new(pb::PercentLossIntervalRequest {
            data: Some(oneway()),
            factor: "resonance".into(),
            reference_level: "1.5".into(),
            test_level: "0.5".into(),
            resamples: 100,
            seed: 1,
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    assert!(ci.lower <= ci.estimate && ci.estimate <= ci.upper);
}

fn anova_request(data: pb::StudyData, within: &[&str]) -> pb::RepeatedMeasuresAnovaRequest {
    pb::RepeatedMeasuresAnovaRequest {
        data: Some(data),
        within: within.iter().map(|w| w.to_string()).collect(),
    }
}

/// The status an ANOVA request is refused with (it must be refused).
async fn anova_refusal(
    svc: &StatsService,
    req: Request<pb::RepeatedMeasuresAnovaRequest>,
) -> tonic::Status {
    svc.repeated_measures_anova(req).await.unwrap_err()
}

#[tokio::test]
async fn bad_input_is_invalid_argument_naming_the_field() {
    let svc = StatsService::default();
    let mut data = oneway();
    if let Some(pb::study_data::Source::Table(t)) = &mut data.source {
        t.rows[4].value = f64::NAN;
    }
    let e = anova_refusal(&svc, Request::new(anova_request(data, &[]))).await;
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(
        e.message().starts_with("data.table.rows[4].value"),
        "{}",
        e.message()
    );

    let mut data = oneway();
    if let Some(pb::study_data::Source::Table(t)) = &mut data.source {
        t.rows.pop();
    }
    let e = anova_refusal(&svc, Request::new(anova_request(data, &[]))).await;
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(
        e.message()
            .contains("subject \"d\" has no value at resonance=1.5"),
        "{}",
        e.message()
    );

    let e = anova_refusal(&svc, Request::new(anova_request(oneway(), &["arm"]))).await;
    assert!(e.message().contains("unknown factor"), "{}", e.message());
}

#[tokio::test]
async fn stored_scores_need_a_caller_and_records() {
    let svc = StatsService::default();
    let data = pb::StudyData {
        source: Some(pb::study_data::Source::Stored(pb::StoredScores {
            session_ids: vec!["sess-1".into()],
            value: "energy_at_resonance".into(),
            factors: vec![pb::ConditionFactor::Resonance as i32],
            ..Default::default()
        })),
        duplicates: 0,
    };
    let req = || anova_request(data.clone(), &[]);
    let e = anova_refusal(&svc, Request::new(req())).await;
    assert_eq!(e.code(), tonic::Code::Unauthenticated);
    let caller = Caller {
        actor: "staff-1".into(),
        role: dyad_kit::auth::Role::Researcher,
    };
    let e = anova_refusal(&svc, caller.request(req())).await;
    assert_eq!(e.code(), tonic::Code::FailedPrecondition, "{}", e.message());

    let mut bad = data.clone();
    if let Some(pb::study_data::Source::Stored(s)) = &mut bad.source {
        s.factors = vec![0];
    }
    let e = anova_refusal(&svc, caller.request(anova_request(bad, &[]))).await;
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(
        e.message().starts_with("data.stored.factors[0]"),
        "{}",
        e.message()
    );
}

/// Stored scores through a real records server (SQLite in a temporary directory): the
/// table built from them gives the same ANOVA as the same values inline, and skipped trials
/// are counted.
#[tokio::test]
async fn stored_scores_through_records() {
    use dyad_proto::common::v1 as cpb;
    use dyad_proto::records::v1 as rpb;
    use rpb::records_client::RecordsClient;

    let dir = tempfile::tempdir().unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let db = dir.path().join("records.db");
    let server = tokio::spawn(async move {
        let limits = dyad_kit::server::Limits::default();
        dyad_records::server::serve(listener, &db, &limits, async {
            let _ = stopped.await;
        })
        .await
    });
    let clinician = Caller {
        actor: "staff-1".into(),
        role: dyad_kit::auth::Role::Clinician,
    };
    let mut rc = RecordsClient::connect(format!("http://{addr}"))
        .await
        .unwrap();
    let series = cpb::TimeSeries {
        sample_rate_hz: 20.0,
        start_time_s: 0.0,
        channels: ["fx", "fy"]
            .iter()
            .map(|n| cpb::Channel {
                name: (*n).into(),
                unit: "N".into(),
                values: vec![0.5; 40],
            })
            .collect(),
    };
    let values = [
        [1.0, 2.0, 4.0],
        [2.0, 2.5, 5.0],
        [0.5, 2.0, 3.0],
        [1.5, 3.5, 3.0],
    ];
    let levels = [0.5, 1.0, 1.5];
    let mut inline = Vec::new();
    for (p, row) in values.iter().enumerate() {
        let pid = format!("p{p}");
        let sid = format!("s{p}");
        rc.create_participant(clinician.request(rpb::Participant {
            participant_id: pid.clone(),
            code: format!("S{p:02}"),
            group: cpb::Group::Stroke as i32,
            ..Default::default()
        }))
        .await
        .unwrap();
        rc.create_session(clinician.request(rpb::Session {
            session_id: sid.clone(),
            participant_id: pid.clone(),
            protocol: "stroke".into(),
            ..Default::default()
        }))
        .await
        .unwrap();
        let mut ordinal = 0;
        let mut store = |status: &str, res: f64, value: f64, excluded: bool| {
            let tid = format!("{sid}-t{ordinal}");
            let trial = rpb::Trial {
                trial_id: tid.clone(),
                session_id: sid.clone(),
                ordinal,
                conditions: Some(cpb::TrialConditions {
                    task: cpb::Task::BallInBowl as i32,
                    resonance_hz: res,
                    arm_role: cpb::ArmRole::Paretic as i32,
                    ..Default::default()
                }),
                status: status.into(),
                series: Some(series.clone()),
                ..Default::default()
            };
            let score = rpb::Score {
                score_id: format!("{tid}-score"),
                trial_id: tid,
                method: "standard".into(),
                code_version: "test".into(),
                energy_at_resonance: value,
                excluded,
                exclusion_reason: if excluded {
                    "too short".into()
                } else {
                    String::new()
                },
                ..Default::default()
            };
            ordinal += 1;
            (trial, score)
        };
        let mut trials: Vec<(rpb::Trial, rpb::Score)> = row
            .iter()
            .zip(levels)
            .map(|(v, res)| store("completed", res, *v, false))
            .collect();
        trials.push(store("aborted", 1.0, 9.0, false));
        trials.push(store("completed", 1.0, 9.0, true));
        for (t, sc) in trials {
            let aborted = t.status == "aborted";
            rc.store_trial(clinician.request(t)).await.unwrap();
            if !aborted {
                rc.store_score(clinician.request(sc)).await.unwrap();
            }
        }
        for (v, res) in row.iter().zip(levels) {
            inline.push((pid.clone(), format!("{res}"), *v));
        }
    }

    let svc = StatsService::new(Some(addr)).unwrap();
    let stored_data = || pb::StudyData {
        source: Some(pb::study_data::Source::Stored(pb::StoredScores {
            session_ids: (0..4).map(|p| format!("s{p}")).collect(),
            value: "energy_at_resonance".into(),
            factors: vec![pb::ConditionFactor::Resonance as i32],
            ..Default::default()
        })),
        duplicates: 0,
    };
    let stored = stored_data();
    let researcher = Caller {
        actor: "staff-2".into(),
        role: dyad_kit::auth::Role::Researcher,
    };
    let a = svc
        .repeated_measures_anova(researcher.request(pb::RepeatedMeasuresAnovaRequest {
            data: Some(stored),
            within: vec![],
        }))
        .await
        .unwrap()
        .into_inner();
    let rows: Vec<(&str, &str, f64)> = inline
        .iter()
        .map(|(s, l, v)| (s.as_str(), l.as_str(), *v))
        .collect();
    let b = svc
        .repeated_measures_anova(Request::new(pb::RepeatedMeasuresAnovaRequest {
            data: Some(table(&rows)),
            within: vec![],
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(a.effects, b.effects);
    assert_eq!(a.sphericity, b.sphericity);
    let summary = a.data.unwrap();
    assert_eq!((summary.rows, summary.subjects), (12, 4));
    assert_eq!(
        (summary.skipped_incomplete, summary.skipped_excluded),
        (4, 4)
    );

    // The mixed model over the stored scores equals the one over the same rows inline.
    let formula = "energy_at_resonance ~ resonance + (1 | subject)";
    let stored_fit = svc
        .lmm(researcher.request(pb::LmmRequest {
            data: Some(stored_data()),
            formula: formula.into(),
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    let inline_fit = svc
        .lmm(Request::new(pb::LmmRequest {
            data: Some(table(&rows)),
            formula: formula.into(),
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(stored_fit.wald_type2, inline_fit.wald_type2);
    assert_eq!(stored_fit.criterion, inline_fit.criterion);
    assert_eq!(stored_fit.data.unwrap().rows, 12);
    let _ = stop.send(());
    let _ = server.await;
}

/// Two arms by three trials per subject, one trial missing: an LMM keeps every row.
fn arm_trials() -> pb::StudyData {
    let mut rows = Vec::new();
    for (i, s) in ["a", "b", "c", "d", "e"].iter().enumerate() {
        for (j, arm) in ["nonparetic", "paretic"].iter().enumerate() {
            for t in 0..3 {
                if (i, j, t) == (2, 1, 2) {
                    continue;
                }
                let v = 0.5 + 0.05 * i as f64 - 0.1 * j as f64
                    + [0.01, -0.02, 0.015][t] * (1 + i) as f64;
                rows.push(pb::StudyRow {
                    subject: (*s).into(),
                    levels: vec![(*arm).into()],
                    value: v,
                });
            }
        }
    }
    pb::StudyData {
        source: Some(pb::study_data::Source::Table(pb::StudyTable {
            factors: vec!["arm".into()],
            rows,
        })),
        duplicates: 0,
    }
}

#[tokio::test]
async fn lmm_over_an_inline_table_and_its_refusals() {
    let svc = StatsService::default();
    let fit = svc
        .lmm(Request::new(pb::LmmRequest {
            data: Some(arm_trials()),
            formula: "e ~ arm + (1 | subject)".into(),
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((fit.nobs, fit.method.as_str()), (29, "REML"));
    assert_eq!(fit.wald_type2[0].term, "arm");
    assert_eq!(fit.wald_type2[0].df, 1);
    assert_eq!(fit.fixed_effects[1].term, "arm1");
    assert!(
        (fit.fixed_effects[1].estimate - 0.05).abs() < 0.01,
        "{fit:?}"
    );
    assert_eq!(fit.random_effects[0].group, "subject");
    assert_eq!(fit.random_effects[0].levels, 5);
    assert!(fit.converged);
    let ml = svc
        .lmm(Request::new(pb::LmmRequest {
            data: Some(arm_trials()),
            formula: "e ~ arm + (1 | subject)".into(),
            ml: true,
            contrasts: pb::Contrasts::Treatment as i32,
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        (ml.method.as_str(), ml.contrasts.as_str()),
        ("ML", "treatment")
    );
    assert_eq!(ml.fixed_effects[1].term, "armparetic");

    let refused = |formula: &str, data: pb::StudyData, contrasts: i32| {
        let svc = svc.clone();
        let formula = formula.to_string();
        async move {
            svc.lmm(Request::new(pb::LmmRequest {
                data: Some(data),
                formula,
                ml: false,
                contrasts,
            }))
            .await
            .unwrap_err()
        }
    };
    let e = refused("e ~ loading + (1 | subject)", arm_trials(), 0).await;
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(
        e.message().contains("column \"loading\": unknown column"),
        "{}",
        e.message()
    );
    let e = refused("arm ~ 1 + (1 | subject)", arm_trials(), 0).await;
    assert!(
        e.message().contains("is a factor of the table"),
        "{}",
        e.message()
    );
    let e = refused("e ~ arm + (1 | subject)", arm_trials(), 7).await;
    assert!(e.message().starts_with("contrasts = 7"), "{}", e.message());
    let mut mean = arm_trials();
    mean.duplicates = pb::DuplicatePolicy::Mean as i32;
    let e = refused("e ~ arm + (1 | subject)", mean, 0).await;
    assert!(
        e.message().starts_with("data.duplicates"),
        "{}",
        e.message()
    );
    let mut one = arm_trials();
    if let Some(pb::study_data::Source::Table(t)) = &mut one.source {
        for r in &mut t.rows {
            r.subject = "a".into();
        }
    }
    let e = refused("e ~ arm + (1 | subject)", one, 0).await;
    assert!(e.message().contains("has 1 level"), "{}", e.message());
    let mut nan = arm_trials();
    if let Some(pb::study_data::Source::Table(t)) = &mut nan.source {
        t.rows[3].value = f64::NAN;
    }
    let e = refused("e ~ arm + (1 | subject)", nan, 0).await;
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("finite"), "{}", e.message());
}

#[tokio::test]
async fn shapiro_wilk_inline_and_by_cell() {
    let svc = StatsService::default();
    let r = svc
        .shapiro_wilk(Request::new(pb::ShapiroWilkRequest {
            x: vec![1.2, 0.4, 2.9],
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    // R: shapiro.test(c(1.2, 0.4, 2.9)) gives W = 0.95859, p = 0.6086.
    assert!((r.tests[0].w - 0.958588957055215).abs() < 1e-12);
    assert!((r.tests[0].p - 0.6086156334703).abs() < 1e-10);
    let r = svc
        .shapiro_wilk(Request::new(pb::ShapiroWilkRequest {
            data: Some(arm_trials()),
            by: vec!["arm".into()],
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.tests.len(), 2);
    assert_eq!(
        (r.tests[0].levels[0].as_str(), r.tests[0].n),
        ("nonparetic", 15)
    );
    assert_eq!(r.tests[1].n, 14);
    let e = svc
        .shapiro_wilk(Request::new(pb::ShapiroWilkRequest {
            x: vec![1.0, 2.0],
            ..Default::default()
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(
        e.message().contains("between 3 and 5000"),
        "{}",
        e.message()
    );
}
