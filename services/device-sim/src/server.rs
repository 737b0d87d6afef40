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
            return Err(Error::invalid("conditions.side", "SIDE_UNSPECIFIED", "required"));
        }
        Err(_) => return Err(Error::invalid("conditions.side", c.side, "unknown side")),
    };
    let arm_role = match common::ArmRole::try_from(c.arm_role) {
        Ok(common::ArmRole::Unaffected) => ArmRole::Unaffected,
        Ok(common::ArmRole::Nonparetic) => ArmRole::Nonparetic,
        Ok(common::ArmRole::Paretic) => ArmRole::Paretic,
        Ok(common::ArmRole::Unspecified) => {
            return Err(Error::invalid("conditions.arm_role", "ARM_ROLE_UNSPECIFIED", "required"));
        }
        Err(_) => {
            return Err(Error::invalid("conditions.arm_role", c.arm_role, "unknown arm role"));
        }
    };
    // An unspecified ball motion means "moving": the studies' main condition (thesis §2.2).
    let ball = match common::BallMotion::try_from(c.ball) {
        Ok(common::BallMotion::Moving | common::BallMotion::Unspecified) => BallMotion::Moving,
        Ok(common::BallMotion::Still) => BallMotion::Still,
        Err(_) => return Err(Error::invalid("conditions.ball", c.ball, "unknown ball motion")),
    };
    let group = match common::Group::try_from(p.group) {
        Ok(common::Group::AbleBodied) => Group::AbleBodied,
        Ok(common::Group::Stroke) => Group::Stroke,
        Ok(common::Group::Unspecified) => {
            return Err(Error::invalid("participant.group", "GROUP_UNSPECIFIED", "required"));
        }
        Err(_) => return Err(Error::invalid("participant.group", p.group, "unknown group")),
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
        ParticipantSpec { group, ue_fma: p.ue_fma, seed: p.seed },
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
    let summary = (end >= total).then(|| pb::TrialSummary {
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
    pb::TrialChunk { header, samples: Some(samples), summary }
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
            n => usize::try_from(n).unwrap_or(MAX_CHUNK_SAMPLES).min(MAX_CHUNK_SAMPLES),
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
