//! Channels from one Dyad service to another.

use std::net::SocketAddr;
use std::time::Duration;

use tonic::transport::{Channel, Endpoint};

use crate::auth::Caller;

/// How long a connection attempt to another service may take.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// A lazily connected channel to the service at `addr`: a caller may start before the
/// services it calls, and connects on its first request. Every request is bounded by
/// `request_timeout` (a shorter deadline set on the request itself still wins). Over https
/// when the process has a client TLS configuration ([`crate::tls::install_client`]),
/// plaintext otherwise.
pub fn lazy_channel(addr: SocketAddr, request_timeout: Duration) -> Channel {
    endpoint(addr, request_timeout).connect_lazy()
}

/// As [`lazy_channel`], with `tls` (`None`: plaintext) instead of the process's
/// configuration.
pub fn lazy_channel_with(
    addr: SocketAddr,
    request_timeout: Duration,
    tls: Option<&crate::tls::ClientTls>,
) -> Channel {
    endpoint_with(addr, request_timeout, tls).connect_lazy()
}

/// Most replicas of one service a caller balances over.
pub const MAX_REPLICAS: usize = 16;

/// How often a balanced channel asks each replica's health service whether it serves.
pub const PROBE_INTERVAL: Duration = Duration::from_millis(200);

/// The addresses of a service's replicas: one or more, at most [`MAX_REPLICAS`], no
/// duplicates. A plain value (`Copy`), so that configuration holding it stays one.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Replicas {
    len: u8,
    addrs: [SocketAddr; MAX_REPLICAS],
}

impl Replicas {
    /// One replica.
    pub fn one(addr: SocketAddr) -> Self {
        Replicas {
            len: 1,
            addrs: [addr; MAX_REPLICAS],
        }
    }

    /// The replicas at `addrs`, in order; refused when empty, over [`MAX_REPLICAS`], or with
    /// an address given twice (naming it).
    pub fn new(addrs: &[SocketAddr]) -> anyhow::Result<Self> {
        let Some(&first) = addrs.first() else {
            anyhow::bail!("no replica address given");
        };
        if addrs.len() > MAX_REPLICAS {
            anyhow::bail!(
                "{} replica addresses given; at most {MAX_REPLICAS}",
                addrs.len()
            );
        }
        let mut r = Replicas::one(first);
        for (i, &a) in addrs.iter().enumerate().skip(1) {
            if addrs[..i].contains(&a) {
                anyhow::bail!("replica address {a} given twice");
            }
            r.addrs[i] = a;
        }
        r.len = addrs.len() as u8;
        Ok(r)
    }

    /// The addresses, in the order given.
    pub fn addrs(&self) -> &[SocketAddr] {
        &self.addrs[..usize::from(self.len)]
    }

    /// The first address.
    pub fn first(&self) -> SocketAddr {
        self.addrs[0]
    }
}

impl std::fmt::Debug for Replicas {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.addrs()).finish()
    }
}

/// The endpoint of `addr` with the process's client TLS configuration, if any.
fn endpoint(addr: SocketAddr, request_timeout: Duration) -> Endpoint {
    endpoint_with(addr, request_timeout, crate::tls::client().as_deref())
}

/// The endpoint of `addr`: https with `tls`, plaintext without.
// Allowed: invariants, not caller data. The URI is a scheme and a formatted socket address
// (IPv6 ones come bracketed), always a valid URI; and a client TLS configuration is checked
// when it is loaded with exactly what tonic checks here (`TlsArgs::load`).
#[allow(clippy::expect_used)]
fn endpoint_with(
    addr: SocketAddr,
    request_timeout: Duration,
    tls: Option<&crate::tls::ClientTls>,
) -> Endpoint {
    let e = match tls {
        None => Endpoint::from_shared(format!("http://{addr}"))
            .expect("http:// and a socket address form a valid URI"),
        Some(t) => t
            .endpoint(addr)
            .expect("a loaded client TLS configuration builds an endpoint"),
    };
    e.connect_timeout(CONNECT_TIMEOUT).timeout(request_timeout)
}

/// Connects now to the service at `addr` (with `tls`, or plaintext), each request bounded
/// by `request_timeout`: for one-off clients such as `dyad healthcheck`.
pub async fn connect(
    addr: SocketAddr,
    request_timeout: Duration,
    tls: Option<&crate::tls::ClientTls>,
) -> Result<Channel, tonic::transport::Error> {
    endpoint_with(addr, request_timeout, tls)
        .connect_timeout(request_timeout.min(CONNECT_TIMEOUT))
        .connect()
        .await
}

/// A channel over every replica in `replicas` (lazily connected, as [`lazy_channel`]); one
/// replica is a plain [`lazy_channel`].
///
/// With several, requests are balanced over the replicas that serve (tonic's balancer:
/// power of two choices by pending requests), and a task asks each replica's
/// `grpc.health.v1.Health/Check` every [`PROBE_INTERVAL`]: a replica that fails the check is
/// taken out of the balance (unless no replica passes, in which case every one stays in, so
/// calls fail fast with UNAVAILABLE instead of waiting) and put back once it passes again.
/// The task ends when the last clone of the channel is dropped.
///
/// The channel does not retry: a call that was on a replica when it died fails with
/// UNAVAILABLE, and retrying it (on the next pick, which then avoids the dead replica once
/// the probe has seen it) is the caller's decision, safe only for idempotent calls.
pub fn balanced_channel(replicas: Replicas, request_timeout: Duration) -> Channel {
    let addrs = replicas.addrs().to_vec();
    if addrs.len() == 1 {
        return lazy_channel(addrs[0], request_timeout);
    }
    let (channel, tx) = Channel::balance_channel::<SocketAddr>(2 * MAX_REPLICAS);
    for &a in &addrs {
        // The channel's buffer holds every insertion; the receiver is alive (we hold the
        // channel), so this cannot fail.
        let _ = tx.try_send(tonic::transport::channel::Change::Insert(
            a,
            endpoint(a, request_timeout),
        ));
    }
    tokio::spawn(watch_replicas(addrs, tx, request_timeout));
    channel
}

type ChangeTx = tokio::sync::mpsc::Sender<tonic::transport::channel::Change<SocketAddr, Endpoint>>;

async fn watch_replicas(addrs: Vec<SocketAddr>, tx: ChangeTx, request_timeout: Duration) {
    use tonic::transport::channel::Change;
    use tonic_health::pb::{
        HealthCheckRequest, health_check_response::ServingStatus, health_client::HealthClient,
    };
    let probes: Vec<_> = addrs
        .iter()
        .map(|&a| HealthClient::new(lazy_channel(a, PROBE_INTERVAL * 5)))
        .collect();
    let mut balanced = vec![true; addrs.len()];
    loop {
        tokio::time::sleep(PROBE_INTERVAL).await;
        if tx.is_closed() {
            return;
        }
        let checks = probes.iter().map(|p| {
            let mut p = p.clone();
            async move {
                p.check(HealthCheckRequest {
                    service: String::new(),
                })
                .await
                .is_ok_and(|r| r.into_inner().status == ServingStatus::Serving as i32)
            }
        });
        let up = futures_util::future::join_all(checks).await;
        let any_up = up.iter().any(|&u| u);
        for (i, &a) in addrs.iter().enumerate() {
            let want = up[i] || !any_up;
            if want == balanced[i] {
                continue;
            }
            let change = if want {
                tracing::info!(replica = %a, "replica back in the balance");
                Change::Insert(a, endpoint(a, request_timeout))
            } else {
                tracing::warn!(replica = %a, "replica failed its health check; out of the balance");
                Change::Remove(a)
            };
            if tx.send(change).await.is_err() {
                return;
            }
            balanced[i] = want;
        }
    }
}

/// Whether `s` says the call was cut by its transport (the replica died mid-call: its
/// connection reset or closed without a gRPC status) rather than answered by the service.
/// tonic reports those as UNKNOWN, or as INTERNAL "h2 protocol error"; a Dyad service never
/// answers UNKNOWN itself, and its INTERNAL says only "internal error".
pub fn cut_by_transport(s: &tonic::Status) -> bool {
    match s.code() {
        tonic::Code::Unknown => true,
        tonic::Code::Internal => s.message().starts_with("h2 protocol error"),
        _ => false,
    }
}

/// The error of a failed call to `service` that is safe to repeat (an idempotent call: a
/// pure computation, or a write by a derived id): as [`crate::Error::from_status`], except
/// that a call cut by its transport ([`cut_by_transport`]) is UNAVAILABLE, so a caller's
/// retry runs it again on a replica that serves. Never use it for a call whose repeat would
/// do something twice.
pub fn idempotent_error(service: &str, s: &tonic::Status) -> crate::Error {
    if cut_by_transport(s) {
        return crate::Error::Unavailable(format!(
            "{service}: the call was cut ({}); it is safe to run again",
            s.message()
        ));
    }
    crate::Error::from_status(service, s)
}

/// A downstream request on behalf of `caller` (its identity in the metadata), with what
/// remains of `deadline` as its timeout, never more than `cap` (the downstream service's own
/// default bound, usually the channel's request timeout); `cap` without a deadline.
pub fn request_within<T>(
    caller: &Caller,
    deadline: Option<std::time::Instant>,
    cap: Duration,
    msg: T,
) -> tonic::Request<T> {
    let mut r = caller.request(msg);
    crate::deadline::apply_within(&mut r, deadline, cap);
    r
}

/// A downstream request on behalf of `caller` (its identity in the metadata), with what
/// remains of `deadline` as its timeout.
pub fn request<T>(
    caller: &Caller,
    deadline: Option<std::time::Instant>,
    msg: T,
) -> tonic::Request<T> {
    let mut r = caller.request(msg);
    crate::deadline::apply(&mut r, deadline);
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replicas_refuse_empty_duplicate_and_too_many() {
        let a: SocketAddr = "127.0.0.1:1".parse().unwrap();
        let b: SocketAddr = "127.0.0.1:2".parse().unwrap();
        assert_eq!(Replicas::new(&[a, b]).unwrap().addrs(), &[a, b]);
        assert_eq!(Replicas::one(a).addrs(), &[a]);
        assert!(
            Replicas::new(&[])
                .unwrap_err()
                .to_string()
                .contains("no replica")
        );
        let e = Replicas::new(&[a, b, a]).unwrap_err().to_string();
        assert!(e.contains("127.0.0.1:1 given twice"), "{e}");
        let many: Vec<SocketAddr> = (1..=17)
            .map(|p| SocketAddr::from(([127, 0, 0, 1], p)))
            .collect();
        assert!(
            Replicas::new(&many)
                .unwrap_err()
                .to_string()
                .contains("at most 16")
        );
    }

    /// A health server on 127.0.0.1:0 until `stop` is sent.
    async fn health_server() -> (SocketAddr, tokio::sync::oneshot::Sender<()>) {
        let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = l.local_addr().unwrap();
        let (_reporter, svc) = tonic_health::server::health_reporter();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        tokio::spawn(
            tonic::transport::Server::builder()
                .add_service(svc)
                .serve_with_incoming_shutdown(
                    tokio_stream::wrappers::TcpListenerStream::new(l),
                    async {
                        let _ = rx.await;
                    },
                ),
        );
        (addr, tx)
    }

    async fn check(ch: &Channel) -> Result<(), tonic::Status> {
        tonic_health::pb::health_client::HealthClient::new(ch.clone())
            .check(tonic_health::pb::HealthCheckRequest {
                service: String::new(),
            })
            .await
            .map(|_| ())
    }

    #[tokio::test]
    async fn balanced_channel_drops_a_dead_replica_and_fails_fast_when_all_are() {
        let (a, stop_a) = health_server().await;
        let (b, stop_b) = health_server().await;
        let ch = balanced_channel(Replicas::new(&[a, b]).unwrap(), Duration::from_secs(5));
        for _ in 0..20 {
            check(&ch).await.unwrap();
        }
        // B goes: once the probe has seen it, every call lands on A.
        stop_b.send(()).unwrap();
        tokio::time::sleep(PROBE_INTERVAL * 4).await;
        for i in 0..50 {
            check(&ch)
                .await
                .unwrap_or_else(|e| panic!("call {i} after B stopped: {e:?}"));
        }
        // Both gone: calls fail with UNAVAILABLE, promptly, instead of waiting for a replica.
        stop_a.send(()).unwrap();
        tokio::time::sleep(PROBE_INTERVAL * 4).await;
        let t = std::time::Instant::now();
        let e = check(&ch).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unavailable, "{e:?}");
        assert!(t.elapsed() < Duration::from_secs(3), "{:?}", t.elapsed());
    }

    #[test]
    fn only_transport_cuts_become_unavailable() {
        let cut = tonic::Status::unknown("transport error");
        assert!(cut_by_transport(&cut));
        assert_eq!(
            idempotent_error("device simulator", &cut).code(),
            tonic::Code::Unavailable
        );
        let h2 = tonic::Status::internal("h2 protocol error: error reading a body");
        assert_eq!(idempotent_error("x", &h2).code(), tonic::Code::Unavailable);
        // What a service answers keeps its code.
        for s in [
            tonic::Status::internal("internal error"),
            tonic::Status::invalid_argument("seed = 0: bad"),
            tonic::Status::not_found("x"),
        ] {
            assert!(!cut_by_transport(&s));
            assert_eq!(idempotent_error("x", &s).code(), s.code());
        }
    }

    #[tokio::test]
    async fn connects_lazily_and_fails_per_request() {
        // A closed port: building the channel succeeds; only a request fails.
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap();
        drop(l);
        let ch = lazy_channel(addr, Duration::from_secs(1));
        let mut health = tonic_health::pb::health_client::HealthClient::new(ch);
        let e = health
            .check(tonic_health::pb::HealthCheckRequest {
                service: String::new(),
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unavailable);
    }
}
