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

use crate::calibration::{Calibration, Workspace};
use crate::participant::{HandForces, ReplayParticipant};
use crate::trial::{
    ArmRole, BallMotion, Conditions, Group, ParticipantSpec, Recording, Setup, Side, Summary,
    TaskKind, TrialSpec, TrialStatus,
};

/// Samples per chunk when the request leaves `chunk_samples` at 0.
pub const DEFAULT_CHUNK_SAMPLES: usize = 2000;
/// Largest chunk sent, whatever the request asks: 100 000 rows of 19 channels is about
/// 15 MB, well inside `dyad_kit::server::MAX_MESSAGE_BYTES`.
pub const MAX_CHUNK_SAMPLES: usize = 100_000;

/// Maps `TrialConditions` (at request field `field`) onto domain conditions; the group is
/// needed to check the arm role. Errors name the field path.
pub fn conditions_from_proto(
    c: Option<&common::TrialConditions>,
    field: &str,
) -> Result<Conditions, Error> {
    let c = c.ok_or_else(|| Error::invalid(field, "none", "required"))?;
    let f = |name: &str| format!("{field}.{name}");
    let task = match common::Task::try_from(c.task) {
        Ok(common::Task::BallInBowl) => TaskKind::BallInBowl,
        Ok(common::Task::NailAndHammer) => TaskKind::NailAndHammer,
        Ok(common::Task::ObjectHit) => TaskKind::ObjectHit,
        Ok(common::Task::OpenLoop) => TaskKind::OpenLoop,
        Ok(common::Task::Unspecified) => {
            return Err(Error::invalid(&f("task"), "TASK_UNSPECIFIED", "required"));
        }
        Err(_) => return Err(Error::invalid(&f("task"), c.task, "unknown task")),
    };
    let side = match common::Side::try_from(c.side) {
        Ok(common::Side::Left) => Side::Left,
        Ok(common::Side::Right) => Side::Right,
        Ok(common::Side::Unspecified) => {
            return Err(Error::invalid(&f("side"), "SIDE_UNSPECIFIED", "required"));
        }
        Err(_) => return Err(Error::invalid(&f("side"), c.side, "unknown side")),
    };
    let arm_role = match common::ArmRole::try_from(c.arm_role) {
        Ok(common::ArmRole::Unaffected) => ArmRole::Unaffected,
        Ok(common::ArmRole::Nonparetic) => ArmRole::Nonparetic,
        Ok(common::ArmRole::Paretic) => ArmRole::Paretic,
        Ok(common::ArmRole::Unspecified) => {
            return Err(Error::invalid(
                &f("arm_role"),
                "ARM_ROLE_UNSPECIFIED",
                "required",
            ));
        }
        Err(_) => {
            return Err(Error::invalid(
                &f("arm_role"),
                c.arm_role,
                "unknown arm role",
            ));
        }
    };
    // An unspecified ball motion means "moving": the studies' main condition (thesis ch. 2).
    let ball = match common::BallMotion::try_from(c.ball) {
        Ok(common::BallMotion::Moving | common::BallMotion::Unspecified) => BallMotion::Moving,
        Ok(common::BallMotion::Still) => BallMotion::Still,
        Err(_) => return Err(Error::invalid(&f("ball"), c.ball, "unknown ball motion")),
    };
    Ok(Conditions {
        task,
        resonance_hz: c.resonance_hz,
        haptics: c.haptics,
        ball,
        side,
        arm_role,
        loading_fraction: c.loading_fraction,
        duration_s: c.duration_s,
    })
}

fn group_from_proto(group: i32, field: &str) -> Result<Group, Error> {
    match common::Group::try_from(group) {
        Ok(common::Group::AbleBodied) => Ok(Group::AbleBodied),
        Ok(common::Group::Stroke) => Ok(Group::Stroke),
        Ok(common::Group::Unspecified) => {
            Err(Error::invalid(field, "GROUP_UNSPECIFIED", "required"))
        }
        Err(_) => Err(Error::invalid(field, group, "unknown group")),
    }
}

/// The group an arm role implies (a device in the loop has no simulated participant).
pub fn group_of_role(role: ArmRole) -> Group {
    match role {
        ArmRole::Unaffected => Group::AbleBodied,
        ArmRole::Paretic | ArmRole::Nonparetic => Group::Stroke,
    }
}

/// Maps a `RunTrialRequest` onto a validated [`TrialSpec`] (defaults filled in). Errors name
/// the request's field path.
pub fn trial_spec_from_request(req: &pb::RunTrialRequest) -> Result<TrialSpec, Error> {
    let conditions = conditions_from_proto(req.conditions.as_ref(), "conditions")?;
    let p = req
        .participant
        .as_ref()
        .ok_or_else(|| Error::invalid("participant", "none", "required"))?;
    let group = group_from_proto(p.group, "participant.group")?;
    TrialSpec::new(
        conditions,
        ParticipantSpec {
            group,
            ue_fma: p.ue_fma,
            seed: p.seed,
            person_seed: None,
        },
    )
    .validated()
}

/// A spec for a trial driven from outside (replay or Interact): the participant fields only
/// seed the task.
pub fn external_spec(
    conditions: Conditions,
    seed: u64,
    physics_rate_hz: f64,
) -> Result<TrialSpec, Error> {
    let group = group_of_role(conditions.arm_role);
    let mut spec = TrialSpec::new(
        conditions,
        ParticipantSpec {
            group,
            ue_fma: if group == Group::Stroke { 0 } else { 66 },
            seed,
            person_seed: None,
        },
    );
    if physics_rate_hz != 0.0 {
        spec.physics_rate_hz = physics_rate_hz;
    }
    spec.validated()
}

/// A calibration from protobuf, checked (errors name `field`'s subfields).
pub fn calibration_from_proto(c: &pb::Calibration, field: &str) -> Result<Calibration, Error> {
    for (name, v) in [
        ("arm_weight_n", c.arm_weight_n),
        ("max_abduction_force_n", c.max_abduction_force_n),
    ] {
        if !(v.is_finite() && (0.0..=500.0).contains(&v)) {
            return Err(Error::invalid(
                &format!("{field}.{name}"),
                v,
                "must be in [0, 500] N",
            ));
        }
    }
    dyad_kit::validate::all_finite(&format!("{field}.abduction_tries_n"), &c.abduction_tries_n)?;
    let w = c
        .workspace
        .as_ref()
        .ok_or_else(|| Error::invalid(&format!("{field}.workspace"), "none", "required"))?;
    let workspace = Workspace::from_parts(
        &format!("{field}.workspace"),
        w.cell_m,
        [w.origin_x_m, w.origin_y_m],
        w.nx,
        w.ny,
        w.covered.clone(),
    )?;
    Ok(Calibration {
        arm_weight_n: c.arm_weight_n,
        max_abduction_force_n: c.max_abduction_force_n,
        abduction_tries_n: c.abduction_tries_n.clone(),
        workspace,
    })
}

/// A calibration as protobuf.
pub fn calibration_to_proto(c: &Calibration) -> pb::Calibration {
    pb::Calibration {
        arm_weight_n: c.arm_weight_n,
        max_abduction_force_n: c.max_abduction_force_n,
        abduction_tries_n: c.abduction_tries_n.clone(),
        workspace: Some(pb::Workspace {
            cell_m: c.workspace.cell_m,
            origin_x_m: c.workspace.origin_m[0],
            origin_y_m: c.workspace.origin_m[1],
            nx: c.workspace.nx,
            ny: c.workspace.ny,
            covered: c.workspace.covered.clone(),
        }),
    }
}

/// The setup of an externally driven trial: from the given calibration, or uncalibrated.
pub fn setup_from_proto(
    spec: &TrialSpec,
    c: Option<&pb::Calibration>,
    field: &str,
) -> Result<Setup, Error> {
    Ok(match c {
        Some(c) => Setup::from_calibration(spec, calibration_from_proto(c, field)?),
        None => Setup::uncalibrated(spec),
    })
}

/// Replay forces from protobuf: equal lengths, finite, at least `needed` samples.
pub fn replay_from_proto(
    f: Option<&pb::ReplayForces>,
    needed: usize,
) -> Result<ReplayParticipant, Error> {
    let f = f.ok_or_else(|| Error::invalid("forces", "none", "required"))?;
    let n = f.fx.len();
    for (name, v) in [
        ("forces.fx", &f.fx),
        ("forces.fy", &f.fy),
        ("forces.fz", &f.fz),
    ] {
        if v.len() != n {
            return Err(Error::invalid(
                name,
                format!("{} samples", v.len()),
                &format!("must have as many samples as forces.fx ({n})"),
            ));
        }
        dyad_kit::validate::all_finite(name, v)?;
    }
    for (name, v) in [
        ("forces.other_fx", &f.other_fx),
        ("forces.other_fy", &f.other_fy),
    ] {
        if !v.is_empty() && v.len() != n {
            return Err(Error::invalid(
                name,
                format!("{} samples", v.len()),
                &format!("must be empty or have {n} samples"),
            ));
        }
        dyad_kit::validate::all_finite(name, v)?;
    }
    if n < needed {
        return Err(Error::invalid(
            "forces.fx",
            format!("{n} samples"),
            &format!("the trial needs {needed}"),
        ));
    }
    let at = |v: &Vec<f64>, k: usize| v.get(k).copied().unwrap_or(0.0);
    Ok(ReplayParticipant::new(
        (0..n)
            .map(|k| HandForces {
                primary: [f.fx[k], f.fy[k], f.fz[k]],
                other: [at(&f.other_fx, k), at(&f.other_fy, k)],
            })
            .collect(),
    ))
}

fn task_to_proto(t: TaskKind) -> common::Task {
    match t {
        TaskKind::BallInBowl => common::Task::BallInBowl,
        TaskKind::NailAndHammer => common::Task::NailAndHammer,
        TaskKind::ObjectHit => common::Task::ObjectHit,
        TaskKind::OpenLoop => common::Task::OpenLoop,
    }
}

/// A summary as protobuf.
pub fn summary_to_proto(s: &Summary) -> pb::TrialSummary {
    pb::TrialSummary {
        task_score: s.score,
        lifted_s: s.lifted_s,
        green_s: s.green_s,
        status: match s.status {
            TrialStatus::Complete => pb::TrialStatus::Complete,
            TrialStatus::Aborted => pb::TrialStatus::Aborted,
        } as i32,
        samples: s.samples as u64,
        total_samples: s.total_samples as u64,
        missed_inputs: s.missed_inputs,
        late_inputs: s.late_inputs,
        abort_reason: s.abort_reason.clone().unwrap_or_default(),
        period_jitter_p99_s: 0.0,
        period_jitter_max_s: 0.0,
    }
}

/// A header as protobuf.
pub fn header_to_proto(spec: &TrialSpec, total: usize, config_json: &str) -> pb::TrialHeader {
    pb::TrialHeader {
        conditions: Some(conditions_to_proto(&spec.conditions)),
        sample_rate_hz: spec.sample_rate_hz(),
        physics_rate_hz: spec.physics_rate_hz,
        total_samples: total as u64,
        config_json: config_json.to_string(),
        simulator_version: crate::SIMULATOR_VERSION.to_string(),
    }
}

/// The conditions a spec runs, as protobuf (for the header's echo).
pub fn conditions_to_proto(c: &Conditions) -> common::TrialConditions {
    common::TrialConditions {
        task: task_to_proto(c.task) as i32,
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
    let header = (index == 0).then(|| header_to_proto(&rec.spec, total, &rec.config_json));
    let summary = (end >= total).then(|| summary_to_proto(&rec.summary));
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

pub(crate) type BoxStream<T> = Pin<Box<dyn Stream<Item = Result<T, Status>> + Send + 'static>>;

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
        let chunk_samples = chunk_size(req.chunk_samples);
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
        Ok(stream_recording(rec, chunk_samples))
    }

    type RunReplayStream = BoxStream<pb::TrialChunk>;

    async fn run_replay(
        &self,
        req: Request<pb::RunReplayRequest>,
    ) -> Result<Response<Self::RunReplayStream>, Status> {
        let req = req.into_inner();
        let conditions = conditions_from_proto(req.conditions.as_ref(), "conditions")?;
        let spec = external_spec(conditions, req.seed, 0.0)?;
        let setup = setup_from_proto(&spec, req.calibration.as_ref(), "calibration")?;
        let mut replay = replay_from_proto(req.forces.as_ref(), spec.total_samples())?;
        let chunk_samples = chunk_size(req.chunk_samples);
        let rec =
            tokio::task::spawn_blocking(move || crate::trial::run_with(&spec, setup, &mut replay))
                .await
                .map_err(Error::internal)??;
        tracing::info!(
            samples = rec.len(),
            task = rec.spec.conditions.task.name(),
            "trial replayed"
        );
        Ok(stream_recording(rec, chunk_samples))
    }

    async fn interact(
        &self,
        req: Request<Streaming<pb::InteractInput>>,
    ) -> Result<Response<Self::InteractStream>, Status> {
        crate::interact::start(req.into_inner()).await
    }

    async fn calibrate(
        &self,
        req: Request<pb::CalibrateRequest>,
    ) -> Result<Response<pb::Calibration>, Status> {
        let req = req.into_inner();
        let p = req
            .participant
            .as_ref()
            .ok_or_else(|| Error::invalid("participant", "none", "required"))?;
        let group = group_from_proto(p.group, "participant.group")?;
        let arm_role = match common::ArmRole::try_from(req.arm_role) {
            Ok(common::ArmRole::Unaffected) => ArmRole::Unaffected,
            Ok(common::ArmRole::Nonparetic) => ArmRole::Nonparetic,
            Ok(common::ArmRole::Paretic) => ArmRole::Paretic,
            _ => {
                return Err(Error::invalid(
                    "arm_role",
                    req.arm_role,
                    "required: unaffected, nonparetic or paretic",
                )
                .into());
            }
        };
        if p.ue_fma > crate::trial::MAX_UE_FMA {
            return Err(Error::invalid("participant.ue_fma", p.ue_fma, "must be 0-66").into());
        }
        if group_of_role(arm_role) != group {
            return Err(Error::invalid(
                "arm_role",
                crate::trial::role_name(arm_role),
                "does not fit the participant's group",
            )
            .into());
        }
        let traits = if req.person_seed == 0 {
            crate::human::PersonTraits::typical()
        } else {
            crate::human::PersonTraits::drawn(req.person_seed)
        };
        let arm = crate::human::ArmParams::derive(&crate::human::Profile {
            group,
            ue_fma: p.ue_fma,
            arm_role,
            loading_fraction: 0.0,
            traits,
        });
        let seed = p.seed;
        let c = tokio::task::spawn_blocking(move || {
            crate::calibration::calibrate_simulated(&arm, seed)
        })
        .await
        .map_err(Error::internal)?;
        Ok(Response::new(calibration_to_proto(&c)))
    }
}

/// Samples per chunk for a request's `chunk_samples` (0 = default, capped).
fn chunk_size(n: u32) -> usize {
    match n {
        0 => DEFAULT_CHUNK_SAMPLES,
        n => usize::try_from(n)
            .unwrap_or(MAX_CHUNK_SAMPLES)
            .min(MAX_CHUNK_SAMPLES),
    }
}

/// A recording as a stream of chunks.
fn stream_recording(rec: Recording, chunk_samples: usize) -> Response<BoxStream<pb::TrialChunk>> {
    let n = chunk_count(rec.len(), chunk_samples);
    let chunks = (0..n).map(move |i| Ok(chunk(&rec, i, chunk_samples)));
    Response::new(Box::pin(futures_util::stream::iter(chunks)))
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
}
