//! A block of trials planned from a RunSession request: validated, in a seeded random order.

use super::*;

/// One planned trial of a block.
#[derive(Debug, Clone, Copy)]
pub(super) struct PlannedTrial {
    pub(super) ordinal: u32,
    pub(super) resonance_hz: f64,
    pub(super) side: Side,
    pub(super) role: ArmRole,
}

/// A validated RunSession request.
#[derive(Debug, Clone)]
pub(super) struct Block {
    pub(super) session_id: String,
    pub(super) participant_id: String,
    pub(super) seed: u64,
    pub(super) window_hz: f64,
    pub(super) haptics: bool,
    pub(super) trials: Vec<PlannedTrial>,
}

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

pub(super) fn plan_block(
    r: &pb::RunSessionRequest,
    arms: [(Side, ArmRole); 2],
) -> Result<Block, Error> {
    dyad_kit::validate::client_id("participant_id", &r.participant_id)?;
    dyad_kit::validate::client_id("session_id", &r.session_id)?;
    let session_id = r.session_id.clone();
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
    let mut conditions = Vec::new();
    for _ in 0..repetitions {
        for (side, role) in arms {
            for f in &resonances {
                conditions.push((*f, side, role));
            }
        }
    }
    // Randomized trial order (the thesis's protocols randomize conditions), seeded.
    dyad_kit::rng::SplitMix64::new(r.seed).shuffle(&mut conditions);
    let trials = conditions
        .into_iter()
        .enumerate()
        .map(|(i, (resonance_hz, side, role))| PlannedTrial {
            ordinal: i as u32,
            resonance_hz,
            side,
            role,
        })
        .collect();
    Ok(Block {
        session_id,
        participant_id: r.participant_id.clone(),
        seed: r.seed,
        window_hz,
        haptics: r.haptics,
        trials,
    })
}

pub(super) fn trial_id(session_id: &str, ordinal: u32) -> String {
    format!("{session_id}-t{ordinal:03}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req() -> pb::RunSessionRequest {
        pb::RunSessionRequest {
            session_id: "S1".into(),
            participant_id: "P1".into(),
            repetitions: 0,
            resonances_hz: vec![],
            seed: 3,
            window_hz: 0.0,
            haptics: false,
        }
    }

    const AB: [(Side, ArmRole); 2] = [
        (Side::Left, ArmRole::Unaffected),
        (Side::Right, ArmRole::Unaffected),
    ];

    #[test]
    fn default_block_is_4_resonances_by_2_arms_by_2() {
        let b = plan_block(&req(), AB).unwrap();
        assert_eq!(b.trials.len(), 16);
        for f in RESONANCES_HZ {
            for side in [Side::Left, Side::Right] {
                let n = b
                    .trials
                    .iter()
                    .filter(|t| t.resonance_hz == f && t.side == side)
                    .count();
                assert_eq!(n, 2);
            }
        }
        let again = plan_block(&req(), AB).unwrap();
        let order = |b: &Block| {
            b.trials
                .iter()
                .map(|t| (t.resonance_hz, t.side as i32))
                .collect::<Vec<_>>()
        };
        assert_eq!(order(&b), order(&again));
        assert_eq!(b.window_hz, 0.4);
    }

    #[test]
    fn bad_block_requests_name_the_field() {
        let mut r = req();
        r.resonances_hz = vec![1.0, 4.5];
        assert!(
            plan_block(&r, AB)
                .unwrap_err()
                .to_string()
                .starts_with("resonances_hz[1] = 4.5")
        );
        let mut r = req();
        r.repetitions = 11;
        assert!(
            plan_block(&r, AB)
                .unwrap_err()
                .to_string()
                .starts_with("repetitions = 11")
        );
        let mut r = req();
        r.session_id = "bad id".into();
        assert!(
            plan_block(&r, AB)
                .unwrap_err()
                .to_string()
                .starts_with("session_id")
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
