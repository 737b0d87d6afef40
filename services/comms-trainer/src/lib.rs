//! Communication-agent trainer (thesis chapter 4): gridworlds, speaker and listener Q-networks
//! on a small hand-written backend, the training regimes, and `dyad comms train`.
//!
//! The service runs training runs and sweeps as jobs stored in SQLite (watch, cancel, resume
//! from checkpoints) and plays episodes with a person in one agent's seat ([`server`]).

pub mod agent;
pub mod cli;
pub mod env;
pub mod nn;
pub mod play;
pub mod qlambda;
pub mod rng;
pub mod train;

pub mod server;
pub mod store;

use dyad_kit::server::Limits;
use dyad_proto::comms::v1 as pb;
use std::future::Future;
use tokio::net::TcpListener;

pub use server::{JobLimits, Service};

/// Serves the trainer on `listener` until `shutdown` resolves, its jobs stored in
/// `data_dir/comms.db` and checkpoints under `data_dir/comms/`. Runs that were queued or
/// running when the last process stopped are marked `interrupted` (ResumeRun continues them).
pub async fn serve(
    listener: TcpListener,
    data_dir: &std::path::Path,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let svc = Service::open(data_dir, JobLimits::default()).await?;
    serve_service(listener, svc, limits, shutdown).await
}

/// Serves `svc` (a service opened with its own [`JobLimits`]) on `listener`.
pub async fn serve_service(
    listener: TcpListener,
    svc: Service,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    dyad_kit::serve_service!(
        listener,
        dyad_proto::service_names::COMMS,
        pb::comms_trainer_server::CommsTrainerServer::new(svc),
        limits,
        shutdown,
    )
    .await
}
