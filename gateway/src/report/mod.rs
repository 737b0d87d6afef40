//! Session and participant reports (JSON and HTML with plots), built from records.
//!
//! [`model::build`] is a pure function from a typed [`model::ReportInput`] (a participant,
//! their sessions, each trial with its latest `standard` score and spectrum) to a
//! [`model::Report`]; [`html::render`] turns that into one self-contained HTML page with inline
//! SVG plots; [`spectrum`] holds the combination rules (aggregate spectra, percent loss, the
//! inclusion check). [`Reports`] is the `dyad.clinic.v1.Reports` gRPC service, reading
//! through [`Sources`]; [`write_session_report`] writes a session's report to
//! [`report_path`] for `dyad session run` to print.

pub mod html;
pub mod model;
mod service;
pub mod spectrum;

pub use service::{Reports, Sources, report_path, write_session_report};

use std::future::Future;
use std::net::SocketAddr;

use dyad_kit::server::Limits;
use dyad_proto::clinic::v1 as pb;
use tokio::net::TcpListener;

/// Serves the Reports API on `listener` until `shutdown` resolves, reading records and
/// assessment at these addresses.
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
        pb::reports_server::ReportsServer::new(Reports::connect(records, assessment)),
        limits,
        shutdown,
    )
    .await
}
