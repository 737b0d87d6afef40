//! Gait segmentation with nonparametric clustering of dynamics (NCD, thesis chapter 6).
//!
//! Domain code, pure and deterministic given a seed: [`basis`] (lifting functions and input
//! scaling), [`edmd`] (per-window Koopman operators, K = A G^+), [`windows`] (exact window
//! bounds), [`cluster`] (operator features, Gram-matrix distances, HDBSCAN), [`svm`] (the
//! multiclass linear indicator function), [`ncd`] (the pipeline, the model and the
//! streaming classifier), [`walking`] (the walking-data generator) and [`events`] (heel
//! strike and toe-off validation). [`store`] keeps models in SQLite, [`server`] is the gRPC
//! face and [`cli`] the `dyad gait` subcommands.

pub mod basis;
pub mod cli;
pub mod cluster;
pub mod codec;
pub mod edmd;
pub mod events;
pub mod ncd;
pub mod plot;
pub mod rng;
pub mod server;
pub mod slip;
pub mod slip_mpc;
pub mod store;
pub mod svm;
pub mod walking;
pub mod windows;

pub use basis::{Basis, Scaler};
pub use ncd::{Classifier, Fit, Model, NcdConfig, Series, Transition, fit};

use dyad_kit::server::Limits;
use std::future::Future;
use tokio::net::TcpListener;

/// Serves the Gait service on `listener` until `shutdown` resolves; models live in
/// `data_dir/gait.db` (created and migrated at startup) unless `DYAD_GAIT_DATABASE_URL`
/// names another database.
pub async fn serve(
    listener: TcpListener,
    data_dir: &std::path::Path,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    serve_url(listener, data_dir, None, limits, shutdown).await
}

/// Like [`serve`], with the database URL read from `database_url_file` when given (then
/// `DYAD_GAIT_DATABASE_URL`, then `data_dir/gait.db`): SQLite or PostgreSQL.
pub async fn serve_url(
    listener: TcpListener,
    data_dir: &std::path::Path,
    database_url_file: Option<&std::path::Path>,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let url = store::database_url(database_url_file, &data_dir.join("gait.db"))?;
    serve_database(listener, &url, limits, shutdown).await
}

/// Serves gait over the database `url` names (a SQLite path or `postgres://...`), created or
/// migrated at startup: what the in-process platform runs when its configuration names the
/// database.
pub async fn serve_database(
    listener: TcpListener,
    url: &str,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let store = store::Store::connect(url).await?;
    dyad_kit::serve_service!(
        listener,
        dyad_proto::service_names::GAIT,
        dyad_proto::gait::v1::gait_server::GaitServer::new(server::Service::new(store)),
        limits,
        shutdown,
    )
    .await
}
