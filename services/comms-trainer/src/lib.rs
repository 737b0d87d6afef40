//! Communication-agent trainer (thesis chapter 4): gridworlds, speaker and listener Q-networks
//! on a small hand-written backend, the training regimes, and `dyad comms train`.
//!
//! The gRPC jobs (runs, sweeps, resume, PlayEpisode) are not built yet: those RPCs answer
//! UNIMPLEMENTED with a message that says so, and the server answers health and reflection.

pub mod agent;
pub mod cli;
pub mod env;
pub mod nn;
pub mod qlambda;
pub mod rng;
pub mod train;

use dyad_kit::server::Limits;
use dyad_proto::comms::v1 as pb;
use std::future::Future;
use tokio::net::TcpListener;
use tonic::{Request, Response, Status};

const NOT_BUILT: &str = "training jobs over gRPC are not built yet (train locally with `dyad comms train`); see the communication-agent trainer issue";

/// The gRPC service; holds no state yet.
#[derive(Debug, Default)]
pub struct Service;

#[tonic::async_trait]
impl pb::comms_trainer_server::CommsTrainer for Service {
    async fn start_run(
        &self,
        _req: Request<pb::StartRunRequest>,
    ) -> Result<Response<pb::Run>, Status> {
        Err(Status::unimplemented(NOT_BUILT))
    }
    async fn get_run(&self, _req: Request<pb::GetRunRequest>) -> Result<Response<pb::Run>, Status> {
        Err(Status::unimplemented(NOT_BUILT))
    }
}

/// Serves the Communication-agent trainer (thesis chapter 4) service on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    dyad_kit::serve_service!(
        listener,
        dyad_proto::service_names::COMMS,
        pb::comms_trainer_server::CommsTrainerServer::new(Service),
        limits,
        shutdown,
    )
    .await
}

#[cfg(test)]
mod tests {
    use super::*;
    use pb::comms_trainer_server::CommsTrainer as _;

    #[tokio::test]
    async fn rpcs_say_unimplemented() {
        let e = Service
            .start_run(Request::new(pb::StartRunRequest::default()))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unimplemented);
        assert!(e.message().contains("not built yet"));
        let e = Service
            .get_run(Request::new(pb::GetRunRequest::default()))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unimplemented);
        assert!(e.message().contains("not built yet"));
    }
}
