//! Session and participant reports (JSON and HTML with plots), built from records.
//!
//! [`model::build`] is a pure function from a typed [`model::ReportInput`] (a participant,
//! their sessions, each trial with its latest `standard` score and spectrum) to a
//! [`model::Report`]; [`html::render`] turns that into one self-contained HTML page with inline
//! SVG plots; [`spectrum`] holds the combination rules (aggregate spectra, percent loss, the
//! inclusion check). [`Reports`] is the `dyad.clinic.v1.Reports` gRPC service, reading
//! through [`Sources`]. [`Reports::write_session_report`] writes a finished session's report to
//! [`report_path`] (for `dyad session run` to print), and reads of a finished session serve it
//! from there rather than building it again.

pub mod html;
pub mod model;
mod reads;
mod service;
pub mod spectrum;
pub(crate) mod wire;

pub(crate) use service::ReportRoute;
pub use service::{ASSESSMENT_TIMEOUT, Reports, Sources, report_path};

use std::future::Future;
use std::net::SocketAddr;

use dyad_kit::server::Limits;
use dyad_proto::clinic::v1 as pb;
use tokio::net::TcpListener;

/// Serves the Reports API on `listener` until `shutdown` resolves, reading records and
/// assessment at these addresses. Reports are kept in memory only (the gateway stores them
/// under its data directory: [`crate::http::serve_gateway`]).
pub async fn serve(
    listener: TcpListener,
    records: SocketAddr,
    assessment: SocketAddr,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    dyad_kit::serve_service!(
        listener,
        dyad_proto::service_names::REPORTS,
        pb::reports_server::ReportsServer::new(Reports::connect(records, assessment, None)),
        limits,
        shutdown,
    )
    .await
}
