//! Requests checked before anything is written: enrolments, the participant's arms, and the
//! demo block (a RunSession request without a protocol) as a protocol of its own.

use super::*;

use crate::protocol::{Arms, Block as ProtocolBlock, Cell, Protocol, StepSpec, Visit};

pub(super) fn validate_enrol(r: &pb::EnrolParticipantRequest) -> Result<(), Error> {
    dyad_kit::validate::client_id("participant_id", &r.participant_id)?;
    if r.ue_fma_total > MAX_UE_FMA {
        return Err(Error::invalid(
            "ue_fma_total",
            r.ue_fma_total,
            &format!("must be in 0-{MAX_UE_FMA}"),
        ));
    }
    match Group::try_from(r.group) {
        Ok(Group::AbleBodied | Group::Stroke) => Ok(()),
        _ => Err(Error::invalid(
            "group",
            r.group,
            "must be able-bodied (1) or stroke (2)",
        )),
    }
}

/// The arms a participant uses and each arm's role.
pub(super) fn arms(group: Group, affected: Side) -> Result<[(Side, ArmRole); 2], Error> {
    Ok(match group {
        Group::Stroke => {
            let role = |s: Side| {
                if s == affected {
                    ArmRole::Paretic
                } else {
                    ArmRole::Nonparetic
                }
            };
            if affected == Side::Unspecified {
                return Err(Error::FailedPrecondition(
                    "participant is a stroke survivor with no affected side recorded".into(),
                ));
            }
            [
                (Side::Left, role(Side::Left)),
                (Side::Right, role(Side::Right)),
            ]
        }
        _ => [
            (Side::Left, ArmRole::Unaffected),
            (Side::Right, ArmRole::Unaffected),
        ],
    })
}

/// The demo block of a RunSession request without a protocol, as a one-visit protocol:
/// ball-in-bowl at the given resonances with both arms, `repetitions` of each condition in
/// one randomly ordered set.
pub(super) fn demo_protocol(r: &pb::RunSessionRequest) -> Result<Protocol, Error> {
    let repetitions = if r.repetitions == 0 {
        DEFAULT_REPETITIONS
    } else {
        r.repetitions
    };
    if repetitions > MAX_REPETITIONS {
        return Err(Error::invalid(
            "repetitions",
            repetitions,
            "must be at most 10",
        ));
    }
    let resonances = if r.resonances_hz.is_empty() {
        RESONANCES_HZ.to_vec()
    } else {
        r.resonances_hz.clone()
    };
    for (i, f) in resonances.iter().enumerate() {
        if !(f.is_finite() && *f > 0.0 && *f <= MAX_RESONANCE_HZ) {
            return Err(Error::invalid(
                &format!("resonances_hz[{i}]"),
                f,
                "must be in (0, 4] Hz",
            ));
        }
    }
    if resonances.len() > 16 {
        return Err(Error::invalid(
            "resonances_hz",
            resonances.len(),
            "at most 16 resonances",
        ));
    }
    let window_hz = if r.window_hz == 0.0 {
        DEFAULT_WINDOW_HZ
    } else {
        r.window_hz
    };
    if !(window_hz.is_finite() && window_hz > 0.0 && window_hz <= 8.0) {
        return Err(Error::invalid(
            "window_hz",
            window_hz,
            "must be in (0, 8] Hz",
        ));
    }
    let cells = resonances
        .into_iter()
        .map(|f| Cell {
            ball: BallMotion::Moving,
            haptics: r.haptics,
            loading_fraction: 0.0,
            resonance_hz: Some(f),
        })
        .collect();
    Ok(Protocol {
        name: PROTOCOL.into(),
        title: "demo block".into(),
        group: None,
        window_hz,
        visits: vec![Visit {
            max_minutes: 60.0,
            arms: Arms::Both,
            breaks_after: vec![],
            break_minutes: 0.0,
            steps: vec![StepSpec::Trials(ProtocolBlock {
                task: Task::BallInBowl,
                duration_s: 0.0,
                sets: 1,
                per_set: repetitions,
                cells,
                assist: None,
            })],
        }],
        source: String::new(),
    })
}

pub(super) fn trial_id(session_id: &str, ordinal: u32) -> String {
    format!("{session_id}-t{ordinal:03}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::plan::{Step, expand};

    fn req() -> pb::RunSessionRequest {
        pb::RunSessionRequest {
            session_id: "S1".into(),
            participant_id: "P1".into(),
            seed: 3,
            ..Default::default()
        }
    }

    const AB: [(Side, ArmRole); 2] = [
        (Side::Left, ArmRole::Unaffected),
        (Side::Right, ArmRole::Unaffected),
    ];

    fn trials(p: &Protocol) -> Vec<(f64, i32)> {
        expand(p, 1, 3, AB)
            .unwrap()
            .iter()
            .filter_map(|s| match s {
                Step::Trial { conditions, .. } => Some((conditions.resonance_hz, conditions.side)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn default_block_is_4_resonances_by_2_arms_by_2() {
        let p = demo_protocol(&req()).unwrap();
        let t = trials(&p);
        assert_eq!(t.len(), 16);
        for f in RESONANCES_HZ {
            for side in [Side::Left, Side::Right] {
                let n = t.iter().filter(|x| x.0 == f && x.1 == side as i32).count();
                assert_eq!(n, 2);
            }
        }
        assert_eq!(t, trials(&demo_protocol(&req()).unwrap()));
        assert_eq!(p.window_hz, 0.4);
    }

    #[test]
    fn bad_block_requests_name_the_field() {
        let mut r = req();
        r.resonances_hz = vec![1.0, 4.5];
        assert!(
            demo_protocol(&r)
                .unwrap_err()
                .to_string()
                .starts_with("resonances_hz[1] = 4.5")
        );
        let mut r = req();
        r.repetitions = 11;
        assert!(
            demo_protocol(&r)
                .unwrap_err()
                .to_string()
                .starts_with("repetitions = 11")
        );
    }

    #[test]
    fn stroke_arms_follow_the_affected_side() {
        let a = arms(Group::Stroke, Side::Left).unwrap();
        assert_eq!(a[0], (Side::Left, ArmRole::Paretic));
        assert_eq!(a[1], (Side::Right, ArmRole::Nonparetic));
        assert!(arms(Group::Stroke, Side::Unspecified).is_err());
    }
}
