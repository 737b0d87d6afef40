//! Who is calling, with which role.
//!
//! Callers identify themselves with two metadata entries: `x-dyad-actor`, a pseudonymous
//! staff id (never a participant's or staff member's name), and `x-dyad-role`, one of
//! `clinician`, `researcher`, `admin`. Services check the role per RPC and write the actor
//! into the audit log. This trusts the network the platform runs on (loopback or a private
//! deployment network); token verification belongs in front of it.

use crate::Error;
use tonic::metadata::MetadataMap;

/// Metadata key of the caller's pseudonymous id.
pub const ACTOR_KEY: &str = "x-dyad-actor";
/// Metadata key of the caller's role.
pub const ROLE_KEY: &str = "x-dyad-role";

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
    pub fn apply(&self, md: &mut MetadataMap) {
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
}
