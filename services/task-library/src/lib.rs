//! LfD task library (thesis chapter 5) service. Its science arrives with its own issue; until then every RPC answers
//! UNIMPLEMENTED with a message that says so, and the server still answers health and
//! reflection so deployments and clients can be wired up now.

use dyad_kit::server::Limits;
use dyad_proto::tasks::v1 as pb;
use std::future::Future;
use tokio::net::TcpListener;
use tonic::{Request, Response, Status};

const NOT_BUILT: &str = "the task library is not built yet; see the task library issue";

/// The gRPC service; holds no state yet.
#[derive(Debug, Default)]
pub struct Service;

#[tonic::async_trait]
impl pb::task_library_server::TaskLibrary for Service {
    async fn create_task(
        &self,
        _req: Request<pb::CreateTaskRequest>,
    ) -> Result<Response<pb::TaskRef>, Status> {
        Err(Status::unimplemented(NOT_BUILT))
    }
}

/// Serves the LfD task library (thesis chapter 5) service on `listener` until `shutdown` resolves.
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
        dyad_proto::service_names::TASKS,
        pb::task_library_server::TaskLibraryServer::new(Service),
        limits,
        shutdown,
    )
    .await
}

#[cfg(test)]
mod tests {
    use super::*;
    use pb::task_library_server::TaskLibrary as _;

    #[tokio::test]
    async fn rpcs_say_unimplemented() {
        let e = Service
            .create_task(Request::new(pb::CreateTaskRequest::default()))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unimplemented);
        assert!(e.message().contains("not built yet"));
    }
}
