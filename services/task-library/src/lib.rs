//! LfD task library (thesis chapter 5) service. Its science arrives with its own issue; until then every RPC answers
//! UNIMPLEMENTED with a message that says so, and the server still answers health and
//! reflection so deployments and clients can be wired up now.

use dyad_kit::server::Limits;
use dyad_proto::tasks::v1 as pb;
use std::future::Future;
use tokio::net::TcpListener;
use tonic::{Request, Response, Status};

const NOT_BUILT: &str = "the task library is not built yet; see the the task library issue";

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
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let svc = pb::task_library_server::TaskLibraryServer::new(Service)
        .max_decoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES)
        .max_encoding_message_size(dyad_kit::server::MAX_MESSAGE_BYTES);
    dyad_kit::server::serve(
        listener,
        dyad_proto::service_names::TASKS,
        tonic::service::Routes::new(svc),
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
