//! Deadline propagation: an orchestrator reads the remaining time of the request it serves
//! (the `grpc-timeout` header its client sent) and gives each downstream call no more.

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

/// The instant by which an incoming request must be answered, if its client set one.
pub fn from_metadata(md: &MetadataMap) -> Option<Instant> {
    let v = md.get("grpc-timeout")?.to_str().ok()?;
    parse_grpc_timeout(v).map(|d| Instant::now() + d)
}

/// Sets a downstream request's timeout to what remains of `deadline` (at least 1 ms, so an
/// expired deadline fails fast downstream with DEADLINE_EXCEEDED rather than hanging).
pub fn apply<T>(req: &mut tonic::Request<T>, deadline: Option<Instant>) {
    if let Some(d) = deadline {
        let left = d.saturating_duration_since(Instant::now());
        req.set_timeout(left.max(Duration::from_millis(1)));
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
}
