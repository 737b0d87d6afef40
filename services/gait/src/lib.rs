//! Gait segmentation (thesis chapter 6) service. Its science arrives with its own issue; until then every RPC answers
//! UNIMPLEMENTED with a message that says so, and the server still answers health and
//! reflection so deployments and clients can be wired up now.

use dyad_kit::server::Limits;
use dyad_proto::gait::v1 as pb;
use std::future::Future;
use tokio::net::TcpListener;
use tonic::{Request, Response, Status};

const NOT_BUILT: &str = "gait segmentation is not built yet; see the gait segmentation issue";

/// The gRPC service; holds no state yet.
#[derive(Debug, Default)]
pub struct Service;

#[tonic::async_trait]
impl pb::gait_server::Gait for Service {
    async fn segment(
        &self,
        _req: Request<pb::SegmentRequest>,
    ) -> Result<Response<pb::SegmentResponse>, Status> {
        Err(Status::unimplemented(NOT_BUILT))
    }
}

/// Serves the Gait segmentation (thesis chapter 6) service on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    data_dir: &std::path::Path,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    // The store arrives with the service's issue; the data dir is where it will live.
    let _ = data_dir;
    dyad_kit::serve_service!(
        listener,
        dyad_proto::service_names::GAIT,
        pb::gait_server::GaitServer::new(Service),
        limits,
        shutdown,
    )
    .await
}

#[cfg(test)]
mod tests {
    use super::*;
    use pb::gait_server::Gait as _;

    #[tokio::test]
    async fn rpcs_say_unimplemented() {
        let e = Service
            .segment(Request::new(pb::SegmentRequest::default()))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unimplemented);
        assert!(e.message().contains("not built yet"));
    }
}
