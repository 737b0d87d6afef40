//! Who is calling, with which role.
//!
//! Every call to a Dyad service carries `authorization: Bearer <token>`. The server's
//! [`GateLayer`] checks the token against the hashed store ([`crate::tokens`]) before the
//! service sees the call, and then writes the verified identity into two metadata entries:
//! `x-dyad-actor`, the token's label (a pseudonymous staff id, never a name) and
//! `x-dyad-role`, one of `clinician`, `researcher`, `admin`. Whatever a client put in those
//! entries itself is replaced. Services read the identity with [`Caller::from_metadata`],
//! check the role per RPC and write the actor into their audit logs.
//!
//! Calls between the platform's own services carry the service token instead, and state on
//! whose behalf they are made in the same two entries ([`Caller::apply`] does both).
//! [`service_roles`] says which roles may reach each service at all.
//!
//! Each person's token is held to a call rate ([`Auth::tokens_limited`], the servers'
//! `--rate-per-token`): a token bucket per token, refilled at that rate and as deep as two
//! seconds of it; a call over it is shed with RESOURCE_EXHAUSTED before any work is done.
//! Calls with the service token are not counted again: the person's call that caused them
//! was counted where it came in.
//!
//! A server built with `Limits::default()` (the in-process test harnesses) trusts the two
//! entries as sent: [`Auth::TrustMetadata`]. The `dyad` command always serves with tokens.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Instant;

use crate::Error;
use crate::tokens::{Identity, TokenStore};
use futures_util::future::Either;
use tonic::metadata::MetadataMap;

/// Metadata key of the caller's pseudonymous id.
pub const ACTOR_KEY: &str = "x-dyad-actor";
/// Metadata key of the caller's role.
pub const ROLE_KEY: &str = "x-dyad-role";
/// The header that carries the bearer token.
pub const AUTHORIZATION: &str = "authorization";

/// A caller's role.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Clinician,
    Researcher,
    Admin,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Clinician => "clinician",
            Role::Researcher => "researcher",
            Role::Admin => "admin",
        }
    }

    pub fn parse(s: &str) -> Option<Role> {
        match s {
            "clinician" => Some(Role::Clinician),
            "researcher" => Some(Role::Researcher),
            "admin" => Some(Role::Admin),
            _ => None,
        }
    }
}

/// The identity of a request's caller.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Caller {
    pub actor: String,
    pub role: Role,
}

impl Caller {
    /// Reads the caller from request metadata.
    pub fn from_metadata(md: &MetadataMap) -> Result<Caller, Error> {
        let role = md
            .get(ROLE_KEY)
            .ok_or_else(|| Error::Unauthenticated(format!("missing {ROLE_KEY} metadata")))?;
        let role = role.to_str().ok().and_then(Role::parse).ok_or_else(|| {
            Error::Unauthenticated(format!(
                "{ROLE_KEY} = {:?}: must be clinician, researcher or admin",
                role
            ))
        })?;
        let actor = md
            .get(ACTOR_KEY)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("")
            .to_string();
        crate::validate::client_id(ACTOR_KEY, &actor)
            .map_err(|e| Error::Unauthenticated(e.to_string()))?;
        Ok(Caller { actor, role })
    }

    /// Refuses the call unless the caller has one of `allowed`.
    pub fn require(&self, allowed: &[Role], action: &str) -> Result<(), Error> {
        if allowed.contains(&self.role) {
            Ok(())
        } else {
            Err(Error::PermissionDenied(format!(
                "role {} may not {action}",
                self.role.as_str()
            )))
        }
    }

    /// Writes this caller's identity into outgoing metadata (for calls made on its behalf).
    /// Unless the request already carries a token, it gets this process's service token,
    /// which lets the receiving service accept the stated identity.
    pub fn apply(&self, md: &mut MetadataMap) {
        if !md.contains_key(AUTHORIZATION)
            && let Ok(v) = format!("Bearer {}", crate::tokens::service_token().expose()).parse()
        {
            md.insert(AUTHORIZATION, v);
        }
        self.apply_identity(md);
    }

    /// Writes only the role and actor (no token).
    fn apply_identity(&self, md: &mut MetadataMap) {
        if let Ok(v) = self.role.as_str().parse() {
            md.insert(ROLE_KEY, v);
        }
        if let Ok(v) = self.actor.parse() {
            md.insert(ACTOR_KEY, v);
        }
    }

    /// A request carrying this caller's identity.
    pub fn request<T>(&self, msg: T) -> tonic::Request<T> {
        let mut r = tonic::Request::new(msg);
        self.apply(r.metadata_mut());
        r
    }
}

/// Puts `token` in a request's `authorization` header (a client calling with its own token).
pub fn set_bearer(md: &mut MetadataMap, token: &str) -> Result<(), Error> {
    let v = format!("Bearer {token}")
        .parse()
        .map_err(|_| Error::Unauthenticated("a token must be printable ASCII".into()))?;
    md.insert(AUTHORIZATION, v);
    Ok(())
}

/// A request that carries `token` (a client calling with its own token).
pub fn bearer_request<T>(token: &crate::tokens::Secret, msg: T) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    // A generated token is printable ASCII; a hand-made unprintable one is sent without.
    let _ = set_bearer(r.metadata_mut(), token.expose());
    r
}

/// The roles that may call a service at all (each service checks its RPCs more finely).
///
/// - the clinic, records and assessment (scoring and statistics): every role; records and the
///   clinic decide per RPC who may read or change what;
/// - the device simulator (it drives the robot or its stand-in): clinicians and admins;
/// - the research services (communication trainer, task library, gait): researchers and
///   admins;
/// - anything else: admins only.
pub fn service_roles(service: &str) -> &'static [Role] {
    const ALL: &[Role] = &[Role::Clinician, Role::Researcher, Role::Admin];
    match service {
        s if s.starts_with("dyad.clinic.")
            || s.starts_with("dyad.records.")
            || s.starts_with("dyad.assessment.") =>
        {
            ALL
        }
        s if s.starts_with("dyad.device.") => &[Role::Clinician, Role::Admin],
        s if s.starts_with("dyad.comms.")
            || s.starts_with("dyad.tasks.")
            || s.starts_with("dyad.gait.") =>
        {
            &[Role::Researcher, Role::Admin]
        }
        _ => &[Role::Admin],
    }
}

/// Services anyone may call: health (load balancers and `dyad healthcheck` carry no token)
/// and reflection (the schema is public).
fn is_open(service: &str) -> bool {
    service.starts_with("grpc.health.") || service.starts_with("grpc.reflection.")
}

/// How a server decides who is calling.
#[derive(Debug, Clone, Default)]
pub enum Auth {
    /// Trust `x-dyad-role` and `x-dyad-actor` as sent: for servers that only code in the
    /// same process can reach (test harnesses). Never used by the `dyad` command.
    #[default]
    TrustMetadata,
    /// Require a valid bearer token on every call.
    Tokens(Arc<Gate>),
}

impl Auth {
    /// Tokens from `data_dir`'s store, with this process's service token; no call rate.
    pub fn tokens(data_dir: &std::path::Path) -> Result<Auth, Error> {
        Auth::tokens_limited(data_dir, 0.0)
    }

    /// As [`Auth::tokens`], with each person's token held to `calls_per_s` on average
    /// (bursts of two seconds' worth); 0 means no limit.
    pub fn tokens_limited(data_dir: &std::path::Path, calls_per_s: f64) -> Result<Auth, Error> {
        if !(calls_per_s.is_finite() && calls_per_s >= 0.0) {
            return Err(Error::InvalidArgument(format!(
                "rate per token must be a finite number of calls per second >= 0, got {calls_per_s}"
            )));
        }
        let store = TokenStore::open(data_dir, crate::tokens::service_token().clone())?;
        let rate = (calls_per_s > 0.0).then(|| RateLimit::new(calls_per_s, 2.0 * calls_per_s));
        Ok(Auth::Tokens(Arc::new(Gate { store, rate })))
    }

    fn gate(&self) -> Option<Arc<Gate>> {
        match self {
            Auth::TrustMetadata => None,
            Auth::Tokens(g) => Some(g.clone()),
        }
    }
}

/// Checks bearer tokens and the roles of [`service_roles`].
#[derive(Debug)]
pub struct Gate {
    store: TokenStore,
    rate: Option<RateLimit>,
}

/// A token bucket per key: `rate` per second on average, at most `burst` at once.
#[derive(Debug)]
struct RateLimit {
    rate: f64,
    burst: f64,
    buckets: Mutex<HashMap<String, (f64, Instant)>>,
}

impl RateLimit {
    fn new(rate: f64, burst: f64) -> RateLimit {
        RateLimit {
            rate,
            burst: burst.max(1.0),
            buckets: Mutex::new(HashMap::new()),
        }
    }

    /// Takes one call from `key`'s bucket at `now`; false when it is empty.
    fn take(&self, key: &str, now: Instant) -> bool {
        // A poisoned lock only means another call panicked mid-update of plain numbers.
        let mut buckets = self.buckets.lock().unwrap_or_else(|p| p.into_inner());
        let (level, at) = match buckets.get_mut(key) {
            Some(b) => b,
            None => buckets.entry(key.to_string()).or_insert((self.burst, now)),
        };
        let refilled =
            (*level + now.saturating_duration_since(*at).as_secs_f64() * self.rate).min(self.burst);
        *at = now;
        if refilled >= 1.0 {
            *level = refilled - 1.0;
            true
        } else {
            *level = refilled;
            false
        }
    }
}

impl Gate {
    /// Admits a gRPC call to `path` (`/package.Service/Method`) or refuses it, writing the
    /// verified identity into `headers`.
    pub fn admit(&self, path: &str, headers: &mut http::HeaderMap) -> Result<(), Error> {
        let service = path.trim_start_matches('/').split('/').next().unwrap_or("");
        if is_open(service) {
            return Ok(());
        }
        self.admit_as(service, headers).map(|_| ())
    }

    /// Admits a call to `service` (a gRPC service's full name, for HTTP front ends of it) and
    /// returns the verified caller, whose identity is now in `headers`.
    pub fn admit_as(&self, service: &str, headers: &mut http::HeaderMap) -> Result<Caller, Error> {
        let token = headers
            .get(AUTHORIZATION)
            .ok_or_else(|| {
                Error::Unauthenticated(
                    "missing authorization: Bearer <token> (create one with `dyad token create`)"
                        .into(),
                )
            })?
            .to_str()
            .ok()
            .and_then(|v| {
                v.strip_prefix("Bearer ")
                    .or_else(|| v.strip_prefix("bearer "))
            })
            .ok_or_else(|| {
                Error::Unauthenticated("authorization must be `Bearer <token>`".into())
            })?;
        let caller = match self.store.verify(token) {
            None => return Err(Error::Unauthenticated("unknown or revoked token".into())),
            Some(Identity::User(entry)) => {
                if let Some(rate) = &self.rate
                    && !rate.take(&entry.id, Instant::now())
                {
                    return Err(Error::ResourceExhausted(format!(
                        "token {} is over its rate of {} calls/s; try again shortly",
                        entry.label, rate.rate
                    )));
                }
                let caller = Caller {
                    actor: entry.label,
                    role: entry.role,
                };
                headers.remove(ROLE_KEY);
                headers.remove(ACTOR_KEY);
                let mut md = MetadataMap::from_headers(std::mem::take(headers));
                caller.apply_identity(&mut md);
                *headers = md.into_headers();
                caller
            }
            Some(Identity::Service) => {
                let md = MetadataMap::from_headers(std::mem::take(headers));
                let caller = Caller::from_metadata(&md);
                *headers = md.into_headers();
                caller.map_err(|e| {
                    Error::Unauthenticated(format!("a call with the service token: {e}"))
                })?
            }
        };
        let allowed = service_roles(service);
        if !allowed.contains(&caller.role) {
            return Err(Error::PermissionDenied(format!(
                "role {} may not call {service}",
                caller.role.as_str()
            )));
        }
        Ok(caller)
    }
}

/// A tower layer that puts a [`Gate`] in front of every route of a server.
#[derive(Debug, Clone, Default)]
pub struct GateLayer {
    gate: Option<Arc<Gate>>,
}

impl GateLayer {
    pub fn new(auth: &Auth) -> GateLayer {
        GateLayer { gate: auth.gate() }
    }
}

impl<S> tower_layer::Layer<S> for GateLayer {
    type Service = GateService<S>;
    fn layer(&self, inner: S) -> GateService<S> {
        GateService {
            inner,
            gate: self.gate.clone(),
        }
    }
}

/// The service [`GateLayer`] wraps around a server's routes.
#[derive(Debug, Clone)]
pub struct GateService<S> {
    inner: S,
    gate: Option<Arc<Gate>>,
}

impl<S, B, RB> tower_service::Service<http::Request<B>> for GateService<S>
where
    S: tower_service::Service<http::Request<B>, Response = http::Response<RB>>,
    RB: Default,
{
    type Response = S::Response;
    type Error = S::Error;
    type Future = Either<S::Future, std::future::Ready<Result<S::Response, S::Error>>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, mut req: http::Request<B>) -> Self::Future {
        if let Some(gate) = &self.gate {
            let path = req.uri().path().to_string();
            if let Err(e) = gate.admit(&path, req.headers_mut()) {
                // The refusal names what is missing; the token itself is never logged.
                tracing::info!(%path, code = ?e.code(), "call refused");
                let status = tonic::Status::from(e);
                return Either::Right(std::future::ready(Ok(status.into_http())));
            }
        }
        Either::Left(self.inner.call(req))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_and_checks() {
        let c = Caller {
            actor: "staff-1".into(),
            role: Role::Researcher,
        };
        let r = c.request(());
        let back = Caller::from_metadata(r.metadata()).unwrap();
        assert_eq!(back, c);
        assert!(back.require(&[Role::Admin], "read the audit log").is_err());
        assert!(back.require(&[Role::Researcher, Role::Admin], "x").is_ok());
    }

    #[test]
    fn missing_role_is_unauthenticated() {
        let md = MetadataMap::new();
        let e = Caller::from_metadata(&md).unwrap_err();
        assert!(matches!(e, Error::Unauthenticated(_)));
    }

    fn gate_with(role: Role) -> (tempfile::TempDir, Auth, String) {
        let dir = tempfile::tempdir().unwrap();
        let (tok, _) = crate::tokens::create(dir.path(), role, "staff-3").unwrap();
        let auth = Auth::tokens(dir.path()).unwrap();
        (dir, auth, tok.expose().to_string())
    }

    fn headers(pairs: &[(&'static str, String)]) -> http::HeaderMap {
        let mut h = http::HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, v.parse().unwrap());
        }
        h
    }

    #[test]
    fn the_gate_needs_a_token_and_replaces_a_claimed_identity() {
        let (_d, auth, tok) = gate_with(Role::Researcher);
        let Auth::Tokens(gate) = auth else { panic!() };
        let path = "/dyad.records.v1.Records/GetTrial";
        // A claimed role without a token is refused.
        let mut h = headers(&[(ROLE_KEY, "admin".into())]);
        let e = gate.admit(path, &mut h).unwrap_err();
        assert!(matches!(e, Error::Unauthenticated(_)), "{e:?}");
        let mut h = headers(&[(AUTHORIZATION, "Bearer dyad_nope".into())]);
        assert!(matches!(
            gate.admit(path, &mut h),
            Err(Error::Unauthenticated(_))
        ));
        // A researcher's token claiming admin is a researcher.
        let mut h = headers(&[
            (AUTHORIZATION, format!("Bearer {tok}")),
            (ROLE_KEY, "admin".into()),
            (ACTOR_KEY, "someone-else".into()),
        ]);
        gate.admit(path, &mut h).unwrap();
        let c = Caller::from_metadata(&MetadataMap::from_headers(h)).unwrap();
        assert_eq!(
            c,
            Caller {
                actor: "staff-3".into(),
                role: Role::Researcher
            }
        );
        // Health needs no token.
        let mut h = http::HeaderMap::new();
        gate.admit("/grpc.health.v1.Health/Check", &mut h).unwrap();
    }

    #[test]
    fn a_token_over_its_rate_is_shed_and_refills() {
        let r = RateLimit::new(10.0, 2.0);
        let t0 = Instant::now();
        assert!(r.take("a", t0));
        assert!(r.take("a", t0));
        assert!(!r.take("a", t0), "the burst is 2");
        assert!(r.take("b", t0), "each token has its own bucket");
        // 10 per second: one more after 0.1 s, and never more than the burst.
        assert!(r.take("a", t0 + std::time::Duration::from_millis(100)));
        assert!(!r.take("a", t0 + std::time::Duration::from_millis(100)));
        let later = t0 + std::time::Duration::from_secs(60);
        assert!(r.take("a", later) && r.take("a", later) && !r.take("a", later));
    }

    #[test]
    fn the_gate_sheds_a_token_over_its_rate() {
        let dir = tempfile::tempdir().unwrap();
        let (tok, _) = crate::tokens::create(dir.path(), Role::Clinician, "staff-9").unwrap();
        let Auth::Tokens(gate) = Auth::tokens_limited(dir.path(), 1.0).unwrap() else {
            panic!()
        };
        let path = "/dyad.clinic.v1.Clinic/GetSessionSummary";
        let call = || {
            let mut h = headers(&[(AUTHORIZATION, format!("Bearer {}", tok.expose()))]);
            gate.admit(path, &mut h)
        };
        // A burst of two seconds' worth, then shed by name.
        call().unwrap();
        call().unwrap();
        let e = call().unwrap_err();
        assert!(matches!(e, Error::ResourceExhausted(_)), "{e:?}");
        assert_eq!(e.code(), tonic::Code::ResourceExhausted);
        assert!(e.to_string().contains("staff-9"), "{e}");
        assert!(Auth::tokens_limited(dir.path(), f64::NAN).is_err());
        assert!(Auth::tokens_limited(dir.path(), -1.0).is_err());
    }

    #[test]
    fn roles_are_checked_per_service() {
        let (_d, auth, tok) = gate_with(Role::Researcher);
        let Auth::Tokens(gate) = auth else { panic!() };
        let mut h = headers(&[(AUTHORIZATION, format!("Bearer {tok}"))]);
        let e = gate
            .admit("/dyad.device.v1.DeviceSimulator/RunTrial", &mut h)
            .unwrap_err();
        assert!(matches!(e, Error::PermissionDenied(_)), "{e:?}");
        let mut h = headers(&[(AUTHORIZATION, format!("Bearer {tok}"))]);
        gate.admit("/dyad.gait.v1.Gait/Fit", &mut h).unwrap();
    }

    #[test]
    fn the_service_token_carries_the_stated_identity() {
        let (_d, auth, _) = gate_with(Role::Researcher);
        let Auth::Tokens(gate) = auth else { panic!() };
        let c = Caller {
            actor: "clin-1".into(),
            role: Role::Clinician,
        };
        let r = c.request(());
        let mut h = r.metadata().clone().into_headers();
        gate.admit("/dyad.device.v1.DeviceSimulator/RunTrial", &mut h)
            .unwrap();
        assert_eq!(
            Caller::from_metadata(&MetadataMap::from_headers(h)).unwrap(),
            c
        );
        // The service token alone, with no stated identity, is not enough.
        let mut h = headers(&[(
            AUTHORIZATION,
            format!("Bearer {}", crate::tokens::service_token().expose()),
        )]);
        assert!(matches!(
            gate.admit("/dyad.records.v1.Records/GetTrial", &mut h),
            Err(Error::Unauthenticated(_))
        ));
    }
}
