//! Transport: the gRPC services of the assessment server and its client of records, mapping
//! protobuf onto the pure science of the crate (which has no gRPC in it).
//!
//! - [`assess`]: `dyad.assessment.v1.Assessment` (ScoreTrial, ScoreTrials, RenderSpectrum),
//!   with [`trial`] (one request onto [`crate::score`]) and [`render`] (onto [`crate::plot`]);
//! - [`stats`]: `dyad.assessment.v1.Statistics` onto [`crate::stats`];
//! - [`records_link`]: the client of records; [`records_rows`]: study tables from stored scores.

use std::future::Future;

use dyad_kit::server::Limits;
use dyad_proto::assessment::v1 as pb;
use tokio::net::TcpListener;

pub mod assess;
pub mod records_link;
pub mod records_rows;
pub mod render;
pub mod stats;
pub mod stream;
pub mod trial;

pub use assess::Service;
pub use trial::score_request;

/// How the assessment service reaches the rest of the platform.
#[derive(Debug, Clone, Default)]
pub struct Config {
    /// Records, for scoring stored trials by id and for statistics over stored scores.
    pub records_addr: Option<std::net::SocketAddr>,
}

/// Serves the assessment service on `listener` until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    cfg: &Config,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let records = records_link::RecordsLink::new(cfg.records_addr)?;
    let svc =
        dyad_kit::with_message_limits!(pb::assessment_server::AssessmentServer::new(Service {
            records
        }));
    // One server, two services: QADR scoring and the study statistics over its scores.
    let stats = stats::service(cfg.records_addr)?;
    dyad_kit::server::serve_many(
        listener,
        &[dyad_proto::service_names::ASSESSMENT, stats::SERVICE_NAME],
        tonic::service::Routes::new(svc).add_service(stats),
        limits,
        shutdown,
    )
    .await
}
