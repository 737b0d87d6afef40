//! The words every other module speaks: which task, which side, which arm, which group,
//! whether the ball moves, and each task's recording rate and default length.
//!
//! This module imports no other module of the crate except [`crate::channels`], so the task
//! engines, the participant models, calibration and the trial loop can all use it without
//! importing each other. Display names come from the one table in `dyad_proto::names`,
//! through each enum's protobuf value.

use dyad_proto::common::v1 as common;
use dyad_proto::names::Named;
use serde::Serialize;

use crate::channels::{CHANNELS, NAIL_CHANNELS, OBJECT_HIT_CHANNELS, OPEN_LOOP_CHANNELS};

/// Default ball-in-bowl trial length in s (thesis ch. 2, methods: 30-second attempts).
pub const DEFAULT_DURATION_S: f64 = 30.0;
/// Longest trial accepted, s: bounds the work and the size of one recording.
pub const MAX_DURATION_S: f64 = 600.0;
/// Ball-in-bowl recording rate in Hz (thesis ch. 3, methods: forces recorded at 20 Hz).
pub const BALL_IN_BOWL_SAMPLE_RATE_HZ: f64 = 20.0;
/// Default physics rate in Hz (SPEC §1: 1 kHz or finer).
pub const DEFAULT_PHYSICS_RATE_HZ: f64 = 1000.0;
/// Highest physics rate accepted, Hz: bounds the work of a 600 s trial to 12 M steps.
pub const MAX_PHYSICS_RATE_HZ: f64 = 20_000.0;

/// Which task a trial runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
    BallInBowl,
    NailAndHammer,
    ObjectHit,
    OpenLoop,
}

impl TaskKind {
    /// Every task, in the protobuf enum's order.
    pub const ALL: [TaskKind; 4] = [
        TaskKind::BallInBowl,
        TaskKind::NailAndHammer,
        TaskKind::ObjectHit,
        TaskKind::OpenLoop,
    ];

    /// Recording rate, Hz (SPEC §1: 20, 50, 200; open loop: see `open_loop`).
    pub fn sample_rate_hz(self) -> f64 {
        match self {
            TaskKind::BallInBowl => BALL_IN_BOWL_SAMPLE_RATE_HZ,
            TaskKind::NailAndHammer => 50.0,
            TaskKind::ObjectHit => 200.0,
            TaskKind::OpenLoop => 100.0,
        }
    }

    /// Trial length when the request leaves it at 0, s (SPEC §1: 30 s, 20 s, about 2 min,
    /// three 10 s efforts).
    pub fn default_duration_s(self) -> f64 {
        match self {
            TaskKind::BallInBowl => DEFAULT_DURATION_S,
            TaskKind::NailAndHammer => 20.0,
            TaskKind::ObjectHit => 120.0,
            TaskKind::OpenLoop => 30.0,
        }
    }

    /// The task's display name ("ball-in-bowl", ...), from `dyad_proto::names`.
    pub fn name(self) -> &'static str {
        common::Task::from(self).name()
    }

    /// Channels of this task's recordings, in order, with units.
    pub fn channels(self) -> &'static [(&'static str, &'static str)] {
        match self {
            TaskKind::BallInBowl => &CHANNELS,
            TaskKind::NailAndHammer => &NAIL_CHANNELS,
            TaskKind::ObjectHit => &OBJECT_HIT_CHANNELS,
            TaskKind::OpenLoop => &OPEN_LOOP_CHANNELS,
        }
    }
}

/// Physical side of the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    pub const ALL: [Side; 2] = [Side::Left, Side::Right];

    /// The side's display name ("left", "right"), from `dyad_proto::names`.
    pub fn name(self) -> &'static str {
        common::Side::from(self).name()
    }
}

/// Role of the arm that performs the trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ArmRole {
    /// An able-bodied participant's arm.
    Unaffected,
    /// A stroke survivor's nonparetic arm.
    Nonparetic,
    /// A stroke survivor's paretic arm.
    Paretic,
}

impl ArmRole {
    pub const ALL: [ArmRole; 3] = [ArmRole::Unaffected, ArmRole::Nonparetic, ArmRole::Paretic];

    /// The role of the other arm of the same person.
    pub fn other(self) -> ArmRole {
        match self {
            ArmRole::Unaffected => ArmRole::Unaffected,
            ArmRole::Nonparetic => ArmRole::Paretic,
            ArmRole::Paretic => ArmRole::Nonparetic,
        }
    }

    /// The role's display name ("unaffected", "nonparetic", "paretic"), from
    /// `dyad_proto::names`.
    pub fn name(self) -> &'static str {
        common::ArmRole::from(self).name()
    }

    /// The group an arm role implies (a device in the loop has no simulated participant).
    pub fn group(self) -> Group {
        match self {
            ArmRole::Unaffected => Group::AbleBodied,
            ArmRole::Paretic | ArmRole::Nonparetic => Group::Stroke,
        }
    }
}

/// Participant group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    AbleBodied,
    Stroke,
}

impl Group {
    pub const ALL: [Group; 2] = [Group::AbleBodied, Group::Stroke];

    /// The group's display name ("able-bodied", "stroke"), from `dyad_proto::names`.
    pub fn name(self) -> &'static str {
        common::Group::from(self).name()
    }
}

/// Whether the ball starts kicked or at rest.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BallMotion {
    Moving,
    Still,
}

impl BallMotion {
    pub const ALL: [BallMotion; 2] = [BallMotion::Moving, BallMotion::Still];

    /// The motion's display name ("moving", "still"), from `dyad_proto::names`.
    pub fn name(self) -> &'static str {
        common::BallMotion::from(self).name()
    }
}

/// Each domain enum and its protobuf enum: the domain value maps onto its proto value, and a
/// proto value back onto the domain one with `from_proto` (an unspecified value has none;
/// callers name the field in their error).
macro_rules! proto_pair {
    ($domain:ident, $proto:ident, $($variant:ident),+) => {
        impl From<$domain> for common::$proto {
            fn from(v: $domain) -> Self {
                match v {
                    $($domain::$variant => common::$proto::$variant,)+
                }
            }
        }

        impl $domain {
            /// The domain value of a protobuf value; `None` for the unspecified one.
            pub fn from_proto(v: common::$proto) -> Option<Self> {
                match v {
                    $(common::$proto::$variant => Some($domain::$variant),)+
                    common::$proto::Unspecified => None,
                }
            }
        }
    };
}

proto_pair!(
    TaskKind,
    Task,
    BallInBowl,
    NailAndHammer,
    ObjectHit,
    OpenLoop
);
proto_pair!(Side, Side, Left, Right);
proto_pair!(ArmRole, ArmRole, Unaffected, Nonparetic, Paretic);
proto_pair!(Group, Group, AbleBodied, Stroke);
proto_pair!(BallMotion, BallMotion, Moving, Still);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_come_from_the_shared_table_and_every_value_round_trips() {
        for t in TaskKind::ALL {
            let p = common::Task::from(t);
            assert_eq!(TaskKind::from_proto(p), Some(t));
            assert_eq!(common::Task::from_name(t.name()), Some(p));
        }
        assert_eq!(TaskKind::BallInBowl.name(), "ball-in-bowl");
        for s in Side::ALL {
            assert_eq!(Side::from_proto(common::Side::from(s)), Some(s));
        }
        for r in ArmRole::ALL {
            assert_eq!(ArmRole::from_proto(common::ArmRole::from(r)), Some(r));
            assert_eq!(
                r.other().group(),
                r.group(),
                "both arms belong to one person"
            );
        }
        assert_eq!(ArmRole::Paretic.name(), "paretic");
        for g in Group::ALL {
            assert_eq!(Group::from_proto(common::Group::from(g)), Some(g));
        }
        assert_eq!(Group::AbleBodied.name(), "able-bodied");
        for b in BallMotion::ALL {
            assert_eq!(BallMotion::from_proto(common::BallMotion::from(b)), Some(b));
        }
        assert_eq!(TaskKind::from_proto(common::Task::Unspecified), None);
        // Every shared name is some domain value's name: the tables cover the same values.
        assert_eq!(common::Task::NAMES.len(), TaskKind::ALL.len());
        assert_eq!(common::ArmRole::NAMES.len(), ArmRole::ALL.len());
        assert_eq!(common::Group::NAMES.len(), Group::ALL.len());
        assert_eq!(common::Side::NAMES.len(), Side::ALL.len());
        assert_eq!(common::BallMotion::NAMES.len(), BallMotion::ALL.len());
    }
}
