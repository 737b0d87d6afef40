//! The LfD task library (thesis chapter 5, SPEC section 5): tasks with a state space,
//! demonstrations labelled positive or negative, ergodic task definitions combined from them,
//! and a receding-horizon ergodic MPC planner that executes a definition on a robot model.
//!
//! Domain code (pure, deterministic given a seed) is in one module per concept:
//! [`basis`] -> [`coefficients`] -> [`definition`], [`metric`], [`density`]; [`models`] ->
//! [`planner`]; [`demonstrators`] simulate the people who give demonstrations.

pub mod basis;
pub mod cli;
pub mod coefficients;
pub mod definition;
pub mod demonstrators;
pub mod density;
pub mod formats;
pub mod metric;
pub mod models;
pub mod planner;
pub mod plot;
pub mod server;
pub mod store;

pub use basis::{Basis, Domain};
pub use coefficients::{RunningSum, Trajectory, trajectory_coefficients};
pub use definition::{DEFAULT_BETA, Kind, Label, Summary, combine};
pub use metric::ergodic_metric;

use dyad_kit::server::Limits;
use dyad_proto::tasks::v1 as pb;
use std::future::Future;
use tokio::net::TcpListener;

/// Serves the task library on `listener` until `shutdown` resolves; the store is
/// `data_dir/tasks.db` (or the database of `DYAD_TASKS_DATABASE_URL`), created and migrated at
/// startup.
pub async fn serve(
    listener: TcpListener,
    data_dir: &std::path::Path,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    serve_url(listener, data_dir, None, limits, shutdown).await
}

/// Like [`serve`], with the database URL read from `database_url_file` when given.
pub async fn serve_url(
    listener: TcpListener,
    data_dir: &std::path::Path,
    database_url_file: Option<&std::path::Path>,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let url = store::database_url(database_url_file, &data_dir.join("tasks.db"))?;
    serve_database(listener, &url, limits, shutdown).await
}

/// Serves the task library over the database `url` names (a SQLite path or
/// `postgres://...`), created or migrated at startup: what the in-process platform runs when
/// its configuration names the database.
pub async fn serve_database(
    listener: TcpListener,
    url: &str,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let store = store::Store::connect(url).await?;
    dyad_kit::serve_service!(
        listener,
        dyad_proto::service_names::TASKS,
        pb::task_library_server::TaskLibraryServer::new(server::Service::new(store)),
        limits,
        shutdown,
    )
    .await
}
