//! The gRPC face of the simulator (`dyad.device.v1.DeviceSimulator`): maps protobuf requests
//! onto [`TrialSpec`](crate::trial::TrialSpec) ([`convert`]), runs the trial off the async
//! runtime and streams the recording back ([`stream`]); `Interact` runs a trial with a device
//! or person in the loop ([`interact`]).
//!
//! Nothing below `server` imports it: the domain modules know no protobuf service, and
//! `interact` uses only `convert` and `stream`.

use std::future::Future;

use dyad_kit::Error;
use dyad_kit::server::Limits;
use dyad_proto::device::v1 as pb;
use tokio::net::TcpListener;
use tonic::{Request, Response, Status, Streaming};

use crate::calibration::calibrate_simulated;
use crate::human::{ArmParams, PersonTraits, Profile};
use crate::trial::{run_trial, run_trial_with_assist, run_with};

pub mod convert;
pub mod interact;
pub mod stream;

pub use convert::{
    calibration_from_proto, calibration_to_proto, conditions_from_proto, conditions_to_proto,
    external_spec, header_to_proto, replay_from_proto, setup_from_proto, summary_to_proto,
    trial_spec_from_request,
};
pub use stream::{BoxStream, DEFAULT_CHUNK_SAMPLES, MAX_CHUNK_SAMPLES};

use convert::{calibrate_arm_role, check_ue_fma, group_from_proto};
use stream::{chunk_size, stream_recording};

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
        let assist = req.assist.as_ref().map(convert::assist_from_proto);
        let rec = tokio::task::spawn_blocking(move || match assist {
            Some(a) => run_trial_with_assist(&spec, a),
            None => run_trial(&spec),
        })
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
        let rec = tokio::task::spawn_blocking(move || run_with(&spec, setup, &mut replay))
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
        interact::start(req.into_inner()).await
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
        let arm_role = calibrate_arm_role(req.arm_role)?;
        let ue_fma = check_ue_fma(p.ue_fma, "participant.ue_fma")?;
        if arm_role.group() != group {
            return Err(Error::invalid(
                "arm_role",
                arm_role.name(),
                "does not fit the participant's group",
            )
            .into());
        }
        let traits = if req.person_seed == 0 {
            PersonTraits::typical()
        } else {
            PersonTraits::drawn(req.person_seed)
        };
        let arm = ArmParams::derive(&Profile {
            group,
            ue_fma,
            arm_role,
            loading_fraction: 0.0,
            traits,
        });
        let seed = p.seed;
        let c = tokio::task::spawn_blocking(move || calibrate_simulated(&arm, seed))
            .await
            .map_err(Error::internal)?;
        Ok(Response::new(calibration_to_proto(&c)))
    }
}

/// Serves the device simulator on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    dyad_kit::serve_service!(
        listener,
        dyad_proto::service_names::DEVICE,
        pb::device_simulator_server::DeviceSimulatorServer::new(Service),
        limits,
        shutdown
    )
    .await
}

#[cfg(test)]
mod tests;
