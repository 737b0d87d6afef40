//! Channels from one Dyad service to another.

use std::net::SocketAddr;
use std::time::Duration;

use tonic::transport::{Channel, Endpoint};

use crate::auth::Caller;

/// How long a connection attempt to another service may take.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// A lazily connected plaintext channel to the service at `addr`: a caller may start before
/// the services it calls, and connects on its first request. Every request is bounded by
/// `request_timeout` (a shorter deadline set on the request itself still wins).
// Allowed: the URI is built from a socket address, never from caller data (see below).
#[allow(clippy::expect_used)]
pub fn lazy_channel(addr: SocketAddr, request_timeout: Duration) -> Channel {
    // An invariant, not caller data: `http://` and a formatted socket address (IPv6 ones
    // come bracketed) always form a valid URI.
    Endpoint::from_shared(format!("http://{addr}"))
        .expect("http:// and a socket address form a valid URI")
        .connect_timeout(CONNECT_TIMEOUT)
        .timeout(request_timeout)
        .connect_lazy()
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
