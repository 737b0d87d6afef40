//! Content digests that decide whether a repeated client-chosen id is an idempotent repeat.
//!
//! The digest is FNV-1a 64 over the protobuf encoding of the create request with its
//! output-only fields cleared. prost encodes fields in tag order and these messages have no
//! maps, so equal messages encode to equal bytes; a field left at its proto3 default is not
//! encoded at all, so a record stored before a field was added keeps its digest when the
//! same request is repeated by a newer client. FNV is not collision resistant against an
//! adversary, which is acceptable here: callers are authenticated staff, and an accidental
//! collision between two different trials of the same id has probability about 2^-64.

use dyad_proto::records::v1 as pb;
use prost::Message;

use crate::model;

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// FNV-1a 64 of `bytes`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(FNV_OFFSET, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(FNV_PRIME)
    })
}

/// The digest of a record: the FNV-1a 64 of its proto message's encoding, in 16 hex digits.
/// Digests stored before the domain types existed were computed from the request message
/// itself; the conversion loses no field, so they are the same.
fn of<M: Message + From<R>, R>(record: R) -> String {
    format!("{:016x}", fnv1a64(&M::from(record).encode_to_vec()))
}

/// Digest of an enrolment, ignoring `created_at`.
pub fn participant(p: &model::Participant) -> String {
    of::<pb::Participant, _>(model::Participant {
        created_at: String::new(),
        ..p.clone()
    })
}

/// Digest of a clinical assessment (it has no output-only fields).
pub fn assessment(a: &model::Assessment) -> String {
    of::<pb::ClinicalAssessment, _>(a.clone())
}

/// Digest of a session opening, ignoring `status` (always "open" at creation) and `created_at`.
pub fn session(s: &model::Session) -> String {
    of::<pb::Session, _>(model::Session {
        status: String::new(),
        created_at: String::new(),
        ..s.clone()
    })
}

/// Digest of a trial, series included, ignoring `created_at`. The series is copied once into
/// the message (a two-minute 200 Hz trial is about 4 MB; the encoding is a copy too).
pub fn trial(t: &model::Trial) -> String {
    let mut t = t.clone();
    t.header.created_at.clear();
    of::<pb::Trial, _>(t)
}

/// Digest of a score, ignoring `created_at`.
pub fn score(s: &model::Score) -> String {
    of::<pb::Score, _>(model::Score {
        created_at: String::new(),
        ..s.clone()
    })
}

/// Digest of a calibration, ignoring `created_at`.
pub fn calibration(c: &model::Calibration) -> String {
    of::<pb::Calibration, _>(model::Calibration {
        created_at: String::new(),
        ..c.clone()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_matches_reference_vectors() {
        // Reference values from the FNV specification's test suite.
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn output_only_fields_do_not_change_the_digest() {
        let s = model::Score {
            score_id: "s1".into(),
            trial_id: "t1".into(),
            ..Default::default()
        };
        let stamped = model::Score {
            created_at: "2025-01-01T00:00:00.000Z".into(),
            ..s.clone()
        };
        assert_eq!(score(&s), score(&stamped));
        let changed = model::Score {
            energy_at_resonance: 0.5,
            ..s.clone()
        };
        assert_ne!(score(&s), score(&changed));
    }

    #[test]
    fn trial_digest_sees_every_sample_bit() {
        let t = |v: f64| model::Trial {
            header: model::TrialHeader {
                trial_id: "t".into(),
                ..Default::default()
            },
            series: model::Series {
                sample_rate_hz: 20.0,
                start_time_s: 0.0,
                channels: vec![model::Channel {
                    name: "fx".into(),
                    unit: "N".into(),
                    values: vec![1.0, v],
                }],
            },
        };
        assert_eq!(trial(&t(0.0)), trial(&t(0.0)));
        assert_ne!(trial(&t(0.0)), trial(&t(-0.0)));
        let mut stamped = t(2.0);
        stamped.header.created_at = "x".into();
        assert_eq!(trial(&stamped), trial(&t(2.0)));
    }

    /// The digests stored before the domain types existed hash the request message itself
    /// (output-only fields cleared); a record converted to the domain type and back must hash
    /// the same, field for field, or a repeat of an old record would become ALREADY_EXISTS.
    /// The records are the service tests' own, with every field that is left at its default
    /// there set here (a default is not encoded, so a lost field would go unseen).
    #[test]
    fn digests_are_those_of_the_request_messages() {
        use crate::tests as fixtures;
        fn request_digest(m: &impl Message) -> String {
            format!("{:016x}", fnv1a64(&m.encode_to_vec()))
        }
        let p = fixtures::participant("P1", "S07");
        let decoded = model::Participant::try_from(p.clone()).expect("valid enums");
        assert_eq!(participant(&decoded), request_digest(&p));

        let a = pb::ClinicalAssessment {
            knee_to_nose_right_s: 0.5,
            ..fixtures::assessment("A1", "P1", "2025-03-04")
        };
        assert_eq!(assessment(&a.clone().into()), request_digest(&a));

        let s = fixtures::session("S1", "P1");
        assert_eq!(session(&s.clone().into()), request_digest(&s));

        let t = pb::Trial {
            excluded: true,
            exclusion_reason: "lost grip".into(),
            ..fixtures::trial("T1", "S1", 3)
        };
        let decoded = model::Trial::try_from(t.clone()).expect("conditions and series set");
        assert_eq!(trial(&decoded), request_digest(&t));

        let sc = pb::Score {
            excluded: true,
            exclusion_reason: "short".into(),
            ..fixtures::score("SC1", "T1")
        };
        assert_eq!(score(&sc.clone().into()), request_digest(&sc));
    }
}
