//! The assessment service over real gRPC on 127.0.0.1:0, with a real records service (SQLite
//! in a temporary directory) for scoring stored trials by id.

use std::net::SocketAddr;

use dyad_kit::auth::{Caller, Role};
use dyad_proto::assessment::v1 as pb;
use dyad_proto::common::v1 as common;
use dyad_proto::records::v1 as rpb;
use pb::score_trial_request::Source;
use tokio::sync::oneshot;
use tonic::Code;

fn sine(f: f64, fs: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| (2.0 * std::f64::consts::PI * f * i as f64 / fs).sin())
        .collect()
}

fn series(fs: f64, fx: Vec<f64>) -> common::TimeSeries {
    let fy = fx.iter().map(|v| 0.5 * v).collect();
    let c = |name: &str, values| common::Channel {
        name: name.into(),
        unit: "N".into(),
        values,
    };
    common::TimeSeries {
        sample_rate_hz: fs,
        start_time_s: 0.0,
        channels: vec![c("fx", fx), c("fy", fy)],
    }
}

fn inline(fs: f64, fx: Vec<f64>, f0: f64) -> pb::ScoreTrialRequest {
    pb::ScoreTrialRequest {
        source: Some(Source::Series(series(fs, fx))),
        task_frequency_hz: f0,
        window_hz: 0.4,
        ..Default::default()
    }
}

fn clinician() -> Caller {
    Caller {
        actor: "test-clinician".into(),
        role: Role::Clinician,
    }
}

struct Running {
    assessment: SocketAddr,
    records: SocketAddr,
    stops: Vec<oneshot::Sender<()>>,
    _dir: tempfile::TempDir,
}

async fn start() -> Running {
    let dir = tempfile::tempdir().unwrap();
    let limits = dyad_kit::server::Limits::default();
    let rl = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let records = rl.local_addr().unwrap();
    let (s1, r1) = oneshot::channel::<()>();
    let db = dir.path().join("records.db");
    let l2 = limits.clone();
    tokio::spawn(async move {
        dyad_records::server::serve(rl, &db, &l2, async {
            let _ = r1.await;
        })
        .await
    });
    let al = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let assessment = al.local_addr().unwrap();
    let (s2, r2) = oneshot::channel::<()>();
    let cfg = dyad_assessment::Config {
        records_addr: Some(records),
    };
    tokio::spawn(async move {
        dyad_assessment::serve(al, &cfg, &limits, async {
            let _ = r2.await;
        })
        .await
    });
    Running {
        assessment,
        records,
        stops: vec![s1, s2],
        _dir: dir,
    }
}

async fn connect<T>(addr: SocketAddr, make: impl Fn(tonic::transport::Channel) -> T) -> T {
    // The servers are spawned: retry the first connection briefly until they listen.
    for _ in 0..200 {
        if let Ok(ch) = tonic::transport::Channel::from_shared(format!("http://{addr}"))
            .unwrap()
            .connect()
            .await
        {
            return make(ch);
        }
        tokio::task::yield_now().await;
    }
    panic!("cannot connect to {addr}");
}

#[tokio::test]
async fn scores_inline_and_stored_trials_streams_and_renders() {
    let r = start().await;
    let mut a = connect(r.assessment, |c| {
        pb::assessment_client::AssessmentClient::new(c).max_decoding_message_size(64 << 20)
    })
    .await;
    let mut rec = connect(r.records, rpb::records_client::RecordsClient::new).await;

    // Inline, both methods.
    for m in [pb::Method::Standard, pb::Method::Dynamictasks] {
        let mut req = inline(20.0, sine(1.5, 20.0, 600), 1.5);
        req.method = m as i32;
        let s = a.score_trial(req).await.unwrap().into_inner();
        assert!(
            s.energy_at_resonance > 0.99,
            "{m:?}: {}",
            s.energy_at_resonance
        );
        assert_eq!(s.energy_at_frequency.len(), 4);
        assert_eq!(s.average_amplitude.len(), 14);
        assert!(!s.code_version.is_empty());
    }

    // A stored trial, by id, on behalf of the caller; its conditions give the resonance.
    let c = clinician();
    rec.create_participant(c.request(rpb::Participant {
        participant_id: "p1".into(),
        code: "S01".into(),
        group: common::Group::AbleBodied as i32,
        ..Default::default()
    }))
    .await
    .unwrap();
    rec.create_session(c.request(rpb::Session {
        session_id: "s1".into(),
        participant_id: "p1".into(),
        protocol: "validation".into(),
        ..Default::default()
    }))
    .await
    .unwrap();
    rec.store_trial(c.request(rpb::Trial {
        trial_id: "t1".into(),
        session_id: "s1".into(),
        conditions: Some(common::TrialConditions {
            task: common::Task::BallInBowl as i32,
            resonance_hz: 2.5,
            ball: common::BallMotion::Moving as i32,
            side: common::Side::Left as i32,
            arm_role: common::ArmRole::Unaffected as i32,
            ..Default::default()
        }),
        status: "completed".into(),
        series: Some(series(20.0, sine(2.5, 20.0, 600))),
        ..Default::default()
    }))
    .await
    .unwrap();
    let by_id = |id: &str| pb::ScoreTrialRequest {
        source: Some(Source::TrialId(id.into())),
        window_hz: 0.6,
        ..Default::default()
    };
    let s = a
        .score_trial(c.request(by_id("t1")))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(s.trial_id, "t1");
    assert_eq!(s.task_frequency_hz, 2.5);
    assert!((s.energy_at_resonance - 1.0).abs() < 1e-9);
    let p: serde_json::Value = serde_json::from_str(&s.parameters_json).unwrap();
    assert_eq!(p["trial_id"], "t1");
    // Records' NOT_FOUND is passed on; no caller identity is UNAUTHENTICATED.
    let e = a.score_trial(c.request(by_id("nope"))).await.unwrap_err();
    assert_eq!(e.code(), Code::NotFound, "{e:?}");
    assert!(e.message().contains("nope"), "{}", e.message());
    let e = a.score_trial(by_id("t1")).await.unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);

    // Bad input over the wire.
    let mut bad = inline(20.0, sine(1.0, 20.0, 600), 1.0);
    bad.window_hz = 5.0;
    let e = a.score_trial(bad).await.unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("window_hz = 5"), "{}", e.message());
    let mut bad = inline(20.0, sine(1.0, 20.0, 600), 1.0);
    bad.method = 7;
    let e = a.score_trial(bad).await.unwrap_err();
    assert!(e.message().starts_with("method = 7"), "{}", e.message());

    // A stream: replies in order, a bad trial answered with its own error, the stream goes on.
    let mut reqs = Vec::new();
    for i in 0..700 {
        let mut q = if i == 3 {
            inline(0.0, sine(1.0, 20.0, 600), 1.0)
        } else {
            inline(20.0, sine(1.0, 20.0, 600), 1.0)
        };
        q.request_id = format!("r{i}");
        q.omit_spectrum = i % 2 == 0;
        reqs.push(q);
    }
    let mut stored = by_id("t1");
    stored.request_id = "stored".into();
    reqs.push(stored);
    let n = reqs.len();
    let mut replies = a
        .score_trials(c.request(futures_util::stream::iter(reqs)))
        .await
        .unwrap()
        .into_inner();
    let mut got = 0;
    while let Some(m) = replies.message().await.unwrap() {
        assert_eq!(m.index, got as u64);
        match m.result.unwrap() {
            pb::score_trials_response::Result::Score(s) => {
                assert_ne!(got, 3);
                assert_eq!(s.request_id, m.request_id);
                if got == n - 1 {
                    assert_eq!(s.trial_id, "t1");
                } else {
                    assert_eq!(s.spectrum.is_none(), got % 2 == 0);
                    assert!(s.energy_at_resonance > 0.99);
                }
            }
            pb::score_trials_response::Result::Error(e) => {
                assert_eq!(got, 3);
                assert_eq!(e.code, Code::InvalidArgument as i32);
                assert!(
                    e.message.starts_with("series.sample_rate_hz = 0"),
                    "{}",
                    e.message
                );
            }
        }
        got += 1;
    }
    assert_eq!(got, n);

    // Plots: given spectra and a stored trial.
    let out = a
        .render_spectrum(c.request(pb::RenderSpectrumRequest {
            spectra: vec![pb::LabeledSpectrum {
                label: "inline".into(),
                spectrum: s.spectrum.clone(),
            }],
            trials: vec![by_id("t1")],
            task_frequency_hz: 2.5,
            window_hz: 0.6,
            title: "t1".into(),
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner();
    assert!(out.svg.contains("</svg>"));
    assert_eq!(&out.png[1..4], b"PNG");
    let e = a
        .render_spectrum(pb::RenderSpectrumRequest {
            spectra: vec![pb::LabeledSpectrum::default()],
            width: 10,
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    assert!(e.message().starts_with("width = 10"), "{}", e.message());

    for s in r.stops {
        let _ = s.send(());
    }
}
