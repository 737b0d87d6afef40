//! The clinic HTTP JSON API and web page served by the gateway.
//!
//! Every handler calls the gateway's gRPC service implementations in process, through their
//! traits ([`pb::clinic_server::Clinic`], [`pb::reports_server::Reports`]), so the API is the
//! gRPC API with JSON bodies: the same validation, the same refusals. A tonic status becomes
//! its HTTP code (INVALID_ARGUMENT 400, UNAUTHENTICATED 401, PERMISSION_DENIED 403,
//! NOT_FOUND 404, ALREADY_EXISTS and FAILED_PRECONDITION 409, ...) with the body
//! `{"error": {"code": "NOT_FOUND", "message": "..."}}`.
//!
//! Clients send `authorization: Bearer <token>`. With a token store ([`Auth::Tokens`]) the
//! router checks it exactly as the gRPC servers' gate does, then calls the service with the
//! verified identity (and the token, unchanged) in the request metadata; with
//! [`Auth::TrustMetadata`] (in-process test harnesses) `x-dyad-role` / `x-dyad-actor` are
//! passed on as sent.
//!
//! Routes (all JSON unless noted):
//! - `GET /` the clinic page (`/app.js`, `/style.css` beside it); `GET /healthz`;
//! - `GET /api/v1/protocols`;
//! - `GET /api/v1/participants` (participants with stored sessions, from records), `POST`
//!   enrols one;
//! - `GET /api/v1/sessions` (stored sessions, newest first), `POST` schedules or starts one;
//! - `GET /api/v1/sessions/{id}` (summary with the plan), `POST .../pause`, `.../resume`,
//!   `.../abort`;
//! - `GET /api/v1/sessions/{id}/events`: live progress as server-sent events (each `data:`
//!   one JSON event; the stream ends when the session finishes, pauses or is aborted);
//! - `GET /api/v1/sessions/{id}/report` (HTML) and `.../report.json`;
//! - `GET /api/v1/participants/{id}/report` (HTML) and `.../report.json`.

mod json;

use std::convert::Infallible;
use std::future::Future;
use std::sync::Arc;

use axum::Router;
use axum::body::Bytes;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, Uri, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use dyad_kit::auth::{ACTOR_KEY, AUTHORIZATION, Auth, ROLE_KEY};
use dyad_proto::clinic::v1 as pb;
use futures_util::{Stream, StreamExt};
use pb::clinic_server::Clinic;
use pb::reports_server::Reports;
use serde_json::{Value, json};
use tokio::net::TcpListener;
use tonic::metadata::MetadataMap;

/// The page and its script and style, compiled in (no build step, nothing fetched).
const INDEX_HTML: &str = include_str!("../../web/index.html");
const APP_JS: &str = include_str!("../../web/app.js");
const STYLE_CSS: &str = include_str!("../../web/style.css");

/// An HTTP refusal: its status and the message of the gRPC status behind it.
#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: tonic::Code,
    pub message: String,
}

impl ApiError {
    fn bad_request(message: String) -> ApiError {
        ApiError {
            status: StatusCode::BAD_REQUEST,
            code: tonic::Code::InvalidArgument,
            message,
        }
    }
}

/// The HTTP status of a gRPC status code (the mapping of gRPC's HTTP guide, with
/// FAILED_PRECONDITION and ALREADY_EXISTS as 409 Conflict: both say "not in this state").
pub fn http_status(code: tonic::Code) -> StatusCode {
    use tonic::Code as C;
    match code {
        C::Ok => StatusCode::OK,
        C::InvalidArgument | C::OutOfRange => StatusCode::BAD_REQUEST,
        C::Unauthenticated => StatusCode::UNAUTHORIZED,
        C::PermissionDenied => StatusCode::FORBIDDEN,
        C::NotFound => StatusCode::NOT_FOUND,
        C::AlreadyExists | C::FailedPrecondition | C::Aborted => StatusCode::CONFLICT,
        C::ResourceExhausted => StatusCode::TOO_MANY_REQUESTS,
        C::Cancelled => StatusCode::from_u16(499).unwrap_or(StatusCode::BAD_REQUEST),
        C::Unimplemented => StatusCode::NOT_IMPLEMENTED,
        C::Unavailable => StatusCode::SERVICE_UNAVAILABLE,
        C::DeadlineExceeded => StatusCode::GATEWAY_TIMEOUT,
        C::Unknown | C::Internal | C::DataLoss => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

impl From<tonic::Status> for ApiError {
    fn from(s: tonic::Status) -> ApiError {
        ApiError {
            status: http_status(s.code()),
            code: s.code(),
            message: s.message().to_string(),
        }
    }
}

impl From<dyad_kit::Error> for ApiError {
    fn from(e: dyad_kit::Error) -> ApiError {
        tonic::Status::from(e).into()
    }
}

fn code_name(code: tonic::Code) -> String {
    // "NotFound" -> "NOT_FOUND", as gRPC spells codes.
    let mut out = String::new();
    for (i, c) in format!("{code:?}").chars().enumerate() {
        if c.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_uppercase());
    }
    out
}

fn error_body(code: tonic::Code, message: &str) -> Value {
    json!({ "error": { "code": code_name(code), "message": message } })
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut r = json_response(self.status, &error_body(self.code, &self.message));
        if self.status == StatusCode::UNAUTHORIZED {
            r.headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        r
    }
}

fn json_response(status: StatusCode, v: &Value) -> Response {
    (
        status,
        [(header::CONTENT_TYPE, "application/json")],
        v.to_string(),
    )
        .into_response()
}

fn ok(v: Value) -> Result<Response, ApiError> {
    Ok(json_response(StatusCode::OK, &v))
}

fn html(page: String) -> Response {
    (
        StatusCode::OK,
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        page,
    )
        .into_response()
}

/// What the handlers share.
struct Api<C, R> {
    clinic: C,
    reports: R,
    auth: Auth,
}

type Shared<C, R> = Arc<Api<C, R>>;

impl<C, R> Api<C, R> {
    /// A gRPC request carrying the caller of `headers`: the token checked against the store
    /// when there is one (as the gRPC gate would, for `service`), else the identity metadata
    /// as sent.
    fn request<T>(
        &self,
        service: &str,
        headers: &HeaderMap,
        msg: T,
    ) -> Result<tonic::Request<T>, ApiError> {
        let mut h = HeaderMap::new();
        for key in [AUTHORIZATION, ROLE_KEY, ACTOR_KEY] {
            if let Some(v) = headers.get(key) {
                h.insert(key, v.clone());
            }
        }
        if let Auth::Tokens(gate) = &self.auth {
            gate.admit_as(service, &mut h)?;
        }
        let mut r = tonic::Request::new(msg);
        *r.metadata_mut() = MetadataMap::from_headers(h);
        Ok(r)
    }
}

/// The HTTP API and the page over these service implementations.
pub fn router<C: Clinic, R: Reports>(clinic: C, reports: R, auth: Auth) -> Router {
    let api: Shared<C, R> = Arc::new(Api {
        clinic,
        reports,
        auth,
    });
    Router::new()
        .route("/", get(|| async { html(INDEX_HTML.to_string()) }))
        .route(
            "/app.js",
            get(|| async {
                (
                    [(header::CONTENT_TYPE, "text/javascript; charset=utf-8")],
                    APP_JS,
                )
            }),
        )
        .route(
            "/style.css",
            get(|| async {
                (
                    [(header::CONTENT_TYPE, "text/css; charset=utf-8")],
                    STYLE_CSS,
                )
            }),
        )
        .route("/healthz", get(|| async { "ok" }))
        .route("/api/v1/protocols", get(protocols::<C, R>))
        .route(
            "/api/v1/participants",
            get(participants::<C, R>).post(enrol::<C, R>),
        )
        .route(
            "/api/v1/participants/{id}",
            axum::routing::delete(erase::<C, R>),
        )
        .route(
            "/api/v1/participants/{id}/report",
            get(participant_report_html::<C, R>),
        )
        .route(
            "/api/v1/participants/{id}/report.json",
            get(participant_report_json::<C, R>),
        )
        .route(
            "/api/v1/sessions",
            get(sessions::<C, R>).post(start::<C, R>),
        )
        .route("/api/v1/sessions/{id}", get(summary::<C, R>))
        .route("/api/v1/sessions/{id}/pause", post(pause::<C, R>))
        .route("/api/v1/sessions/{id}/resume", post(resume::<C, R>))
        .route("/api/v1/sessions/{id}/abort", post(abort::<C, R>))
        .route("/api/v1/sessions/{id}/events", get(events::<C, R>))
        .route(
            "/api/v1/sessions/{id}/report",
            get(session_report_html::<C, R>),
        )
        .route(
            "/api/v1/sessions/{id}/report.json",
            get(session_report_json::<C, R>),
        )
        .fallback(|| async {
            ApiError {
                status: StatusCode::NOT_FOUND,
                code: tonic::Code::NotFound,
                message: "no such route (see /api/v1/...)".into(),
            }
        })
        .with_state(api)
}

/// Serves `router` on `listener` until `shutdown` resolves (then lets open requests finish;
/// live progress streams end with it).
pub async fn serve_http(
    listener: TcpListener,
    router: Router,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let addr = listener.local_addr()?;
    tracing::info!(%addr, "clinic HTTP API and page serving");
    axum::serve(listener, router)
        .with_graceful_shutdown(shutdown)
        .await?;
    Ok(())
}

/// A listener whose connections are TLS ones (handshakes done off the accept loop, bounded:
/// [`dyad_kit::tls::TlsIncoming`]), for `axum::serve`.
struct HttpsListener(dyad_kit::tls::TlsIncoming);

impl axum::serve::Listener for HttpsListener {
    type Io = dyad_kit::tls::TlsStream;
    type Addr = std::net::SocketAddr;

    fn accept(&mut self) -> impl Future<Output = (Self::Io, Self::Addr)> + Send {
        self.0.accept()
    }

    fn local_addr(&self) -> std::io::Result<Self::Addr> {
        Ok(self.0.local_addr())
    }
}

/// As [`serve_http`], over TLS with `acceptor` (https): a connection whose handshake fails
/// (a plaintext client, say) is dropped before any request is read.
pub async fn serve_https(
    listener: TcpListener,
    acceptor: dyad_kit::tls::TlsAcceptor,
    router: Router,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let addr = listener.local_addr()?;
    tracing::info!(%addr, tls = "on", "clinic HTTP API and page serving");
    let listener = HttpsListener(dyad_kit::tls::TlsIncoming::new(listener, acceptor)?);
    axum::serve(listener, router)
        .with_graceful_shutdown(shutdown)
        .await?;
    Ok(())
}

/// Serves the gateway: the clinic and reports gRPC services on `grpc` and, when `http` is
/// given, the HTTP API and page on it over the same clinic (one registry of sessions, so a
/// session started over HTTP is watched over gRPC and the other way round), until
/// `shutdown` resolves. The gateway's store is at `db`; sessions a previous gateway left
/// running resume at once. Both listeners check tokens as `limits.auth` says, and both are
/// TLS ones when `limits.tls` gives a certificate (the HTTP one asks no client certificate).
pub async fn serve_gateway(
    grpc: TcpListener,
    http: Option<TcpListener>,
    down: crate::clinic::Downstream,
    db: &std::path::Path,
    limits: &dyad_kit::server::Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    // A bad TLS configuration fails here, before the clinic resumes anything.
    let https = match (&http, limits.tls.load()?.server) {
        (Some(_), Some(t)) => Some(t.http_acceptor()?),
        _ => None,
    };
    let clinic = crate::clinic::Clinic::open(down, db).await?;
    clinic.resume_all();
    let reports = clinic.reports();
    let (stop, rx) = tokio::sync::watch::channel(false);
    let http_task = http.map(|l| {
        let router = router(clinic.clone(), reports.clone(), limits.auth.clone());
        let mut rx = rx.clone();
        let stopped = async move {
            let _ = rx.wait_for(|s| *s).await;
        };
        match https {
            Some(acceptor) => tokio::spawn(serve_https(l, acceptor, router, stopped)),
            None => tokio::spawn(serve_http(l, router, stopped)),
        }
    });
    // The hot reads (a session's summary, a report) answer from their shared encodings.
    use crate::report::wire::Fast;
    let mut routes = tonic::service::Routes::new(Fast::new(
        dyad_kit::with_message_limits!(pb::clinic_server::ClinicServer::new(clinic.clone())),
        crate::clinic::SummaryRoute(clinic),
    ))
    .add_service(Fast::new(
        dyad_kit::with_message_limits!(pb::reports_server::ReportsServer::new(reports.clone())),
        crate::report::ReportRoute(reports),
    ));
    // Gait and the task library, when the gateway was given their replicas: authenticated
    // pass-throughs (`crate::research`).
    let mut names = vec![CLINIC, REPORTS];
    if let Some(r) = down.gait_replicas {
        routes = routes.add_service(dyad_kit::with_message_limits!(
            dyad_proto::gait::v1::gait_server::GaitServer::new(crate::research::GaitProxy::new(r))
        ));
        names.push(dyad_proto::service_names::GAIT);
    }
    if let Some(r) = down.tasks_replicas {
        routes = routes.add_service(dyad_kit::with_message_limits!(
            dyad_proto::tasks::v1::task_library_server::TaskLibraryServer::new(
                crate::research::TasksProxy::new(r)
            )
        ));
        names.push(dyad_proto::service_names::TASKS);
    }
    // gRPC stops on the shutdown or when the HTTP side fails; either way HTTP stops too.
    let (stop_ref, mut rx_grpc) = (&stop, rx.clone());
    let grpc_shutdown = async move {
        tokio::select! {
            _ = shutdown => {}
            _ = rx_grpc.wait_for(|s| *s) => {}
        }
        let _ = stop_ref.send(true);
    };
    let grpc = dyad_kit::server::serve_many(grpc, &names, routes, limits, grpc_shutdown);
    let Some(mut http_task) = http_task else {
        return grpc.await;
    };
    tokio::pin!(grpc);
    // Either server failing stops the other; a clean stop waits for both.
    tokio::select! {
        r = &mut grpc => {
            let _ = stop.send(true);
            let h = http_task.await;
            r?;
            h??;
            Ok(())
        }
        h = &mut http_task => {
            // Stopped by the shutdown (which stops gRPC too), or on its own: a failure.
            let asked = *rx.borrow();
            if !asked {
                tracing::error!("the clinic HTTP API stopped; stopping the gateway");
            }
            let _ = stop.send(true);
            let r = grpc.await;
            h??;
            r?;
            if asked {
                Ok(())
            } else {
                Err(anyhow::anyhow!("the clinic HTTP API stopped"))
            }
        }
    }
}

const CLINIC: &str = dyad_proto::service_names::CLINIC;
const REPORTS: &str = dyad_proto::service_names::REPORTS;

async fn protocols<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let r = api
        .clinic
        .list_protocols(api.request(CLINIC, &headers, pb::ListProtocolsRequest {})?)
        .await?
        .into_inner();
    ok(json!({ "protocols": r.protocols.iter().map(json::protocol).collect::<Vec<_>>() }))
}

async fn enrol<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let msg = json::parse_required::<json::Enrol>(&body)?.into_request()?;
    let r = api
        .clinic
        .enrol_participant(api.request(CLINIC, &headers, msg)?)
        .await?
        .into_inner();
    let status = if r.created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    Ok(json_response(
        status,
        &json!({ "participant_id": r.participant_id, "created": r.created }),
    ))
}

async fn list<C: Clinic, R: Reports>(
    api: &Api<C, R>,
    headers: &HeaderMap,
    participant_id: String,
) -> Result<Vec<pb::ReportEntry>, ApiError> {
    Ok(api
        .reports
        .list_reports(api.request(REPORTS, headers, pb::ListReportsRequest { participant_id })?)
        .await?
        .into_inner()
        .entries)
}

async fn participants<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let entries = list(&api, &headers, String::new()).await?;
    // One row per participant, in order of their latest session.
    let mut rows: Vec<Value> = Vec::new();
    for e in &entries {
        match rows
            .iter_mut()
            .find(|r| r["participant_id"] == e.participant_id.as_str())
        {
            Some(r) => {
                if let Some(a) = r["sessions"].as_array_mut() {
                    a.push(json!(e.session_id));
                }
            }
            None => rows.push(json!({
                "participant_id": e.participant_id,
                "code": e.code,
                "group": dyad_proto::names::Named::name(
                    dyad_proto::common::v1::Group::try_from(e.group)
                        .unwrap_or(dyad_proto::common::v1::Group::Unspecified)
                ),
                "sessions": [e.session_id],
                "latest_session": e.created_at,
            })),
        }
    }
    ok(json!({ "participants": rows }))
}

async fn sessions<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let entries = list(&api, &headers, String::new()).await?;
    ok(json!({ "sessions": entries.iter().map(json::report_entry).collect::<Vec<_>>() }))
}

async fn start<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let msg = json::parse_required::<json::Start>(&body)?.into_request();
    let s = api
        .clinic
        .start_session(api.request(CLINIC, &headers, msg)?)
        .await?
        .into_inner();
    Ok(json_response(StatusCode::ACCEPTED, &json::summary(&s)))
}

async fn summary<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let s = api
        .clinic
        .get_session_summary(api.request(
            CLINIC,
            &headers,
            pb::GetSessionSummaryRequest {
                session_id: id,
                include_plan: true,
            },
        )?)
        .await?
        .into_inner();
    ok(json::summary(&s))
}

/// `DELETE /api/v1/participants/{id}`: the participant erased everywhere (admin only), with
/// what was removed.
async fn erase<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let r = api
        .clinic
        .erase_participant(api.request(
            CLINIC,
            &headers,
            pb::EraseParticipantRequest { participant_id: id },
        )?)
        .await?
        .into_inner();
    ok(json::erasure(&r))
}

/// Which control a POST asks for.
#[derive(Clone, Copy)]
enum Control {
    Pause,
    Resume,
    Abort,
}

async fn control<C: Clinic, R: Reports>(
    api: &Api<C, R>,
    id: String,
    headers: &HeaderMap,
    body: &[u8],
    which: Control,
) -> Result<Response, ApiError> {
    let c: json::Control = json::parse(body, true)?;
    let req = api.request(
        CLINIC,
        headers,
        pb::SessionControlRequest {
            session_id: id,
            reason: c.reason,
        },
    )?;
    let s = match which {
        Control::Pause => api.clinic.pause_session(req).await,
        Control::Resume => api.clinic.resume_session(req).await,
        Control::Abort => api.clinic.abort_session(req).await,
    }?
    .into_inner();
    ok(json::summary(&s))
}

async fn pause<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    control(&api, id, &headers, &body, Control::Pause).await
}

async fn resume<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    control(&api, id, &headers, &body, Control::Resume).await
}

async fn abort<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    control(&api, id, &headers, &body, Control::Abort).await
}

/// Live progress: the session's events as server-sent events. A refusal before the stream
/// starts (unknown session, no token) is an ordinary JSON error; one during it is a final
/// `event: error` whose data is the error body.
async fn events<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let stream = api
        .clinic
        .watch_session(api.request(CLINIC, &headers, pb::WatchSessionRequest { session_id: id })?)
        .await?
        .into_inner();
    let sse = sse_events(stream);
    Ok(Sse::new(sse)
        .keep_alive(KeepAlive::default())
        .into_response())
}

fn sse_events<S>(stream: S) -> impl Stream<Item = Result<Event, Infallible>> + Send + 'static
where
    S: Stream<Item = Result<pb::SessionEvent, tonic::Status>> + Send + 'static,
{
    // Stop after the first error: it ends the session's stream.
    stream
        .scan(false, |failed, item| {
            let out = if *failed {
                None
            } else {
                Some(match item {
                    Ok(e) => Event::default()
                        .event("progress")
                        .data(json::event(&e).to_string()),
                    Err(s) => {
                        *failed = true;
                        Event::default()
                            .event("error")
                            .data(error_body(s.code(), s.message()).to_string())
                    }
                })
            };
            std::future::ready(out)
        })
        .map(Ok)
}

fn format(json: bool) -> i32 {
    if json {
        pb::ReportFormat::Json as i32
    } else {
        pb::ReportFormat::Html as i32
    }
}

/// Whether the query asks for the report to be built again (`?rebuild=1` or `=true`).
fn rebuild_asked(uri: &Uri) -> bool {
    uri.query().is_some_and(|q| {
        q.split('&')
            .any(|kv| matches!(kv, "rebuild" | "rebuild=1" | "rebuild=true"))
    })
}

async fn session_report<C: Clinic, R: Reports>(
    api: &Api<C, R>,
    id: String,
    headers: &HeaderMap,
    as_json: bool,
    rebuild: bool,
) -> Result<pb::Report, ApiError> {
    Ok(api
        .reports
        .get_session_report(api.request(
            REPORTS,
            headers,
            pb::GetSessionReportRequest {
                session_id: id,
                format: format(as_json),
                rebuild,
            },
        )?)
        .await?
        .into_inner())
}

async fn participant_report<C: Clinic, R: Reports>(
    api: &Api<C, R>,
    id: String,
    headers: &HeaderMap,
    as_json: bool,
) -> Result<pb::Report, ApiError> {
    Ok(api
        .reports
        .get_participant_report(api.request(
            REPORTS,
            headers,
            pb::GetParticipantReportRequest {
                participant_id: id,
                format: format(as_json),
            },
        )?)
        .await?
        .into_inner())
}

fn report_json(r: pb::Report) -> Response {
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "application/json")],
        r.json,
    )
        .into_response()
}

async fn session_report_html<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    Path(id): Path<String>,
    uri: Uri,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let rebuild = rebuild_asked(&uri);
    Ok(html(
        session_report(&api, id, &headers, false, rebuild)
            .await?
            .html,
    ))
}

async fn session_report_json<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    Path(id): Path<String>,
    uri: Uri,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let rebuild = rebuild_asked(&uri);
    Ok(report_json(
        session_report(&api, id, &headers, true, rebuild).await?,
    ))
}

async fn participant_report_html<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    Ok(html(
        participant_report(&api, id, &headers, false).await?.html,
    ))
}

async fn participant_report_json<C: Clinic, R: Reports>(
    State(api): State<Shared<C, R>>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    Ok(report_json(
        participant_report(&api, id, &headers, true).await?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuses_map_to_http_codes() {
        use tonic::Code as C;
        for (c, h) in [
            (C::InvalidArgument, 400),
            (C::Unauthenticated, 401),
            (C::PermissionDenied, 403),
            (C::NotFound, 404),
            (C::FailedPrecondition, 409),
            (C::AlreadyExists, 409),
            (C::Unavailable, 503),
            (C::Internal, 500),
        ] {
            assert_eq!(http_status(c).as_u16(), h, "{c:?}");
        }
        assert_eq!(code_name(C::NotFound), "NOT_FOUND");
        assert_eq!(code_name(C::InvalidArgument), "INVALID_ARGUMENT");
    }
}
