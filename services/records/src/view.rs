//! Role-based views. Researchers analyse data; they do not need to recognise anyone, so what
//! could single a participant out is coarsened or removed before it reaches them
//! (docs/records.md has the reasoning):
//!
//! - the participant's study `code` is blank: it is the key into the clinic's list of names,
//!   and the participant id stays as the pseudonym researchers work with;
//! - `age` is the lower bound of its 5-year band (63 -> 60; 0, not recorded, stays 0, and so
//!   does an age under 5, which this study never enrols);
//! - `years_since_stroke` is whole years (4.5 -> 4);
//! - a trial's `exclusion_reason` is blank, because it is free text a clinician typed; the
//!   `excluded` flag stays, and a score's exclusion reason (written by the scorer, e.g. "under
//!   1.25 s of valid time") stays too.
//!
//! Clinicians and administrators see everything. Researchers may neither read the audit log
//! nor erase a participant (the server's role checks).

use dyad_kit::auth::{Caller, Role};

use crate::model::{Participant, TrialHeader};

/// Width of an age band, years.
pub const AGE_BAND_YEARS: u32 = 5;

/// Whether `caller` gets the pseudonymous view.
pub fn pseudonymous(caller: &Caller) -> bool {
    caller.role == Role::Researcher
}

/// A participant as `caller` may see them.
pub fn participant(caller: &Caller, mut p: Participant) -> Participant {
    if pseudonymous(caller) {
        p.code.clear();
        p.age -= p.age % AGE_BAND_YEARS;
        p.years_since_stroke = p.years_since_stroke.trunc();
    }
    p
}

/// A trial's header as `caller` may see it.
pub fn trial(caller: &Caller, mut t: TrialHeader) -> TrialHeader {
    if pseudonymous(caller) {
        t.exclusion_reason.clear();
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn caller(role: Role) -> Caller {
        Caller {
            actor: "staff-1".into(),
            role,
        }
    }

    #[test]
    fn researchers_get_bands_and_no_code() {
        let p = Participant {
            participant_id: "p1".into(),
            code: "S07".into(),
            age: 63,
            years_since_stroke: 4.5,
            ..Default::default()
        };
        let r = participant(&caller(Role::Researcher), p.clone());
        assert_eq!(
            (r.code.as_str(), r.age, r.years_since_stroke),
            ("", 60, 4.0)
        );
        assert_eq!(r.participant_id, "p1");
        for role in [Role::Clinician, Role::Admin] {
            assert_eq!(participant(&caller(role), p.clone()), p);
        }
        let unrecorded = Participant { age: 0, ..p };
        assert_eq!(participant(&caller(Role::Researcher), unrecorded).age, 0);
    }

    #[test]
    fn researchers_do_not_see_free_text_exclusion_reasons() {
        let t = TrialHeader {
            excluded: true,
            exclusion_reason: "participant tired".into(),
            ..Default::default()
        };
        let r = trial(&caller(Role::Researcher), t.clone());
        assert!(r.excluded);
        assert_eq!(r.exclusion_reason, "");
        assert_eq!(trial(&caller(Role::Clinician), t.clone()), t);
    }
}
