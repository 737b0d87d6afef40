//! Server bootstrap shared by every Dyad service: gRPC health (`grpc.health.v1`), reflection
//! (v1 and v1alpha), and bounded limits (request timeout, per-connection concurrency, load
//! shedding, message sizes), serving on a listener the caller binds (so tests can use port 0).

use std::future::Future;
use std::net::SocketAddr;
use std::time::Duration;

use tokio::net::TcpListener;
use tokio_stream::wrappers::TcpListenerStream;
use tonic::service::Routes;
use tonic_health::ServingStatus;

/// Largest message a service decodes or encodes: a 2-minute 200 Hz recording with 20
/// channels is about 4 MB, so 64 MiB leaves room for a whole session's worth of data.
pub const MAX_MESSAGE_BYTES: usize = 64 * 1024 * 1024;

/// Limits applied to every server. Every field is bounded; defaults suit one clinic.
#[derive(Debug, Clone, clap::Args)]
pub struct Limits {
    /// Longest a single request may run before it is cancelled (milliseconds).
    #[arg(long, env = "DYAD_REQUEST_TIMEOUT_MS", default_value_t = 600_000)]
    pub request_timeout_ms: u64,
    /// Requests in flight per connection before further ones wait.
    #[arg(long, env = "DYAD_CONCURRENCY_PER_CONNECTION", default_value_t = 64)]
    pub concurrency_per_connection: usize,
    /// After a shutdown is asked for, how long open calls (streams a client never closed, say)
    /// may take to finish before the server closes their connections (milliseconds).
    #[arg(long, env = "DYAD_DRAIN_TIMEOUT_MS", default_value_t = 10_000)]
    pub drain_timeout_ms: u64,
    /// Calls per second each person's token may make on average, in bursts of up to two
    /// seconds' worth; calls over it are shed with RESOURCE_EXHAUSTED. 0: no limit.
    #[arg(long, env = "DYAD_RATE_PER_TOKEN", default_value_t = DEFAULT_RATE_PER_TOKEN)]
    pub rate_per_token: f64,
    /// Who may call: set by the `dyad` command to the data directory's token store; the
    /// default trusts request metadata (in-process test harnesses only).
    #[arg(skip)]
    pub auth: crate::auth::Auth,
    /// TLS on the listener (and, for the process, on the calls it makes): certificate and
    /// key files, mutual TLS, the CA servers are checked against. Off unless given.
    #[command(flatten)]
    pub tls: crate::tls::TlsArgs,
}

/// The default call rate per token: far above what a clinic's staff or a study script
/// makes (the clinic API's read path serves about this many per second on the 2-core
/// reference machine), so it only stops a runaway client from starving the others.
pub const DEFAULT_RATE_PER_TOKEN: f64 = 20_000.0;

impl Default for Limits {
    fn default() -> Self {
        Limits {
            request_timeout_ms: 600_000,
            concurrency_per_connection: 64,
            drain_timeout_ms: 10_000,
            rate_per_token: DEFAULT_RATE_PER_TOKEN,
            auth: crate::auth::Auth::TrustMetadata,
            tls: crate::tls::TlsArgs::default(),
        }
    }
}

/// Serves one generated tonic server (`FooServer::new(svc)`) as the Dyad service
/// `service_name`, with the platform's message-size limits, health and reflection: the tail
/// every service's `serve` shares. Expands to the future of [`serve`]; `.await` it.
///
/// ```text
/// dyad_kit::serve_service!(listener, NAME, pb::gait_server::GaitServer::new(svc), limits, shutdown).await
/// ```
#[macro_export]
macro_rules! serve_service {
    ($listener:expr, $service_name:expr, $server:expr, $limits:expr, $shutdown:expr $(,)?) => {
        $crate::server::serve(
            $listener,
            $service_name,
            ::tonic::service::Routes::new($crate::with_message_limits!($server)),
            $limits,
            $shutdown,
        )
    };
}

/// A generated tonic server or client with the platform's message-size limits
/// ([`MAX_MESSAGE_BYTES`]) for decoding and encoding.
#[macro_export]
macro_rules! with_message_limits {
    ($svc:expr) => {
        $svc.max_decoding_message_size($crate::server::MAX_MESSAGE_BYTES)
            .max_encoding_message_size($crate::server::MAX_MESSAGE_BYTES)
    };
}

/// Binds a TCP listener, with a message that names the address when it fails.
pub async fn bind(addr: SocketAddr) -> anyhow::Result<TcpListener> {
    TcpListener::bind(addr)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {addr}: {e}"))
}

/// Serves `routes` (one Dyad service, registered as `service_name`) on `listener`, together
/// with health and reflection, until `shutdown` resolves.
pub async fn serve(
    listener: TcpListener,
    service_name: &'static str,
    routes: Routes,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    serve_many(listener, &[service_name], routes, limits, shutdown).await
}

/// Like [`serve`] for a server that hosts several gRPC services (all in `routes`); health
/// reports each of `service_names` as SERVING.
/// The listener's connections with TCP_NODELAY set. A reply of several TCP segments (a
/// session summary of 80 trials is tens of kilobytes) otherwise waits for the peer's delayed
/// ACK before its last segment goes out (Nagle's algorithm): about 40 ms per reply.
fn incoming(
    listener: TcpListener,
) -> impl tokio_stream::Stream<Item = std::io::Result<tokio::net::TcpStream>> {
    use tokio_stream::StreamExt;
    TcpListenerStream::new(listener).map(|conn| {
        conn.inspect(|s| {
            if let Err(e) = s.set_nodelay(true) {
                tracing::debug!(error = %e, "TCP_NODELAY not set");
            }
        })
    })
}

pub async fn serve_many(
    listener: TcpListener,
    service_names: &[&'static str],
    routes: Routes,
    limits: &Limits,
    shutdown: impl Future<Output = ()> + Send,
) -> anyhow::Result<()> {
    let addr = listener.local_addr()?;
    let (reporter, health) = tonic_health::server::health_reporter();
    for name in service_names {
        reporter
            .set_service_status(*name, ServingStatus::Serving)
            .await;
    }
    reporter
        .set_service_status("", ServingStatus::Serving)
        .await;
    let service_name = service_names.join(",");

    let reflection_v1 = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(dyad_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1()?;
    let reflection_v1alpha = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(dyad_proto::FILE_DESCRIPTOR_SET)
        .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
        .build_v1alpha()?;

    let routes = routes
        .add_service(health)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha);

    // Graceful shutdown waits for every open call; a client that never closes its stream
    // would hold the server forever, so the drain is bounded.
    let (asked_tx, asked_rx) = tokio::sync::oneshot::channel::<()>();
    let shutdown = async move {
        shutdown.await;
        let _ = asked_tx.send(());
    };
    // TLS when configured (the files are read, and checked, before anything is served).
    let tls = limits.tls.load()?.server;
    let mode = match &tls {
        None => "off",
        Some(t) if t.mutual() => "mutual",
        Some(_) => "on",
    };
    let mut builder = tonic::transport::Server::builder();
    if let Some(t) = &tls {
        builder = builder
            .tls_config(t.tonic_config())
            .map_err(|e| anyhow::anyhow!("TLS for {service_name}: {e}"))?;
    }
    tracing::info!(service = %service_name, %addr, tls = mode, "serving");
    let server = builder
        .timeout(Duration::from_millis(limits.request_timeout_ms))
        .concurrency_limit_per_connection(limits.concurrency_per_connection)
        .load_shed(true)
        .layer(crate::auth::GateLayer::new(&limits.auth))
        .add_routes(routes)
        .serve_with_incoming_shutdown(incoming(listener), shutdown);
    let drain = Duration::from_millis(limits.drain_timeout_ms);
    let drained = async move {
        if asked_rx.await.is_ok() {
            tokio::time::sleep(drain).await;
        } else {
            std::future::pending::<()>().await;
        }
    };
    tokio::select! {
        r = server => r?,
        _ = drained => {
            tracing::warn!(service = %service_name, %addr, drain_ms = limits.drain_timeout_ms,
                "calls still open after the drain timeout; closing their connections");
        }
    }
    tracing::info!(service = %service_name, %addr, "stopped");
    Ok(())
}

/// Resolves on Ctrl-C or SIGTERM, for graceful shutdown of a process.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic_health::pb::HealthCheckRequest;
    use tonic_health::pb::health_client::HealthClient;

    /// A health `Watch` never ends on its own: shutdown still returns, after the drain.
    #[tokio::test]
    async fn an_open_stream_does_not_hold_shutdown_past_the_drain() {
        let listener = bind("127.0.0.1:0".parse().unwrap()).await.unwrap();
        let addr = listener.local_addr().unwrap();
        let limits = Limits {
            drain_timeout_ms: 300,
            ..Limits::default()
        };
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(async move {
            serve(
                listener,
                "dyad.test.v1.Nothing",
                Routes::default(),
                &limits,
                async {
                    let _ = stop_rx.await;
                },
            )
            .await
        });
        let mut client =
            HealthClient::new(crate::client::lazy_channel(addr, Duration::from_secs(30)));
        let mut watch = client
            .watch(HealthCheckRequest {
                service: String::new(),
            })
            .await
            .unwrap()
            .into_inner();
        let first = watch.message().await.unwrap().unwrap();
        assert_eq!(first.status, ServingStatus::Serving as i32);
        let asked = std::time::Instant::now();
        stop_tx.send(()).unwrap();
        let r = tokio::time::timeout(Duration::from_secs(5), server).await;
        assert!(matches!(r, Ok(Ok(Ok(())))), "{r:?}");
        let took = asked.elapsed();
        assert!(
            took >= Duration::from_millis(300),
            "stopped before the drain: {took:?}"
        );
        drop(watch);
    }

    /// With tokens, a call without one never reaches a route; with one, it does (and this
    /// server has no device route, so it answers UNIMPLEMENTED); health stays open.
    #[tokio::test]
    async fn a_token_server_refuses_calls_without_a_token() {
        use dyad_proto::device::v1 as dpb;
        let dir = tempfile::tempdir().unwrap();
        let (tok, _) =
            crate::tokens::create(dir.path(), crate::auth::Role::Clinician, "c-1").unwrap();
        let listener = bind("127.0.0.1:0".parse().unwrap()).await.unwrap();
        let addr = listener.local_addr().unwrap();
        let limits = Limits {
            auth: crate::auth::Auth::tokens(dir.path()).unwrap(),
            ..Limits::default()
        };
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(async move {
            serve(
                listener,
                "dyad.test.v1.Nothing",
                Routes::default(),
                &limits,
                async {
                    let _ = stop_rx.await;
                },
            )
            .await
        });
        let ch = crate::client::lazy_channel(addr, Duration::from_secs(30));
        let mut device = dpb::device_simulator_client::DeviceSimulatorClient::new(ch.clone());
        let e = device
            .calibrate(dpb::CalibrateRequest::default())
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e:?}");
        let mut r = tonic::Request::new(dpb::CalibrateRequest::default());
        crate::auth::set_bearer(r.metadata_mut(), tok.expose()).unwrap();
        let e = device.calibrate(r).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unimplemented, "{e:?}");
        let mut health = HealthClient::new(ch);
        let ok = health
            .check(HealthCheckRequest {
                service: String::new(),
            })
            .await
            .unwrap();
        assert_eq!(ok.into_inner().status, ServingStatus::Serving as i32);
        stop_tx.send(()).unwrap();
        server.await.unwrap().unwrap();
    }

    /// A token over its rate is shed with RESOURCE_EXHAUSTED before the call reaches a
    /// route, over real gRPC; another token is not held back by it, nor is health.
    #[tokio::test]
    async fn a_token_over_its_rate_is_shed_over_grpc() {
        use dyad_proto::device::v1 as dpb;
        let dir = tempfile::tempdir().unwrap();
        let (busy, _) =
            crate::tokens::create(dir.path(), crate::auth::Role::Clinician, "busy").unwrap();
        let (calm, _) =
            crate::tokens::create(dir.path(), crate::auth::Role::Clinician, "calm").unwrap();
        let listener = bind("127.0.0.1:0".parse().unwrap()).await.unwrap();
        let addr = listener.local_addr().unwrap();
        // 0.5 calls/s: a burst of one call, then one every two seconds.
        let limits = Limits {
            auth: crate::auth::Auth::tokens_limited(dir.path(), 0.5).unwrap(),
            ..Limits::default()
        };
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(async move {
            serve(
                listener,
                "dyad.test.v1.Nothing",
                Routes::default(),
                &limits,
                async {
                    let _ = stop_rx.await;
                },
            )
            .await
        });
        let ch = crate::client::lazy_channel(addr, Duration::from_secs(30));
        let mut device = dpb::device_simulator_client::DeviceSimulatorClient::new(ch.clone());
        let call = |tok: &crate::tokens::Secret| {
            let mut r = tonic::Request::new(dpb::CalibrateRequest::default());
            crate::auth::set_bearer(r.metadata_mut(), tok.expose()).unwrap();
            r
        };
        // Admitted (this server has no device route: UNIMPLEMENTED), then shed.
        let e = device.calibrate(call(&busy)).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unimplemented, "{e:?}");
        let e = device.calibrate(call(&busy)).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
        assert!(e.message().contains("busy"), "{e:?}");
        let e = device.calibrate(call(&calm)).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unimplemented, "{e:?}");
        let ok = HealthClient::new(ch)
            .check(HealthCheckRequest {
                service: String::new(),
            })
            .await
            .unwrap();
        assert_eq!(ok.into_inner().status, ServingStatus::Serving as i32);
        stop_tx.send(()).unwrap();
        server.await.unwrap().unwrap();
    }
}
