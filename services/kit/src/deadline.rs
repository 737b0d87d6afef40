//! Deadline propagation: an orchestrator reads the remaining time of the request it serves
//! (the `grpc-timeout` header its client sent) and gives each downstream call no more, and
//! never more than the downstream service's own default bound.
//!
//! A served request's deadline ([`from_metadata`]) keeps back a reply margin (a tenth of the
//! budget, at most [`MAX_REPLY_MARGIN`]): a downstream call that runs out ends first, and the
//! orchestrator still has time to answer DEADLINE_EXCEEDED itself, before its client's own
//! timer (tonic's, which reports CANCELLED "Timeout expired") fires.

use std::time::{Duration, Instant};
use tonic::metadata::MetadataMap;

/// Parses a `grpc-timeout` value: digits followed by one of `H M S m u n`.
pub fn parse_grpc_timeout(v: &str) -> Option<Duration> {
    if v.len() < 2 || v.len() > 9 {
        return None;
    }
    let (digits, unit) = v.split_at(v.len() - 1);
    let n: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(n.checked_mul(3600)?),
        "M" => Duration::from_secs(n.checked_mul(60)?),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    })
}

/// Most of a request's budget an orchestrator keeps back to send its own reply.
pub const MAX_REPLY_MARGIN: Duration = Duration::from_millis(50);

/// The timeout an incoming request's client set (its `grpc-timeout` header), if any: what a
/// downstream service sees of the deadline propagated to it.
pub fn incoming_timeout(md: &MetadataMap) -> Option<Duration> {
    let v = md.get("grpc-timeout")?.to_str().ok()?;
    parse_grpc_timeout(v)
}

/// The reply margin kept back from a budget of `budget`: a tenth of it, at most
/// [`MAX_REPLY_MARGIN`].
pub fn reply_margin(budget: Duration) -> Duration {
    (budget / 10).min(MAX_REPLY_MARGIN)
}

/// The instant by which downstream calls made for an incoming request must end, if its
/// client set a timeout: the timeout less the [`reply_margin`].
pub fn from_metadata(md: &MetadataMap) -> Option<Instant> {
    incoming_timeout(md).map(|d| Instant::now() + d - reply_margin(d))
}

/// The timeout a downstream call gets: what remains of `deadline` (at least 1 ms, so an
/// expired deadline fails fast downstream rather than hanging), never more than `cap` (the
/// downstream service's own default bound); `cap` alone without a deadline.
pub fn budget(deadline: Option<Instant>, cap: Duration) -> Duration {
    match deadline {
        Some(d) => d
            .saturating_duration_since(Instant::now())
            .max(Duration::from_millis(1))
            .min(cap),
        None => cap,
    }
}

/// Sets a downstream request's timeout to what remains of `deadline` (at least 1 ms, so an
/// expired deadline fails fast downstream with DEADLINE_EXCEEDED rather than hanging).
pub fn apply<T>(req: &mut tonic::Request<T>, deadline: Option<Instant>) {
    if let Some(d) = deadline {
        let left = d.saturating_duration_since(Instant::now());
        req.set_timeout(left.max(Duration::from_millis(1)));
    }
}

/// Sets a downstream request's timeout to [`budget`]`(deadline, cap)`: the remaining budget,
/// never longer than the service's default `cap`, which the downstream server then sees as
/// its `grpc-timeout`.
pub fn apply_within<T>(req: &mut tonic::Request<T>, deadline: Option<Instant>, cap: Duration) {
    req.set_timeout(budget(deadline, cap));
}

/// Runs a downstream call within [`budget`]`(deadline, cap)`, counted from now: tonic's own
/// timer starts only once the connection is up, so a call that first has to connect (to a
/// replica that does not answer) would otherwise overrun a short deadline by the connect
/// time. DEADLINE_EXCEEDED naming `service` when it runs out.
pub async fn bounded<F: std::future::Future>(
    service: &str,
    deadline: Option<Instant>,
    cap: Duration,
    call: F,
) -> Result<F::Output, crate::Error> {
    let within = budget(deadline, cap);
    tokio::time::timeout(within, call).await.map_err(|_| {
        crate::Error::DeadlineExceeded(format!(
            "{service}: no answer within the deadline ({} ms)",
            within.as_millis()
        ))
    })
}

/// Whether a status received from a downstream call says its deadline passed: the server's
/// DEADLINE_EXCEEDED, or the CANCELLED "Timeout expired" that tonic reports when its own
/// timer (the request's timeout, or the channel's) fires first.
pub fn is_expired(s: &tonic::Status) -> bool {
    match s.code() {
        tonic::Code::DeadlineExceeded => true,
        tonic::Code::Cancelled => s.message().contains("Timeout expired"),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_units() {
        assert_eq!(parse_grpc_timeout("5S"), Some(Duration::from_secs(5)));
        assert_eq!(parse_grpc_timeout("250m"), Some(Duration::from_millis(250)));
        assert_eq!(parse_grpc_timeout("2H"), Some(Duration::from_secs(7200)));
        assert_eq!(parse_grpc_timeout("x"), None);
        assert_eq!(parse_grpc_timeout("10Q"), None);
    }

    #[test]
    fn budget_is_the_remainder_capped_by_the_default() {
        let cap = Duration::from_secs(10);
        assert_eq!(budget(None, cap), cap);
        let far = Instant::now() + Duration::from_secs(3600);
        assert_eq!(budget(Some(far), cap), cap);
        let near = budget(Some(Instant::now() + Duration::from_millis(500)), cap);
        assert!(near <= Duration::from_millis(500) && near > Duration::from_millis(400));
        let past = Instant::now().checked_sub(Duration::from_secs(1));
        assert_eq!(budget(past, cap), Duration::from_millis(1));
    }

    #[test]
    fn incoming_deadline_keeps_a_reply_margin() {
        let mut md = MetadataMap::new();
        assert!(from_metadata(&md).is_none());
        md.insert("grpc-timeout", "300m".parse().unwrap());
        assert_eq!(incoming_timeout(&md), Some(Duration::from_millis(300)));
        let left = from_metadata(&md).unwrap() - Instant::now();
        assert!(left <= Duration::from_millis(270), "{left:?}");
        assert!(left > Duration::from_millis(250), "{left:?}");
        assert_eq!(reply_margin(Duration::from_secs(60)), MAX_REPLY_MARGIN);
    }

    #[test]
    fn expired_statuses() {
        assert!(is_expired(&tonic::Status::deadline_exceeded("x")));
        assert!(is_expired(&tonic::Status::cancelled("Timeout expired")));
        assert!(!is_expired(&tonic::Status::cancelled("client went away")));
        assert!(!is_expired(&tonic::Status::unavailable("x")));
    }
}
