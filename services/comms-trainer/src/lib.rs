//! Communication-agent trainer (thesis chapter 4): gridworlds, speaker and listener Q-networks
//! on a small hand-written backend, the training regimes, and `dyad comms train`.
//!
//! The service runs training runs and sweeps as jobs stored in SQLite or PostgreSQL (watch,
//! cancel, resume from checkpoints) and plays episodes with a person in one agent's seat
//! ([`server`]); trainer workers on any number of machines can take the runs instead
//! ([`worker`], `dyad comms worker`).

pub mod agent;
pub mod cli;
pub mod env;
pub mod nn;
pub mod play;
pub mod qlambda;
pub mod rng;
pub mod sip;
pub mod train;

pub mod server;
pub mod store;
pub mod worker;

use dyad_kit::server::Limits;
use dyad_proto::comms::v1 as pb;
use std::future::Future;
use tokio::net::TcpListener;

pub use server::{JobLimits, Service};

/// Set to `1` (or `true`) for `dyad serve comms-trainer` to train nothing itself and queue
/// every run for `dyad comms worker` processes.
pub const EXTERNAL_WORKERS_VAR: &str = "DYAD_COMMS_EXTERNAL_WORKERS";

/// Serves the trainer on `listener` until `shutdown` resolves, its jobs stored in
/// `data_dir/comms.db` (or the database of `DYAD_COMMS_DATABASE_URL`) and checkpoints under
/// `data_dir/comms/`. The service's runs that were queued or running when the last process
/// stopped are marked `interrupted` (ResumeRun continues them). With
/// `DYAD_COMMS_EXTERNAL_WORKERS=1`, workers train the runs.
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
    let url = store::database_url(database_url_file, &data_dir.join("comms.db"))?;
    let external =
        std::env::var(EXTERNAL_WORKERS_VAR).is_ok_and(|v| matches!(v.trim(), "1" | "true" | "yes"));
    let job_limits = JobLimits {
        external_workers: external,
        ..JobLimits::default()
    };
    let svc = Service::open_url(&url, data_dir, job_limits).await?;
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
