//! The LfD task library (thesis chapter 5, SPEC section 5): tasks with a state space,
//! demonstrations labelled positive or negative, ergodic task definitions combined from them,
//! and a receding-horizon ergodic MPC planner that executes a definition on a robot model.
//!
//! Domain code (pure, deterministic given a seed) is in one module per concept:
//! [`basis`] -> [`coefficients`] -> [`definition`], [`metric`], [`density`]; [`models`] ->
//! [`planner`]; [`demonstrators`] simulate the people who give demonstrations.

pub mod basis;
pub mod coefficients;
pub mod definition;
pub mod density;
pub mod metric;

pub use basis::{Basis, Domain};
pub use coefficients::{RunningSum, Trajectory, trajectory_coefficients};
pub use definition::{DEFAULT_BETA, Kind, Label, Summary, combine};
pub use metric::ergodic_metric;

use dyad_kit::server::Limits;
use dyad_proto::tasks::v1 as pb;
use std::future::Future;
use tokio::net::TcpListener;
use tonic::{Request, Response, Status};

const NOT_BUILT: &str = "the task library's gRPC service is not built yet";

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

/// Serves the task library on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    data_dir: &std::path::Path,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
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
