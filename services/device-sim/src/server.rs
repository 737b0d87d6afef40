//! The gRPC face of the simulator (`dyad.device.v1.DeviceSimulator`): maps protobuf requests
//! onto [`TrialSpec`], runs the trial off the async runtime and streams the recording back.

use std::future::Future;
use std::pin::Pin;

use dyad_kit::Error;
use dyad_kit::server::Limits;
use dyad_proto::common::v1 as common;
use dyad_proto::device::v1 as pb;
use futures_util::Stream;
use tokio::net::TcpListener;
use tonic::{Request, Response, Status, Streaming};

use crate::trial::{
    ArmRole, BallMotion, Conditions, Group, ParticipantSpec, Recording, Side, TrialSpec,
};

/// Samples per chunk when the request leaves `chunk_samples` at 0.
pub const DEFAULT_CHUNK_SAMPLES: usize = 2000;
/// Largest chunk sent, whatever the request asks: 100 000 rows of 19 channels is about
/// 15 MB, well inside `dyad_kit::server::MAX_MESSAGE_BYTES`.
pub const MAX_CHUNK_SAMPLES: usize = 100_000;

const INTERACT_NOT_BUILT: &str =
    "interact (device in the loop) is not built yet; see the device-simulator issue";

/// Maps a `RunTrialRequest` onto a validated [`TrialSpec`] (defaults filled in). Errors name
/// the request's field path; tasks other than ball-in-bowl are UNIMPLEMENTED.
pub fn trial_spec_from_request(req: &pb::RunTrialRequest) -> Result<TrialSpec, Error> {
    let c = req
        .conditions
        .as_ref()
        .ok_or_else(|| Error::invalid("conditions", "none", "required"))?;
    match common::Task::try_from(c.task) {
        Ok(common::Task::BallInBowl) => {}
        Ok(common::Task::Unspecified) => {
            return Err(Error::invalid(
                "conditions.task",
                "TASK_UNSPECIFIED",
                "required (TASK_BALL_IN_BOWL is built)",
            ));
        }
        Ok(other) => {
            return Err(Error::Unimplemented(format!(
                "conditions.task = {}: task {} is not built yet; only TASK_BALL_IN_BOWL is",
                other.as_str_name(),
                task_label(other),
            )));
        }
        Err(_) => return Err(Error::invalid("conditions.task", c.task, "unknown task")),
    }
    let p = req
        .participant
        .as_ref()
        .ok_or_else(|| Error::invalid("participant", "none", "required"))?;
    let side = match common::Side::try_from(c.side) {
        Ok(common::Side::Left) => Side::Left,
        Ok(common::Side::Right) => Side::Right,
        Ok(common::Side::Unspecified) => {
            return Err(Error::invalid(
                "conditions.side",
                "SIDE_UNSPECIFIED",
                "required",
            ));
        }
        Err(_) => return Err(Error::invalid("conditions.side", c.side, "unknown side")),
    };
    let arm_role = match common::ArmRole::try_from(c.arm_role) {
        Ok(common::ArmRole::Unaffected) => ArmRole::Unaffected,
        Ok(common::ArmRole::Nonparetic) => ArmRole::Nonparetic,
        Ok(common::ArmRole::Paretic) => ArmRole::Paretic,
        Ok(common::ArmRole::Unspecified) => {
            return Err(Error::invalid(
                "conditions.arm_role",
                "ARM_ROLE_UNSPECIFIED",
                "required",
            ));
        }
        Err(_) => {
            return Err(Error::invalid(
                "conditions.arm_role",
                c.arm_role,
                "unknown arm role",
            ));
        }
    };
    // An unspecified ball motion means "moving": the studies' main condition (thesis ch. 2).
    let ball = match common::BallMotion::try_from(c.ball) {
        Ok(common::BallMotion::Moving | common::BallMotion::Unspecified) => BallMotion::Moving,
        Ok(common::BallMotion::Still) => BallMotion::Still,
        Err(_) => {
            return Err(Error::invalid(
                "conditions.ball",
                c.ball,
                "unknown ball motion",
            ));
        }
    };
    let group = match common::Group::try_from(p.group) {
        Ok(common::Group::AbleBodied) => Group::AbleBodied,
        Ok(common::Group::Stroke) => Group::Stroke,
        Ok(common::Group::Unspecified) => {
            return Err(Error::invalid(
                "participant.group",
                "GROUP_UNSPECIFIED",
                "required",
            ));
        }
        Err(_) => {
            return Err(Error::invalid(
                "participant.group",
                p.group,
                "unknown group",
            ));
        }
    };
    TrialSpec::new(
        Conditions {
            resonance_hz: c.resonance_hz,
            haptics: c.haptics,
            ball,
            side,
            arm_role,
            loading_fraction: c.loading_fraction,
            duration_s: c.duration_s,
        },
        ParticipantSpec {
            group,
            ue_fma: p.ue_fma,
            seed: p.seed,
        },
    )
    .validated()
}

fn task_label(t: common::Task) -> &'static str {
    match t {
        common::Task::Unspecified => "unspecified",
        common::Task::BallInBowl => "ball-in-bowl",
        common::Task::NailAndHammer => "nail-and-hammer",
        common::Task::ObjectHit => "object-hit",
        common::Task::OpenLoop => "open-loop",
    }
}

/// The conditions a spec runs, as protobuf (for the header's echo).
pub fn conditions_to_proto(c: &Conditions) -> common::TrialConditions {
    common::TrialConditions {
        task: common::Task::BallInBowl as i32,
        resonance_hz: c.resonance_hz,
        haptics: c.haptics,
        ball: match c.ball {
            BallMotion::Moving => common::BallMotion::Moving,
            BallMotion::Still => common::BallMotion::Still,
        } as i32,
        side: match c.side {
            Side::Left => common::Side::Left,
            Side::Right => common::Side::Right,
        } as i32,
        arm_role: match c.arm_role {
            ArmRole::Unaffected => common::ArmRole::Unaffected,
            ArmRole::Nonparetic => common::ArmRole::Nonparetic,
            ArmRole::Paretic => common::ArmRole::Paretic,
        } as i32,
        loading_fraction: c.loading_fraction,
        duration_s: c.duration_s,
    }
}

/// Chunk `index` of `rec` cut into slices of `chunk_samples` rows: the first carries the
/// header, the last the summary (one chunk may carry both).
fn chunk(rec: &Recording, index: usize, chunk_samples: usize) -> pb::TrialChunk {
    let total = rec.len();
    let start = index * chunk_samples;
    let end = (start + chunk_samples).min(total);
    let header = (index == 0).then(|| pb::TrialHeader {
        conditions: Some(conditions_to_proto(&rec.spec.conditions)),
        sample_rate_hz: rec.sample_rate_hz,
        physics_rate_hz: rec.physics_rate_hz,
        total_samples: total as u64,
        config_json: rec.config_json.clone(),
        simulator_version: crate::SIMULATOR_VERSION.to_string(),
    });
    let summary = (end >= total).then_some(pb::TrialSummary {
        score: rec.summary.score,
        lifted_s: rec.summary.lifted_s,
        green_s: rec.summary.green_s,
    });
    let samples = common::TimeSeries {
        sample_rate_hz: rec.sample_rate_hz,
        start_time_s: start as f64 / rec.sample_rate_hz,
        channels: rec
            .channels
            .iter()
            .map(|c| common::Channel {
                name: c.name.to_string(),
                unit: c.unit.to_string(),
                values: c.values.get(start..end).unwrap_or_default().to_vec(),
            })
            .collect(),
    };
    pb::TrialChunk {
        header,
        samples: Some(samples),
        summary,
    }
}

/// Number of chunks a recording of `total` samples is streamed in (at least one, so the
/// header and summary always arrive).
fn chunk_count(total: usize, chunk_samples: usize) -> usize {
    total.div_ceil(chunk_samples).max(1)
}

type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

/// The gRPC service; stateless (every trial is self-contained).
#[derive(Debug, Default, Clone)]
pub struct Service;

#[tonic::async_trait]
impl pb::device_simulator_server::DeviceSimulator for Service {
    type RunTrialStream = BoxStream<pb::TrialChunk>;
    type InteractStream = BoxStream<pb::InteractOutput>;

    async fn run_trial(
        &self,
        req: Request<pb::RunTrialRequest>,
    ) -> Result<Response<Self::RunTrialStream>, Status> {
        let req = req.into_inner();
        let spec = trial_spec_from_request(&req)?;
        let chunk_samples = match req.chunk_samples {
            0 => DEFAULT_CHUNK_SAMPLES,
            n => usize::try_from(n)
                .unwrap_or(MAX_CHUNK_SAMPLES)
                .min(MAX_CHUNK_SAMPLES),
        };
        // A trial is CPU-bound (up to 600 s at 20 kHz): keep it off the async workers.
        let rec = tokio::task::spawn_blocking(move || crate::trial::run_trial(&spec))
            .await
            .map_err(Error::internal)??;
        tracing::info!(
            samples = rec.len(),
            score = rec.summary.score,
            resonance_hz = rec.spec.conditions.resonance_hz,
            seed = rec.spec.participant.seed,
            "trial simulated"
        );
        let n = chunk_count(rec.len(), chunk_samples);
        let chunks = (0..n).map(move |i| Ok(chunk(&rec, i, chunk_samples)));
        Ok(Response::new(Box::pin(futures_util::stream::iter(chunks))))
    }

    async fn interact(
        &self,
        _req: Request<Streaming<pb::InteractInput>>,
    ) -> Result<Response<Self::InteractStream>, Status> {
        Err(Error::Unimplemented(INTERACT_NOT_BUILT.to_string()).into())
    }
}

/// Serves the device simulator on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let svc = pb::device_simulator_server::DeviceSimulatorServer::new(Service)
        .max_decoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES);
    dyad_kit::server::serve(
        listener,
        dyad_proto::service_names::DEVICE,
        tonic::service::Routes::new(svc),
        limits,
        shutdown,
    )
    .await
}

#[cfg(test)]
mod tests {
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
        let summary = chunks[2].summary.unwrap();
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
        assert_eq!(summary.score, rec.summary.score);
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
        for task in [
            common::Task::NailAndHammer,
            common::Task::ObjectHit,
            common::Task::OpenLoop,
        ] {
            let mut req = request(1.0, 0);
            if let Some(c) = req.conditions.as_mut() {
                c.task = task as i32;
            }
            let e = collect(req).await.unwrap_err();
            assert_eq!(e.code(), tonic::Code::Unimplemented);
            assert!(e.message().contains("not built yet"), "{}", e.message());
            assert!(
                e.message().starts_with("conditions.task = "),
                "{}",
                e.message()
            );
        }
    }

    #[tokio::test]
    async fn serves_over_loopback_and_interact_is_unimplemented() {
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
        let e = client
            .interact(futures_util::stream::empty())
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unimplemented);
        assert!(e.message().contains("not built yet"), "{}", e.message());
        let _ = stop.send(());
        server.await.unwrap().unwrap();
    }
}
