//! The closed set of errors a Dyad service returns, mapped one to one onto gRPC codes.
//!
//! Messages are lowercase and name the field and the bad value. Internal details are
//! logged where they happen and never sent to callers.

/// Every error a Dyad service can return to a caller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// The request is malformed: the message names the field and the value.
    #[error("{0}")]
    InvalidArgument(String),
    /// A referenced record does not exist.
    #[error("{0}")]
    NotFound(String),
    /// A record with this id exists with different content.
    #[error("{0}")]
    AlreadyExists(String),
    /// The system is not in a state that allows the request.
    #[error("{0}")]
    FailedPrecondition(String),
    /// The caller has no identity (missing metadata).
    #[error("{0}")]
    Unauthenticated(String),
    /// The caller's role may not do this.
    #[error("{0}")]
    PermissionDenied(String),
    /// A dependency is down; retryable.
    #[error("{0}")]
    Unavailable(String),
    /// The operation is not built yet.
    #[error("{0}")]
    Unimplemented(String),
    /// The request's deadline (its own, or the session's) passed before a downstream call
    /// answered; retryable only while a deadline allows.
    #[error("{0}")]
    DeadlineExceeded(String),
    /// Over a bound (a token's call rate): shed, to be tried again later.
    #[error("{0}")]
    ResourceExhausted(String),
    /// A bug or an unexpected failure. The detail is logged, not sent.
    #[error("internal error: {0}")]
    Internal(String),
}

/// Result with the Dyad error.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// `field` has a bad `value`; `why` says what is expected.
    pub fn invalid(field: &str, value: impl std::fmt::Display, why: &str) -> Self {
        Error::InvalidArgument(format!("{field} = {value}: {why}"))
    }

    /// An unknown id of a kind of record.
    pub fn not_found(kind: &str, id: &str) -> Self {
        Error::NotFound(format!("{kind} {id:?} not found"))
    }

    /// Wraps an unexpected failure; the caller sees only "internal error".
    pub fn internal(e: impl std::fmt::Display) -> Self {
        Error::Internal(e.to_string())
    }

    /// The gRPC code this error maps onto.
    pub fn code(&self) -> tonic::Code {
        match self {
            Error::InvalidArgument(_) => tonic::Code::InvalidArgument,
            Error::NotFound(_) => tonic::Code::NotFound,
            Error::AlreadyExists(_) => tonic::Code::AlreadyExists,
            Error::FailedPrecondition(_) => tonic::Code::FailedPrecondition,
            Error::Unauthenticated(_) => tonic::Code::Unauthenticated,
            Error::PermissionDenied(_) => tonic::Code::PermissionDenied,
            Error::Unavailable(_) => tonic::Code::Unavailable,
            Error::Unimplemented(_) => tonic::Code::Unimplemented,
            Error::ResourceExhausted(_) => tonic::Code::ResourceExhausted,
            Error::DeadlineExceeded(_) => tonic::Code::DeadlineExceeded,
            Error::Internal(_) => tonic::Code::Internal,
        }
    }

    /// Maps a status received from another Dyad service back onto the enum, so an
    /// orchestrator can pass a downstream refusal on with its original code.
    pub fn from_status(context: &str, s: &tonic::Status) -> Self {
        let msg = format!("{context}: {}", s.message());
        if crate::deadline::is_expired(s) {
            return Error::DeadlineExceeded(msg);
        }
        match s.code() {
            tonic::Code::InvalidArgument | tonic::Code::OutOfRange => Error::InvalidArgument(msg),
            tonic::Code::NotFound => Error::NotFound(msg),
            tonic::Code::AlreadyExists => Error::AlreadyExists(msg),
            tonic::Code::FailedPrecondition => Error::FailedPrecondition(msg),
            tonic::Code::Unauthenticated => Error::Unauthenticated(msg),
            tonic::Code::PermissionDenied => Error::PermissionDenied(msg),
            tonic::Code::Unavailable | tonic::Code::ResourceExhausted => Error::Unavailable(msg),
            tonic::Code::Unimplemented => Error::Unimplemented(msg),
            _ => Error::Internal(msg),
        }
    }
}

impl From<Error> for tonic::Status {
    fn from(e: Error) -> Self {
        match e {
            Error::Internal(detail) => {
                tracing::error!(%detail, "internal error");
                tonic::Status::internal("internal error")
            }
            other => tonic::Status::new(other.code(), other.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn internal_detail_is_not_sent() {
        let s: tonic::Status = Error::internal("disk /var/x failed").into();
        assert_eq!(s.code(), tonic::Code::Internal);
        assert!(!s.message().contains("/var/x"));
    }

    #[test]
    fn invalid_names_field_and_value() {
        let s: tonic::Status = Error::invalid("sample_rate_hz", 0, "must be > 0").into();
        assert_eq!(s.code(), tonic::Code::InvalidArgument);
        assert_eq!(s.message(), "sample_rate_hz = 0: must be > 0");
    }

    #[test]
    fn statuses_round_trip() {
        for e in [
            Error::InvalidArgument("a".into()),
            Error::NotFound("b".into()),
            Error::AlreadyExists("c".into()),
            Error::FailedPrecondition("d".into()),
            Error::PermissionDenied("e".into()),
            Error::Unavailable("f".into()),
            Error::DeadlineExceeded("g".into()),
        ] {
            let s: tonic::Status = e.clone().into();
            assert_eq!(Error::from_status("x", &s).code(), e.code());
        }
    }
}
