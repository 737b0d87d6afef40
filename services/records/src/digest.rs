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

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// FNV-1a 64 of `bytes`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(FNV_OFFSET, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(FNV_PRIME)
    })
}

fn of_message(m: &impl Message) -> String {
    format!("{:016x}", fnv1a64(&m.encode_to_vec()))
}

/// Digest of an enrolment, ignoring `created_at`.
pub fn participant(p: &pb::Participant) -> String {
    of_message(&pb::Participant {
        created_at: String::new(),
        ..p.clone()
    })
}

/// Digest of a clinical assessment (it has no output-only fields).
pub fn assessment(a: &pb::ClinicalAssessment) -> String {
    of_message(a)
}

/// Digest of a session opening, ignoring `status` (always "open" at creation) and `created_at`.
pub fn session(s: &pb::Session) -> String {
    of_message(&pb::Session {
        status: String::new(),
        created_at: String::new(),
        ..s.clone()
    })
}

/// Digest of a trial, series included, ignoring `created_at`.
pub fn trial(t: &pb::Trial) -> String {
    // Hashing the borrowed message avoids copying the series when created_at is already empty
    // (the usual case: it is output only).
    if t.created_at.is_empty() {
        of_message(t)
    } else {
        of_message(&pb::Trial {
            created_at: String::new(),
            ..t.clone()
        })
    }
}

/// Digest of a score, ignoring `created_at`.
pub fn score(s: &pb::Score) -> String {
    of_message(&pb::Score {
        created_at: String::new(),
        ..s.clone()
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
        let s = pb::Score {
            score_id: "s1".into(),
            trial_id: "t1".into(),
            ..Default::default()
        };
        let stamped = pb::Score {
            created_at: "2025-01-01T00:00:00.000Z".into(),
            ..s.clone()
        };
        assert_eq!(score(&s), score(&stamped));
        let changed = pb::Score {
            energy_at_resonance: 0.5,
            ..s.clone()
        };
        assert_ne!(score(&s), score(&changed));
    }

    #[test]
    fn trial_digest_sees_every_sample_bit() {
        use dyad_proto::common::v1 as common;
        let t = |v: f64| pb::Trial {
            trial_id: "t".into(),
            series: Some(common::TimeSeries {
                sample_rate_hz: 20.0,
                start_time_s: 0.0,
                channels: vec![common::Channel {
                    name: "fx".into(),
                    unit: "N".into(),
                    values: vec![1.0, v],
                }],
            }),
            ..Default::default()
        };
        assert_eq!(trial(&t(0.0)), trial(&t(0.0)));
        assert_ne!(trial(&t(0.0)), trial(&t(-0.0)));
        let stamped = pb::Trial {
            created_at: "x".into(),
            ..t(2.0)
        };
        assert_eq!(trial(&stamped), trial(&t(2.0)));
    }
}
