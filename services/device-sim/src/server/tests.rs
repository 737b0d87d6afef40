//! The service's calls end to end in process, and once over loopback.

use dyad_proto::common::v1 as common;

use super::*;
use futures_util::StreamExt;
use pb::device_simulator_server::DeviceSimulator as _;

fn request(f0: f64, chunk_samples: u32) -> pb::RunTrialRequest {
    pb::RunTrialRequest {
        conditions: Some(common::TrialConditions {
            task: common::Task::BallInBowl as i32,
            resonance_hz: f0,
            haptics: true,
            ball: common::BallMotion::Unspecified as i32,
            side: common::Side::Left as i32,
            arm_role: common::ArmRole::Paretic as i32,
            loading_fraction: 0.35,
            duration_s: 0.0,
        }),
        participant: Some(pb::SimulatedParticipant {
            group: common::Group::Stroke as i32,
            ue_fma: 30,
            seed: 17,
        }),
        chunk_samples,
        assist: None,
    }
}

async fn collect(req: pb::RunTrialRequest) -> Result<Vec<pb::TrialChunk>, Status> {
    let stream = Service.run_trial(Request::new(req)).await?.into_inner();
    stream.collect::<Vec<_>>().await.into_iter().collect()
}

#[tokio::test]
async fn run_trial_streams_header_slices_and_summary() {
    let chunks = collect(request(1.5, 250)).await.unwrap();
    assert_eq!(chunks.len(), 3, "600 samples in slices of 250");
    let header = chunks[0].header.clone().unwrap();
    assert!(chunks[1..].iter().all(|c| c.header.is_none()));
    assert!(chunks[..2].iter().all(|c| c.summary.is_none()));
    let summary = chunks[2].summary.clone().unwrap();
    assert_eq!(header.total_samples, 600);
    assert_eq!(header.sample_rate_hz, 20.0);
    assert_eq!(header.physics_rate_hz, 1000.0);
    assert_eq!(header.simulator_version, crate::SIMULATOR_VERSION);
    let c = header.conditions.unwrap();
    assert_eq!(c.duration_s, 30.0, "default filled in");
    assert_eq!(
        c.ball,
        common::BallMotion::Moving as i32,
        "unspecified means moving"
    );
    assert_eq!(c.task, common::Task::BallInBowl as i32);
    assert_eq!(c.loading_fraction, 0.35);
    let config: serde_json::Value = serde_json::from_str(&header.config_json).unwrap();
    assert_eq!(config["seed"], 17);

    let mut lengths = Vec::new();
    let mut fx = Vec::new();
    for (i, chunk) in chunks.iter().enumerate() {
        let s = chunk.samples.as_ref().unwrap();
        assert_eq!(s.sample_rate_hz, 20.0);
        assert_eq!(s.start_time_s, (i * 250) as f64 / 20.0);
        let names: Vec<&str> = s.channels.iter().map(|c| c.name.as_str()).collect();
        let expected: Vec<&str> = crate::CHANNELS.iter().map(|(n, _)| *n).collect();
        assert_eq!(names, expected);
        let n = s.channels[0].values.len();
        assert!(s.channels.iter().all(|c| c.values.len() == n));
        assert_eq!(
            s.channels[0].values[0], s.start_time_s,
            "t starts the slice"
        );
        lengths.push(n);
        fx.extend_from_slice(&s.channels[4].values);
    }
    assert_eq!(lengths, [250, 250, 100]);

    // The stream carries exactly what the domain function produces.
    let spec = trial_spec_from_request(&request(1.5, 250)).unwrap();
    let rec = crate::run_trial(&spec).unwrap();
    assert_eq!(fx, rec.channel("fx").unwrap());
    assert_eq!(summary.task_score, rec.summary.score);
    assert_eq!(summary.lifted_s, rec.summary.lifted_s);
    assert_eq!(summary.green_s, rec.summary.green_s);
    assert_eq!(header.config_json, rec.config_json);
}

#[tokio::test]
async fn one_chunk_can_carry_header_and_summary() {
    let chunks = collect(request(1.0, 0)).await.unwrap();
    assert_eq!(chunks.len(), 1, "600 samples fit the default 2000");
    assert!(chunks[0].header.is_some() && chunks[0].summary.is_some());
    let chunks = collect(request(1.0, u32::MAX)).await.unwrap();
    assert_eq!(chunks.len(), 1, "huge chunk sizes are capped, not refused");
}

#[tokio::test]
async fn bad_requests_are_refused_with_the_field() {
    type Edit = Box<dyn Fn(&mut pb::RunTrialRequest)>;
    let cases: Vec<(Edit, tonic::Code, &str)> = vec![
        (
            Box::new(|r| r.conditions = None),
            tonic::Code::InvalidArgument,
            "conditions = ",
        ),
        (
            Box::new(|r| r.participant = None),
            tonic::Code::InvalidArgument,
            "participant = ",
        ),
        (
            Box::new(|r| r.conditions.as_mut().map_or((), |c| c.task = 0)),
            tonic::Code::InvalidArgument,
            "conditions.task = TASK_UNSPECIFIED",
        ),
        (
            Box::new(|r| r.conditions.as_mut().map_or((), |c| c.task = 42)),
            tonic::Code::InvalidArgument,
            "conditions.task = 42",
        ),
        (
            Box::new(|r| r.conditions.as_mut().map_or((), |c| c.side = 0)),
            tonic::Code::InvalidArgument,
            "conditions.side = SIDE_UNSPECIFIED",
        ),
        (
            Box::new(|r| r.conditions.as_mut().map_or((), |c| c.arm_role = 0)),
            tonic::Code::InvalidArgument,
            "conditions.arm_role = ARM_ROLE_UNSPECIFIED",
        ),
        (
            Box::new(|r| r.conditions.as_mut().map_or((), |c| c.ball = 9)),
            tonic::Code::InvalidArgument,
            "conditions.ball = 9",
        ),
        (
            Box::new(|r| r.participant.as_mut().map_or((), |p| p.group = 0)),
            tonic::Code::InvalidArgument,
            "participant.group = GROUP_UNSPECIFIED",
        ),
        (
            Box::new(|r| r.participant.as_mut().map_or((), |p| p.ue_fma = 67)),
            tonic::Code::InvalidArgument,
            "participant.ue_fma = 67",
        ),
        (
            Box::new(|r| r.conditions.as_mut().map_or((), |c| c.resonance_hz = 5.0)),
            tonic::Code::InvalidArgument,
            "conditions.resonance_hz = 5: must be in (0, 4] Hz",
        ),
        (
            Box::new(|r| r.conditions.as_mut().map_or((), |c| c.duration_s = 601.0)),
            tonic::Code::InvalidArgument,
            "conditions.duration_s = 601",
        ),
        (
            Box::new(|r| {
                r.conditions
                    .as_mut()
                    .map_or((), |c| c.loading_fraction = 1.0)
            }),
            tonic::Code::InvalidArgument,
            "conditions.loading_fraction = 1",
        ),
    ];
    for (edit, code, prefix) in cases {
        let mut req = request(1.0, 0);
        edit(&mut req);
        let e = collect(req).await.unwrap_err();
        assert_eq!(e.code(), code, "{prefix}: {}", e.message());
        assert!(e.message().starts_with(prefix), "{prefix}: {}", e.message());
    }
}

#[tokio::test]
async fn every_task_runs_with_its_own_rate_and_channels() {
    for (task, rate, samples, own) in [
        (common::Task::NailAndHammer, 50.0, 1000, "nail_angle_deg"),
        (common::Task::OpenLoop, 100.0, 3000, "effort"),
        (common::Task::ObjectHit, 200.0, 24000, "other_fx"),
    ] {
        let mut req = request(1.0, 0);
        if let Some(c) = req.conditions.as_mut() {
            c.task = task as i32;
        }
        let chunks = collect(req).await.unwrap();
        let header = chunks[0].header.clone().unwrap();
        assert_eq!(header.sample_rate_hz, rate);
        assert_eq!(header.total_samples, samples);
        assert_eq!(header.conditions.unwrap().task, task as i32);
        let names: Vec<&str> = chunks[0]
            .samples
            .as_ref()
            .unwrap()
            .channels
            .iter()
            .map(|c| c.name.as_str())
            .collect();
        assert!(names.contains(&own), "{names:?}");
        assert_eq!(&names[..6], ["t", "x", "y", "z", "fx", "fy"]);
        assert_eq!(&names[names.len() - 2..], ["lifted", "green"]);
        let summary = chunks.last().unwrap().summary.clone().unwrap();
        assert_eq!(summary.status, pb::TrialStatus::Complete as i32);
        assert_eq!(summary.samples, samples);
    }
}

#[tokio::test]
async fn serves_over_loopback() {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(async move {
        serve(listener, &Limits::default(), async {
            let _ = stopped.await;
        })
        .await
    });
    let mut client =
        pb::device_simulator_client::DeviceSimulatorClient::connect(format!("http://{addr}"))
            .await
            .unwrap();
    let mut stream = client
        .run_trial(request(2.5, 100))
        .await
        .unwrap()
        .into_inner();
    let mut samples = 0;
    let mut summary = None;
    while let Some(chunk) = stream.message().await.unwrap() {
        samples += chunk.samples.map_or(0, |s| s.channels[0].values.len());
        summary = chunk.summary.or(summary);
    }
    assert_eq!(samples, 600);
    assert!(summary.is_some());
    let cal = client
        .calibrate(pb::CalibrateRequest {
            participant: Some(pb::SimulatedParticipant {
                group: common::Group::Stroke as i32,
                ue_fma: 30,
                seed: 3,
            }),
            arm_role: common::ArmRole::Paretic as i32,
            person_seed: 0,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(cal.abduction_tries_n.len(), 3);
    assert!(cal.max_abduction_force_n > 10.0);
    assert!(!cal.workspace.unwrap().covered.is_empty());
    let _ = stop.send(());
    server.await.unwrap().unwrap();
}
